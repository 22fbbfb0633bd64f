"""Serving until a signal (``quadmpc run|view|study --serve``): Ctrl-C and SIGTERM end it even
when they land where Python drops an exception raised by a signal handler (a finalizer).

A fresh process serves a stand-in server (a ``sleep`` child, the real :class:`WebViewer`'s wait
loop) whose liveness check runs a finalizer that sends the signal to its own process, so the
signal always lands inside ``__del__``. Raised there, KeyboardInterrupt would be printed
("Exception ignored in ...") and lost, and the server served on (a CI run's serve test waited
30 s for a run that never stopped)."""

import signal
import subprocess
import sys

import pytest

CHILD = """
import os, subprocess, sys, time
from types import SimpleNamespace
from quadmpc.sim.cli._common import keep_serving
from quadmpc.sim.output.serve import WebViewer

SIG = int(sys.argv[1])
sent = []

class Bomb:
    def __del__(self):
        if not sent:
            sent.append(1)
            os.kill(os.getpid(), SIG)
            time.sleep(0.2)  # the handler runs here, inside __del__

class Stand(WebViewer):
    def alive(self):
        Bomb()  # collected at once: its finalizer runs in this frame's call
        return super().alive()

v = Stand.__new__(Stand)
v.process = subprocess.Popen(["sleep", "60"])
v._log = None
code = keep_serving(v, SimpleNamespace(serve_for_s=None), 0, "a stand-in", lambda: None)
print("code", code, "server alive", v.process is not None, flush=True)
sys.exit(code)
"""


@pytest.mark.parametrize(("sig", "code", "says"), [
    (signal.SIGINT, 130, "stopped serving (interrupted)"),
    (signal.SIGTERM, 143, "stopped serving (SIGTERM)"),
], ids=["sigint", "sigterm"])  # fmt: skip
def test_a_signal_that_lands_in_a_finalizer_still_stops_serving(sig, code, says):
    p = subprocess.run(
        [sys.executable, "-c", CHILD, str(int(sig))],
        capture_output=True,
        text=True,
        timeout=30,  # served on, the old loop never returned
    )
    assert p.returncode == code, p.stderr
    assert says in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert "code" in p.stdout and "server alive False" in p.stdout
