"""The public API behind ``quadmpc.run`` and ``quadmpc.study`` (what ``quadmpc run`` and
``quadmpc study`` call too: the command line parses its options into the same keywords).

Internal module: use the names :mod:`quadmpc` exports.
"""

from __future__ import annotations

import math
import tempfile
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

from quadmpc.errors import ConfigError, QuadmpcError, SimulationError
from quadmpc.settings import (
    Caller,
    Setting,
    by_keyword,
    declared,
    not_applied_because,
    reworded,
    run_options,
    word,
)
from quadmpc.sim.run.paths import check_out

if TYPE_CHECKING:
    import pyarrow as pa

    from quadmpc.sim.run.result import RunResult
    from quadmpc.sim.run.scenarios import Scenario
    from quadmpc.sim.run.settings import RunSettings
    from quadmpc.sim.run.validate import Plan
    from quadmpc.sim.studies.runner import Outcome
    from quadmpc.sim.studies.spec import Study

from quadmpc.sim.sky.builtin import SKY_SCENARIOS  # light: tomllib and the file names

PAPER = ("pulse", "spiral", "spiral-printed", "abrupt")
SWEEPS = ("sweep-N", "sweep-M")
SKY = SKY_SCENARIOS
"""The shared sky's built-in scenarios (:data:`quadmpc.sim.sky.builtin.SKY_SCENARIOS`)."""


def run_settings() -> tuple[Setting, ...]:
    """The declared settings of a run (:func:`quadmpc.sim.run.settings.run_settings`): the
    run options among them are :func:`run`'s keywords and ``quadmpc run``'s options."""
    from quadmpc.sim.run.settings import run_settings

    return run_settings()


# ------------------------------------------------------------------ resolving a configuration
def _source(
    scenario: Any, caller: Caller = "python"
) -> tuple[tuple[Scenario, ...], dict[str, Any], str | None]:
    """The scenarios ``scenario`` names, the ``[run]`` keys it sets and the sweep it names."""
    # imported on use, for import cost: mujoco, numpy, tomli_w
    from quadmpc.sim.run import config_file, scenarios
    from quadmpc.sim.run.scenarios import Scenario

    if isinstance(scenario, Scenario):
        return (scenario,), {}, None
    if isinstance(scenario, Mapping):
        base = scenario.get("base")  # the run's default name: the base scenario's
        stem = base if isinstance(base, str) and base in PAPER else "scenario"
        sc, base_run = config_file.from_dict(dict(scenario), "scenario table", stem)
        return (sc,), base_run, None
    if isinstance(scenario, Path) or (
        isinstance(scenario, str) and (scenario.endswith(".toml") or Path(scenario).is_file())
    ):
        try:
            sc, base_run = config_file.load(Path(scenario))
        except ConfigError as exc:  # the file's own errors name the file: keep them
            if exc.field == config_file.SOURCE:  # the file itself: --config, or scenario
                raise exc.named("--config" if caller == "cli" else "scenario") from None
            raise
        return (sc,), base_run, None
    if isinstance(scenario, str):
        if scenario in SWEEPS:
            return scenarios.sweep(scenario), {}, scenario
        if scenario in PAPER:
            return (scenarios.get(scenario),), {}, None
        if scenario in SKY:  # a built-in shared-sky scenario: its shipped TOML table
            sc, base_run = config_file.from_dict({"base": scenario}, scenario, scenario)
            return (sc,), base_run, None
        raise ConfigError(
            f"unknown scenario {scenario!r}; choose one of {', '.join(PAPER + SWEEPS + SKY)}"
        )
    raise ConfigError(
        "scenario must be a scenario name, a TOML file path, a Scenario or a dict in the TOML's "
        f"shape, got {type(scenario).__name__}"
    )


