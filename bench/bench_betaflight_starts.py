"""Betaflight's SITL started again and again, as a run starts it: how many starts fail, and why.

Each start is :meth:`quadmpc.sim.inner.betaflight.BetaflightInner.start` on the default
quadrotor (a port slot, the SITL spawned from the cached eeprom, the MSP handshake, arming),
then ``close``; a start that raises counts as failed, with the first line of its message and
the SITL log's lines (a start that bound its TCP port but never logged ``New connection`` is
the race ``build.PATCHES`` item 6 closes). ``--load K`` runs K busy processes meanwhile (the
suite's other worker, a CI machine's neighbours): the race needed load to show.

    .venv/bin/python bench/bench_betaflight_starts.py --starts 250 --load 2 \\
        --out bench/results/betaflight_starts.json

Before the start-up gate (commit 2edf1bc's SITL), the same loop (spawn and MSP handshake) failed
4 starts in 250 with ``--load 2``: 3 never accepted on their TCP port, 1 failed to bind it.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any


def _busy() -> None:  # pragma: no cover - a load process
    while True:
        pass


def _one_start() -> dict[str, Any]:
    from quadmpc.errors import QuadmpcError
    from quadmpc.sim.inner.betaflight import BetaflightInner
    from quadmpc.sim.run import scenarios
    from quadmpc.sim.run.model import nominal_params
    from quadmpc.sim.run.parts import inner_info
    from quadmpc.sim.run.settings import RunSettings

    settings = RunSettings(mode="full", inner="betaflight")
    with tempfile.TemporaryDirectory() as d:
        inner = BetaflightInner(timeout=10.0)
        t0 = time.perf_counter()
        try:
            inner.start(inner_info(nominal_params(), scenarios.pulse().mpc, settings, Path(d), 0))
            return {"ok": True, "wall_s": time.perf_counter() - t0}
        except QuadmpcError as exc:
            log = Path(d) / "sitl.log"
            lines = log.read_text(errors="replace").splitlines() if log.exists() else []
            return {"ok": False, "error": str(exc).splitlines()[0], "log": lines[:4]}
        finally:
            inner.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=250)
    ap.add_argument("--load", type=int, default=2, help="busy processes meanwhile")
    ap.add_argument("--out", type=Path, default=Path("bench/results/betaflight_starts.json"))
    args = ap.parse_args(argv)
    from quadmpc.sim.inner.betaflight.build import sitl_binary

    sitl_binary()
    _one_start()  # warm: the eeprom cache
    ctx = mp.get_context("spawn")
    load = [ctx.Process(target=_busy, daemon=True) for _ in range(args.load)]
    for p in load:
        p.start()
    try:
        t0 = time.perf_counter()
        got = [_one_start() for _ in range(args.starts)]
        wall = time.perf_counter() - t0
    finally:
        for p in load:
            p.kill()
    failed = [g for g in got if not g["ok"]]
    walls = sorted(g["wall_s"] for g in got if g["ok"])
    out = {
        "what": "Betaflight SITL starts (spawn, MSP handshake, arming) in a row, under load",
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "cores": os.cpu_count(),
        "load_processes": args.load,
        "starts": args.starts,
        "failed": len(failed),
        "failures": failed,
        "start_wall_s_median": walls[len(walls) // 2] if walls else None,
        "start_wall_s_max": walls[-1] if walls else None,
        "total_wall_s": wall,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(
        f"{len(failed)} of {args.starts} starts failed (load {args.load}); a start takes "
        f"{out['start_wall_s_median']:.2f} s (median), {out['start_wall_s_max']:.2f} s at most"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
