"""The settings' declarations (quadmpc.settings): each setting declared once, as field metadata
on the frozen dataclass that owns it, and everything else derived from the declaration: the
names of the command line, Python and the TOML file, the applicability rule, the run-name
tags, the argparse options, the docs' reference rows and the error named in the caller's words.

The contract is checked twice: on a small owner declared here (so that each derivation is
tested against what its declaration says, not against the project's tables) and on the
project's own owners (MPCConfig, VehicleConfig)."""

from __future__ import annotations

import argparse
import dataclasses
import math
import pickle

import pytest

from quadmpc import settings as S  # noqa: N812 (short, read often)
from quadmpc.errors import ConfigError
from quadmpc.mpc.avoid import AvoidConfig
from quadmpc.mpc.config import MPCConfig
from quadmpc.sim.conditions.vehicle import VehicleConfig


@S.owner("toy")
@dataclasses.dataclass(frozen=True)
class Toy:
    """An owner of four settings, one of each shape the mechanism knows."""

    horizon: int = S.declare(
        70, doc="steps", kind="int", option="horizon", controllers=("mpc",), tag="H{}", tag_order=2
    )
    sides: int = S.declare(
        4,
        doc="sides",
        kind="int",
        option="sides",
        controllers=("mpc",),
        constraints=("pyramid",),
        tag="s{}-H{horizon}",
        tag_order=1,
    )
    shape: str = S.declare(
        "pyramid", doc="the set", kind="choice", choices=("pyramid", "cone"), option="shape"
    )
    margin_deg: float = S.declare(
        0.0, doc="a margin", unit="deg", option="tilt-margin", toml="margin", metavar="DEG"
    )
    feed: bool | None = S.declare(None, doc="feed-forward", kind="bool", option="feed")
    quiet: bool = S.declare(False, doc="a flag", kind="bool", option="quiet", toml=None)
    internal: float = 1.0  # not a setting: no declaration


def toy() -> dict[str, S.Setting]:
    return {s.name: s for s in S.declared(Toy)}


def test_declared_are_the_declared_fields_with_their_defaults():
    got = S.declared(Toy)
    assert [s.name for s in got] == ["horizon", "sides", "shape", "margin_deg", "feed", "quiet"]
    assert {s.owner for s in got} == {"toy"}
    assert [s.default for s in got] == [70, 4, "pyramid", 0.0, None, False]
    assert toy()["horizon"].key == "toy.horizon"
    with pytest.raises(TypeError, match="declares no settings"):
        S.declared(argparse.Namespace)


def test_one_public_name_gives_the_option_the_keyword_and_the_file_key():
    t = toy()
    m = t["margin_deg"]
    assert (S.option_of(m), S.keyword_of(m), S.toml_path(m)) == (
        "--tilt-margin",
        "tilt_margin",
        "toy.margin",
    )
    assert S.toml_path(t["horizon"]) == "toy.horizon"  # the field's name by default
    assert S.toml_path(t["quiet"]) is None  # not read from a file
    assert [S.word(m, c) for c in ("cli", "python", "file")] == [
        "--tilt-margin",
        "tilt_margin",
        "toy.margin",
    ]
    assert set(S.by_keyword(S.declared(Toy))) == {
        "horizon",
        "sides",
        "shape",
        "tilt_margin",
        "feed",
        "quiet",
    }
    assert set(S.by_toml(S.declared(Toy))) == {
        "toy.horizon",
        "toy.sides",
        "toy.shape",
        "toy.margin",
        "toy.feed",
    }


def test_applies_is_one_rule_of_controllers_and_thrust_sets():
    t = toy()
    assert S.applies(t["horizon"], "mpc", "pyramid")
    assert not S.applies(t["horizon"], "px4", "pyramid")  # the MPC's alone
    assert S.applies(t["sides"], "mpc", "pyramid")
    assert not S.applies(t["sides"], "mpc", "cone")  # a set without sides
    assert not S.applies(t["sides"], "px4", "pyramid")
    assert S.applies(t["shape"], "px4", "cone") and S.applies(t["margin_deg"], "my.mod:f")
    assert S.not_applied_because(t["sides"], "mpc", "cone") == (
        "constraint cone (a setting of the pyramid sets)"
    )
    assert S.not_applied_because(t["sides"], "se3", "cone") == (
        "controller se3 (a setting of the built-in MPC)"
    )
    assert S.not_applied_because(t["sides"], "mpc", "pyramid") is None


