"""The tune file's [space]: parameters from ranges, log scales, choices and vector settings, and
every bad space refused with one line before any trial runs (exit 2 from the CLI)."""

from pathlib import Path

import pytest

from quadmpc.sim.cli import main
from quadmpc.sim.studies import tuner, tuning
from quadmpc.sim.studies.tuning import TuneError


def _parse(table: dict) -> tuning.Tune:
    return tuning.parse(table, "t.toml", Path.cwd())


def test_ranges_choices_and_vectors(tune_table):
    t = _parse(
        tune_table(
            space={
                "mpc.N": {"int": [15, 80]},
                "mpc.rho": {"float": [1e-3, 1], "log": True},
                "mpc.mu": {"float": {"low": [0.5, 0.5, 1], "high": [2, 2, 3]}},
                "mpc.constraint": {"choice": ["pyramid", "cone"]},
                "initial_position": {"choice": [[0, 0, 1], [0, 0, 1.5]]},
            }
        )
    )
    names = [d.name for d in t.space]
    assert names == [
        "mpc.N",
        "mpc.rho",
        "mpc.mu[0]",
        "mpc.mu[1]",
        "mpc.mu[2]",
        "mpc.constraint",
        "initial_position",
    ]
    n, rho, mu0 = t.space[0], t.space[1], t.space[2]
    assert (n.distribution().low, n.distribution().high, n.distribution().log) == (15, 80, False)
    assert rho.distribution().log and rho.size == 3  # one parameter for the three axes
    assert rho.value(0.25) == [0.25, 0.25, 0.25]
    assert (mu0.low, mu0.high, mu0.component, mu0.length) == (0.5, 2.0, 0, 3)
    # a vector choice is a categorical of its TOML text, mapped back to the vector
    pos = t.space[-1]
    assert pos.distribution().choices == ("[0, 0, 1]", "[0, 0, 1.5]")
    assert pos.value("[0, 0, 1.5]") == [0, 0, 1.5]
    settings = t.settings_of(
        {
            "mpc.N": 40,
            "mpc.rho": 0.1,
            "mpc.mu[0]": 1.0,
            "mpc.mu[1]": 1.5,
            "mpc.mu[2]": 2.5,
            "mpc.constraint": "cone",
            "initial_position": "[0, 0, 1.5]",
        }
    )
    assert settings == {
        "mpc.N": 40,
        "mpc.rho": [0.1, 0.1, 0.1],
        "mpc.mu": [1.0, 1.5, 2.5],
        "mpc.constraint": "cone",
        "initial_position": [0, 0, 1.5],
    }
    # trial 0: the file's own values (the scenario's N = 70, the declared rho, mu, pyramid)
    assert t.paper_params() == {
        "mpc.N": 70,
        "mpc.rho": 0.5,
        "mpc.mu[0]": 1.0,
        "mpc.mu[1]": 1.0,
        "mpc.mu[2]": 1.0,
        "mpc.constraint": "pyramid",
        "initial_position": "[0, 0, 1]",
    }


def test_a_trial_is_a_study_of_its_seeds(tune_table):
    t = _parse(tune_table())
    st = t.trial_study({"mpc.N": 33, "mpc.M": 7}, t.seeds, "x")
    assert st.total == 2 and st.grid == {"sensors.seed": [1, 2]}
    tables = [st.run_table(i) for i in range(st.total)]
    assert [tb["sensors"]["seed"] for tb in tables] == [1, 2]
    assert {(tb["mpc"]["N"], tb["mpc"]["M"]) for tb in tables} == {(33, 7)}
    assert all(tb["duration"] == 5.0 for tb in tables)


BAD = [
    ({"mpc.N": {"int": [40, 20]}}, "space 'mpc.N': int range [40, 20] is empty (low > high)"),
    ({"mpc.N": {"int": [40, 40]}}, "holds one value: give it in [set] instead"),
    ({"mpc.rho": {"float": [0, 1], "log": True}}, "a log range needs low > 0"),
    ({"mpc.N": {"int": [10.5, 40]}}, "space 'mpc.N'[0] must be an integer"),
    ({"mpc.N": {"range": [10, 40]}}, "give exactly one of int, float, choice"),
    ({"mpc.N": [10, 40]}, "space 'mpc.N': give { int = [lo, hi] }"),
    ({"mpc.constraint": {"choice": []}}, "choice must be a non-empty list"),
    ({"mpc.constraint": {"choice": ["cone", "cone"]}}, "choice lists a value twice"),
    ({"mpc.rho": {"float": {"low": [1, 1], "high": [2]}}}, "the same length"),
    ({"mpc.N": {"int": [10, 60]}}, "own value 70 (trial 0"),
    ({"sensors.seed": {"int": [1, 9]}}, "is the seed_path"),
]


@pytest.mark.parametrize(("space", "message"), BAD)
def test_bad_space_is_one_line(tune_table, space, message):
    with pytest.raises(TuneError) as err:
        _parse(tune_table(space=space)).paper_params()
    assert message in str(err.value)
    assert "\n" not in str(err.value)


BAD_TO_FLY = [
    # a path no scenario accepts
    ({"mpc.bogus": {"float": [1, 2]}}, "space 'mpc.bogus' = 1", "bogus"),
    # a choice that cannot run
    ({"mpc.constraint": {"choice": ["pyramid", "sphere"]}}, "space 'mpc.constraint' = sphere", ""),
    # a bound the scenario refuses (M > N = 70 of trial 0)
    ({"mpc.M": {"int": [5, 90]}}, "space 'mpc.M' = 90", "M"),
    # the same with N searched too, but never as high as 90: the message says N's bounds were
    # tried (the number in it is the file's N, 70)
    (
        {"mpc.M": {"int": [5, 90]}, "mpc.N": {"int": [30, 80]}},
        "space 'mpc.M' = 90",
        "and with each bound of 'mpc.N' too",
    ),
    # a setting that does not apply: PX4's rate when the MPC flies
    ({"run.px4_rate_hz": {"float": [20, 100]}}, "space 'run.px4_rate_hz' = 20", "px4 only"),
]


