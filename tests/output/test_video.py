"""``quadmpc run --video``: the file decoded (frame count, size, rate, frames that change, the
paths drawn into the scene) and its faults (bad options, no OpenGL, a full disk).

The videos are decoded with PyAV, independently of how they were made: a run of T seconds
filmed at F frames per second and speed S has floor(T F / S) frames (frame i at i S / F,
i = 0 .. while i S / F < T; the run's last physics sample is T - dt). Every command runs as a
user runs it: ``.venv/bin/quadmpc`` in a fresh process (MUJOCO_GL is chosen at its start).
"""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
import time
from pathlib import Path

import av  # the video extra, in the test extra too
import numpy as np
import pytest

from quadmpc.sim.cli import main
from quadmpc.sim.output.recorder import REFERENCE_COLOR, TRAJECTORY_COLOR

# make test, not make test-fast: the command, recordings and viewers
pytestmark = pytest.mark.slow

QUADMPC = str(Path(sys.executable).with_name("quadmpc"))
DURATION = 3.0
SHORT = f'base = "spiral"\nduration = {DURATION}\nsettle_time = 1.0\n'
RUN = ["run", "--config", "short.toml", "--mode", "ideal", "--preview", "--out", "out"]


def _quadmpc(args: list[str], cwd: Path, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [QUADMPC, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, **env},
    )


def _decode(path: Path) -> tuple[list[np.ndarray], object]:
    with av.open(str(path)) as c:
        stream = c.streams.video[0]
        rate = stream.average_rate
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(stream)]
    return frames, rate


def _near(img: np.ndarray, rgb: tuple[float, ...], tol: int = 45) -> int:
    """Pixels within ``tol`` (per channel, 0-255) of ``rgb`` (0-1)."""
    target = np.array([round(255 * c) for c in rgb])
    return int((np.abs(img.astype(int) - target).max(axis=2) <= tol).sum())


FAST = ["--video-fps", "10", "--video-speed", "2", "--video-size", "64x48"]


@pytest.fixture(scope="module")
def filmed(tmp_path_factory):
    """The short spiral filmed at 10 fps, 320x240, real time; and at speed 2."""
    tmp = tmp_path_factory.mktemp("video")
    (tmp / "short.toml").write_text(SHORT)
    one = _quadmpc([*RUN, "--video", "v.mp4", "--video-size", "320x240", "--video-fps", "10"], tmp)
    fast = _quadmpc([*RUN, "--out", "out2", "--video", "fast.mp4", *FAST], tmp)
    return tmp, one, fast


def test_video_is_written_after_the_run_folder(filmed):
    tmp, one, _ = filmed
    assert one.returncode == 0, one.stderr
    assert (tmp / "out" / "short-ideal-preview" / "metrics.json").is_file()
    assert "video -> v.mp4" in one.stderr
    assert not list(tmp.glob(".v.mp4.*"))  # no temporary file left


def test_video_frame_count_size_and_rate(filmed):
    """3 s at 10 fps: 30 frames of 320x240 at 10 frames per second."""
    tmp, _, _ = filmed
    frames, rate = _decode(tmp / "v.mp4")
    assert len(frames) == int(DURATION * 10)
    assert {f.shape for f in frames} == {(240, 320, 3)}
    assert rate == 10


def test_video_speed_changes_the_frame_count(filmed):
    """Speed 2: half the frames (3 s of flight in 1.5 s of video at 10 fps)."""
    tmp, _, fast = filmed
    assert fast.returncode == 0, fast.stderr
    frames, _ = _decode(tmp / "fast.mp4")
    assert len(frames) == int(DURATION * 10 / 2)
    assert frames[0].shape == (48, 64, 3)


def test_video_frames_change_and_show_the_paths(filmed):
    """Consecutive frames differ (the vehicle flies, the camera follows, the path grows); the
    reference's pale blue is there from the first frame, the flown path's orange only once the
    vehicle has flown (frame 0 has a one-point path: no segment)."""
    tmp, _, _ = filmed
    frames, _ = _decode(tmp / "v.mp4")
    diffs = [np.abs(a.astype(int) - b.astype(int)).mean() for a, b in itertools.pairwise(frames)]
    assert min(diffs) > 0.05, diffs
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 2.0
    assert _near(frames[0], REFERENCE_COLOR) > 20  # a thin line (1.5 px) from 0 to 3 s
    assert _near(frames[0], TRAJECTORY_COLOR) < 5
    assert _near(frames[-1], TRAJECTORY_COLOR) > 50


