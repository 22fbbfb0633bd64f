"""Tune files: a study file's shape with a ``[space]`` to search instead of ``[grid]`` and
``[random]``.

A tuning addresses scenario settings by their TOML paths, as a study does, and every trial is a
small study of its own (:meth:`Tune.trial_study`: the file's ``[set]`` plus the trial's values,
and a ``[grid]`` over the training seeds written at ``seed_path``), read and validated by the
study reader (:func:`quadmpc.sim.studies.spec.parse`, :func:`~quadmpc.sim.studies.spec.expand`):
a tuning accepts exactly the settings a scenario accepts. File format (docs/tune.md)::

    name = "figure-eight-tune"
    scenario = "figure_eight.toml"     # or base = "pulse"
    seed = 1                           # the sampler's seed (with the batch index)
    seed_path = "sensors.seed"         # where each training / held-out seed is written
    seeds = [1, 2, 3]                  # the training seeds: every trial flies each
    heldout_seeds = [101, 102, 103]    # the best and the paper's configuration re-flown
    trials = 40                        # trial 0 is the file's own configuration
    [set]
    duration = 20.0
    [space]
    "mpc.N" = { int = [10, 80] }
    "mpc.rho" = { float = [1e-3, 1], log = true }          # a vector setting: every component
    "mpc.mu" = { float = { low = [1, 1, 1], high = [9, 9, 9] } }   # one parameter per component
    "mpc.constraint" = { choice = ["pyramid", "cone"] }
    [objective]
    metric = "rms_error_settled_m"     # or weights = { ... }, or metrics = [a, b] (a Pareto front)
    constraints = ["qp_p99_us < period", "violations_act.count == 0"]
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import re
import tomllib
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from quadmpc.errors import QuadmpcError
from quadmpc.sim.studies import spec as specs_mod
from quadmpc.sim.studies.spec import Study, StudyError

TUNE_KEYS = {"space", "objective", "seeds", "heldout_seeds", "trials"}
"""The keys of a tune file beyond a study file's (whose ``grid``, ``random``, ``runs`` and
``output`` a tuning does not take)."""

NOT_IN_A_TUNING = ("grid", "random", "runs", "output")

MAX_TRIALS = 100_000
MAX_SEEDS = 1_000


class TuneError(StudyError):
    """A tune file is wrong; the message names the key, the setting or the value."""


# --------------------------------------------------------------------------- the space
@dataclass(frozen=True)
class Dimension:
    """One searched parameter: ``int``, ``float`` or ``choice`` at a setting's path.

    A range on a vector setting (``"mpc.rho" = { float = [lo, hi] }`` where the scenario takes
    three numbers) is one parameter written into every component (``size``); ``{ low = [...],
    high = [...] }`` is one parameter per component (``component`` i, named ``path[i]``, as a
    study's vector columns are).
    """

    path: str
    kind: str
    low: float = 0.0
    high: float = 0.0
    log: bool = False
    step: float | None = None
    choices: tuple[Any, ...] = ()
    size: int | None = None
    component: int | None = None
    length: int | None = None
    """With ``component``: the vector's length."""

    @property
    def name(self) -> str:
        """The Optuna parameter's name (a column of trials.csv)."""
        return self.path if self.component is None else f"{self.path}[{self.component}]"

    def distribution(self) -> Any:
        """The Optuna distribution of this parameter."""
        # imported on use, for import cost: optuna
        from optuna.distributions import (
            CategoricalDistribution,
            FloatDistribution,
            IntDistribution,
        )

        if self.kind == "int":
            return IntDistribution(
                int(self.low), int(self.high), log=self.log, step=int(self.step or 1)
            )
        if self.kind == "float":
            return FloatDistribution(self.low, self.high, log=self.log, step=self.step)
        return CategoricalDistribution([_param_choice(c) for c in self.choices])

    def value(self, param: Any) -> Any:
        """The setting's value of a parameter's value (a choice's own TOML value)."""
        if self.kind == "choice":
            return copy.deepcopy(
                self.choices[[_param_choice(c) for c in self.choices].index(param)]
            )
        v = int(param) if self.kind == "int" else float(param)
        return [v] * self.size if self.size is not None else v

    def candidates(self) -> list[Any]:
        """The parameter values checked before any trial: the bounds, or every choice."""
        if self.kind == "choice":
            return [_param_choice(c) for c in self.choices]
        lo, hi = (int(self.low), int(self.high)) if self.kind == "int" else (self.low, self.high)
        return [lo, hi]

    def describe(self) -> str:
        if self.kind == "choice":
            return "choice of " + ", ".join(specs_mod.value_text(c) for c in self.choices)
        return f"{self.kind} in [{self.low:g}, {self.high:g}]" + (", log" if self.log else "")


def _param_choice(v: Any) -> Any:
    """A choice as an Optuna categorical value: a number, string or bool as it is, any other
    TOML value (a list, a table) as its TOML text."""
    if v is None or isinstance(v, bool | int | float | str):
        return v
    return specs_mod.value_text(v)


def _bound(where: str, v: Any, integer: bool) -> float:
    ok = not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)
    if not ok or (integer and not float(v).is_integer()):
        what = "an integer" if integer else "a finite number"
        raise TuneError(f"{where} must be {what}, got {v!r}")
    return float(v)


