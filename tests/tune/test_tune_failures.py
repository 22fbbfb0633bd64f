"""A trial whose runs error or diverge, or whose configuration is invalid, is a FAIL trial with
its error in trials.csv, and the tuning goes on; a two-metric tuning (a Pareto front) through
``quadmpc.tune``."""

import csv

import pytest

import quadmpc
from quadmpc.errors import SimulationError
from quadmpc.sim.studies import engine as engines


def _rows(folder):
    with (folder / "trials.csv").open(encoding="utf-8") as f:
        return list(csv.DictReader(f))


def test_failing_trials_are_rows_not_crashes(tune_table, tmp_path, monkeypatch):
    real = engines.simulate

    def simulate(spec):  # the cone errors, N = 40 or more diverges: faults by configuration
        if spec.scenario.mpc.constraint == "cone":
            raise RuntimeError("the cone solver broke")
        if spec.scenario.mpc.N >= 40 and spec.scenario.mpc.N != 70:
            raise SimulationError("position error beyond 1e3 m")
        return real(spec)

    monkeypatch.setattr(engines, "simulate", simulate)
    table = tune_table(
        trials=8,
        seed=5,
        space={
            "mpc.N": {"int": [8, 80]},
            "mpc.M": {"int": [5, 15]},
            "mpc.constraint": {"choice": ["pyramid", "cone"]},
        },
    )
    res = quadmpc.tune(table, tmp_path, engine="serial")
    rows = _rows(res.folder)
    assert len(rows) == 8 and res.trials == 8
    by_cause = {"cone": [], "diverged": [], "invalid": [], "ok": []}
    for r in rows:
        if r["state"] == "FAIL":
            if "the cone solver broke" in r["error"]:
                assert r["mpc.constraint"] == "cone" and "RuntimeError" in r["error"]
                by_cause["cone"].append(r)
            elif "diverged" in r["error"]:
                assert int(r["mpc.N"]) >= 40 and "beyond 1e3 m" in r["error"]
                by_cause["diverged"].append(r)
            else:
                assert "invalid: mpc.N (prediction horizon) must be >= M" in r["error"]
                assert int(r["mpc.N"]) < int(r["mpc.M"])
                by_cause["invalid"].append(r)
        else:
            assert r["mpc.constraint"] == "pyramid" and r["error"] == ""
            assert int(r["mpc.N"]) < 40 or r["paper"] == "True"
            by_cause["ok"].append(r)
    # this seed's draws hit every kind of fault (checked by the counts, not by trial numbers)
    assert by_cause["cone"] and by_cause["diverged"] and by_cause["ok"]
    assert res.failed == len(rows) - len(by_cause["ok"]) - res.pruned
    assert res.best is not None and res.best["params"]["mpc.constraint"] == "pyramid"


def test_pareto_front_of_two_metrics(tune_table, tmp_path):
    table = tune_table(
        trials=4,
        heldout_seeds=[],
        objective={"metrics": ["rms_error_settled_m", "qp_median_us"]},
        space={"mpc.N": {"int": [15, 80]}, "mpc.M": {"int": [5, 15]}},
    )
    del table["heldout_seeds"]
    res = quadmpc.tune(table, tmp_path, engine="local", jobs=2)
    assert res.result["objective"] == ["rms_error_settled_m", "qp_median_us"]
    rows = _rows(res.folder)
    assert {"rms_error_settled_m", "qp_median_us"} <= set(rows[0])
    # the best is on the front: no complete trial is better in both values
    b = res.best["values"]
    for r in rows:
        if r["state"] == "COMPLETE":
            v = (float(r["rms_error_settled_m"]), float(r["qp_median_us"]))
            assert not (v[0] < b[0] and v[1] < b[1])
    assert (res.folder / "figures" / "pareto.png").is_file()
    assert "heldout" not in res.result  # no held-out seeds given


def test_bad_input_from_python_is_a_config_error(tune_table, tmp_path):
    with pytest.raises(quadmpc.ConfigError, match=r"jobs must be >= 1"):
        quadmpc.tune(tune_table(), tmp_path, jobs=0)
    with pytest.raises(quadmpc.ConfigError, match=r"space 'mpc.N': int range \[9, 8\] is empty"):
        quadmpc.tune(tune_table(space={"mpc.N": {"int": [9, 8]}}), tmp_path)


def test_the_trials_depend_on_jobs_not_on_the_engine(tune_table, tmp_path):
    table = tune_table(trials=4, heldout_seeds=[])
    del table["heldout_seeds"]
    table["set"]["duration"] = 4.0
    serial = quadmpc.tune(table, tmp_path / "serial", engine="serial", jobs=2)
    local = quadmpc.tune(table, tmp_path / "local", engine="local", jobs=2)
    keep = ("number", "state", "batch", "mpc.N", "mpc.M", "rms_error_settled_m")
    a = [[r[k] for k in keep] for r in _rows(serial.folder)]
    b = [[r[k] for k in keep] for r in _rows(local.folder)]
    assert a == b and [r[2] for r in a] == ["0", "0", "1", "1"]  # batches of two
