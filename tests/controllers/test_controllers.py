"""The controller interface: the built-ins and a user's controller through the same door, bad
controllers as bad input or as a run's status, and the SE(3) baseline."""

import json
import math
import os
import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadmpc.errors import ConfigError
from quadmpc.mpc.controller import MPC
from quadmpc.sim.baselines.se3 import attitude_from_force, body_z_axis, limit_force
from quadmpc.sim.control import loader
from quadmpc.sim.run import metrics, scenarios
from quadmpc.sim.run.cascade import RunSettings, run

# make test, not make test-fast: closed-loop runs of whole scenarios
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "pd_controller.py"


def quadmpc(
    *argv: str, cwd: Path | None = None, timeout: float = 120
) -> subprocess.CompletedProcess:
    """The console script in a fresh process, as the README shows it."""
    exe = Path(sys.executable).parent / "quadmpc"
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST")}
    return subprocess.run(
        [str(exe), *argv], capture_output=True, text=True, timeout=timeout, cwd=cwd, env=env
    )


def _short(name: str = "pulse", duration: float = 2.0):
    sc = scenarios.get(name)
    return replace(sc, duration=duration, settle_time=min(sc.settle_time, duration / 2))


# ----------------------------------------------------------------------------- the user's path
def test_the_example_controller_flies_the_spiral_from_the_command_line(tmp_path):
    """README: `quadmpc run spiral --preview --controller examples/pd_controller.py:make`."""
    p = quadmpc(
        "run", "spiral", "--preview", "--controller", "examples/pd_controller.py:make",
        "--out", str(tmp_path), cwd=ROOT, timeout=300,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    (folder,) = tmp_path.iterdir()
    assert folder.name == "spiral-full-preview-pd_controller-make"
    m = json.loads((folder / "metrics.json").read_text())
    assert m["status"] == "ok"
    assert m["rms_error_settled_m"] < 0.01  # measured 0.04 cm (full feed-forward)
    assert m["violations_cmd"]["count"] == 0  # it clips its own thrust to the cone
    assert m["controller_median_us"] > 0 and m["controller_p99_us"] >= m["controller_median_us"]
    head = (folder / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert "ctrl_us" in head


def test_a_controller_file_in_a_scenario_is_relative_to_the_scenario_and_takes_its_table(
    tmp_path,
):
    (tmp_path / "ctl").mkdir()
    (tmp_path / "ctl" / "mine.py").write_text(EXAMPLE.read_text())
    toml = tmp_path / "s.toml"
    toml.write_text(
        "base = 'pulse'\nduration = 3.0\nsettle_time = 1.0\n"
        "[run]\ncontroller = 'ctl/mine.py:make'\n[controller]\nkp = 9.0\nkd = 5.0\n"
    )
    p = quadmpc("run", "--config", str(toml), "--out", str(tmp_path / "o"), cwd=ROOT)
    assert p.returncode == 0, p.stderr
    folder = tmp_path / "o" / "s-full-mine-make"
    cfg = (folder / "config.toml").read_text()
    assert "[controller]" in cfg and "kp = 9.0" in cfg
    # config.toml reruns the same controller with the same table
    again = quadmpc("run", "--config", str(folder / "config.toml"), "--out", str(tmp_path / "p"))
    assert again.returncode == 0, again.stderr


def test_the_mpc_through_the_interface_is_the_mpc_itself():
    """No private path: the MPC stepped by hand on the states and commands the run logged gives
    every logged thrust, bit for bit."""
    sc = _short("pulse", 3.0)
    res = run(sc, RunSettings(mode="full"))
    mpc = MPC(res.mpc_config)
    for k in range(res.t.size):
        step = mpc.step(res.x_est[k], res.r_d[k])
        np.testing.assert_array_equal(step.thrust, res.f_cmd[k])
        np.testing.assert_array_equal(step.y_pred, res.y_pred[k])


def test_a_controller_with_its_own_period_is_called_at_it(tmp_path):
    f = tmp_path / "fast.py"
    f.write_text(
        textwrap.dedent(
            """
            from quadmpc.sim.control import ThrustCommand

            class Fast:
                period = 0.01
                calls = 0

                def update(self, obs):
                    Fast.calls += 1
                    m, g = obs.limits.mass, obs.limits.g
                    e = obs.reference.position[0] - obs.state.position
                    return ThrustCommand(thrust=m * (4 * e - 3 * obs.state.velocity + [0, 0, g]))

            def make():
                return Fast()
            """
        )
    )
    res = run(_short(), RunSettings(mode="ideal", controller=f"{f}:make"))
    assert res.status == "ok"
    assert res.f_cmd_ctrl.shape == (200, 3)  # 2 s at 100 Hz
    n = np.arange(res.t_phys.size)
    np.testing.assert_array_equal(res.f_act, res.f_cmd_ctrl[n // 10])  # ideal: applied as is
    f.write_text(f.read_text().replace("period = 0.01", "period = 0.0015"))
    with pytest.raises(ConfigError, match=r"period 0.0015 s must be a whole multiple"):
        run(_short(), RunSettings(mode="ideal", controller=f"{f}:make"))


# ----------------------------------------------------------------------------- bad controllers
BAD_LOADS = [
    ("nonsense", None, r"controller must be one of mpc, px4, se3"),
    ("no_such_module_qmpc:make", None, r"cannot import module 'no_such_module_qmpc'"),
    ("missing.py:make", None, r"no such file .*missing.py"),
    ("c.py:make", "def make(:\n", r"importing c.py raised SyntaxError"),
    ("c.py:make", "raise RuntimeError('boom')\n", r"importing c.py raised RuntimeError: boom \(c.py line 1\)"),  # noqa: E501
    ("c.py:other", "def make():\n    pass\n", r"c.py has no 'other'"),
    ("c.py:make", "make = 3\n", r"make is not callable"),
    ("c.py:make", "def make():\n    return 3\n", r"returned a int, which has no update"),
    ("c.py:make", "def make(gain):\n    return 3\n", r"the factory rejected the \[controller\] table"),  # noqa: E501
]  # fmt: skip


@pytest.mark.parametrize(("spec", "source", "match"), BAD_LOADS)
def test_a_controller_that_does_not_load_is_bad_input_before_anything_runs(
    tmp_path, spec, source, match
):
    if source is not None:
        (tmp_path / "c.py").write_text(source)
    out = tmp_path / "out"
    p = quadmpc("run", "pulse", "--controller", spec, "--out", str(out), cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr
    lines = [x for x in p.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("quadmpc: "), p.stderr
    assert __import__("re").search(match, lines[0]), lines[0]
    assert not out.exists()  # nothing ran, nothing written


def test_a_factory_that_rejects_the_table_from_a_file_is_one_line(tmp_path):
    (tmp_path / "c.py").write_text(EXAMPLE.read_text())
    toml = tmp_path / "s.toml"
    toml.write_text("base = 'pulse'\n[run]\ncontroller = 'c.py:make'\n[controller]\ngain = 2\n")
    p = quadmpc("run", "--config", str(toml), "--out", str(tmp_path / "o"))
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert "rejected the [controller] table ['gain']" in p.stderr
    assert "unexpected keyword argument 'gain'" in p.stderr


FAILING = {
    "raises": ("raise ZeroDivisionError('no')", r"controller raised ZeroDivisionError: no \(.*bad.py line \d+\)"),  # noqa: E501
    "nan": ("return ThrustCommand(thrust=[0.0, float('nan'), 9.81])", r"a bad ThrustCommand: thrust must be 3 finite real numbers \[N\] .*got a non-finite \[0.0, nan, 9.81\]"),  # noqa: E501
    "shape": ("return ThrustCommand(thrust=[0.0, 9.81])", r"a bad ThrustCommand: thrust must be 3 finite real numbers .*got shape \(2,\)"),  # noqa: E501
    "type": ("return {'thrust': [0, 0, 9.81]}", r"a dict, expected a ThrustCommand or an AttitudeCommand"),  # noqa: E501
    "quat": ("return AttitudeCommand(thrust=9.81, quaternion=[0, 0, 0, 0])", r"a bad AttitudeCommand: quaternion must be 4 finite real numbers \(w, x, y, z\) with norm > 1e-9, got \[0.0, 0.0, 0.0, 0.0\]"),  # noqa: E501
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(FAILING))
def test_a_controller_that_fails_during_the_run_ends_it_with_status_error(tmp_path, case):
    body, match = FAILING[case]
    (tmp_path / "bad.py").write_text(
        textwrap.dedent(
            f"""
            from quadmpc.sim.control import AttitudeCommand, ThrustCommand

            class Bad:
                def update(self, obs):
                    if obs.t >= 1.0:
                        {body}
                    return ThrustCommand(thrust=[0.0, 0.0, obs.limits.mass * obs.limits.g])

            def make():
                return Bad()
            """
        )
    )
    out = tmp_path / "out"
    p = quadmpc("run", "pulse", "--controller", "bad.py:make", "--out", str(out), cwd=tmp_path)
    assert p.returncode == 4, p.stderr  # documented: a controller failed during a run
    assert "Traceback" not in p.stderr
    folder = out / "pulse-full-bad-make"
    m = json.loads((folder / "metrics.json").read_text())
    assert m["status"] == "error"
    assert __import__("re").search(match, m["error"]), m["error"]
    rows = (folder / "timeseries.csv").read_text().splitlines()
    assert len(rows) == 1 + 20  # the header and t = 0 .. 0.95 s: the run ended at 1 s
    assert "the controller failed at t = 1.000 s" in p.stderr


def test_loader_resolves_relative_files_against_the_base_and_keeps_modules():
    assert loader.resolve_spec("mpc") == "mpc"
    assert loader.resolve_spec("pkg.mod:make") == "pkg.mod:make"
    assert (
        loader.resolve_spec("a/b.py:make", base="/x/y") == f"{Path('/x/y/a/b.py').resolve()}:make"
    )
    with pytest.raises(ConfigError, match="controller must be one of"):
        loader.resolve_spec("pkg.mod")  # no factory named
    with pytest.raises(ConfigError, match="controller must be one of"):
        loader.resolve_spec("pkg.mod:1x")
    assert loader.controller_label("/x/y/pd_controller.py:make") == "pd_controller-make"
    assert loader.controller_label("my.pkg.ctl:factory") == "ctl-factory"


# ----------------------------------------------------------------------------- SE(3)
def test_se3_force_limit_keeps_the_paper_limits_and_vertical_priority():
    rng = np.random.default_rng(3)
    f_min, f_max, phi = 2.0, 13.0, math.radians(12.0)
    for f in rng.normal(scale=[8.0, 8.0, 10.0], size=(2000, 3)) + np.array([0.0, 0.0, 9.81]):
        g = limit_force(f, f_min, f_max, phi)
        assert g[2] >= f_min - 1e-12 and np.linalg.norm(g) <= f_max + 1e-9
        assert math.hypot(g[0], g[1]) <= math.tan(phi) * g[2] + 1e-9
        if f_min <= f[2] <= f_max:
            assert g[2] == f[2]  # the vertical part is kept whenever it is inside its range
        if math.hypot(g[0], g[1]) > 1e-9:  # the horizontal direction is kept
            np.testing.assert_allclose(g[:2] / np.linalg.norm(g[:2]), f[:2] / np.linalg.norm(f[:2]))


def test_se3_attitude_puts_body_z_along_the_force_with_the_heading_asked():
    """Against scipy: R_d is a rotation whose third column is f/|f| and whose first column's
    horizontal projection points at yaw (Lee eq. 12-13)."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        f = rng.normal(size=3) + np.array([0.0, 0.0, 3.0])
        yaw = rng.uniform(-math.pi, math.pi)
        q = attitude_from_force(f, yaw)
        R = Rotation.from_quat(q, scalar_first=True).as_matrix()
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(R[:, 2], f / np.linalg.norm(f), atol=1e-12)
        np.testing.assert_allclose(body_z_axis(q), R[:, 2], atol=1e-12)
        # b_2d = b_3d x b_1d / |.|: b_2 is normal to the desired heading b_1d, and b_1 is b_1d
        # projected on the plane normal to b_3 (so it points the heading's way)
        b1d = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        assert abs(R[:, 1] @ b1d) < 1e-12
        assert R[:, 0] @ b1d > 0.0


@pytest.mark.parametrize("mode", ["ideal", "full"])
def test_se3_tracks_the_helix_with_feed_forward_inside_the_limits(mode):
    sc = replace(scenarios.get("spiral"), duration=10.0, settle_time=5.0)
    res = run(sc, RunSettings(mode=mode, controller="se3", preview=True))
    m = metrics.compute(res)
    assert res.status == "ok"
    assert m["rms_error_settled_m"] < 0.005  # measured 0.01 cm ideal, 0.03 cm full
    assert m["violations_cmd"]["count"] == 0
    assert m["max_tilt_cmd_deg"] <= 12.0 + 1e-9


def test_reproduce_adds_a_users_controller_and_se3_to_the_comparison(tmp_path, monkeypatch):
    import quadmpc.sim.cli as cli
    from quadmpc.sim.output import comparison as cmp
    from quadmpc.sim.run import reproduce as rep

    short = [(replace(sc, duration=3.0, settle_time=0.0), st) for sc, st in rep.reproduce_plan()]
    monkeypatch.setattr(rep, "reproduce_plan", lambda: short[:1])

    def plan(controllers=()):
        return [
            c._replace(run=(replace(c.run[0], duration=3.0), c.run[1]) if c.run else None)
            for c in cmp.comparison_plan(controllers)
            if c.scenario == "pulse" and c.mode == "full"
        ]

    monkeypatch.setattr(rep, "comparison_plan", plan)
    out = tmp_path / "rep"
    assert cli.main(["reproduce", "--out", str(out), "--controller", f"{EXAMPLE}:make"]) == 0
    report = (out / "report.md").read_text()
    assert "| pulse | full | SE(3) |" in report
    assert "| pulse | full | pd_controller-make |" in report
    for name in ("pulse-full-se3", "pulse-full-pd_controller-make"):
        m = json.loads((out / name / "metrics.json").read_text())
        assert m["status"] == "ok"
    # a spec that does not load is one line and exit 2, before any run
    p = quadmpc("reproduce", "--out", str(tmp_path / "r2"), "--controller", "nope.py:make")
    assert p.returncode == 2 and "no such file" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "r2").exists()


def test_a_study_grids_over_the_builtins_and_the_example_file_on_the_same_draws(tmp_path):
    """Done-when of the issue: a study over mpc, px4, se3 and examples/pd_controller.py."""
    import quadmpc as api  # (this file's quadmpc() is the command)

    study = tmp_path / "four.toml"
    study.write_text(
        f'name = "four"\nbase = "spiral"\nseed = 3\nruns = 2\n'
        f'[set]\nduration = 3.0\nsettle_time = 1.0\n"run.preview" = true\n'
        f'[grid]\n"run.controller" = ["mpc", "px4", "se3", "{EXAMPLE}:make"]\n'
        f'[random]\n"initial_position" = {{ normal = {{ mean = [2, 0, 1], std = [0.1, 0.1, 0.1] }} }}\n'  # noqa: E501
    )
    rows = api.study(study, tmp_path / "out", jobs=2).table.to_pylist()
    assert [r["status"] for r in rows] == ["ok"] * 8
    for draw in (0, 1):
        same = [r for r in rows if r["draw"] == draw]
        assert len({r["seed"] for r in same}) == 1
        assert len({r["initial_position[0]"] for r in same}) == 1
    example = [r for r in rows if r["run.controller"].endswith("pd_controller.py:make")]
    assert len(example) == 2 and all(r["rms_error_settled_m"] < 0.05 for r in example)
