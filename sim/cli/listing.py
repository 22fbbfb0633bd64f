"""``quadmpc list``: the paper's scenarios and sweeps, and the shared sky's scenarios."""

from __future__ import annotations

from typing import Any

from quadmpc.sim.run import scenarios
from quadmpc.sim.run.reproduce import PAPER
from quadmpc.sim.sky import builtin as sky_builtin
from quadmpc.sim.sky.builtin import SKY_SCENARIOS


def add_parser(sub: Any) -> None:
    """The ``list`` command's parser."""
    sub.add_parser("list", help="list the paper's scenarios and sweeps")


def cmd_list() -> int:
    for name in PAPER:
        sc = scenarios.get(name)
        print(f"{name:<16}{sc.duration:>5.0f} s  {sc.description}")
    print(f"{'sweep-N':<16}{'':>7}  the pulse for N = 20, 40, 70, 80 (M = 10), Fig. 6a")
    print(f"{'sweep-M':<16}{'':>7}  the pulse for M = 3, 5, 10 (N = 70), Fig. 6b")
    for name in SKY_SCENARIOS:  # the shared sky (issue 28): obstacles, gates, several vehicles
        t = sky_builtin.table(name)
        print(f"{name:<16}{t['duration']:>5.0f} s  {t['description']}")
    return 0