class RunPlan(NamedTuple):
    """The runs of a configuration, resolved once (:func:`plan`)."""

    scenarios: tuple[Scenario, ...]
    settings: RunSettings
    ignored: list[str]  # one line per setting of a scenario file that the runs ignore
    plans: tuple[Plan, ...]  # each scenario's Plan: vehicle, MPC settings, steps, controller


def plan(scenario: Any, given: Mapping[str, Any], caller: Caller = "python") -> RunPlan:
    """The runs of a configuration and their settings, validated, without running anything.

    Parameters
    ----------
    scenario
        A paper scenario's or sweep's name, a TOML file (a path), a ``Scenario``, or a dict in
        the TOML's shape.
    given
        The run options the caller gave, by setting key (``"mpc.tilt_margin_deg"``,
        :func:`run_settings`); None = not given. They override the file's ``[run]`` keys, the
        scenario's MPC settings and its vehicle.
    caller
        Who gave them, for the words of messages: ``"python"`` (:func:`run`'s keywords) or
        ``"cli"`` (``quadmpc run``'s options).

    Returns
    -------
    RunPlan
        ``scenarios, settings, ignored, plans``: ``ignored`` one line per setting of a scenario
        file that the run ignores (and the vehicle contract's notices), ``plans`` each
        scenario's :class:`~quadmpc.sim.run.validate.Plan`, resolved once (vehicle read, MPC
        settings and limits, step counts, the controller made), for :func:`simulate`.

    Raises
    ------
    ConfigError
        Bad input: one line naming the parameter and what it may be.
    """
    # imported on use, for import cost: mujoco, numpy, tomli_w
    from quadmpc.sim.run import naming
    from quadmpc.sim.run.config_file import make_settings
    from quadmpc.sim.run.validate import validate

    declared_ = {s.key: s for s in run_options(run_settings())}
    given = {k: v for k, v in given.items() if v is not None}
    named = [declared_[k] for k in given]

    def worded(exc: QuadmpcError) -> Exception:
        """A configuration error about a setting the caller gave, in the caller's words."""
        if isinstance(exc, ConfigError):
            return reworded(exc, named, caller)
        return exc

    todo, base_run, swept_name = _source(scenario, caller)
    swept = {"sweep-N": "mpc.N", "sweep-M": "mpc.M"}.get(swept_name or "")
    if swept is not None and swept in given:
        s = declared_[swept]
        raise ConfigError(
            f"{word(s, caller)}: {swept_name} sweeps {s.name} itself; give only the other"
        )
    by_owner: dict[str, dict[str, Any]] = {"run": {}, "mpc": {}, "vehicle": {}}
    for key, v in given.items():
        by_owner[declared_[key].owner][declared_[key].name] = v
    vehicle = by_owner["vehicle"].pop("model", None)
    if vehicle is not None:
        todo = tuple(
            _with_vehicle(s, vehicle, word(declared_["vehicle.model"], caller)) for s in todo
        )
    try:
        settings = make_settings(dict(base_run) | by_owner["run"])
    except QuadmpcError as exc:
        raise worded(exc) from None
    for s in named:  # an option of another controller is refused before its value is checked
        why = not_applied_because(s, settings.controller)
        if why is not None:
            raise ConfigError(f"{word(s, caller)} does not apply to {why}; leave it out")
    try:
        if by_owner["mpc"]:
            todo = tuple(s.with_mpc(**by_owner["mpc"]) for s in todo)
    except QuadmpcError as exc:
        raise worded(exc) from None
    for s in named:  # a run option that does not apply is refused: it would have no effect
        for sc in todo:
            why = not_applied_because(s, settings.controller, sc.mpc.constraint)
            if why is not None:
                raise ConfigError(f"{word(s, caller)} does not apply to {why}; leave it out")
    if swept is not None and settings.controller not in ("mpc", "codegen"):
        raise ConfigError(
            f"{swept_name} sweeps the MPC's horizon {declared_[swept].name}, which controller "
            f"{settings.controller} does not have (its runs would all be the same); run pulse "
            "instead"
        )
    plans = []
    for s in todo:  # every configuration checked before anything runs, resolved once
        try:
            plans.append(validate(s, settings))
        except QuadmpcError as exc:
            if isinstance(exc, SimulationError):
                raise
            raise worded(exc) from None
    mpc_ctrl = settings.controller in ("mpc", "codegen")
    where = "the cone" if mpc_ctrl else f"controller {settings.controller}"
    lines: dict[str, str] = {}
    for s in todo:
        for key, value in naming.not_applicable(s.mpc, settings):
            value = list(value) if isinstance(value, tuple) else value
            lines[key] = f"{key} = {value!r} does not apply to {where}: ignored"
    notices = dict.fromkeys(line for p in plans for line in p.vehicle.notices)
    return RunPlan(todo, settings, list(lines.values()) + list(notices), tuple(plans))