def parse_dimension(path: str, spec: Any, default: Any) -> list[Dimension]:
    """A ``[space]`` entry as its parameters (one, or one per vector component), or a TuneError
    naming it. ``default``: the setting's declared default (a tuple: a vector setting)."""
    where = f"space {path!r}"
    kinds = ("int", "float", "choice")
    if not isinstance(spec, dict):
        raise TuneError(
            f"{where}: give {{ int = [lo, hi] }}, {{ float = [lo, hi], log = true }} or "
            f"{{ choice = [...] }}; got {spec!r}"
        )
    given = [k for k in kinds if k in spec]
    extra = sorted(set(spec) - {*kinds, "log", "step"})
    if len(given) != 1 or extra:
        raise TuneError(
            f"{where}: give exactly one of int, float, choice (with log, step for a range); "
            f"got {spec!r}"
        )
    kind = given[0]
    rng = spec[kind]
    if kind == "choice":
        if set(spec) != {"choice"}:
            raise TuneError(f"{where}: a choice takes no log or step")
        if not isinstance(rng, list) or not rng:
            raise TuneError(f"{where}: choice must be a non-empty list, got {rng!r}")
        texts = [specs_mod.value_text(c) for c in rng]
        if len(set(texts)) != len(texts):
            raise TuneError(f"{where}: choice lists a value twice: {rng!r}")
        return [Dimension(path, kind, choices=tuple(rng))]
    log = spec.get("log", False)
    if not isinstance(log, bool):
        raise TuneError(f"{where}: log must be true or false, got {log!r}")
    step = spec.get("step")
    integer = kind == "int"
    if step is not None:
        step = _bound(f"{where}: step", step, integer)
        if step <= 0:
            raise TuneError(f"{where}: step must be > 0, got {spec['step']!r}")
        if log:
            raise TuneError(f"{where}: give log or step, not both")
    if isinstance(rng, dict):
        if set(rng) != {"low", "high"}:
            raise TuneError(f"{where}: {kind} needs [lo, hi] or {{ low = [...], high = [...] }}")
        lows, highs = rng["low"], rng["high"]
        if not isinstance(lows, list) or not isinstance(highs, list) or not lows:
            raise TuneError(f"{where}: low and high must be lists of numbers for a vector")
        if len(lows) != len(highs):
            raise TuneError(f"{where}: low and high must have the same length, got {rng!r}")
        pairs = [
            (_bound(f"{where}.low[{i}]", a, integer), _bound(f"{where}.high[{i}]", b, integer))
            for i, (a, b) in enumerate(zip(lows, highs, strict=True))
        ]
        dims = []
        for i, (lo, hi) in enumerate(pairs):
            _check_range(f"{where}[{i}]", kind, lo, hi, log)
            dims.append(Dimension(path, kind, lo, hi, log, step, component=i, length=len(pairs)))
        return dims
    if not isinstance(rng, list) or len(rng) != 2:
        raise TuneError(f"{where}: {kind} must be [low, high], got {rng!r}")
    lo, hi = _bound(f"{where}[0]", rng[0], integer), _bound(f"{where}[1]", rng[1], integer)
    _check_range(where, kind, lo, hi, log)
    size = len(default) if isinstance(default, tuple | list) else None
    return [Dimension(path, kind, lo, hi, log, step, size=size)]