def test_tags_name_what_differs_from_the_default_and_applies_in_tag_order():
    t = list(S.declared(Toy))

    def tags(controller="mpc", constraint="pyramid", **values):
        v = {s.key: s.default for s in t} | {f"toy.{k}": x for k, x in values.items()}
        return S.tags(t, v, controller, constraint)

    assert tags() == []  # the defaults
    assert tags(horizon=40) == ["H40"]
    assert tags(horizon=40, sides=6) == ["s6-H40", "H40"]  # tag_order, templates over values
    assert tags(horizon=40, sides=6, constraint="cone") == ["H40"]  # sides do not apply
    assert tags("px4", horizon=40, sides=6) == []  # neither applies to px4
    assert tags(margin_deg=2.5) == []  # a setting without a tag is never in a name


def test_a_shared_template_is_one_tag():
    @S.owner("pair")
    @dataclasses.dataclass(frozen=True)
    class Pair:
        a: int = S.declare(1, doc="a", kind="int", tag="a{a}-b{b}")
        b: int = S.declare(2, doc="b", kind="int", tag="a{a}-b{b}")

    d = S.declared(Pair)
    assert S.tags(d, {"pair.a": 1, "pair.b": 3}, "mpc", None) == ["a1-b3"]
    assert S.tags(d, {"pair.a": 5, "pair.b": 3}, "mpc", None) == ["a5-b3"]


def test_tag_numbers_read_back_exactly():
    t = list(S.declared(Toy))
    v = {s.key: s.default for s in t}
    assert S.tags(t, v | {"toy.horizon": 2.0}, "mpc", None) == ["H2"]
    assert S.tags(t, v | {"toy.horizon": 2.0000001}, "mpc", None) == ["H2.0000001"]
    assert float(S.tags(t, v | {"toy.horizon": 0.1 + 0.2}, "mpc", None)[0][1:]) == 0.1 + 0.2


def _parser() -> argparse.ArgumentParser:
    class Quiet(argparse.ArgumentParser):
        def error(self, message):
            raise ValueError(message)

    p = Quiet()
    S.add_arguments(p, S.declared(Toy))
    return p


def test_argparse_options_from_the_declarations():
    p = _parser()
    none = vars(p.parse_args([]))
    assert none == dict.fromkeys(("horizon", "sides", "shape", "tilt_margin", "feed", "quiet"))
    got = vars(p.parse_args(["--tilt-margin", "2", "--horizon", "40", "--no-feed", "--quiet"]))
    assert got["tilt_margin"] == 2.0 and isinstance(got["tilt_margin"], float)
    assert got["horizon"] == 40 and got["feed"] is False and got["quiet"] is True
    with pytest.raises(ValueError, match=r"--horizon must be an integer, got 'x'"):
        p.parse_args(["--horizon", "x"])
    with pytest.raises(ValueError, match=r"--tilt-margin must be a number, got 'two'"):
        p.parse_args(["--tilt-margin", "two"])
    with pytest.raises(ValueError, match=r"invalid choice: 'ball'"):
        p.parse_args(["--shape", "ball"])
    assert "DEG" in p.format_help()


def test_reference_rows_state_each_declaration():
    rows = S.reference_rows(S.declared(Toy))
    assert len(rows) == 6
    row = rows[3]
    assert row == {
        "option": "--tilt-margin",
        "keyword": "tilt_margin",
        "toml": "toy.margin",
        "type": "float",
        "unit": "deg",
        "range": "",
        "default": "0.0",
        "applies": "all",
        "doc": "a margin",
    }
    assert rows[1]["applies"] == "controller mpc; constraint pyramid"
    assert rows[2]["range"] == "pyramid, cone"  # a choice's range: its choices