def _with_vehicle(sc: Scenario, model: str, word: str) -> Scenario:
    """The scenario flown on vehicle ``model`` (a built-in's name or an MJCF file; replaces
    the scenario's ``[vehicle] model``); an error about it names it ``word``."""
    from dataclasses import replace

    try:
        v = replace(sc.conditions.vehicle, model=model)
    except ConfigError as exc:
        raise (exc.named(word) if exc.field == "vehicle.model" else exc) from None
    return replace(sc, conditions=replace(sc.conditions, vehicle=v))


def _given(settings: Mapping[str, Any]) -> dict[str, Any]:
    """:func:`run`'s keywords by setting key; an unknown keyword is a ConfigError listing them."""
    keywords = by_keyword(run_settings())
    unknown = sorted(set(settings) - set(keywords))
    if unknown:
        raise ConfigError(
            f"run() got an unknown setting {unknown[0]!r}; the settings are " + ", ".join(keywords)
        )
    return {keywords[k].key: v for k, v in settings.items()}


def _as_config_error(exc: QuadmpcError) -> QuadmpcError:
    """Bad input as the one documented class, ConfigError (the same message, the same field);
    a SimulationError (a run that could not go on) stays what it is."""
    if isinstance(exc, ConfigError | SimulationError):
        return exc
    return ConfigError(
        exc.detail,
        field=exc.field,
        owner=exc.owner,
        index=exc.index,
        value=exc.value,
        allowed=exc.allowed,
        name=exc.name,
    )


def _as_keyword(exc: QuadmpcError) -> QuadmpcError:
    """A study's option error as :func:`study`'s keyword names it: a field of
    :class:`~quadmpc.sim.studies.options.StudyOptions` by its declared keyword (``run_timeout``);
    an error whose field is still the command's option (``--resume``, from the study's store),
    by that option's name."""
    # imported on use, for import cost: the studies' package
    from quadmpc.sim.studies.options import StudyOptions

    if isinstance(exc, SimulationError):
        return exc
    if exc.owner == "study":
        return reworded(exc, declared(StudyOptions), "python")
    field = exc.field
    if field is None or not field.startswith("--"):
        return exc
    return exc.named(field[2:].replace("-", "_"))


def study_keywords(opts: Any) -> dict[str, Any]:
    """The keywords of :func:`carry_out` (the study runner's) from a
    :class:`~quadmpc.sim.studies.options.StudyOptions`: every declared option but ``out``."""
    return {s.name: getattr(opts, s.name) for s in declared(type(opts)) if s.name != "out"}