@pytest.mark.parametrize(("space", "names", "detail"), BAD_TO_FLY)
def test_space_that_cannot_fly_is_refused_before_any_trial(
    tune_table, tmp_path, space, names, detail
):
    t = _parse(tune_table(space=space))
    with pytest.raises(TuneError) as err:
        tuner.run(t, tmp_path / "out", engine="serial")
    text = str(err.value)
    assert names in text and detail in text and "\n" not in text
    assert not (tmp_path / "out").exists()  # nothing written


def test_setting_that_applies_to_no_trial_is_refused(tune_table, tmp_path):
    # facets shape the pyramids only: with the cone in [set] no trial would differ
    table = tune_table(space={"mpc.facets": {"int": [4, 16]}})
    table["set"]["mpc.constraint"] = "cone"
    with pytest.raises(TuneError, match=r"space 'mpc.facets' does not apply to .*cone"):
        tuner.run(_parse(table), tmp_path / "out", engine="serial")
    assert not (tmp_path / "out").exists()


def test_study_keys_and_bad_objective_are_refused(tune_table):
    with pytest.raises(TuneError, match=r"'grid' is a study's key"):
        _parse(tune_table(grid={"mpc.N": [20]}))
    with pytest.raises(TuneError, match=r"unknown metric 'rms'"):
        _parse(tune_table(objective={"metric": "rms"}))
    with pytest.raises(TuneError, match=r"'period' needs a time metric"):
        _parse(
            tune_table(objective={"metric": "rms_error_m", "constraints": ["rms_error_m < period"]})
        )
    with pytest.raises(TuneError, match=r"each must read 'METRIC OP BOUND'"):
        _parse(tune_table(objective={"metric": "rms_error_m", "constraints": ["qp_p99_us"]}))
    with pytest.raises(TuneError, match=r"seeds must be a list of 1 to 1000 different integers"):
        _parse(tune_table(seeds=[1, 1]))
    with pytest.raises(TuneError, match=r"heldout_seeds must not repeat a training seed"):
        _parse(tune_table(heldout_seeds=[2]))
    with pytest.raises(TuneError, match=r"two different metrics"):
        _parse(tune_table(objective={"metrics": ["rms_error_m"]}))


def test_cli_bad_space_exit_2_one_line_nothing_written(write_tune, tmp_path, capsys):
    f = write_tune(space={"mpc.N": {"int": [40, 20]}})
    code = main(["tune", str(f), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.count("\n") == 0 and "int range [40, 20] is empty" in err
    assert not (tmp_path / "out").exists()


def test_cli_choice_that_cannot_run_fresh_process(write_tune, tmp_path, run_cli):
    f = write_tune(space={"mpc.constraint": {"choice": ["pyramid", "sphere"]}})
    p = run_cli("tune", str(f), "--out", "out", cwd=tmp_path, timeout=120)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "space 'mpc.constraint' = sphere" in lines[0]
    assert "Traceback" not in p.stderr and not (tmp_path / "out").exists()


def test_existing_folder_without_resume_is_refused(write_tune, tmp_path, capsys):
    f = write_tune()
    folder = tmp_path / "out" / "fig8"
    folder.mkdir(parents=True)
    (folder / "tune.json").write_text("{}", encoding="utf-8")
    (folder / "trials.csv").write_text("kept", encoding="utf-8")
    assert main(["tune", str(f), "--out", str(tmp_path / "out")]) == 2
    assert "give --resume" in capsys.readouterr().err
    assert (folder / "trials.csv").read_text(encoding="utf-8") == "kept"


def test_bad_storage_url_is_refused_before_anything_is_written(write_tune, tmp_path, capsys):
    f = write_tune()
    code = main(["tune", str(f), "--out", str(tmp_path / "out"), "--storage", "nodb://x"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.count("\n") == 0
    assert "--storage: cannot open nodb://x" in err
    assert not (tmp_path / "out").exists()


def test_a_shared_storage_holding_the_tuning_needs_resume(write_tune, tmp_path, capsys):
    import optuna

    url = f"sqlite:///{tmp_path / 'shared.db'}"
    optuna.create_study(storage=url, study_name="fig8")  # another folder's tuning of that name
    f = write_tune()
    assert main(["tune", str(f), "--out", str(tmp_path / "out"), "--storage", url]) == 2
    err = capsys.readouterr().err
    assert "already holds a tuning named 'fig8'; give --resume" in err
    assert not (tmp_path / "out" / "fig8" / "tune.json").exists()


def test_the_shipped_figure_eight_tuning_reads_and_checks():
    examples = Path(__file__).resolve().parents[2] / "examples"
    t = tuning.read(examples / "figure_eight_tune.toml")
    tuner.check(t)  # every bound and choice against the scenario, as quadmpc tune does first
    assert t.paper_params() == {
        "mpc.N": 70,
        "mpc.M": 10,
        "mpc.rho": 0.5,
        "mpc.constraint": "pyramid",
    }
    assert t.trials <= 60 and t.seeds == (1, 2, 3) and t.heldout_seeds == (101, 102, 103)