# ------------------------------------------------------------------ the structured error
def test_config_error_carries_its_field_and_is_named_at_the_edge():
    e = ConfigError("must be in [3, 64], got 2", field="facets", owner="mpc", value=2)
    assert str(e) == "facets must be in [3, 64], got 2"
    assert (e.field, e.owner, e.value) == ("facets", "mpc", 2)
    n = e.named("--facets")
    assert str(n) == "--facets must be in [3, 64], got 2"
    assert (n.field, n.owner, n.value, n.detail) == ("facets", "mpc", 2, e.detail)
    assert isinstance(n, ConfigError) and isinstance(n, ValueError)
    plain = ConfigError("give either a scenario name or --config, not both")
    assert plain.field is None and plain.named("x") is plain
    back = pickle.loads(pickle.dumps(n))  # a study's worker sends errors to the parent
    assert str(back) == str(n) and (back.field, back.owner) == ("facets", "mpc")


def test_reworded_names_a_declared_field_in_each_callers_words():
    with pytest.raises(ConfigError) as info:
        MPCConfig(tilt_margin_deg=-1.0)
    e = info.value
    assert (e.field, e.owner) == ("tilt_margin_deg", "mpc")
    assert str(e) == "tilt_margin_deg must be in [0, phi_max) = [0, 10) deg, got -1.0"
    d = S.declared(MPCConfig)
    words = {c: str(S.reworded(e, d, c)) for c in ("cli", "python", "file")}
    assert words == {
        "cli": "--tilt-margin must be in [0, phi_max) = [0, 10) deg, got -1.0",
        "python": "tilt_margin must be in [0, phi_max) = [0, 10) deg, got -1.0",
        "file": "mpc.tilt_margin_deg must be in [0, phi_max) = [0, 10) deg, got -1.0",
    }
    # another owner's field of the same name is not this one
    assert S.reworded(e, S.declared(VehicleConfig), "cli") is e


@pytest.mark.parametrize(
    ("kwargs", "file_words"),
    [
        ({"mu": (1.0, -1.0, 1.0)}, "mpc.mu[1] must be >= 0, got -1.0"),
        ({"rho": (1.0, 1.0, math.nan)}, "mpc.rho[2] must be a finite number, got nan"),
        ({"phi_max": 2.0}, "mpc.phi_max_deg must be in [0, 90) deg, got 114.592 deg (2.0 rad)"),
        ({"N": 5.5}, "mpc.N must be an integer, got 5.5"),
        ({"N": 5, "M": 10}, "mpc.N (prediction horizon) must be >= M = 10, got 5"),
        ({"facets": 2}, "mpc.facets must be in [3, 64], got 2"),
        ({"ts": "0.05"}, "mpc.ts must be a finite number, got '0.05'"),
    ],
)
def test_every_mpc_field_error_is_structured(kwargs, file_words):
    with pytest.raises(ConfigError) as info:
        MPCConfig(**kwargs)
    assert info.value.owner == "mpc"
    assert str(S.reworded(info.value, S.declared(MPCConfig), "file")) == file_words
    # the plain message (the Python class used alone) names the field itself
    assert str(info.value) == file_words.replace("mpc.phi_max_deg", "phi_max").removeprefix("mpc.")


def test_an_error_about_no_one_field_is_left_as_it_is():
    with pytest.raises(ConfigError) as info:
        MPCConfig(mass=2.0)  # the hover thrust outside the set: no one field's fault
    assert info.value.field is None
    assert S.reworded(info.value, S.declared(MPCConfig), "cli") is info.value


# ------------------------------------------------------------------ the project's owners
OWNERS = (VehicleConfig, MPCConfig, AvoidConfig)


def test_the_project_declares_each_setting_once_with_its_default():
    d = S.declared(*OWNERS)
    keys = [s.key for s in d]
    assert len(keys) == len(set(keys))
    options = [S.option_of(s) for s in d if S.option_of(s)]
    assert len(options) == len(set(options))
    paths = [S.toml_path(s) for s in d if S.toml_path(s)]
    assert len(paths) == len(set(paths))
    for cls in OWNERS:  # the declared default is the instance's value of a default owner
        inst = cls()
        for s in S.declared(cls):
            assert getattr(inst, s.name) == s.default or s.name == "inertia_scale"
            assert s.spec.doc and s.spec.doc == s.spec.doc.strip()
    assert VehicleConfig().inertia_scale == (1.0, 1.0, 1.0)  # the one normalised on the way


