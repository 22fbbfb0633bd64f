"""Fault injection: what the command does when the world misbehaves (peers, disks, signals, pipes).

Most tests run ``python -m quadmpc.sim.cli`` in a subprocess with a timeout, so that a hang, a
signal or a byte written straight to the terminal by Rust is seen as a user would see it. Every
socket is on 127.0.0.1.
"""

from __future__ import annotations

import dataclasses
import errno
import http.server
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest
import rerun as rr

from quadmpc.sim.cli import main
from quadmpc.sim.output import folders, recorder
from quadmpc.sim.output.recorder import writer as recorder_writer

# make test, not make test-fast: the command, recordings and viewers
pytestmark = pytest.mark.slow

SHORT_RUN = "short-N30-M10-full"
"""conftest's short_toml's run folder: N = 30 is not the default 70, so the name says so."""


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "RUST_LOG"}
    env.update(extra)
    return env


def cli(*argv: str, timeout: float = 60, env=None, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "quadmpc.sim.cli", *argv],
        capture_output="stdout" not in kw,
        text=True,
        timeout=timeout,
        env=_env() if env is None else env,
        **kw,
    )


def _rrd_verifies(path: Path) -> bool:
    rerun = Path(sys.executable).parent / "rerun"
    p = subprocess.run([str(rerun), "rrd", "verify", str(path)], capture_output=True, timeout=60)
    return p.returncode == 0


def _rust_lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if "re_" in ln or "ERROR" in ln or "WARN" in ln]


# ----------------------------------------------------------------------------- 1: a mute peer
def test_connect_to_a_mute_peer_warns_once_writes_everything_and_ends(tmp_path, short_toml):
    """A socket that only listen()s: the kernel completes the handshake, nobody ever answers."""
    out, rrd = tmp_path / "out", tmp_path / "live.rrd"
    with socket.socket() as mute:
        mute.bind(("127.0.0.1", 0))
        mute.listen(16)
        url = f"rerun+http://127.0.0.1:{mute.getsockname()[1]}/proxy"
        t0 = time.monotonic()
        argv = ["run", "--config", str(short_toml), "--out", str(out), "--connect", url]
        p = cli(*argv, "--record", str(rrd), timeout=90)
        elapsed = time.monotonic() - t0
    assert p.returncode == 0, p.stderr
    assert p.stderr.count("quadmpc: warning:") == 1 and url in p.stderr, p.stderr
    assert not _rust_lines(p.stderr), p.stderr
    # It ends: unbounded, Rerun's disconnect blocks forever (the 90 s timeout would fire). About
    # 8 s on a quiet machine (process start, a 2 s run, the 6 s bound); the margin is for a
    # loaded CI machine, not a speed target.
    assert elapsed < 45.0, elapsed
    assert (out / SHORT_RUN / "metrics.json").exists()
    assert _rrd_verifies(rrd)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["live.rrd", "out", "short.toml"]


# ----------------------------------------------------------------------------- 2: --spawn
FAKE_RERUN = """#!{python}
import os, socket, sys, time
if "--version" in sys.argv:
    print("rerun-cli 0.41.0")
    sys.exit(0)
with open({marker!r}, "a") as fh:
    fh.write(str(os.getpid()) + " " + " ".join(sys.argv[1:]) + "\\n")
null = os.open(os.devnull, os.O_RDWR)
for fd in (0, 1, 2):  # let go of the caller's pipes, or its reader waits for this process
    os.dup2(null, fd)
port = int(next(a.split("=", 1)[1] for a in sys.argv if a.startswith("--port=")))
s = socket.socket()
s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
s.bind(("127.0.0.1", port))
s.listen(16)
s.settimeout(0.2)
end = time.monotonic() + 20
while time.monotonic() < end:  # accept and hang up: not a viewer, but it ran and listened
    try:
        s.accept()[0].close()
    except OSError:
        pass
"""


def test_spawn_starts_the_viewer_executable(tmp_path, short_toml):
    if recorder.viewer_reachable("rerun+http://127.0.0.1:9876/proxy", 0.2):
        pytest.skip("something already listens on Rerun's default port 9876")
    bindir, marker = tmp_path / "bin", tmp_path / "spawned.txt"
    bindir.mkdir()
    fake = bindir / "rerun"
    fake.write_text(FAKE_RERUN.format(python=sys.executable, marker=str(marker)))
    fake.chmod(0o755)
    env = _env(PATH=f"{bindir}{os.pathsep}{os.environ['PATH']}", DISPLAY=":99")
    try:
        argv = ["run", "--config", str(short_toml), "--out", str(tmp_path / "out"), "--spawn"]
        p = cli(*argv, env=env, timeout=60)
        assert marker.exists(), p.stderr  # the viewer was started...
        assert "--port=9876" in marker.read_text()
        assert p.returncode == 0, p.stderr
        assert "does not listen" not in p.stderr and "spawn() call ignored" not in p.stderr
        assert (tmp_path / "out" / SHORT_RUN / "metrics.json").exists()
    finally:
        if marker.exists():
            for line in marker.read_text().splitlines():
                try:
                    os.kill(int(line.split()[0]), signal.SIGKILL)
                except ProcessLookupError:
                    pass


