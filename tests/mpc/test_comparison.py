"""The constraint-set comparison (issue 9): the sets' geometry, the plan, the table, the figure."""

import math
from dataclasses import replace

import numpy as np
import pytest

from quadmpc.mpc.config import MPCConfig
from quadmpc.sim.output import comparison as cmp
from quadmpc.sim.run.cascade import run

# make test, not make test-fast: closed-loop runs of whole scenarios
pytestmark = pytest.mark.slow


def test_set_tilt_is_the_geometry_of_each_set():
    phi = math.radians(10.0)
    t = math.tan(phi)
    square = MPCConfig(phi_max=phi)
    # inscribed square, faces along the axes: apothem t cos(pi/4); a corner reaches the cone
    assert cmp.set_tilt(square, 0.0)[0] == pytest.approx(math.atan(t / math.sqrt(2)))
    assert cmp.set_tilt(square, math.pi / 4)[0] == pytest.approx(phi)
    # any azimuth: apothem / cos(angle to the nearest face normal)
    az = np.linspace(0, 2 * np.pi, 97)
    off = (az + np.pi / 4) % (np.pi / 2) - np.pi / 4
    np.testing.assert_allclose(
        cmp.set_tilt(square, az), np.arctan(t / math.sqrt(2) / np.cos(off)), atol=1e-12
    )
    circ = MPCConfig(phi_max=phi, constraint="circumscribed", f_max=13.0)
    assert cmp.set_tilt(circ, 0.0)[0] == pytest.approx(phi)  # the faces touch the cone
    assert cmp.set_tilt(circ, math.pi / 4)[0] == pytest.approx(math.atan(t * math.sqrt(2)))
    cone = MPCConfig(phi_max=phi, constraint="cone")
    np.testing.assert_allclose(cmp.set_tilt(cone, az), phi)
    # more facets: never outside the cone, and closer to it everywhere
    prev = cmp.set_tilt(square, az)
    for n in (8, 16):
        cur = cmp.set_tilt(replace(square, facets=n), az)
        assert np.all(cur <= phi + 1e-12) and cur.min() > prev.min()
        prev = cur


def test_the_plan_covers_every_case_and_names_the_inadmissible_one():
    plan = cmp.comparison_plan()
    assert len(plan) == 2 * len(cmp.CASES) * len(cmp.SETS)
    bad = [c for c in plan if c.run is None]
    assert {(c.scenario, c.thrust_set.label) for c in bad} == {("pulse", "circumscribed 4")}
    assert all("mass*g" in c.why_not for c in bad)
    names = [cmp.run_name_of(c) for c in plan if c.run is not None]
    assert len(names) == len(set(names))  # every run has its own folder
    assert "pulse-full" in names and "spiral-full-preview" in names  # shared with the paper's
    # PX4 three ways per case: at the MPC's 20 Hz without feed-forward, at 50 Hz without and
    # with the reference's derivatives; the default (no flags) is 50 Hz, feed-forward iff preview
    px4 = {
        (c.label, c.mode, c.thrust_set.label): c for c in plan if c.thrust_set.controller == "px4"
    }
    assert len(px4) == 3 * 2 * len(cmp.CASES)
    for (_, _, set_label), c in px4.items():
        st = c.run[1]
        assert st.px4_rate == (20.0 if "20 Hz" in set_label else 50.0)
        assert st.px4_ff == set_label.endswith("+ ff")
    assert cmp.run_name_of(px4[("spiral", "full", "PX4 50 Hz")]) == "spiral-full-px4"
    assert cmp.run_name_of(px4[("spiral", "full", "PX4 50 Hz + ff")]) == "spiral-full-px4-ff"
    assert cmp.run_name_of(px4[("spiral (preview)", "full", "PX4 50 Hz + ff")]) == (
        "spiral-full-preview-px4"
    )
    assert cmp.run_name_of(px4[("spiral (preview)", "ideal", "PX4 20 Hz")]) == (
        "spiral-ideal-preview-px4-20hz-noff"
    )


def test_table_and_figure_from_short_runs(tmp_path):
    plan = [
        c._replace(run=(replace(c.run[0], duration=2.0), c.run[1]) if c.run else None)
        for c in cmp.comparison_plan()
        if c.scenario == "pulse" and c.mode == "full"
    ]
    from quadmpc.sim.run.metrics import compute

    runs = {cmp.run_name_of(c): run(*c.run) for c in plan if c.run is not None}
    metrics = {k: compute(r) for k, r in runs.items()}
    table = cmp.markdown_table(plan, metrics)
    lines = table.splitlines()
    assert len(lines) == 2 + len(cmp.SETS)
    assert all(line.count("|") == len(cmp.COLUMNS) + 1 for line in lines)
    cone = next(line for line in lines if "| cone |" in line)
    assert "n/a" not in cone.split("|")[7]  # rms settled is a number
    for label in ("PX4 20 Hz", "PX4 50 Hz", "PX4 50 Hz + ff"):
        row = next(line for line in lines if f"| {label} |" in line).split("|")
        assert row[13].strip() == "0"  # failures
        assert row[11].strip().startswith("0,")  # no real violation
    path = cmp.comparison_figure(plan, runs, tmp_path / "cs.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_a_tilt_margin_keeps_the_real_vehicle_inside_phi_max():
    """With a 40 ms rotor lag the real tilt overshoots the commanded one: the abrupt run's real
    vehicle passes phi_max = 12 deg without a margin, and stays inside it with 2 deg."""
    from quadmpc.sim.run import scenarios
    from quadmpc.sim.run.cascade import RunSettings
    from quadmpc.sim.run.metrics import compute

    ab = scenarios.get("abrupt")
    lag = RunSettings(rotor_lag_tau=0.04)
    free = compute(run(ab, lag))
    kept = compute(run(replace(ab, mpc=replace(ab.mpc, tilt_margin_deg=2.0)), lag))
    assert free["max_tilt_act_deg"] > 12.0 + 0.5 and free["violations_act"]["count"] > 0
    assert kept["max_tilt_cmd_deg"] <= 10.0 + 1e-6  # the MPC commands at most phi_max - 2
    assert kept["max_tilt_act_deg"] < 12.0 and kept["violations_act"]["count"] == 0


def test_the_thrust_set_flags_of_quadmpc_run(tmp_path, capsys):
    import json

    from quadmpc.sim.cli import main

    out = tmp_path / "o"
    toml = tmp_path / "short.toml"
    toml.write_text("base = 'abrupt'\nduration = 1.0\n")
    assert main(["run", "--config", str(toml), "--constraint", "cone", "--out", str(out)]) == 0
    m = json.loads((out / "short-cone-full" / "metrics.json").read_text())
    assert m["max_tilt_cmd_deg"] <= 12.0 + 1e-6
    assert 'constraint = "cone"' in (out / "short-cone-full" / "config.toml").read_text()
    argv = ["run", "--config", str(toml), "--facets", "8", "--tilt-margin", "2", "--out", str(out)]
    assert main(argv) == 0
    assert (out / "short-f8-margin2-full").is_dir()
    capsys.readouterr()
    for bad, match in (
        (["--facets", "2"], "--facets must be in [3, 64]"),
        (["--tilt-margin", "20"], "--tilt-margin must be in [0, phi_max)"),
        (["--constraint", "ball"], "invalid choice"),
    ):
        try:  # argparse's own refusal (an unknown choice) exits; a setting's check returns
            code = main(["run", "--config", str(toml), *bad, "--out", str(out)])
        except SystemExit as exc:
            code = exc.code
        assert code == 2, bad
        assert match in capsys.readouterr().err
