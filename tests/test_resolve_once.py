"""One resolve step: a run's configuration becomes one immutable plan, so that one ``quadmpc
run`` builds each of its parts once: the MPC's configuration, the validation, the controller,
the vehicle's MJCF and its nominal parameters.

The calls are counted by code object (``sys.setprofile``), so that a call is counted whatever
name the caller imported the function under."""

from __future__ import annotations

import sys
from collections import Counter

import pytest

from quadmpc.mpc.config import MPCConfig
from quadmpc.sim import cli
from quadmpc.sim.control import loader
from quadmpc.sim.run import model


def _targets() -> dict[object, str]:
    from quadmpc.sim.run import cascade as validate

    return {
        MPCConfig.__post_init__.__code__: "MPCConfig built",
        validate.validate.__code__: "validate called",
        loader.make.__code__: "controller factory called",
        model._spec.__code__: "vehicle MJCF read",
        model.nominal_params.__code__: "nominal_params called",
    }


def _count(argv: list[str]) -> Counter:
    targets = _targets()
    counts: Counter = Counter()

    def profile(frame, event, arg):
        if event == "call":
            name = targets.get(frame.f_code)
            if name is not None:
                counts[name] += 1

    model._compiled.cache_clear()  # the MJCF read as a fresh process reads it
    model._nominal.cache_clear()
    sys.setprofile(profile)
    try:
        code = cli.main(argv)
    finally:
        sys.setprofile(None)
    assert code == 0
    return counts


@pytest.mark.parametrize("extra", [[], ["--vehicle", "cf2"]], ids=["quadrotor", "cf2"])
def test_one_run_builds_each_part_once(extra, tmp_path):
    argv = ["run", "pulse", "--mode", "ideal", "--tilt-margin", "2", *extra]
    counts = _count([*argv, "--out", str(tmp_path)])
    assert dict(counts) == {
        "MPCConfig built": 1,
        "validate called": 1,
        "controller factory called": 1,
        "vehicle MJCF read": 1,
        "nominal_params called": 1,
    }