# ----------------------------------------------------------------------------- 5: not a viewer
def test_a_listener_that_is_not_a_viewer_gives_only_the_one_warning(tmp_path, short_toml):
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    url = f"rerun+http://127.0.0.1:{server.server_address[1]}/proxy"
    try:
        argv = ["run", "--config", str(short_toml), "--out", str(tmp_path / "out")]
        p = cli(*argv, "--connect", url, timeout=30)
    finally:
        server.shutdown()
        server.server_close()
    assert p.returncode == 0, p.stderr
    lines = p.stderr.splitlines()
    assert [ln for ln in lines if not ln.startswith(f"[1/1] {SHORT_RUN}")] == [
        next(ln for ln in lines if ln.startswith("quadmpc: warning:"))
    ], p.stderr
    assert url in p.stderr and "\x1b[" not in p.stderr  # no coloured Rust log lines


def test_rerun_own_log_is_kept_when_the_user_asks_for_it(tmp_path):
    code = "import os, quadmpc.sim.cli as c; c._quiet_rust_log(); print(os.environ['RUST_LOG'])"
    p = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=_env(RUST_LOG="debug")
    )
    assert p.stdout.strip() == "debug"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env())
    assert p.stdout.strip() == "off"


# ----------------------------------------------------------------------------- 6: a full disk
@pytest.fixture()
def small_disk():
    """A 2 MB tmpfs, mounted outside pytest's temporary folders (which other pytest sessions on
    the machine may prune while it is mounted)."""
    if os.name != "posix" or os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    disk = Path(tempfile.mkdtemp(prefix="quadmpc-small-disk-"))
    p = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(disk)], capture_output=True
    )
    if p.returncode != 0:
        disk.rmdir()
        pytest.skip(f"cannot mount a tmpfs here: {p.stderr.decode().strip()}")
    try:
        yield disk
    finally:
        subprocess.run(["umount", str(disk)], check=False)
        disk.rmdir()


def test_record_onto_a_full_disk_names_it_and_keeps_the_run_folder(small_disk, capsys):
    out, rrd = small_disk / "out", small_disk / "spiral.rrd"  # the recording needs ~18 MB
    argv = ["run", "spiral", "--mode", "ideal", "--out", str(out), "--record", str(rrd)]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "no space left on device" in err.lower(), err
    assert "File-writer thread" not in err
    assert (out / "spiral-ideal" / "metrics.json").exists()
    assert (out / "spiral-ideal" / "timeseries.csv").stat().st_size > 100_000
    assert sorted(x.name for x in small_disk.iterdir()) == ["out"]  # no partial recording
    assert sorted(x.name for x in out.iterdir()) == ["spiral-ideal"]


def test_a_recording_that_does_not_fit_leaves_the_run_folder(
    tmp_path, short_toml, monkeypatch, capsys
):
    def full(result, path, **kw):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(recorder, "record", full)
    out, rrd = tmp_path / "out", tmp_path / "x.rrd"
    assert main(["run", "--config", str(short_toml), "--out", str(out), "--record", str(rrd)]) == 1
    err = capsys.readouterr().err
    assert "No space left on device" in err and str(rrd) in err, err
    assert (out / SHORT_RUN / "metrics.json").exists()


def test_reproduce_record_keeps_run_folders_when_a_recording_does_not_fit(
    tmp_path, monkeypatch, capsys
):
    from quadmpc.sim.run import reproduce as rep
    from quadmpc.sim.run import scenarios
    from quadmpc.sim.run.cascade import RunSettings

    sc = dataclasses.replace(scenarios.pulse(), duration=1.0)
    monkeypatch.setattr(rep, "reproduce_plan", lambda: [(sc, RunSettings(mode="ideal"))])
    monkeypatch.setattr(rep, "comparison_plan", lambda controllers=(): [])

    def full(result, path, **kw):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(recorder, "record", full)
    assert main(["reproduce", "--out", str(tmp_path), "--record"]) == 1
    err = capsys.readouterr().err
    assert "No space left on device" in err and "recording.rrd" in err, err
    (run_dir,) = [p for p in tmp_path.iterdir() if p.name.startswith("pulse")]
    assert (run_dir / "metrics.json").exists() and not (run_dir / "recording.rrd").exists()


