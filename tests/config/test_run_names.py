"""Run names (audit items 15, 16): one rule, from the resolved configuration, for the command
line and scenario files alike; an option that does not apply is refused, never in the name.

The command line is driven through ``main`` with the run itself replaced by a recorder of what
would run (its folder name, ``RunResult.name``, and its fully resolved configuration, what
``config.toml`` would hold), so that many combinations cost no simulation.
"""

import json
import random
from types import SimpleNamespace

import pytest

import quadmpc.sim.cli as cli
from quadmpc.sim.run import config_file, execute, scenarios
from quadmpc.sim.run.cascade import RunResult, RunSettings

OPTIONS = {
    "--mode": [None, "ideal", "full"],
    "--preview": [False, True],
    "--N": [None, "40", "70"],
    "--M": [None, "5", "10"],
    "--solver": [None, "piqp", "daqp"],
    "--constraint": [None, "pyramid", "circumscribed", "cone"],
    "--facets": [None, "4", "3", "8"],
    "--tilt-margin": [None, "0", "2", "2.0000001"],
    "--controller": [None, "mpc", "px4"],
    "--rotor-lag": [None, "0.02", "0.020000001"],
}
SCENARIOS = ("pulse", "spiral", "sweep-M")

# the audit's examples, always in the sample
NAMED = [
    ["pulse", "--controller", "px4", "--constraint", "cone"],
    ["pulse", "--controller", "px4"],
    ["pulse", "--facets", "8"],
    ["pulse", "--constraint", "pyramid", "--facets", "6", "--tilt-margin", "2"],
    ["pulse", "--facets", "6", "--tilt-margin", "2"],
    ["pulse", "--facets", "3"],
    ["pulse", "--facets", "3", "--solver", "daqp"],
    ["pulse", "--rotor-lag", "0.02"],
    ["pulse"],
]


def _argv(choice: dict) -> list[str]:
    argv = []
    for opt, v in choice.items():
        if v is True:
            argv.append(opt)
        elif v not in (None, False):
            argv += [opt, v]
    return argv


def _sample(n: int, seed: int = 0) -> list[list[str]]:
    rng = random.Random(seed)
    out = [list(a) for a in NAMED]
    for _ in range(n):
        choice = {opt: rng.choice(vals) for opt, vals in OPTIONS.items()}
        out.append([rng.choice(SCENARIOS), *_argv(choice)])
    return out


@pytest.fixture()
def planned(monkeypatch):
    """Replace the run by a record of (folder name, resolved configuration) per run."""
    got: list[tuple[str, str]] = []

    def fake_run_one(sc, settings, out, label, **kwargs):
        name = RunResult.name.fget(SimpleNamespace(scenario=sc, settings=settings))
        table = config_file.as_table(sc, settings, "any")
        got.append((name, json.dumps(table, sort_keys=True)))
        return {"status": "ok"}, SimpleNamespace(name=name)

    monkeypatch.setattr(execute, "run_one", fake_run_one)
    return got


def _main(argv, tmp_path, capsys):
    try:
        code = cli.main(["run", *argv, "--out", str(tmp_path / "o")])
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    return code, capsys.readouterr().err


@pytest.mark.slow
def test_no_two_configurations_share_a_folder(planned, tmp_path, capsys):
    """Over many option combinations: a folder name stands for exactly one resolved
    configuration, and a configuration always gets the same name (however it was asked for)."""
    by_name: dict[str, set[str]] = {}
    by_config: dict[str, set[str]] = {}
    accepted = refused = 0
    for argv in _sample(500):
        planned.clear()
        code, err = _main(argv, tmp_path, capsys)
        if code == 2:  # refused: one line, naming an option, nothing written
            refused += 1
            assert err.count("\n") == 1 and "Traceback" not in err, (argv, err)
            assert not (tmp_path / "o").exists()
            continue
        assert code == 0 and "warning" not in err, (argv, err)
        accepted += 1
        for name, table in planned:
            by_name.setdefault(name, set()).add(table)
            by_config.setdefault(table, set()).add(name)
    shared = {n: len(t) for n, t in by_name.items() if len(t) > 1}
    assert not shared, f"folders shared by different configurations: {shared}"
    renamed = [sorted(n) for n in by_config.values() if len(n) > 1]
    assert not renamed, f"one configuration under several names: {renamed}"
    assert accepted > 100 and refused > 50 and len(by_name) > 100  # the sample explored both