def test_no_gl_backend_is_one_line_exit_2_before_the_run(tmp_path):
    """EGL without any vendor driver (what a machine without Mesa's EGL has): one line naming
    the Debian packages and MUJOCO_GL, exit 2, and no run folder."""
    (tmp_path / "short.toml").write_text(SHORT)
    r = _quadmpc(
        [*RUN, "--video", "v.mp4"],
        tmp_path,
        MUJOCO_GL="egl",
        __EGL_VENDOR_LIBRARY_DIRS=str(tmp_path / "none"),
    )
    assert r.returncode == 2, r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert "libegl1" in line and "MUJOCO_GL" in line and "libosmesa6" in line
    assert not (tmp_path / "out").exists()


def test_bad_mujoco_gl_is_one_line_exit_2(tmp_path):
    """MuJoCo's own import raises on an unknown MUJOCO_GL: the command says so in one line."""
    r = _quadmpc(["list"], tmp_path, MUJOCO_GL="vulkan")
    assert r.returncode == 2
    (line,) = r.stderr.strip().splitlines()
    assert "MUJOCO_GL='vulkan'" in line and "egl" in line


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--video", "v.mp4", "--video-size", "641x480"], "--video-size must be even"),
        (["--video", "v.mp4", "--video-size", "16x16"], "--video-size must be even"),
        (["--video", "v.mp4", "--video-size", "big"], "--video-size must look like"),
        (["--video", "v.mp4", "--video-fps", "0"], "--video-fps must be in [1, 120]"),
        (["--video", "v.mp4", "--video-fps", "inf"], "--video-fps must be in"),
        (["--video", "v.mp4", "--video-speed", "0"], "--video-speed must be in [0.05, 100]"),
        (["--video", "v.avi"], "--video: the file must end in .mp4"),
        (["--video-fps", "30"], "--video-fps applies only with --video"),
    ],
)
def test_bad_video_options_exit_2_before_the_run(tmp_path, capsys, args, needle):
    (tmp_path / "short.toml").write_text(SHORT)
    cfg = ["--config", str(tmp_path / "short.toml"), "--out", str(tmp_path / "out")]
    assert main(["run", *cfg, *args]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert needle in line
    assert not (tmp_path / "out").exists()


@pytest.fixture
def full_disk(tmp_path):
    """A 16 KiB tmpfs: room for the probe, not for the video (about 40 KB at 320x240)."""
    mnt = tmp_path / "full"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16k", "tmpfs", str(mnt)])
    if r.returncode != 0:
        if os.environ.get("CI"):
            pytest.fail("cannot mount a tmpfs on CI (root is expected there)")
        pytest.skip("cannot mount a tmpfs here (not root)")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)])


def test_full_disk_while_encoding_keeps_the_run_and_names_the_video(tmp_path, full_disk):
    """ENOSPC while encoding: exit 1, one error line naming the video, the run folder written,
    no partial video, and an earlier file at the target left as it was."""
    (tmp_path / "short.toml").write_text(SHORT)
    target = full_disk / "v.mp4"
    target.write_bytes(b"old")
    r = _quadmpc([*RUN, "--video", str(target), "--video-size", "320x240"], tmp_path)
    assert r.returncode == 1, r.stderr
    errors = [ln for ln in r.stderr.splitlines() if "error" in ln]
    assert len(errors) == 1 and str(target) in errors[0], r.stderr
    assert "No space left on device" in errors[0]
    assert (tmp_path / "out" / "short-ideal-preview" / "metrics.json").is_file()
    assert target.read_bytes() == b"old"
    assert sorted(p.name for p in full_disk.iterdir()) == ["v.mp4"]
    assert "Traceback" not in r.stderr


