"""quadmpc: closed-loop multirotor position tracking with the paper's constrained linear MPC.

The public API is what ``__all__`` lists; everything else (``quadmpc.mpc``, ``quadmpc.sim``,
...) is internal and may change between releases.

- :func:`run`: one run of a scenario (a paper scenario's name, a TOML file, a ``Scenario`` or a
  dict in the TOML's shape), with the settings of ``quadmpc run``'s options under the same
  names; returns a :class:`Result` (metrics, time series, status, files).
- :func:`study`: a study (a built-in name, a study file or a dict in its shape); returns a
  :class:`StudyResult` (the table of runs).
- :func:`tune`: a tuning (a tune file or a dict in its shape: Optuna searches a space of
  settings, the trials run on the study engines); returns a :class:`TuneResult`.
- :class:`ConfigError`: what bad input raises; its message is one line naming the parameter and
  its allowed range (the line ``quadmpc`` prints before exiting with code 2).

:mod:`quadmpc.testing` holds the assertion helpers (``assert_tracks`` ...) and the pytest
plugin (``quadmpc.pytest_plugin``, found through its ``pytest11`` entry point) the fixtures.

The names are imported on first use, so that ``import quadmpc`` stays cheap.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from quadmpc.errors import ConfigError

if TYPE_CHECKING:
    from quadmpc._api import Result, StudyResult, TuneResult, run, study, tune

__all__ = ["ConfigError", "Result", "StudyResult", "TuneResult", "run", "study", "tune"]

_LAZY = {"Result", "StudyResult", "TuneResult", "run", "study", "tune"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from quadmpc import _api

        value = getattr(_api, name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'quadmpc' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | _LAZY)