def test_the_mpc_settings_apply_to_the_mpc_and_facets_not_to_the_cone():
    m = {s.name: s for s in S.declared(MPCConfig)}
    for name in ("N", "M", "constraint", "facets", "tilt_margin_deg", "mu", "rho"):
        assert not S.applies(m[name], "px4", "pyramid"), name
        assert S.applies(m[name], "mpc", "pyramid"), name
    for name in ("ts", "mass", "g", "phi_max", "f_min", "f_max"):  # PX4 reads them too
        assert S.applies(m[name], "px4", "pyramid"), name
    assert not S.applies(m["facets"], "mpc", "cone")
    assert S.applies(m["tilt_margin_deg"], "mpc", "cone")


# ------------------------------------------------------------------ the run's settings, end to end
def _other_value(s: S.Setting):
    """A valid value of a run option other than its default (from its declaration)."""
    if s.spec.kind == "choice":
        return [c for c in s.spec.choices if c != s.default][-1]  # cone: any pulse holds it
    if s.spec.kind in ("int", "float"):
        return s.default + 1
    raise AssertionError(s.key)


def _mpc_options():
    from quadmpc.sim.run.settings import run_settings

    return [
        s
        for s in S.run_options(run_settings())
        if s.spec.controllers is not None
        and "mpc" in s.spec.controllers
        and s.spec.kind in ("int", "float", "choice")
    ]


def test_every_mpc_option_is_refused_with_another_controller():
    """The one applicability rule, for every option the declarations give to the MPC alone:
    quadmpc.run refuses it with PX4's controller, naming its keyword (nothing is run)."""
    import quadmpc

    options = _mpc_options()
    assert {S.keyword_of(s) for s in options} >= {"N", "M", "facets", "tilt_margin", "solver"}
    for s in options:
        kw = S.keyword_of(s)
        with pytest.raises(ConfigError, match=rf"^{kw} does not apply to controller px4 "):
            quadmpc.run("pulse", controller="px4", **{kw: _other_value(s)})


def test_the_keyword_the_file_key_and_the_option_set_the_same_field():
    """Each MPC option given as quadmpc.run's keyword, as its TOML key in a scenario table and
    as its command-line option resolves to the same value of the same field."""
    from quadmpc import _api
    from quadmpc.sim.cli import _parser
    from quadmpc.sim.cli.run import plan_run

    for s in _mpc_options():
        if s.key == "run.solver":
            continue  # the solver is RunSettings', checked below
        v = _other_value(s)
        by_kw = _api.resolve_one("pulse", {S.keyword_of(s): v, "mode": "ideal"})[0]
        table = {"base": "pulse", "mpc": {S.toml_path(s).split(".", 1)[1]: v}}
        by_file = _api.resolve_one(table, {"mode": "ideal"})[0]
        args = _parser().parse_args(["run", "pulse", S.option_of(s), str(v)])
        by_cli = plan_run(args).scenarios[0]
        got = {getattr(x.mpc, s.name) for x in (by_kw, by_file, by_cli)}
        assert got == {v}, (s.key, got)
    solver = {x.key: x for x in _mpc_options()}["run.solver"]
    args = _parser().parse_args(["run", "pulse", "--solver", _other_value(solver)])
    assert plan_run(args).settings.solver == _other_value(solver)


