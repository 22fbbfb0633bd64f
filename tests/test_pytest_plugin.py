"""examples/test_my_tuning.py runs as a user runs it: pytest in a fresh process, the plugin
found through its entry point (no conftest, no -p), and its failing example prints the
measured and allowed values and where the run's files are."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "test_my_tuning.py"


def _pytest(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    # cwd outside the repository: quadmpc comes from the installed package, its plugin from the
    # pytest11 entry point (PYTEST_DISABLE_PLUGIN_AUTOLOAD would turn it off)
    env = {"PATH": "/usr/bin:/bin", "HOME": str(cwd)}
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-q", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture(scope="module")
def keep(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("keep")


def test_the_example_passes_through_the_installed_plugin(tmp_path, keep):
    assert not (EXAMPLE.parent / "conftest.py").exists()
    res = _pytest(tmp_path, str(EXAMPLE), "--quadmpc-keep", str(keep / "passing"))
    assert res.returncode == 0, res.stdout + res.stderr
    assert re.search(r"\b3 passed, 1 xfailed\b", res.stdout), res.stdout
    assert not (keep / "passing").exists()  # passing and xfailed tests write nothing


def test_the_failing_example_explains_itself(tmp_path, keep):
    res = _pytest(
        tmp_path, str(EXAMPLE), "--runxfail", "-k", "failure", "--quadmpc-keep", str(keep / "f")
    )
    assert res.returncode == 1, res.stdout + res.stderr
    out = res.stdout
    assert "pulse-N40-M5-ideal: assert_settles(within=1.0, band=0.02) failed" in out
    measured = re.findall(r"settles within 2 % after (\d+\.\d+) s, allowed 1 s", out)
    assert len(measured) == 2, out
    folder = keep / "f" / "test_what_a_failure_prints" / "pulse-N40-M5-ideal"
    assert f"run files: {folder} (each with recording.rrd)" in out
    # the files are the CLI's, and the number printed is the one metrics.json has (to a sample)
    m = json.loads((folder / "metrics.json").read_text())
    for got, step in zip(measured, m["steps"], strict=True):
        assert abs(float(got) - step["settling_time_s"]) <= 0.0015
    assert m["scenario"] == "pulse" and (m["mode"], m["controller"]) == ("ideal", "mpc")
    assert (folder / "timeseries.csv").is_file() and (folder / "config.toml").is_file()
    assert (folder / "recording.rrd").stat().st_size > 0
    # what the README says a failure prints (all but the temporary folder)
    readme = (EXAMPLE.parent.parent / "README.md").read_text()
    lines = [ln for ln in out.splitlines() if ln.startswith("E ") and "run files:" not in ln]
    assert len(lines) == 3
    for line in lines:
        assert line in readme, line


PLAIN = """
import quadmpc

SEEN = []


def test_first(quadmpc_run):
    SEEN.append(quadmpc_run({"base": "pulse", "duration": 2.0, "settle_time": 1.0}, mode="ideal"))


def test_same_configuration_is_not_run_again(quadmpc_run):
    # the same resolved configuration, given another way
    same = {"base": "pulse", "duration": 2.0, "settle_time": 1.0, "run": {"mode": "ideal"}}
    r = quadmpc_run(same)
    assert r is SEEN[0]


STUDY = {"name": "one", "base": "pulse", "set": {"duration": 1.0, "settle_time": 0.5}}


def test_study_first(quadmpc_study):
    SEEN.append(quadmpc_study(STUDY, engine="serial"))
    assert SEEN[-1].total == 1 and SEEN[-1].folder is None


def test_same_study_is_not_run_again(quadmpc_study):
    assert quadmpc_study(dict(STUDY), engine="serial") is SEEN[-1]


def test_a_plain_assert_failure_gets_the_files(quadmpc_run):
    r = quadmpc_run({"base": "pulse", "duration": 2.0, "settle_time": 1.0}, mode="ideal")
    assert r.metrics["max_error_m"] < 0.5
"""


def test_fixtures_cache_and_plain_failures_get_files(tmp_path):
    (tmp_path / "test_plain.py").write_text(PLAIN)
    res = _pytest(tmp_path, "test_plain.py", "--quadmpc-keep", "kept")
    assert res.returncode == 1, res.stdout + res.stderr
    assert "1 failed, 4 passed" in res.stdout, res.stdout
    folder = tmp_path / "kept" / "test_a_plain_assert_failure_gets_the_files"
    assert (folder / "pulse-ideal" / "metrics.json").is_file(), res.stdout
    assert f"run files: {folder / 'pulse-ideal'} (each with recording.rrd)" in res.stdout
    assert sorted(p.name for p in (tmp_path / "kept").iterdir()) == [folder.name]


def test_files_that_cannot_be_written_do_not_hide_the_failure(tmp_path):
    """--quadmpc-keep naming a file: the test still fails with its own message, and one line
    says why its files are missing."""
    (tmp_path / "test_plain.py").write_text(PLAIN)
    (tmp_path / "kept").write_text("a file, not a folder")
    res = _pytest(tmp_path, "test_plain.py", "--quadmpc-keep", "kept", "-k", "plain_assert")
    assert res.returncode == 1, res.stdout + res.stderr
    assert "assert 1.0 < 0.5" in res.stdout
    assert "run files: could not be written under" in res.stdout
    assert "INTERNALERROR" not in res.stdout + res.stderr
