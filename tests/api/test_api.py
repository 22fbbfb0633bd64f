"""The public API (issue 17): ``quadmpc.run`` / ``quadmpc.study`` give what the CLI writes,
bad input is one ConfigError with the CLI's line, a diverged run is a status."""

import csv
import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import quadmpc
from quadmpc.testing import (
    assert_no_solver_failures,
    assert_percentile,
    assert_settles,
    assert_tracks,
    assert_within_limits,
)

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def pulse_ideal():
    """The paper's pulse in ideal mode with shorter horizons (about 0.3 s)."""
    return quadmpc.run("pulse", mode="ideal", N=40, M=5)


def test_public_names_are_few_and_documented():
    assert sorted(quadmpc.__all__) == [
        "ConfigError",
        "Result",
        "StudyResult",
        "TuneResult",
        "run",
        "study",
        "tune",
    ]
    for name in quadmpc.__all__:
        assert getattr(quadmpc, name).__doc__, name
    for name in ("metrics", "timeseries", "status", "save", "record"):
        assert getattr(quadmpc.Result, name).__doc__, name
    assert issubclass(quadmpc.ConfigError, ValueError)
    import quadmpc.testing as t

    for name in t.__all__:
        assert getattr(t, name).__doc__, name


@pytest.mark.slow
def test_import_quadmpc_loads_no_simulator():
    """``import quadmpc`` is cheap: the API is imported on first use (no numpy, no MuJoCo)."""
    heavy = "{'numpy', 'mujoco', 'rerun', 'pyarrow'}"
    code = f"import sys, quadmpc; print(sorted({heavy} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.slow
