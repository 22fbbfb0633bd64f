"""One run as the commands carry it out: run it, write its folder (and figures) in one atomic
step, then its recording and its video; the line that reports it.

``quadmpc run`` and ``quadmpc reproduce``'s workers (:mod:`quadmpc.sim.run.reproduce`) both run
through :func:`run_one`.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path
from typing import Any

from quadmpc._api import simulate
from quadmpc.errors import OutputError, QuadmpcError, Terminated
from quadmpc.sim.run.scenarios import Scenario


def run_one(
    sc: Scenario,
    settings: Any,
    out: Path,
    label: str,
    plot: bool = False,
    record_to: Path | None = None,
    record_in_folder: bool = False,
    live: dict[str, Any] | None = None,
    quiet: bool = False,
    plan: Any = None,
) -> tuple[dict[str, Any], Any]:
    """Run, write the run folder (and figures) in one atomic step, then the recording.

    ``quiet``: no line per run (``reproduce`` shows progress instead); warnings still go out.
    ``plan``: the run's :class:`~quadmpc.sim.run.validate.Plan` when it is resolved already.

    ``record_to``: save a Rerun recording there; ``record_in_folder``: save it as
    ``recording.rrd`` inside the run folder; ``live``: keyword arguments of
    :class:`quadmpc.sim.output.recorder.LiveRecorder` (spawn / connect) to stream the run while it
    runs. The recording is a separate artefact: it is written after the run folder, so a
    recording that does not fit (a full disk) costs the recording, not the run's results; its
    failure is then raised as :class:`OutputError`.
    """
    recording_error: tuple[Path, BaseException] | None = None
    if live is not None:
        # imported on use, for import cost: mujoco, rerun, pyarrow
        from quadmpc.sim.output.recorder import LiveRecorder

        with LiveRecorder(scenario=sc, path=record_to, **live) as rec:
            result = simulate(sc, settings, observer=rec.on_sample, plan=plan)
            res = result.raw
            try:
                rec.finish(res)
            except (OSError, RuntimeError) as exc:
                if isinstance(exc, QuadmpcError) or record_to is None:
                    raise
                recording_error = (record_to, exc)
    else:
        result = simulate(sc, settings, plan=plan)
        res = result.raw
    folder = result.save(out, plot=plot)
    metrics = dict(result.metrics)
    sky = getattr(res, "sky", None)  # a run in the shared sky (sim/sky)
    if res.error is not None:
        who = "the inner loop" if res.error.startswith("inner loop ") else "the controller"
        line = (
            f"{label} {res.name}: {who} failed at t = {res.t_phys.size * res.dt:.3f} s "
            f"({res.error}); files up to then -> {folder}"
        )
    elif sky is not None and sky.collision is not None:
        c = sky.collision
        line = (
            f"{label} {res.name}: collision at t = {c.t:.3f} s ({c.vehicle} hit {c.other}); "
            f"files up to then -> {folder}"
        )
    elif res.divergence is not None:
        line = (
            f"{label} {res.name}: diverged at t = {res.divergence.t:.3f} s "
            f"({res.divergence.cause}); files up to then -> {folder}"
        )
    elif sky is not None:
        sep = metrics["min_separation_m"]  # None with one vehicle: no pair to measure
        sep_text = "" if sep is None else f"min separation {fmt(sep, '.2f')} m, "
        line = (
            f"{label} {res.name}: {metrics['reached_goals']}/{metrics['vehicles']} vehicles at "
            f"their goals, min clearance {fmt(metrics['min_clearance_m'], '.2f')} m, {sep_text}"
            f"max final error {fmt(metrics['max_final_error_m'], '.2f', 100)} cm, "
            f"{fmt(metrics['real_time_factor'], '.1f')}x real time -> {folder}"
        )
    else:
        line = (
            f"{label} {res.name}: rms {fmt(metrics['rms_error_settled_m'], '.2f', 100)} cm, max "
            f"tilt cmd/act {fmt(metrics['max_tilt_cmd_deg'], '.2f')}/"
            f"{fmt(metrics['max_tilt_act_deg'], '.2f')} deg, "
            f"{fmt(metrics['real_time_factor'], '.0f')}x real time -> {folder}"
        )
    if not quiet:
        print(line, file=sys.stderr, flush=True)
    if metrics["solver_failures"]:
        why = sorted({str(x) for x in res.qp_status} - {"solved"})
        warnings.warn(
            f"{res.name}: {metrics['solver_failures']} of {res.t.size} MPC steps fell back to "
            f"the previous input ({', '.join(why)}); see qp_status in timeseries.csv",
            stacklevel=1,
        )
    if not metrics["vehicle_hover_feasible"]:
        warnings.warn(
            f"{res.name}: the real vehicle needs {metrics['vehicle_hover_thrust_N']:.2f} N to "
            f"hover, outside the thrust the MPC may command vertically (f_min "
            f"{metrics['f_min_N']:g} N to the set's top): its limits cannot carry it",
            stacklevel=1,
        )
    if metrics["wind_beyond_limits"]:
        warnings.warn(
            f"{res.name}: holding against the mean wind needs "
            f"{metrics['wind_hold_tilt_deg']:.1f} deg of tilt, more than the MPC's thrust set "
            "allows in that direction",
            stacklevel=1,
        )
    targets = [record_to] if live is None and record_to is not None else []
    if record_in_folder:
        targets.append(folder / "recording.rrd")
    for target in targets:
        try:
            result.record(target)
        except (OSError, RuntimeError) as exc:
            if isinstance(exc, QuadmpcError):
                raise
            recording_error = (target, exc)
            break
    if recording_error is not None:
        target, exc = recording_error
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise OutputError(
            f"cannot write the recording {target}: {why}; the run's results are in {folder}"
        ) from exc
    metrics["name"] = res.name
    metrics["folder"] = str(folder)
    return metrics, res


def fmt(v: float | None, spec: str, scale: float = 1.0) -> str:
    """A metric for a terminal line: ``n/a`` where it has no value (None)."""
    return "n/a" if v is None else format(v * scale, spec)


def write_video(
    res: Any, plan: tuple[Path, Any], per_run: bool, folder: Path, quiet: bool = False
) -> Path:
    """Render one run's video (after its folder is written); OutputError naming the video."""
    # imported on use, for import cost: mujoco, rerun, pyarrow
    from quadmpc.sim.output import video

    target, opts = plan
    if per_run:  # a sweep: one file per run
        target = target.with_name(f"{target.stem}-{res.name}{target.suffix}")
    if res.t_phys.size == 0:  # a controller that failed at once: nothing to film
        warnings.warn(f"{res.name}: no video ({target}): the run has no samples", stacklevel=1)
        return target
    try:
        video.write_video(res, target, opts)
    except (KeyboardInterrupt, Terminated):
        print(
            f"quadmpc: no video written ({target}, stopped while encoding); the run's results "
            f"are in {folder}",
            file=sys.stderr,
        )
        raise
    except OSError as exc:
        why = exc.strerror or str(exc)
        raise OutputError(
            f"cannot write the video {target}: {why}; the run's results are in {folder}"
        ) from exc
    if not quiet:
        print(f"{res.name}: video -> {target}", file=sys.stderr, flush=True)
    return target