# ------------------------------------------------------------------ one run
class Result:
    """One finished run: its metrics, time series and status, and the files the CLI writes.

    ``quadmpc.run`` returns it; a run that diverged or whose controller failed is a Result too
    (``status`` says so), never an exception.

    Attributes
    ----------
    raw : RunResult
        The simulator's own arrays (MPC-rate and 1 kHz signals); internal in shape.
    """

    def __init__(self, raw: RunResult) -> None:
        self.raw = raw
        self._metrics: dict[str, Any] | None = None

    @property
    def name(self) -> str:
        """The run's name, that of its folder:
        ``<scenario>[-<tags>]-<mode>[-preview][-<controller>][-<inner>]``."""
        return self.raw.name

    @property
    def status(self) -> Literal["ok", "diverged", "error"]:
        """``"ok"``; ``"diverged"`` (the vehicle did: ``metrics['diverged_at_s']`` and
        ``metrics['diverged_cause']`` say when and why); ``"error"`` (the controller raised or
        gave a bad command: ``metrics['error']``). The series end where the run ended."""
        return self.raw.status  # type: ignore[return-value]

    @property
    def ok(self) -> bool:
        """Whether the run went to its end (``status == "ok"``)."""
        return self.status == "ok"

    @property
    def metrics(self) -> dict[str, Any]:
        """What ``metrics.json`` holds, as a dict (SI units, angles in degrees, None where a
        value is undefined): e.g. ``rms_error_settled_m`` [m], ``max_tilt_act_deg``,
        ``violations_act`` (``count``, worst sizes), ``solver_failures``, ``steps``."""
        if self._metrics is None:
            # imported on use, for import cost: mujoco, numpy, tomli_w
            from quadmpc.sim.output.folders import strict_json
            from quadmpc.sim.run.metrics import compute

            self._metrics = strict_json(compute(self.raw))
        return self._metrics

    @property
    def timeseries(self) -> pa.Table:
        """The columns of ``timeseries.csv`` (one row per MPC step) as an Arrow table; call
        ``.to_pandas()`` on it for a DataFrame (needs pandas)."""
        # imported on use, for import cost: mujoco, pyarrow, numpy, tomli_w
        import pyarrow as pa

        from quadmpc.sim.output.folders import CSV_COLUMNS, mpc_rate_table

        table = mpc_rate_table(self.raw)
        return pa.table({c: table[c] for c in CSV_COLUMNS})

    def save(self, out: Path | str = "results", plot: bool = False) -> Path:
        """Write the run's folder ``out/<name>/`` (timeseries.csv, metrics.json, config.toml;
        with ``plot`` the figures), as ``quadmpc run --out OUT`` does; returns the folder.

        The folder is written under a temporary name and renamed into place when complete: an
        earlier folder of the same name is replaced only then. OSError if it cannot be written.
        """
        # imported on use, for import cost: mujoco, numpy, tomli_w
        from quadmpc.sim.output.folders import remove_stale_temps, write_run

        out = check_out(out, "out")  # a folder or nothing yet; not a file, not a loop of links
        remove_stale_temps(out)

        def extras(folder: Path) -> None:
            if plot:
                # imported on use, for import cost: mujoco, matplotlib, numpy
                from quadmpc.sim.output.figures import run_figures

                run_figures(self.raw, folder / "figures")

        folder, _ = write_run(self.raw, out, extras=extras, metrics=self.metrics)
        return folder

    def record(self, path: Path | str) -> Path:
        """Save a Rerun recording of the run to ``path`` (``.rrd``), as ``--record`` does;
        returns the path. An earlier file there is replaced only by a complete one."""
        # imported on use, for import cost: mujoco, rerun, pyarrow, numpy
        from quadmpc.sim.output import recorder

        path = Path(path)
        if path.suffix != ".rrd":
            raise ConfigError(f"record: the file must end in .rrd, got {path}")
        return recorder.record(self.raw, path)

    def __repr__(self) -> str:
        rms = self.metrics["rms_error_settled_m"]
        rms_text = "n/a" if rms is None else f"{rms * 100:.2f} cm"
        return f"<quadmpc.Result {self.name}: {self.status}, rms after settle {rms_text}>"


def simulate(
    scenario: Scenario,
    settings: RunSettings,
    observer: Callable[[Any], None] | None = None,
    plan: Plan | None = None,
) -> Result:
    """Run one resolved configuration (from :func:`plan`, whose ``plans`` item for it is
    ``plan``: the run then resolves nothing again); ``observer`` gets every MPC sample."""
    # imported on use, for import cost: mujoco, numpy
    from quadmpc.sim.run.cascade import run as cascade_run

    return Result(cascade_run(scenario, settings, observer=observer, plan=plan))


