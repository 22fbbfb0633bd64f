"""examples/test_my_tuning.py runs as a user runs it: pytest in a fresh process, the plugin
found through its entry point (no conftest, no -p), and its failing example prints the
measured and allowed values and where the run's files are."""

import hashlib
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

# make test, not make test-fast: builds, make, the lock, the plugin, the env
pytestmark = pytest.mark.slow

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "test_my_tuning.py"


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
    # the test's folder: its node id from the rootdir (the repository's, by its pyproject.toml)
    test = Path("examples", "test_my_tuning.py", "test_what_a_failure_prints")
    folder = keep / "f" / test / "pulse-N40-M5-ideal"
    assert f"run files: {folder} (each with recording.rrd)" in out
    # the files are the CLI's, and the number printed is the one metrics.json has (to a sample)
    m = json.loads((folder / "metrics.json").read_text())
    for got, step in zip(measured, m["steps"], strict=True):
        assert abs(float(got) - step["settling_time_s"]) <= 0.0015
    assert m["scenario"] == "pulse" and (m["mode"], m["controller"]) == ("ideal", "mpc")
    assert (folder / "timeseries.csv").is_file() and (folder / "config.toml").is_file()
    assert (folder / "recording.rrd").stat().st_size > 0
    # what the docs say a failure prints (all but the temporary folder)
    readme = (EXAMPLE.parent.parent / "docs" / "api.md").read_text()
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
    folder = tmp_path / "kept" / "test_plain.py" / "test_a_plain_assert_failure_gets_the_files"
    assert (folder / "pulse-ideal" / "metrics.json").is_file(), res.stdout
    assert f"run files: {folder / 'pulse-ideal'} (each with recording.rrd)" in res.stdout
    assert sorted(p.name for p in (tmp_path / "kept").iterdir()) == ["test_plain.py"]
    assert sorted(p.name for p in folder.parent.iterdir()) == [folder.name]


@pytest.mark.parametrize("kept", ["file", "loop"])
def test_files_that_cannot_be_written_do_not_hide_the_failure(tmp_path, kept):
    """--quadmpc-keep naming a file, or a loop of symbolic links: the test still fails with its
    own message, and one line says why its files are missing."""
    (tmp_path / "test_plain.py").write_text(PLAIN)
    if kept == "file":
        (tmp_path / "kept").write_text("a file, not a folder")
        why = "run files: could not be written under"
    else:
        (tmp_path / "kept").symlink_to("kept2")
        (tmp_path / "kept2").symlink_to("kept")
        why = "run files: could not be written: --quadmpc-keep: kept: a loop of symbolic links"
    res = _pytest(tmp_path, "test_plain.py", "--quadmpc-keep", "kept", "-k", "plain_assert")
    assert res.returncode == 1, res.stdout + res.stderr
    assert "assert 1.0 < 0.5" in res.stdout
    assert why in res.stdout, res.stdout
    assert "INTERNALERROR" not in res.stdout + res.stderr


# --------------------------------------------------------------------------- failure folders
pytest_plugins = ["pytester"]

SAME_NAME = """
def test_fail(quadmpc_run, request):
    r = quadmpc_run({{"base": "pulse", "duration": {duration}, "settle_time": 1.0}}, mode="ideal")
    assert r.metrics["max_error_m"] < 0.0, "NODE " + request.node.nodeid
"""

IN_A_CLASS = """
import pytest


class TestC:
    @pytest.mark.parametrize("duration", [4.0, 5.0], ids=["plain-id", "a/b c"])
    def test_fail(self, quadmpc_run, duration, request):
        r = quadmpc_run({"base": "pulse", "duration": duration, "settle_time": 1.0}, mode="ideal")
        assert r.metrics["max_error_m"] < 0.0, "NODE " + request.node.nodeid
"""