def _check_range(where: str, kind: str, lo: float, hi: float, log: bool) -> None:
    if lo > hi:
        raise TuneError(f"{where}: {kind} range [{lo:g}, {hi:g}] is empty (low > high)")
    if lo == hi:
        raise TuneError(
            f"{where}: {kind} range [{lo:g}, {hi:g}] holds one value: give it in [set] instead"
        )
    if log and lo <= 0:
        raise TuneError(f"{where}: a log range needs low > 0, got [{lo:g}, {hi:g}]")


# --------------------------------------------------------------------------- the objective
_OPS = ("<=", ">=", "==", "<", ">")
_CONSTRAINT = re.compile(r"^\s*([A-Za-z0-9_.\[\]]+)\s*(<=|>=|==|<|>)\s*(\S+)\s*$")
_UNIT = {"_us": 1e6, "_ms": 1e3, "_s": 1.0}


@dataclass(frozen=True)
class Constraint:
    """``METRIC OP BOUND`` (``qp_p99_us < period``): the metric's worst seed against a number,
    or ``period``, the trial's MPC period (``mpc.ts``) in the metric's unit (its name's suffix:
    ``_us``, ``_ms``, ``_s``). Its value for Optuna is ``worst - bound`` (``bound - worst`` for
    ``>``, ``|worst - bound|`` for ``==``): feasible when <= 0."""

    metric: str
    op: str
    bound: float | str
    text: str

    def scale(self) -> float:
        """The metric's unit per second (``period`` only)."""
        for suffix, k in _UNIT.items():
            if self.metric.endswith(suffix):
                return k
        raise TuneError(
            f"objective.constraints {self.text!r}: 'period' needs a time metric (its name ends "
            "in _us, _ms or _s)"
        )

    def value(self, per_seed: list[float], period_s: float) -> float:
        """The constraint's value over the seeds' values of its metric (<= 0: feasible)."""
        bound = period_s * self.scale() if self.bound == "period" else float(self.bound)
        a = np.asarray(per_seed, dtype=float)
        if a.size == 0 or not np.all(np.isfinite(a)):
            return math.inf
        if self.op in ("<", "<="):
            return float(a.max() - bound)
        if self.op in (">", ">="):
            return float(bound - a.min())
        return float(np.abs(a - bound).max())


def parse_constraint(text: Any, metrics: set[str]) -> Constraint:
    where = "objective.constraints"
    m = _CONSTRAINT.match(text) if isinstance(text, str) else None
    if m is None:
        raise TuneError(
            f"{where}: each must read 'METRIC OP BOUND' (OP one of {', '.join(_OPS)}; BOUND a "
            f"number or period), got {text!r}"
        )
    metric, op, bound_text = m.groups()
    _check_metric(where, metric, metrics)
    bound: float | str
    if bound_text == "period":
        bound = "period"
    else:
        try:
            bound = float(bound_text)
        except ValueError:
            raise TuneError(f"{where}: bound of {text!r} must be a number or period") from None
        if not math.isfinite(bound):
            raise TuneError(f"{where}: bound of {text!r} must be finite")
    c = Constraint(metric, op, bound, text.strip())
    if bound == "period":
        c.scale()
    return c


