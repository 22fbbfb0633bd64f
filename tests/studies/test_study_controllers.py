"""Studies over controllers: a grid of built-in and user controllers on common random draws,
``controller.*`` factors, bad controllers as bad input, failing controllers as rows, and
``--run-timeout`` (a run that never returns is a ``timeout`` row; its worker is replaced)."""

import contextlib
import os
import re
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from _procfs import processes_naming

import quadmpc
from quadmpc.errors import QuadmpcError
from quadmpc.sim.cli import main
from quadmpc.sim.studies import runner, spec

# make test, not make test-fast: studies, controllers and vehicles end to end
pytestmark = pytest.mark.slow

# A minimal user controller, as a user writes one: only ThrustCommand from quadmpc, and the
# observation's fields. A PD law on the position error, f = m (kp (r - p) - kd v + g e_z).
# ``hang`` sleeps for an hour in its first update after t = 0.5 s (writing its process id to
# ``pid_file`` first); ``fail`` raises ("raise") or returns NaN ("nan") from then on.
PD = """
import os
import time

import numpy as np

from quadmpc.sim.control.interface import ThrustCommand


class PD:
    def __init__(self, kp, kd, hang, fail, pid_file):
        self.kp = np.asarray(kp, dtype=float)
        self.kd = np.asarray(kd, dtype=float)
        self.hang, self.fail, self.pid_file = hang, fail, pid_file

    def update(self, obs):
        late = obs.t >= 0.5
        if self.hang and late:
            with open(self.pid_file, "w") as fh:
                fh.write(str(os.getpid()))
            time.sleep(3600)
        if self.fail == "raise" and late:
            raise RuntimeError("gain schedule ran out")
        p, v = obs.state.position, obs.state.velocity
        r = obs.reference.position[0]
        m, g = obs.limits.mass, obs.limits.g
        f = m * (self.kp * (r - p) - self.kd * v + np.array([0.0, 0.0, g]))
        if self.fail == "nan" and late:
            f = f * np.nan
        return ThrustCommand(thrust=f)


def make(kp=(4.0, 4.0, 6.0), kd=(3.0, 3.0, 4.0), hang=False, fail="", pid_file=""):
    return PD(kp, kd, hang, fail, pid_file)


def strict(kp=(4.0, 4.0, 6.0)):
    return PD(kp, (3.0, 3.0, 4.0), False, "", "")
"""

HEAD = """
base = "pulse"
seed = 11
[set]
duration = 2.0
settle_time = 1.0
"run.mode" = "ideal"
"""


def _write(folder: Path, name: str, body: str, top: str = "") -> Path:
    """``folder/ctl/pd.py`` and the study ``folder/ctl/<name>.toml``: ``name``, the ``top``
    keys, HEAD (its ``[set]`` table) and ``body`` (more of ``[set]``, then tables)."""
    d = folder / "ctl"
    d.mkdir(exist_ok=True)
    (d / "pd.py").write_text(PD)
    p = d / f"{name}.toml"
    p.write_text(f'name = "{name}"\n' + top + HEAD + body)
    return p


def _rows(out: Path, name: str) -> list[dict]:
    return pq.read_table(out / name / "runs.parquet").to_pylist()


def test_a_grid_over_builtin_and_user_controllers_runs_on_common_draws(tmp_path, monkeypatch):
    p = _write(
        tmp_path,
        "four",
        '[grid]\n"run.controller" = ["mpc", "px4", "se3", "pd.py:make"]\n[random]\n'
        '"initial_position" = { normal = { mean = [0, 0, 1], std = [0.2, 0.2, 0.2] } }\n',
        top="runs = 2\n",
    )
    out = tmp_path / "out"
    # run from another folder: the controller file is found next to the study file
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    quadmpc.study(p, out, jobs=2)
    rows = _rows(out, "four")
    assert [row["index"] for row in rows] == list(range(8))
    assert [row["status"] for row in rows] == ["ok"] * 8
    assert [row["run.controller"] for row in rows] == [
        c for c in ("mpc", "px4", "se3", "pd.py:make") for _ in range(2)
    ]
    # the user's file flew its runs: the run's own controller column names that file
    resolved = [row["controller"] for row in rows[6:]]
    assert all(c == f"{(p.parent / 'pd.py').resolve()}:make" for c in resolved), resolved
    # common random numbers: draw j has the same seed and the same start at every controller
    for draw in (0, 1):
        same = [row for row in rows if row["draw"] == draw]
        assert len({row["seed"] for row in same}) == 1
        for k in range(3):
            assert len({row[f"initial_position[{k}]"] for row in same}) == 1
    assert rows[0]["seed"] != rows[1]["seed"]
    assert rows[0]["initial_position[0]"] != rows[1]["initial_position[0]"]
    # different controllers fly the same draw differently
    assert len({round(row["max_tilt_act_deg"], 6) for row in rows if row["draw"] == 0}) == 4
    text = (out / "four" / "summary.md").read_text()
    for level in ("mpc", "px4", "se3", "pd.py:make"):
        assert f"| run.controller = {level} | 2 | 0 |" in text
        assert f"## run.controller = {level}\n" in text


