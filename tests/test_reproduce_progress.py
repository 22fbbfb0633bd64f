"""``quadmpc reproduce`` shows progress on a terminal (runs done / total, failures, ETA, as
``study`` does) and only its table otherwise (no line per run)."""

from __future__ import annotations

import io
import sys
from dataclasses import replace

import pytest

import quadmpc.sim.cli as cli
from quadmpc.sim.cli import main


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture
def two_short_runs(monkeypatch):
    plan = cli.reproduce_plan()
    short = [(replace(sc, duration=1.0, settle_time=0.0), st) for sc, st in plan[:2]]
    monkeypatch.setattr(cli, "reproduce_plan", lambda: short)
    monkeypatch.setattr(cli, "comparison_plan", lambda controllers=(): [])
    return [cli._run_name(sc, st) for sc, st in short]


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
