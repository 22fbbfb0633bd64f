"""Carry out a tuning: Optuna asks for trials in batches, the study engines fly them.

Each trial is a small study (:meth:`~quadmpc.sim.studies.tuning.Tune.trial_study`: one run per
training seed), expanded and validated by the study reader and flown by the study engines
(``serial``, ``local``, ``ray``: :mod:`.engine`, :mod:`.ray_engine`). Optuna only chooses
values and keeps the record, in a real database (``<out>/<name>/tune.db``, SQLite, by default;
any URL Optuna takes with ``storage``).

Reproducible across a kill: trials are asked in batches of ``jobs``; batch ``b``'s sampler is
a fresh ``TPESampler`` seeded from ``SeedSequence([seed, b])``, which sees the trials of the
batches before (Optuna's ask/tell). A batch's results are first written as one study attribute
(``batch:<b>``, one write), then told trial by trial; on ``resume`` a trial left RUNNING whose
batch was written is told from that record, any other is marked FAIL ("abandoned") and its
batch is asked again with the same seed, so that the completed trials after a kill and a
resume are those of an uninterrupted tuning.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from quadmpc.errors import QuadmpcError, Terminated
from quadmpc.sim.run.paths import check_out
from quadmpc.sim.studies import engine as engines
from quadmpc.sim.studies import ray_engine, runner, tune_report
from quadmpc.sim.studies import spec as specs_mod
from quadmpc.sim.studies.options import StudyOptions, about, option_error
from quadmpc.sim.studies.summary import FINISHED
from quadmpc.sim.studies.tune_report import BATCH_KEY, _counted, _records
from quadmpc.sim.studies.tuning import REPORT_METRICS, Tune, TuneError, _optuna, per_seed

META = "tune.json"


def batch_seed(seed: int, batch: int) -> int:
    """The sampler's seed of batch ``batch`` (a 32-bit integer from ``SeedSequence``)."""
    return int(np.random.SeedSequence([seed, batch]).generate_state(1, dtype=np.uint32)[0])


