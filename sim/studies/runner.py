"""Carry out a study: validate its runs, schedule them on an engine, write the results.

``<out>/<study>/``: ``study.json`` (the study file and its digest), ``runs.parts/`` while it
runs and ``runs.parquet`` when it ends (:mod:`.store`), ``summary.md``, ``figures/``,
``worst/<run>/`` (with ``record``) and ``runs/<run>/`` (with ``keep_runs``). An existing
study folder is never overwritten: it is continued with ``resume`` (same study file only) or
refused.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import json
import math
import os
import sys
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

try:
    import fcntl
except ImportError:  # not on a POSIX system: no study folder lock
    fcntl = None  # type: ignore[assignment]

from quadmpc.errors import OutputError, QuadmpcError
from quadmpc.sim.run.paths import check_out
from quadmpc.sim.studies import engine as engines
from quadmpc.sim.studies import ray_engine, store, summary
from quadmpc.sim.studies import spec as specs_mod
from quadmpc.sim.studies.builtin import BUILTIN
from quadmpc.sim.studies.columns import arrow_type, factor_columns, factor_types
from quadmpc.sim.studies.options import StudyOptions, about, option_error
from quadmpc.sim.studies.spec import Study, StudyError
from quadmpc.sim.studies.store import Table


def metric_names() -> tuple[str, ...]:
    """The (flattened) names of the metrics :func:`quadmpc.sim.run.metrics.compute` gives, in
    its order: those of its declaration, :class:`quadmpc.sim.run.metrics.Metrics` (also the
    metrics only some runs have)."""
    return tuple(_metric_types())


@functools.cache
def _metric_types() -> dict[str, Any]:
    # imported on use, for import cost: mujoco
    from quadmpc.sim.run.metrics import metric_types as declared

    return {k: arrow_type(v) for k, v in declared().items()}


def metric_types() -> dict[str, Any]:
    """The Arrow type of each metric column, as :class:`quadmpc.sim.run.metrics.Metrics`
    declares it: every part of a study's table and ``runs.parquet`` get the same schema,
    whatever values their rows hold (a metric null in every row of a part is still a
    ``double`` there)."""
    return dict(_metric_types())


def table_types(study: Study) -> dict[str, Any]:
    """The Arrow types of a study's columns: identity, factors (from every value each can
    take), status/error, metrics."""
    # imported on use, for import cost: pyarrow
    import pyarrow as pa

    candidates: dict[str, list[Any]] = {k: list(v) for k, v in study.grid.items()}
    drawn = study.draw_values(0)
    for k, d in study.random.items():
        candidates[k] = list(d.args) if d.kind == "choice" else [drawn[k]]
    types = {k: pa.int64() for k in store.ID_COLUMNS}
    types.update(factor_types(candidates))
    for k, d in study.random.items():  # a continuous draw is a float even if its bounds are ints
        if d.kind != "choice":
            for c in factor_columns({k: drawn[k]}):
                types[c] = pa.float64()
    types.update(status=pa.string(), error=pa.string(), run_wall_s=pa.float64())
    types.update(metric_types())
    return types


def load(arg: str) -> Study:
    """A study from a file path, or a built-in study by name."""
    names = set(metric_names())
    p = Path(arg)
    if p.is_file() or arg.endswith(".toml"):
        return specs_mod.read(p, names)
    if arg in BUILTIN:
        return specs_mod.loads(BUILTIN[arg], f"built-in study {arg}", Path.cwd(), names)
    raise StudyError(
        f"no study file {arg!r} and no built-in study of that name; built-in: " + ", ".join(BUILTIN)
    )


PROGRESS_PERIOD_S = 0.5
"""The progress line is written every this many seconds (and at the end), whatever the
batches do."""


class Progress:
    """Runs done / total, failures, runs per second and ETA on a terminal; else nothing.

    :meth:`update` only records the counts; a daemon thread writes the line every
    :data:`PROGRESS_PERIOD_S` (a fixed rate, not one write per batch: a thousand batches a
    second cost nothing, and a slow batch does not freeze the line)."""

    def __init__(self, total: int, done: int, stream: TextIO | None = None) -> None:
        import threading

        self.stream = stream if stream is not None else sys.stderr
        self.live = _isatty(self.stream)
        self.total, self.done0, self.done, self.failed = total, done, done, 0
        self.t0 = time.perf_counter()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = None
        if self.live:
            self._thread = threading.Thread(target=self._tick, daemon=True)
            self._thread.start()

    def _tick(self) -> None:
        while not self._stop.wait(PROGRESS_PERIOD_S):
            self.show()

    def update(self, done: int, failed: int) -> None:
        self.done, self.failed = done, failed

    def show(self) -> None:
        """Write the line now (on a terminal)."""
        if not self.live:
            return
        with self._lock:
            self._show()

    def _show(self) -> None:
        done, failed = self.done, self.failed
        rate = self.rate
        left = self.total - done
        eta = f"{left / rate:.0f} s" if rate > 0 else "-"
        self.stream.write(
            f"\r{done}/{self.total} runs, {failed} failed, {rate:.2f} runs/s, ETA {eta}   "
        )
        self.stream.flush()

    @property
    def rate(self) -> float:
        dt = time.perf_counter() - self.t0
        return (self.done - self.done0) / dt if dt > 0 else 0.0

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self.live:
            self._show()
            self.stream.write("\n")
            self.stream.flush()


def _isatty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


@dataclass
class Outcome:
    """What a study did: counts and where the time went (for the bench and the final line)."""

    folder: Path
    total: int
    ran: int
    skipped: int
    failed: int
    wall_s: float
    validate_s: float
    write_s: float
    run_s: float  # sum of the runs' own wall times (run_wall_s) of this invocation
    summary_s: float
    workers: int = 1
    """Runs at a time: 1 on serial, the worker processes on local, the CPUs used on Ray."""
    unwritten: dict[int, str] = field(default_factory=dict)
    """--keep-runs: runs whose folder could not be written (index -> why); their rows are kept."""


LOCK_NAME = ".quadmpc-study.lock"
"""The study folder's lock file: one study at a time writes into a folder (see :func:`_locked`)."""