def test_controller_table_keys_are_factors(tmp_path):
    p = _write(
        tmp_path,
        "gains",
        '"run.controller" = "pd.py:make"\n[grid]\n"controller.kp" = [[1, 1, 1], [6, 6, 9]]\n'
        '"run.preview" = [false, true]\n',
    )
    out = tmp_path / "out"
    quadmpc.study(p, out, engine="serial")
    rows = _rows(out, "gains")
    assert [row["status"] for row in rows] == ["ok"] * 4
    assert [row["controller.kp[2]"] for row in rows] == [1, 1, 9, 9]
    # the gains reached the factory: the stiffer loop tracks the pulse better (this PD does
    # not read the preview, so the preview level is the same run)
    soft, stiff = rows[0]["rms_error_settled_m"], rows[2]["rms_error_settled_m"]
    assert stiff < soft
    assert rows[1]["rms_error_settled_m"] == soft and rows[3]["rms_error_settled_m"] == stiff
    text = (out / "gains" / "summary.md").read_text()
    assert (
        "| controller.kp = [1, 1, 1] | 2 |" in text and "| controller.kp = [6, 6, 9] | 2 |" in text
    )


def test_a_scenario_files_own_controller_is_relative_to_that_file(tmp_path):
    scn = tmp_path / "scenarios"
    scn.mkdir()
    (scn / "pd.py").write_text(PD)
    (scn / "mine.toml").write_text(
        'base = "pulse"\nduration = 2.0\nsettle_time = 1.0\n'
        '[run]\nmode = "ideal"\ncontroller = "pd.py:make"\n'
    )
    st = tmp_path / "studies"
    st.mkdir()
    p = st / "mine.toml"
    p.write_text('name = "mine"\nscenario = "../scenarios/mine.toml"\nruns = 2\n')
    out = tmp_path / "out"
    quadmpc.study(p, out, engine="serial")
    rows = _rows(out, "mine")
    assert [row["controller"] for row in rows] == [f"{(scn / 'pd.py').resolve()}:make"] * 2
    assert [row["status"] for row in rows] == ["ok", "ok"]
    before = spec.read(p, set(runner.metric_names())).digest
    (scn / "pd.py").write_text(PD.replace("4.0, 4.0, 6.0", "3.0, 3.0, 6.0"))
    assert spec.read(p, set(runner.metric_names())).digest != before


def test_the_digest_follows_the_user_controllers_code(tmp_path):
    body = '[grid]\n"run.controller" = ["mpc", "pd.py:make"]\n'
    p = _write(tmp_path, "code", body)
    names = set(runner.metric_names())
    before = spec.read(p, names).digest
    assert spec.read(p, names).digest == before  # the same files, the same digest
    pd = p.parent / "pd.py"
    pd.write_text(PD.replace("m * (self.kp", "1.0 * m * (self.kp"))
    assert spec.read(p, names).digest != before
    # the same study text in another folder with another controller file is another study
    other = tmp_path / "other"
    other.mkdir()
    (other / "code.toml").write_text(p.read_text())
    (other / "pd.py").write_text(PD.replace("4.0, 4.0, 6.0", "5.0, 5.0, 6.0"))
    assert spec.read(other / "code.toml", names).digest not in (before, spec.read(p, names).digest)