def test_rerun_file_writer_failure_is_reported_as_the_disk_error(tmp_path, monkeypatch):
    """Rerun says only 'File-writer thread shut down prematurely': the recorder finds the cause."""
    from quadmpc.sim.run import scenarios
    from quadmpc.sim.run.cascade import RunSettings, run

    res = run(dataclasses.replace(scenarios.pulse(), duration=0.5), RunSettings())

    def flush(self, *a, **k):
        raise RuntimeError("File-writer thread shut down prematurely")

    def probe(fd, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(rr.RecordingStream, "flush", flush)
    monkeypatch.setattr(recorder_writer, "_probe_write", probe)
    target = tmp_path / "x.rrd"
    with pytest.raises(OSError, match="No space left on device") as info:
        recorder.record(res, target)
    assert info.value.errno == errno.ENOSPC and str(target) in str(info.value)
    assert list(tmp_path.iterdir()) == []


# A recording whose file writer stalls. Rerun 0.41's writer can die on a full disk with a flush
# request still queued, and then flush() (timeout 1e38 by default) waits forever: seen in about 1
# of 30 runs of `quadmpc run spiral --mode ideal --record` onto a 2 MB tmpfs (its stack: the main
# thread in RecordingStream.flush). The same wait is made certain here: the recording's
# temporary file is a pipe drained by a `cat` of its own until Rerun has opened its sink (`save`,
# `set_sinks`), then stopped (SIGSTOP), so the writer blocks once the pipe is full. The reader is
# a process, not a thread of this one: Rerun holds the GIL while it opens the sink, and a thread
# not yet at its open() then never gets there (that deadlock hung about 1 run in 15 under load).
# The command runs as main() in a fresh process (`-c` below).
STALLED_WRITER = """
import os, signal, subprocess, sys
import rerun as rr
from quadmpc.sim.cli import main
from quadmpc.sim.output.recorder import live, writer

writer.WRITE_STALL_S = float(os.environ["STALL_S"])
readers = []

def pipe_read_until_open(path):
    p = path.with_name(f".{path.name}.pipe.tmp")
    os.mkfifo(p)
    quiet = dict.fromkeys(("stdin", "stdout", "stderr"), subprocess.DEVNULL)
    cat = subprocess.Popen(["cat", str(p)], **quiet)  # (none holds the test's pipes open)
    readers.append(cat)
    # cat outlives nothing: killed once this process has ended (killing it before, at exit,
    # broke the pipe under Rerun's blocked writer thread, which then aborted the process)
    watch = f"while kill -0 {os.getpid()} 2>/dev/null; do sleep 0.2; done; kill -9 {cat.pid}"
    subprocess.Popen(["sh", "-c", watch], **quiet)
    return p

def stop_reading():
    for r in readers:
        r.send_signal(signal.SIGSTOP)

for name in ("save", "set_sinks"):
    def opened(self, *a, _open=getattr(rr.RecordingStream, name), **k):
        out = _open(self, *a, **k)
        stop_reading()
        return out
    setattr(rr.RecordingStream, name, opened)

writer._temp_path = live._temp_path = pipe_read_until_open  # record() and LiveRecorder
sys.exit(main(sys.argv[1:]))
"""

STALL_ARGS = {
    "record": [],
    # no viewer at that port: the live recorder writes the file alone
    "live-file": ["--connect", "rerun+http://127.0.0.1:9/proxy"],
}


def _stalled(tmp_path, short_toml, extra, stall_s):
    argv = ["run", "--config", str(short_toml), "--out", str(tmp_path / "out"), *extra]
    argv += ["--record", str(tmp_path / "r.rrd")]
    return subprocess.Popen(
        [sys.executable, "-c", STALLED_WRITER, *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(STALL_S=str(stall_s), RUST_LOG="off"),  # rerun is imported before main()
    )


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="named pipes")
@pytest.mark.parametrize("how", sorted(STALL_ARGS))
def test_a_stalled_recording_ends_in_the_write_error_not_a_hang(tmp_path, short_toml, how):
    """A writer that makes no progress for WRITE_STALL_S (2 s here): exit 1 within a bounded
    time (120 s: 10-26 s seen on a loaded 2-core machine), one error line naming the recording,
    the run folder kept, nothing left beside it."""
    proc = _stalled(tmp_path, short_toml, STALL_ARGS[how], 2.0)
    try:
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 1, err
    (line,) = [ln for ln in err.splitlines() if ln.startswith("quadmpc: error:")]
    assert f"cannot write the recording {tmp_path / 'r.rrd'}" in line, err
    assert "stalled" in line and "Traceback" not in err, err
    assert (tmp_path / "out" / SHORT_RUN / "metrics.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "short.toml"]


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="named pipes")
def test_sigterm_ends_a_stalled_recording(tmp_path, short_toml):
    """SIGTERM while the command waits on a stalled writer (one that would stall for 10 min)
    ends it with 143 within 30 s, and removes the temporary file."""
    proc = _stalled(tmp_path, short_toml, [], 600.0)
    try:
        deadline = time.monotonic() + 120
        while not any(p.name.endswith(".pipe.tmp") for p in tmp_path.iterdir()):
            assert proc.poll() is None and time.monotonic() < deadline, "no recording started"
            time.sleep(0.05)
        time.sleep(1.0)  # the writer is blocked by now (the pipe holds 64 KiB)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "terminated" in err and "Traceback" not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "short.toml"]


# ----------------------------------------------------------------------------- 7: SIGTERM
@pytest.mark.skipif(not hasattr(signal, "SIGTERM") or os.name != "posix", reason="POSIX signals")
def test_sigterm_while_writing_cleans_up_like_sigint(tmp_path):
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "quadmpc.sim.cli", "run", "spiral", "--mode", "ideal"]
    argv += ["--plot", "--out", str(out)]
    proc = subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )
    try:
        deadline = time.monotonic() + 60
        while not (out.exists() and any(p.name.endswith(".tmp") for p in out.iterdir())):
            assert proc.poll() is None and time.monotonic() < deadline, "no temp folder seen"
            time.sleep(0.005)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode not in (0, -signal.SIGTERM), (proc.returncode, err)
    assert proc.returncode == 128 + signal.SIGTERM
    assert len(err.strip().splitlines()) == 1 and "terminated" in err, err
    assert list(out.iterdir()) == []


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_a_stale_temp_folder_of_a_dead_process_is_removed_by_the_next_run(tmp_path, short_toml):
    out = tmp_path / "out"
    dead, live = _dead_pid(), os.getpid()
    stale = out / f".{SHORT_RUN}.{dead}.abc123.tmp"
    other_stale = out / f".pulse-ideal.{dead}.def456.tmp"
    stale_rrd = tmp_path / f".x.rrd.{dead}.0a1b2c3d.tmp"
    owned = out / f".{SHORT_RUN}.{live}.xyz789.tmp"
    for d in (stale, other_stale, owned):
        d.mkdir(parents=True)
        (d / "timeseries.csv").write_text("t\n")
    stale_rrd.write_bytes(b"x")
    argv = ["run", "--config", str(short_toml), "--out", str(out)]
    assert main([*argv, "--record", str(tmp_path / "x.rrd")]) == 0
    assert not stale.exists() and not other_stale.exists() and not stale_rrd.exists()
    assert owned.exists()  # a live process (this one) owns it
    assert (out / SHORT_RUN / "metrics.json").exists()