def _computed(folder: Path) -> bool:
    """Whether ``folder`` holds anything a study computed: the table or a run folder."""
    if (folder / "runs.parquet").exists():
        return True
    try:
        if any(e.name.endswith(".parquet") for e in (folder / store.PARTS_DIR).iterdir()):
            return True
    except OSError:
        pass
    for sub in ("runs", "worst"):
        try:
            if any(e.name.startswith("run-") for e in (folder / sub).iterdir()):
                return True
        except OSError:  # absent, or not a folder
            continue
    return False


def _bookkeeping(entry: Path) -> bool:
    """The lock file, or a temporary file left by a killed writer: not results."""
    # imported on use, for import cost: mujoco, tomli_w
    from quadmpc.sim.output.folders import temp_owner

    name = entry.name
    return (
        name == LOCK_NAME
        or temp_owner(entry) is not None
        or (name.startswith(".runs.") and name.endswith(".parquet.tmp"))
    )


def _prepare(folder: Path, study: Study, resume: bool) -> Table:
    """Check what ``folder`` holds before the study writes into it; return the rows done.

    Only reads: it runs once before anything starts (bad input fails fast) and again under the
    folder's lock (what it says then is what the study acts on). A folder that holds a table or
    run folders is continued with ``resume`` only, with the same study (digest) and a table
    whose rows are this study's (:meth:`Table.load`); one that holds only ``study.json`` (a
    study that stopped before its first row: nothing was computed) simply starts again.
    """
    table = Table(folder / "runs.parquet", study.digest, list(metric_names()), table_types(study))
    if not folder.exists():
        return table
    if not folder.is_dir():
        raise QuadmpcError(f": {folder} exists and is not a folder", **about("out"))
    meta = folder / "study.json"
    if not meta.exists():
        if any(not _bookkeeping(e) for e in folder.iterdir()):
            raise QuadmpcError(
                f"{folder} exists and is not a study folder (no study.json); nothing was changed"
            )
        return table
    if not _computed(folder):
        return table
    if not resume:
        raise QuadmpcError(
            f"{folder} already holds results of study {study.name!r}; give --resume to "
            "continue it, or another --out (nothing was changed)"
        )
    try:
        old = json.loads(meta.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise QuadmpcError(f": cannot read {meta}: {exc}", **about("resume")) from None
    if not isinstance(old, dict) or old.get("digest") != study.digest:
        changed = specs_mod.changed_file(
            old.get("files") if isinstance(old, dict) else None, study.files
        )
        if changed is not None:
            raise QuadmpcError(
                f": {changed} changed since {folder} was started (the rows there were "
                "computed with its earlier content); restore that file to resume, or run the "
                "study into another --out (nothing was changed)",
                **about("resume"),
            )
        raise QuadmpcError(
            f": the study (its file, or the scenario, controller or data files it "
            f"names) changed since {folder} was started (its digest differs); resume only with "
            "the same files, or use another --out (nothing was changed)",
            **about("resume"),
        )
    table.load(study.total)
    return table


def _lock_error(folder: Path, fd: int) -> QuadmpcError:
    try:
        pid = os.pread(fd, 32, 0).decode(errors="replace").strip()
    except OSError:
        pid = ""
    who = f" (process {pid})" if pid.isdigit() else ""
    return QuadmpcError(
        f": {folder} is in use by another quadmpc study{who}; wait for it to end, or give "
        "another --out (nothing was changed)",
        **about("out"),
    )


def _check_unlocked(folder: Path) -> None:
    """Refuse at once a folder that another study holds (before a Ray cluster starts)."""
    if fcntl is None:
        return
    try:
        fd = os.open(folder / LOCK_NAME, os.O_RDWR | os.O_CLOEXEC)
    except OSError:  # no lock file (no study ever ran there), or not writable: _locked says
        return
    try:
        try:
            fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EACCES, errno.EAGAIN):
                raise _lock_error(folder, fd) from None
    finally:
        os.close(fd)  # releases a lock taken here