def test_resume_refuses_a_study_whose_controller_file_changed(tmp_path, capsys):
    p = _write(tmp_path, "resume", '"run.controller" = "pd.py:make"\n')
    out = tmp_path / "out"
    assert main(["study", str(p), "--out", str(out), "--engine", "serial"]) == 0
    table = out / "resume" / "runs.parquet"
    before = table.read_bytes()
    (p.parent / "pd.py").write_text(PD.replace("4.0, 4.0, 6.0", "2.0, 2.0, 6.0"))
    capsys.readouterr()
    assert main(["study", str(p), "--out", str(out), "--engine", "serial", "--resume"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert f"--resume: {(p.parent / 'pd.py').resolve()} changed since" in err  # named (item 11)
    assert table.read_bytes() == before


@pytest.mark.parametrize(
    ("value", "says"),
    [
        # the factory does not take the [controller] key `gain`
        ('"pd.py:strict"', "the factory rejected the [controller] table ['gain']"),
        ('"pd.py:nope"', "has no 'nope'"),
        ('"broken.py:make"', "importing broken.py raised ZeroDivisionError"),
        ('"no_such_package_q.ctl:make"', "cannot import module 'no_such_package_q'"),
    ],
)
def test_a_bad_controller_level_is_one_line_and_exit_2_before_any_run(
    tmp_path, value, says, run_cli
):
    table = '"controller.gain" = 2.0\n' if "strict" in value else ""
    p = _write(tmp_path, "bad", f'{table}[grid]\n"run.controller" = [{value}]\n')
    (p.parent / "broken.py").write_text("x = 1 / 0\n")
    out = tmp_path / "out"
    r = run_cli("study", str(p), "--out", str(out), cwd=tmp_path / "elsewhere", timeout=240)
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    # the study's factor value, as the study file writes it, and what is wrong with it
    assert err.startswith(f"quadmpc: error: study bad: run 0 (run.controller = {value}): ")
    assert says in err
    assert not (out / "bad").exists()  # nothing written


def test_a_controller_that_raises_or_returns_nan_is_an_error_row(tmp_path):
    p = _write(
        tmp_path,
        "fails",
        '"run.controller" = "pd.py:make"\n[grid]\n"controller.fail" = ["", "raise", "nan", ""]\n',
    )
    out = tmp_path / "out"
    res = quadmpc.study(p, out, jobs=2)
    assert (res.total, res.ran, res.failed) == (4, 4, 2)
    rows = _rows(out, "fails")
    assert [row["status"] for row in rows] == ["ok", "error", "error", "ok"]
    assert rows[1]["error"].startswith("controller raised RuntimeError: gain schedule ran out")
    assert "non-finite" in rows[2]["error"] and "nan" in rows[2]["error"]
    assert rows[0]["error"] == rows[3]["error"] == ""
    assert rows[0]["rms_error_settled_m"] == rows[3]["rms_error_settled_m"] is not None
    text = (out / "fails" / "summary.md").read_text()
    assert "| 1 | error | controller raised RuntimeError" in text


HANG = '"run.controller" = "pd.py:make"\n"controller.pid_file" = "{pid}"\n[grid]\n'
HANG += '"controller.hang" = [false, false, true, false]\n'


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_a_run_that_never_returns_is_a_timeout_row_on_the_local_engine(tmp_path, run_cli):
    pid_file = tmp_path / "hung.pid"
    p = _write(tmp_path, "hang", HANG.format(pid=pid_file))
    out = tmp_path / "out"
    args = ["study", str(p), "--out", str(out), "--jobs", "2", "--run-timeout", "4"]
    t0 = time.monotonic()
    r = run_cli(*args, cwd=tmp_path / "elsewhere", timeout=120)
    wall = time.monotonic() - t0
    hung = int(pid_file.read_text())
    try:
        assert r.returncode == 0, r.stderr
        assert "4 runs (4 run now), 1 failed" in r.stdout
        assert wall < 60  # the hour-long sleep was cut at 4 s
        rows = _rows(out, "hang")
        assert [row["status"] for row in rows] == ["ok", "ok", "timeout", "ok"]
        assert rows[2]["error"] == "timed out after 4 s"
        assert rows[2]["rms_error_settled_m"] is None and rows[2]["max_tilt_act_deg"] is None
        assert 4.0 <= rows[2]["run_wall_s"] < 30.0
        assert all(row["rms_error_settled_m"] is not None for row in rows if row["index"] != 2)
        assert not _alive(hung), "the worker of the run that timed out still runs"
        assert "| 2 | timeout | timed out after 4 s |" in (out / "hang" / "summary.md").read_text()
        # --resume keeps failure rows, timeouts included: nothing is run again
        table = out / "hang" / "runs.parquet"
        before = table.read_bytes()
        r2 = run_cli(*args, "--resume", cwd=tmp_path / "elsewhere", timeout=120)
        assert r2.returncode == 0, r2.stderr
        assert "4 runs (0 run now, 4 already done), 1 failed" in r2.stdout
        assert table.read_bytes() == before
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(hung, signal.SIGKILL)


def test_serial_engine_times_out_python_code_with_sigalrm(tmp_path, run_cli):
    pid_file = tmp_path / "hung.pid"
    p = _write(tmp_path, "hang", HANG.format(pid=pid_file))
    out = tmp_path / "out"
    args = ["study", str(p), "--out", str(out), "--engine", "serial", "--run-timeout", "2.5"]
    r = run_cli(*args, cwd=tmp_path / "elsewhere", timeout=120)
    assert r.returncode == 0, r.stderr
    rows = _rows(out, "hang")
    assert [row["status"] for row in rows] == ["ok", "ok", "timeout", "ok"]
    assert rows[2]["error"] == "timed out after 2.5 s"
    assert int(pid_file.read_text()) != os.getpid()  # (a fresh process ran it)


def test_serial_run_timeout_outside_the_main_thread_is_refused(tmp_path):
    p = _write(tmp_path, "thread", "")
    study = spec.read(p, set(runner.metric_names()))
    got: list[BaseException] = []

    def go() -> None:
        try:
            runner.run(study, tmp_path / "out", engine="serial", run_timeout=5.0)
        except BaseException as exc:  # the test reports whatever came out
            got.append(exc)

    t = threading.Thread(target=go)
    t.start()
    t.join(60)
    assert len(got) == 1 and isinstance(got[0], QuadmpcError)
    assert "--run-timeout with --engine serial needs the main thread" in str(got[0])
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("value", ["0", "-2", "nan", "inf", "86400.5", "ten"])
def test_bad_run_timeout_is_one_line_naming_the_option_and_range(tmp_path, capsys, value):
    p = _write(tmp_path, "t", "")
    with pytest.raises(SystemExit) as exc:
        main(["study", str(p), "--out", str(tmp_path / "out"), f"--run-timeout={value}"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "--run-timeout" in err and "(0, 86400]" in err and repr(value) in err
    assert not (tmp_path / "out").exists()


def test_run_timeout_range_in_the_python_api(tmp_path):
    p = _write(tmp_path, "api", "")
    study = spec.read(p, set(runner.metric_names()))
    for bad in (0, -1.0, float("nan"), 86_401, True, "5"):
        with pytest.raises(QuadmpcError, match=r"--run-timeout must be .* in \(0, 86400\]"):
            runner.run(study, tmp_path / "out", engine="serial", run_timeout=bad)
    assert not (tmp_path / "out").exists()


@pytest.mark.ray
@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs Linux /proc")
def test_ray_cancels_a_run_past_the_timeout(tmp_path, quadmpc_cli):
    pytest.importorskip("ray")
    pid_file = tmp_path / "hung.pid"
    p = _write(tmp_path, "hang", HANG.format(pid=pid_file))
    out = tmp_path / "out"
    ray_tmp = tempfile.mkdtemp(prefix="qray")  # private and short (unix socket paths)
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env["RAY_TMPDIR"] = ray_tmp
    args = ["study", str(p), "--out", str(out), "--engine", "ray", "--jobs", "2"]
    hung = None
    try:
        r = subprocess.run(
            # 45 s: Ray's timeout counts from the task's submission, so a worker's cold start
            # (each cancel ends one) counts too: 8-9 s for these 0.1 s runs with 4 busy
            # processes on the 2 cores, and once more than 20 s (8 s cut runs before the
            # update that writes the pid file)
            [*quadmpc_cli, *args, "--run-timeout", "45"],
            capture_output=True,
            text=True,
            timeout=300,
            env=env,
            cwd=tmp_path,
        )
        assert r.returncode == 0, r.stderr
        hung = int(pid_file.read_text())
        rows = _rows(out, "hang")
        assert [row["status"] for row in rows] == ["ok", "ok", "timeout", "ok"]
        assert rows[2]["error"] == "timed out after 45 s"
        assert not _alive(hung), "ray.cancel(force=True) left the run's worker running"
    finally:
        if hung is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(hung, signal.SIGKILL)
        for pid in processes_naming(ray_tmp):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        shutil.rmtree(ray_tmp, ignore_errors=True)


def test_the_readme_controller_study_runs_as_written(tmp_path, capsys):
    """The docs' study over controllers (shortened to 2 s runs), with a PD in my_pd.py in place
    of the example controller the page names."""
    page = (Path(__file__).resolve().parents[2] / "docs" / "studies.md").read_text()
    (text,) = [b for b in re.findall(r"```toml\n(.*?)```", page, re.S) if "controllers" in b]
    short = text.replace("duration = 4.0", "duration = 2.0").replace(
        "settle_time = 2.0", "settle_time = 1.0"
    )
    short = short.replace("examples/pd_controller.py:make", "my_pd.py:make")
    assert short != text
    d = tmp_path / "mine"
    d.mkdir()
    (d / "my_pd.py").write_text(PD)
    (d / "controllers.toml").write_text(short)
    out = tmp_path / "out"
    args = ["study", str(d / "controllers.toml"), "--out", str(out), "--jobs", "2"]
    assert main(args) == 0
    rows = _rows(out, "controllers")
    assert [row["status"] for row in rows] == ["ok"] * 8
    assert [row["run.controller"] for row in rows[::2]] == ["mpc", "px4", "se3", "my_pd.py:make"]
    assert len({row["seed"] for row in rows[::2]}) == len({row["seed"] for row in rows[1::2]}) == 1
    summary = (out / "controllers" / "summary.md").read_text()
    assert "| run.controller = my_pd.py:make | 2 | 0 |" in summary
