"""The project's small error hierarchy (after qpsolvers' ParamError, ProblemError, SolverError)."""


class QuadmpcError(Exception):
    """Base class of every error the project raises on purpose."""


class ConfigError(QuadmpcError, ValueError):
    """A parameter is outside its allowed range; the message names the parameter and the range."""


class SolverError(QuadmpcError, RuntimeError):
    """A QP solver could not be set up; carries the failing problem's data where useful."""


class SimulationError(QuadmpcError, RuntimeError):
    """A closed-loop run could not go on (e.g. the simulated vehicle diverged)."""