# ------------------------------------------------------------------ [attitude]: AttitudeGains
def test_the_attitude_table_is_the_declaration_of_attitude_gains():
    """[attitude]'s keys are AttitudeGains' declarations: the reader accepts each declared key
    (and sets that field), refuses any other naming the declared ones, and an error names the
    field in the caller's words (wn[0] from Python, attitude.wn[0] in a file)."""
    from quadmpc.attitude.control import AttitudeGains
    from quadmpc.sim.run import config_file as cf

    d = S.declared(AttitudeGains)
    assert [S.toml_path(s) for s in d] == [
        "attitude.wn",
        "attitude.zeta",
        "attitude.gyro_compensation",
    ]
    other = {"wn": [20.0, 21.0, 9.0], "zeta": [0.9, 0.8, 0.7], "gyro_compensation": False}
    for s in d:
        key = S.toml_path(s).split(".", 1)[1]
        _, over = cf.from_dict({"base": "pulse", "attitude": {key: other[key]}}, "t", "t")
        got = getattr(over["gains"], s.name)
        assert got == (tuple(other[key]) if isinstance(other[key], list) else other[key])
    with pytest.raises(ConfigError) as info:
        cf.from_dict({"base": "pulse", "attitude": {"wn_z": 3.0}}, "t", "t")
    assert str(info.value).endswith("allowed keys: gyro_compensation, wn, zeta")
    with pytest.raises(ConfigError) as py:
        AttitudeGains(wn=(25.0, 0.0, 10.0))
    assert (py.value.field, py.value.owner, py.value.index) == ("wn", "attitude", "[1]")
    assert str(py.value) == "wn[1] must be finite and > 0 rad/s, got 0.0"
    with pytest.raises(ConfigError) as file:
        cf.from_dict({"base": "pulse", "attitude": {"wn": [25.0, 0.0, 10.0]}}, "t", "t")
    assert str(file.value) == "attitude.wn[1] must be finite and > 0 rad/s, got 0.0"
    rows = {r["toml"]: r for r in S.reference_rows(d)}
    assert (
        rows["attitude.wn"]["unit"] == "rad/s" and rows["attitude.zeta"]["range"] == "(0, 10] each"
    )


# ------------------------------------------------------------------ [[wind.gust]]: Gust
def test_a_gust_table_is_the_declaration_of_gust_and_its_error_is_named_at_the_edge():
    """[[wind.gust]]'s keys are Gust's declarations (each required: none has a default), the
    [wind] key gust is WindConfig's field gusts; a gust's error carries both fields (the
    list's entry and the gust's own), named by Python (wind.gusts[0]: wind.gusts.duration) and
    by the file (wind.gust[0]: wind.gust.duration) from the structured error."""
    from quadmpc.sim.conditions.wind import Gust, WindConfig
    from quadmpc.sim.run import config_file as cf

    d = S.declared(WindConfig, Gust)
    gust = [s for s in d if s.owner == "wind.gust"]
    assert [S.toml_path(s) for s in gust] == [
        "wind.gust.t_start",
        "wind.gust.duration",
        "wind.gust.amplitude",
    ]
    assert all(s.default is dataclasses.MISSING for s in gust)
    assert S.by_toml(d)["wind.gust"].name == "gusts"
    table = {"t_start": 0.5, "duration": 1.0, "amplitude": [0.0, 1.0, 0.0]}
    sc, _ = cf.from_dict({"base": "pulse", "wind": {"gust": [table]}}, "t", "t")
    assert sc.conditions.wind.gusts == (Gust(0.5, 1.0, (0.0, 1.0, 0.0)),)
    for s in gust:  # each declared key is required, and the message lists them all
        partial = {k: v for k, v in table.items() if k != s.name}
        with pytest.raises(
            ConfigError, match=rf"needs t_start, duration and amplitude; missing: {s.name}$"
        ):
            cf.from_dict({"base": "pulse", "wind": {"gust": [partial]}}, "t", "t")
    bad = {"t_start": 0.5, "duration": -1.0, "amplitude": (0.0, 1.0, 0.0)}
    with pytest.raises(ConfigError) as py:
        WindConfig(gusts=(bad,))
    e = py.value
    assert (e.field, e.owner, e.index) == ("gusts", "wind", "[0]")
    assert (e.inner.field, e.inner.owner) == ("duration", "wind.gust")
    assert str(e) == "wind.gusts[0]: wind.gusts.duration must be > 0 [s], got -1.0"
    assert str(S.reworded(e, d, "file")) == (
        "wind.gust[0]: wind.gust.duration must be > 0 [s], got -1.0"
    )
    with pytest.raises(ConfigError) as file:
        cf.from_dict(
            {"base": "pulse", "wind": {"gust": [bad | {"amplitude": [0, 0, 101]}]}}, "t", "t"
        )
    assert str(file.value) == ("wind.gust[0]: wind.gust.duration must be > 0 [s], got -1.0")
    with pytest.raises(ConfigError) as amp:
        cf.from_dict(
            {"base": "pulse", "wind": {"gust": [table | {"amplitude": [0, 0, 101]}]}}, "t", "t"
        )
    assert str(amp.value) == (
        "wind.gust[0]: wind.gust.amplitude must be within +-100 m/s, got (0.0, 0.0, 101.0)"
    )
    assert pickle.loads(pickle.dumps(e)).inner.field == "duration"  # a study's worker sends it


