"""The Rerun recorder: what an .rrd file holds, read back with rerun.chunk.RrdReader."""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import warnings
import xml.etree.ElementTree as ET
from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from quadmpc.sim.output import recorder
from quadmpc.sim.output.recorder import (
    ENTITY_PATHS,
    THRUST_ARROW_SCALE,
    LiveRecorder,
    ViewerUnavailableWarning,
    entity_paths,
    record,
)
from quadmpc.sim.output.recorder import columns as recorder_columns
from quadmpc.sim.output.recorder import live as recorder_live
from quadmpc.sim.run import scenarios
from quadmpc.sim.run.cascade import RunResult, RunSettings, run
from quadmpc.sim.run.metrics import tilt_deg
from quadmpc.sim.run.vehicle_files import VEHICLE_XML

# make test, not make test-fast: the command, recordings and viewers
pytestmark = pytest.mark.slow


# ----------------------------------------------------------------------------- helpers
class Rrd:
    """The recording store of an .rrd file: per entity, temporal rows in time order."""

    def __init__(self, path: Path) -> None:
        self.temporal: dict[str, list[pa.RecordBatch]] = defaultdict(list)
        self.static: dict[str, list[pa.RecordBatch]] = defaultdict(list)
        for chunk in RrdReader(path).stream():
            path_ = chunk.entity_path.lstrip("/")
            (self.static if chunk.is_static else self.temporal)[path_].append(
                chunk.to_record_batch()
            )

    def paths(self) -> set[str]:
        return set(self.temporal) | set(self.static)

    def rows(self, entity: str) -> int:
        return sum(b.num_rows for b in self.temporal.get(entity, []))

    def _order(self, entity: str) -> np.ndarray:
        return np.argsort(self.times(entity, sort=False), kind="stable")

    def times(self, entity: str, sort: bool = True) -> np.ndarray:
        t = np.concatenate(
            [b.column(recorder.TIMELINE).cast(pa.int64()).to_numpy() for b in self.temporal[entity]]
        )
        return np.sort(t, kind="stable") if sort else t

    def column(self, entity: str, component: str, static: bool = False) -> list:
        """Rows of one component (python lists), temporal rows in time order."""
        batches = (self.static if static else self.temporal)[entity]
        rows = [row for b in batches for row in b.column(component).to_pylist()]
        if static:
            return rows
        return [rows[i] for i in self._order(entity)]

    def scalars(self, entity: str) -> np.ndarray:
        return np.array([r[0] for r in self.column(entity, "Scalars:scalars")])

    def vec3(self, entity: str, component: str) -> np.ndarray:
        return np.array([r[0] for r in self.column(entity, component)], dtype=float)


def ns(t: np.ndarray) -> np.ndarray:
    return np.rint(np.asarray(t) * 1e9).astype(np.int64)