@pytest.mark.parametrize(
    ("argv", "names"),
    [
        (["pulse"], ["pulse-full"]),
        (["spiral", "--preview"], ["spiral-full-preview"]),
        (["abrupt", "--mode", "ideal"], ["abrupt-ideal"]),
        (
            ["sweep-N"],
            [f"pulse-N{n}-M10-full" for n in (20, 40)] + ["pulse-full", "pulse-N80-M10-full"],
        ),
        (
            ["sweep-M", "--mode", "ideal"],
            [f"pulse-N70-M{m}-ideal" for m in (3, 5)] + ["pulse-ideal"],
        ),
        (["pulse", "--N", "20"], ["pulse-N20-M10-full"]),  # what sweep-N names N = 20
        (
            ["pulse", "--constraint", "pyramid", "--facets", "6", "--tilt-margin", "2"],
            ["pulse-f6-margin2-full"],
        ),
        (["pulse", "--facets", "3", "--solver", "daqp"], ["pulse-f3-daqp-full"]),
        (["pulse", "--tilt-margin", "2.0000001"], ["pulse-margin2.0000001-full"]),
        (["pulse", "--rotor-lag", "0.02"], ["pulse-lag0.02-full"]),
        (["abrupt", "--constraint", "cone", "--N", "40", "--M", "5"], ["abrupt-N40-M5-cone-full"]),
        (["pulse", "--controller", "px4", "--preview"], ["pulse-full-preview-px4"]),
    ],
)
def test_the_names_of_the_rule(argv, names, planned, tmp_path, capsys):
    """The paper's names unchanged, a tag only for a setting away from the scenario's default."""
    code, err = _main(argv, tmp_path, capsys)
    assert code == 0, err
    assert [n for n, _ in planned] == names


def test_every_paper_scenario_has_the_defaults_the_tags_are_taken_against():
    from quadmpc.sim.run.naming import DEFAULT_MPC

    for name in scenarios.SCENARIOS:
        m = scenarios.get(name).mpc
        assert (m.N, m.M, m.constraint, m.facets, m.tilt_margin_deg) == (
            DEFAULT_MPC.N,
            DEFAULT_MPC.M,
            DEFAULT_MPC.constraint,
            DEFAULT_MPC.facets,
            DEFAULT_MPC.tilt_margin_deg,
        )
    assert (RunSettings().solver, RunSettings().rotor_lag_tau) == ("piqp", None)


@pytest.mark.parametrize(
    ("argv", "mpc", "run"),
    [
        (["--constraint", "cone"], {"constraint": "cone"}, {}),
        (["--facets", "8", "--tilt-margin", "2"], {"facets": 8, "tilt_margin_deg": 2.0}, {}),
        (["--N", "40", "--M", "5", "--solver", "daqp"], {"N": 40, "M": 5}, {"solver": "daqp"}),
        (["--rotor-lag", "0.02", "--preview"], {}, {"rotor_lag_tau": 0.02, "preview": True}),
        (["--controller", "px4", "--mode", "ideal"], {}, {"controller": "px4", "mode": "ideal"}),
        (["--constraint", "pyramid"], {"constraint": "pyramid"}, {}),
    ],
)
def test_a_scenario_file_is_named_as_the_command_line_names_it(
    argv, mpc, run, planned, tmp_path, capsys
):
    """``[mpc] constraint = "cone"`` in a file named pulse.toml on the pulse: the same folder and
    the same configuration as ``quadmpc run pulse --constraint cone``."""
    import tomli_w

    p = tmp_path / "pulse.toml"
    p.write_text(tomli_w.dumps({"base": "pulse", "mpc": mpc, "run": run}))
    code, err = _main(["pulse", *argv], tmp_path, capsys)
    assert code == 0, err
    code, err = _main(["--config", str(p)], tmp_path, capsys)
    assert code == 0, err
    (cli_name, cli_table), (file_name, file_table) = planned
    assert file_name == cli_name
    assert file_table == cli_table