# ------------------------------------------------------------------ a check and a path
def test_a_declared_check_is_applied_as_the_command_line_reads_the_text():
    def at_least_two(v):
        if isinstance(v, bool) or not isinstance(v, int) or v < 2:
            raise ConfigError(f"must be an integer >= 2, got {v!r}", field="workers", owner="job")
        return v

    @S.owner("job")
    @dataclasses.dataclass(frozen=True)
    class Job:
        workers: int | None = S.declare(
            None, doc="w", kind="int", option="workers", check=at_least_two
        )
        out: object = S.declare(None, doc="o", kind="path", option="out")

    class Quiet(argparse.ArgumentParser):
        def error(self, message):
            raise ValueError(message)

    p = Quiet()
    S.add_arguments(p, S.declared(Job))
    got = p.parse_args(["--workers", "3", "--out", "a/b"])
    assert got.workers == 3 and got.out == __import__("pathlib").Path("a/b")
    with pytest.raises(ValueError, match=r"--workers must be an integer >= 2, got 1$"):
        p.parse_args(["--workers", "1"])
    with pytest.raises(ValueError, match=r"--workers must be an integer >= 2, got 'x'$"):
        p.parse_args(["--workers", "x"])  # the text that is no integer, refused by the check


# ------------------------------------------------------------------ the study's options
def _study_parser():
    from quadmpc.sim.cli import _parser

    return _parser()


def test_the_study_option_and_the_keyword_set_the_same_field():
    """Each of StudyOptions' declarations is one option of `quadmpc study` and one keyword of
    quadmpc.study; given either way, the same value reaches the same field."""
    import inspect
    from pathlib import Path

    import quadmpc
    from quadmpc.sim.studies.options import StudyOptions

    d = S.declared(StudyOptions)
    assert {S.keyword_of(s) for s in d} == {
        "out", "engine", "jobs", "address", "resume", "keep_runs", "record", "run_timeout"
    }  # fmt: skip
    params = inspect.signature(quadmpc.study).parameters
    assert set(params) - {"study"} == set(S.by_keyword(d))
    for s in d:  # the keyword's default is the declaration's
        assert params[S.keyword_of(s)].default == s.default, s.name
    other = {
        "out": Path("o"),
        "engine": "serial",
        "jobs": 3,
        "address": None,
        "resume": True,
        "keep_runs": True,
        "record": True,
        "run_timeout": 5.0,
    }
    argv = ["study", "facets"]
    for s in d:
        v = other[s.name]
        if v is True:
            argv.append(S.option_of(s))
        elif v is not None:
            argv += [S.option_of(s), str(v)]
    by_cli = StudyOptions.given(vars(_study_parser().parse_args(argv)))
    by_kw = StudyOptions(**{S.keyword_of(s): other[s.name] for s in d})
    assert by_cli == by_kw
    assert [getattr(by_cli, s.name) for s in d] == [other[s.name] for s in d]
    ray = StudyOptions.given(
        vars(_study_parser().parse_args(["study", "x", "--engine", "ray", "--address", "auto"]))
    )
    assert (ray.engine, ray.address) == ("ray", "auto")