def test_the_api_prints_what_the_cli_writes(tmp_path):
    """The issue's one-liner against ``quadmpc run spiral --preview`` (the README's commands,
    in fresh processes, the paper's 60 s spiral)."""
    code = (
        "import quadmpc; r = quadmpc.run('spiral', preview=True); "
        "print(r.metrics['rms_error_settled_m'])"
    )
    # both at once (two cores): each is the 60 s spiral, about 3 s
    py = subprocess.Popen(
        [sys.executable, "-c", code], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    cli = subprocess.run(
        [str(BIN / "quadmpc"), "run", "spiral", "--preview", "--out", "out"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    out, err = py.communicate(timeout=120)
    assert py.returncode == 0, err.decode()
    assert cli.returncode == 0, cli.stderr
    m = json.loads((tmp_path / "out" / "spiral-full-preview" / "metrics.json").read_text())
    assert out.decode().strip() == repr(m["rms_error_settled_m"])
    assert 0 < m["rms_error_settled_m"] < 0.05  # README: 0.61 cm


def test_result_timeseries_and_save_match_the_files(pulse_ideal, tmp_path):
    r = pulse_ideal
    assert r.status == "ok" and r.ok and r.name == "pulse-N40-M5-ideal"
    folder = r.save(tmp_path)
    assert folder == tmp_path / r.name
    on_disk = json.loads((folder / "metrics.json").read_text())
    assert on_disk == json.loads(json.dumps(r.metrics))
    with (folder / "timeseries.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    table = r.timeseries
    assert table.column_names == list(rows[0])
    assert table.num_rows == len(rows) == round(20.0 / 0.05)
    for col in ("t", "x", "x_ref", "f_cmd", "tilt_act_deg"):
        want = np.array([float(row[col]) for row in rows])
        np.testing.assert_allclose(table[col].to_numpy(), want, rtol=1e-8, atol=1e-12)
    # the command the table shows is the paper's pulse: 1 m in x from 1 s to 11 s about z = 10
    t = table["t"].to_numpy()
    np.testing.assert_array_equal(table["x_ref"].to_numpy(), np.where((t >= 1) & (t < 11), 1, 0))
    assert (folder / "config.toml").is_file()
    with pytest.raises(quadmpc.ConfigError, match=r"^record: the file must end in \.rrd"):
        r.record(tmp_path / "x.txt")
    (tmp_path / "file").write_text("x")
    with pytest.raises(quadmpc.ConfigError, match="exists and is not a folder"):
        r.save(tmp_path / "file")


@pytest.mark.slow
@pytest.mark.parametrize(
    ("source", "settings", "cli", "words"),
    [
        ("nowhere", {}, ["nowhere"], ("unknown scenario 'nowhere'",)),
        (
            "pulse",
            {"tilt_margin": -1.0},
            ["pulse", "--tilt-margin", "-1"],
            ("tilt_margin", "--tilt-margin"),
        ),
        (
            "pulse",
            {"controller": "px4", "N": 40},
            ["pulse", "--controller", "px4", "--N", "40"],
            ("N does not apply", "--N does not apply"),
        ),
        (
            "sweep-N",
            {"N": 40},
            ["sweep-N", "--N", "40"],
            ("N: sweep-N sweeps N itself", "--N: sweep-N sweeps N itself"),
        ),
    ],
)
def test_bad_input_is_one_config_error_with_the_cli_line(source, settings, cli, words, tmp_path):
    with pytest.raises(quadmpc.ConfigError) as exc:
        quadmpc.run(source, **settings)
    message = str(exc.value)
    assert "\n" not in message
    res = subprocess.run(
        [str(BIN / "quadmpc"), "run", *cli, "--out", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2
    (line,) = res.stderr.splitlines()
    assert "Traceback" not in res.stderr
    api_word, cli_word = (words * 2)[:2]
    assert message.startswith(api_word)
    # the same line, the option named as the caller named it
    assert line == "quadmpc: error: " + message.replace(api_word, cli_word, 1)


def test_bad_keywords_and_types_are_config_errors():
    with pytest.raises(
        quadmpc.ConfigError, match=r"unknown setting 'horizon'; the settings are mode"
    ):
        quadmpc.run("pulse", horizon=3)
    with pytest.raises(quadmpc.ConfigError, match="scenario must be a scenario name"):
        quadmpc.run(42)
    with pytest.raises(quadmpc.ConfigError, match="sweep-M is a sweep of 3 runs"):
        quadmpc.run("sweep-M")
    with pytest.raises(quadmpc.ConfigError, match="mode must be one of ideal, full"):
        quadmpc.run({"base": "pulse", "run": {"mode": "both"}})
    with pytest.raises(quadmpc.ConfigError, match=r"^N "):
        quadmpc.run("pulse", N=0)
    with pytest.raises(quadmpc.ConfigError, match="sweep-N sweeps N itself"):
        quadmpc.run("sweep-N", N=40)
    with pytest.raises(quadmpc.ConfigError, match=r"^scenario: cannot read missing\.toml: No such"):
        quadmpc.run("missing.toml")
    with pytest.raises(quadmpc.ConfigError, match=r"^preview must be true or false, got 'yes'"):
        quadmpc.run("pulse", preview="yes")
    with pytest.raises(quadmpc.ConfigError, match="no study file 'nope'"):
        quadmpc.study("nope")


def test_a_diverged_run_is_a_status_not_an_exception():
    """The README's flip scenario (centre of mass 0.2 m off: it flips within 0.3 s)."""
    r = quadmpc.run(
        {"name": "flip", "base": "pulse", "duration": 1.0, "vehicle": {"com_offset_m": [0.2, 0, 0]}}
    )
    assert r.status == "diverged" and not r.ok
    assert r.metrics["status"] == "diverged" and 0 < r.metrics["diverged_at_s"] < 0.5
    with pytest.raises(AssertionError, match=r"the run diverged at t = 0\.\d+ s \(flipped"):
        assert_tracks(r, rms_below=1.0)


# ------------------------------------------------------------------ the assertion helpers
def test_assert_tracks_measures_the_rms_and_the_worst_point():
    """Against metrics.json's rms over the settle window, and the worst point found here from
    the 1 kHz position against the command (the scenario's reference)."""
    r = quadmpc.run({"base": "spiral", "duration": 4.0, "settle_time": 2.0}, mode="ideal")
    rms = r.metrics["rms_error_settled_m"]
    assert_tracks(r, rms_below=rms * 1.001)  # after = the settle time: the same number
    with pytest.raises(AssertionError) as exc:
        assert_tracks(r, rms_below=rms * 0.999)
    text = str(exc.value)
    t, pos = r.raw.t_phys, r.raw.pos
    err = pos - r.raw.scenario.reference(t)
    k = np.argmax(np.where(t >= 2.0, np.linalg.norm(err, axis=1), -1))
    axis = "xyz"[np.argmax(np.abs(err[k]))]
    assert (
        text.splitlines()[0]
        == f"{r.name}: assert_tracks(rms_below={rms * 0.999!r}, after=2.0) failed"
    )
    assert (
        f"rms error after 2.0 s is {rms * 100:.2f} cm, allowed {rms * 99.9:.2f} cm; worst "
        f"{np.linalg.norm(err[k]) * 100:.2f} cm at t = {t[k]:.2f} s on {axis}"
    ) in text
    with pytest.raises(AssertionError, match=r"max error after 3\.0 s is"):
        assert_tracks(r, rms_below=1.0, after=3.0, max_below=1e-6)
    with pytest.raises(quadmpc.ConfigError, match=r"rms_below must be > 0, got -1"):
        assert_tracks(r, rms_below=-1)
    with pytest.raises(AssertionError, match="no samples after 9 s"):
        assert_tracks(r, rms_below=1.0, after=9.0)
    # numbers by value: numpy's scalars are tolerances like any other (they were "must be a
    # finite number > 0")
    assert_tracks(r, rms_below=np.float32(rms * 1.01), after=np.int64(2), max_below=np.float64(1))


def test_assert_settles_agrees_with_the_step_metrics(pulse_ideal):
    """metrics.json's settling time (2 % band, interpolated between samples) is what
    assert_settles measures, to one 1 ms sample."""
    steps = pulse_ideal.metrics["steps"]
    worst = max(s["settling_time_s"] for s in steps)
    assert_settles(pulse_ideal, within=worst + 0.002)
    with pytest.raises(AssertionError) as exc:
        assert_settles(pulse_ideal, within=worst - 0.01)
    measured = [
        float(x) for x in __import__("re").findall(r"after (\d+\.\d+) s, allowed", str(exc.value))
    ]
    assert len(measured) == 2
    for got, s in zip(measured, steps, strict=True):
        assert abs(got - s["settling_time_s"]) <= 0.0015
    assert "the x step at t = 1.00 s (0 -> 1 m)" in str(exc.value)
    # a wider band settles sooner
    assert_settles(pulse_ideal, within=worst - 0.01, band=0.1)
    spiral = quadmpc.run({"base": "spiral", "duration": 1.0, "settle_time": 0.5}, mode="ideal")
    with pytest.raises(AssertionError, match="the command has no steps"):
        assert_settles(spiral, within=1.0)


def test_assert_within_limits_counts_what_metrics_counts():
    """The circumscribed pyramid lets the MPC command more tilt than phi_max: on a diagonal step
    it rides a corner, at atan(sqrt(2) tan phi_max) (analytic), and the helper's count is
    metrics.json's violations_cmd count."""
    diagonal = {
        "name": "diagonal",
        "duration": 6.0,
        "initial_position": [0, 0, 1],
        "mpc": {"f_max": 13.0},  # the corners' hover needs more than the paper's 10 N
        "reference": {
            "shape": "steps",
            "steps": [{"t": 0, "position": [0, 0, 1]}, {"t": 1, "position": [2, 2, 1]}],
        },
    }
    r = quadmpc.run(diagonal, mode="ideal", constraint="circumscribed")
    count = r.metrics["violations_cmd"]["count"]
    phi = r.metrics["phi_max_deg"]
    corner = math.degrees(math.atan(math.sqrt(2) * math.tan(math.radians(phi))))
    assert count > 0
    with pytest.raises(AssertionError) as exc:
        assert_within_limits(r, real=False)
    text = str(exc.value)
    worst = float(__import__("re").search(r"commanded tilt reached (\d+\.\d+) deg", text)[1])
    assert worst == pytest.approx(corner, abs=2e-3)
    assert f"max {phi:.3f} deg; {count} of {r.raw.t.size} samples outside" in text
    assert "real tilt" not in text
    with pytest.raises(AssertionError, match=r"real tilt reached"):
        assert_within_limits(r, real=True)
    assert_within_limits(r, real=False, tilt_tol_deg=corner - phi + 1e-3)
    assert_within_limits(quadmpc.run(diagonal, mode="ideal"))  # the paper's inscribed pyramid


def test_assert_no_solver_failures_names_the_first(pulse_ideal):
    assert_no_solver_failures(pulse_ideal)
    raw = pulse_ideal.raw
    ok = raw.qp_ok.copy()
    status = raw.qp_status.astype(object).copy()
    ok[[7, 9]] = False
    status[[7, 9]] = "max_iter"
    broken = quadmpc.Result(replace(raw, qp_ok=ok, qp_status=status))
    with pytest.raises(
        AssertionError,
        match=r"2 of 400 MPC steps were not solved \(max_iter\); the first at t = 0\.350 s",
    ):
        assert_no_solver_failures(broken)


def test_study_table_and_percentile(tmp_path):
    spec = {
        "name": "tiny",
        "base": "pulse",
        "seed": 1,
        "runs": 3,
        "set": {"duration": 3.0, "settle_time": 2.0, "run.mode": "ideal"},
        "random": {"mpc.phi_max_deg": {"uniform": [8, 11]}},
    }
    st = quadmpc.study(spec, tmp_path, engine="serial")
    assert st.folder == tmp_path / "tiny" and (st.folder / "runs.parquet").is_file()
    assert (st.total, st.failed) == (3, 0) and st.factors == ("mpc.phi_max_deg",)
    values = st.metric("rms_error_settled_m")
    assert len(values) == 3
    p95 = float(np.percentile(values, 95))
    assert_percentile(st, "rms_error_settled_m", below=p95 * 1.001)
    with pytest.raises(AssertionError) as exc:
        assert_percentile(st, "rms_error_settled_m", below=p95 * 0.999)
    i = int(np.argmax(values))
    phi = st.table["mpc.phi_max_deg"].to_pylist()[i]
    assert f"95th percentile of rms_error_settled_m over 3 runs is {p95:.6g}" in str(exc.value)
    assert f"worst {max(values):.6g} in run {i} (mpc.phi_max_deg = {phi!r})" in str(exc.value)
    with pytest.raises(quadmpc.ConfigError, match="metric 'rms' is not in the study's table"):
        st.metric("rms")
    (tmp_path / "f").write_text("")
    with pytest.raises(quadmpc.ConfigError, match=r"^out: .*f exists and is not a folder"):
        quadmpc.study(spec, tmp_path / "f", engine="serial")
    with pytest.raises(quadmpc.ConfigError, match=r"^engine must be one of local, serial, ray"):
        quadmpc.study(spec, engine="gpu")
    assert math.isfinite(st.wall_s)


def test_a_failed_save_leaves_the_earlier_folder(pulse_ideal, tmp_path, monkeypatch):
    """A full disk while writing: OSError, and the earlier results of the same name intact."""
    import errno

    from quadmpc.sim.output import folders

    first = pulse_ideal.save(tmp_path)
    before = (first / "metrics.json").read_text()

    def full(path, table):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(folders, "_write_csv", full)
    with pytest.raises(OSError, match="No space left"):
        pulse_ideal.save(tmp_path)
    assert (first / "metrics.json").read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [first.name]  # no temporary left


def test_run_takes_the_vehicle_as_the_command_line_does():
    """``vehicle=`` is ``--vehicle``: the pulse's limits (2-10 N for the 1 kg vehicle) scale
    with the Crazyflie's weight (27 g: the same thrust-to-weight limits), and a name that is
    not a vehicle is one ConfigError line naming the keyword."""
    r = quadmpc.run(
        {"base": "pulse", "duration": 3.0, "settle_time": 1.0}, vehicle="cf2", mode="ideal"
    )
    assert r.status == "ok" and r.name == "pulse-cf2-ideal"
    assert r.metrics["vehicle_mass_kg"] == pytest.approx(0.027)
    assert r.metrics["f_min_N"] == pytest.approx(2.0 * 0.027, rel=1e-9)
    assert r.metrics["f_max_N"] == pytest.approx(10.0 * 0.027, rel=1e-9)
    with pytest.raises(quadmpc.ConfigError, match=r"^vehicle must be one of .*got 'nope'$"):
        quadmpc.run("pulse", vehicle="nope")