def _check_metric(where: str, name: Any, metrics: set[str]) -> None:
    if not isinstance(name, str) or name not in metrics:
        raise TuneError(f"{where}: unknown metric {name!r}; known: {', '.join(sorted(metrics))}")


AGGREGATES = ("mean", "max")


@dataclass(frozen=True)
class Objective:
    """What a trial is scored by, from the metrics of its runs (one per training seed).

    ``metrics`` and ``directions``: the values Optuna sees (one; two for a Pareto front);
    ``weights``: one value, the weighted sum of those metrics. Each metric is aggregated over
    the seeds (``aggregate``: mean, or max: the worst seed) before weighting.
    """

    metrics: tuple[str, ...]
    directions: tuple[str, ...]
    weights: tuple[float, ...] | None = None
    aggregate: str = "mean"
    constraints: tuple[Constraint, ...] = ()
    prune: bool = True

    @property
    def names(self) -> tuple[str, ...]:
        """The names of the values (a weighted sum is ``objective``)."""
        return ("objective",) if self.weights is not None else self.metrics

    @property
    def multi(self) -> bool:
        return len(self.directions) > 1

    @property
    def prunable(self) -> bool:
        """Whether trials may be pruned between seeds: one value, the mean over the seeds
        (the mean of the first k seeds estimates it; the worst seed, or a Pareto front, has no
        such partial value), more than one seed, and ``prune`` not turned off."""
        return self.prune and not self.multi and self.aggregate == "mean"

    def reduce(self, per_seed: list[float]) -> float:
        a = np.asarray(per_seed, dtype=float)
        return float(a.mean() if self.aggregate == "mean" else a.max())

    def values(self, per_seed: dict[str, list[float]]) -> list[float]:
        """The trial's values from each metric's per-seed values."""
        agg = [self.reduce(per_seed[m]) for m in self.metrics]
        if self.weights is None:
            return agg
        return [float(sum(w * v for w, v in zip(self.weights, agg, strict=True)))]

    def constraint_values(self, per_seed: dict[str, list[float]], period_s: float) -> list[float]:
        return [c.value(per_seed[c.metric], period_s) for c in self.constraints]

    @property
    def used(self) -> tuple[str, ...]:
        """Every metric the objective and constraints read."""
        return tuple(dict.fromkeys([*self.metrics, *(c.metric for c in self.constraints)]))


def parse_objective(d: Any, metrics: set[str]) -> Objective:
    where = "objective"
    if d is None:
        d = {"metric": "rms_error_settled_m"}
    if not isinstance(d, dict):
        raise TuneError(f"[{where}] must be a table, got {d!r}")
    keys = {"metric", "metrics", "weights", "direction", "directions", "aggregate"}
    keys |= {"constraints", "prune"}
    extra = sorted(set(d) - keys)
    if extra:
        raise TuneError(f"[{where}]: unknown key {extra[0]!r}; allowed: {', '.join(sorted(keys))}")
    given = [k for k in ("metric", "metrics", "weights") if k in d]
    if len(given) != 1:
        raise TuneError(
            f"[{where}]: give exactly one of metric = NAME, weights = {{ NAME = w, ... }} or "
            "metrics = [NAME, NAME] (a Pareto front)"
        )
    weights = None
    if "metric" in d:
        names = [d["metric"]]
    elif "weights" in d:
        w = d["weights"]
        if not isinstance(w, dict) or not w:
            raise TuneError(f"{where}.weights must be a table {{ metric = weight, ... }}")
        names = list(w)
        for k, v in w.items():
            _bound(f"{where}.weights.{k}", v, False)
        weights = tuple(float(v) for v in w.values())
    else:
        names = d["metrics"]
        if not isinstance(names, list) or len(names) != 2 or len(set(map(str, names))) != 2:
            raise TuneError(
                f"{where}.metrics must be a list of two different metrics, got {names!r}"
            )
    for n in names:
        _check_metric(where, n, metrics)
    n_values = 2 if "metrics" in d else 1
    if "direction" in d and "directions" in d:
        raise TuneError(f"[{where}]: give direction or directions, not both")
    dirs = d.get("directions", d.get("direction", ["minimize"] * n_values))
    if isinstance(dirs, str):
        dirs = [dirs]
    if (
        not isinstance(dirs, list)
        or len(dirs) != n_values
        or any(x not in ("minimize", "maximize") for x in dirs)
    ):
        raise TuneError(
            f"{where}.direction(s) must be {n_values} of minimize, maximize, got {dirs!r}"
        )
    aggregate = d.get("aggregate", "mean")
    if aggregate not in AGGREGATES:
        raise TuneError(
            f"{where}.aggregate must be one of {', '.join(AGGREGATES)}, got {aggregate!r}"
        )
    cons = d.get("constraints", [])
    if not isinstance(cons, list):
        raise TuneError(f"{where}.constraints must be a list of 'METRIC OP BOUND' texts")
    prune = d.get("prune", True)
    if not isinstance(prune, bool):
        raise TuneError(f"{where}.prune must be true or false, got {prune!r}")
    return Objective(
        metrics=tuple(names),
        directions=tuple(dirs),
        weights=weights,
        aggregate=aggregate,
        constraints=tuple(parse_constraint(c, metrics) for c in cons),
        prune=prune,
    )