@contextlib.contextmanager
def _locked(folder: Path) -> Iterator[None]:
    """Hold ``folder``'s lock while the study writes into it; a second study is refused.

    A POSIX record lock (``lockf``) on :data:`LOCK_NAME`: the system releases it when this
    process ends, also by SIGKILL, and forked workers do not inherit it (a resume right after
    a kill is not refused by an orphaned worker). The file holds the owner's process id for
    the message; it is removed when the study ends (while still locked: a process that opened
    it before sees, once it has the lock, that the name no longer leads to the file it locked,
    and opens the new one). SIGKILL leaves it, unlocked. Where ``fcntl`` is missing (Windows)
    there is no lock.
    """
    folder.mkdir(parents=True, exist_ok=True)
    if fcntl is None:
        yield
        return
    path = folder / LOCK_NAME
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        try:
            fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            err = _lock_error(folder, fd) if exc.errno in (errno.EACCES, errno.EAGAIN) else None
            os.close(fd)
            if err is not None:
                raise err from None
            raise
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(path))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # removed by the study that held it, as it ended: lock the new file
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        with contextlib.suppress(OSError):
            path.unlink()
        os.close(fd)


def _sweep(folder: Path) -> None:
    """Remove what killed writers left (under the lock, before the study writes).

    Temporary files and folders of :mod:`quadmpc.sim.output.folders` (``.<name>.<pid>.*.tmp``,
    whose process is gone) in the study folder, ``runs/`` and ``worst/`` (a run folder or a
    recording cut off by SIGKILL), and a half-written table ``.runs.*.parquet.tmp`` (only this
    study writes the table, and it holds the lock).
    """
    # imported on use, for import cost: mujoco, tomli_w
    from quadmpc.sim.output.folders import remove_stale_temps

    for sub in (folder, folder / "runs", folder / "worst"):
        remove_stale_temps(sub)
    for tmp in folder.glob(".runs.*.parquet.tmp"):
        tmp.unlink(missing_ok=True)


