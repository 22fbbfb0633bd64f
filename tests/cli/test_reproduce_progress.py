"""``quadmpc reproduce`` shows progress on a terminal (runs done / total, failures, ETA, as
``study`` does) and only its table otherwise (no line per run)."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace

import pytest

from quadmpc.sim.cli import main
from quadmpc.sim.run import naming
from quadmpc.sim.run import reproduce as rep

# make test, not make test-fast: the command, recordings and viewers
pytestmark = pytest.mark.slow


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture
def two_short_runs(monkeypatch):
    plan = rep.reproduce_plan()
    short = [(replace(sc, duration=1.0, settle_time=0.0), st) for sc, st in plan[:2]]
    monkeypatch.setattr(rep, "reproduce_plan", lambda: short)
    monkeypatch.setattr(rep, "comparison_plan", lambda controllers=(): [])
    monkeypatch.setattr(rep, "sky_plan", lambda: [])  # the shared sky: tests/sky
    return [naming.run_name(sc, st) for sc, st in short]


def test_reproduce_on_a_terminal_shows_progress(tmp_path, monkeypatch, capsys, two_short_runs):
    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    assert main(["reproduce", "--out", str(tmp_path / "rep"), "--jobs", "1"]) == 0
    err = term.getvalue()
    assert "\r2/2 runs, 0 failed" in err and "ETA" in err, err
    assert "[1/2]" not in err  # the progress line replaces the line per run
    out = capsys.readouterr().out
    assert all(name in out for name in two_short_runs)


def test_reproduce_not_on_a_terminal_prints_only_its_table(tmp_path, capfd, two_short_runs):
    assert main(["reproduce", "--out", str(tmp_path / "rep"), "--jobs", "1"]) == 0
    cap = capfd.readouterr()  # the workers' output too (fd level)
    assert "runs, 0 failed" not in cap.err and "[1/2]" not in cap.err, cap.err
    assert all(name in cap.out for name in two_short_runs)
    assert cap.out.splitlines()[0].startswith("run ")  # the table's head first


# The figure pool of ``reproduce`` (quadmpc.sim.run.reproduce.draw_figures) under the command's own
# SIGTERM handler: two short runs, then figures that each take 60 s (stubbed: the pool's workers
# are what is tested)
_FIGURE_POOL = """
import dataclasses, os, sys, time
from pathlib import Path
import quadmpc.sim.cli as cli
import quadmpc.sim.run.reproduce as rep

marks = Path(sys.argv[1])

def slow_figure(job):
    (marks / f"drawing-{os.getpid()}").touch()
    time.sleep(60)
    return job[0], None

plan = rep.reproduce_plan()[:2]
short = [(dataclasses.replace(sc, duration=0.5, settle_time=0.0), st) for sc, st in plan]
rep.reproduce_plan = lambda: short
rep.comparison_plan = lambda controllers=(): []
rep._draw_figure = slow_figure
sys.exit(cli.main(["reproduce", "--out", sys.argv[2], "--jobs", "2"]))
"""


@pytest.mark.skipif(not hasattr(signal, "SIGTERM") or os.name != "posix", reason="POSIX signals")
def test_sigterm_while_drawing_figures_ends_the_figure_workers_quietly(tmp_path):
    """SIGTERM to ``quadmpc reproduce`` while its forked figure workers draw: the pool ends them
    with SIGTERM, and they must end as processes do by default (quietly), not through the
    command's handler inherited by the fork (a ``Terminated`` traceback per worker, as the
    first ``make run`` printed when the pool ended its idle workers). The command itself exits
    143 with its one line."""
    marks = tmp_path / "marks"
    marks.mkdir()
    script = tmp_path / "figure_pool.py"
    script.write_text(_FIGURE_POOL)
    proc = subprocess.Popen(
        [sys.executable, str(script), str(marks), str(tmp_path / "rep")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "QUADMPC_JIT": "0"},
    )
    try:
        deadline = time.monotonic() + 240  # two 0.5 s runs and a fork, on a loaded machine
        while len(list(marks.iterdir())) < 2:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the figure workers never started"
            time.sleep(0.05)
        workers = [int(p.name.split("-")[1]) for p in marks.iterdir()]
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert "Traceback" not in err and "Terminated" not in err, err
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert err.strip().splitlines() == [
        "quadmpc: terminated (SIGTERM); runs not finished were not written"
    ], err
    for pid in workers:  # the workers are gone (reaped by the pool)
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