@pytest.mark.parametrize(
    ("argv", "kwargs", "cli", "python"),
    [
        (["--jobs", "0"], {"jobs": 0}, "--jobs must be >= 1, got 0", "jobs must be >= 1, got 0"),
        (
            ["--address", "auto"],
            {"address": "auto"},
            "--address is for --engine ray",
            "address is for --engine ray",
        ),
        (
            ["--run-timeout", "0"],
            {"run_timeout": 0},
            "--run-timeout: must be a number of seconds in (0, 86400], got '0'",
            "run_timeout must be a number of seconds in (0, 86400], got 0",
        ),
    ],
)
def test_a_study_option_error_names_the_option_or_the_keyword(
    tmp_path, capsys, argv, kwargs, cli, python
):
    """The same declared check refuses the value from both callers, each naming the field in
    its words (--jobs on the command line, jobs from Python); nothing is written."""
    import quadmpc
    from quadmpc.sim.cli import main

    with pytest.raises(ConfigError) as py:
        quadmpc.study("facets", tmp_path / "py", **kwargs)
    assert str(py.value) == python and py.value.owner == "study"
    try:
        rc = main(["study", "facets", "--out", str(tmp_path / "cli"), *argv])
    except SystemExit as exc:  # refused as argparse reads the text
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err
    assert cli in err and err.count("\n") == 1, err
    assert not (tmp_path / "py").exists() and not (tmp_path / "cli").exists()


# ------------------------------------------------------------------ the conditions' validators
@pytest.mark.parametrize(
    ("make", "field", "index", "text"),
    [
        (lambda: _wind(sigma=(1.0, -0.5, 1.0)), "sigma", "[1]", "wind.sigma[1] must be >= 0"),
        (lambda: _wind(mean=3.0), "mean", "", "wind.mean must be 3 finite numbers"),
        (lambda: _wind(mean=(1.0, math.inf, 0.0)), "mean", "[1]", "wind.mean[1] must be a fin"),
        (lambda: _wind(mean=(200.0, 0, 0)), "mean", "", "wind.mean must be within +-100 m/s"),
        (lambda: _wind(seed=-1), "seed", "", "wind.seed must be an integer >= 0"),
        (lambda: _wind(reference_speed_mps=0.0), "reference_speed_mps", "", "wind.reference_"),
        (lambda: VehicleConfig(com_offset_m=(0, 0)), "com_offset_m", "", "vehicle.com_offset_m"),
    ],
)
def test_the_conditions_validators_carry_their_field(make, field, index, text):
    """The conditions' shared validators (quadmpc.sim.conditions: vec3, nonnegative, positive,
    at_most, seed_value) raise an error about the field their name gives (owner, field, entry),
    whose words are the file's (a condition's name is its TOML path): the edge names it from the
    declaration, not from the text."""
    from quadmpc.sim.conditions.wind import WindConfig

    with pytest.raises(ConfigError) as info:
        make()
    e = info.value
    assert (e.field, e.index) == (field, index) and str(e).startswith(text)
    owner = text.split(".", 1)[0]
    assert e.owner == owner
    d = S.declared(WindConfig, VehicleConfig)
    assert S.setting_of(e, d) is not None
    assert str(S.reworded(e, d, "file")) == str(e)  # the file's words: its TOML path


def _wind(**kw):
    from quadmpc.sim.conditions.wind import WindConfig

    return WindConfig(**kw)


def test_the_studys_store_errors_name_their_option_or_keyword(tmp_path, capsys):
    """An error the study's store raises about --resume carries the declared field (resume,
    owner study): the command line says --resume, quadmpc.study says resume."""
    import quadmpc
    from quadmpc.sim.cli import main

    folder = tmp_path / "out" / "facets"
    folder.mkdir(parents=True)
    (folder / "study.json").write_text("{not json")
    (folder / "runs.parquet").write_bytes(b"")  # a study computed there: resume reads its json
    with pytest.raises(ConfigError) as py:
        quadmpc.study("facets", tmp_path / "out", resume=True)
    assert (py.value.field, py.value.owner) == ("resume", "study")
    assert str(py.value).startswith("resume: cannot read ")
    assert main(["study", "facets", "--out", str(tmp_path / "out"), "--resume"]) == 2
    assert "--resume: cannot read " in capsys.readouterr().err
    assert (folder / "study.json").read_text() == "{not json"  # nothing was changed
