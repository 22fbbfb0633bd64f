"""One resolve step: a run's configuration (a scenario source plus overrides) becomes one
immutable plan (:class:`quadmpc.sim.run.validate.Plan`: the vehicle read once, the MPC's
configuration and limits resolved once, validated once, the controller made once), which the
run then uses as it is: nothing is read, resolved, checked or built a second time.

The calls are counted by code object (``sys.setprofile``), so that a call is counted whatever
name its caller imported the function under, and the compiled-model caches are emptied first,
so that the MJCF is read as a fresh process reads it."""

from __future__ import annotations

import sys
from collections import Counter

import pytest

from quadmpc.mpc.config import MPCConfig
from quadmpc.sim import cli
from quadmpc.sim.control import loader
from quadmpc.sim.run import model, validate


def _count(argv: list[str]) -> Counter:
    targets = {
        MPCConfig.__post_init__.__code__: "MPCConfig built",
        validate.mpc_config_for.__code__: "MPC configuration resolved",
        validate.validate.__code__: "validate called",
        loader.make.__code__: "controller factory called",
        model._spec.__code__: "vehicle MJCF read",
        model.nominal_params.__code__: "nominal_params called",
    }
    counts: Counter = Counter()

    def profile(frame, event, arg):
        if event == "call":
            name = targets.get(frame.f_code)
            if name is not None:
                counts[name] += 1

    model._compiled.cache_clear()
    model._nominal.cache_clear()
    model._file_notices.cache_clear()
    model._FILE_OPTION.clear()
    sys.setprofile(profile)
    try:
        code = cli.main(argv)
    finally:
        sys.setprofile(None)
    assert code == 0
    return counts


@pytest.mark.parametrize(
    ("extra", "configs"),
    [
        # the paper's pulse (its own MPCConfig) and --tilt-margin's: the default vehicle's mass,
        # g and limits are the pulse's own, so the resolved configuration is that one
        ([], 2),
        # on the cf2 the resolution makes the configuration the MPC flies (the vehicle's mass,
        # g and weight-scaled limits): one more
        (["--vehicle", "cf2"], 3),
    ],
    ids=["quadrotor", "cf2"],
)
def test_one_run_reads_resolves_checks_and_builds_each_part_once(extra, configs, tmp_path):
    argv = ["run", "pulse", "--mode", "ideal", "--tilt-margin", "2", *extra]
    counts = _count([*argv, "--out", str(tmp_path)])
    assert dict(counts) == {
        "MPCConfig built": configs,
        "MPC configuration resolved": 1,
        "validate called": 1,
        "controller factory called": 1,
        "vehicle MJCF read": 1,
        "nominal_params called": 1,
    }
