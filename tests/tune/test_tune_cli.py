"""``quadmpc tune`` end to end in fresh processes, on a short figure eight: the files, the gain
over trial 0 (the file's own configuration), best.toml flown again by ``quadmpc run``, and the
trial table after SIGKILL + ``--resume`` and SIGTERM + ``--resume`` equal to an uninterrupted
tuning's."""

import csv
import json
import os
import signal
import sqlite3
import subprocess
import time
from pathlib import Path

import pytest
import tomli_w

TRIALS = 8


@pytest.fixture(scope="module")
def tune_file(tmp_path_factory, tune_table):
    folder = tmp_path_factory.mktemp("tune")
    p = folder / "fig8.toml"
    p.write_text(tomli_w.dumps(tune_table(trials=TRIALS)), encoding="utf-8")
    return p


def _tune(quadmpc_cli, tune_file, out, *extra, timeout=300):
    return subprocess.run(
        [*quadmpc_cli, "tune", str(tune_file), "--out", str(out), "--jobs", "2", *extra],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _rows(folder: Path) -> list[dict[str, str]]:
    with (folder / "trials.csv").open(encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _finished(rows):
    """The trials that finished (complete or pruned), as (state, params and values) in order:
    the trial numbers of a resumed tuning differ (the abandoned ones are trials too)."""
    keep = ("mpc.N", "mpc.M", "rms_error_settled_m")
    return [
        (r["state"], tuple(r[k] for k in keep))
        for r in rows
        if r["state"] in ("COMPLETE", "PRUNED")
    ]


@pytest.fixture(scope="module")
def uninterrupted(quadmpc_cli, tune_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("whole")
    p = _tune(quadmpc_cli, tune_file, out)
    assert p.returncode == 0, p.stderr
    return out / "fig8", p


def test_files_and_gain_over_trial_0(uninterrupted):
    folder, p = uninterrupted
    for name in ("tune.db", "tune.json", "trials.csv", "best.toml", "report.md", "result.json"):
        assert (folder / name).is_file(), name
    for fig in ("pareto.png", "importances.png"):
        assert (folder / "figures" / fig).stat().st_size > 10_000
    rows = _rows(folder)
    assert len(rows) == TRIALS and rows[0]["paper"] == "True"
    assert (rows[0]["mpc.N"], rows[0]["mpc.M"]) == ("70", "10")  # the file's own, unchanged
    result = json.loads((folder / "result.json").read_text(encoding="utf-8"))
    paper, best = result["paper"]["values"][0], result["best"]["values"][0]
    # the trial-0 value is the mean of its two seeds' rows
    seeds = [float(rows[0][f"seed{s}.rms_error_settled_m"]) for s in (1, 2)]
    assert paper == pytest.approx(sum(seeds) / 2, rel=1e-12)
    assert best < 0.5 * paper  # the paper's N = 70, M = 10 is far off on the figure eight
    assert result["gain"] == pytest.approx((paper - best) / paper)
    report = (folder / "report.md").read_text(encoding="utf-8")
    assert "Held-out re-flight" in report and "## Best trials" in report
    assert result["heldout"]["best"]["values"][0] < result["heldout"]["paper"]["values"][0]
    assert f"tune fig8: {TRIALS} trials" in p.stdout


def test_best_toml_flies_the_reported_metric(uninterrupted, run_cli, tmp_path):
    folder, _ = uninterrupted
    result = json.loads((folder / "result.json").read_text(encoding="utf-8"))
    best_row = next(r for r in _rows(folder) if r["number"] == str(result["best"]["number"]))
    p = run_cli("run", "--config", str(folder / "best.toml"), "--out", "out", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    (metrics,) = (tmp_path / "out").glob("*/metrics.json")
    got = json.loads(metrics.read_text(encoding="utf-8"))["rms_error_settled_m"]
    # best.toml carries the first training seed: the same run as that seed's, bit for bit
    assert got == float(best_row["seed1.rms_error_settled_m"])


def _states(db: Path) -> dict[str, int]:
    """Trials per state, and ``batches``: the batches whose results are written (Optuna's
    tables, read-only)."""
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5) as c:
            out = dict(c.execute("select state, count(*) from trials group by state").fetchall())
            q = "select count(*) from study_user_attributes where key like 'batch:%'"
            out["batches"] = c.execute(q).fetchone()[0]
            return out
    except sqlite3.Error:
        return {}


def _stop_mid_run(quadmpc_cli, tune_file, out, sig):
    """Start the tuning, wait until trials have finished and others are in flight, then send
    ``sig`` to the quadmpc process (only it: its workers watch it and end)."""
    proc = subprocess.Popen(
        [*quadmpc_cli, "tune", str(tune_file), "--out", str(out), "--jobs", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    db = out / "fig8" / "tune.db"
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline:
            s = _states(db)
            told = s.get("COMPLETE", 0) + s.get("PRUNED", 0) + s.get("FAIL", 0)
            # trials in flight: asked, and their batch's results not written yet
            if told >= 3 and s.get("RUNNING", 0) == 2 and 2 * s.get("batches", 0) == told:
                break
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        else:
            pytest.fail("the tuning never had trials in flight")
        os.kill(proc.pid, sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, err


def test_sigkill_then_resume_equals_uninterrupted(uninterrupted, quadmpc_cli, tune_file, tmp_path):
    code, _ = _stop_mid_run(quadmpc_cli, tune_file, tmp_path, signal.SIGKILL)
    assert code == -signal.SIGKILL
    db = tmp_path / "fig8" / "tune.db"
    assert _states(db).get("RUNNING", 0) >= 1  # trials were in flight when it died
    p = _tune(quadmpc_cli, tune_file, tmp_path, "--resume")
    assert p.returncode == 0, p.stderr
    rows = _rows(tmp_path / "fig8")
    abandoned = [r for r in rows if r["error"].startswith("abandoned")]
    assert abandoned  # the killed batch, marked FAIL and asked again
    whole = _rows(uninterrupted[0])
    assert _finished(rows) == _finished(whole)
    assert len(_finished(rows)) >= TRIALS - 2


def test_sigterm_stops_cleanly_then_resume_equals_uninterrupted(
    uninterrupted, quadmpc_cli, tune_file, tmp_path
):
    code, err = _stop_mid_run(quadmpc_cli, tune_file, tmp_path, signal.SIGTERM)
    assert code == 143, err
    assert "terminated (SIGTERM)" in err and "Traceback" not in err, err
    db = tmp_path / "fig8" / "tune.db"
    assert _states(db).get("RUNNING", 0) == 0  # the trials in flight were marked FAIL
    again = _tune(quadmpc_cli, tune_file, tmp_path)
    assert again.returncode == 2 and "give --resume" in again.stderr  # never overwritten
    p = _tune(quadmpc_cli, tune_file, tmp_path, "--resume")
    assert p.returncode == 0, p.stderr
    assert _finished(_rows(tmp_path / "fig8")) == _finished(_rows(uninterrupted[0]))
