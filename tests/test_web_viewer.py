"""``quadmpc run --serve`` and ``quadmpc view FILE.rrd --serve`` in a real browser; their faults.

The browser is Debian's ``chromium`` (``make test`` installs it when missing), driven by
playwright through its executable path (no browser download), with Chromium's software
rasteriser (SwiftShader) for the viewer's WebGL. Two page loads in all: one against a live
run's server, one against ``view --serve`` of the recording that run saved. Each screenshot
must show the 3D view with the flown path: the left half of the page (the default blueprint's
3D view) holds many pixels of the path's colour (:data:`TRAJECTORY_COLOR`, orange) and is not
blank. Every command runs as a user runs it: ``.venv/bin/quadmpc`` in a fresh process.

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

QUADMPC = str(Path(sys.executable).with_name("quadmpc"))
SHORT = 'base = "spiral"\nduration = 6.0\nsettle_time = 1.0\n'
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
]
RENDER_TIMEOUT_S = 90.0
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


def _shoot(browser, urls: list[str], pngs: list[Path]) -> list[int]:
    """Open every URL at once (the pages load side by side), wait until each has drawn the
    recording (the path's colour in its 3D view), keep the screenshots; path pixels of each.

    A screenshot waits for the page's next frame, which the software-rendered WebGL of a
    headless Chromium can hold back for tens of seconds on a loaded machine (seen once in a
    full xdist run: Playwright's 30 s per screenshot ran out); such a screenshot is taken again
    at the next round, within the same overall RENDER_TIMEOUT_S."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    pages = [browser.new_page(viewport=VIEWPORT) for _ in urls]
    try:
        for page, url in zip(pages, urls, strict=True):
            page.goto(url, wait_until="commit")
        counts = [0] * len(urls)
        settled = [False] * len(urls)
        deadline = time.monotonic() + RENDER_TIMEOUT_S
        while not all(settled) and time.monotonic() < deadline:
            time.sleep(1.0)
            for j, (page, png) in enumerate(zip(pages, pngs, strict=True)):
                if settled[j]:
                    continue
                left_ms = (deadline - time.monotonic()) * 1000.0
                try:
                    page.screenshot(path=str(png), timeout=max(1000.0, left_ms))
                except PlaywrightTimeout:
                    continue  # no frame yet: the next round (or the deadline) decides
                n = _path_pixels(png)[0]
                # drawn: many path pixels, and no more than a second earlier (the whole path)
                settled[j] = n > 400 and n <= counts[j] * 1.02
                counts[j] = n
        return counts
    finally:
        for page in pages:
            page.close()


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
    code = p.wait(30)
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
        pixels = _shoot(browser, [_url(run_out), view_url], [tmp / "live.png", tmp / "view.png"])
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
        "pixels": pixels,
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
    """Headless Chromium draws the served run's 3D view with the orange flown path."""
    assert served["pixels"][0] > 400, served["tmp"] / "live.png"


def test_view_serve_in_browser_shows_flown_path(served):
    """``view FILE.rrd --serve``: the saved recording, drawn the same way."""
    assert served["pixels"][1] > 400, served["tmp"] / "view.png"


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


TIMED = ["--serve-for", "0.5"]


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
