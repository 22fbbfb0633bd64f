"""The controller interface's contract against hostile controllers (issue 24, items 6-8 and 10):
a controller cannot change the simulation or its logs, ``sys.exit`` in its code is its own
failure (not the process's exit code), and every field of its command is checked once, with an
error naming the field and its range."""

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

from quadmpc.errors import ConfigError
from quadmpc.sim.control import AttitudeCommand, ThrustCommand, interface
from quadmpc.sim.control.interface import Limits
from quadmpc.sim.run import scenarios
from quadmpc.sim.run.cascade import RunSettings, Simulation, run

# make test, not make test-fast: studies, controllers and vehicles end to end
pytestmark = pytest.mark.slow

LIMITS = Limits(mass=1.0, g=9.81, f_min=2.0, f_max=10.0, phi_max=0.5)


def quadmpc(*argv: str, cwd: Path, timeout: float = 180) -> subprocess.CompletedProcess:
    """The console script in a fresh process."""
    exe = Path(sys.executable).parent / "quadmpc"
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST")}
    return subprocess.run(
        [str(exe), *argv], capture_output=True, text=True, timeout=timeout, cwd=cwd, env=env
    )


def _short(name: str = "pulse", duration: float = 1.0):
    sc = scenarios.get(name)
    return replace(sc, duration=duration, settle_time=min(sc.settle_time, duration / 2))


# ------------------------------------------------------------------ item 6: read-only observation
def _arrays(obs) -> dict[str, np.ndarray]:
    s, r = obs.state, obs.reference
    return {
        "state.position": s.position,
        "state.velocity": s.velocity,
        "state.quaternion": s.quaternion,
        "state.body_rates": s.body_rates,
        "state.x": s.x,
        "reference.t": r.t,
        "reference.position": r.position,
        "reference.velocity": r.velocity,
        "reference.acceleration": r.acceleration,
        "reference.yaw": r.yaw,
    }


def _pd(obs) -> ThrustCommand:
    m, g = obs.limits.mass, obs.limits.g
    e = obs.reference.position[0] - obs.state.position
    return ThrustCommand(thrust=m * (4 * e - 3 * obs.state.velocity + np.array([0.0, 0.0, g])))


def _fly(settings: RunSettings, vandal: bool, jit: str, monkeypatch) -> tuple:
    """A PD controller flown through Simulation (as ``run`` drives it); the vandal computes the
    same command, then writes 99 into every array of the observation, in every way numpy
    allows, and counts the writes that went through."""
    monkeypatch.setenv("QUADMPC_JIT", jit)
    sim = Simulation(_short(duration=2.0), settings)  # the pulse steps at t = 1 s
    obs = sim.start()
    assert (sim.loop.kernels is not None) == (jit == "1" and settings.mode == "full")
    written = []
    while obs is not None:
        cmd = _pd(obs)
        if vandal:
            for name, a in _arrays(obs).items():
                for how in ("a[...] = 99", "a += 99", "np.copyto(a, 99)"):
                    try:
                        exec(how, {"a": a, "np": np})
                        written.append((name, how))
                    except ValueError:
                        pass
        obs = sim.send(cmd)
    return sim.result(), written


@pytest.mark.parametrize(
    ("mode", "jit"), [("ideal", "0"), ("full", "0"), ("full", "1")], ids=["ideal", "python", "jit"]
)
def test_a_controller_cannot_write_into_the_simulation_or_its_logs(monkeypatch, mode, jit):
    """Both loops (the Python loop and the compiled one): every write into an observation's
    array is refused, and the run's logs equal those of a run whose controller writes nothing
    (before, obs.state.position[0] = 99 became the true position of every logged row)."""
    settings = RunSettings(mode=mode)
    clean, _ = _fly(settings, False, jit, monkeypatch)
    dirty, written = _fly(settings, True, jit, monkeypatch)
    assert written == []
    assert dirty.status == clean.status == "ok"
    for name in ("x", "x_est", "r_d", "f_cmd", "mrp_ref", "pos", "quat", "rotor", "y_pred"):
        np.testing.assert_array_equal(getattr(dirty, name), getattr(clean, name), err_msg=name)
    assert np.abs(dirty.x).max() < 20.0 and not (dirty.x == 99).any()  # r0 = (0, 0, 10) m