def _todo(total: int, table: Table, keep_dir: Path | None) -> tuple[Any, set[int]]:
    """The indices of the runs to do (a numpy array, in order): those without a row, and with
    ``keep_dir`` (--keep-runs) those with a result but no run folder (a write that failed
    earlier; their rows are kept as they are)."""
    import numpy as np

    rewrite: set[int] = set()
    if keep_dir is not None:
        rewrite = {
            i for i in table.with_result if not (keep_dir / engines.run_folder_name(i)).is_dir()
        }
    mask = np.ones(total, dtype=bool)
    if table.done:
        mask[np.fromiter(table.done, dtype=np.int64, count=len(table.done))] = False
    if rewrite:
        mask[np.fromiter(rewrite, dtype=np.int64, count=len(rewrite))] = True
    return np.flatnonzero(mask), rewrite


def _workers(jobs: int | None, engine: str, address: str | None, n: int) -> int | None:
    """``--jobs`` capped at the ``n`` runs to do (at least 1; default: the cores); a one-line
    warning when more workers than this machine's cores would share them."""
    if engine == "serial" or (engine == "ray" and address is not None and jobs is None):
        return jobs  # serial: no workers; a cluster joined: its own CPUs
    cores = engines.default_jobs()
    capped = max(1, min(jobs or cores, n))
    if jobs is not None and capped > cores and (engine == "local" or address is None):
        per_run = " (one per run to do)" if capped < jobs else ""
        warnings.warn(
            f"--jobs {jobs} is more than the cores here ({cores}): {capped} worker processes"
            f"{per_run} will share them",
            stacklevel=3,
        )
    return capped


def _check_run_folders(keep_dir: Path) -> None:
    """--keep-runs: ``runs/`` must be a folder this process can write, before the first run."""
    import tempfile

    try:
        keep_dir.mkdir(exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=keep_dir, prefix=".quadmpc-probe-"):
            pass
    except OSError as exc:
        why = exc.strerror or str(exc)
        if keep_dir.exists() and not keep_dir.is_dir():
            why = "it exists and is not a folder"
        raise OutputError(f"--keep-runs: cannot write run folders into {keep_dir}: {why}") from None


def _run_steps(todo_runs: Any, todo: Any) -> int:
    """Physics steps of the first run to do (the study's runs share their base, so this is
    the engines' estimate per run for the compiled loop's ``auto``); 0 if unknown."""
    if not len(todo):
        return 0
    try:
        return engines.physics_steps(todo_runs.spec(int(todo[0])))
    except Exception:  # an estimate only: a run that cannot be built is the engine's row
        return 0


def _engine(name: str) -> Callable[..., Iterator[list[engines.Row]]]:
    """The function that carries out a study's runs on the engine ``name`` (``engines.ENGINES``)."""
    runs = {"serial": engines.run_serial, "local": engines.run_local, "ray": ray_engine.run_ray}
    return runs[name]


