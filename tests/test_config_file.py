"""The scenario reader (audit items 17-19): a [reference] table without ``shape`` extends the
base scenario's reference, a heading list has one value per point, messages name the file's key.
"""

import csv
import re

import pytest

from quadmpc.mpc.errors import ConfigError
from quadmpc.sim.cli import main
from quadmpc.sim.run import scenarios
from quadmpc.sim.run.config_file import from_dict
from quadmpc.sim.run.scenarios import Heading, Pulse, Steps, Waypoints


def _load(d):
    return from_dict(d, "test.toml", "test")[0]


def test_a_heading_on_a_paper_scenario_keeps_its_reference():
    """``base = "pulse"`` with only ``[reference] yaw_deg = 30``: the pulse, turned by 30 deg."""
    sc = _load({"base": "pulse", "reference": {"yaw_deg": 30}})
    assert sc.reference == scenarios.pulse().reference
    assert sc.heading == Heading((30.0,))
    ab = _load({"base": "abrupt", "reference": {"yaw_deg": [0, 90, 180, 270]}})
    assert ab.reference == scenarios.abrupt().reference  # the four steps, each with a heading
    assert ab.heading.yaw_deg == (0.0, 90.0, 180.0, 270.0)
    assert ab.heading.times == tuple(t for t, _ in scenarios.abrupt().reference.steps)
    assert ab.heading.interpolate is False


def test_a_reference_table_without_shape_overrides_only_the_keys_it_gives():
    sc = _load({"base": "pulse", "reference": {"amplitude": 2.0, "axis": "y"}})
    assert sc.reference == Pulse(amplitude=2.0, axis="y")  # t_on, t_off, base: the pulse's
    assert sc.heading is None
    sp = _load({"base": "spiral", "reference": {"radius": 3.0}})
    assert sp.reference.params() == {**scenarios.spiral().reference.params(), "radius": 3.0}


def test_a_reference_table_with_shape_replaces_the_base_reference():
    sc = _load({"base": "pulse", "reference": {"shape": "pulse", "t_on": 2.0}})
    assert sc.reference == Pulse(t_on=2.0)
    pts = [{"t": 0.0, "position": [0, 0, 1]}, {"t": 1.0, "position": [1, 0, 1]}]
    wp = _load({"base": "abrupt", "reference": {"shape": "waypoints", "waypoints": pts}})
    assert wp.reference == Waypoints(((0.0, (0.0, 0.0, 1.0)), (1.0, (1.0, 0.0, 1.0))))


@pytest.mark.parametrize(
    ("d", "match"),
    [
        # item 18: a key the base's shape does not have, named with the shape it extends
        ({"base": "pulse", "reference": {"radius": 2.0}}, r"\[reference\] \(pulse\): unknown key"),
        # no base: nothing to extend
        ({"duration": 2.0, "reference": {"yaw_deg": 30}}, "reference.shape is needed"),
        # item 19: one heading per point, also a list of one for two points
        (
            {
                "duration": 2.0,
                "reference": {
                    "shape": "waypoints",
                    "waypoints": [
                        {"t": 0, "position": [0, 0, 1]},
                        {"t": 1, "position": [1, 0, 1]},
                    ],
                    "yaw_deg": [0],
                },
            },
            r"reference.yaw_deg: a list needs one value per step or waypoint, 2 here, got 1",
        ),
        (
            {"base": "abrupt", "reference": {"yaw_deg": [0, 90, 180]}},
            r"reference.yaw_deg: a list needs one value per step or waypoint, 4 here, got 3",
        ),
        # item 17: a gust table without a key names the key, not Gust.__init__
        (
            {
                "base": "pulse",
                "wind": {"mean": [1, 0, 0], "gust": [{"t_start": 0.5, "duration": 1.0}]},
            },
            r"^wind.gust\[0\] needs t_start, duration and amplitude; missing: amplitude$",
        ),
        (
            {"base": "pulse", "wind": {"gust": [{"t_start": 0.5, "amplitude": [0, 1, 0]}, {}]}},
            r"^wind.gust\[0\] needs t_start, duration and amplitude; missing: duration$",
        ),
    ],
)
def test_reader_messages_name_the_key(d, match):
    with pytest.raises(ConfigError, match=match):
        _load(d)


def test_a_heading_list_matches_the_points_in_python_too():
    with pytest.raises(ConfigError, match="one value per step or waypoint, 2 here, got 1"):
        Heading((0.0,), (0.0, 1.0))
    assert Heading((10.0,), (0.0,)).yaw_deg == (10.0,)  # one point, one value
    steps = Steps(((0.0, (0, 0, 1)), (1.0, (1, 0, 1))))
    assert _load(
        {"duration": 2.0, "reference": {"shape": "steps", **steps.params(), "yaw_deg": [5, 6]}}
    ).heading == Heading((5.0, 6.0), (0.0, 1.0))


def test_heading_on_the_pulse_from_the_command_line(tmp_path, capsys):
    """The user's path: the file of the audit, run; the pulse is flown with the heading."""
    p = tmp_path / "turned.toml"
    p.write_text('base = "pulse"\nduration = 2.0\n[reference]\nyaw_deg = 30\n')
    out = tmp_path / "o"
    assert main(["run", "--config", str(p), "--out", str(out)]) == 0, capsys.readouterr().err
    with (out / "turned-full" / "timeseries.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert {float(r["yaw_ref_deg"]) for r in rows} == {30.0}
    x_ref = [float(r["x_ref"]) for r in rows]
    pulse = Pulse()([float(r["t"]) for r in rows])[:, 0]
    assert x_ref == list(pulse)  # the paper's pulse: 0 before 1 s, 1 m after
    assert abs(float(rows[-1]["yaw_deg"]) - 30.0) < 5.0  # turning towards it


def test_gust_message_on_the_command_line_is_one_line(tmp_path, capsys):
    p = tmp_path / "g.toml"
    p.write_text(
        'base = "pulse"\nduration = 2.0\n[wind]\nmean = [1.0, 0, 0]\n'
        "[[wind.gust]]\nt_start = 0.5\nduration = 1.0\n"
    )
    assert main(["run", "--config", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "__init__" not in err
    assert re.search(r"wind.gust\[0\] needs .* missing: amplitude", err), err
    assert not (tmp_path / "o").exists()