def resolve_one(scenario: Any, settings: Mapping[str, Any]) -> tuple[Scenario, RunSettings, Plan]:
    """:func:`plan` for one run from :func:`run`'s arguments: its scenario, settings and
    :class:`~quadmpc.sim.run.validate.Plan`; the file's ignored settings are warnings;
    ConfigError for bad input and for a sweep (many runs)."""
    try:
        todo, resolved, ignored, plans = plan(scenario, _given(settings))
    except QuadmpcError as exc:
        raise _as_config_error(exc) from None
    if len(todo) > 1:
        raise ConfigError(
            f"{scenario} is a sweep of {len(todo)} runs; run pulse with N= or M= for one of "
            "them, or quadmpc.study for many"
        )
    for line in ignored:
        warnings.warn(line, stacklevel=3)
    return todo[0], resolved, plans[0]


def run(scenario: Any, **settings: Any) -> Result:
    """Run one scenario and return its :class:`Result` (no files are written).

    Parameters
    ----------
    scenario : str, Path, Scenario or dict
        A paper scenario's name (``"pulse"``, ``"spiral"``, ``"spiral-printed"``,
        ``"abrupt"``), a TOML scenario file, a ``Scenario``, or a dict in the TOML file's
        shape (e.g. ``{"base": "pulse", "duration": 5.0, "run": {"mode": "ideal"}}``).
    **settings
        ``quadmpc run``'s options under the same names: ``mode`` ("ideal" | "full"),
        ``preview`` (bool), ``N``, ``M`` (horizons), ``solver`` ("piqp" | "daqp"),
        ``constraint`` ("pyramid" | "circumscribed" | "cone"), ``facets``, ``tilt_margin``
        [deg], ``controller`` ("mpc", "px4", "se3" or "package.module:factory"),
        ``px4_rate`` [Hz], ``px4_feedforward`` (bool), ``rotor_lag`` [s], ``vehicle`` (a
        built-in vehicle's name or an MJCF file). They override the file's ``[run]`` keys,
        the scenario's ``[mpc]`` and its ``[vehicle] model``.

    Returns
    -------
    Result
        ``.metrics``, ``.timeseries``, ``.status``, ``.save(out)``, ``.record(path)``.

    Raises
    ------
    ConfigError
        Bad input, before anything runs; the message is one line naming the parameter and its
        allowed range. A run that diverges is not an error: its ``status`` is "diverged".
    """
    sc, resolved, p = resolve_one(scenario, settings)
    return simulate(sc, resolved, plan=p)


# ------------------------------------------------------------------ studies
def load_study(study: Any) -> Study:
    """A study from a built-in name, a study file (path) or a dict in the study file's shape
    (a loaded ``Study`` as it is); ConfigError for bad input."""
    try:
        return _load_study(study)
    except QuadmpcError as exc:
        raise _as_config_error(exc) from None


def _load_study(study: Any) -> Study:
    # imported on use, for import cost: pyarrow, numpy
    from quadmpc.sim.studies import runner, spec

    if isinstance(study, spec.Study):
        return study
    if isinstance(study, Mapping):
        # imported on use, for import cost: tomli_w
        import tomli_w

        try:
            text = tomli_w.dumps(dict(study))
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"study table: not TOML data: {exc}") from None
        return spec.loads(text, "study table", Path.cwd(), set(runner.metric_names()))
    if isinstance(study, str | Path):
        return runner.load(str(study))
    raise ConfigError(
        "study must be a built-in study's name, a study file or a dict in its shape, got "
        f"{type(study).__name__}"
    )