def run(
    study: Study,
    out: Path,
    engine: str = "local",
    jobs: int | None = None,
    address: str | None = None,
    resume: bool = False,
    keep_runs: bool = False,
    record: bool = False,
    stream: TextIO | None = None,
    run_timeout: float | None = None,
    video: Any = None,
) -> Outcome:
    """Carry out ``study`` into ``out/<name>/``; bad input raises before anything runs.

    The study folder is locked while the study writes into it (:func:`_locked`): a second study
    into the same folder is refused. With ``keep_runs`` a run folder that cannot be written
    leaves its row (with metrics) in the table and is listed in :attr:`Outcome.unwritten`;
    resuming with ``keep_runs`` writes the missing folders again. ``run_timeout`` [s] (in
    (0, 86400]): a run that takes longer is a ``timeout`` row (:mod:`.engine`). ``video`` (a
    :class:`quadmpc.sim.output.video.VideoOptions`, with ``record``): also a ``video.mp4`` in
    each worst run's folder.

    ``resume`` runs the runs that have no row; every row already in the table is kept,
    failures (``error``, ``diverged``, ``killed``, ``timeout``) included: they are results of
    this study, and a study run again into another ``--out`` reruns them.
    """
    t_start = time.perf_counter()
    opts = StudyOptions(  # the options' one check (their declarations)
        engine=engine, jobs=jobs, address=address, run_timeout=run_timeout
    )
    run_timeout, jobs = opts.run_timeout, opts.jobs
    if run_timeout is not None and engine == "serial":
        import threading

        if threading.current_thread() is not threading.main_thread():
            raise option_error(
                "run_timeout",
                "with --engine serial needs the main thread (it uses SIGALRM); use --engine local",
            )
    if engine == "ray" and not ray_engine.ray_available():
        raise option_error("engine", "ray needs Ray: pip install 'quadmpc[ray]'", engine)
    out = check_out(out)  # a folder, or nothing yet (not a file, not a loop of links)
    folder = out / study.name
    _check_unlocked(folder)
    table = _prepare(folder, study, resume)
    # the first runs (all of a study of up to EAGER_RUNS) and one per grid level validated: a
    # StudyError (exit 2) stops it here; progress on a terminal. The rest are built lazily.
    checker = specs_mod.check_first(study, stream=stream if stream is not None else sys.stderr)
    runs = specs_mod.Runs(study, range(study.total), checker)
    validate_s = time.perf_counter() - t_start
    todo, _ = _todo(study.total, table, folder / "runs" if keep_runs else None)
    jobs = _workers(jobs, engine, address, len(todo))
    ray_started = False
    if engine == "ray":  # join or start the cluster before anything is written
        # imported on use, for import cost: ray
        import ray

        if not ray.is_initialized():
            ray_engine.start_ray(jobs, address)
            ray_started = True
        if jobs is None:  # a cluster joined: one worker per CPU of all its nodes
            jobs = max(1, int(ray.cluster_resources().get("CPU", 1)))
    try:
        with _locked(folder):
            table = _prepare(folder, study, resume)  # what holds now, under the lock
            _sweep(folder)
            return _run(
                study,
                runs,
                table,
                folder,
                engine,
                jobs,
                address,
                keep_runs,
                record,
                stream,
                t_start,
                validate_s,
                run_timeout,
                video,
            )
    finally:
        if ray_started:
            # imported on use, for import cost: ray
            import ray

            ray.shutdown()


def _run(
    study: Study,
    runs: specs_mod.Runs,
    table: Table,
    folder: Path,
    engine: str,
    jobs: int | None,
    address: str | None,
    keep_runs: bool,
    record: bool,
    stream: TextIO | None,
    t_start: float,
    validate_s: float,
    run_timeout: float | None = None,
    video: Any = None,
) -> Outcome:
    # imported on use, for import cost: mujoco, tomli_w
    from quadmpc.sim.output.folders import write_atomically, write_file_atomically

    # from here on only write failures (OSError, exit 1) stop the study
    fresh = not _computed(folder)  # nothing computed yet: (re)write study.json
    keep_dir = folder / "runs" if keep_runs else None
    if keep_dir is not None:
        _check_run_folders(keep_dir)
    if fresh or not (folder / "study.json").exists():
        meta = {
            "name": study.name,
            "digest": study.digest,
            "runs": study.total,
            "seed": study.seed,
            "study": study.raw,
            "scenario_file": study.source or None,
            "files": study.files,
        }
        write_file_atomically(folder / "study.json", json.dumps(meta, indent=2, default=str) + "\n")
    table.start()  # leftover parts compacted; the parts folder holds every row from here
    todo, rewrite = _todo(study.total, table, keep_dir)
    if study.total:  # factor column order of the study, also for rows read back
        table.add_factor_names(study.factors(0))
    progress = Progress(study.total, len(table.done) - len(rewrite), stream)
    failed = table.failed
    write_s = run_s = 0.0
    unwritten: dict[int, str] = {}
    todo_runs = specs_mod.Runs(study, todo, runs.checker)
    batches = _engine(engine)(
        todo_runs,
        keep_dir=None if keep_dir is None else str(keep_dir),
        jobs=jobs,
        address=address,
        run_timeout=run_timeout,
        run_steps=_run_steps(todo_runs, todo),
    )
    try:
        for batch in batches:
            t0 = time.perf_counter()
            new = []
            for row in batch:
                i = row["index"]
                if i in rewrite:  # run again for its folder only: the stored row stays
                    rewrite.discard(i)
                else:
                    if "factors" not in row:  # made by the engine (killed, timeout): no draws
                        point, draw = divmod(i, study.runs)
                        row.update(point=point, draw=draw, seed=study.run_seed(draw))
                        row["factors"] = study.factors(i)
                    new.append(row)
                if row.get("write_error"):
                    unwritten[i] = row["write_error"]
                w = row.get("run_wall_s", math.nan)
                run_s += 0.0 if math.isnan(w) else w
            table.add(new)
            table.maybe_flush()
            failed = table.failed
            write_s += time.perf_counter() - t0
            progress.update(len(table.done) - len(rewrite), failed)
    except BaseException:  # Ctrl-C, SIGTERM, a write error: keep what is done, then stop
        batches.close()  # stops the workers now, also when a write failed
        progress.close()
        with contextlib.suppress(OSError):  # a full disk: the parts written stay the table
            table.compact(write_empty=False)  # the rows done so far (if any), as runs.parquet
        raise
    batches.close()
    progress.close()
    t0 = time.perf_counter()
    table.compact()  # runs.parquet: every row, sorted by index; the parts removed
    write_s += time.perf_counter() - t0
    t0 = time.perf_counter()
    rows, fcols = _summary_rows(study, table)
    write_file_atomically(folder / "summary.md", summary.markdown(study, rows, fcols))
    write_atomically(folder / "figures", lambda f: summary.figures(study, rows, fcols, f))
    if record:
        _record_worst(study, rows, runs, folder / "worst", video)
    return Outcome(
        folder=folder,
        total=study.total,
        ran=len(todo),
        skipped=study.total - len(todo),
        failed=failed,
        wall_s=time.perf_counter() - t_start,
        validate_s=validate_s,
        write_s=write_s,
        run_s=run_s,
        summary_s=time.perf_counter() - t0,
        workers=1
        if engine == "serial"
        else max(1, min(jobs or engines.default_jobs(), len(todo) or 1)),
        unwritten=dict(sorted(unwritten.items())),
    )


