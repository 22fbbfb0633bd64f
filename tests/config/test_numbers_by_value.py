"""Numbers are taken by value (issue 24, item 9): numpy's scalars and arrays where a Python
number or list is, ``pathlib.Path`` where a file name is, and one rule for ``jobs`` from Python
and from the command line."""

import os
import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import quadmpc
from quadmpc.errors import ConfigError
from quadmpc.sim.run import scenarios
from quadmpc.sim.run.cascade import RunSettings, run

ROOT = Path(__file__).resolve().parents[2]


def _short(name: str = "pulse", duration: float = 1.0):
    sc = scenarios.get(name)
    return replace(sc, duration=duration, settle_time=min(sc.settle_time, duration / 2))


def test_numpy_numbers_fly_from_python_and_reach_config_toml(tmp_path):
    """Before, N=np.int64(40) was "N must be an integer", an ndarray initial_position "must
    be 3 finite numbers" and vehicle=Path(...) "must be one of ... or an MJCF file"."""
    scenario = {
        "base": "pulse",
        "duration": np.float32(1.0),
        "settle_time": 0.5,
        "initial_position": np.array([0.0, 0.0, 10.0]),
    }
    res = quadmpc.run(
        scenario,
        mode="full",
        N=np.int64(40),
        M=np.int32(3),
        facets=np.int64(8),
        rotor_lag=np.float32(0.02),
        vehicle=ROOT / "models" / "x2" / "x2.xml",
    )
    assert res.status == "ok"
    folder = res.save(tmp_path)
    import tomllib

    cfg = tomllib.loads((folder / "config.toml").read_text())
    assert cfg["mpc"]["N"] == 40 and cfg["mpc"]["M"] == 3 and cfg["mpc"]["facets"] == 8
    assert cfg["run"]["rotor_lag_tau"] == pytest.approx(0.02)
    assert cfg["initial_position"] == [0.0, 0.0, 10.0]


def test_numpy_numbers_are_refused_only_for_their_value():
    with pytest.raises(ConfigError, match=r"^N must be >= M = 3, got 2$|N \(prediction"):
        quadmpc.run("pulse", N=np.int64(2), M=np.int64(3))
    with pytest.raises(ConfigError, match=r"N must be an integer, got np.float64\(40.5\)"):
        quadmpc.run("pulse", N=np.float64(40.5))
    with pytest.raises(ConfigError, match=r"must be an integer, got np.True_|must be an integer"):
        quadmpc.run("pulse", N=np.bool_(True))
    with pytest.raises(ConfigError, match=r"px4_rate"):
        quadmpc.run("pulse", controller="px4", px4_rate=np.float32(1000.0))


def test_a_px4_rate_and_the_loop_periods_as_numpy_numbers():
    settings = RunSettings(
        mode="ideal", controller="px4", px4_rate_hz=np.float32(100.0), inner_dt=np.float32(0.001)
    )
    assert type(settings.px4_rate_hz) is float and settings.inner_dt == pytest.approx(0.001)
    assert type(settings.inner_dt) is float
    assert run(_short(), settings).status == "ok"


def test_a_controller_period_and_yaw_as_numpy_floats(tmp_path):
    """period=np.float32(0.05) was "must be a time > 0 s" and yaw=np.float32(0.5) "is not a
    finite angle"."""
    (tmp_path / "c.py").write_text(
        textwrap.dedent(
            """
            import numpy as np
            from quadmpc.sim.control import ThrustCommand

            class C:
                period = np.float32(0.05)

                def update(self, obs):
                    g = obs.limits.mass * obs.limits.g
                    return ThrustCommand(thrust=np.array([0.0, 0.0, g]), yaw=np.float32(0.5))

            def make():
                return C()
            """
        )
    )
    res = run(_short(), RunSettings(mode="full", controller=f"{tmp_path / 'c.py'}:make"))
    assert res.status == "ok", res.error


@pytest.mark.parametrize("jobs", [0, -1, np.int64(0), 1.5])
def test_study_jobs_follows_the_command_lines_rule(tmp_path, jobs):
    """quadmpc.study(jobs=0) and jobs=-1 were accepted while the CLI refuses --jobs 0."""
    with pytest.raises(ConfigError, match=r"^jobs must be (>= 1|an integer), got "):
        quadmpc.study("facets", tmp_path / "out", jobs=jobs)
    assert not (tmp_path / "out" / "facets").exists()


def test_the_cli_refuses_jobs_0_with_the_same_words(tmp_path):
    exe = Path(sys.executable).parent / "quadmpc"
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST")}
    p = subprocess.run(
        [str(exe), "study", "facets", "--jobs", "0", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=120, env=env,
    )  # fmt: skip
    assert p.returncode == 2 and "--jobs must be >= 1, got 0" in p.stderr, p.stderr