def _failure_folders(pytester: pytest.Pytester, *args: str) -> tuple[Path, dict[str, Path]]:
    """Run the three files in a fresh process; the basetemp and, per failing test (its node
    id), the run folder its message names."""
    pytester.makepyfile(
        **{
            "a/test_one": SAME_NAME.format(duration=2.0),
            "b/test_one": SAME_NAME.format(duration=3.0),
            "test_two": IN_A_CLASS,
            "a/__init__": "",  # (two test_one.py: packages, for pytest's default import mode)
            "b/__init__": "",
        }
    )
    basetemp = pytester.path / "base"
    res = pytester.runpytest_subprocess(f"--basetemp={basetemp}", "-p", "no:cacheprovider", *args)
    res.assert_outcomes(failed=4)
    found = {}
    # one block per failure, from pytest's "____ name ____" header to the next
    for block in re.split(r"\n_{3,} .+ _{3,}\n", res.stdout.str())[1:]:
        node = re.search(r"AssertionError: NODE (.+)", block)
        files = re.findall(r"run files: (\S+) \(each with recording.rrd\)", block)
        assert node and len(files) == 1, block
        found[node.group(1)] = Path(files[0])
    return basetemp, found


def _duration(folder: Path) -> float:
    return json.loads((folder / "metrics.json").read_text())["duration_s"]


@pytest.mark.parametrize("workers", [(), ("-n", "2")], ids=["serial", "xdist"])
def test_failure_folders_are_named_after_the_node_id(pytester, workers):
    """Two ``test_fail`` in different files, and a parametrized method of a class (one of its
    ids not filesystem-safe): each failure's message names its own folder, under
    ``<basetemp>/quadmpc/`` + one folder per part of its node id, the files there are the runs
    that test made (the runs share a name, pulse-ideal, and differ in duration), and with
    pytest-xdist the folders are the same (no worker's ``popen-gwN``)."""
    basetemp, found = _failure_folders(pytester, *workers)
    q = basetemp / "quadmpc"
    # "test_fail-a/b c" is not plain: its safe characters and a hash of it
    hashed = f"test_fail-a_b_c-{hashlib.sha256(b'test_fail-a/b c').hexdigest()[:10]}"
    expected = {  # node id: (its folder, the duration its run had)
        "a/test_one.py::test_fail": (q / "a" / "test_one.py" / "test_fail", 2.0),
        "b/test_one.py::test_fail": (q / "b" / "test_one.py" / "test_fail", 3.0),
        "test_two.py::TestC::test_fail[plain-id]": (
            q / "test_two.py" / "TestC" / "test_fail-plain-id",
            4.0,
        ),
        "test_two.py::TestC::test_fail[a/b c]": (
            q / "test_two.py" / "TestC" / hashed,
            5.0,
        ),
    }
    assert sorted(found) == sorted(expected), found
    for node, (folder, duration) in expected.items():
        assert found[node] == folder / "pulse-ideal", (node, found[node])
        assert _duration(found[node]) == duration, node
        assert (found[node] / "recording.rrd").stat().st_size > 0
    assert not any("popen-gw" in str(f.relative_to(basetemp)) for f in found.values())
    assert sorted(p.name for p in q.iterdir()) == ["a", "b", "test_two.py"]


def test_folder_names_are_safe_bounded_and_distinct():
    """Every part of a node id becomes one folder name: kept when plain, else made of safe
    characters, at most 100 long, and distinct for distinct parts (a hash of the part)."""
    from quadmpc.pytest_plugin import _part

    parts = [
        "test_fail",
        "test_fail-0.5-piqp",
        "a/b",
        "a_b",
        "a b",
        "..",
        ".",
        "-x",
        ".hidden",
        "x" * 100,
        "x" * 101,
        "x" * 300,
        "ünïcode",
        '<>:"|?*\\',
        "",
    ]
    names = [_part(p) for p in parts]
    assert len(set(names)) == len(parts), names
    for p, n in zip(parts, names, strict=True):
        assert re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9_.-]*", n) and len(n) <= 100, (p, n)
    assert names[:2] == ["test_fail", "test_fail-0.5-piqp"]
    assert names[9] == "x" * 100
