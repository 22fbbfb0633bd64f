"""Study files: seeds and draws, dotted paths, and bad input (exit 2 before any run)."""

import json
import os

import pytest

from quadmpc.sim.cli import main
from quadmpc.sim.studies import engine, runner, spec, store


def _rows(folder):
    """runs.parquet of a study folder as index -> row."""
    import pyarrow.parquet as pq

    return {r["index"]: r for r in pq.read_table(folder / "runs.parquet").to_pylist()}


NAMES = set(runner.metric_names())

STUDY = """
name = "s"
base = "pulse"
seed = 7
runs = {runs}
[set]
duration = 1.0
settle_time = 0.5
[grid]
"run.mode" = ["ideal", "full"]
[random]
"mpc.phi_max_deg" = {{ uniform = [6, 10] }}
"initial_position" = {{ normal = {{ mean = [0, 0, 1], std = [0.1, 0.1, 0.1] }} }}
"mpc.M" = {{ choice = [5, 10] }}
[output]
metrics = ["rms_error_settled_m"]
"""


def study(runs=3, seed=7, text=STUDY, tmp_path=None):
    t = text.format(runs=runs).replace("seed = 7", f"seed = {seed}")
    return spec.loads(t, "test", tmp_path, NAMES)


def test_same_study_same_draws_and_a_new_seed_new_draws():
    a, b, c = study(), study(), study(seed=8)
    assert [a.factors(i) for i in range(6)] == [b.factors(i) for i in range(6)]
    assert a.factors(0)["mpc.phi_max_deg"] != c.factors(0)["mpc.phi_max_deg"]
    assert a.run_seed(0) != c.run_seed(0)
    # values are plain TOML values
    assert isinstance(a.factors(0)["initial_position"], list)
    assert 6 <= a.factors(1)["mpc.phi_max_deg"] <= 10


def test_draw_i_does_not_depend_on_the_number_of_runs():
    small, big = study(runs=3), study(runs=50)
    for j in range(3):
        assert small.draw_values(j) == big.draw_values(j)
        assert small.run_seed(j) == big.run_seed(j)
    # draw j is the same at every grid point (common random numbers), index = point * runs + draw
    assert big.factors(2)["mpc.phi_max_deg"] == big.factors(52)["mpc.phi_max_deg"]
    assert big.factors(52)["run.mode"] == "full"
    assert len(set(big.factors(i)["mpc.phi_max_deg"] for i in range(50))) == 50


def test_adding_a_random_factor_keeps_the_others_draws():
    extra = STUDY.replace("[output]", '"mpc.N" = {{ choice = [40, 70] }}\n[output]')
    assert (
        study(text=extra).draw_values(4)["mpc.phi_max_deg"]
        == study().draw_values(4)["mpc.phi_max_deg"]
    )


def test_run_table_sets_factors_at_their_paths_and_validates():
    s = study()
    t = s.run_table(4)
    assert t["base"] == "pulse" and t["run"]["mode"] == "full" and t["duration"] == 1.0
    assert t["mpc"]["M"] in (5, 10)
    runs = spec.expand(s)
    assert [r.index for r in runs] == list(range(6))
    r = runs[4]
    assert r.settings.mode == "full" and r.scenario.mpc.M == t["mpc"]["M"]
    assert r.scenario.r0 == tuple(t["initial_position"])


BAD = [
    ('"mpc.NN" = [1, 2]', "unknown key 'NN'"),
    ('"nosuch" = [1, 2]', "unknown key 'nosuch'"),
    ('"mpc.N" = [20, 3]', "mpc.N = 3"),
    ('"mpc.N" = []', "grid 'mpc.N' must be a non-empty list"),
    ('"duration.x" = [1]', "'duration' is a value, not a table"),
    ('"run.mode" = ["ideal", "fast"]', "mode must be one of"),
    # a declared setting that applies to no run (quadmpc.settings.applies): one run per level
    (
        '"run.controller" = ["px4"]\n"mpc.N" = [20, 40]',
        "factor 'mpc.N' does not apply to controller px4 (a setting of the built-in MPC) in any",
    ),
    ('"mpc.constraint" = ["cone"]\n"mpc.facets" = [4, 8]', "factor 'mpc.facets' does not apply"),
]
BAD_RANDOM = [
    ('"mpc.phi_max_deg" = { uniform = [10, 6] }', "low <= high"),
    ('"mpc.phi_max_deg" = { gauss = [10, 6] }', "give one of"),
    ('"mpc.M" = { choice = [] }', "choice must be a non-empty list"),
    ('"x" = { normal = { mean = [0, 0], std = [1] } }', "same length"),
    ('"mpc.phi_max_deg" = { uniform = [60, 95] }', "run 0 (mpc.phi_max_deg = "),
    ('"run.rotor_lag_tau" = { uniform = [0.01, 0.02] }', "rotor_lag_tau applies to mode full"),
]


