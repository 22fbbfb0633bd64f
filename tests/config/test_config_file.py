"""The scenario reader (audit items 17-19): a [reference] table without ``shape`` extends the
base scenario's reference, a heading list has one value per point, messages name the file's key.
"""

import csv
import re
import tomllib

import numpy as np
import pytest

from quadmpc.errors import ConfigError
from quadmpc.sim.cli import main
from quadmpc.sim.run import config_file, scenarios
from quadmpc.sim.run.config_file import from_dict
from quadmpc.sim.run.scenarios import Heading, Lissajous, MinSnap, Pulse, Steps, Waypoints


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


# ------------------------------------------------- the shapes of part 3: minsnap, lissajous, file
MS_POINTS = [
    {"t": 0, "position": [0, 0, 1]},
    {"t": 2, "position": [1, 0, 1]},
    {"t": 5, "position": [1, 1, 2]},
]


def _roundtrip(sc, folder=None):
    """The scenario as config.toml writes it, read back."""
    text = config_file.dump(sc, config_file.make_settings({}), sc.name)
    return config_file.from_dict(tomllib.loads(text), "config.toml", "config", folder)[0]


def test_minsnap_reads_its_waypoints_and_a_heading_per_waypoint():
    sc = _load(
        {
            "duration": 6.0,
            "reference": {"shape": "minsnap", "waypoints": MS_POINTS, "yaw_deg": [0, 90, 30]},
        }
    )
    assert sc.reference == MinSnap(((0.0, (0, 0, 1)), (2.0, (1, 0, 1)), (5.0, (1, 1, 2))))
    assert sc.heading == Heading((0.0, 90.0, 30.0), (0.0, 2.0, 5.0), interpolate=True)
    np.testing.assert_allclose(np.degrees(sc.heading(np.array([1.0, 3.5]))), [45.0, 60.0])
    again = _roundtrip(sc)
    assert again.reference == sc.reference and again.heading == sc.heading


def test_lissajous_reads_its_vectors_and_defaults_to_the_figure_eight():
    sc = _load({"duration": 4.0, "reference": {"shape": "lissajous"}})
    assert sc.reference == Lissajous()
    assert sc.reference.params() == {
        "amplitude": [1.0, 1.0, 0.0],
        "frequency": [0.1, 0.2, 0.0],
        "phase": [0.0, 0.0, 0.0],
        "center": [0.0, 0.0, 1.0],
    }
    table = {"shape": "lissajous", "amplitude": [2, 1, 0.5], "frequency": [0.2, 0.1, 0.3]}
    sc = _load({"duration": 4.0, "reference": table | {"phase": [0, 1.5, 0], "yaw_deg": 20}})
    assert sc.reference == Lissajous((2.0, 1.0, 0.5), (0.2, 0.1, 0.3), (0.0, 1.5, 0.0))
    assert _roundtrip(sc).reference == sc.reference and _roundtrip(sc).heading == sc.heading


@pytest.mark.parametrize(
    ("ref", "match"),
    [
        (
            {"shape": "lissajous", "frequency": [0.1, 9, 0]},
            r"^reference.frequency\[1\] must be in \[0, 5\] Hz, got 9$",
        ),
        ({"shape": "lissajous", "radius": 2}, r"\[reference\] \(lissajous\): unknown key 'radius'"),
        ({"shape": "minsnap", "points": MS_POINTS}, r"\[reference\] \(minsnap\): unknown key"),
        ({"shape": "minsnap", "waypoints": MS_POINTS, "yaw_deg": [0, 1]}, "one value per"),
        ({"shape": "file"}, r'reference.path is needed with shape = "file"'),
        ({"shape": "file", "path": 3}, "reference.path must be a file path"),
        ({"shape": "file", "path": "f.csv", "rate": 3}, r"\(file\): unknown key 'rate'"),
        ({"shape": "lissajous", "yaw_deg": [0, 1]}, "a list needs a steps, waypoints or minsnap"),
    ],
)
def test_new_shapes_name_the_key_in_errors(ref, match):
    with pytest.raises(ConfigError, match=match):
        _load({"duration": 4.0, "reference": ref})


def test_a_bad_lissajous_frequency_on_the_command_line(tmp_path, capsys):
    p = tmp_path / "l.toml"
    p.write_text('duration = 2.0\n[reference]\nshape = "lissajous"\nfrequency = [0.1, 0.2, 50]\n')
    assert main(["run", "--config", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err == "quadmpc: error: reference.frequency[2] must be in [0, 5] Hz, got 50\n"
    assert not (tmp_path / "o").exists()


def _flight(folder, yaw=True):
    t = np.arange(0.0, 3.01, 0.1)
    lines = ["t,x,y,z" + (",yaw_deg" if yaw else "")]
    lines += [f"{v!r},{v / 3!r},0.0,1.0" + (f",{10 * v!r}" if yaw else "") for v in t.tolist()]
    (folder / "flight.csv").write_text("\n".join(lines) + "\n")


def test_a_file_path_is_relative_to_the_scenario_file_not_the_working_folder(tmp_path, monkeypatch):
    (tmp_path / "scn").mkdir()
    _flight(tmp_path / "scn")
    scn = tmp_path / "scn" / "f.toml"
    scn.write_text('duration = 2.0\n[reference]\nshape = "file"\npath = "flight.csv"\n')
    monkeypatch.chdir(tmp_path)  # where a path taken from the working folder would not be found
    sc, _ = config_file.load(scn)
    assert sc.reference.path == str((tmp_path / "scn" / "flight.csv").resolve())
    np.testing.assert_allclose(sc.reference(np.array([1.5]))[0], [0.5, 0.0, 1.0])
    # the yaw column is the heading; config.toml does not copy it (it names the file)
    np.testing.assert_allclose(np.degrees(sc.heading(np.array([0.05, 2.5]))), [0.5, 25.0])
    text = config_file.dump(sc, config_file.make_settings({}), sc.name)
    table = tomllib.loads(text)
    assert table["reference"] == {
        "shape": "file",
        "path": str((tmp_path / "scn" / "flight.csv").resolve()),
        "smoothing_m": 0.0,
    }
    again = _roundtrip(sc)
    assert again.reference == sc.reference and again.heading == sc.heading


def test_a_constant_heading_on_a_file_without_yaw_is_kept(tmp_path):
    _flight(tmp_path, yaw=False)
    d = {"duration": 2.0, "reference": {"shape": "file", "path": "flight.csv", "yaw_deg": 15}}
    sc = config_file.from_dict(d, "f.toml", "f", tmp_path)[0]
    assert sc.heading == Heading((15.0,))
    assert _roundtrip(sc).heading == Heading((15.0,))
    d["reference"]["smoothing_m"] = 20.0
    with pytest.raises(ConfigError, match=r"reference.smoothing_m must be in \[0, 10\] m"):
        config_file.from_dict(d, "f.toml", "f", tmp_path)


@pytest.mark.parametrize("deg", [0.0, 10.0, 12.0, 12.5, 30.0, 1e-7, 89.99999, 45.123456789012345])
def test_phi_max_deg_is_written_so_that_it_reads_back_to_the_same_radians(deg):
    """config.toml's ``phi_max_deg`` goes back through ``math.radians`` on reading: the written
    number must give the very float the run used (degrees(radians(12)) = 12.000000000000002
    does not), so that a run's config.toml reruns it bit for bit."""
    import math

    from quadmpc.sim.run.config_file import degrees_exact

    rad = math.radians(deg)
    assert math.radians(degrees_exact(rad)) == rad
    assert len(repr(degrees_exact(rad))) <= len(repr(math.degrees(rad)))
