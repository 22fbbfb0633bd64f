"""``quadmpc run --serve`` and ``quadmpc view FILE.rrd --serve`` in a real browser; their faults.

The browser is Debian's ``chromium`` (``make test`` installs it when missing), driven by
playwright through its executable path (no browser download), with Chromium's software
rasteriser (SwiftShader) for the viewer's WebGL. Two page loads in all: one against a live
run's server, one against ``view --serve`` of the recording that run saved. Nothing waits a
fixed time: each page is followed by what it reports (Rerun's Viewer Control state, read
through the page's ``window._handle``): its app started, the recording's last time received
and the time cursor at the run's last time (read from the saved file), then screenshots until
the path is drawn. A page whose data source failed (one that came up before its server) or
that shows no recording for :data:`NO_RECORDING_RELOAD_S` is reloaded; all within
:data:`PAGE_DEADLINE_S`, and a failure says what the page reported and the viewer's log. Each
screenshot must show the 3D view with the flown path: the left half of the page (the default
blueprint's 3D view) holds many pixels of the path's colour (:data:`TRAJECTORY_COLOR`, orange)
and is not blank. Every command runs as a user runs it: ``.venv/bin/quadmpc`` in a fresh
process.

Under CI (``CI=true``) a missing chromium FAILS the browser tests: they never pass by skipping.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from quadmpc.sim.output.recorder import TRAJECTORY_COLOR

# make test, not make test-fast: the command, recordings and viewers
pytestmark = pytest.mark.slow

QUADMPC = str(Path(sys.executable).with_name("quadmpc"))
SHORT = 'base = "spiral"\nduration = 6.0\nsettle_time = 1.0\n'
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
]
VIEWPORT = {"width": 960, "height": 600}
PATH_RGB = np.array([round(255 * c) for c in TRAJECTORY_COLOR])


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _children(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (from /proc: no psutil)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                status = (d / "status").read_text()
            except OSError:
                continue
            for line in status.splitlines():
                if line.startswith("PPid:") and int(line.split()[1]) == pid:
                    out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "State:\tZ" not in state


def _start(args: list[str], cwd: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [QUADMPC, *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONFAULTHANDLER": "1"},  # SIGABRT dumps every thread's stack
    )


def _read_until(stream, needle: str, timeout_s: float = 60.0) -> list[str]:
    """Lines of ``stream`` up to and including the first that contains ``needle``."""
    lines: list[str] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = stream.readline()
        if not line:
            break
        lines.append(line)
        if needle in line:
            return lines
    raise AssertionError(f"no line with {needle!r} in {lines}")


def _url(lines: list[str]) -> str:
    (line,) = [ln for ln in lines if "web viewer at" in ln]
    return line.split("web viewer at ", 1)[1].split()[0]


def _path_pixels(png: Path) -> tuple[int, float]:
    """Pixels of the flown path's colour in the 3D view (left half), and its grey-level spread."""
    from PIL import Image

    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    h, w, _ = img.shape
    view = img[int(0.08 * h) : int(0.95 * h), : w // 2]
    close = np.abs(view - PATH_RGB).max(axis=2) <= 25
    return int(close.sum()), float(view.mean(axis=2).std())


# What the page reports. Rerun's web page keeps the viewer's handle as `window._handle` once its
# app has started; `viewer_state()` is the Viewer Control API's state (protobuf), and
# `viewer_control(ViewerControlRequest{get_viewer_logs: {}})` its log (field 2, an empty body).
STATE_JS = "() => window._handle ? Array.from(window._handle.viewer_state()) : null"
LOGS_JS = (
    "async () => window._handle ? "
    "Array.from(await window._handle.viewer_control(new Uint8Array([0x12, 0x00]))) : null"
)
PAGE_DEADLINE_S = 300.0
"""Everything a page must do, on a loaded 2-core machine (load average 6-9 seen): start the app,
receive the whole recording, draw it. The pages load side by side within it."""
NO_RECORDING_RELOAD_S = 60.0
"""An app that started and shows no recording this long (its source failed, or it came up
before its server) is reloaded, at most :data:`MAX_RELOADS` times."""
MAX_RELOADS = 3


def _fields(buf: bytes) -> list[tuple[int, object]]:
    """One level of a protobuf message: (field number, int or bytes) pairs."""

    def varint(i: int) -> tuple[int, int]:
        v = shift = 0
        while True:
            b = buf[i]
            i += 1
            v |= (b & 0x7F) << shift
            shift += 7
            if b < 0x80:
                return v, i

    out, i = [], 0
    while i < len(buf):
        key, i = varint(i)
        field, wire = key >> 3, key & 7
        if wire == 0:
            value, i = varint(i)
        elif wire == 2:
            n, i = varint(i)
            value, i = buf[i : i + n], i + n
        elif wire in (1, 5):
            n = 8 if wire == 1 else 4
            value, i = buf[i : i + n], i + n
        else:
            raise ValueError(f"protobuf wire type {wire}")
        out.append((field, value))
    return out


def _recordings(state: bytes) -> dict[str, tuple[int | None, int | None]]:
    """The page's open recordings: store id -> (last time received, time cursor) on
    ``sim_time`` [ns] (None: none yet). GetViewerStateResponse: recordings = 3; ViewerRecording:
    store_id = 1, timelines = 2, current_time = 3; ViewerTimeline: timeline = 1 (name = 1),
    time_range = 3 (end = 2); TimeCursor: timeline = 1, time = 3 (time = 1)."""
    out = {}
    for f, rec in _fields(state):
        if f != 3:
            continue
        store, end, cursor = "", None, None
        for g, v in _fields(rec):
            if g == 1:
                store = v.decode()
            elif g == 2:
                tl = dict(_fields(v))
                if dict(_fields(tl.get(1, b""))).get(1) == b"sim_time" and 3 in tl:
                    end = dict(_fields(tl[3])).get(2, 0)
            elif g == 3:
                tc = dict(_fields(v))
                if dict(_fields(tc.get(1, b""))).get(1) == b"sim_time" and 3 in tc:
                    cursor = dict(_fields(tc[3])).get(1, 0)
        if store.startswith("Recording:quadmpc:"):
            out[store] = (end, cursor)
    return out


def _log_lines(logs: bytes) -> list[str]:
    """GetViewerLogsResponse (the response's field 2): entries = 1; level = 2, message = 4."""
    (body,) = [v for f, v in _fields(logs) if f == 2] or [b""]
    lines = []
    for f, entry in _fields(body):
        if f == 1:
            e = dict(_fields(entry))
            lines.append(f"{e.get(2, b'').decode()}: {e.get(4, b'').decode(errors='replace')}")
    return lines


def _last_time_ns(rrd: Path) -> int:
    """The last ``sim_time`` [ns] in a recording file, read with Rerun's own reader."""
    import pyarrow as pa
    import pyarrow.compute as pc
    from rerun.chunk import RrdReader

    last = 0
    for chunk in RrdReader(rrd).stream():
        batch = chunk.to_record_batch()
        if "sim_time" in batch.schema.names:
            v = pc.max(batch.column("sim_time").cast(pa.int64())).as_py()
            last = max(last, v or 0)
    return last


class _Page:
    """One page and what it reported: the app started, the whole recording received (its last
    time on ``sim_time`` and the time cursor at ``end_ns``), then drawn."""

    def __init__(self, browser, url: str, end_ns: int, png: Path) -> None:
        self.page, self.url, self.end_ns, self.png = (
            browser.new_page(viewport=VIEWPORT),
            url,
            end_ns,
            png,
        )
        self.reloads, self.count, self.done = 0, 0, False
        self.seen: dict[str, tuple[int | None, int | None]] = {}
        self.logs: list[str] = []
        self._open()

    def _open(self) -> None:
        self.page.goto(self.url, wait_until="commit")
        self.started = None  # when the app first answered

    def step(self) -> None:
        """One round: read the state; reload a page with no recording; once the page holds the
        whole recording, screenshot it until the path's pixels are many and stable."""
        from playwright.sync_api import Error as PlaywrightError
        from playwright.sync_api import TimeoutError as PlaywrightTimeout

        try:
            state = self.page.evaluate(STATE_JS, None)
        except PlaywrightError:  # a navigation in progress: the next round
            return
        if state is None:
            return
        now = time.monotonic()
        self.started = self.started or now
        self.seen = _recordings(bytes(state))
        if not self.seen:
            logs = self.page.evaluate(LOGS_JS, None)
            self.logs = _log_lines(bytes(logs or []))
            failed = any("Data source failed" in ln for ln in self.logs)
            if (
                failed or now - self.started > NO_RECORDING_RELOAD_S
            ) and self.reloads < MAX_RELOADS:
                self.reloads += 1
                self._open()
            return
        if not any(
            (e or 0) >= self.end_ns and (c or 0) >= self.end_ns for e, c in self.seen.values()
        ):
            return  # still receiving: the data's last time, or the cursor, short of the end
        try:
            self.page.screenshot(path=str(self.png), timeout=30_000)
        except PlaywrightTimeout:
            return  # no frame yet (software rendering on a loaded machine): the next round
        n = _path_pixels(self.png)[0]
        # drawn: many path pixels, and no more than a round earlier (the whole path)
        self.done = n > 400 and n <= self.count * 1.02
        self.count = n

    def report(self) -> str:
        return (
            f"{self.url}: {self.reloads} reload(s), recordings (last time, cursor) [ns] "
            f"{self.seen or 'none'}, expected {self.end_ns}; path pixels {self.count}; "
            f"viewer log {self.logs}"
        )


def _shoot(browser, urls: list[str], ends_ns: list[int], pngs: list[Path]) -> list[_Page]:
    """Open every URL at once (the pages load side by side) and follow each by what it reports
    (:class:`_Page`) until all are drawn or :data:`PAGE_DEADLINE_S` has passed."""
    pages = [_Page(browser, u, e, p) for u, e, p in zip(urls, ends_ns, pngs, strict=True)]
    try:
        deadline = time.monotonic() + PAGE_DEADLINE_S
        while not all(p.done for p in pages) and time.monotonic() < deadline:
            time.sleep(1.0)
            for p in pages:
                if not p.done:
                    p.step()
        return pages
    finally:
        for p in pages:
            p.page.close()


@pytest.fixture(scope="module")
def browser():
    exe = shutil.which("chromium")
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is missing on CI: `make test` installs it with apt-get")
        pytest.skip("Debian's chromium is not installed (make test installs it)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, args=CHROMIUM_ARGS)
        yield b
        b.close()


def _stop(p: subprocess.Popen[str], sig: int) -> tuple[int, str]:
    p.send_signal(sig)
    try:
        code = p.wait(30)
    except subprocess.TimeoutExpired:  # where it hangs: its threads' stacks (faulthandler)
        p.send_signal(signal.SIGABRT)
        p.wait(30)
        pytest.fail(f"quadmpc did not end 30 s after signal {sig}; its stderr:\n{p.stderr.read()}")
    return code, p.stderr.read()


@pytest.fixture(scope="module")
def served(tmp_path_factory, browser):
    """A live run with ``--serve`` (saving run.rrd), then ``view run.rrd --serve`` beside it;
    both pages loaded at once; then SIGINT to the run's command, SIGTERM to the view's."""
    tmp = tmp_path_factory.mktemp("serve")
    (tmp / "short.toml").write_text(SHORT)
    web, grpc = _free_port(), _free_port()
    run_args = ["run", "--config", "short.toml", "--mode", "ideal", "--preview", "--out", "out"]
    run_args += ["--record", "run.rrd", "--serve", str(web), "--grpc-port", str(grpc)]
    procs = [_start(run_args, tmp)]
    try:
        run_out = _read_until(procs[0].stdout, "web viewer at")
        run_err = _read_until(procs[0].stderr, "serving the finished run")
        out = tmp / "out"
        folders = sorted(x.name for x in out.iterdir())
        run_files = sorted(x.name for x in (out / folders[0]).iterdir())
        rrd_when_serving = (tmp / "run.rrd").is_file()
        view_args = ["view", "run.rrd", "--serve", str(_free_port())]
        procs.append(_start([*view_args, "--grpc-port", str(_free_port())], tmp))
        view_url = _url(_read_until(procs[1].stdout, "web viewer at"))
        children = [_children(p.pid) for p in procs]
        end = _last_time_ns(tmp / "run.rrd")  # what a page must report as received
        pages = _shoot(
            browser, [_url(run_out), view_url], [end, end], [tmp / "live.png", tmp / "view.png"]
        )
        run_code, run_rest = _stop(procs[0], signal.SIGINT)
        view_code, view_err = _stop(procs[1], signal.SIGTERM)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    return {
        "tmp": tmp,
        "url": _url(run_out),
        "web": web,
        "grpc": grpc,
        "stdout": run_out,
        "stderr": "".join(run_err) + run_rest,
        "folders": folders,
        "run_files": run_files,
        "rrd": rrd_when_serving,
        "children": children,
        "pages": pages,
        "codes": (run_code, view_code),
        "view_stderr": view_err,
    }


def test_run_serve_prints_one_url_bound_to_localhost(served):
    """One line with the URL; the page and the gRPC server on 127.0.0.1 and the given ports."""
    s = served
    assert s["url"].startswith(f"http://127.0.0.1:{s['web']}/?url=")
    assert f"127.0.0.1%3A{s['grpc']}%2Fproxy" in s["url"]
    assert sum("web viewer at" in ln for ln in s["stdout"]) == 1


def test_run_serve_writes_files_before_serving(served):
    """When 'serving the finished run' is printed, the run folder and the recording exist."""
    s = served
    assert s["folders"] == ["short-ideal-preview"]
    assert {"metrics.json", "timeseries.csv", "config.toml"} <= set(s["run_files"])
    assert s["rrd"]


def test_live_run_in_browser_shows_flown_path(served):
    """Headless Chromium receives the whole served run (the page reports its last time) and
    draws its 3D view with the orange flown path."""
    page = served["pages"][0]
    assert page.done and page.count > 400, (page.report(), page.png)


def test_view_serve_in_browser_shows_flown_path(served):
    """``view FILE.rrd --serve``: the saved recording, received and drawn the same way."""
    page = served["pages"][1]
    assert page.done and page.count > 400, (page.report(), page.png)


def test_sigint_130_sigterm_143_and_no_process_left(served):
    """Ctrl-C ends ``run --serve`` with 130, SIGTERM ends ``view --serve`` with 143; each
    server child is gone afterwards, and no traceback."""
    s = served
    assert s["codes"] == (130, 143), (s["stderr"], s["view_stderr"])
    assert all(s["children"]), "each server should have been a child process"
    time.sleep(0.2)
    assert not [c for cs in s["children"] for c in cs if _alive(c)]
    assert "stopped serving (interrupted)" in s["stderr"]
    assert "stopped serving (SIGTERM)" in s["view_stderr"]
    assert "Traceback" not in s["stderr"] + s["view_stderr"]


# ------------------------------------------------------------------- faults (no browser)
def _one_line_exit_2(args: list[str], cwd: Path, *needles: str) -> str:
    r = subprocess.run([QUADMPC, *args], cwd=cwd, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


RECORD = ["--record", "r.rrd"]
TIMED = ["--serve-for", "0.5"]


@pytest.fixture(scope="module")
def rrd(tmp_path_factory) -> Path:
    """A small real recording, made by the command."""
    tmp = tmp_path_factory.mktemp("rrd")
    (tmp / "short.toml").write_text('base = "pulse"\nduration = 1.0\nsettle_time = 0.5\n')
    r = subprocess.run(
        [QUADMPC, "run", "--config", "short.toml", "--mode", "ideal", "--out", "out", *RECORD],
        cwd=tmp,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    return tmp / "r.rrd"


def test_port_in_use_is_one_line_exit_2_and_no_run(tmp_path, rrd):
    """A taken web or gRPC port: one line naming the option and port, exit 2, nothing run."""
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        _one_line_exit_2(
            ["view", str(rrd), "--serve", str(port), "--grpc-port", str(_free_port())],
            tmp_path,
            "--serve",
            f"port {port}",
            "in use",
        )
        _one_line_exit_2(
            [
                "run",
                "pulse",
                "--mode",
                "ideal",
                "--out",
                "out",
                "--serve",
                str(_free_port()),
                "--grpc-port",
                str(port),
            ],
            tmp_path,
            "--grpc-port",
            f"port {port}",
        )
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_bind_that_fails_is_one_line_exit_2(tmp_path, rrd):
    # TEST-NET-1 (RFC 5737): never an address of this machine
    _one_line_exit_2(
        ["view", str(rrd), "--serve", str(_free_port()), "--bind", "192.0.2.1"],
        tmp_path,
        "--bind",
        "192.0.2.1",
    )
    _one_line_exit_2(["view", str(rrd), "--serve", "--bind", "localhost:80"], tmp_path, "--bind")


def test_not_a_recording_is_one_line_exit_2(tmp_path):
    (tmp_path / "notes.rrd").write_text("hello")
    _one_line_exit_2(["view", "notes.rrd", "--serve"], tmp_path, "notes.rrd", "not a Rerun")
    _one_line_exit_2(["view", "missing.rrd", "--serve"], tmp_path, "missing.rrd")
    _one_line_exit_2(["view", ".", "--serve"], tmp_path, "folder")


def _server_holds_quadmpc(grpc_port: int, timeout_s: float) -> bool:
    """Whether the gRPC server at ``grpc_port`` hands a reader a message of a quadmpc
    recording within ``timeout_s`` (Rerun's own MessageProxyService/ReadMessages, raw bytes:
    each message carries the recording's store id, whose application id is ``quadmpc``)."""
    import grpc

    options = [("grpc.max_receive_message_length", -1)]
    with grpc.insecure_channel(f"127.0.0.1:{grpc_port}", options=options) as channel:
        read = channel.unary_stream("/rerun.sdk_comms.v1alpha1.MessageProxyService/ReadMessages")
        try:
            return any(b"quadmpc" in message for message in read(b"", timeout=timeout_s))
        except grpc.RpcError as exc:
            if exc.code() == grpc.StatusCode.DEADLINE_EXCEEDED:
                return False
            raise


def test_run_serve_prints_the_url_once_the_server_holds_the_recording(tmp_path):
    """A browser opened the moment the URL is printed finds the run on the server, not an empty
    server (which Rerun's viewer shows as its welcome page). quadmpc is stopped (SIGSTOP) as
    soon as it prints the URL; its server (a child process, still running) must then already
    hold the recording's start: a reader gets a message of it within 20 s."""
    (tmp_path / "short.toml").write_text(SHORT)
    web, grpc_port = _free_port(), _free_port()
    args = ["run", "--config", "short.toml", "--mode", "ideal", "--out", "out"]
    p = _start([*args, "--serve", str(web), "--grpc-port", str(grpc_port)], tmp_path)
    try:
        _read_until(p.stdout, "web viewer at")
        p.send_signal(signal.SIGSTOP)
        held = _server_holds_quadmpc(grpc_port, 20.0)
        p.send_signal(signal.SIGCONT)
    finally:
        p.send_signal(signal.SIGCONT)
        p.kill()
        p.wait()
    assert held, "the URL was printed while the server held no recording"


def test_a_file_rerun_cannot_read_is_refused_one_line_exit_2(tmp_path, rrd):
    """A file that starts like a recording but is not one (Rerun's header and 6 bytes; a
    recording cut short) is refused by Rerun's own reader, one line naming it, exit 2, with and
    without --serve; nothing is served."""
    data = rrd.read_bytes()
    (tmp_path / "ten.rrd").write_bytes(data[:10])
    (tmp_path / "cut.rrd").write_bytes(data[: len(data) // 2])
    for name in ("ten.rrd", "cut.rrd"):
        for serve in (["--serve", str(_free_port()), "--grpc-port", str(_free_port())], []):
            args = ["view", name, *serve, *(["--serve-for", "0.5"] if serve else [])]
            _one_line_exit_2(args, tmp_path, name, "not a readable Rerun recording")


STUDY = """
name = "tiny"
description = "two short pulses"
base = "pulse"
seed = 1
[set]
"run.mode" = "ideal"
duration = 1.0
[grid]
"mpc.N" = [20, 40]
[output]
metrics = ["rms_error_settled_m"]
worst = { by = "rms_error_settled_m", count = 1 }
"""


@pytest.mark.parametrize("command", ["run", "view", "study"])
def test_the_url_is_printed_once_on_standard_output_only(tmp_path, rrd, command):
    """``run --serve``, ``view --serve`` and ``study --record --serve`` alike: one line with the
    URL on standard output (the README's promise), none on standard error."""
    (tmp_path / "tiny.toml").write_text(STUDY)
    args = {
        "run": ["run", "pulse", "--mode", "ideal", "--out", "out"],
        "view": ["view", str(rrd)],
        "study": ["study", "tiny.toml", "--out", "out", "--record", "--engine", "serial"],
    }[command]
    web, grpc = _free_port(), _free_port()
    r = subprocess.run(
        [QUADMPC, *args, "--serve", str(web), "--grpc-port", str(grpc), *TIMED],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert r.returncode == 0, r.stderr
    url = f"http://127.0.0.1:{web}/?url="
    assert [ln for ln in r.stdout.splitlines() if url in ln] == [
        f"quadmpc: web viewer at {url}rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy"
    ], r.stdout
    assert url not in r.stderr and "serving" in r.stderr, r.stderr


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--serve", "70000"], "--serve must be in [1, 65535]"),
        (["--serve", "--serve-for", "0"], "--serve-for must be in (0,"),
        (["--serve", "--serve-for", "nan"], "--serve-for"),
        (["--serve", "9090", "--grpc-port", "9090"], "must differ"),
        (["--bind", "0.0.0.0"], "--bind applies only with --serve"),
        (["--serve-for", "5"], "--serve-for applies only with --serve"),
    ],
)
def test_bad_serve_options_are_one_line_exit_2(tmp_path, rrd, args, needle):
    _one_line_exit_2(["view", str(rrd), *args], tmp_path, needle)


def test_serve_for_and_public_bind_warning(tmp_path, rrd):
    """``--bind 0.0.0.0`` warns in one line (no authentication); ``--serve-for`` ends with 0."""
    t0 = time.monotonic()
    ports = ["--serve", str(_free_port()), "--grpc-port", str(_free_port())]
    r = subprocess.run(
        [QUADMPC, "view", str(rrd), *ports, "--bind", "0.0.0.0", *TIMED],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    assert time.monotonic() - t0 < 20
    warn = [ln for ln in r.stderr.splitlines() if "warning" in ln]
    assert len(warn) == 1 and "no authentication" in warn[0], r.stderr


def test_killed_outright_leaves_no_server(tmp_path, rrd):
    """SIGKILL of quadmpc (no handler runs): the server still ends (parent-death signal)."""
    p = _start(
        ["view", str(rrd), "--serve", str(_free_port()), "--grpc-port", str(_free_port())], tmp_path
    )
    try:
        _read_until(p.stdout, "web viewer at")
        children = _children(p.pid)
        assert children
        p.kill()
        p.wait(10)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(_alive(c) for c in children):
            time.sleep(0.1)
        assert not [c for c in children if _alive(c)]
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_view_without_display_or_serve_is_one_line_exit_2(tmp_path, rrd):
    """The native viewer needs a display: without one, one line pointing to --serve."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    r = subprocess.run(
        [QUADMPC, "view", str(rrd)], capture_output=True, text=True, timeout=60, env=env
    )
    assert r.returncode == 2
    (line,) = r.stderr.strip().splitlines()
    assert "no display" in line and "--serve" in line
