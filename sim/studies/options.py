"""How a study is carried out: :class:`StudyOptions`, each option declared once.

``quadmpc study``'s options (``--engine``, ``--jobs``, ``--resume``, ``--keep-runs``,
``--record``, ``--run-timeout``, ``--address``, ``--out``) and ``quadmpc.study(...)``'s keywords
of the same names are the declarations of this dataclass (:mod:`quadmpc.settings`): the
command line's arguments are built from them (:func:`quadmpc.settings.add_arguments`), and an
option's check is the one its declaration names (``check``), on the command line as the text is
read and from Python when the dataclass is made. An error names its field in the command line's
words (``--jobs must be >= 1, got 0``); ``quadmpc.study`` names it by its keyword
(:func:`quadmpc.settings.reworded`: ``jobs must be >= 1, got 0``).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from quadmpc.errors import ConfigError, QuadmpcError
from quadmpc.settings import declare, declared, option_of, owner
from quadmpc.validate import whole_number

__all__ = [
    "ENGINES",
    "RUN_TIMEOUT_MAX_S",
    "StudyOptions",
    "about",
    "check_jobs",
    "check_run_timeout",
    "option_error",
]

ENGINES = ("local", "serial", "ray")
"""Where a study's runs run: a process pool, this process, a Ray cluster."""

RUN_TIMEOUT_MAX_S = 86_400.0
"""The longest ``--run-timeout`` [s] (a day); the range is (0, RUN_TIMEOUT_MAX_S]."""

TABLE = "study"
"""The owner's table of the study's options (they are not read from a file)."""


def about(field: str) -> dict[str, Any]:
    """The keywords of an error about StudyOptions' field ``field`` (``QuadmpcError(detail,
    **about("resume"))``): the field, its owner and its name on the command line (``--resume``,
    from its declaration), so that ``quadmpc.study`` names it by its keyword."""
    (s,) = [s for s in declared(StudyOptions) if s.name == field]
    return {"field": field, "owner": TABLE, "name": option_of(s)}


def option_error(field: str, detail: str, value: Any = None) -> QuadmpcError:
    """The error about StudyOptions' field ``field``, named as the command line names it
    (``--run-timeout``, from its declaration); ``detail`` is what follows the name."""
    return QuadmpcError(detail, value=value, **about(field))


def check_jobs(value: Any) -> int | None:
    """``--jobs`` (``jobs=`` from Python): None (the cores) or an integer >= 1 (numpy's too,
    :func:`quadmpc.validate.whole_number`), else a QuadmpcError about the field ``jobs``."""
    if value is None:
        return None
    try:
        return whole_number("jobs", value, lo=1)
    except ConfigError as exc:  # the same error, as the study's other option errors
        err = option_error("jobs", exc.detail, exc.value)
        err.allowed = exc.allowed
        raise err from None


def check_run_timeout(value: Any) -> float | None:
    """``--run-timeout`` as seconds (None: no timeout), or a QuadmpcError about the field
    ``run_timeout`` stating its range (0, :data:`RUN_TIMEOUT_MAX_S`] s."""
    if value is None:
        return None
    ok = not isinstance(value, bool) and isinstance(value, int | float)
    if not ok or not 0.0 < value <= RUN_TIMEOUT_MAX_S:  # NaN fails the comparison too
        raise option_error(
            "run_timeout",
            f"must be a number of seconds in (0, {RUN_TIMEOUT_MAX_S:g}], got {value!r}",
            value,
        )
    return float(value)


def parse_run_timeout(text: str) -> float:
    """``--run-timeout SECONDS`` as the command line reads it: a number in (0, 86400], else
    one line naming the option, the range and the text as given (exit 2)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    try:
        return float(check_run_timeout(value) or math.nan)
    except QuadmpcError:
        raise argparse.ArgumentTypeError(
            f"must be a number of seconds in (0, {RUN_TIMEOUT_MAX_S:g}], got {text!r}"
        ) from None


@owner(TABLE)
@dataclass(frozen=True)
class StudyOptions:
    """How a study is carried out (``quadmpc study``'s options, ``quadmpc.study``'s keywords).

    Parameters
    ----------
    out : Path or None
        The output folder (``out/<study>/``); None: the command line's ``results``, a
        temporary folder from Python.
    engine : {"local", "serial", "ray"}
        Where the runs run.
    jobs : int or None
        Workers, >= 1; None: the cores (a Ray cluster's CPUs).
    address : str or None
        The Ray cluster to join (``--engine ray`` only); None: start a local one.
    resume : bool
        Continue a study; skip the runs done.
    keep_runs : bool
        Also write every run's folder (time series).
    record : bool
        Rerun the worst runs in full into ``worst/``.
    run_timeout : float or None
        A run that takes longer (wall time) [s] is a ``timeout`` row, in (0, 86400]; None: none.
    """

    out: Path | None = declare(
        None,
        doc="output folder (the command line's default: results)",
        kind="path",
        option="out",
        toml=None,
        help="output folder (default: results)",
    )
    engine: str = declare(
        "local",
        doc="where runs run: local (a process pool), serial (this process), ray (a cluster)",
        kind="choice",
        choices=ENGINES,
        option="engine",
        toml=None,
        help="where runs run (default: local, a process pool)",
    )
    jobs: int | None = declare(
        None,
        doc="workers (None: the cores)",
        kind="int",
        range=">= 1",
        option="jobs",
        toml=None,
        check=check_jobs,
        help="workers (default: cores)",
    )
    address: str | None = declare(
        None,
        doc="Ray cluster to join: auto, host:port or ray://host:port (engine ray only)",
        kind="str",
        option="address",
        toml=None,
        help="Ray cluster to join: auto, host:port or ray://host:port (default: start a local one)",
    )
    resume: bool = declare(
        False,
        doc="continue a study; skip runs done",
        kind="bool",
        option="resume",
        toml=None,
    )
    keep_runs: bool = declare(
        False,
        doc="also write every run's folder (time series)",
        kind="bool",
        option="keep-runs",
        toml=None,
    )
    record: bool = declare(
        False,
        doc="rerun the worst runs in full into worst/",
        kind="bool",
        option="record",
        toml=None,
    )
    run_timeout: float | None = declare(
        None,
        doc="a run that takes longer (wall time) is a 'timeout' row",
        unit="s",
        range=f"(0, {RUN_TIMEOUT_MAX_S:g}]",
        option="run-timeout",
        toml=None,
        metavar="SECONDS",
        check=check_run_timeout,
        parse=parse_run_timeout,
        help="a run that takes longer (wall time) is a 'timeout' row, (0, 86400] s (default: none)",
    )

    def __post_init__(self) -> None:
        s = object.__setattr__
        if self.out is not None:
            s(self, "out", Path(self.out))
        if self.engine not in ENGINES:
            raise option_error(
                "engine", f"must be one of {', '.join(ENGINES)}, got {self.engine!r}", self.engine
            )
        if self.address is not None and self.engine != "ray":
            raise option_error("address", "is for --engine ray", self.address)
        s(self, "run_timeout", check_run_timeout(self.run_timeout))
        s(self, "jobs", check_jobs(self.jobs))

    @classmethod
    def given(cls, values: dict[str, Any]) -> StudyOptions:
        """The options from ``values`` by field name, a None value meaning "not given" (the
        field's default): what the command line's parser holds."""
        names = {s.name for s in declared(cls)}
        return cls(**{k: v for k, v in values.items() if k in names and v is not None})