def test_a_factor_that_applies_to_some_runs_is_fine(tmp_path):
    """mpc.N applies to the MPC's runs of a grid over controllers: no error."""
    p = _file(tmp_path, grid='"run.controller" = ["px4", "mpc"]\n"mpc.N" = [20, 40]')
    runs = spec.expand(runner.load(str(p)))
    assert {(r.settings.controller, r.scenario.mpc.N) for r in runs} == {
        (c, n) for c in ("px4", "mpc") for n in (20, 40)
    }


def _file(tmp_path, grid="", random="", extra=""):
    p = tmp_path / "bad.toml"
    mode = "" if "run.mode" in grid else '"run.mode" = "ideal"'
    p.write_text(
        f'name = "bad"\nbase = "pulse"\nruns = 2\n{extra}\n[set]\nduration = 1.0\n'
        f"{mode}\n[grid]\n{grid}\n[random]\n{random}\n"
    )
    return p


@pytest.fixture()
def no_runs(monkeypatch):
    def boom(spec):
        raise AssertionError("a run started")

    monkeypatch.setattr(engine, "simulate", boom)


def _bad(capsys, tmp_path, argv, match):
    out = tmp_path / "out"
    argv = [*map(str, argv), "--out", str(out)]
    if "--engine" not in argv:
        argv += ["--engine", "serial"]
    assert main(["study", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("quadmpc: error: ") and err.count("\n") == 1, err
    assert match in err
    assert "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize(("grid", "match"), BAD)
def test_bad_grid_exits_2_before_running(capsys, tmp_path, no_runs, grid, match):
    _bad(capsys, tmp_path, [_file(tmp_path, grid=grid)], match)


@pytest.mark.parametrize(("random", "match"), BAD_RANDOM)
def test_bad_random_exits_2_before_running(capsys, tmp_path, no_runs, random, match):
    _bad(capsys, tmp_path, [_file(tmp_path, random=random)], match)


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ('[output]\nmetrics = ["nope"]', "unknown metric 'nope'"),
        ("colour = 1", "unknown key 'colour'"),
        ('scenario = "x.toml"', "exactly one of base"),
        ("runs = 0", "runs must be an integer"),
        # the seed's path is named, not "the base scenario" (which is fine)
        ('seed_path = "nope.seed"', "study bad: seed_path = 'nope.seed': scenario: unknown key"),
    ],
)
def test_bad_study_keys_exit_2(capsys, tmp_path, no_runs, extra, match):
    p = _file(tmp_path)
    text = p.read_text()
    if extra.startswith("[output]"):
        text += extra + "\n"
    else:
        text = text.replace("runs = 2\n", "") if extra.startswith("runs") else text
        text = extra + "\n" + text
    p.write_text(text)
    _bad(capsys, tmp_path, [p], match)


def test_a_heading_factor_on_a_paper_scenario(tmp_path):
    """``reference.yaw_deg`` as a factor on ``base = "pulse"``: the pulse, with each heading."""
    from quadmpc.sim.run import scenarios

    text = (
        'name = "turn"\nbase = "pulse"\nseed = 1\n[set]\nduration = 1.0\n'
        '[grid]\n"reference.yaw_deg" = [0, 45]\n'
    )
    runs = spec.expand(spec.loads(text, "test", tmp_path, NAMES))
    assert [r.scenario.heading.yaw_deg for r in runs] == [(0.0,), (45.0,)]
    assert all(r.scenario.reference == scenarios.pulse().reference for r in runs)


def test_unknown_study_name_and_missing_file(capsys, tmp_path, no_runs):
    _bad(capsys, tmp_path, ["nosuch"], "no built-in study")
    _bad(capsys, tmp_path, [tmp_path / "missing.toml"], "cannot read study")


def test_bad_engine_options_exit_2(capsys, tmp_path, no_runs):
    p = _file(tmp_path)
    out = tmp_path / "out"
    assert main(["study", str(p), "--out", str(out), "--address", "auto"]) == 2
    assert "--address is for --engine ray" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["study", str(p), "--out", str(out), "--jobs", "0"])
    assert e.value.code == 2
    assert not out.exists()


def test_list_and_builtins_are_valid(capsys):
    assert main(["study", "list"]) == 0
    out = capsys.readouterr().out
    for name in ("horizons", "robustness", "facets"):
        assert name in out
        spec.expand(runner.load(name))  # every built-in run validates