def _summary_rows(study: Study, table: Table) -> tuple[Any, list[str]]:
    """The columns of ``runs.parquet`` that summary.md and the figures read, as one Arrow
    table (identity, factors, status, error, the study's metrics and the violation count):
    :mod:`.summary` computes over these columns, without a Python object per row."""
    # imported on use, for import cost: pyarrow
    import pyarrow.parquet as pq

    fcols = table.factor_names
    want = [
        *store.ID_COLUMNS,
        *fcols,
        "status",
        "error",
        *study.metrics,
        study.worst_by,
        specs_mod.VIOLATION_METRIC,
    ]
    have = set(pq.read_schema(table.path).names)
    cols = [c for c in dict.fromkeys(want) if c in have]
    return pq.read_table(table.path, columns=cols), fcols


def _record_worst(
    study: Study,
    rows: Any,
    runs: specs_mod.Runs,
    out: Path,
    video: Any = None,
) -> None:
    """Rerun the worst runs in full: time series, figures and recording.rrd per run folder
    (and video.mp4 with ``video``, a :class:`quadmpc.sim.output.video.VideoOptions`)."""
    import warnings

    # imported on use, for import cost: mujoco, rerun, matplotlib, tomli_w
    from quadmpc.sim.output.figures import run_figures
    from quadmpc.sim.output.folders import write_run
    from quadmpc.sim.output.recorder import record

    for r in summary.worst(study, rows):
        spec = runs.spec(r["index"])
        if spec.invalid:
            continue
        try:
            res = engines.simulate(spec)
        except QuadmpcError as exc:
            warnings.warn(f"worst run {spec.index} failed when run again: {exc}", stacklevel=2)
            continue

        def extras(folder: Path, res: Any = res) -> None:
            run_figures(res, folder / "figures")
            record(res, folder / "recording.rrd")
            if video is not None:
                # imported on use, for import cost: mujoco, rerun
                from quadmpc.sim.output.video import write_video

                write_video(res, folder / "video.mp4", video)

        try:
            write_run(res, out, name=engines.run_folder_name(spec.index), extras=extras)
        except RuntimeError as exc:  # Rerun reports I/O failures as RuntimeError
            if isinstance(exc, QuadmpcError):
                raise
            raise OSError(f"recording worst run {spec.index}: {exc}") from None
