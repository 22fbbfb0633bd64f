"""Carry out a study: validate every run, schedule them on an engine, write the results.

``<out>/<study>/``: ``study.json`` (the study file and its digest), ``runs.parquet`` (rewritten
after every batch), ``summary.md``, ``figures/``, ``worst/<run>/`` (with ``record``) and
``runs/<run>/`` (with ``keep_runs``). An existing study folder is never overwritten: it is
continued with ``resume`` (same study file only) or refused.
"""

from __future__ import annotations

import functools
import json
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TextIO

from quadmpc.mpc.errors import QuadmpcError
from quadmpc.sim.studies import engine as engines
from quadmpc.sim.studies import spec as specs_mod
from quadmpc.sim.studies import summary
from quadmpc.sim.studies.builtin import BUILTIN
from quadmpc.sim.studies.spec import RunSpec, Study, StudyError
from quadmpc.sim.studies.store import Table


@functools.cache
def metric_names() -> tuple[str, ...]:
    """The (flattened) names :func:`quadmpc.sim.run.metrics.compute` gives, in its order.

    Taken from one 50 ms run of the pulse in ideal mode (about 40 ms), so that new metrics appear
    without a list kept here.
    """
    from quadmpc.sim.run import scenarios
    from quadmpc.sim.run.cascade import RunSettings, run
    from quadmpc.sim.run.metrics import compute

    sc = scenarios.pulse()
    sc = replace(sc, duration=sc.mpc.ts, settle_time=0.0)
    return tuple(engines.flatten(compute(run(sc, RunSettings(mode="ideal")))))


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