REPORT_METRICS = (
    "rms_error_settled_m",
    "max_error_settled_m",
    "qp_median_us",
    "qp_p99_us",
    "violations_act.count",
    "solver_failures",
)
"""The metrics kept per seed of every trial (with those the objective reads)."""


def available() -> bool:
    """Whether Optuna is installed (the ``tune`` extra)."""
    import importlib.util

    return importlib.util.find_spec("optuna") is not None


def _optuna() -> Any:
    if not available():
        raise QuadmpcError("quadmpc tune needs Optuna: pip install 'quadmpc[tune]'")
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    return optuna


def per_seed(rows: list[dict[str, Any]], names: tuple[str, ...]) -> dict[str, list[float]]:
    """Each metric's values over the rows (one per seed; NaN where a row has none)."""
    out: dict[str, list[float]] = {}
    for m in names:
        vals = []
        for r in rows:
            v = r.get(f"metric.{m}")
            vals.append(math.nan if v is None else float(v))
        out[m] = vals
    return out


# --------------------------------------------------------------------------- the tuning
@dataclass(frozen=True)
class Tune:
    """A parsed tune file (see the module docstring)."""

    name: str
    base: Study
    """The file as a study: its base scenario, ``[set]`` and ``seed_path``, without factors
    (what :meth:`trial_study` adds a trial's values and the seeds to)."""
    raw: dict[str, Any] = field(repr=False)
    """The file's study-shaped table (without the tuning's own keys)."""
    where: str
    folder: Path
    space: tuple[Dimension, ...]
    objective: Objective
    seeds: tuple[int, ...]
    heldout_seeds: tuple[int, ...]
    trials: int
    seed: int
    digest: str
    source: str = ""

    @property
    def seed_path(self) -> str | None:
        return self.base.seed_path

    @property
    def runs_per_trial(self) -> int:
        """Runs of a trial: one per training seed (one without seeds)."""
        return max(1, len(self.seeds))

    def settings_of(self, params: dict[str, Any]) -> dict[str, Any]:
        """A trial's parameter values (by name) as settings (by path, vectors whole)."""
        out: dict[str, Any] = {}
        for dim in self.space:
            if dim.name not in params:
                continue
            v = dim.value(params[dim.name])
            if dim.component is None:
                out[dim.path] = v
            else:
                vec = out.setdefault(dim.path, [None] * int(dim.length or 0))
                vec[dim.component] = v
        return out

    def trial_study(
        self, params: dict[str, Any] | None, seeds: tuple[int, ...], label: str
    ) -> Study:
        """The study of one trial: the file's ``[set]``, the trial's values (None: none, the
        file's own configuration) and a ``[grid]`` over ``seeds`` at ``seed_path``."""
        d = copy.deepcopy(self.raw)
        d["name"] = f"{self.name}-{label}"
        d["set"] = {**d.get("set", {}), **self.settings_of(params or {})}
        if self.seed_path is not None and seeds:
            d["grid"] = {self.seed_path: list(seeds)}
            d.pop("seed_path", None)
        return specs_mod.parse(d, self.where, self.folder, _metric_names())

    def paper_params(self) -> dict[str, Any]:
        """Trial 0's parameter values: the file's own settings (``[set]``, else the base
        scenario's table, else the setting's declared default), as Optuna parameters."""
        return _paper_params(self)