def carry_out(study: Study, out: Path | str, **options: Any) -> Outcome:
    """Carry out a loaded study into ``out/<name>/`` (``quadmpc study``'s path too)."""
    # imported on use, for import cost: pyarrow, numpy
    from quadmpc.sim.studies import runner

    return runner.run(study, Path(out), **options)


NOT_METRICS = ("index", "point", "draw", "seed", "status", "error", "run_wall_s")
"""Columns of runs.parquet that are not metrics (besides the factors)."""


@dataclass(frozen=True)
class StudyResult:
    """A finished study: its table of runs and where its files are.

    Attributes
    ----------
    name : str
        The study's name (its folder's).
    table : pyarrow.Table
        ``runs.parquet``: one row per run, ``index``, ``status``, ``error``, the factors and
        one column per metric (``.to_pandas()`` for a DataFrame).
    folder : Path or None
        ``<out>/<name>/`` (runs.parquet, summary.md, figures/), or None when no ``out`` was
        given (the files were written to a temporary folder, since removed).
    total, ran, failed : int
        Runs in the study, run now, and not finished (error, diverged, killed, timeout).
    factors : tuple of str
        The columns that are the study's factors (its grid and random paths).
    """

    name: str
    table: pa.Table
    folder: Path | None
    total: int
    ran: int
    failed: int
    wall_s: float = field(default=math.nan)
    factors: tuple[str, ...] = ()

    def metric(self, name: str, finished_only: bool = True) -> list[float]:
        """The values of metric ``name`` (``rms_error_settled_m``, ...) over the runs, in run
        order; only the finished runs (status ok or solver_failures) unless told otherwise; a
        run without a value is left out. ConfigError for a metric the table does not have."""
        # imported on use, for import cost: numpy
        from quadmpc.sim.studies.summary import FINISHED

        col = name
        if col in NOT_METRICS or col in self.factors or col not in self.table.column_names:
            have = [
                c
                for c in self.table.column_names
                if c not in NOT_METRICS and c not in self.factors and c != "steps"
            ]
            raise ConfigError(
                f"metric {name!r} is not in the study's table; it has {', '.join(have)}"
            )
        rows = self.table.select(["status", col]).to_pylist()
        return [
            float(r[col])
            for r in rows
            if r[col] is not None and (not finished_only or r["status"] in FINISHED)
        ]

    def __repr__(self) -> str:
        return f"<quadmpc.StudyResult {self.name}: {self.total} runs, {self.failed} failed>"


def study(
    study: Any,
    out: Path | str | None = None,
    *,
    engine: str = "local",
    jobs: int | None = None,
    resume: bool = False,
    keep_runs: bool = False,
    record: bool = False,
    run_timeout: float | None = None,
    address: str | None = None,
) -> StudyResult:
    """Carry out a study and return its :class:`StudyResult`, as ``quadmpc study`` does.

    Parameters
    ----------
    study : str, Path or dict
        A built-in study's name (``quadmpc study list``), a study file, or a dict in the study
        file's shape.
    out : path or None
        Write ``out/<name>/`` (as ``--out``); None: a temporary folder, removed afterwards (the
        table is kept in memory).
    engine, jobs, resume, keep_runs, record, run_timeout, address
        ``quadmpc study``'s options of the same names.

    Raises
    ------
    ConfigError
        Bad input (a study file's error, an option out of range), before any run. A run that
        fails is a row of the table, not an exception.
    """
    # imported on use, for import cost: pyarrow
    import pyarrow.parquet as pq

    # imported on use, for import cost: the studies' package
    from quadmpc.sim.studies.options import StudyOptions

    given = dict(
        out=out,
        engine=engine,
        jobs=jobs,
        address=address,
        resume=resume,
        keep_runs=keep_runs,
        record=record,
        run_timeout=run_timeout,
    )
    try:  # the options' one check (their declarations), before the study is read
        opts = StudyOptions(**given)
    except QuadmpcError as exc:
        raise _as_keyword(_as_config_error(exc)) from None
    st = load_study(study)
    options = study_keywords(opts)
    try:
        if out is None:
            with tempfile.TemporaryDirectory(prefix="quadmpc-study-") as tmp:
                res = carry_out(st, tmp, **options)
                table = pq.read_table(res.folder / "runs.parquet")
            folder = None
        else:
            res = carry_out(st, out, **options)
            table = pq.read_table(res.folder / "runs.parquet")
            folder = res.folder
    except QuadmpcError as exc:
        raise _as_keyword(_as_config_error(exc)) from None
    return StudyResult(
        name=st.name,
        table=table,
        folder=folder,
        total=res.total,
        ran=res.ran,
        failed=res.failed,
        wall_s=res.wall_s,
        factors=tuple(
            c for c in table.column_names if c.split("[", 1)[0] in set(st.grid) | set(st.random)
        ),
    )