def test_config_toml_reruns_under_the_same_name(tmp_path):
    """The name comes from the configuration, so config.toml (which holds the scenario's own
    name and every setting) is named as the run that wrote it (real runs, 1 s, ideal mode)."""
    p = tmp_path / "mine.toml"
    p.write_text("base = 'pulse'\nduration = 1.0\n[run]\nmode = 'ideal'\n")
    opts = ["--N", "40", "--constraint", "cone", "--tilt-margin", "1.5", "--preview"]
    a, b = tmp_path / "a", tmp_path / "b"
    assert cli.main(["run", "--config", str(p), *opts, "--out", str(a)]) == 0
    (folder,) = a.iterdir()
    assert folder.name == "mine-N40-M10-cone-margin1.5-ideal-preview"
    assert cli.main(["run", "--config", str(folder / "config.toml"), "--out", str(b)]) == 0
    assert [f.name for f in b.iterdir()] == [folder.name]


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["pulse", "--controller", "px4", "--constraint", "cone"], "--constraint does not apply"),
        (["pulse", "--controller", "px4", "--facets", "8"], "--facets does not apply"),
        (["pulse", "--controller", "px4", "--tilt-margin", "2"], "--tilt-margin does not apply"),
        (["pulse", "--controller", "px4", "--N", "40"], "--N does not apply to controller px4"),
        (["pulse", "--controller", "px4", "--M", "5"], "--M does not apply to controller px4"),
        (["pulse", "--controller", "px4", "--solver", "daqp"], "--solver does not apply"),
        (["sweep-N", "--controller", "px4"], "sweep-N sweeps the MPC's horizon N"),
        (["pulse", "--constraint", "cone", "--facets", "8"], "--facets does not apply to constr"),
        (["pulse", "--constraint", "cone", "--solver", "piqp"], "--solver does not apply to con"),
        (["pulse", "--facets", "0"], r"--facets must be in \[3, 64\], got 0"),
        (["pulse", "--facets", "65"], r"--facets must be in \[3, 64\], got 65"),
        (["pulse", "--tilt-margin", "-1"], r"--tilt-margin must be in \[0, phi_max\)"),
    ],
)
def test_an_option_that_does_not_apply_is_refused(argv, match, tmp_path, capsys):
    """Exit 2, one line naming the option, before anything runs (item 15; item 17's range)."""
    import re

    code, err = _main(argv, tmp_path, capsys)
    assert code == 2
    assert err.count("\n") == 1 and re.search(match, err), err
    assert not (tmp_path / "o").exists()


def test_a_file_setting_that_does_not_apply_is_a_warning_and_not_in_the_name(tmp_path, capsys):
    """A scenario file may serve the MPC and PX4 alike: its MPC-only keys are a warning under
    ``controller = "px4"`` (real run, 1 s, ideal mode), and never in the name."""
    p = tmp_path / "both.toml"
    p.write_text(
        "base = 'pulse'\nduration = 1.0\n[mpc]\nconstraint = 'cone'\nN = 40\n"
        "[run]\nmode = 'ideal'\ncontroller = 'px4'\n"
    )
    out = tmp_path / "o"
    assert cli.main(["run", "--config", str(p), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    warned = [ln for ln in err.splitlines() if ln.startswith("quadmpc: warning:")]
    assert warned == [
        "quadmpc: warning: mpc.N = 40 does not apply to controller px4: ignored",
        "quadmpc: warning: mpc.constraint = 'cone' does not apply to controller px4: ignored",
    ]
    assert [f.name for f in out.iterdir()] == ["both-ideal-px4"]
    # the same file for the MPC: every setting applies, and the name says which
    assert cli.main(["run", "--config", str(p), "--controller", "mpc", "--out", str(out)]) == 0
    assert "warning" not in capsys.readouterr().err
    assert (out / "both-N40-M10-cone-ideal").is_dir()
