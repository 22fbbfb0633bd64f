"""A study on a Ray cluster started as the README shows it: ``ray start --head``, a second node
with ``ray start --address``, then ``quadmpc study ... --engine ray --address`` (issue 19)."""

import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from _procfs import processes_naming

from quadmpc.sim.cli import main
from quadmpc.sim.studies.store import TIMING_COLUMNS

# make test, not make test-fast: studies, controllers and vehicles end to end
pytestmark = pytest.mark.slow

STUDY = """
name = "cluster"
base = "pulse"
seed = 3
runs = 6
[set]
duration = 0.05
settle_time = 0.0
"run.mode" = "ideal"
[grid]
"mpc.N" = [20, 40]
[random]
"mpc.phi_max_deg" = { uniform = [6, 10] }
"mpc.M" = { choice = [5, 10] }
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _no_timing(t):
    return t.drop_columns([c for c in TIMING_COLUMNS if c in t.column_names])


@pytest.mark.ray
@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs Linux /proc")
def test_a_study_on_a_two_node_cluster_on_loopback_gives_the_serial_table(tmp_path):
    pytest.importorskip("ray")
    ray_cli = Path(sys.executable).with_name("ray")
    quadmpc = Path(sys.executable).with_name("quadmpc")
    p = tmp_path / "cluster.toml"
    p.write_text(STUDY)
    assert main(["study", str(p), "--out", str(tmp_path / "s"), "--engine", "serial"]) == 0
    serial = pq.read_table(tmp_path / "s" / "cluster" / "runs.parquet")
    ray_tmp = tempfile.mkdtemp(prefix="qrc")  # short: unix socket paths are limited
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    port, client_port = _free_port(), _free_port()
    address = f"127.0.0.1:{port}"
    marks = (ray_tmp, f"--port={client_port} ")
    common = ["--num-cpus", "1", "--node-ip-address", "127.0.0.1", "--disable-usage-stats"]
    run = dict(capture_output=True, text=True, timeout=120, env=env)
    try:
        # the head's Ray Client server (a daemon whose command line does not name the temp
        # folder) on a port of its own, so that it is found and ended below (it was left running)
        head = [str(ray_cli), "start", "--head", "--port", str(port), "--temp-dir", ray_tmp]
        head += ["--ray-client-server-port", str(client_port)]
        r = subprocess.run([*head, "--include-dashboard", "false", *common], **run)
        assert r.returncode == 0, r.stderr
        r = subprocess.run([str(ray_cli), "start", "--address", address, *common], **run)
        assert r.returncode == 0, r.stderr
        out = tmp_path / "r"
        cmd = [str(quadmpc), "study", str(p), "--out", str(out), "--engine", "ray"]
        r = subprocess.run([*cmd, "--address", address], **run)  # no --jobs: the cluster's CPUs
        assert r.returncode == 0, r.stderr
        assert "12 runs (12 run now)" in r.stdout and "on ray (2 workers)" in r.stdout, r.stdout
        got = pq.read_table(out / "cluster" / "runs.parquet")
        assert _no_timing(got).equals(_no_timing(serial))
    finally:
        # `ray stop` would end every Ray process of the machine, other users' too: end only
        # this cluster's (they name its temp folder), by process id
        for pid in processes_naming(*marks, descendants=True):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and processes_naming(*marks, descendants=True):
            time.sleep(0.2)
        import shutil

        shutil.rmtree(ray_tmp, ignore_errors=True)
    assert not processes_naming(*marks, descendants=True), (
        "a process of the test's cluster is still running"
    )
