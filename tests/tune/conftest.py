"""What the tuning tests share: a short figure-eight tune file next to the shipped example's
scenario (examples/figure_eight.toml, flown for 5 s)."""

from pathlib import Path
from typing import Any

import pytest
import tomli_w

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _tune_table(**over: Any) -> dict[str, Any]:
    """A small tuning of the shipped figure eight: 5 s runs, two training seeds."""
    d: dict[str, Any] = {
        "name": "fig8",
        "scenario": str(EXAMPLES / "figure_eight.toml"),
        "seed": 3,
        "seed_path": "sensors.seed",
        "seeds": [1, 2],
        "heldout_seeds": [7],
        "trials": 6,
        "set": {"duration": 5.0, "settle_time": 2.0},
        "space": {"mpc.N": {"int": [15, 80]}, "mpc.M": {"int": [5, 15]}},
        "objective": {
            "metric": "rms_error_settled_m",
            "constraints": ["qp_p99_us < period", "violations_act.count == 0"],
        },
    }
    d.update(over)
    return d


@pytest.fixture(scope="session")
def tune_table():
    """``tune_table(**over) -> dict``: the small tuning's table, keys replaced by ``over``."""
    return _tune_table


@pytest.fixture
def write_tune(tmp_path: Path):
    """``write_tune(**over) -> Path``: a tune file in tmp_path."""

    def write(name: str = "fig8.toml", **over: Any) -> Path:
        p = tmp_path / name
        p.write_text(tomli_w.dumps(_tune_table(**over)), encoding="utf-8")
        return p

    return write
