"""A run that fails says so: flips, leaves the box or trips MuJoCo's instability check.

MuJoCo resets the state when accelerations blow up and carries on; without a check such a run
would end with normal-looking metrics. These tests drive real divergences (not mocks) and check
the status, the time, the files, the exit code and that no MUJOCO_LOG.TXT is left behind.
"""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import quadmpc
from quadmpc.sim.cli import DIVERGED, main
from quadmpc.sim.run.cascade import RunSettings, run
from quadmpc.sim.run.plant import Plant
from quadmpc.sim.run.scenarios import ForceStep, Scenario, Steps

# make test, not make test-fast: closed-loop runs of whole scenarios
pytestmark = pytest.mark.slow

HUGE = """
name = "huge"
base = "pulse"
duration = 2.0
[[disturbance]]
t_start = 0.5
force = [2e10, 0, 0]
[run]
mode = "{mode}"
"""


def _hover(**kw) -> Scenario:
    return Scenario(
        name="hover", duration=2.0, r0=(0, 0, 1), reference=Steps(((0.0, (0.0, 0.0, 1.0)),)), **kw
    )


@pytest.mark.parametrize("mode", ["ideal", "full"])
def test_a_huge_force_is_a_divergence_not_a_silent_reset(mode, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # MuJoCo would write MUJOCO_LOG.TXT here
    toml = tmp_path / "huge.toml"
    toml.write_text(HUGE.format(mode=mode))
    code = main(["run", "--config", str(toml), "--out", str(tmp_path / "out")])
    assert code == DIVERGED == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "diverged at t = " in err
    assert "WARNING" not in err  # MuJoCo's own text went to the log
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    folder = tmp_path / "out" / f"huge-{mode}"
    text = (folder / "metrics.json").read_text()
    m = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in metrics.json"))
    assert m["status"] == "diverged"
    # the force starts at 0.5 s: the run is kept up to (at most one MPC period past) that moment
    assert 0.45 <= m["diverged_at_s"] <= 0.55
    rows = (folder / "timeseries.csv").read_text().splitlines()
    assert 2 <= len(rows) - 1 <= 12  # header + MPC rows up to ~0.5 s (the scenario has 40)
    assert m["max_error_m"] < 1.0  # the data kept are from before the blow-up (no reset state)


def test_the_reset_is_located_in_time():
    """MuJoCo's reset happens inside an MPC period; the result ends at that step exactly."""
    sc = _hover(disturbances=(ForceStep(t_start=0.523, force=(2e10, 0, 0)),))
    res = run(sc, RunSettings(mode="full"))
    assert res.status == "diverged" and "MuJoCo instability" in res.divergence.cause
    # the force acts from physics step 523 on; MuJoCo sees the huge acceleration at that step
    assert res.divergence.t == pytest.approx(0.523, abs=1.5e-3)
    assert res.t_phys.size == round(res.divergence.t / res.dt)
    assert res.t.size == math.ceil(res.t_phys.size / 50)
    assert np.all(np.abs(res.pos - (0, 0, 1)) < 0.05)  # no reset state (the origin) kept


def test_a_rotor_lag_the_vehicle_cannot_fly_with_diverges(tmp_path):
    """(The command's exit code 3 and its line for a divergence: the huge-force test above.)"""
    res = quadmpc.run("abrupt", rotor_lag=0.3)
    assert res.status == "diverged" and res.name == "abrupt-lag0.3-full"
    folder = res.save(tmp_path / "out")
    m = json.loads((folder / "metrics.json").read_text())
    assert m["status"] == "diverged"
    assert m["diverged_cause"].startswith(("flipped", "left the", "MuJoCo", "non-finite"))
    assert 0 < m["diverged_at_s"] < 60


def test_a_flip_is_detected():
    p = Plant()
    p.reset((0, 0, 1))
    assert p.divergence() is None
    p.qpos[p._q + 3 : p._q + 7] = (0.0, 1.0, 0.0, 0.0)  # upside down (180 deg about x)
    assert p.divergence() == (0, "flipped (real tilt above 90 deg)")
    p.qpos[p._q + 3 : p._q + 7] = (math.cos(0.49 * math.pi / 2), math.sin(0.49 * math.pi / 2), 0, 0)
    assert p.divergence() is None  # 88 deg is not a flip


def test_the_box_is_1_km_around_the_command():
    p = Plant()
    p.reset((999.0, 0, -999.0))
    assert p.divergence() is None
    p.reset((0, 1000.5, 0))
    assert p.divergence()[1].startswith("left the 1000 m box")
    assert p.divergence(center=(0.0, 1000.0, 0.0)) is None  # near its command: not diverged


def test_a_start_far_from_the_origin_is_not_a_divergence():
    """Review finding: a start at x = 2 km (valid input) was reported as diverged."""
    far = Scenario(
        name="far", duration=1.0, r0=(2000.0, 0, 10), reference=Steps(((0.0, (2000.0, 0, 10.0)),))
    )
    res = run(far, RunSettings(mode="full"))
    assert res.status == "ok" and res.t.size == 20


def test_a_nominal_run_is_ok():
    res = run(_hover(), RunSettings(mode="full"))
    assert res.status == "ok" and res.divergence is None and res.t.size == 40


def test_no_mujoco_log_file_in_a_fresh_process(tmp_path):
    """The warning callback is installed on import, in any process (not only under pytest)."""
    code = (
        "from quadmpc.sim.run.cascade import run, RunSettings\n"
        "from quadmpc.sim.run.scenarios import get\n"
        "from dataclasses import replace\n"
        "from quadmpc.sim.run.scenarios import ForceStep\n"
        "f = (ForceStep(0.2, (2e10, 0, 0)),)\n"
        "sc = replace(get('pulse'), duration=1.0, disturbances=f)\n"
        "print(run(sc, RunSettings(mode='ideal')).status)\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True
    )
    assert res.stdout.strip() == "diverged"
    assert "WARNING" not in res.stderr and "QACC" not in res.stderr
    assert list(tmp_path.iterdir()) == []
