"""The project's small error hierarchy (after qpsolvers' ParamError, ProblemError, SolverError)."""

from __future__ import annotations

import copy
from typing import Any, Self


class QuadmpcError(Exception):
    """Base class of every error the project raises on purpose.

    An error about one setting carries it: ``ConfigError("must be in [3, 64], got 2",
    field="facets", owner="mpc")`` reads ``facets must be in [3, 64], got 2``, and
    :meth:`named` gives the same error with the field named as a caller names it
    (``--facets must be in [3, 64], got 2``), so that no message is ever edited as text.

    Parameters
    ----------
    message : str
        The whole line; with ``field``, the words after the field's name (a leading ``":"``
        follows the name directly: ``vehicle.model: no such file``).
    field : str or None
        The field the error is about (``"facets"``; a command's option, ``"--engine"``), None
        for an error about no one field.
    owner : str or None
        The TOML table of the dataclass that owns ``field`` (``"mpc"``;
        :func:`quadmpc.settings.owner`).
    index : str
        What follows the name (``"[2]"`` for an entry of a vector field).
    value : Any
        The value refused (None when not given).
    allowed : str or None
        The allowed values as text (``"[3, 64]"``), when the message states a range.
    name : str or None
        How the message names the field (default: ``field``).
    inner : QuadmpcError or None
        The error of the entry ``index`` of a field that is a list of tables (a gust of
        ``wind.gusts``): its text follows the name (``wind.gusts[0]: wind.gusts.duration must
        be > 0``), and the edge names its field too (:func:`quadmpc.settings.reworded`).
    """

    def __init__(
        self,
        message: str = "",
        *,
        field: str | None = None,
        owner: str | None = None,
        index: str = "",
        value: Any = None,
        allowed: str | None = None,
        name: str | None = None,
        inner: QuadmpcError | None = None,
    ) -> None:
        self.detail, self.field, self.owner, self.index = message, field, owner, index
        self.value, self.allowed, self.inner = value, allowed, inner
        self.name = name if name is not None else field
        super().__init__(self._text())

    def _text(self) -> str:
        detail = self.detail if self.inner is None else f": {self.inner}"
        if self.field is None:
            return detail
        sep = "" if detail.startswith(":") else " "  # "vehicle.model: no such file"
        return f"{self.name}{self.index}{sep}{detail}"

    def named(self, name: str, inner: QuadmpcError | None = None) -> Self:
        """The same error (of the same class) with its field named ``name``
        (``--tilt-margin``, ``mpc.facets``), and its entry's error ``inner`` when given (that
        error named as the same caller names it); itself when it is about no one field."""
        if self.field is None:
            return self
        new = copy.copy(self)
        new.name = name
        if inner is not None:
            new.inner = inner
        new.args = (new._text(),)
        return new


class ConfigError(QuadmpcError, ValueError):
    """A parameter is outside its allowed range; the message names the parameter and the range
    (and the error carries the field, :class:`QuadmpcError`)."""


class SolverError(QuadmpcError, RuntimeError):
    """A QP solver could not be set up; carries the failing problem's data where useful."""


class SimulationError(QuadmpcError, RuntimeError):
    """A closed-loop run could not go on (e.g. the simulated vehicle diverged)."""


class OutputError(Exception):
    """A result file could not be written; the message says which and why (exit code 1)."""


class Terminated(BaseException):
    """Raised in the main thread by SIGTERM (the ``quadmpc`` command's handler), so that it
    unwinds like KeyboardInterrupt (SIGINT): every temporary folder and file is removed by the
    ``except BaseException`` that made it."""
