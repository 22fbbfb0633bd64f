"""Study engines: the same table on serial, local and Ray; failures are rows; SIGKILL + --resume."""

import contextlib
import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from _procfs import processes_naming

import quadmpc
from quadmpc.sim.cli import main
from quadmpc.sim.run.scenarios import ForceStep
from quadmpc.sim.studies import engine, ray_engine, runner
from quadmpc.sim.studies.store import TIMING_COLUMNS, read_partial

# make test, not make test-fast: studies, controllers and vehicles end to end
pytestmark = pytest.mark.slow

# 2 x 2 grid, 3 random draws: 12 runs of 2 s
STUDY = """
name = "twelve"
base = "pulse"
seed = 5
runs = 3
[set]
duration = 2.0
settle_time = 1.0
[grid]
"mpc.N" = [20, 40]
"run.mode" = ["ideal", "full"]
[random]
"mpc.phi_max_deg" = { uniform = [6, 10] }
"initial_position" = { normal = { mean = [0, 0, 10], std = [0.1, 0.1, 0.1] } }
"mpc.M" = { choice = [5, 10] }
[output]
metrics = ["rms_error_settled_m", "max_tilt_act_deg"]
worst = { by = "max_error_settled_m", count = 2 }
"""


def _study(tmp_path, text=STUDY):
    p = tmp_path / "twelve.toml"
    p.write_text(text)
    return p


def _table(out, name="twelve"):
    return pq.read_table(out / name / "runs.parquet")


def _no_timing(t):
    return t.drop_columns([c for c in TIMING_COLUMNS if c in t.column_names])


