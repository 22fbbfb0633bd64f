"""The quadmpc command: files it writes, and bad input (exit 2, one line, nothing damaged)."""

import csv
import json
import subprocess
import sys
import tomllib

import pytest
import tomli_w

from quadmpc.sim.cli import main
from quadmpc.sim.output.folders import CSV_COLUMNS

# make test, not make test-fast: the command, recordings and viewers
pytestmark = pytest.mark.slow

SHORT_RUN = "short-N30-M10-full"
"""short_toml's run folder: its horizon N = 30 is not the default 70, so the name says so."""


@pytest.fixture()
def short_toml(tmp_path, short_scenario):
    """conftest's short scenario with a push of 1 N up from 1 s and the spiral's limits."""
    short_scenario["disturbance"] = [{"t_start": 1.0, "force": [0.0, 0.0, 1.0]}]
    short_scenario["mpc"].update(phi_max_deg=12, f_max=13.0)
    p = tmp_path / "short.toml"
    p.write_text(tomli_w.dumps(short_scenario))
    return p


def test_list(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("pulse", "spiral", "spiral-printed", "abrupt", "sweep-N", "sweep-M"):
        assert name in out


def test_run_user_scenario_writes_the_three_files(tmp_path, short_toml):
    out = tmp_path / "out"
    assert main(["run", "--config", str(short_toml), "--out", str(out)]) == 0
    folder = out / SHORT_RUN
    with (folder / "timeseries.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert len(rows) == 1 + 40  # 2 s at 50 ms
    m = json.loads((folder / "metrics.json").read_text())
    for key in (
        "rms_error_m",
        "max_error_m",
        "rms_error_settled_m",
        "max_tilt_cmd_deg",
        "max_tilt_act_deg",
        "min_f_cmd_N",
        "max_f_act_N",
        "violations_cmd",
        "violations_act",
        "solver_failures",
        "mixer_saturated_s",
        "wall_s",
        "real_time_factor",
    ):
        assert key in m
    cfg = tomllib.loads((folder / "config.toml").read_text())
    assert cfg["mpc"]["N"] == 30 and cfg["reference"]["shape"] == "waypoints"
    assert cfg["disturbance"][0]["force"] == [0.0, 0.0, 1.0]


def test_config_toml_reruns_the_same_run(tmp_path, short_toml):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["run", "--config", str(short_toml), "--out", str(a)]) == 0
    again = a / SHORT_RUN / "config.toml"
    assert main(["run", "--config", str(again), "--out", str(b)]) == 0
    ma = json.loads((a / SHORT_RUN / "metrics.json").read_text())
    mb = json.loads((b / SHORT_RUN / "metrics.json").read_text())
    for k in ("rms_error_m", "max_error_m", "max_tilt_act_deg", "max_f_cmd_N"):
        assert mb[k] == pytest.approx(ma[k], rel=1e-9, abs=1e-12)


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["run", "hover"], "unknown scenario 'hover'"),
        (["run", "pulse", "--N", "5"], r"N \(prediction horizon\) must be >= M = 10, got 5"),
        (["run", "pulse", "--M", "0"], r"--M \(control horizon\) must be >= 1, got 0"),
        (["run", "pulse", "--N", "abc"], "--N must be an integer"),
        (["run", "pulse", "--rotor-lag", "-1"], r"--rotor-lag must be in \(0, 1\] s"),
        (["run", "pulse", "--rotor-lag", "1e6"], r"--rotor-lag must be in \(0, 1\] s"),
        (["run"], "give a scenario name"),
    ],
)
def test_bad_input_exit_2_and_names_the_problem(argv, match, tmp_path, capsys):
    import re

    out = tmp_path / "res"
    with pytest.raises(SystemExit) as exc_info:
        sys.exit(main([*argv, "--out", str(out)]))
    assert exc_info.value.code == 2
    err = capsys.readouterr().err
    assert re.search(match, err), err
    assert "Traceback" not in err


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            "duration = 2\n[reference]\nshape = 'helix'\nradius = 1\nspeed = 3\n",
            "unknown key 'speed'",
        ),
        ("duration = 2\ncolour = 'red'\n[reference]\nshape = 'helix'\n", "unknown key 'colour'"),
        ("[reference]\nshape = 'circle'\n", "reference.shape must be one of"),
        ("base = 'pulse'\n[mpc]\nphi_max_deg = 95\n", r"mpc.phi_max_deg must be in \[0, 90\) deg"),
        ("base = 'pulse'\n[mpc]\nhorizon = 3\n", r"\[mpc\]: unknown key 'horizon'"),
        ("base = 'pulse'\n[run]\nmode = 'fast'\n", "mode must be one of ideal, full"),
        ("base = 'pulse'\n[attitude]\nzeta = -1\n", r"zeta\[0\] must be finite and > 0"),
        ("base = 'pulse'\nduration = -3\n", r"duration must be a time in \(0, 3600\] s"),
        (
            "base = 'pulse'\n[[disturbance]]\nt_start = 1\n",
            r"disturbance\[0\] needs t_start and force",
        ),
        ("this is = not toml =\n", "not valid TOML"),
        ("base = ['pulse']\n", "base must be one of pulse, spiral"),
        ("base = 'sweep-N'\n", "base must be one of pulse, spiral"),
        ("[reference]\nshape = 'helix'\nradius = '2'\n", "reference.radius must be a finite"),
        ("[reference]\nshape = 'pulse'\namplitude = 'a'\n", "reference.amplitude must be a fin"),
        ("base = 'pulse'\nsettle_time = 20.0\n", r"settle_time must be in \[0, duration"),
        ("base = 'pulse'\nduration = 0.01\n", "duration must be a whole multiple of the MPC"),
        ("base = 'pulse'\nduration = 1.07\n", "duration must be a whole multiple of the MPC"),
        ("base = 'pulse'\nname = '../escaped'\n", "name must be letters, digits"),
        ("base = 'pulse'\nname = '/abs/path'\n", "name must be letters, digits"),
        ("base = 'pulse'\n[run]\nmode = 'ideal'\nrotor_lag_tau = 0.02\n", "applies to mode full"),
        ("base = 'pulse'\ninitial_position = '123'\n", "initial_position must be 3 finite"),
        (
            "base = 'pulse'\n[run]\nphysics_dt = 0.01\ninner_dt = 0.01\nrotor_lag_tau = 0.002\n",
            r"rotor_lag_tau must be None \(no rotor lag\) or a time constant in \[0.01, 1\] s",
        ),
        ("base = 'pulse'\n[mpc]\nts = 1e-9\n", r"ts must be in \[0.001, 1\] s"),
        ("base = 'pulse'\n[mpc]\nts = 1e6\n", r"ts must be in \[0.001, 1\] s"),
        ("base = 'pulse'\n[mpc]\nrho = 1e9\n", r"rho\[0\] must be <= 1e\+06"),
        ("base = 'pulse'\n[mpc]\nf_max = 1e9\n", r"f_max must be in \(0, 100000\] N"),
        (
            "base = 'pulse'\ninitial_position = [0, 0, 2e6]\n",
            r"initial_position must be within \+-1e\+06 m",
        ),
        (
            "duration = 2.0\n[reference]\nshape = 'waypoints'\nwaypoints = [{t = 0, position = "
            "[0, 0, 0]}, {t = 1, position = [1e300, 0, 0]}]\n",
            r"reference.waypoints\[1\].position must be within \+-1e\+06 m",
        ),
        (
            "duration = 100.0\n[reference]\nshape = 'helix'\nclimb = 2e4\n",
            r"reference: the command reaches 2e\+06 m; positions must stay within \+-1e\+06 m",
        ),
        ("base = 'pulse'\n[mpc]\nN = inf\n", "N must be an integer"),
        ("base = 'pulse'\n[mpc]\nfacets = nan\n", "facets must be an integer"),
        ("base = 'pulse'\n[mpc]\nts = '0.05'\n", "ts must be a finite number"),
        ("base = 'pulse'\n[mpc]\nmu = '111'\n", "mu must be 3 numbers"),
        ("base = 'pulse'\n[mpc]\nM = 60\nN = 70\n", r"M \(control horizon\) must be <= 50"),
        ("base = 'pulse'\nduration = 1" + "0" * 400 + "\n", "duration must be a finite number"),
        ("base = 'pulse'\nduration = 1e9\n", r"duration must be a time in \(0, 3600\] s"),
        ("base = 'pulse'\nduration = 1.0\nsettle_time = 0.9995\n", "duration - Ts = 0.95"),
        ("[reference]\nshape = ['pulse']\n", "reference.shape must be one of"),
        ("base = 'pulse'\n[attitude]\nwn = [1e308, 1e308, 1e308]\n", r"wn\[0\] must be <= 300"),
        (
            "base = 'pulse'\n[[disturbance]]\nt_start = 0.5\nt_end = 0.5004\nforce = [1, 0, 0]\n",
            "shorter than half a physics step",
        ),
    ],
)
def test_bad_toml_is_an_error_that_names_it(text, match, tmp_path, capsys):
    import re

    p = tmp_path / "bad.toml"
    p.write_text(text)
    assert main(["run", "--config", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert re.search(match, err), err
    assert not (tmp_path / "o").exists()


def test_non_utf8_toml_is_an_error(tmp_path, capsys):
    p = tmp_path / "latin1.toml"
    p.write_bytes("description = 'caf\xe9'\n".encode("latin-1"))
    assert main(["run", "--config", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "is not UTF-8 text" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["run", "sweep-N", "--N", "40"], "--N: sweep-N sweeps N itself"),
        (["run", "sweep-M", "--M", "5"], "--M: sweep-M sweeps M itself"),
        (["run", "pulse", "--connect", "notaurl"], "--connect: "),
        (["run", "pulse", "--mode", "ideal", "--rotor-lag", "0.02"], "applies to mode full"),
        (["run", "pulse", "--mode", "fast"], "invalid choice: 'fast'"),
    ],
)
def test_more_bad_command_lines(argv, match, tmp_path, capsys):
    import re

    out = tmp_path / "res"
    try:
        code = main([*argv, "--out", str(out)])
    except SystemExit as exc:
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert re.search(match, err), err
    assert err.count("\n") == 1  # one line
    assert not out.exists()


def test_bad_input_leaves_earlier_results_intact(tmp_path, short_toml):
    out = tmp_path / "out"
    assert main(["run", "--config", str(short_toml), "--out", str(out)]) == 0
    snapshot = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    bad = tmp_path / "bad.toml"
    text = short_toml.read_text()
    assert 'mode = "full"' in text
    bad.write_text(text.replace('mode = "full"', 'mode = "fast"'))
    assert main(["run", "--config", str(bad), "--out", str(out)]) == 2
    assert main(["run", "--config", str(short_toml), "--out", str(out), "--N", "3"]) == 2
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == snapshot


def test_user_scenario_with_horizons_keeps_its_own_name(tmp_path):
    p = tmp_path / "pulse-mine.toml"
    p.write_text("base = 'pulse'\nduration = 1.0\nname = 'pulse-mine'\n")
    out = tmp_path / "out"
    assert main(["run", "--config", str(p), "--out", str(out), "--N", "40", "--mode", "ideal"]) == 0
    assert [f.name for f in out.iterdir()] == ["pulse-mine-N40-M10-ideal"]


def test_config_toml_escapes_strings(tmp_path):
    p = tmp_path / "esc.toml"
    p.write_text('base = "pulse"\nduration = 1.0\ndescription = "two\\nlines \\"quoted\\" \\\\"\n')
    out = tmp_path / "out"
    assert main(["run", "--config", str(p), "--out", str(out), "--mode", "ideal"]) == 0
    written = out / "esc-ideal" / "config.toml"
    assert tomllib.loads(written.read_text())["description"] == 'two\nlines "quoted" \\'
    assert main(["run", "--config", str(written), "--out", str(tmp_path / "again")]) == 0


def test_config_toml_keeps_any_unicode_text(tmp_path):
    p = tmp_path / "uni.toml"
    p.write_text(
        'base = "pulse"\nduration = 1.0\ndescription = "rocket \U0001f680, caf\u00e9"\n',
        encoding="utf-8",
    )
    out = tmp_path / "out"
    assert main(["run", "--config", str(p), "--out", str(out), "--mode", "ideal"]) == 0
    written = out / "uni-ideal" / "config.toml"
    assert tomllib.loads(written.read_text(encoding="utf-8"))["description"] == (
        "rocket \U0001f680, caf\u00e9"
    )
    assert main(["run", "--config", str(written), "--out", str(tmp_path / "again")]) == 0


def test_record_into_an_unwritable_place_fails_before_the_run(tmp_path, short_toml, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    out = tmp_path / "out"
    argv = ["run", "--config", str(short_toml), "--out", str(out)]
    assert main([*argv, "--record", str(blocker / "x.rrd")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("quadmpc: error: cannot write results:") and err.count("\n") == 1
    assert not out.exists()  # nothing ran


def test_the_model_is_found_whatever_the_working_folder_holds(tmp_path):
    """Folders named like the layout's (`models`, `mpc`, `sim`, `attitude`) in the working folder
    must not shadow the installed quadmpc.* packages."""
    import subprocess
    import sys

    for name in ("models", "mpc", "sim", "attitude"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text("raise ImportError('shadowed')\n")
    code = (
        "import quadmpc.mpc.controller, quadmpc.attitude.mrp, quadmpc.sim.cli\n"
        "from quadmpc.sim.run.vehicle_files import MODEL_DIR\n"
        "print((MODEL_DIR / 'scene.xml').is_file())"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True
    )
    assert res.stdout.strip() == "True"


def test_run_folders_get_the_usual_permissions(tmp_path, short_toml):
    import os

    old = os.umask(0o022)
    try:
        out = tmp_path / "out"
        assert main(["run", "--config", str(short_toml), "--out", str(out)]) == 0
    finally:
        os.umask(old)
    assert (out / SHORT_RUN).stat().st_mode & 0o777 == 0o755
    assert (out / SHORT_RUN / "metrics.json").stat().st_mode & 0o777 == 0o644


def test_failed_run_leaves_earlier_results_intact(tmp_path, short_toml, monkeypatch):
    out = tmp_path / "out"
    assert main(["run", "--config", str(short_toml), "--out", str(out)]) == 0
    folder = out / SHORT_RUN
    before = {p.name: p.read_bytes() for p in folder.iterdir()}

    import quadmpc.sim.output.folders as output

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(output, "_write_csv", broken)
    assert main(["run", "--config", str(short_toml), "--out", str(out)]) == 1
    after = {p.name: p.read_bytes() for p in folder.iterdir()}
    assert after == before
    assert sorted(p.name for p in out.iterdir()) == [SHORT_RUN]  # no temporary left


def test_console_script_bad_input_no_traceback(tmp_path):
    exe = [sys.executable, "-m", "quadmpc.sim.cli"]
    res = subprocess.run(
        [*exe, "run", "nope", "--out", str(tmp_path)], capture_output=True, text=True
    )
    assert res.returncode == 2
    assert res.stderr.strip().count("\n") == 0 and "unknown scenario" in res.stderr
    res = subprocess.run([*exe, "run", "--help"], capture_output=True, text=True)
    assert res.returncode == 0 and "--preview" in res.stdout


def test_run_plot_writes_figures_inside_the_run_folder(tmp_path, short_toml):
    out = tmp_path / "out"
    assert main(["run", "--config", str(short_toml), "--out", str(out), "--plot"]) == 0
    figs = sorted(p.name for p in (out / SHORT_RUN / "figures").iterdir())
    assert figs == ["constraints.png", "path3d.png", "position.png"]
    for name in figs:
        assert (out / SHORT_RUN / "figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_reproduce_writes_runs_figures_report_and_table(tmp_path, monkeypatch, capsys):
    """reproduce on a shortened plan (same names, 3 s runs): folders, figures, report, table."""
    from dataclasses import replace

    from quadmpc.sim.run import naming
    from quadmpc.sim.run import reproduce as rep

    full_plan = rep.reproduce_plan()
    short = [(replace(sc, duration=3.0, settle_time=0.0), st) for sc, st in full_plan]
    monkeypatch.setattr(rep, "reproduce_plan", lambda: short)
    # the constraint-set comparison on the pulse only, full mode, 3 s
    cases = [
        c._replace(run=(replace(c.run[0], duration=3.0), c.run[1]) if c.run else None)
        for c in rep.comparison_plan()
        if c.scenario == "pulse" and c.mode == "full"
    ]
    monkeypatch.setattr(rep, "comparison_plan", lambda controllers=(): cases)
    monkeypatch.setattr(rep, "sky_plan", lambda: [])  # the shared sky: tests/sky
    out = tmp_path / "rep"
    assert main(["reproduce", "--out", str(out), "--record"]) == 0
    printed = capsys.readouterr().out
    report = (out / "report.md").read_text()
    names = [naming.run_name(sc, st) for sc, st in full_plan]
    assert len(set(names)) == 20 and "pulse-N20-M10-full" in names and "pulse-full" in names
    for name in names:
        assert (out / name / "metrics.json").exists()
        assert (out / name / "recording.rrd").stat().st_size > 0
        assert name in printed and f"| {name} |" in report
    for fig in ("fig6a", "fig6b", "fig7", "fig8", "fig9"):
        assert (out / "figures" / f"{fig}.png").exists()
        assert f"(figures/{fig}.png)" in report
    assert len(full_plan) == 20
    # the comparison: every set's row, the pulse's circumscribed square not admissible
    assert "## Constraint sets" in report and "(figures/constraint_sets.png)" in report
    labels = ("pyramid 4", "pyramid 8", "pyramid 16", "cone", "PX4 20 Hz", "PX4 50 Hz")
    for label in (*labels, "PX4 50 Hz + ff"):
        assert f"| pulse | full | {label} |" in report
    assert "| pulse | full | circumscribed 4 | not admissible: mass*g" in report
    for name in ("pulse-f8-full", "pulse-f16-full", "pulse-cone-full", "pulse-full-px4"):
        assert (out / name / "metrics.json").exists()
    for name in ("pulse-full-px4-20hz", "pulse-full-px4-ff"):  # PX4 at 20 Hz, with feed-forward
        assert (out / name / "metrics.json").exists()


def _entity_rows(path):
    from collections import Counter

    from rerun.chunk import RrdReader

    rows: Counter = Counter()
    for chunk in RrdReader(str(path)).stream():
        if not chunk.is_static:  # time series rows only (styles and geometry are static)
            rows[chunk.entity_path] += chunk.num_rows
    return rows


def test_run_record_saves_a_readable_recording(tmp_path, short_toml):
    rrd = tmp_path / "short.rrd"
    out = tmp_path / "out"
    assert main(["run", "--config", str(short_toml), "--out", str(out), "--record", str(rrd)]) == 0
    rows = _entity_rows(rrd)
    assert rows["/world/vehicle"] == 2000  # 2 s at 1 kHz
    assert rows["/plots/qp/solve_us"] == 40  # 2 s at 50 ms


def test_unreachable_viewer_is_a_warning_and_the_run_is_written(tmp_path, short_toml, capsys):
    import socket

    with socket.socket() as s:  # a local port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    out = tmp_path / "out"
    rrd = tmp_path / "live.rrd"
    argv = ["run", "--config", str(short_toml), "--out", str(out), "--connect", url]
    assert main([*argv, "--record", str(rrd)]) == 0
    err = capsys.readouterr().err
    assert err.count("quadmpc: warning:") == 1 and url in err
    assert (out / SHORT_RUN / "metrics.json").exists()
    assert _entity_rows(rrd)["/world/vehicle"] == 2000


def test_record_must_be_an_rrd_file(tmp_path, short_toml, capsys):
    argv = ["run", "--config", str(short_toml), "--out", str(tmp_path), "--record", "x.txt"]
    assert main(argv) == 2
    assert "--record: the file must end in .rrd" in capsys.readouterr().err


def test_solver_failures_are_a_warning_line(tmp_path, short_toml, monkeypatch, capsys):
    """Review finding: a run whose every QP failed looked like a normal success."""
    import numpy as np

    from quadmpc.mpc import solver_piqp
    from quadmpc.mpc.qp import QPSolution

    def failing(self, c, h_l, h_u):
        return QPSolution(z=np.zeros(self.n), ok=False, status="max_iter", iterations=250)

    monkeypatch.setattr(solver_piqp.PiqpBackend, "solve", failing)
    assert main(["run", "--config", str(short_toml), "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert f"quadmpc: warning: {SHORT_RUN}: 40 of 40 MPC steps fell back" in err
    assert "(max_iter)" in err