def test_a_write_into_the_observation_is_a_controller_error_naming_the_line(tmp_path):
    (tmp_path / "w.py").write_text(
        textwrap.dedent(
            """
            from quadmpc.sim.control import ThrustCommand

            class W:
                def update(self, obs):
                    obs.state.position[0] = 99.0
                    return ThrustCommand(thrust=[0.0, 0.0, 9.81])

            def make():
                return W()
            """
        )
    )
    res = run(_short(), RunSettings(mode="ideal", controller=f"{tmp_path / 'w.py'}:make"))
    assert res.status == "error"
    assert "read-only" in res.error and "w.py line 6" in res.error, res.error


# ------------------------------------------------------------------ item 7: sys.exit is an error
CONTROLLER = """
import sys
from quadmpc.sim.control import ThrustCommand
{at_import}

class C:
    def update(self, obs):
        if obs.t >= 0.5:
            {in_update}
        return ThrustCommand(thrust=[0.0, 0.0, obs.limits.mass * obs.limits.g])

def make():
    return C()
"""


@pytest.mark.parametrize("code", [7, 3, 0])
def test_sys_exit_in_update_is_a_controller_error_with_its_files(tmp_path, code):
    """``sys.exit(7)`` in update made ``quadmpc run`` exit 7 with no files; ``sys.exit(0)``
    would have passed for success. Now: status error, exit 4, the files up to then."""
    src = CONTROLLER.format(at_import="", in_update=f"sys.exit({code})")
    (tmp_path / "c.py").write_text(src)
    out = tmp_path / "out"
    p = quadmpc("run", "pulse", "--mode", "ideal", "--controller", "c.py:make",
                "--out", str(out), cwd=tmp_path)  # fmt: skip
    assert p.returncode == 4, (p.returncode, p.stderr)
    assert "Traceback" not in p.stderr
    m = json.loads((out / "pulse-ideal-c-make" / "metrics.json").read_text())
    assert m["status"] == "error"
    assert f"SystemExit: {code}" in m["error"] and "c.py line" in m["error"], m["error"]
    rows = (out / "pulse-ideal-c-make" / "timeseries.csv").read_text().splitlines()
    assert len(rows) == 1 + 10  # t = 0 .. 0.45 s