def _run_small(tmp_path, capsys, *extra, path=None):
    p = path or _file(tmp_path)
    out = tmp_path / "out"
    rc = main(["study", str(p), "--out", str(out), "--engine", "serial", *extra])
    return rc, capsys.readouterr(), out / "bad"


def test_existing_results_need_resume_and_the_same_file(tmp_path, capsys):
    rc, cap, folder = _run_small(tmp_path, capsys)
    assert rc == 0
    # not a terminal: one final line, no progress
    assert cap.out.count("\n") == 1 and "2 runs" in cap.out and cap.err == ""
    before = (folder / "runs.parquet").read_bytes()
    rc, cap, _ = _run_small(tmp_path, capsys)
    assert rc == 2 and "give --resume" in cap.err
    rc, cap, _ = _run_small(tmp_path, capsys, "--resume")
    assert rc == 0 and "2 already done" in cap.out
    p = tmp_path / "bad.toml"
    p.write_text(p.read_text().replace("duration = 1.0", "duration = 1.5"))
    out = tmp_path / "out"
    assert main(["study", str(p), "--out", str(out), "--engine", "serial", "--resume"]) == 2
    assert "changed since" in capsys.readouterr().err
    assert (folder / "runs.parquet").read_bytes() == before


def test_unwritable_out_is_one_line_exit_1(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    p = _file(tmp_path)
    rc = main(["study", str(p), "--out", str(blocker / "sub"), "--engine", "serial"])
    err = capsys.readouterr().err
    assert rc == 1 and err.startswith("quadmpc: error: cannot write results") and "\n" == err[-1]
    assert err.count("\n") == 1 and "Traceback" not in err


def test_full_disk_is_one_line_exit_1(tmp_path, capsys, monkeypatch):
    def full(*_, **__):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(store, "_write_atomically", full)  # every part and runs.parquet
    p = _file(tmp_path)
    rc = main(["study", str(p), "--out", str(tmp_path / "o"), "--engine", "serial"])
    err = capsys.readouterr().err
    assert rc == 1 and "No space left on device" in err and err.count("\n") == 1
    assert "Traceback" not in err


@pytest.mark.slow
def test_record_reruns_the_worst_in_full(tmp_path):
    import quadmpc

    p = _file(tmp_path, extra="")
    p.write_text(p.read_text() + '[output]\nworst = { by = "max_error_m", count = 1 }\n')
    folder = quadmpc.study(p, tmp_path / "out", engine="serial", record=True, keep_runs=True).folder
    (w,) = (folder / "worst").iterdir()
    assert {"timeseries.csv", "metrics.json", "config.toml", "recording.rrd", "figures"} <= {
        f.name for f in w.iterdir()
    }
    assert sorted(f.name for f in (folder / "runs").iterdir()) == ["run-000000", "run-000001"]
    worst = max(_rows(folder).values(), key=lambda r: r["max_error_m"])
    assert w.name == f"run-{worst['index']:06d}"
    assert f"| {worst['index']} |" in (folder / "summary.md").read_text().split("## Worst")[1]


def test_progress_on_a_terminal_only():
    import io

    class Tty(io.StringIO):
        def isatty(self):
            return True

    s = Tty()
    p = runner.Progress(10, 0, s)
    p.update(10, 1)
    p.close()
    assert "10/10 runs, 1 failed" in s.getvalue() and "runs/s, ETA" in s.getvalue()
    s = io.StringIO()
    p = runner.Progress(10, 0, s)
    p.update(10, 1)
    p.close()
    assert s.getvalue() == ""


@pytest.mark.slow
def test_readme_study_example_runs(tmp_path, capsys):
    import re
    from pathlib import Path

    page = (Path(__file__).resolve().parents[2] / "docs" / "studies.md").read_text()
    (text,) = re.findall(r"~~~toml\n(.*?)~~~", page, flags=re.S)
    p = tmp_path / "robust.toml"
    p.write_text(text)
    rc, _, _ = _run_small(tmp_path, capsys, path=p)
    assert rc == 0
    rows = _rows(tmp_path / "out" / "robust-pulse")
    assert sorted(rows) == list(range(8))
    assert {r["status"] for r in rows.values()} == {"ok"}


def test_unreachable_ray_address_is_one_line_before_anything_is_written(capsys, tmp_path, no_runs):
    pytest.importorskip("ray")
    p = _file(tmp_path)
    for addr, match in (("127.0.0.1:1", "cannot join the Ray cluster"), ("x", "--address must")):
        _bad(capsys, tmp_path, [p, "--engine", "ray", "--address", addr], match)


@pytest.mark.parametrize(
    ("body", "match"),
    [
        (
            '[set]\n"vehicle.com_offset_m" = [0.01, 0, 0]\n'
            '[grid]\n"run.mode" = ["full", "ideal"]\n',
            "apply to mode full only",
        ),
        (
            '[set]\n"sensors.latency_s" = 0.001\n"run.inner_dt" = 0.002\n'
            '[grid]\n"run.physics_dt" = [0.001, 0.002]\n',
            r"sensors.latency_s = 0.001 s must be a whole number of physics steps of 0.002 s",
        ),
        ('[grid]\n"mpc.constraint" = ["cone"]\n"run.solver" = ["daqp"]\n', "daqp takes no cones"),
    ],
)
def test_what_a_run_checks_first_stops_the_study_before_it_starts(body, match, tmp_path, capsys):
    """Review finding: these passed validation and became error rows; now exit 2, nothing run."""
    import re

    from quadmpc.sim.cli import main

    p = tmp_path / "v.toml"
    p.write_text('name = "v"\nbase = "pulse"\nseed = 1\n' + body)
    assert main(["study", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(match, err), err
    assert not (tmp_path / "o" / "v").exists()


def test_a_study_that_stopped_before_its_first_row_simply_starts_again(
    tmp_path, capsys, monkeypatch
):
    """Audit item 4: a folder holding only study.json (nothing computed) refused a rerun."""
    real = store._write_atomically

    def full(*_, **__):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(store, "_write_atomically", full)
    rc, cap, folder = _run_small(tmp_path, capsys)
    assert rc == 1 and "No space left on device" in cap.err
    assert (folder / "study.json").exists() and not (folder / "runs.parquet").exists()
    monkeypatch.setattr(store, "_write_atomically", real)
    p = _file(tmp_path, extra="seed = 11")  # even a changed study: nothing was computed
    rc, cap, _ = _run_small(tmp_path, capsys, path=p)
    assert rc == 0, cap.err
    assert "2 runs (2 run now)" in cap.out
    assert json.loads((folder / "study.json").read_text())["seed"] == 11
    rc, cap, _ = _run_small(tmp_path, capsys, path=p)  # now it holds results: refused
    assert rc == 2 and "give --resume" in cap.err


def _two_studies(tmp_path, capsys):
    """The same study name with seeds 3 and 4 in two --out folders; their study folders."""
    folders = []
    for seed in (3, 4):
        d = tmp_path / f"s{seed}"
        d.mkdir()
        p = _file(d, extra=f"seed = {seed}")
        out = d / "out"
        assert main(["study", str(p), "--out", str(out), "--engine", "serial"]) == 0
        folders.append((p, out, out / "bad"))
    capsys.readouterr()
    return folders


def _resume_refused(capsys, p, out, match):
    table = out / "bad" / "runs.parquet"
    before = table.read_bytes()
    assert main(["study", str(p), "--out", str(out), "--engine", "serial", "--resume"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("quadmpc: error: --resume: ") and err.count("\n") == 1, err
    assert str(table) in err and match in err, err
    assert table.read_bytes() == before  # nothing overwritten


def test_resume_checks_that_the_table_is_this_studys(tmp_path, capsys):
    """Audit item 5: a foreign runs.parquet copied in was accepted ("82 of 80 runs")."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    (p3, out3, f3), (p4, out4, f4) = _two_studies(tmp_path, capsys)
    (f4 / "runs.parquet").write_bytes((f3 / "runs.parquet").read_bytes())  # seed 3's rows
    _resume_refused(capsys, p4, out4, "holds the rows of another study")
    t = pq.read_table(f3 / "runs.parquet")  # seed 3's own table, this digest, bad indices
    pq.write_table(pa.concat_tables([t, t]), f3 / "runs.parquet")
    _resume_refused(capsys, p3, out3, "two rows with index 0")
    i = t.column_names.index("index")
    moved = t.set_column(i, "index", pa.array([0, 7], t.schema.field("index").type))
    pq.write_table(moved.replace_schema_metadata(t.schema.metadata), f3 / "runs.parquet")
    _resume_refused(capsys, p3, out3, "index 7, outside this study's 0..1")


@pytest.mark.parametrize("damage", ["empty", "truncated"])
def test_a_damaged_table_is_one_line_on_resume(tmp_path, capsys, damage):
    """Audit item 6: an empty or truncated runs.parquet gave a traceback (ArrowInvalid)."""
    rc, _, folder = _run_small(tmp_path, capsys)
    assert rc == 0
    table = folder / "runs.parquet"
    data = table.read_bytes()
    table.write_bytes(b"" if damage == "empty" else data[: len(data) // 2])
    _resume_refused(capsys, tmp_path / "bad.toml", tmp_path / "out", "it is damaged")


def test_keep_runs_into_a_runs_path_that_is_a_file_stops_before_the_first_run(
    tmp_path, capsys, monkeypatch
):
    """Audit item 7: `runs` a file gave 80 error rows with their metrics dropped, exit 0."""
    real = store._write_atomically

    def full(*_, **__):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(store, "_write_atomically", full)  # stopped before its first row
    rc, _, folder = _run_small(tmp_path, capsys)
    assert rc == 1 and (folder / "study.json").exists()
    monkeypatch.setattr(store, "_write_atomically", real)
    (folder / "runs").write_text("not a folder")
    simulated = []
    monkeypatch.setattr(engine, "simulate", simulated.append)
    rc, cap, _ = _run_small(tmp_path, capsys, "--resume", "--keep-runs")
    assert rc == 1 and cap.err == (
        f"quadmpc: error: --keep-runs: cannot write run folders into {folder / 'runs'}: "
        "it exists and is not a folder\n"
    ), cap.err
    assert simulated == []  # found before the first run
    assert (folder / "runs").read_text() == "not a folder"
    assert not (folder / "runs.parquet").exists()


def test_keep_runs_write_failure_keeps_the_row_exits_1_and_resume_writes_it(
    tmp_path, capsys, monkeypatch
):
    """Audit item 7, the lead's choice: the metrics stay in the row, exit 1 with one line naming
    the folder, and --resume --keep-runs writes the missing run folder (and runs nothing else)."""
    from quadmpc.sim.output import folders

    real_write, real_simulate = folders.write_run, engine.simulate
    simulated = []

    def write_run(res, out, name=None, extras=None):
        if name == "run-000001":
            raise OSError(28, "No space left on device")
        return real_write(res, out, name=name, extras=extras)

    def simulate(spec):
        simulated.append(spec.index)
        return real_simulate(spec)

    monkeypatch.setattr(folders, "write_run", write_run)
    monkeypatch.setattr(engine, "simulate", simulate)
    rc, cap, folder = _run_small(tmp_path, capsys, "--keep-runs")
    assert rc == 1, cap.err
    assert cap.err.count("\n") == 1 and cap.err.startswith(
        f"quadmpc: error: --keep-runs: 1 run folder could not be written into {folder / 'runs'} "
        "(run-000001: [Errno 28] No space left on device)"
    ), cap.err
    rows = _rows(folder)
    assert [rows[i]["status"] for i in (0, 1)] == ["ok", "ok"]
    assert rows[1]["rms_error_settled_m"] is not None  # the metrics were kept
    assert sorted(f.name for f in (folder / "runs").iterdir()) == ["run-000000"]
    monkeypatch.setattr(folders, "write_run", real_write)
    simulated.clear()
    rc, cap, _ = _run_small(tmp_path, capsys, "--keep-runs", "--resume")
    assert rc == 0, cap.err
    assert simulated == [1]  # only the run whose folder was missing
    assert sorted(f.name for f in (folder / "runs").iterdir()) == ["run-000000", "run-000001"]
    assert (
        json.loads((folder / "runs" / "run-000001" / "metrics.json").read_text())[
            "rms_error_settled_m"
        ]
        == rows[1]["rms_error_settled_m"]
    )
    assert _rows(folder) == rows  # the stored rows stay as they were (wall times included)


@pytest.mark.slow
def test_resume_record_sweeps_what_a_killed_record_left(tmp_path, capsys):
    """Audit item 8: SIGKILL during --record left worst/.run-*.tmp behind for good."""
    import subprocess
    import sys

    p = _file(tmp_path, extra="")
    p.write_text(p.read_text() + '[output]\nworst = { by = "max_error_m", count = 1 }\n')
    rc, _, folder = _run_small(tmp_path, capsys, path=p)
    assert rc == 0
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = [
        folder / "worst" / f".run-000001.{dead.pid}.k1ll3d.tmp",  # a recording cut off
        folder / "runs" / f".run-000000.{dead.pid}.k1ll3d.tmp",
        folder / f".summary.md.{dead.pid}.k1ll3d.tmp",
    ]
    live = folder / "worst" / f".run-000000.{os.getpid()}.alive1.tmp"  # a live writer's
    for d in (*stale, live):
        d.mkdir(parents=True)
        (d / "recording.rrd").write_bytes(b"half")
    rc, cap, _ = _run_small(tmp_path, capsys, "--resume", "--record", path=p)
    assert rc == 0, cap.err
    assert not any(d.exists() for d in stale)
    assert live.exists()
    assert any(f.name.startswith("run-") for f in (folder / "worst").iterdir())


@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o027, 0o640)])
def test_study_files_get_the_same_mode(tmp_path, umask, mode):
    """Audit item 11: runs.parquet was 0600 (mkstemp), summary.md and study.json 0644."""
    import quadmpc

    old = os.umask(umask)
    try:
        folder = quadmpc.study(_file(tmp_path), tmp_path / "out", engine="serial").folder
    finally:
        os.umask(old)
    assert folder == tmp_path / "out" / "bad"
    for name in ("runs.parquet", "summary.md", "study.json"):
        assert (folder / name).stat().st_mode & 0o777 == mode, name


# --------------------------------------------------------------------------- issue 9: validation
def test_nominal_params_are_what_the_lag_model_gives_without_compiling_it():
    """The one compiled model per step gives the parameters of the model compiled with the lag
    (the independent reference), and refuses a lag below the step with load_model's message."""
    import dataclasses

    import numpy as np

    from quadmpc.errors import ConfigError
    from quadmpc.sim.run import model

    for tau, dt in ((None, None), (0.02, None), (0.004, 0.002)):
        ref = model.vehicle_params(model.load_model(rotor_lag_tau=tau, timestep=dt))
        got = model.nominal_params(rotor_lag_tau=tau, timestep=dt)
        for f in dataclasses.fields(ref):
            a, b = getattr(ref, f.name), getattr(got, f.name)
            assert np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b, f.name
    with pytest.raises(ConfigError) as ref_err:
        model.load_model(rotor_lag_tau=0.001, timestep=0.002)
    with pytest.raises(ConfigError) as got_err:
        model.nominal_params(rotor_lag_tau=0.001, timestep=0.002)
    assert str(got_err.value) == str(ref_err.value)


def test_runs_that_each_draw_a_rotor_lag_validate_on_one_compiled_model():
    """The robustness study draws a lag per run: its 200 runs compiled 200 models (20 ms each)."""
    from quadmpc.sim.run import model

    st = runner.load("robustness")
    lags = {r.settings.rotor_lag_tau for r in spec.expand(st, list(range(3)))}
    assert len(lags) == 3  # a distinct lag per run, so no cache of compiled models can help
    before = model._compiled.cache_info()
    runs = spec.expand(st)
    after = model._compiled.cache_info()
    assert len(runs) == 200
    assert after.misses - before.misses <= 1 and after.currsize <= before.currsize + 1


def test_each_distinct_configuration_is_read_once_and_runs_get_their_own_name(monkeypatch):
    """A 2-point grid with one choice factor over 50 draws has 4 configurations, not 100 runs'
    worth; the runs that repeat one get the objects the reader gives for their own table."""
    text = """
name = "rep"
base = "pulse"
seed = 3
runs = 50
[set]
duration = 1.0
[grid]
"mpc.N" = [20, 40]
[random]
"mpc.M" = { choice = [5, 10] }
"""
    st = spec.loads(text, "rep", None, NAMES)
    reads = []
    real = spec._Reader.__call__

    def counting(self, table):
        reads.append(table["name"])
        return real(self, table)

    monkeypatch.setattr(spec._Reader, "__call__", counting)
    runs = spec.expand(st)
    assert len(runs) == 100
    distinct = {(r.factors["mpc.N"], r.factors["mpc.M"]) for r in runs}
    assert len(reads) == len(distinct) == 4
    monkeypatch.setattr(spec._Reader, "__call__", real)
    with spec._Reader() as reader:
        for r in runs[::7]:
            sc, settings, plan = reader(st.run_table(r.index))  # each run's table, alone
            assert r.scenario == sc and r.settings == settings
            assert r.plan.cfg == plan.cfg and r.plan.controller is None  # resolved, shared
            assert r.scenario.name == f"rep-{r.index:06d}"


def test_a_big_grid_is_not_listed_point_by_point():
    """A 500 x 2000 grid: a run's factors come from its index, not from a list of 10^6 points
    (the list alone took most of a minute and hundreds of MB before the first run was read)."""
    import itertools
    import tracemalloc

    grid = {"mpc.N": list(range(1, 501)), "mpc.phi_max_deg": [6 + i / 500 for i in range(2000)]}
    text = f'name = "big"\nbase = "pulse"\n[set]\n"mpc.M" = 1\n[grid]\n"mpc.N" = {grid["mpc.N"]}\n'
    text += f'"mpc.phi_max_deg" = {grid["mpc.phi_max_deg"]}\n'
    st = spec.loads(text, "big", None, NAMES)
    warm = spec.loads('name = "warm"\nbase = "pulse"\n', "warm", None, NAMES)
    spec.expand(warm)  # the compiled model and the base scenario, cached for the rest
    tracemalloc.start()
    try:
        runs = spec.expand(st, [0, 1, 999, 1000, 123_456, 999_999])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 5e6  # [B]; a list of the 10^6 points alone is some 200 MB
    assert st.total == 10**6
    combos = list(itertools.product(*grid.values()))  # the independent order: itertools
    for r in runs:
        assert (r.factors["mpc.N"], r.factors["mpc.phi_max_deg"]) == combos[r.index]
        assert r.scenario.mpc.N == combos[r.index][0]


def test_validation_shows_progress_on_a_terminal_only():
    import io

    class Tty(io.StringIO):
        def isatty(self):
            return True

    st = study(runs=40)
    tty, pipe = Tty(), io.StringIO()
    spec.expand(st, stream=tty)
    spec.expand(st, stream=pipe)
    assert "validating: 80/80 runs (80 distinct configurations read)" in tty.getvalue()
    assert tty.getvalue().endswith("\n") and pipe.getvalue() == ""


def test_a_bad_level_fails_after_one_run_per_level_not_after_the_runs_before_it(monkeypatch):
    """The last level of the first factor of a 50 x 50 grid is bad: run 2450 is the first run
    with it, and the 2450 runs before it used to be read first (a minute per 10^4 runs)."""
    n_levels = [*range(20, 69), 501]
    phi = [6 + i / 20 for i in range(50)]
    text = (
        f'name = "late"\nbase = "pulse"\n[grid]\n"mpc.N" = {n_levels}\n"mpc.phi_max_deg" = {phi}\n'
    )
    st = spec.loads(text, "late", None, NAMES)
    reads = []
    real = spec._Reader.__call__

    def counting(self, table):
        reads.append(table["name"])
        return real(self, table)

    monkeypatch.setattr(spec._Reader, "__call__", counting)
    with pytest.raises(spec.StudyError) as e:
        spec.expand(st)
    assert "run 2450 (mpc.N = 501, mpc.phi_max_deg = 6.0): mpc.N" in str(e.value)
    assert len(reads) <= len(n_levels) + len(phi) - 1
    assert sorted(spec.first_runs_of_each_level(st)) == sorted(
        {
            next(i for i in range(st.total) if st.factors(i)[k] == v)
            for k in st.grid
            for v in st.grid[k]
        }
    )


def test_the_study_command_shows_validation_then_run_progress_on_a_terminal(tmp_path, no_runs):
    import io

    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty = Tty()
    runner.run(spec.read(_file(tmp_path), NAMES), tmp_path / "o", engine="serial", stream=tty)
    text = tty.getvalue()
    # the 2 runs of the file have no factors: one configuration, read once
    assert "validating: 2/2 runs (1 distinct configuration read)" in text
    assert text.index("validating: 2/2") < text.index("\r2/2 runs, 2 failed")


_HOVER = """
import numpy as np

from quadmpc.sim.control.interface import ThrustCommand


class Hover:
    def update(self, obs):
        p, v, r = obs.state.position, obs.state.velocity, obs.reference.position[0]
        m, g = obs.limits.mass, obs.limits.g
        return ThrustCommand(thrust=m * (4.0 * (r - p) - 3.0 * v + np.array([0.0, 0.0, g])))


def make():
    return Hover()
"""


def _data_study(tmp_path):
    """A study of a scenario file whose runs fly a user controller (named by that file) and
    read a flight file and a user vehicle (given in [set]): a copy of the built-in quadrotor's
    scene.xml, which includes the vehicle's own file."""
    import numpy as np

    from quadmpc.sim.run.vehicle_files import MODELS_ROOT

    t = np.arange(0.0, 1.01, 0.05)
    rows = "".join(f"{v!r},{v / 4!r},0.0,1.0\n" for v in t.tolist())
    (tmp_path / "flight.csv").write_text("t,x,y,z\n" + rows)
    veh = tmp_path / "veh"
    veh.mkdir()
    quad = MODELS_ROOT / "quadrotor"
    (veh / "body.xml").write_text((quad / "quadrotor.xml").read_text())
    scene = (quad / "scene.xml").read_text().replace('"quadrotor.xml"', '"body.xml"')
    (veh / "myscene.xml").write_text(scene)
    (tmp_path / "hover.py").write_text(_HOVER)
    (tmp_path / "scn.toml").write_text(
        'base = "pulse"\nduration = 0.3\nsettle_time = 0.0\n'
        '[run]\nmode = "ideal"\ncontroller = "hover.py:make"\n'
    )
    p = tmp_path / "data.toml"
    p.write_text(
        'name = "data"\nscenario = "scn.toml"\n[set]\n"reference.shape" = "file"\n'
        '"reference.path" = "flight.csv"\n"vehicle.model" = "veh/myscene.xml"\n'
        '[grid]\n"initial_position" = [[0, 0, 1], [0, 0, 1.2]]\n'
    )
    return p


@pytest.mark.slow
@pytest.mark.parametrize(
    "changed", ["flight.csv", "veh/myscene.xml", "veh/body.xml", "scn.toml", "hover.py"]
)
def test_resume_after_a_data_file_changed_is_refused_naming_it(tmp_path, capsys, changed):
    """Audit 3 item 11: --resume after the flight file or the vehicle MJCF changed mixed rows
    of two versions of the data. Every file a run reads (the flight file, the MJCF and the file
    it includes; the scenario file and the controller's source, already in the digest) is in
    the digest: --resume after one changed is refused (exit 2) naming it, and runs.parquet is
    left as it was."""
    p = _data_study(tmp_path)
    out = tmp_path / "out"
    argv = ["study", str(p), "--out", str(out), "--engine", "serial"]
    assert main(argv) == 0, capsys.readouterr().err
    st = spec.read(p, NAMES)
    before = (out / "data" / "runs.parquet").read_bytes()
    assert main([*argv, "--resume"]) == 0  # the same files: nothing to run again
    capsys.readouterr()
    f = tmp_path / changed
    edit = {  # a higher flight; a comment in the scene; a heavier body; longer runs; a gain
        "flight.csv": (",1.0\n", ",1.5\n"),
        "veh/myscene.xml": ("</mujoco>", "</mujoco>\n<!-- edited -->"),
        "veh/body.xml": ('mass="1"', 'mass="1.1"'),
        "scn.toml": ("duration = 0.3", "duration = 0.4"),
        "hover.py": ("4.0 * (r - p)", "5.0 * (r - p)"),
    }[changed]
    assert edit[0] in f.read_text()
    f.write_text(f.read_text().replace(*edit))
    assert spec.read(p, NAMES).digest != st.digest
    assert main([*argv, "--resume"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert f"--resume: {f.resolve()} changed since {out / 'data'} was started" in err
    assert "restore that file" in err and "another --out" in err
    assert (out / "data" / "runs.parquet").read_bytes() == before
    files = ("flight.csv", "veh/myscene.xml", "veh/body.xml", "scn.toml", "hover.py")
    assert set(st.files) == {str((tmp_path / f).resolve()) for f in files}


def test_a_study_folder_moved_with_its_files_keeps_its_digest(tmp_path):
    """The digest holds what the data files contain and where they lie relative to the study,
    not where the folder is: a copied or moved study folder (another checkout, a CI workspace)
    resumes; the copy's edited flight file still changes it."""
    import shutil

    (tmp_path / "a").mkdir()
    st = spec.read(_data_study(tmp_path / "a"), NAMES)
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    assert spec.read(tmp_path / "b" / "data.toml", NAMES).digest == st.digest
    flight = tmp_path / "b" / "flight.csv"
    flight.write_text(flight.read_text().replace(",1.0\n", ",1.5\n"))
    assert spec.read(tmp_path / "b" / "data.toml", NAMES).digest != st.digest


def test_vehicle_dependencies_are_the_files_mujoco_reads(tmp_path):
    """The files of an MJCF as MuJoCo's documentation places them: an include (from the main
    file's folder), one included by it, a mesh in the compiler's meshdir and a texture in its
    texturedir; not a file beside them that nothing names, nor a built-in texture."""
    from quadmpc.sim.run.model import vehicle_dependencies

    (tmp_path / "parts").mkdir()
    (tmp_path / "m").mkdir()
    (tmp_path / "tex").mkdir()
    (tmp_path / "main.xml").write_text(
        '<mujoco>\n  <compiler meshdir="m" texturedir="tex"/>\n'
        '  <include file="parts/a.xml"/>\n'
        '  <asset><texture name="sky" type="skybox" builtin="gradient" width="8" height="8"/>'
        '</asset>\n  <worldbody><geom type="box" size="1 1 1"/></worldbody>\n</mujoco>\n'
    )
    (tmp_path / "parts" / "a.xml").write_text('<mujoco><include file="b.xml"/></mujoco>\n')
    (tmp_path / "b.xml").write_text(
        '<mujoco><asset><mesh name="hull" file="hull.stl"/>'
        '<texture name="t" type="2d" file="skin.png"/></asset></mujoco>\n'
    )
    for f in ("m/hull.stl", "tex/skin.png", "unrelated.xml", "m/other.stl"):
        (tmp_path / f).write_text("x")
    got = vehicle_dependencies(tmp_path / "main.xml")
    want = ["main.xml", "parts/a.xml", "b.xml", "m/hull.stl", "tex/skin.png"]
    assert sorted(got) == sorted(tmp_path / f for f in want)