def _metric_names() -> set[str]:
    # imported on use, for import cost: pyarrow, mujoco
    from quadmpc.sim.studies.runner import metric_names

    return set(metric_names())


def numeric_metrics() -> set[str]:
    """The metrics a tuning can score: those :class:`~quadmpc.sim.run.metrics.Metrics`
    declares as numbers."""
    import pyarrow as pa

    # imported on use, for import cost: pyarrow, mujoco
    from quadmpc.sim.studies.runner import metric_types

    return {
        k
        for k, t in metric_types().items()
        if pa.types.is_integer(t) or pa.types.is_floating(t) or pa.types.is_boolean(t)
    }


def _lookup(table: dict[str, Any], path: str) -> Any:
    node: Any = table
    for k in path.split("."):
        if not isinstance(node, dict) or k not in node:
            return None
        node = node[k]
    return node


def _declared() -> dict[str, Any]:
    from quadmpc.settings import by_toml
    from quadmpc.sim.run.settings import run_settings

    return by_toml(run_settings())


def _paper_params(tune: Tune) -> dict[str, Any]:
    table = tune.base.run_table(0)  # the base scenario's table with [set]
    declared = _declared()
    out: dict[str, Any] = {}
    for dim in tune.space:
        v = _lookup(table, dim.path)
        if v is None and dim.path in declared:
            v = declared[dim.path].default
        if v is None:
            raise TuneError(
                f"space {dim.path!r}: the file gives no value for trial 0 (the file's own "
                "configuration, flown first); set it in [set] or in the scenario"
            )
        if isinstance(v, tuple):
            v = list(v)
        if dim.kind == "choice":
            texts = [specs_mod.value_text(c) for c in dim.choices]
            if specs_mod.value_text(v) not in texts:
                raise TuneError(
                    f"space {dim.path!r}: the file's own value {specs_mod.value_text(v)} (trial 0) "
                    f"is not one of the choices {', '.join(texts)}"
                )
            out[dim.name] = _param_choice(dim.choices[texts.index(specs_mod.value_text(v))])
            continue
        if dim.component is not None:
            if not isinstance(v, list) or len(v) != dim.length:
                raise TuneError(
                    f"space {dim.path!r}: {dim.length} bounds, but the file's own value is {v!r}"
                )
            x = v[dim.component]
        elif dim.size is not None:
            if not isinstance(v, list) or len(set(map(float, v))) != 1:
                raise TuneError(
                    f"space {dim.path!r}: one range for a vector searches equal components, but "
                    f"the file's own value (trial 0) is {v!r}; give {{ low = [...], high = [...] }}"
                )
            x = v[0]
        else:
            x = v
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise TuneError(f"space {dim.path!r}: the file's own value {x!r} is not a number")
        if not dim.low <= x <= dim.high:
            raise TuneError(
                f"space {dim.name!r}: the file's own value {x:g} (trial 0, the configuration the "
                f"search is measured against) is outside [{dim.low:g}, {dim.high:g}]; widen the "
                "range"
            )
        out[dim.name] = int(x) if dim.kind == "int" else float(x)
    return out