@pytest.fixture(scope="module")
def serial_table(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("serial")
    res = quadmpc.study(_study(tmp), tmp / "o", engine="serial")
    assert res.ran == res.total == 12 and res.failed == 0
    return _table(tmp / "o")


def test_serial_table_has_one_row_per_run_with_factors_and_metrics(serial_table):
    t = serial_table
    assert t.num_rows == 12 and t.column("index").to_pylist() == list(range(12))
    for c in ("seed", "mpc.N", "run.mode", "mpc.phi_max_deg", "initial_position[2]", "mpc.M"):
        assert c in t.column_names
    for c in ("rms_error_settled_m", "violations_act.count", "status", "error", "run_wall_s"):
        assert c in t.column_names
    assert set(t.column("status").to_pylist()) == {"ok"}
    assert t.column("mode").to_pylist() == t.column("run.mode").to_pylist()  # factor reached run
    assert t.column("phi_max_deg").to_pylist() == pytest.approx(
        t.column("mpc.phi_max_deg").to_pylist()
    )


@pytest.fixture(scope="module")
def local_out(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("local")
    out = tmp / "o"
    quadmpc.study(_study(tmp), out, engine="local", jobs=2)
    return out


def test_local_two_workers_gives_the_same_table(local_out, serial_table):
    out = local_out
    assert _no_timing(_table(out)).equals(_no_timing(serial_table))
    summary = (out / "twelve" / "summary.md").read_text()
    assert "## mpc.N = 20, run.mode = full" in summary and "Worst 2 by" in summary
    figs = {f.name for f in (out / "twelve" / "figures").iterdir()}
    assert {"box-rms_error_settled_m.png", "scatter-max_tilt_act_deg.png", "violations.png"} <= figs


@pytest.mark.ray
@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs Linux /proc")
def test_ray_engine_without_address_from_a_fresh_process_gives_the_local_table(tmp_path, local_out):
    """Audit item 3: `quadmpc study FILE --engine ray` (no --address, no cluster running) started
    Ray in a thread and died after 64 s ("Failed to connect to GCS within 60 seconds")."""
    import shutil
    import tempfile

    pytest.importorskip("ray")
    p = _study(tmp_path)
    out = tmp_path / "o"
    # a private, short Ray temp folder (unix socket paths are limited to about 107 bytes)
    ray_tmp = tempfile.mkdtemp(prefix="qray")
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env["RAY_TMPDIR"] = ray_tmp
    script = Path(sys.executable).with_name("quadmpc")
    exe = [str(script)] if script.exists() else [sys.executable, "-m", "quadmpc.sim.cli"]
    try:
        r = subprocess.run(
            [*exe, "study", str(p), "--out", str(out), "--engine", "ray", "--jobs", "2"],
            capture_output=True,
            text=True,
            timeout=300,
            env=env,
        )
        assert r.returncode == 0, r.stderr
        assert "12 runs (12 run now)" in r.stdout and "Traceback" not in r.stderr
        assert _no_timing(_table(out)).equals(_no_timing(_table(local_out)))
        deadline = time.monotonic() + 20  # the study shut its cluster down
        while time.monotonic() < deadline and processes_naming(ray_tmp):
            time.sleep(0.2)
        assert not processes_naming(ray_tmp), "the study left its Ray cluster running"
    finally:
        for pid in processes_naming(ray_tmp):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        shutil.rmtree(ray_tmp, ignore_errors=True)


@pytest.mark.ray
def test_ray_gives_the_same_table_and_a_killed_task_is_a_row(tmp_path, serial_table, monkeypatch):
    ray = pytest.importorskip("ray")
    p = _study(tmp_path)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    try:
        # the check before a join (--address host:port) passes for a real Ray head
        ray_engine._check_reachable(ray.get_runtime_context().gcs_address, "join it")
        out = tmp_path / "o"
        quadmpc.study(p, out, engine="ray", jobs=2)
        assert _no_timing(_table(out)).equals(_no_timing(serial_table))

        def chunk(specs, keep_dir, expect=0):  # a closure: Ray ships it by value to its workers
            import os
            import signal

            from quadmpc.sim.studies import engine

            for s in specs:
                if s.index == 5:
                    os.kill(os.getpid(), signal.SIGKILL)
            return [engine.execute(s, keep_dir) for s in specs]

        monkeypatch.setattr(ray_engine, "_ray_chunk", chunk)
        out = tmp_path / "k"
        quadmpc.study(p, out, engine="ray", jobs=2)
        st = _statuses(_table(out))
        assert sorted(st) == list(range(12)) and st[5] == "killed"
        assert all(v == "ok" for k, v in st.items() if k != 5)
        assert "Ray task failed" in _table(out).column("error").to_pylist()[5]
    finally:
        ray.shutdown()


def _faulty(kill=None, raise_at=(2,), diverge_at=(7,)):
    real = engine.simulate

    def simulate(spec):
        if spec.index == kill:
            os.kill(os.getpid(), signal.SIGKILL)
        if spec.index in raise_at:
            raise ZeroDivisionError("injected")
        if spec.index in diverge_at:  # a real divergence: MuJoCo's instability check fires
            huge = (ForceStep(0.1, (2e10, 0.0, 0.0)),)
            spec = dataclasses.replace(
                spec, scenario=dataclasses.replace(spec.scenario, disturbances=huge)
            )
        return real(spec)

    return simulate


def _statuses(t):
    return dict(zip(t.column("index").to_pylist(), t.column("status").to_pylist(), strict=True))


def test_serial_failures_are_rows(tmp_path, monkeypatch, serial_table):
    monkeypatch.setattr(engine, "simulate", _faulty())
    out = tmp_path / "o"
    res = quadmpc.study(_study(tmp_path), out, engine="serial")
    assert res.failed == 2  # failed runs are rows of the table, not an exception
    t = _table(out)
    st = _statuses(t)
    assert st[2] == "error" and st[7] == "diverged"
    assert all(v == "ok" for k, v in st.items() if k not in (2, 7))
    errs = t.column("error").to_pylist()
    assert errs[2].startswith("ZeroDivisionError: injected") and "MuJoCo instability" in errs[7]
    assert t.column("rms_error_settled_m").to_pylist()[2] is None
    ok = [i for i in range(12) if i not in (2, 7)]
    want = serial_table.column("rms_error_settled_m").to_pylist()
    assert [t.column("rms_error_settled_m").to_pylist()[i] for i in ok] == [want[i] for i in ok]
    assert "| 2 | error | ZeroDivisionError" in (out / "twelve" / "summary.md").read_text()


def test_local_killed_worker_is_a_row_and_the_rest_complete(tmp_path, monkeypatch, serial_table):
    monkeypatch.setattr(engine, "simulate", _faulty(kill=5))  # forked workers inherit the patch
    out = tmp_path / "o"
    quadmpc.study(_study(tmp_path), out, engine="local", jobs=2)
    t = _table(out)
    st = _statuses(t)
    assert sorted(st) == list(range(12))
    assert st[5] == "killed" and st[2] == "error" and st[7] == "diverged"
    assert "SIGKILL" in t.column("error").to_pylist()[5]
    assert all(v == "ok" for k, v in st.items() if k not in (2, 5, 7))
    ok = [i for i in range(12) if i not in (2, 5, 7)]
    got, want = _no_timing(t).to_pylist(), _no_timing(serial_table).to_pylist()
    assert [got[i] for i in ok] == [want[i] for i in ok]


LONG = STUDY.replace("duration = 2.0", "duration = 8.0").replace("runs = 3", "runs = 6")


def test_sigkill_then_resume_completes_without_rerunning(tmp_path):
    p = _study(tmp_path, LONG)
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "quadmpc.sim.cli", "study", str(p), "--out", str(out)]
    proc = subprocess.Popen(
        [*cmd, "--jobs", "2"],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    table = out / "twelve" / "runs.parquet"
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline:
            with contextlib.suppress(OSError, pa.ArrowException):  # no part yet
                if read_partial(table.parent).num_rows >= 4:  # the parts, as a reader sees them
                    break
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the study and its workers
        proc.wait()
    assert not table.exists()  # the rows are in runs.parts/ until the study ends
    before = read_partial(table.parent).to_pylist()
    assert 4 <= len(before) < 24, "kill the study while it runs"
    stale = table.parent / ".runs.k1ll3d.parquet.tmp"  # as a kill during a table write leaves
    stale.write_bytes(b"half a table")
    r = subprocess.run([*cmd, "--resume"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert f"{len(before)} already done" in r.stdout
    after = pq.read_table(table).to_pylist()
    assert [row["index"] for row in after] == list(range(24))  # complete, no duplicates
    assert not stale.exists()  # --resume removed the half-written table
    assert all(row["status"] == "ok" for row in after)
    by_index = {row["index"]: row for row in after}
    for row in before:  # not run again: the stored rows, wall times included, are unchanged
        assert by_index[row["index"]] == row


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(c) for c in text.split()]


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
def test_workers_end_when_the_study_is_killed(tmp_path):
    """SIGKILL of the study process alone (not its group): its workers notice and end."""
    p = _study(tmp_path, LONG)
    cmd = [sys.executable, "-m", "quadmpc.sim.cli", "study", str(p), "--out", str(tmp_path / "o")]
    proc = subprocess.Popen(
        [*cmd, "--jobs", "2"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    kids: list[int] = []
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and len(kids) < 2:
        kids = _children(proc.pid)
        time.sleep(0.05)
    assert len(kids) == 2, "the local engine starts two workers"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.1)
    try:
        assert not any(_alive(k) for k in kids), "orphaned workers kept running"
    finally:
        for k in kids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(k, signal.SIGKILL)


def test_sigterm_ends_a_serial_study_like_ctrl_c(tmp_path):
    """SIGTERM during a serial study: exit 143, no run recorded for the interrupted one."""
    p = _study(tmp_path, LONG)
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "quadmpc.sim.cli", "study", str(p), "--out", str(out)]
    proc = subprocess.Popen(
        [*cmd, "--engine", "serial"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    table = out / "twelve" / "runs.parquet"
    deadline = time.monotonic() + 300  # generous: the machine may be loaded
    while time.monotonic() < deadline and not (table.parent / "runs.parts").exists():
        time.sleep(0.05)  # the first rows are written
    started = (table.parent / "runs.parts").exists()  # else SIGTERM before any row: no table
    proc.send_signal(signal.SIGTERM)
    try:
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert started, "no row written within 300 s"
    assert proc.returncode == 143, err
    rows = pq.read_table(table).to_pylist()
    assert all(r["status"] == "ok" for r in rows)  # SIGTERM did not become an "error" row
    assert len(rows) < 24


@pytest.mark.ray
def test_a_ray_address_that_is_not_a_cluster_fails_in_bounded_time(tmp_path):
    """Review finding: --address at a live non-Ray port (an HTTP server) hung for minutes; and
    (audit item 17) Ray printed its own warning line before ours: the user sees only ours."""
    import http.server
    import socket
    import threading

    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.BaseHTTPRequestHandler)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    silent = socket.socket()  # accepts connections (the kernel's backlog), never answers
    silent.bind(("127.0.0.1", 0))
    silent.listen(8)
    try:
        p = _study(tmp_path)
        cmd = [sys.executable, "-m", "quadmpc.sim.cli", "study", str(p), "--out", str(tmp_path)]
        env = {**os.environ, "QUADMPC_RAY_JOIN_TIMEOUT": "8"}
        for port, why in (
            (srv.server_address[1], "is not a Ray cluster"),
            (silent.getsockname()[1], "no answer within"),
        ):
            address = f"127.0.0.1:{port}"
            t0 = time.monotonic()
            r = subprocess.run(
                [*cmd, "--engine", "ray", "--address", address],
                capture_output=True,
                text=True,
                timeout=90,
                env=env,
            )
            assert time.monotonic() - t0 < 60
            assert r.returncode == 2
            assert r.stderr.startswith(
                f"quadmpc: error: --engine ray: cannot join the Ray cluster at {address}: "
            ), r.stderr
            assert r.stderr.count("\n") == 1 and why in r.stderr, r.stderr
            assert not (tmp_path / "twelve").exists()
    finally:
        srv.shutdown()
        silent.close()


@pytest.mark.ray
def test_ray_client_address_without_ray_client_is_one_line(tmp_path, capsys, monkeypatch):
    """Audit item 14: ray://host:port needs Ray Client (grpcio, from ray[client])."""
    pytest.importorskip("ray")
    monkeypatch.setitem(sys.modules, "grpc", None)  # `import grpc` raises ImportError
    out = tmp_path / "o"
    p = _study(tmp_path)
    rc = main(["study", str(p), "--out", str(out), "--engine", "ray", "--address", "ray://h:1"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1, err
    assert err.startswith("quadmpc: error: --address ray://h:1: ray:// needs Ray Client")
    assert "pip install 'quadmpc[ray]'" in err
    assert not out.exists()


def test_a_second_study_into_the_same_folder_is_refused_while_the_first_runs(tmp_path):
    """Audit item 5: two studies into one --out and name both ran and both exited 0 (one's
    study.json over the other's rows); now the folder is locked while a study writes in it.
    The first study has runs for minutes (killed at the end), so that it still runs while the
    two refused commands start on a loaded machine (with LONG's 24 runs it had ended once)."""
    p = _study(tmp_path, LONG.replace("seed = 5", "seed = 3").replace("runs = 6", "runs = 250"))
    out = tmp_path / "o"
    folder = out / "twelve"
    cmd = [sys.executable, "-m", "quadmpc.sim.cli", "study", "--out", str(out)]
    first = subprocess.Popen(
        [*cmd, str(p), "--engine", "serial"],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (folder / "study.json").exists():
            time.sleep(0.05)
        meta = (folder / "study.json").read_bytes()
        (tmp_path / "x").mkdir()
        other = _study(tmp_path / "x", LONG)
        for argv in ([str(other)], [str(p), "--resume"]):  # seed 5; the same study resumed
            r = subprocess.run([*cmd, *argv], capture_output=True, text=True, timeout=60)
            assert first.poll() is None, "the first study must still run"
            assert r.returncode == 2, r.stderr
            assert r.stderr.count("\n") == 1, r.stderr
            assert f"{folder} is in use by another quadmpc study (process {first.pid})" in r.stderr
        assert (folder / "study.json").read_bytes() == meta  # the first one's, untouched
    finally:
        os.killpg(first.pid, signal.SIGKILL)
        first.wait()
    from quadmpc.sim.studies import runner

    runner._check_unlocked(folder)  # the system released the lock of the killed study


def test_jobs_above_the_cores_is_one_warning_and_at_most_one_worker_per_run(
    tmp_path, monkeypatch, capsys
):
    """Audit item 10: --jobs 1000 for 80 runs on 2 cores started 80 workers without a word."""
    pids = tmp_path / "pids"
    real = engine.simulate

    def simulate(spec):  # forked workers inherit the patch: each notes its process id
        with pids.open("a") as fh:
            fh.write(f"{os.getpid()}\n")
        return real(spec)

    monkeypatch.setattr(engine, "simulate", simulate)
    monkeypatch.setattr(engine, "default_jobs", lambda: 1)  # this machine has 1 core
    text = STUDY.replace("runs = 3", "runs = 1").replace("duration = 2.0", "duration = 0.5")
    text = text.replace("settle_time = 1.0", "settle_time = 0.2")
    p = _study(tmp_path, text)
    out = tmp_path / "o"
    assert main(["study", str(p), "--out", str(out), "--jobs", "1000"]) == 0
    err = capsys.readouterr().err
    assert err == (
        "quadmpc: warning: --jobs 1000 is more than the cores here (1): 4 worker processes "
        "(one per run to do) will share them\n"
    )
    assert len(set(pids.read_text().split())) <= 4
    assert _table(out).num_rows == 4


@pytest.mark.parametrize("engine_name", ["local", "serial"])
def test_sigterm_before_the_first_row_exits_143_and_leaves_nothing(tmp_path, engine_name):
    """Audit 3 item 12: SIGTERM in the first seconds of a study (no row written yet) crashed in
    the compaction (``ArrowInvalid: Must pass at least one table``, exit 1, lock file left).
    Now it ends as SIGTERM does (143, one line, no traceback), with the lock file removed and
    nothing half-written: the folder holds only study.json, so the study simply starts again."""
    text = STUDY.replace("duration = 2.0", "duration = 60.0").replace('"ideal", "full"', '"full"')
    p = _study(tmp_path, text)  # full-mode runs of 60 s: no row within the first seconds
    out = tmp_path / "o"
    folder = out / "twelve"
    cmd = [sys.executable, "-m", "quadmpc.sim.cli", "study", str(p), "--out", str(out)]
    proc = subprocess.Popen(
        [*cmd, "--engine", engine_name, "--jobs", "1"]
        if engine_name == "local"
        else [*cmd, "--engine", engine_name],
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if (folder / "study.json").exists() and (folder / runner.LOCK_NAME).exists():
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the study must still run"
        time.sleep(0.3)  # into the engine: the first run is under way
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 143, err
    assert "Traceback" not in err, err
    assert err.strip().splitlines()[-1].startswith("quadmpc: terminated (SIGTERM)"), err
    assert sorted(e.name for e in folder.iterdir()) == ["study.json"]
