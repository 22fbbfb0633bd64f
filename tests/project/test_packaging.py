"""The distribution installs under one name, quadmpc, editable or from the wheel."""

import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

# make test, not make test-fast: builds, make, the lock, the plugin, the env
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    built = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "--wheel-dir",
            str(out),
            str(ROOT),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    (out / "build.log").write_text(built.stdout + built.stderr, encoding="utf-8")
    (whl,) = out.glob("quadmpc-*.whl")
    return whl


def test_the_build_ships_every_data_folder_as_a_package(wheel):
    """Setuptools warns, on every user's install, of a folder with package data that is not in
    ``packages`` (it would stop shipping it); each is listed, and its files are in the wheel."""
    log = (wheel.parent / "build.log").read_text(encoding="utf-8")
    assert "absent from the `packages` configuration" not in log, log
    names = zipfile.ZipFile(wheel).namelist()
    data = ("sim/embedded/c/harness.c", "sim/embedded/c/link.ld", "sim/sky/scenarios/field.toml")
    for name in data:
        assert f"quadmpc/{name}" in names, name


def test_the_wheel_has_one_top_level_name(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/", 1)[0] for n in names}
    assert top == {"quadmpc", f"{wheel.name.split('-')[0]}-{wheel.name.split('-')[1]}.dist-info"}
    for pkg in ("mpc", "attitude", "sim", "models"):
        assert f"quadmpc/{pkg}/__init__.py" in names
    # the public API: a real package (quadmpc/), typed (PEP 561), with its pytest plugin
    for name in ("__init__.py", "_api.py", "testing.py", "pytest_plugin.py", "py.typed"):
        assert f"quadmpc/{name}" in names, name
    assert "quadmpc/models/quadrotor/quadrotor.xml" in names
    assert "quadmpc/models/quadrotor/scene.xml" in names
    assert "quadmpc/models/quadrotor/LICENSE" in names  # Menagerie's per-model licence
    assert "quadmpc/models/quadrotor/quadrotor.png" in names
    dist = next(n.split("/")[0] for n in names if ".dist-info/" in n)
    lic = [n for n in names if n.startswith(f"{dist}/licenses/")]
    assert f"{dist}/licenses/LICENSE" in lic
    text = zipfile.ZipFile(wheel).read(f"{dist}/licenses/LICENSE").decode()
    assert "Apache License" in text and "Version 2.0" in text
    entry_points = zipfile.ZipFile(wheel).read(f"{dist}/entry_points.txt").decode()
    assert "[pytest11]\nquadmpc = quadmpc.pytest_plugin" in entry_points


def test_the_wheel_runs_without_the_source_tree(wheel, tmp_path):
    """Installed from the wheel alone (no editable finder, no repo on sys.path), in a folder that
    holds look-alike `mpc`, `sim` and `models` packages, the CLI runs and finds its MJCF."""
    target = tmp_path / "site"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--target",
            str(target),
            str(wheel),
        ],
        check=True,
        capture_output=True,
    )
    work = tmp_path / "work"
    for name in ("mpc", "sim", "models", "attitude"):
        (work / name).mkdir(parents=True)
        (work / name / "__init__.py").write_text("raise ImportError('shadowed')\n")
    deps = sysconfig.get_paths()["purelib"]
    code = (
        "import sys, quadmpc, quadmpc.sim.run.vehicle_files as m, quadmpc.sim.cli as cli\n"
        f"assert m.__file__.startswith({str(target)!r}), m.__file__\n"
        f"assert quadmpc.__file__.startswith({str(target)!r}), quadmpc.__file__\n"
        "assert callable(quadmpc.run) and callable(quadmpc.study)\n"
        "print((m.MODEL_DIR / 'quadrotor.xml').is_file())\n"
        "sys.exit(cli.main(['list']))\n"
    )
    # -S: no site processing, so the editable install's .pth finder is not loaded; the wheel's
    # folder comes first and the dependencies are found in the environment's site-packages.
    res = subprocess.run(
        [sys.executable, "-S", "-c", code],
        cwd=work,
        env={"PYTHONPATH": f"{target}:{deps}", "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.splitlines()[0] == "True"
    assert "pulse" in res.stdout


def test_version_and_help_show_defaults(capsys):
    from importlib.metadata import version

    from quadmpc.sim.cli import main

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"quadmpc {version('quadmpc')}"
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for default in (
        "(default: full)",
        "(default: results)",
        "(default: piqp)",
        "(default: mpc)",
        "70 in the paper's scenarios",
        "10 in the paper's scenarios",
    ):
        assert default in text, default