class Progress:
    """Runs done / total, failures, runs per second and ETA on a terminal; else nothing."""

    def __init__(self, total: int, done: int, stream: TextIO | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.live = _isatty(self.stream)
        self.total, self.done0, self.done, self.failed = total, done, done, 0
        self.t0 = time.perf_counter()
        self._last = 0.0

    def update(self, done: int, failed: int) -> None:
        self.done, self.failed = done, failed
        now = time.perf_counter()
        if not self.live or (now - self._last < 0.2 and done < self.total):
            return
        self._last = now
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
        if self.live:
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


def _prepare(folder: Path, study: Study, resume: bool) -> None:
    meta = folder / "study.json"
    if folder.exists():
        if not folder.is_dir():
            raise QuadmpcError(f"--out: {folder} exists and is not a folder")
        if meta.exists():
            if not resume:
                raise QuadmpcError(
                    f"{folder} already holds results of study {study.name!r}; give --resume to "
                    "continue it, or another --out (nothing was changed)"
                )
            try:
                old = json.loads(meta.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                raise QuadmpcError(f"--resume: cannot read {meta}: {exc}") from None
            if old.get("digest") != study.digest:
                raise QuadmpcError(
                    f"--resume: the study (its file, or the scenario file it names) changed "
                    f"since {folder} was started (its digest differs); resume only with the same "
                    "files, or use another --out"
                )
            # a table write that a killed study left half done: runs.parquet itself is intact
            # (it is replaced by a rename), the temporary file is garbage
            for tmp in folder.glob(".runs.*.parquet.tmp"):
                tmp.unlink(missing_ok=True)
        elif any(folder.iterdir()):
            raise QuadmpcError(
                f"{folder} exists and is not a study folder (no study.json); nothing was changed"
            )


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
) -> Outcome:
    """Carry out ``study`` into ``out/<name>/``; bad input raises before anything runs."""
    t_start = time.perf_counter()
    if engine not in engines.ENGINES:
        raise QuadmpcError(f"--engine must be one of {', '.join(engines.ENGINES)}, got {engine!r}")
    if address is not None and engine != "ray":
        raise QuadmpcError("--address is for --engine ray")
    if engine == "ray" and not engines.ray_available():
        raise QuadmpcError("--engine ray needs Ray: pip install 'quadmpc[ray]'")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise QuadmpcError(f"--out: {out} exists and is not a folder")
    folder = out / study.name
    _prepare(folder, study, resume)
    # every run validated: a StudyError (exit 2) stops it here; progress on a terminal
    runs = specs_mod.expand(study, stream=stream if stream is not None else sys.stderr)
    validate_s = time.perf_counter() - t_start
    ray_started = False
    if engine == "ray":  # join or start the cluster before anything is written
        import ray

        if not ray.is_initialized():
            engines.start_ray(jobs, address)
            ray_started = True
    try:
        return _run(
            study,
            runs,
            folder,
            engine,
            jobs,
            address,
            resume,
            keep_runs,
            record,
            stream,
            t_start,
            validate_s,
        )
    finally:
        if ray_started:
            import ray

            ray.shutdown()


def _run(
    study: Study,
    runs: list[RunSpec],
    folder: Path,
    engine: str,
    jobs: int | None,
    address: str | None,
    resume: bool,
    keep_runs: bool,
    record: bool,
    stream: TextIO | None,
    t_start: float,
    validate_s: float,
) -> Outcome:
    from quadmpc.sim.output.folders import write_atomically, write_file_atomically

    # from here on only write failures (OSError, exit 1) stop the study
    folder.mkdir(parents=True, exist_ok=True)
    meta = {
        "name": study.name,
        "digest": study.digest,
        "runs": study.total,
        "seed": study.seed,
        "study": study.raw,
        "scenario_file": study.source or None,
    }
    if not (folder / "study.json").exists():
        write_file_atomically(folder / "study.json", json.dumps(meta, indent=2, default=str) + "\n")
    table = Table(folder / "runs.parquet", study.digest, list(metric_names()))
    if resume:
        table.load()
    todo = [s for s in runs if s.index not in table.rows]
    by_index: dict[int, RunSpec] = {s.index: s for s in runs}
    if runs:  # factor column order of the study, also for rows read back
        table.add_factor_names(runs[0].factors)
    progress = Progress(study.total, len(table.rows), stream)
    failed = sum(r["status"] not in summary.FINISHED for r in table.rows.values())
    write_s = run_s = 0.0
    keep_dir = str(folder / "runs") if keep_runs else None
    batches = engines.engine(engine)(todo, keep_dir=keep_dir, jobs=jobs, address=address)
    try:
        if not todo and not (folder / "runs.parquet").exists():
            table.write()
        for batch in batches:
            t0 = time.perf_counter()
            for row in batch:
                table.add(row, by_index[row["index"]])
                failed += row["status"] not in summary.FINISHED
                w = row.get("run_wall_s", math.nan)
                run_s += 0.0 if math.isnan(w) else w
            table.write()
            write_s += time.perf_counter() - t0
            progress.update(len(table.rows), failed)
    finally:
        batches.close()  # stops the workers now, also when a write failed
        progress.close()
    t0 = time.perf_counter()
    rows = [table.rows[i] for i in sorted(table.rows)]
    fcols = table.factor_names
    write_file_atomically(folder / "summary.md", summary.markdown(study, rows, fcols))
    write_atomically(folder / "figures", lambda f: summary.figures(study, rows, fcols, f))
    if record:
        _record_worst(study, rows, by_index, folder / "worst")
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
    )


def _record_worst(
    study: Study, rows: list[dict[str, Any]], by_index: dict[int, RunSpec], out: Path
) -> None:
    """Rerun the worst runs in full: time series, figures and recording.rrd per run folder."""
    import warnings

    from quadmpc.sim.output.figures import run_figures
    from quadmpc.sim.output.folders import write_run
    from quadmpc.sim.output.recorder import record

    for r in summary.worst(study, rows):
        spec = by_index[r["index"]]
        try:
            res = engines.simulate(spec)
        except QuadmpcError as exc:
            warnings.warn(f"worst run {spec.index} failed when run again: {exc}", stacklevel=2)
            continue

        def extras(folder: Path, res: Any = res) -> None:
            run_figures(res, folder / "figures")
            record(res, folder / "recording.rrd")

        try:
            write_run(res, out, name=f"run-{spec.index:06d}", extras=extras)
        except RuntimeError as exc:  # Rerun reports I/O failures as RuntimeError
            if isinstance(exc, QuadmpcError):
                raise
            raise OSError(f"recording worst run {spec.index}: {exc}") from None
