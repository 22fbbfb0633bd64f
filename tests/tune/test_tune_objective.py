"""The objective and its constraints against values computed by hand, and the choice of the
best trial (constraints first, then the value; a Pareto front's best first value)."""

import math
from types import SimpleNamespace

import optuna
import pytest

from quadmpc.sim.studies import tune_report, tuning
from quadmpc.sim.studies.tuning import TuneError

METRICS = tuning.numeric_metrics()


def _obj(d):
    return tuning.parse_objective(d, METRICS)


PER_SEED = {
    "rms_error_settled_m": [0.2, 0.4, 0.9],
    "qp_p99_us": [1_000.0, 52_000.0, 3_000.0],
    "violations_act.count": [0, 0, 2],
    "max_tilt_act_deg": [30.0, 34.0, 31.0],
}


def test_single_metric_mean_and_max():
    assert _obj({"metric": "rms_error_settled_m"}).values(PER_SEED) == [pytest.approx(0.5)]
    worst = _obj({"metric": "rms_error_settled_m", "aggregate": "max"})
    assert worst.values(PER_SEED) == [pytest.approx(0.9)]
    assert not worst.prunable  # the worst seed has no partial value


def test_weighted_sum():
    o = _obj({"weights": {"rms_error_settled_m": 2.0, "qp_p99_us": 1e-5}})
    # 2 * 0.5 + 1e-5 * (1000 + 52000 + 3000) / 3 = 1 + 0.18666...
    assert o.values(PER_SEED) == [pytest.approx(1.0 + 56_000 / 3 * 1e-5)]
    assert o.names == ("objective",)


def test_two_metrics_and_directions():
    o = _obj(
        {
            "metrics": ["rms_error_settled_m", "max_tilt_act_deg"],
            "directions": ["minimize", "maximize"],
        }
    )
    assert o.multi and not o.prunable
    assert o.values(PER_SEED) == [pytest.approx(0.5), pytest.approx(95.0 / 3)]
    with pytest.raises(TuneError, match=r"direction\(s\) must be 2 of minimize, maximize"):
        _obj({"metrics": ["rms_error_settled_m", "qp_p99_us"], "direction": "minimize"})


def test_constraints_by_hand():
    o = _obj(
        {
            "metric": "rms_error_settled_m",
            "constraints": [
                "qp_p99_us < period",  # the worst seed, 52 ms, against 50 ms: 2000 us over
                "violations_act.count == 0",  # one seed has 2
                "max_tilt_act_deg <= 35",  # 34 at worst: 1 deg inside
                "rms_error_settled_m > 0.1",  # 0.2 at least: 0.1 inside
            ],
        }
    )
    c = o.constraint_values(PER_SEED, period_s=0.05)
    assert c == [
        pytest.approx(2_000.0),
        pytest.approx(2.0),
        pytest.approx(-1.0),
        pytest.approx(-0.1),
    ]
    # the period in the metric's unit: a _ms metric against a 20 ms period
    ms = tuning.parse_constraint("x_ms < period", {"x_ms"})
    assert ms.value([12.0, 25.0], 0.02) == pytest.approx(5.0)
    # a missing value (a seed without that metric) is infeasible, never silently feasible
    assert math.isinf(o.constraints[0].value([1.0, math.nan], 0.05))


def _trial(number, values, constraints=(), state="COMPLETE", paper=False):
    return SimpleNamespace(
        number=number,
        values=values,
        state=getattr(optuna.trial.TrialState, state),
        user_attrs={"result": {"constraints": list(constraints)}, "paper": paper},
        params={},
    )


def _tune(objective):
    return SimpleNamespace(objective=_obj(objective))


def test_best_trial_meets_the_constraints_first():
    t = _tune({"metric": "rms_error_settled_m", "constraints": ["qp_p99_us < period"]})
    trials = [
        _trial(0, [1.09], [-40_000.0], paper=True),
        _trial(1, [0.05], [3_000.0]),  # the lowest error, but its QP misses the period
        _trial(2, [0.13], [-20_000.0]),
        _trial(3, [0.01], [], state="FAIL"),
        _trial(4, [0.12], [-1.0]),
    ]
    trials[3].values = None
    assert tune_report.best_trial(t, trials).number == 4
    t_max = _tune({"metric": "rms_error_settled_m", "direction": "maximize"})
    assert tune_report.best_trial(t_max, [_trial(0, [1.0]), _trial(1, [2.0])]).number == 1


def test_pareto_front_by_hand():
    pts = [[1.0, 5.0], [2.0, 3.0], [3.0, 4.0], [4.0, 1.0], [2.0, 3.0]]
    # (3, 4) is dominated by (2, 3); the two equal points dominate neither each other
    assert tune_report.pareto_front(pts) == [0, 1, 3, 4]
    t = _tune({"metrics": ["rms_error_settled_m", "qp_p99_us"]})
    trials = [_trial(i, p) for i, p in enumerate(pts)]
    assert tune_report.best_trial(t, trials).number == 0  # the front's lowest first value
