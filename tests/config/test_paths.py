"""The files a user names (sim/run/paths.py): a loop of symbolic links given as any of them
(``[reference] path``, ``[vehicle] model``, a controller file, ``--out``) is bad input: exit 2
and one line naming the setting and the path, never a traceback (it was ``RuntimeError: Symlink
loop from ...`` through ``Path.resolve``), and results already on disk untouched."""

from pathlib import Path

import pytest

from quadmpc.errors import ConfigError
from quadmpc.sim.run import config_file
from quadmpc.sim.run.paths import check_out, resolve_path
from quadmpc.sim.run.scenarios import FileTrajectory


def _loop(folder: Path, a: str, b: str) -> None:
    """``a -> b -> a``."""
    (folder / a).symlink_to(b)
    (folder / b).symlink_to(a)


def test_a_loop_is_refused_naming_the_setting_and_the_path(tmp_path):
    _loop(tmp_path, "a.csv", "b.csv")
    (tmp_path / "self.csv").symlink_to("self.csv")
    for given in (tmp_path / "a.csv", tmp_path / "self.csv"):
        with pytest.raises(ConfigError) as err:
            resolve_path("reference.path", given)
        assert str(err.value).startswith(f"reference.path: {given}: a loop of symbolic links")
    # relative: taken from the base folder, and named so
    with pytest.raises(ConfigError, match=r"^vehicle\.model: .*a\.csv: a loop of symbolic"):
        resolve_path("vehicle.model", "a.csv", tmp_path)
    # a path that goes through a loop (a folder part) is one too
    _loop(tmp_path, "d1", "d2")
    with pytest.raises(ConfigError, match=r"^--out: .*d1/x: a loop of symbolic links"):
        check_out(tmp_path / "d1" / "x")


def test_paths_that_are_not_loops_are_resolved_as_before(tmp_path):
    """A missing file is its reader's to name (not refused here); a relative path is taken
    from the base folder; a link to a real file resolves to the file."""
    (tmp_path / "real.csv").write_text("t,x,y,z\n")
    (tmp_path / "link.csv").symlink_to("real.csv")
    assert resolve_path("p", "link.csv", tmp_path) == (tmp_path / "real.csv").resolve()
    assert resolve_path("p", "missing.csv", tmp_path) == (tmp_path / "missing.csv").resolve()
    assert (
        resolve_path("p", tmp_path / "real.csv", Path("/elsewhere"))
        == (tmp_path / "real.csv").resolve()
    )
    assert check_out(tmp_path / "new") == tmp_path / "new"
    with pytest.raises(ConfigError, match="exists and is not a folder"):
        check_out(tmp_path / "real.csv")


def test_a_looping_reference_path_is_a_config_error(tmp_path):
    _loop(tmp_path, "a.csv", "b.csv")
    with pytest.raises(ConfigError, match=r"^reference\.path: .*a\.csv: a loop of symbolic"):
        FileTrajectory(str(tmp_path / "a.csv"))
    scn = tmp_path / "s.toml"
    scn.write_text('duration = 1.0\n[reference]\nshape = "file"\npath = "a.csv"\n')
    with pytest.raises(ConfigError, match=r"^reference\.path: .*a\.csv: a loop of symbolic"):
        config_file.load(scn)


_SCENARIO = (
    'duration = 1.0\n[reference]\nshape = "file"\npath = "loop.csv"\n[run]\nmode = "ideal"\n'
)
_VEHICLE = 'base = "pulse"\nduration = 1.0\n[vehicle]\nmodel = "loop.xml"\n[run]\nmode = "ideal"\n'


@pytest.mark.slow
@pytest.mark.parametrize(
    ("args", "setting", "path"),
    [
        (("run", "--config", "ref.toml"), "reference.path", "loop.csv"),
        (("run", "--config", "veh.toml"), "vehicle.model", "loop.xml"),
        (("run", "pulse", "--mode", "ideal", "--vehicle", "loop.xml"), "--vehicle", "loop.xml"),
        (("vehicle", "loop.xml"), "the vehicle", "loop.xml"),
        (
            ("run", "pulse", "--mode", "ideal", "--controller", "loop.py:make"),
            "controller 'loop.py:make'",
            "loop.py",
        ),
        (("study", "ref-study.toml"), "reference.path", "loop.csv"),
        (("study", "veh-study.toml"), "vehicle.model", "loop.xml"),
        (("run", "pulse", "--mode", "ideal", "--out", "loopdir"), "--out", "loopdir"),
        (("study", "ok-study.toml", "--out", "loopdir"), "--out", "loopdir"),
    ],
)
def test_a_loop_as_any_file_setting_is_exit_2_in_a_fresh_process(
    tmp_path, args, setting, path, run_cli
):
    """Through the command line: exit 2, one line on stderr naming the setting and the path
    (the loop's), no traceback, and an earlier result in the output folder kept as it was."""
    for a, b in (("loop.csv", "loop2.csv"), ("loop.xml", "loop2.xml"), ("loop.py", "loop2.py")):
        _loop(tmp_path, a, b)
    _loop(tmp_path, "loopdir", "loopdir2")
    (tmp_path / "ref.toml").write_text(_SCENARIO)
    (tmp_path / "veh.toml").write_text(_VEHICLE)
    (tmp_path / "ref-study.toml").write_text('name = "r"\nscenario = "ref.toml"\n')
    (tmp_path / "veh-study.toml").write_text('name = "v"\nscenario = "veh.toml"\n')
    (tmp_path / "ok-study.toml").write_text(
        'name = "ok"\nbase = "pulse"\n[set]\nduration = 1.0\n"run.mode" = "ideal"\n'
    )
    out = tmp_path / "results"
    (out / "earlier").mkdir(parents=True)
    (out / "earlier" / "metrics.json").write_text('{"earlier": true}')
    if "--out" not in args and args[0] != "vehicle":
        args = (*args, "--out", "results")
    res = run_cli(*args, cwd=tmp_path)
    err = res.stderr.strip()
    assert res.returncode == 2, (res.returncode, err)
    assert "\n" not in err and "Traceback" not in err, err
    assert err.startswith("quadmpc: error: ") and f"{setting}: " in err, err
    assert f"{path}: a loop of symbolic links" in err, err
    assert sorted(p.name for p in out.iterdir()) == ["earlier"]
    assert (out / "earlier" / "metrics.json").read_text() == '{"earlier": true}'