def make_sampler(tune: Tune, batch: int) -> Any:
    """Batch ``batch``'s sampler: multivariate TPE (its multi-objective form for two values),
    seeded from (seed, batch). It reads each trial's constraints from the trial (Optuna 5's
    ``constraints:<i>`` system attributes, which :func:`_tell` sets), so it needs no
    ``constraints_func``."""
    optuna = _optuna()
    return optuna.samplers.TPESampler(
        seed=batch_seed(tune.seed, batch),
        multivariate=True,
        constant_liar=True,  # the trials of a batch see each other as running
        n_startup_trials=min(10, max(2, tune.trials // 5)),
    )


def make_pruner(tune: Tune) -> Any:
    """MedianPruner between seeds where the objective allows it (else none)."""
    optuna = _optuna()
    if tune.objective.prunable and tune.runs_per_trial > 1:
        return optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=0)
    return optuna.pruners.NopPruner()


# --------------------------------------------------------------------------- checks
def check(tune: Tune) -> None:
    """Every space value against the file's own configuration, before any trial: each bound
    and each choice alone (the other settings the file's), on the first training seed, and
    the file's own configuration on every seed. A value that fails so, but runs with one other
    searched setting at one of its bounds or choices (N = 8 against the file's M = 10, but
    with M = 5), is kept: such trials are FAIL trials. A TuneError (one line) names the first
    that runs with none; a searched setting that applies to none of them (an MPC option when
    the file flies PX4) too."""
    first = tune.seeds[:1]
    checked: list[specs_mod.RunSpec] = []

    def expand(params: dict[str, Any] | None, seeds: tuple[int, ...], what: str) -> None:
        try:
            st = tune.trial_study(params, seeds, "check")
            checked.extend(specs_mod.expand(st))
        except specs_mod.StudyError as exc:
            msg = str(exc)
            msg = msg.split(": ", 2)[-1] if msg.startswith("study ") else msg
            raise TuneError(f"tune {tune.name}: {what}: {msg}") from None

    expand(None, tuple(tune.seeds) + tuple(tune.heldout_seeds), "the file's own configuration")
    paper: dict[str, Any] = {}
    for vector in (False, True):  # a vector's component with the others at trial 0's values
        if vector:
            paper = tune.paper_params()
        for dim in tune.space:
            if (dim.component is not None) != vector:
                continue
            for v in dim.candidates():
                text = specs_mod.value_text(v) if not isinstance(v, str) else v
                try:
                    expand({**paper, dim.name: v}, first, f"space {dim.name!r} = {text}")
                except TuneError as exc:
                    if not _runs_with_another(tune, paper, dim, v, first, expand):
                        others = _scalar_others(tune, dim)
                        if not others or vector:
                            raise
                        raise TuneError(
                            f"{exc} (with the file's other values, and with each bound of "
                            f"{', '.join(repr(o.name) for o in others)} too)"
                        ) from None
    tune.paper_params()  # trial 0's values: in the ranges
    grid = {d.path: [0, 1] for d in tune.space}
    probe = replace(tune.base, name=f"tune {tune.name}", grid=grid)
    try:
        specs_mod._check_factors_apply(probe, checked)
    except specs_mod.StudyError as exc:
        raise TuneError(
            str(exc).replace("study tune ", "tune ").replace("factor ", "space ")
        ) from None


def _scalar_others(tune: Tune, dim: Any) -> list[Any]:
    """The searched settings other than ``dim`` that are not a vector's component."""
    return [o for o in tune.space if o.name != dim.name and o.component is None]


def _runs_with_another(
    tune: Tune,
    paper: dict[str, Any],
    dim: Any,
    v: Any,
    seeds: tuple[int, ...],
    expand: Callable[..., None],
) -> bool:
    """Whether ``dim = v`` runs with one other (scalar) searched setting at one of its
    candidates."""
    for other in _scalar_others(tune, dim):
        for w in other.candidates():
            try:
                expand({**paper, dim.name: v, other.name: w}, seeds, "")
            except TuneError:
                continue
            return True
    return False


# --------------------------------------------------------------------------- the folder
@dataclass
class TuneOutcome:
    """What a tuning did."""

    folder: Path
    trials: int
    ran: int
    failed: int
    pruned: int
    wall_s: float
    best: dict[str, Any]
    workers: int


def _prepare(folder: Path, tune: Tune, resume: bool) -> None:
    if not folder.exists():
        return
    if not folder.is_dir():
        raise QuadmpcError(f": {folder} exists and is not a folder", **about("out"))
    meta = folder / META
    if not meta.exists():
        if any(not runner._bookkeeping(e) for e in folder.iterdir()):
            raise QuadmpcError(
                f"{folder} exists and is not a tuning's folder (no {META}); nothing was changed"
            )
        return
    if not resume:
        raise QuadmpcError(
            f"{folder} already holds the tuning {tune.name!r}; give --resume to continue it, "
            "or another --out (nothing was changed)"
        )
    try:
        old = json.loads(meta.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise QuadmpcError(f": cannot read {meta}: {exc}", **about("resume")) from None
    if not isinstance(old, dict) or old.get("digest") != tune.digest:
        raise QuadmpcError(
            f": the tune file (or the scenario or files it names) changed since {folder} was "
            "started (its digest differs); resume only with the same files, or use another "
            "--out (nothing was changed)",
            **about("resume"),
        )


def default_storage(folder: Path) -> str:
    """The tuning's database: SQLite in its folder."""
    return f"sqlite:///{folder.resolve() / 'tune.db'}"


# --------------------------------------------------------------------------- flying
def _fly(
    specs: list[specs_mod.RunSpec], engine: str, jobs: int | None, address: str | None
) -> list[dict[str, Any]]:
    """Rows of ``specs`` (numbered 0..n-1) flown on ``engine``, in order."""
    if not specs:
        return []
    fn = runner._engine(engine)
    gen = fn(specs, jobs=jobs, address=address, run_steps=engines.physics_steps(specs[0]))
    rows: dict[int, dict[str, Any]] = {}
    try:
        for batch in gen:
            for r in batch:
                rows[r["index"]] = r
    finally:
        gen.close()
    return [rows[i] for i in range(len(specs))]


@dataclass
class _Slot:
    """One trial of a batch while it is flown."""

    trial: Any
    params: dict[str, Any] | None  # None: the file's own configuration (trial 0)
    specs: list[specs_mod.RunSpec]
    error: str = ""
    rows: list[dict[str, Any]] | None = None
    pruned: bool = False
    period_s: float = math.nan


def _seed_label(tune: Tune, k: int) -> str:
    return f"seed {tune.seeds[k]}" if tune.seeds else "run"


def _row_failure(tune: Tune, k: int, row: dict[str, Any]) -> str:
    if row["status"] in FINISHED:
        return ""
    return f"{_seed_label(tune, k)}: {row['status']}: {row.get('error') or ''}".strip()


def _evaluate(
    tune: Tune, slots: list[_Slot], engine: str, jobs: int | None, address: str | None
) -> None:
    """Fly the slots' runs: seed by seed where trials may be pruned (the pruner is asked after
    each seed, in slot order), else all at once."""
    live = [s for s in slots if not s.error]
    for s in live:
        s.rows = []
    stages = range(tune.runs_per_trial) if tune.objective.prunable else [None]
    for k in stages:
        todo = [s for s in live if not s.error and not s.pruned]
        specs, owners = [], []
        for s in todo:
            mine = s.specs if k is None else [s.specs[k]]
            for sp in mine:
                specs.append(replace(sp, index=len(specs)))
                owners.append(s)
        rows = _fly(specs, engine, jobs, address)
        for s, r in zip(owners, rows, strict=True):
            assert s.rows is not None
            s.rows.append(r)
        if k is None:
            break
        for s in todo:
            assert s.rows is not None
            bad = _row_failure(tune, k, s.rows[-1])
            if bad:
                s.error = bad
                continue
            vals = per_seed(s.rows, tune.objective.used)
            value = tune.objective.values(vals)[0]
            s.trial.report(value, k)
            if k < tune.runs_per_trial - 1 and s.trial.should_prune():
                s.pruned = True


def _result(tune: Tune, s: _Slot) -> dict[str, Any]:
    """A slot's record: state, values, intermediate values and user attributes."""
    attrs: dict[str, Any] = {"period_s": s.period_s}
    seeds_rows = []
    for k, r in enumerate(s.rows or []):
        item = {"seed": tune.seeds[k] if tune.seeds else None, "status": r["status"]}
        item["error"] = r.get("error") or ""
        for m in dict.fromkeys([*REPORT_METRICS, *tune.objective.used]):
            v = r.get(f"metric.{m}")
            item[m] = None if v is None or (isinstance(v, float) and not math.isfinite(v)) else v
        seeds_rows.append(item)
    attrs["runs"] = seeds_rows
    error = s.error
    if not error and s.rows is not None:
        for k, r in enumerate(s.rows):
            error = error or _row_failure(tune, k, r)
    values = None
    state = "FAIL"
    if not error and s.rows is not None:
        vals = per_seed(s.rows, tune.objective.used)
        values = tune.objective.values(vals)
        attrs["constraints"] = tune.objective.constraint_values(vals, s.period_s)
        if s.pruned:
            state = "PRUNED"
        elif all(math.isfinite(v) for v in values):
            state = "COMPLETE"
        else:
            error = "a value is not finite (a metric is missing in a run)"
            values = None
    attrs["error"] = error
    if tune.objective.constraints and "constraints" not in attrs:
        attrs["constraints"] = [math.inf] * len(tune.objective.constraints)
    return {"state": state, "values": values, "attrs": attrs}


def _tell(study: Any, number: int, rec: dict[str, Any]) -> None:
    optuna = _optuna()
    TrialState = optuna.trial.TrialState
    trial_id = study._storage.get_trial_id_from_study_id_trial_number(study._study_id, number)
    # one write: the trial's result (SQLite commits each write: a kill between them is likely)
    study._storage.set_trial_user_attr(trial_id, "result", _jsonable(rec["attrs"]))
    state = getattr(TrialState, rec["state"])
    if state != TrialState.FAIL:  # what the sampler reads: <= 0 feasible
        have = study._storage.get_trial_system_attrs(trial_id)
        for i, c in enumerate(rec["attrs"].get("constraints") or []):
            if f"constraints:{i}" not in have:
                v = math.inf if c is None else float(c)
                study._storage.set_trial_system_attr(trial_id, f"constraints:{i}", v)
    if state == TrialState.COMPLETE:
        study.tell(number, values=rec["values"])
    else:
        study.tell(number, state=state)


def _jsonable(v: Any) -> Any:
    """Values as JSON keeps them (inf/nan as strings would be lost: None)."""
    return json.loads(json.dumps(v, default=float, allow_nan=True).replace("NaN", "null"))


def recover(study: Any) -> int:
    """Trials left RUNNING by a stopped process: told from their batch's record when it was
    written, else marked FAIL ("abandoned"). Returns how many were abandoned."""
    optuna = _optuna()
    TrialState = optuna.trial.TrialState
    records = _records(study)
    abandoned = 0
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        rec = records.get(t.user_attrs.get("batch", -1), {}).get(str(t.number))
        if rec is not None:
            _tell(study, t.number, rec)
            continue
        study._storage.set_trial_user_attr(
            t._trial_id,
            "error",
            "abandoned: the tuning stopped before its batch finished (the batch was asked again)",
        )
        study._storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
        abandoned += 1
    return abandoned


def _open(tune: Tune, storage: str, resume: bool) -> Any:
    optuna = _optuna()
    try:
        return optuna.create_study(
            storage=storage,
            study_name=tune.name,
            directions=list(tune.objective.directions),
            sampler=make_sampler(tune, 0),
            pruner=make_pruner(tune),
            load_if_exists=resume,
        )
    except optuna.exceptions.DuplicatedStudyError:
        raise QuadmpcError(
            f"the storage {storage} already holds a tuning named {tune.name!r}; give --resume "
            "to continue it, or another name (nothing was changed)"
        ) from None
    except Exception as exc:  # SQLAlchemy's errors (no such dialect, driver, database)
        raise storage_error(storage, exc) from None


def storage_error(url: str, exc: BaseException) -> QuadmpcError:
    """``--storage``: the URL cannot be opened (one line, exit 2)."""
    why = " ".join(str(exc).split()) or type(exc).__name__
    return QuadmpcError(f"--storage: cannot open {url}: {why}")


def check_storage(url: str) -> None:
    """Open ``url`` as Optuna's storage once, before anything is written; a QuadmpcError."""
    optuna = _optuna()
    try:
        optuna.storages.get_storage(url)
    except Exception as exc:
        raise storage_error(url, exc) from None


def _ask(study: Any, tune: Tune, batch: int, n: int, paper: dict[str, Any]) -> list[Any]:
    optuna = _optuna()
    study.sampler = make_sampler(tune, batch)
    if batch == 0 and not study.get_trials(
        deepcopy=False, states=(optuna.trial.TrialState.WAITING,)
    ):
        study.enqueue_trial(paper, user_attrs={"paper": True})
    out = []
    for slot in range(n):
        t = study.ask()
        for dim in tune.space:
            dist = dim.distribution()
            if dim.kind == "int":
                t.suggest_int(dim.name, dist.low, dist.high, log=dist.log, step=dist.step)
            elif dim.kind == "float":
                t.suggest_float(dim.name, dist.low, dist.high, log=dist.log, step=dist.step)
            else:
                t.suggest_categorical(dim.name, list(dist.choices))
        t.set_user_attr("batch", batch)
        t.set_user_attr("slot", slot)
        out.append(t)
    return out


_DEFER_MAX = 100
"""Most times in a row a signal that lands in a storage call is sent again (50 ms apart: 5 s)."""


@contextlib.contextmanager
def _signals_outside_fork_hooks() -> Any:
    """Ctrl-C and SIGTERM raise where they land, as the study's do, except inside the fork
    hooks of ``logging`` and ``threading`` (which every batch's worker processes run) and in a
    finalizer (``__del__``, e.g. a worker's pipe being collected): an exception raised there is
    printed and lost ("Exception ignored in ..."), so the signal is sent again 50 ms later; and
    where else Python drops the raise (a weakref callback: it hands the exception to
    ``sys.unraisablehook``), the hook sends it again the same way. Nor inside a call to the
    storage (SQLAlchemy anywhere on the stack): raised there, SQLAlchemy invalidates the
    connection and then logs its failure to close the cursor, a traceback on stderr; so it is
    sent again 50 ms later too, at most :data:`_DEFER_MAX` times in a row (a storage call that
    hangs still ends on the signal)."""
    import logging
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    hooks = {os.path.realpath(logging.__file__), os.path.realpath(threading.__file__)}
    olds: dict[int, Any] = {}
    deferred = [0]

    def in_storage(frame: Any) -> bool:
        while frame is not None:
            if frame.f_globals.get("__name__", "").startswith("sqlalchemy."):
                return True
            frame = frame.f_back
        return False

    def make(signum: int, old: Any) -> Callable[[int, Any], None]:
        def handler(sig: int, frame: Any) -> None:
            lost = frame is not None and (
                frame.f_code.co_name == "__del__"  # a finalizer: Python prints and drops it
                or os.path.realpath(frame.f_code.co_filename) in hooks
            )
            if not lost and deferred[0] < _DEFER_MAX and in_storage(frame):
                deferred[0] += 1
                lost = True
            if lost:
                t = threading.Timer(0.05, os.kill, (os.getpid(), sig))
                t.daemon = True
                t.start()
                return
            deferred[0] = 0
            if callable(old):
                old(sig, frame)
            elif sig == signal.SIGINT:
                raise KeyboardInterrupt

        return handler

    for signum in (signal.SIGINT, getattr(signal, "SIGTERM", None)):
        if signum is None:
            continue
        old = signal.getsignal(signum)
        if old in (signal.SIG_IGN, None) or (signum != signal.SIGINT and old is signal.SIG_DFL):
            continue  # ignored, or the default action (nothing raises)
        olds[signum] = old
        signal.signal(signum, make(signum, old))
    # wherever else the raise is lost (a weakref callback, a finalizer this check cannot name),
    # Python hands the exception to sys.unraisablehook instead of propagating it: send it again
    previous_hook = sys.unraisablehook

    def unraisable(u: Any) -> None:
        lost = {KeyboardInterrupt: signal.SIGINT, Terminated: getattr(signal, "SIGTERM", None)}
        for exc_type, sig in lost.items():
            if u.exc_type is not None and issubclass(u.exc_type, exc_type) and sig in olds:
                t = threading.Timer(0.05, os.kill, (os.getpid(), sig))
                t.daemon = True
                t.start()
                return
        previous_hook(u)

    sys.unraisablehook = unraisable
    try:
        yield
    finally:
        sys.unraisablehook = previous_hook
        for signum, old in olds.items():
            signal.signal(signum, old)


def run(
    tune: Tune,
    out: Path,
    engine: str = "local",
    jobs: int | None = None,
    address: str | None = None,
    resume: bool = False,
    storage: str | None = None,
    trials: int | None = None,
    stream: TextIO | None = None,
    on_batch: Callable[[int], None] | None = None,
) -> TuneOutcome:
    """Carry out ``tune`` into ``out/<name>/``; bad input raises before any trial runs.

    Trials are asked ``jobs`` at a time (default: the workers of ``engine``, one on serial): the
    trial sequence depends on the file and ``jobs``, not on the engine."""
    t_start = time.perf_counter()
    opts = StudyOptions(engine=engine, jobs=jobs, address=address)  # the study's one check
    jobs = opts.jobs
    if trials is not None:
        if isinstance(trials, bool) or not isinstance(trials, int) or not 1 <= trials <= 100_000:
            raise QuadmpcError(f"--trials must be an integer in [1, 100000], got {trials!r}")
        tune = replace(tune, trials=trials)
    _optuna()
    if engine == "ray" and not ray_engine.ray_available():
        raise option_error("engine", "ray needs Ray: pip install 'quadmpc[ray]'", engine)
    out = check_out(out)
    folder = out / tune.name
    runner._check_unlocked(folder)
    _prepare(folder, tune, resume)
    check(tune)  # every bound and choice: a TuneError (exit 2) before anything is written
    if storage is not None:
        check_storage(storage)
    # the batch size: --jobs (on serial too, so that a serial tuning asks the same trials as a
    # local one with that many workers), else the workers there are
    workers = jobs or (1 if engine == "serial" else engines.default_jobs())
    ray_started = False
    if engine == "ray":
        import ray

        if not ray.is_initialized():
            ray_engine.start_ray(jobs, address)
            ray_started = True
        if jobs is None:
            workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
    try:
        with runner._locked(folder), _signals_outside_fork_hooks():
            _prepare(folder, tune, resume)
            return _run(
                tune, folder, engine, workers, address, resume, storage, stream, t_start, on_batch
            )
    finally:
        if ray_started:
            import ray

            ray.shutdown()


def _run(
    tune: Tune,
    folder: Path,
    engine: str,
    workers: int,
    address: str | None,
    resume: bool,
    storage: str | None,
    stream: TextIO | None,
    t_start: float,
    on_batch: Callable[[int], None] | None,
) -> TuneOutcome:
    # imported on use, for import cost: mujoco, tomli_w
    from quadmpc.sim.output.folders import write_file_atomically

    optuna = _optuna()
    TrialState = optuna.trial.TrialState
    url = storage or default_storage(folder)
    fresh = not (folder / META).exists()
    # a tuning of this name already in a storage another folder shares: only with --resume
    study = _open(tune, url, resume=resume or not fresh)
    if fresh:
        meta = {"name": tune.name, "digest": tune.digest, "storage": url, "tune": tune.raw}
        write_file_atomically(folder / META, json.dumps(meta, indent=2, default=str) + "\n")
    recover(study)
    paper = tune.paper_params()
    records = _records(study)
    batch = len(records)
    done = sum(len(r) for r in records.values())
    ran = 0
    stream = stream if stream is not None else sys.stderr
    live = runner._isatty(stream)
    slots: list[_Slot] = []
    try:
        while done < tune.trials:
            n = min(workers, tune.trials - done)
            asked = _ask(study, tune, batch, n, paper)
            slots = []
            for t in asked:
                params = None if t.user_attrs.get("paper") else dict(t.params)
                s = _Slot(t, params, [])
                try:
                    st = tune.trial_study(params, tune.seeds, f"t{t.number:05d}")
                    s.specs = specs_mod.expand(st)
                    s.period_s = float(s.specs[0].scenario.mpc.ts)
                except specs_mod.StudyError as exc:
                    msg = str(exc)
                    s.error = "invalid: " + (
                        msg.split(": ", 2)[-1] if msg.startswith("study ") else msg
                    )
                slots.append(s)
            _evaluate(tune, slots, engine, workers, address)
            rec = {str(s.trial.number): _result(tune, s) for s in slots}
            study.set_user_attr(f"{BATCH_KEY}{batch:06d}", _jsonable(rec))  # one write: the batch
            for s in slots:
                _tell(study, s.trial.number, rec[str(s.trial.number)])
            slots = []
            done += n
            ran += n
            batch += 1
            if live:
                stream.write(f"\rtune {tune.name}: {done}/{tune.trials} trials   ")
                stream.flush()
            if on_batch is not None:
                on_batch(batch)
    except BaseException:  # Ctrl-C, SIGTERM: the trials in flight are marked FAIL
        for s in slots:
            with contextlib.suppress(Exception):
                study._storage.set_trial_user_attr(s.trial._trial_id, "error", "interrupted")
                study._storage.set_trial_state_values(s.trial._trial_id, TrialState.FAIL)
        # a signal while a batch is asked (its trials RUNNING in the storage, not yet slots) or
        # told (its record written): what --resume would do, now (told from the record, or FAIL)
        with contextlib.suppress(Exception):
            recover(study)
        raise
    if live:
        stream.write("\n")

    def fly(specs: list[specs_mod.RunSpec]) -> list[dict[str, Any]]:
        return _fly(specs, engine, workers, address)

    best = tune_report.write(tune, study, folder, fly)
    trials_ok = _counted(study, tune)
    return TuneOutcome(
        folder=folder,
        trials=len(trials_ok),
        ran=ran,
        failed=sum(t.state == TrialState.FAIL for t in trials_ok),
        pruned=sum(t.state == TrialState.PRUNED for t in trials_ok),
        wall_s=time.perf_counter() - t_start,
        best=best,
        workers=1 if engine == "serial" else workers,
    )


def load(path: str | os.PathLike[str]) -> Tune:
    """A tune file."""
    from quadmpc.sim.studies import tuning

    return tuning.read(Path(path))