def test_temp_names_carry_the_owner_pid(tmp_path):
    seen = []

    def fill(folder: Path) -> None:
        seen.append(folder.name)

    folders.write_atomically(tmp_path / "run", fill)
    assert seen[0].startswith(f".run.{os.getpid()}.") and seen[0].endswith(".tmp")
    assert folders.temp_owner(Path(seen[0])) == os.getpid()
    assert recorder_writer._temp_path(tmp_path / "x.rrd").name.startswith(f".x.rrd.{os.getpid()}.")


# ----------------------------------------------------------------------------- 8: stdout
def test_a_closed_pipe_on_stdout_ends_quietly():
    r, w = os.pipe()
    os.close(r)  # the reader is gone before anything is written (`quadmpc list | true`)
    try:
        p = cli("list", stdout=w, stderr=subprocess.PIPE, timeout=30)
    finally:
        os.close(w)
    assert p.returncode == 141, p.stderr  # 128 + SIGPIPE, what a shell reports for `yes | true`
    assert p.stderr == ""


def test_list_piped_into_head_exits_like_a_unix_tool():
    p = subprocess.run(
        f"'{sys.executable}' -m quadmpc.sim.cli list | head -1; echo rc=${{PIPESTATUS[0]}}",
        shell=True,
        executable="/bin/bash",
        capture_output=True,
        text=True,
        timeout=30,
        env=_env(),
    )
    first, rc = p.stdout.splitlines()
    assert first.startswith("pulse") and rc in ("rc=0", "rc=141"), p.stdout
    assert p.stderr == ""


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_stdout_is_named_as_standard_output():
    with open("/dev/full", "w") as full:
        p = cli("list", stdout=full, stderr=subprocess.PIPE, timeout=30)
    assert p.returncode == 1
    (line,) = p.stderr.splitlines()
    assert "standard output" in line and "No space left on device" in line, line
    assert "results" not in line
