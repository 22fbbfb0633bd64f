"""Guarding a tuning with pytest: run it with ``pytest examples/test_my_tuning.py``.

Needs only quadmpc installed (``pip install .`` in a checkout of it; it is on no package index):
the fixtures ``quadmpc_run`` and ``quadmpc_study`` come from quadmpc's pytest plugin, found
through its entry point. A configuration asked for twice in a session runs once. When an
assertion fails, its message says what was asked and measured, and where the run's files and a
recording were written.
"""

import pytest

from quadmpc.testing import (
    assert_no_solver_failures,
    assert_percentile,
    assert_settles,
    assert_tracks,
    assert_within_limits,
)

TUNED = {"mode": "ideal", "N": 40, "M": 5}  # shorter horizons than the paper's 70 / 10


def test_tuned_horizons_on_the_pulse(quadmpc_run):
    r = quadmpc_run("pulse", **TUNED)
    assert_settles(r, within=3.5)  # each 1 m step within 2 % in 3.5 s
    assert_within_limits(r, real=True)  # tilt and thrust inside Problem 1's limits
    assert_no_solver_failures(r)


def test_a_heavier_vehicle_stays_offset_free(quadmpc_run):
    # 1.2 kg in the simulator, the MPC's model keeps 1 kg: it sags, then holds without offset
    heavier = {"base": "abrupt", "duration": 9.0, "settle_time": 5.0, "vehicle": {"mass_kg": 1.2}}
    r = quadmpc_run(heavier, mode="full")
    assert r.metrics["vehicle_mass_kg"] == 1.2
    assert_tracks(r, rms_below=0.001)  # after the settle time: under 1 mm


def test_the_95th_percentile_holds(quadmpc_study):
    study = {
        "name": "tilt-limits",
        "base": "pulse",
        "seed": 1,
        "runs": 4,
        "set": {"duration": 6.0, "settle_time": 4.0, "run.mode": "ideal"},
        "random": {"mpc.phi_max_deg": {"uniform": [8, 11]}},
    }
    st = quadmpc_study(study, engine="serial")
    assert_percentile(st, "rms_error_settled_m", below=0.01, q=95)


@pytest.mark.xfail(reason="a deliberately failing example: see what it prints", strict=True)
def test_what_a_failure_prints(quadmpc_run):
    r = quadmpc_run("pulse", **TUNED)  # the same configuration: not run again
    assert_settles(r, within=1.0)  # it takes about 2.5 s
