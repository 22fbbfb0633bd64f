"""The shared sky as a user meets it: the built-in scenarios by name, ``base = "<sky>"`` in files
and studies, the command's exit code 5 for a collision, the recording, the figure and the
config.toml a run writes (read back by ``quadmpc run --config``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

import quadmpc
from quadmpc.errors import ConfigError
from quadmpc.sim.run import config_file
from quadmpc.sim.sky import builtin

pytestmark = pytest.mark.slow

SHORT = {"duration": 3.0, "settle_time": 1.0}


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    return subprocess.run(
        [sys.executable, "-m", "quadmpc.sim.cli", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_every_builtin_reads_and_lists(tmp_path: Path) -> None:
    """Each shipped file is a valid scenario with a world; ``quadmpc list`` names each."""
    for name in builtin.SKY_SCENARIOS:
        sc, _ = config_file.from_dict({"base": name}, name, name)
        assert sc.world is not None, name
    out = cli("list", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    for name in builtin.SKY_SCENARIOS:
        assert any(line.startswith(name) for line in out.stdout.splitlines()), name


def test_base_merges_tables_and_replaces_values() -> None:
    """``base = "field"`` plus ``[world.field] seed`` changes the seed only: another draw of
    the same count of pillars, the ground and the rest of the table kept."""
    a, _ = config_file.from_dict({"base": "field"}, "a", "a")
    b, _ = config_file.from_dict({"base": "field", "world": {"field": {"seed": 7}}}, "b", "b")
    assert len(a.world.obstacles) == len(b.world.obstacles) == 12
    assert a.world.ground and b.world.ground
    pa = np.array([o.position for o in a.world.obstacles])
    pb = np.array([o.position for o in b.world.obstacles])
    assert not np.allclose(pa, pb)
    assert a.duration == b.duration == builtin.table("field")["duration"]
    merged = builtin.merged({"x": {"y": 1, "z": [1, 2]}, "w": 1}, {"x": {"z": [3]}})
    assert merged == {"x": {"y": 1, "z": [3]}, "w": 1}
    # a [reference] with its own shape replaces the built-in's (whose keys would not fit it)
    steps = {"shape": "steps", "steps": [{"t": 0.0, "position": [9.0, 0.0, 1.5]}]}
    c, _ = config_file.from_dict({"base": "field", "reference": steps}, "c", "c")
    assert c.reference.kind == "steps" and c.reference.steps[0][1] == (9.0, 0.0, 1.5)


def test_unknown_base_names_the_choices() -> None:
    with pytest.raises(ConfigError, match="corridor") as exc:
        config_file.from_dict({"base": "corridoor"}, "f", "f")
    assert "base must be one of" in str(exc.value)


def test_collision_exits_5_and_writes_its_files(tmp_path: Path) -> None:
    """The paper's MPC (rows off) in the corridor hits the first pillar: status collision,
    exit code 5, one line naming the vehicle and the pillar, the files up to the contact."""
    f = tmp_path / "off.toml"
    f.write_text(
        'base = "corridor"\nname = "off"\nduration = 5.0\nsettle_time = 1.0\n'
        "[avoid]\nenabled = false\n"
    )
    out = cli("run", "--config", str(f), "--out", str(tmp_path / "out"), "--plot", cwd=tmp_path)
    assert out.returncode == 5, out.stderr
    line = [ln for ln in out.stderr.splitlines() if "collision at t =" in ln]
    assert len(line) == 1 and "vehicle hit pillar-1" in line[0], out.stderr
    assert "Traceback" not in out.stderr
    folder = tmp_path / "out" / "off-full"
    m = json.loads((folder / "metrics.json").read_text())
    assert m["status"] == "collision" and m["collision"] is True
    assert m["collision_with"] == "pillar-1" and 0.5 < m["collision_t_s"] < 5.0
    assert (folder / "figures" / "sky.png").stat().st_size > 10_000


def test_bad_world_is_one_line_exit_2(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(
        'base = "corridor"\n[[obstacles]]\nkind = "sphere"\nposition = [8, 0, 1.5]\nradius = 0.3\n'
    )
    out = cli("run", "--config", str(f), "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert out.returncode == 2, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "goal" in out.stderr, out.stderr
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_config_toml_reruns_the_same_world(tmp_path: Path) -> None:
    """The folder's config.toml holds the world's tables: rerun, the same obstacles and the
    same path bit for bit."""
    res = quadmpc.run({"base": "field", **SHORT})
    folder = res.save(tmp_path / "a")
    again = quadmpc.run(folder / "config.toml")
    assert again.raw.scenario.world == res.raw.scenario.world
    np.testing.assert_array_equal(again.raw.pos, res.raw.pos)


def test_recording_draws_the_world_and_every_vehicle(tmp_path: Path) -> None:
    """A swap's recording: each obstacle (here the ground is the only one: none), every other
    vehicle's body, path, prediction and goal; the gates' bars in a gate run."""
    res = quadmpc.run({"base": "swap4", **SHORT})
    path = res.record(tmp_path / "swap.rrd")
    paths = {c.entity_path.lstrip("/") for c in RrdReader(path).stream()}
    for v in ("v1", "v2", "v3"):
        for part in ("body", "trajectory", "prediction", "goal"):
            assert f"world/sky/{v}/{part}" in paths, (v, part)
    assert "world/sky/v0/goal" in paths and "world/vehicle" in paths
    gates = quadmpc.run({"base": "gates", "duration": 2.0, "settle_time": 0.0})
    gpath = gates.record(tmp_path / "gates.rrd")
    gpaths = {c.entity_path.lstrip("/") for c in RrdReader(gpath).stream()}
    bars = {p for p in gpaths if p.startswith("world/obstacles/gate-1/")}
    assert len(bars) == 4, bars


def test_reproduce_writes_the_shared_sky_section_and_records_a_collision(tmp_path, monkeypatch):
    """``quadmpc reproduce`` (its paper plan cut to one short run) flies the sky's cases: the
    report has the section with one row per case, the corridor without rows a collision, the
    overview figure exists, and ``--record`` records the run that ended at a contact (its last
    MPC period partial)."""
    from dataclasses import replace

    from quadmpc.sim.cli import main
    from quadmpc.sim.output import sky_report
    from quadmpc.sim.run import reproduce as rep
    from quadmpc.sim.run.settings import RunSettings

    pulse = rep.reproduce_plan()[0][0]
    monkeypatch.setattr(
        rep, "reproduce_plan", lambda: [(replace(pulse, duration=1.0), RunSettings(mode="ideal"))]
    )
    monkeypatch.setattr(rep, "comparison_plan", lambda controllers=(): [])
    short = tuple(
        (label, {**t, "duration": 3.0, "settle_time": 1.0})
        for label, t in sky_report.CASES
        if t["base"] == "corridor"
    )
    monkeypatch.setattr(sky_report, "CASES", short)
    out = tmp_path / "rep"
    assert main(["reproduce", "--out", str(out), "--record", "--jobs", "1"]) == 0
    report = (out / "report.md").read_text()
    assert "## The shared sky" in report
    rows = [ln for ln in report.splitlines() if ln.startswith("| corridor")]
    assert len(rows) == 2, rows
    assert "| ok |" in rows[0] and "collision at" in rows[1] and "pillar-1" in rows[1]
    assert (out / "figures" / "sky_overview.png").stat().st_size > 10_000
    rrd = out / "corridor-rows-off-full" / "recording.rrd"
    paths = {c.entity_path.lstrip("/") for c in RrdReader(rrd).stream()}
    assert "world/sky/collision" in paths and "world/obstacles/pillar-1" in paths


def test_the_run_line_names_separation_only_where_there_is_a_pair(tmp_path: Path) -> None:
    """One vehicle has no pair: its line says nothing of separation (not "n/a m"); a swap's
    line gives its least separation."""
    lines = {}
    for name in ("gates", "swap4"):
        f = tmp_path / f"{name}.toml"
        f.write_text(f'base = "{name}"\nduration = 3.0\nsettle_time = 1.0\n')
        out = cli("run", "--config", str(f), "--out", str(tmp_path / "out"), cwd=tmp_path)
        assert out.returncode == 0, out.stderr
        (lines[name],) = [ln for ln in out.stderr.splitlines() if "vehicles at their goals" in ln]
    assert "separation" not in lines["gates"] and "n/a m" not in lines["gates"]
    assert "min separation 0." in lines["swap4"] or "min separation 1." in lines["swap4"]