def _seeds(where: str, v: Any, key: str, required: bool) -> tuple[int, ...]:
    if v is None:
        if required:
            raise TuneError(f"{where}: {key} must be a non-empty list of seeds")
        return ()
    ok = isinstance(v, list) and 0 < len(v) <= MAX_SEEDS
    ok = ok and all(not isinstance(s, bool) and isinstance(s, int) and 0 <= s < 2**63 for s in v)
    if not ok or len(set(v)) != len(v):
        raise TuneError(
            f"{where}: {key} must be a list of 1 to {MAX_SEEDS} different integers >= 0, got {v!r}"
        )
    return tuple(v)


def read(path: Path) -> Tune:
    """Read a tune file; a TuneError (one line) if it cannot be read or is wrong."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise TuneError(f"cannot read tune file {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise TuneError(f"{path} is not UTF-8 text (TOML files are UTF-8)") from None
    return loads(text, str(path), Path(path).parent)


def loads(text: str, where: str, folder: Path) -> Tune:
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TuneError(f"{where}: not valid TOML: {exc}") from None
    return parse(d, where, folder)


def parse(d: dict[str, Any], where: str, folder: Path) -> Tune:
    """A tuning from a parsed TOML table (checks its own keys; the study-shaped rest is read
    by :func:`quadmpc.sim.studies.spec.parse`)."""
    for k in NOT_IN_A_TUNING:
        if k in d:
            raise TuneError(
                f"{where}: {k!r} is a study's key; a tuning searches a [space] (its trials are "
                "counted by trials, its seeds given by seeds)"
            )
    study_table = {k: v for k, v in d.items() if k not in TUNE_KEYS}
    try:
        base = specs_mod.parse(copy.deepcopy(study_table), where, folder, _metric_names())
    except StudyError as exc:
        raise TuneError(
            str(exc).replace(
                "allowed: ", "allowed (and space, objective, seeds, heldout_seeds, trials): ", 1
            )
        ) from None
    space_d = d.get("space")
    if not isinstance(space_d, dict) or not space_d:
        raise TuneError(f"{where}: [space] must be a non-empty table of settings to search")
    declared = _declared()
    space: list[Dimension] = []
    for path, spec in space_d.items():
        if path in ("name", "base"):
            raise TuneError(f"space {path!r}: not a setting a tuning can search")
        if base.seed_path is not None and path == base.seed_path:
            raise TuneError(f"space {path!r} is the seed_path: the seeds are given by seeds")
        s = declared.get(path)
        space.extend(parse_dimension(path, spec, None if s is None else s.default))
    objective = parse_objective(d.get("objective"), numeric_metrics())
    seeds = _seeds(where, d.get("seeds"), "seeds", False)
    if seeds and base.seed_path is None:
        raise TuneError(
            f"{where}: seeds needs seed_path (where each seed is written, e.g. 'wind.seed')"
        )
    heldout = _seeds(where, d.get("heldout_seeds"), "heldout_seeds", False)
    if heldout and base.seed_path is None:
        raise TuneError(f"{where}: heldout_seeds needs seed_path")
    if set(heldout) & set(seeds):
        raise TuneError(f"{where}: heldout_seeds must not repeat a training seed")
    trials = d.get("trials", 20)
    if isinstance(trials, bool) or not isinstance(trials, int) or not 1 <= trials <= MAX_TRIALS:
        raise TuneError(f"{where}: trials must be an integer in [1, {MAX_TRIALS}], got {trials!r}")
    canon = json.dumps([d, base.digest], sort_keys=True, default=str)
    if objective.prune and len(seeds) < 2:
        objective = replace(objective, prune=False)  # nothing to prune between
    return Tune(
        name=base.name,
        base=base,
        raw=study_table,
        where=where,
        folder=Path(base.folder) if base.folder else Path.cwd(),
        space=tuple(space),
        objective=objective,
        seeds=seeds,
        heldout_seeds=heldout,
        trials=trials,
        seed=base.seed,
        digest=hashlib.sha256(canon.encode()).hexdigest(),
        source=base.source,
    )