TINY_STUDY = (
    'name = "tiny"\nbase = "pulse"\nruns = 2\n[set]\nduration = 1.0\n"run.mode" = "ideal"\n'
)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_study_record_video_and_serve_the_worst_runs(tmp_path):
    """``study --record --video --serve``: a decodable video.mp4 beside each worst run's
    recording (1 s at 5 fps: 5 frames), then those recordings served (one URL line)."""
    (tmp_path / "tiny.toml").write_text(TINY_STUDY)
    ports = ["--serve", str(_free_port()), "--grpc-port", str(_free_port()), "--serve-for", "0.3"]
    small = ["--video-size", "64x48", "--video-fps", "5"]
    study = ["study", "tiny.toml", "--out", "st", "--engine", "serial", "--record", "--video"]
    r = _quadmpc([*study, *small, *ports], tmp_path)
    assert r.returncode == 0, r.stderr
    worst = sorted((tmp_path / "st" / "tiny" / "worst").iterdir())
    assert len(worst) == 2
    for folder in worst:
        frames, _ = _decode(folder / "video.mp4")
        assert len(frames) == 5 and frames[0].shape == (48, 64, 3)
        assert (folder / "recording.rrd").is_file()
    assert r.stdout.count("web viewer at http://127.0.0.1:") == 1
    assert "serving 2 worst runs" in r.stderr


def test_study_serve_or_video_without_record_is_exit_2(tmp_path, capsys):
    (tmp_path / "tiny.toml").write_text(TINY_STUDY)
    for opt in ("--serve", "--video"):
        out = tmp_path / "out"
        assert main(["study", str(tmp_path / "tiny.toml"), "--out", str(out), opt]) == 2
        (line,) = capsys.readouterr().err.strip().splitlines()
        assert f"{opt} needs --record" in line
        assert not out.exists()


REPRODUCE_ONE = """
import dataclasses, sys
import quadmpc.sim.cli as cli
import quadmpc.sim.run.reproduce as rep
plan = rep.reproduce_plan()
short = [(dataclasses.replace(sc, duration=1.0, settle_time=0.0), st) for sc, st in plan[:1]]
rep.reproduce_plan = lambda: short
rep.comparison_plan = lambda controllers=(): []
sys.exit(cli.main(sys.argv[1:]))
"""


VID = ["--video", "--video-size", "64x48", "--video-fps", "10"]


def test_reproduce_video_gives_one_per_paper_run(tmp_path):
    """``reproduce --video`` (its plan cut to one paper run of 1 s): video.mp4 in the run's
    folder, 1 s at 10 fps = 10 frames."""
    r = subprocess.run(
        [sys.executable, "-c", REPRODUCE_ONE, "reproduce", "--out", "rep", "--jobs", "1", *VID],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )
    assert r.returncode == 0, r.stderr
    (video,) = (tmp_path / "rep").glob("*/video.mp4")
    frames, _ = _decode(video)
    assert len(frames) == 10


def test_sigterm_while_encoding_keeps_the_run_and_no_partial_video(tmp_path):
    """SIGTERM during the video (the 60 s spiral, 1800 frames): exit 143, the run folder
    written, no video and no temporary file, and a line naming the video."""
    import signal

    p = subprocess.Popen(
        [QUADMPC, "run", "spiral", "--mode", "ideal", "--out", "out", "--video", "v.mp4"],
        cwd=tmp_path,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert "spiral-ideal" in p.stderr.readline()  # the run's line: its folder is written
        deadline = time.monotonic() + 30
        while not list(tmp_path.glob(".v.mp4.*.tmp")) and time.monotonic() < deadline:
            time.sleep(0.05)
        p.send_signal(signal.SIGTERM)
        code = p.wait(30)
        err = p.stderr.read()
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert code == 143, err
    assert "no video written (v.mp4" in err and "Traceback" not in err
    assert (tmp_path / "out" / "spiral-ideal" / "metrics.json").is_file()
    assert sorted(x.name for x in tmp_path.iterdir()) == ["out"]


@pytest.mark.parametrize("module", ["av", "OpenGL"])
def test_missing_video_extra_is_one_line_exit_2(tmp_path, capsys, monkeypatch, module):
    """Without quadmpc[video] (PyAV, PyOpenGL): one line naming the extra, before the run."""
    monkeypatch.setitem(sys.modules, module, None)  # `import module` raises ImportError
    (tmp_path / "short.toml").write_text(SHORT)
    out = tmp_path / "out"
    cfg = ["--config", str(tmp_path / "short.toml"), "--out", str(out), "--video", "v.mp4"]
    assert main(["run", *cfg]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "pip install 'quadmpc[video]'" in line and module in line
    assert not out.exists()