# ------------------------------------------------------------------ tunings
@dataclass(frozen=True)
class TuneResult:
    """A finished tuning: where its files are and its best trial.

    Attributes
    ----------
    name : str
        The tuning's name (its folder's).
    folder : Path
        ``<out>/<name>/``: tune.db, trials.csv, best.toml, report.md, result.json, figures/.
    trials, ran, failed, pruned : int
        Trials in the tuning (trial 0 the file's own configuration), run now, failed, pruned.
    best : dict or None
        The best trial (result.json's ``best``: number, params, values, ...); None when no
        complete trial meets the constraints.
    result : dict
        result.json: the best and the paper's trial, the gain, the held-out re-flight.
    """

    name: str
    folder: Path
    trials: int
    ran: int
    failed: int
    pruned: int
    best: dict[str, Any] | None
    result: dict[str, Any]
    wall_s: float = field(default=math.nan)
    workers: int = 1

    def __repr__(self) -> str:
        return f"<quadmpc.TuneResult {self.name}: {self.trials} trials, {self.failed} failed>"


def tune(
    tune: Any,
    out: Path | str = "results",
    *,
    engine: str = "local",
    jobs: int | None = None,
    address: str | None = None,
    resume: bool = False,
    storage: str | None = None,
    trials: int | None = None,
    stream: Any = None,
) -> TuneResult:
    """Carry out a tuning (a tune file, or a dict in its shape) as ``quadmpc tune`` does.

    Parameters
    ----------
    tune : str, Path or dict
        A tune file (docs/tune.md), or a dict in its shape (relative paths from the working
        folder).
    out : path
        Write ``out/<name>/`` (as ``--out``).
    engine, jobs, address, resume, storage, trials
        ``quadmpc tune``'s options of the same names.

    Raises
    ------
    ConfigError
        Bad input (the tune file, a space value that cannot run, an option out of range),
        before any trial. A trial that fails is a FAIL trial, not an exception.
    """
    import json

    # imported on use, for import cost: optuna, pyarrow, mujoco
    from quadmpc.sim.studies import tuner, tuning

    try:
        if isinstance(tune, Mapping):
            tn = tuning.parse(dict(tune), "tune table", Path.cwd())
        elif isinstance(tune, str | Path):
            tn = tuning.read(Path(tune))
        else:
            raise ConfigError(
                f"tune must be a tune file or a dict in its shape, got {type(tune).__name__}"
            )
        res = tuner.run(
            tn,
            Path(out),
            engine=engine,
            jobs=jobs,
            address=address,
            resume=resume,
            storage=storage,
            trials=trials,
            stream=stream,
        )
    except QuadmpcError as exc:
        raise _as_config_error(exc) from None
    result = json.loads((res.folder / "result.json").read_text(encoding="utf-8"))
    return TuneResult(
        name=tn.name,
        folder=res.folder,
        trials=res.trials,
        ran=res.ran,
        failed=res.failed,
        pruned=res.pruned,
        best=result.get("best"),
        result=result,
        wall_s=res.wall_s,
        workers=res.workers,
    )
