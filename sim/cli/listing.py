"""``quadmpc list``: the paper's scenarios and sweeps."""

from __future__ import annotations

from typing import Any

from quadmpc.sim.run import scenarios
from quadmpc.sim.run.reproduce import PAPER


def add_parser(sub: Any) -> None:
    """The ``list`` command's parser."""
    sub.add_parser("list", help="list the paper's scenarios and sweeps")


def cmd_list() -> int:
    for name in PAPER:
        sc = scenarios.get(name)
        print(f"{name:<16}{sc.duration:>5.0f} s  {sc.description}")
    print(f"{'sweep-N':<16}{'':>7}  the pulse for N = 20, 40, 70, 80 (M = 10), Fig. 6a")
    print(f"{'sweep-M':<16}{'':>7}  the pulse for M = 3, 5, 10 (N = 70), Fig. 6b")
    return 0
