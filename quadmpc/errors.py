"""The project's small error hierarchy (after qpsolvers' ParamError, ProblemError, SolverError)."""


class QuadmpcError(Exception):
    """Base class of every error the project raises on purpose."""


class ConfigError(QuadmpcError, ValueError):
    """A parameter is outside its allowed range; the message names the parameter and the range."""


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
