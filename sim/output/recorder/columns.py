"""The columns a run becomes: each series of a :class:`~quadmpc.sim.run.result.RunResult` (or a
batch of live samples) sent with one ``send_columns`` call per entity, the static parts logged
once, Rerun's strict mode on while sending."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterable, Iterator
from typing import Any, Final

import numpy as np
import pyarrow as pa
import rerun as rr
from rerun.components import LineStrip3DBatch
from rerun.encodings import Vec3DBatch

from quadmpc.sim.output.recorder.entities import (
    _AXES,
    _GROUND_COLOR,
    _GROUND_MARGIN_M,
    _SERIES,
    PREDICTION_COLOR,
    REFERENCE_COLOR,
    REFERENCE_MARK_EVERY,
    TARGET_COLOR,
    THRUST_ARROW_SCALE,
    TIMELINE,
    TRAJECTORY_COLOR,
)
from quadmpc.sim.output.recorder.scene import GeomShape, _Scene, geom_archetype, wxyz_to_xyzw
from quadmpc.sim.run.metrics import tilt_deg
from quadmpc.sim.run.result import RunResult


def _ns(t: np.ndarray | Iterable[float]) -> np.ndarray:
    """Seconds -> rounded nanoseconds (Rerun truncates float seconds: 0.15 s -> 149999999 ns)."""
    return np.rint(np.asarray(t, dtype=float) * 1e9).astype(np.int64).astype("timedelta64[ns]")


_STRIP_TYPE: Final = LineStrip3DBatch([]).as_arrow_array().type


def _strips(segments: list[np.ndarray]) -> pa.Array:
    """Line strips of different lengths as one Arrow array (Rerun converts them one by one)."""
    lengths = np.fromiter((len(s) for s in segments), dtype=np.int32, count=len(segments))
    offsets = np.zeros(len(segments) + 1, dtype=np.int32)
    np.cumsum(lengths, out=offsets[1:])
    points = np.concatenate(segments) if segments else np.zeros((0, 3))
    inner = Vec3DBatch(points).as_arrow_array()
    return pa.ListArray.from_arrays(pa.array(offsets), inner, type=_STRIP_TYPE)


@contextlib.contextmanager
def _strict() -> Iterator[None]:
    """Rerun's strict mode for a block: bad data raise instead of being dropped with a warning.

    Rerun has no per-stream strict mode; ``strict=True`` on ``send_columns``/``log`` covers the
    call itself but not building the archetype before it, so the process-wide flag is set here
    and restored on exit.
    """
    before = rr.strict_mode()
    rr.set_strict_mode(True)
    try:
        yield
    finally:
        rr.set_strict_mode(before)


def _index(t_ns: np.ndarray) -> list[rr.TimeColumn]:
    return [rr.TimeColumn(TIMELINE, duration=t_ns)]


def _scalars(rec: rr.RecordingStream, path: str, idx: list[rr.TimeColumn], v: Any) -> None:
    rec.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=v), strict=True)


def _send_static(rec: rr.RecordingStream, geoms: tuple[GeomShape, ...]) -> None:
    """Frame convention, vehicle geoms and series styles (everything that needs no run)."""
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True, strict=True)
    for g in geoms:
        rec.log(f"world/vehicle/{g.name}", geom_archetype(g), static=True, strict=True)
    for path, (name, color) in _SERIES.items():
        rec.log(path, rr.SeriesLines(names=[name], colors=[color]), static=True, strict=True)
    # colours and widths of the temporal 3D entities, static (their geometry is temporal)
    styles = {
        "world/trajectory": rr.LineStrips3D.from_fields(colors=[TRAJECTORY_COLOR], radii=[0.025]),
        "world/prediction": rr.LineStrips3D.from_fields(colors=[PREDICTION_COLOR], radii=[0.015]),
        "world/target": rr.Points3D.from_fields(colors=[TARGET_COLOR], radii=[0.06]),
    }
    for path, style in styles.items():
        rec.log(path, style, static=True, strict=True)


def _send_scene(
    rec: rr.RecordingStream, reference: np.ndarray, start: np.ndarray, floor_z: float
) -> None:
    """The static reference path and the ground grid under it."""
    rec.log(
        "world/reference",
        rr.LineStrips3D([reference], colors=[REFERENCE_COLOR], radii=[0.006]),
        static=True,
        strict=True,
    )
    rec.log(
        "world/reference/marks",
        rr.Points3D(reference[::REFERENCE_MARK_EVERY], colors=[REFERENCE_COLOR], radii=[0.045]),
        static=True,
        strict=True,
    )
    xy = np.vstack([reference[:, :2], start[None, :2]])
    lo = np.floor(xy.min(axis=0) - _GROUND_MARGIN_M)
    hi = np.ceil(xy.max(axis=0) + _GROUND_MARGIN_M)
    xs, ys = np.arange(lo[0], hi[0] + 0.5), np.arange(lo[1], hi[1] + 0.5)
    lines = [[[x, lo[1], floor_z], [x, hi[1], floor_z]] for x in xs]
    lines += [[[lo[0], y, floor_z], [hi[0], y, floor_z]] for y in ys]
    rec.log(
        "world/ground",
        rr.LineStrips3D(lines, colors=[_GROUND_COLOR], radii=[0.005]),
        static=True,
        strict=True,
    )


def _send_limits(
    rec: rr.RecordingStream, t_ns: np.ndarray, limits: tuple[float, float, float]
) -> None:
    """``plots/tilt/limit`` [deg], ``plots/thrust/f_min`` and ``f_max`` [N] at the MPC rows."""
    idx = _index(t_ns)
    for path, value in zip(
        ("plots/tilt/limit", "plots/thrust/f_min", "plots/thrust/f_max"), limits, strict=True
    ):
        _scalars(rec, path, idx, np.full(t_ns.size, value))


def _send_mpc(
    rec: rr.RecordingStream,
    t_ns: np.ndarray,
    pos: np.ndarray,
    r_d: np.ndarray,
    f_cmd: np.ndarray,
    y_pred: np.ndarray,
    qp_iter: np.ndarray,
    qp_time: np.ndarray,
) -> None:
    """Every MPC-rate entity but the limits and the trajectory, one ``send_columns`` each.

    ``pos`` (k, 3) is the vehicle position at those rows (origin of the thrust arrows, and p of
    the position error p - r_d).
    """
    idx = _index(t_ns)
    err = np.asarray(pos, dtype=float) - r_d
    for i, a in enumerate(_AXES):
        _scalars(rec, f"plots/reference/{a}", idx, r_d[:, i])
        _scalars(rec, f"plots/error/{a}", idx, err[:, i])
    _scalars(rec, "plots/error/norm", idx, np.linalg.norm(err, axis=1))
    rec.send_columns(
        "world/target",
        indexes=idx,
        columns=rr.Points3D.columns(positions=r_d),
        strict=True,
    )
    rec.send_columns(
        "world/prediction",
        indexes=idx,
        columns=rr.LineStrips3D.columns(strips=np.asarray(y_pred, dtype=float)),
        strict=True,
    )
    rec.send_columns(
        "world/thrust_cmd",
        indexes=idx,
        columns=rr.Arrows3D.columns(origins=pos, vectors=f_cmd * THRUST_ARROW_SCALE),
        strict=True,
    )
    _scalars(rec, "plots/thrust/cmd", idx, np.linalg.norm(f_cmd, axis=1))
    _scalars(rec, "plots/tilt/cmd", idx, tilt_deg(f_cmd))
    _scalars(rec, "plots/qp/solve_us", idx, np.asarray(qp_time, dtype=float) * 1e6)
    _scalars(rec, "plots/qp/iterations", idx, np.asarray(qp_iter, dtype=float))


def _send_pose(
    rec: rr.RecordingStream, t_ns: np.ndarray, pos: np.ndarray, quat: np.ndarray
) -> None:
    """``world/vehicle`` (translation + xyzw quaternion) and ``plots/position/*``."""
    idx = _index(t_ns)
    rec.send_columns(
        "world/vehicle",
        indexes=idx,
        columns=rr.Transform3D.columns(translation=pos, quaternion=wxyz_to_xyzw(quat)),
        strict=True,
    )
    for i, a in enumerate(_AXES):
        _scalars(rec, f"plots/position/{a}", idx, pos[:, i])


def _send_forces(
    rec: rr.RecordingStream,
    t_ns: np.ndarray,
    pos: np.ndarray,
    rotor: np.ndarray,
    f_act: np.ndarray,
) -> None:
    """The physics-rate force entities: real thrust arrow, tilt and magnitude; rotor thrusts."""
    idx = _index(t_ns)
    rec.send_columns(
        "world/thrust_act",
        indexes=idx,
        columns=rr.Arrows3D.columns(origins=pos, vectors=f_act * THRUST_ARROW_SCALE),
        strict=True,
    )
    _scalars(rec, "plots/tilt/act", idx, tilt_deg(f_act))
    _scalars(rec, "plots/thrust/act", idx, np.linalg.norm(f_act, axis=1))
    for i in range(rotor.shape[1]):  # n rotors: plots/rotors/1..n
        _scalars(rec, f"plots/rotors/{i + 1}", idx, rotor[:, i])


def _send_trajectory(rec: rr.RecordingStream, t_ns: np.ndarray, segments: list[np.ndarray]) -> None:
    rec.send_columns(
        "world/trajectory",
        indexes=_index(t_ns),
        columns=rr.LineStrips3D.columns(strips=_strips(segments)),
        strict=True,
    )


def _steps_per_mpc(result: RunResult) -> int:
    """Physics steps per MPC step. A run that ended at a contact (status ``collision``, checked
    at every physics step) ends inside its last MPC period: its last row is partial."""
    K, n = result.t.size, result.t_phys.size
    if getattr(result, "sky", None) is not None and K > 1 and result.dt > 0:
        spm = round((result.t[1] - result.t[0]) / result.dt)
        if spm >= 1 and (K - 1) * spm < n <= K * spm:
            return spm
    spm, rest = divmod(n, K)
    if rest or spm < 1:
        raise ValueError(
            f"run has {result.t_phys.size} physics rows for {result.t.size} MPC rows; expected a "
            "whole number of physics steps per MPC step"
        )
    return spm


def _trajectory_rows(result: RunResult, ks: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Physics-rate trajectory rows for MPC indices ``ks`` (1..K, K meaning the final row)."""
    spm, n = _steps_per_mpc(result), result.t_phys.size
    ends = np.minimum(np.asarray(ks, dtype=int) * spm, n - 1)
    segments = [result.pos[(k - 1) * spm : e + 1] for k, e in zip(ks, ends, strict=True)]
    return _ns(result.t_phys[ends]), segments


def _limits(cfg: Any) -> tuple[float, float, float]:
    return (math.degrees(cfg.phi_max), float(cfg.f_min), float(cfg.f_max))


def _send_result(rec: rr.RecordingStream, result: RunResult, scene: _Scene) -> None:
    """A whole finished run: static parts, then every series in bulk."""
    geoms, floor_z = scene
    _send_static(rec, geoms)
    _send_scene(rec, result.r_d, result.pos[0], floor_z)
    spm = _steps_per_mpc(result)
    t_ns = _ns(result.t)
    _send_mpc(
        rec,
        t_ns,
        result.pos[::spm],
        result.r_d,
        result.f_cmd,
        result.y_pred,
        result.qp_iter,
        result.qp_time,
    )
    _send_limits(rec, t_ns, _limits(result.mpc_config))
    tp_ns = _ns(result.t_phys)
    _send_pose(rec, tp_ns, result.pos, result.quat)
    _send_forces(rec, tp_ns, result.pos, result.rotor, result.f_act)
    _send_trajectory(rec, *_trajectory_rows(result, np.arange(1, result.t.size + 1)))