@pytest.mark.parametrize(
    "where",
    ["import", "factory", "period", "reset"],
)
def test_sys_exit_while_loading_a_controller_is_bad_input(tmp_path, where):
    """``sys.exit(3)`` at import exited 3, the code that means "diverged"; now exit 2, one
    line naming the controller, nothing written."""
    src = {
        "import": "import sys\nsys.exit(3)\n",
        "factory": "import sys\ndef make():\n    sys.exit(3)\n",
        "period": textwrap.dedent(
            """
            import sys
            class C:
                @property
                def period(self):
                    sys.exit(3)
                def update(self, obs):
                    return None
            def make():
                return C()
            """
        ),
        "reset": textwrap.dedent(
            """
            import sys
            class C:
                def reset(self, info):
                    sys.exit(3)
                def update(self, obs):
                    return None
            def make():
                return C()
            """
        ),
    }[where]
    (tmp_path / "c.py").write_text(src)
    out = tmp_path / "out"
    p = quadmpc("run", "pulse", "--mode", "ideal", "--controller", "c.py:make",
                "--out", str(out), cwd=tmp_path)  # fmt: skip
    assert p.returncode == 2, (p.returncode, p.stderr)
    lines = [x for x in p.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("quadmpc: error: controller"), p.stderr
    assert "SystemExit: 3" in lines[0], lines[0]
    assert not out.exists()


def test_sys_exit_in_a_controller_on_the_serial_engine_is_an_error_row(tmp_path):
    """On --engine serial a sys.exit in update ended the study with its store half-written;
    now the run is an error row and the study finishes (exit 0: failed runs are rows)."""
    src = CONTROLLER.format(at_import="", in_update="sys.exit(5)")
    (tmp_path / "c.py").write_text(src)
    (tmp_path / "s.toml").write_text(
        textwrap.dedent(
            """
            name = "exits"
            base = "pulse"
            [set]
            duration = 1.0
            settle_time = 0.5
            "run.mode" = "ideal"
            [grid]
            "run.controller" = ["c.py:make", "mpc"]
            """
        )
    )
    out = tmp_path / "out"
    p = quadmpc("study", "s.toml", "--engine", "serial", "--out", str(out), cwd=tmp_path)
    assert "Traceback" not in p.stderr, p.stderr
    import pyarrow.parquet as pq

    rows = pq.read_table(out / "exits" / "runs.parquet").to_pylist()
    assert len(rows) == 2, (p.returncode, p.stderr)
    by = {r["run.controller"].rsplit("/", 1)[-1]: r for r in rows}
    assert by["c.py:make"]["status"] == "error" and "SystemExit: 5" in by["c.py:make"]["error"]
    assert by["mpc"]["status"] == "ok"
    assert p.returncode == 0, p.stderr
    assert (out / "exits" / "summary.md").is_file()


# ------------------------------------------------------------------ item 8: the command's fields
def _thrust(**kw) -> ThrustCommand:
    return ThrustCommand(thrust=kw.pop("thrust", [0.0, 0.0, 9.81]), **kw)


BAD_COMMANDS = {
    "iterations": (_thrust(iterations="many"), r"iterations must be a whole number >= 0"),
    "iterations<0": (_thrust(iterations=-1), r"iterations must be a whole number >= 0"),
    "solve_time": (_thrust(solve_time="fast"), r"solve_time must be None or a finite time >= 0"),
    "solve_time<0": (_thrust(solve_time=-5), r"solve_time must be None or a finite time >= 0"),
    "solve_time=inf": (_thrust(solve_time=math.inf), r"solve_time must be None or a finite"),
    "ok": (_thrust(ok="no"), r"ok must be True or False"),
    "status": (_thrust(status=3), r"status must be a str"),
    "thrust=1e300": (_thrust(thrust=[1e300, 0, 1e300]), r"thrust must be 3 finite real numbers \[N\] with \|f\| <= 10000 N"),  # noqa: E501
    "thrust=complex": (_thrust(thrust=[0, 0, 9.81 + 1j]), r"thrust must be 3 finite real numbers .*\(not real numbers\)"),  # noqa: E501
    "thrust=nan": (_thrust(thrust=[0, math.nan, 9.81]), r"thrust must be .*got a non-finite \[0.0, nan, 9.81\]"),  # noqa: E501
    "thrust=shape": (_thrust(thrust=[0, 9.81]), r"thrust must be .*got shape \(2,\)"),
    "thrust=str": (_thrust(thrust="up"), r"thrust must be .*got 'up' \(not real numbers\)"),
    "yaw": (_thrust(yaw=math.inf), r"yaw must be None or a finite angle in rad"),
    # an int beyond float's range: float() raises OverflowError, which ended the run with a
    # traceback and no files
    "yaw=10**400": (_thrust(yaw=10**400), r"yaw must be None or a finite angle in rad"),
    "solve_time=10**400": (_thrust(solve_time=10**400), r"solve_time must be None or a finite"),
    "collective<0": (AttitudeCommand(thrust=-1.0, quaternion=[1, 0, 0, 0]), r"thrust must be a collective thrust in \[0, 10000\] N"),  # noqa: E501
    "collective=10**400": (AttitudeCommand(thrust=10**400, quaternion=[1, 0, 0, 0]), r"thrust must be a collective thrust in \[0, 10000\] N"),  # noqa: E501
    "collective=complex": (AttitudeCommand(thrust=9.81j, quaternion=[1, 0, 0, 0]), r"thrust must be a collective thrust"),  # noqa: E501
    "quaternion=0": (AttitudeCommand(thrust=9.81, quaternion=[0, 0, 0, 0]), r"quaternion must be 4 finite real numbers \(w, x, y, z\) with norm > 1e-9"),  # noqa: E501
    "quaternion=inf": (AttitudeCommand(thrust=9.81, quaternion=[math.inf, 0, 0, 0]), r"quaternion must be .*got a non-finite"),  # noqa: E501
    "path": (_thrust(predicted_path=[[0, 0, math.nan]]), r"predicted_path must be an \(H, 3\) array of finite positions"),  # noqa: E501
    "path=shape": (_thrust(predicted_path=[0, 0, 1]), r"predicted_path must be .*got shape \(3,\)"),
    "type": ({"thrust": [0, 0, 9.81]}, r"a dict, expected a ThrustCommand or an AttitudeCommand"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(BAD_COMMANDS))
def test_every_field_of_a_command_is_checked_naming_it_and_its_range(case):
    cmd, match = BAD_COMMANDS[case]
    with pytest.raises(interface.CommandError, match=match):
        interface.check_command(cmd, LIMITS)


def test_a_valid_command_is_taken_by_value_numpy_numbers_included():
    check_command = interface.check_command
    c = check_command(
        ThrustCommand(
            thrust=np.array([0, 0, 10], dtype=np.int32),
            yaw=np.float32(0.5),
            solve_time=np.float32(1e-3),
            iterations=np.int64(7),
            ok=np.bool_(False),
        ),
        LIMITS,
    )
    assert c.thrust == (0.0, 0.0, 10.0) and c.yaw == pytest.approx(0.5)
    assert c.iterations == 7 and type(c.iterations) is int and c.ok is False
    assert c.solve_time == pytest.approx(1e-3)
    # an unnormalised quaternion of any finite scale is an attitude: (w, x) = (1, 1) / sqrt 2
    q = check_command(AttitudeCommand(thrust=0.0, quaternion=[1e300, 1e300, 0, 0]), LIMITS)
    np.testing.assert_allclose(q.quaternion, [2**-0.5, 2**-0.5, 0, 0], rtol=1e-15)
    # a thrust vector pointing down is a vector (the MPC's f_z >= f_min is its own constraint)
    assert check_command(_thrust(thrust=[0, 0, -1.0]), LIMITS).thrust == (0.0, 0.0, -1.0)


@pytest.mark.parametrize(
    ("body", "match"),
    [
        (
            "return ThrustCommand(thrust=[0.0, 0.0, 9.81], iterations='many')",
            r"iterations must be a whole number >= 0, got 'many'",
        ),
        (
            "return ThrustCommand(thrust=[1e300, 0.0, 1e300])",
            r"a bad ThrustCommand: thrust must be 3 finite real numbers \[N\] with \|f\| <= ",
        ),
        (
            "return AttitudeCommand(thrust=-9.81, quaternion=[1, 0, 0, 0])",
            r"a bad AttitudeCommand: thrust must be a collective thrust in \[0, ",
        ),
        ("return AttitudeCommand(thrust=9.81, quaternion=[1e300, 1e300, 0, 0])", None),
    ],
    ids=["iterations", "thrust", "collective", "quaternion"],
)
def test_a_bad_field_ends_the_run_as_a_controller_error_with_its_files(tmp_path, body, match):
    """Through the CLI: exit 4, the files up to then, the error naming the field (before
    iterations='many' and the 1e300 quaternion crashed with a traceback and no files; the 1e300
    thrust and the negative collective were flown as ok)."""
    (tmp_path / "bad.py").write_text(
        textwrap.dedent(
            f"""
            from quadmpc.sim.control import AttitudeCommand, ThrustCommand

            class Bad:
                def update(self, obs):
                    if obs.t >= 0.5:
                        {body}
                    return ThrustCommand(thrust=[0.0, 0.0, obs.limits.mass * obs.limits.g])

            def make():
                return Bad()
            """
        )
    )
    out = tmp_path / "out"
    p = quadmpc("run", "pulse", "--controller", "bad.py:make", "--out", str(out), cwd=tmp_path)
    assert "Traceback" not in p.stderr, p.stderr
    m = json.loads((out / "pulse-full-bad-make" / "metrics.json").read_text())
    if match is None:  # a valid attitude (90 deg roll): flown
        assert m["status"] in ("ok", "diverged"), m
        assert m["max_tilt_cmd_deg"] == pytest.approx(90.0, abs=1e-6)
        return
    assert p.returncode == 4, (p.returncode, p.stderr)
    assert m["status"] == "error"
    assert __import__("re").search(match, m["error"]), m["error"]


@pytest.mark.parametrize(
    ("period", "match"),
    [
        ("float('inf')", r"^controller p-make: period must be a finite time > 0 s, got inf$"),
        ("'fast'", r"^controller p-make: period must be a finite time > 0 s, got 'fast'$"),
        ("10**400", r"^controller p-make: period must be a finite time > 0 s, got 1000"),
        ("property(lambda self: 1 / 0)", r"^controller p-make: period: reading it raised Zero"),
    ],
    ids=["inf", "str", "10**400", "raises"],
)
def test_a_bad_period_is_bad_input_naming_it(tmp_path, period, match):
    (tmp_path / "p.py").write_text(
        f"class C:\n    period = {period}\n    def update(self, obs):\n        return None\n"
        "def make():\n    return C()\n"
    )
    with pytest.raises(ConfigError, match=match):
        run(_short(), RunSettings(mode="ideal", controller=f"{tmp_path / 'p.py'}:make"))


# ------------------------------------------------------------------ item 10: the controller named
@pytest.mark.parametrize("controller", ["se3", "file"])
@pytest.mark.parametrize("option", ["solver", "facets"])
def test_an_mpc_setting_with_another_controller_names_that_controller(tmp_path, controller, option):
    """Before, the message spoke of "PX4's position controller" whatever was chosen."""
    import quadmpc as api

    if controller == "file":
        f = tmp_path / "mine.py"
        f.write_text("def make():\n    return None\n")
        controller = f"{f}:make"
    value = {"solver": "daqp", "facets": 8}[option]
    with pytest.raises(ConfigError) as info:
        api.run("pulse", controller=controller, **{option: value})
    message = str(info.value)
    assert message.startswith(f"{option} does not apply to controller {controller} "), message
    assert "PX4" not in message


def test_the_cli_names_the_controller_chosen_with_solver(tmp_path):
    p = quadmpc("run", "pulse", "--controller", "se3", "--solver", "daqp", cwd=tmp_path)
    assert p.returncode == 2
    assert p.stderr.startswith("quadmpc: error: --solver does not apply to controller se3 ")
    assert "PX4" not in p.stderr and "Traceback" not in p.stderr


def test_ctrl_c_in_a_controller_still_stops_the_run(tmp_path):
    """KeyboardInterrupt is not a controller error (loader.USER_ERRORS): Ctrl-C during update
    stops the run (and the command, exit 130) as it did, rather than being written as a row."""
    (tmp_path / "k.py").write_text(
        "class C:\n    def update(self, obs):\n        raise KeyboardInterrupt\n"
        "def make():\n    return C()\n"
    )
    with pytest.raises(KeyboardInterrupt):
        run(_short(), RunSettings(mode="ideal", controller=f"{tmp_path / 'k.py'}:make"))