def free_port() -> int:
    """A localhost port nothing listens on (bound, read, closed)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rerun_cli() -> str:
    exe = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    assert Path(exe).exists(), "the rerun CLI comes with rerun-sdk"
    return exe


SCENARIO = dataclasses.replace(scenarios.pulse(), duration=2.0)


@pytest.fixture(scope="module")
def result() -> RunResult:
    return run(SCENARIO, RunSettings(mode="full"))


@pytest.fixture(scope="module")
def rrd_path(result, tmp_path_factory) -> Path:
    return record(result, tmp_path_factory.mktemp("rec") / "pulse.rrd")


@pytest.fixture(scope="module")
def rrd(rrd_path) -> Rrd:
    return Rrd(rrd_path)


def expected_rows(result: RunResult, rate: str) -> int:
    return {"physics": result.t_phys.size, "mpc": result.t.size}[rate]


def check_rows(rrd: Rrd, result: RunResult) -> None:
    for path, rate in entity_paths().items():
        if rate == "static":
            assert path in rrd.static and path not in rrd.temporal, path
        else:
            assert rrd.rows(path) == expected_rows(result, rate), path


def check_values(rrd: Rrd, result: RunResult) -> None:
    """The recorded series are the run's arrays (float64 scalars exact, float32 geometry)."""
    spm = result.t_phys.size // result.t.size
    for i, a in enumerate("xyz"):
        np.testing.assert_array_equal(rrd.scalars(f"plots/position/{a}"), result.pos[:, i])
        np.testing.assert_array_equal(rrd.scalars(f"plots/reference/{a}"), result.r_d[:, i])
    # the position error p - r_d at the MPC instants, per axis and its norm
    err = result.pos[::spm] - result.r_d
    for i, a in enumerate("xyz"):
        np.testing.assert_array_equal(rrd.scalars(f"plots/error/{a}"), err[:, i])
    np.testing.assert_allclose(
        rrd.scalars("plots/error/norm"), np.linalg.norm(err, axis=1), rtol=1e-15
    )
    np.testing.assert_array_equal(rrd.times("plots/error/norm"), ns(result.t))
    np.testing.assert_array_equal(rrd.scalars("plots/tilt/cmd"), tilt_deg(result.f_cmd))
    np.testing.assert_array_equal(rrd.scalars("plots/tilt/act"), tilt_deg(result.f_act))
    np.testing.assert_allclose(
        rrd.scalars("plots/thrust/cmd"), np.linalg.norm(result.f_cmd, axis=1), rtol=1e-15
    )
    np.testing.assert_array_equal(rrd.scalars("plots/qp/iterations"), result.qp_iter)
    np.testing.assert_allclose(rrd.scalars("plots/qp/solve_us"), result.qp_time * 1e6)
    for i in range(4):
        np.testing.assert_array_equal(rrd.scalars(f"plots/rotors/{i + 1}"), result.rotor[:, i])
    cfg = result.mpc_config
    assert np.all(rrd.scalars("plots/tilt/limit") == math.degrees(cfg.phi_max))
    assert np.all(rrd.scalars("plots/thrust/f_min") == cfg.f_min)
    assert np.all(rrd.scalars("plots/thrust/f_max") == cfg.f_max)
    # pose: translation and the quaternion converted from MuJoCo's wxyz to Rerun's xyzw
    trans = rrd.vec3("world/vehicle", "Transform3D:translation")
    quat = rrd.vec3("world/vehicle", "Transform3D:quaternion")
    np.testing.assert_allclose(trans, result.pos, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(quat, result.quat[:, [1, 2, 3, 0]], atol=1e-7)
    # arrows from the vehicle position, scaled thrust vectors
    np.testing.assert_allclose(
        rrd.vec3("world/thrust_act", "Arrows3D:vectors") / THRUST_ARROW_SCALE,
        result.f_act,
        rtol=1e-6,
        atol=1e-5,
    )
    np.testing.assert_allclose(
        rrd.vec3("world/thrust_act", "Arrows3D:origins"), result.pos, rtol=1e-6, atol=1e-6
    )
    np.testing.assert_allclose(
        rrd.vec3("world/thrust_cmd", "Arrows3D:vectors") / THRUST_ARROW_SCALE,
        result.f_cmd,
        rtol=1e-6,
        atol=1e-5,
    )
    np.testing.assert_allclose(
        rrd.vec3("world/thrust_cmd", "Arrows3D:origins"), result.pos[::spm], atol=1e-6
    )
    np.testing.assert_allclose(
        rrd.vec3("world/target", "Points3D:positions"), result.r_d, atol=1e-6
    )
    pred = np.array([r[0] for r in rrd.column("world/prediction", "LineStrips3D:strips")])
    assert pred.shape == result.y_pred.shape
    np.testing.assert_allclose(pred, result.y_pred, rtol=1e-6, atol=1e-6)
    # the trajectory: row k ends at the position at its own time
    traj = [np.array(r[0]) for r in rrd.column("world/trajectory", "LineStrips3D:strips")]
    t_traj = rrd.times("world/trajectory")
    t_phys = ns(result.t_phys)
    ends = np.searchsorted(t_phys, t_traj)
    np.testing.assert_array_equal(t_phys[ends], t_traj)
    np.testing.assert_allclose([s[-1] for s in traj], result.pos[ends], atol=1e-6)
    np.testing.assert_allclose(traj[-1], result.pos[(result.t.size - 1) * spm :], atol=1e-6)


# ----------------------------------------------------------------------------- offline file
def test_every_promised_path_and_nothing_else(rrd):
    promised = set(entity_paths())
    assert promised <= rrd.paths()
    assert rrd.paths() - promised == {"__properties"}
    geoms = {p for p in promised if p.startswith("world/vehicle/")}
    names = {f"world/vehicle/{n}" for n in ("frame", "arm1", "arm2", "arm3", "arm4")}
    names |= {f"world/vehicle/rotor{i}" for i in range(1, 5)}
    assert geoms == names


def test_row_counts_match_the_run(rrd, result):
    assert result.t_phys.size == 2000 and result.t.size == 40
    check_rows(rrd, result)


def test_time_columns_are_the_run_times_in_rounded_nanoseconds(rrd, result):
    for path, rate in ENTITY_PATHS.items():
        if rate == "physics":
            np.testing.assert_array_equal(rrd.times(path), ns(result.t_phys), err_msg=path)
        elif rate == "mpc" and path != "world/trajectory":
            np.testing.assert_array_equal(rrd.times(path), ns(result.t), err_msg=path)
    # the trajectory row k (k >= 1) lies at t_k; the last at the final physics time
    t_traj = rrd.times("world/trajectory")
    np.testing.assert_array_equal(t_traj[:-1], ns(result.t[1:]))
    assert t_traj[-1] == ns(result.t_phys[-1])


def test_values_match_the_run(rrd, result):
    check_values(rrd, result)


def test_quaternion_is_reordered_not_copied(rrd, result):
    quat = rrd.vec3("world/vehicle", "Transform3D:quaternion")
    # near hover w ~ 1: it must sit last (xyzw), not first (MuJoCo's wxyz)
    assert np.all(quat[:, 3] > 0.99) and np.all(np.abs(quat[:, 0]) < 0.1)
    assert np.abs(result.quat[:, 1:]).max() > 1e-4  # the attitude really moves in this run


def test_trajectory_covers_the_whole_flown_path(rrd, result):
    traj = [np.array(r[0]) for r in rrd.column("world/trajectory", "LineStrips3D:strips")]
    spm = result.t_phys.size // result.t.size
    # consecutive segments share their joint point; together they are pos[0..n-1] once each
    joined = np.vstack([traj[0]] + [s[1:] for s in traj[1:]])
    np.testing.assert_allclose(joined, result.pos, atol=1e-6)
    assert all(len(s) == spm + 1 for s in traj[:-1])


def test_vehicle_geoms_come_from_the_mjcf(rrd):
    """Capsule endpoints and rotor centres, against the XML (not the compiled model)."""
    root = ET.parse(VEHICLE_XML).getroot()
    body = root.find(".//body[@name='quadrotor']")
    for geom in body.findall("geom"):
        name = geom.get("name")
        entity = f"world/vehicle/{name}"
        if geom.get("fromto"):
            a, b = np.array(geom.get("fromto").split(), float).reshape(2, 3)
            start = np.array(rrd.column(entity, "Capsules3D:translations", static=True)[0][0])
            length = rrd.column(entity, "Capsules3D:lengths", static=True)[0][0]
            x, y, z, w = rrd.column(entity, "Capsules3D:quaternions", static=True)[0][0]
            axis = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
            end = start + length * axis
            assert math.isclose(length, np.linalg.norm(b - a), rel_tol=1e-6), name
            ends = sorted([tuple(np.round(start, 5)), tuple(np.round(end, 5))])
            assert ends == sorted([tuple(np.round(a, 5)), tuple(np.round(b, 5))]), name
        elif name.startswith("rotor"):
            centre = rrd.column(entity, "Cylinders3D:centers", static=True)[0][0]
            np.testing.assert_allclose(centre, np.array(geom.get("pos").split(), float), atol=1e-6)
        else:
            assert rrd.column(entity, "Boxes3D:half_sizes", static=True)[0][0]


def test_blueprint_is_in_the_file(rrd_path):
    reader = RrdReader(rrd_path)
    (bp,) = reader.blueprints()
    paths = {c.entity_path for c in reader.stream(store=bp)}
    views = {p for p in paths if p.startswith("/view/") and p.count("/") == 2}
    # the 3D scene + position, position error, tilt, thrust, rotors, QP time, QP iters
    assert len(views) == 8
    assert any(p.endswith("/overrides/world/trajectory/visualizers") for p in paths)


def _blueprint_fields(path: Path) -> dict[str, list]:
    """Every component of the file's blueprint store -> its values (all views pooled)."""
    reader = RrdReader(path)
    (bp,) = reader.blueprints()
    out: dict[str, list] = defaultdict(list)
    for chunk in reader.stream(store=bp):
        batch = chunk.to_record_batch()
        for field in batch.schema:
            if ":" in field.name:
                out[field.name].extend(batch.column(field.name).to_pylist())
    return out


def test_blueprint_frames_the_reference_and_keeps_legends_off_the_start(rrd_path, result):
    bp = _blueprint_fields(rrd_path)
    # the camera looks at the centre of the reference path from outside its bounding sphere
    (target,) = bp["EyeControls3D:look_target"]
    (eye,) = bp["EyeControls3D:position"]
    lo, hi = result.r_d.min(axis=0), result.r_d.max(axis=0)
    np.testing.assert_allclose(target[0], (lo + hi) / 2, atol=1e-5)
    radius = max(np.linalg.norm(hi - lo) / 2, 1.0)
    assert np.linalg.norm(np.subtract(eye[0], target[0])) > 2 * radius
    # every plot has its legend in a right-hand corner (the start of the run is on the left)
    right = {
        rr.blueprint.components.Corner2D.RightTop,
        rr.blueprint.components.Corner2D.RightBottom,
    }
    corners = bp["PlotLegend:corner"]
    assert len(corners) == 7 and all(c[0] in {int(x.value) for x in right} for c in corners)
    # the time panel follows the newest data: a file opens with the whole flown path drawn
    assert bp["TimePanelBlueprint:play_state"] == [
        [int(rr.blueprint.components.PlayState.Following.value)]
    ]


def _rgba(color) -> int:
    r, g, b, *a = (round(c * 255) for c in color)
    return (r << 24) | (g << 16) | (b << 8) | (a[0] if a else 255)


def test_flown_path_and_reference_have_clearly_different_colours(rrd):
    traj = rrd.column("world/trajectory", "LineStrips3D:colors", static=True)
    ref = rrd.column("world/reference", "LineStrips3D:colors", static=True)
    marks = rrd.column("world/reference/marks", "Points3D:colors", static=True)
    assert traj == [[_rgba(recorder.TRAJECTORY_COLOR)]]
    assert ref == [[_rgba(recorder.REFERENCE_COLOR)]] and marks == ref
    a, b = np.array(recorder.TRAJECTORY_COLOR[:3]), np.array(recorder.REFERENCE_COLOR[:3])
    assert np.linalg.norm(a - b) > 0.5  # orange against pale blue, not two blues
    # the flown path is drawn thicker than the reference line, under the reference's beads
    (t_radius,) = rrd.column("world/trajectory", "LineStrips3D:radii", static=True)
    (r_radius,) = rrd.column("world/reference", "LineStrips3D:radii", static=True)
    (m_radius,) = rrd.column("world/reference/marks", "Points3D:radii", static=True)
    assert r_radius[0] < t_radius[0] < m_radius[0]


def test_rerun_cli_verifies_the_file(rrd_path):
    out = subprocess.run(
        [rerun_cli(), "rrd", "verify", str(rrd_path)], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr


def test_a_failed_record_leaves_the_earlier_file_intact(result, rrd_path, tmp_path, monkeypatch):
    target = tmp_path / "run.rrd"
    shutil.copy(rrd_path, target)
    before = target.read_bytes()

    def boom(*args, **kwargs):
        raise RuntimeError("disk full (simulated)")

    monkeypatch.setattr(recorder_columns, "_send_forces", boom)  # record() sends through it
    with pytest.raises(RuntimeError, match="simulated"):
        record(result, target)
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.rrd"]  # no temp file left


def test_strict_mode_turns_a_length_mismatch_into_an_error(result, tmp_path):
    bad = dataclasses.replace(result, pos=result.pos[:-1])
    strict_before = rr.strict_mode()
    with pytest.raises(ValueError, match="same length"):
        record(bad, tmp_path / "bad.rrd")
    assert not list(tmp_path.iterdir())
    assert rr.strict_mode() == strict_before  # the process-wide flag is restored


def test_ideal_mode_records_too(tmp_path):
    res = run(SCENARIO, RunSettings(mode="ideal"))
    rrd = Rrd(record(res, tmp_path / "ideal.rrd"))
    check_rows(rrd, res)
    assert np.all(rrd.scalars("plots/rotors/1") == 0.0)  # no rotors in the paper's plant


def test_wxyz_to_xyzw():
    q = np.array([[0.5, 0.1, 0.2, 0.3]])
    np.testing.assert_array_equal(recorder.wxyz_to_xyzw(q), [[0.1, 0.2, 0.3, 0.5]])


# ----------------------------------------------------------------------------- live
def test_unreachable_viewer_warns_once_and_loses_nothing(result, tmp_path):
    url = f"rerun+http://127.0.0.1:{free_port()}/proxy"
    out = tmp_path / "live.rrd"
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        live = LiveRecorder(connect=url, path=out, scenario=SCENARIO)
        res = run(SCENARIO, RunSettings(mode="full"), observer=live.on_sample)
        assert live.finish(res) == out
    elapsed = time.perf_counter() - t0
    ours = [w for w in caught if issubclass(w.category, ViewerUnavailableWarning)]
    assert len(ours) == 1, [str(w.message) for w in caught]
    assert url in str(ours[0].message) and str(out) in str(ours[0].message)
    assert not live.streaming
    # Rerun's own gRPC client would block ~5 s on connect and ~5 s on close: the recorder adds
    # far less than one such block to the run's own time (measured beside it, so a loaded machine
    # slows both alike)
    assert elapsed < res.wall_s + 4.0, (elapsed, res.wall_s)
    # the run is complete and the same as without an observer
    for name in ("pos", "quat", "f_cmd", "y_pred", "rotor"):
        np.testing.assert_array_equal(getattr(res, name), getattr(result, name), err_msg=name)
    # the file has exactly what record() writes
    rrd = Rrd(out)
    assert set(entity_paths()) <= rrd.paths()
    check_rows(rrd, res)
    check_values(rrd, res)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["live.rrd"]


@pytest.mark.parametrize("latency_s", [0.0, 0.05])
def test_live_file_only_has_the_same_rows_as_record(latency_s, tmp_path):
    out = tmp_path / "live.rrd"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no viewer asked for: no warning either
        live = LiveRecorder(path=out, latency_s=latency_s)  # no scenario: limits come at the end
        res = run(SCENARIO, RunSettings(mode="full"), observer=live.on_sample)
        live.finish(res)
    rrd = Rrd(out)
    check_rows(rrd, res)
    check_values(rrd, res)
    # the live trail is segments between MPC samples, but ends where the vehicle was
    t = rrd.times("world/trajectory")
    np.testing.assert_array_equal(t[:-1], ns(res.t[1:]))


@pytest.mark.skipif(not hasattr(os, "killpg"), reason="needs POSIX process groups")
@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # the server's file, cut by SIGTERM
def test_streaming_to_a_running_server_delivers_every_row(tmp_path):
    """A save-only Rerun gRPC server on 127.0.0.1 stands in for a viewer (no display needed)."""
    port = free_port()
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    served, saved = tmp_path / "served.rrd", tmp_path / "saved.rrd"
    # `rerun` is a Python wrapper that runs the real binary as a child: give the pair a process
    # group of its own and end that group, or the binary outlives the test.
    server = subprocess.Popen(
        [rerun_cli(), "--port", str(port), "--bind", "127.0.0.1", "--save", str(served)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 20
        while not recorder.viewer_reachable(url, 0.2):
            if server.poll() is not None or time.monotonic() > deadline:
                pytest.skip("the rerun CLI could not start a gRPC server here")
            time.sleep(0.1)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            live = LiveRecorder(connect=url, path=saved, scenario=SCENARIO)
            assert live.streaming and live.url == url
            res = run(SCENARIO, RunSettings(mode="full"), observer=live.on_sample)
            t0 = time.perf_counter()
            live.finish(res)
            assert time.perf_counter() - t0 < 5.0
        # the server writes what it received on its own schedule: wait until the file settles
        size, deadline = -1, time.monotonic() + 10
        while time.monotonic() < deadline:
            time.sleep(0.3)
            now = served.stat().st_size if served.exists() else 0
            if now == size and now > 0:
                break
            size = now
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=20)
    check_rows(Rrd(saved), res)
    check_rows(Rrd(served), res)


def test_live_without_viewer_or_file_is_a_no_op():
    with pytest.warns(ViewerUnavailableWarning, match="no Rerun viewer"):
        live = LiveRecorder(connect=f"rerun+http://127.0.0.1:{free_port()}/proxy")
    res = run(SCENARIO, RunSettings(mode="full"), observer=live.on_sample)
    assert live.finish(res) is None
    assert res.t.size == 40


def test_spawn_without_a_display_warns_and_never_spawns(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")

    def no_spawn(*args, **kwargs):
        raise AssertionError("spawn must not be called without a display")

    monkeypatch.setattr(rr, "spawn", no_spawn)
    with pytest.warns(ViewerUnavailableWarning, match="no display"):
        live = LiveRecorder(spawn=True)
    assert live.rec is None and not live.streaming


def test_a_streaming_error_warns_once_and_finish_completes_the_file(tmp_path, monkeypatch):
    real = recorder_live._send_mpc
    calls = {"n": 0}

    def flaky(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise RuntimeError("stream broke (simulated)")
        return real(*args, **kwargs)

    monkeypatch.setattr(recorder_live, "_send_mpc", flaky)  # the live stream sends through it
    out = tmp_path / "live.rrd"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        live = LiveRecorder(path=out, latency_s=0.0)
        res = run(SCENARIO, RunSettings(mode="full"), observer=live.on_sample)
        live.finish(res)
    ours = [w for w in caught if issubclass(w.category, ViewerUnavailableWarning)]
    assert len(ours) == 1 and "simulated" in str(ours[0].message)
    rrd = Rrd(out)
    for path, rate in ENTITY_PATHS.items():
        if path.startswith(("plots/reference", "plots/qp", "world/prediction")):
            assert rrd.rows(path) == expected_rows(res, rate), path  # sent once, by finish()
        elif rate != "static":
            assert rrd.rows(path) >= expected_rows(res, rate), path
    np.testing.assert_array_equal(np.unique(rrd.times("plots/tilt/cmd")), ns(res.t))


def test_viewer_reachable_and_url_checks():
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        port = server.getsockname()[1]
        assert recorder.viewer_reachable(f"rerun+http://127.0.0.1:{port}/proxy")
    assert not recorder.viewer_reachable(f"rerun+http://127.0.0.1:{free_port()}/proxy")
    with pytest.raises(ValueError, match="viewer URL"):
        LiveRecorder(connect="http://127.0.0.1:9876")
