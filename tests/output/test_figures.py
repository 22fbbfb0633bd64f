"""Figures (sim.figures) and report.md (sim.report), from short runs of the paper's scenarios."""

from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from quadmpc.sim.output.figures import (
    DPI,
    FIGSIZE,
    PAPER_FIGURES,
    RUN_FIGURES,
    SWEEP_N,
    ZOOM_S,
    envelope,
    events,
    paper_figure,
    paper_figures,
    paper_runs,
    run_figures,
    tilt_components_deg,
)
from quadmpc.sim.output.report import COLUMNS, STEP_COLUMNS, STEPS_CELL, write_report
from quadmpc.sim.run import scenarios
from quadmpc.sim.run.cascade import RunResult, RunSettings, run
from quadmpc.sim.run.metrics import compute
from quadmpc.sim.run.scenarios import ForceStep, Steps, Waypoints

# make test, not make test-fast: closed-loop runs of whole scenarios
pytestmark = pytest.mark.slow

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
SHORT = 3.0  # [s] of simulated time per run


def _short_abrupt() -> scenarios.Scenario:
    """The abrupt run compressed to 4 s: steps at 1, 2 and 3 s, +4 N along z from 2.5 s."""
    return replace(
        scenarios.abrupt(),
        duration=4.0,
        reference=Steps(
            (
                (0.0, (0.0, 0.0, 3.0)),
                (1.0, (0.5, 0.0, 3.0)),
                (2.0, (0.5, 0.5, 3.0)),
                (3.0, (0.0, 0.0, 2.5)),
            )
        ),
        disturbances=(ForceStep(2.5, (0.0, 0.0, 4.0)),),
    )


@pytest.fixture(scope="module")
def runs() -> dict[str, RunResult]:
    """Every run the paper figures draw, shortened, keyed by RunResult.name."""
    pulses = {
        (sc.mpc.N, sc.mpc.M): sc for name in ("sweep-N", "sweep-M") for sc in scenarios.sweep(name)
    }
    plan = [
        (replace(sc, duration=SHORT), RunSettings(mode=mode))
        for sc in pulses.values()
        for mode in ("ideal", "full")
    ]
    spiral = replace(scenarios.spiral(), duration=SHORT, settle_time=1.0)
    plan += [(spiral, RunSettings(mode="full")), (spiral, RunSettings(mode="full", preview=True))]
    plan += [(_short_abrupt(), RunSettings(mode=mode)) for mode in ("ideal", "full")]
    out = {}
    for sc, st in plan:
        r = run(sc, st)
        out[r.name] = r
    return out


@pytest.fixture(scope="module")
def written(runs, tmp_path_factory) -> tuple[Path, dict[str, Path]]:
    out = tmp_path_factory.mktemp("report")
    return out, paper_figures(runs, out / "figures")


def _expected_shape(key: str) -> tuple[int, int]:
    w, h = FIGSIZE[key]
    return round(h * DPI), round(w * DPI)


def _check_png(path: Path, key: str) -> np.ndarray:
    assert path.is_file()
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    img = imread(path)
    assert img.shape[:2] == _expected_shape(key)
    assert img.shape[2] in (3, 4)
    assert img[..., :3].std() > 0.05  # not a blank canvas
    return img


def _red_pixels(img: np.ndarray) -> int:
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(((r > 0.95) & (g < 0.1) & (b < 0.1)).sum())


def test_the_fixture_has_every_run_the_paper_figures_draw(runs):
    for key in PAPER_FIGURES:
        assert set(paper_runs(key)) <= set(runs), key


def test_paper_figures_are_valid_pngs_of_the_expected_size(written):
    out, figs = written
    assert list(figs) == list(PAPER_FIGURES)
    for key, path in figs.items():
        assert path == out / "figures" / f"{key}.png"
        _check_png(path, key)


def test_limit_lines_are_drawn_in_red(written):
    _, figs = written
    for key in ("fig7", "fig9"):
        assert _red_pixels(imread(figs[key])) > 2000, key  # phi_max, f_min, f_max lines
    assert _red_pixels(imread(figs["fig6a"])) < 50  # no limits there


def test_figures_render_to_the_same_bytes_twice(runs, written, tmp_path):
    again = paper_figures({n: runs[n] for n in paper_runs("fig8")}, tmp_path)
    assert list(again) == ["fig8", "fig9"]
    for key, path in again.items():
        assert path.read_bytes() == written[1][key].read_bytes(), key


def test_missing_runs_skip_their_figures(runs, tmp_path):
    assert paper_figures({}, tmp_path / "none") == {}
    assert not (tmp_path / "none").exists() or not any((tmp_path / "none").iterdir())

    pulses = {n: r for n, r in runs.items() if n.startswith("pulse")}
    figs = paper_figures(pulses, tmp_path / "pulse")
    assert list(figs) == ["fig6a", "fig6b"]
    assert sorted(p.name for p in (tmp_path / "pulse").iterdir()) == ["fig6a.png", "fig6b.png"]

    figs = paper_figures({"abrupt-full": runs["abrupt-full"]}, tmp_path / "abrupt")
    assert list(figs) == ["fig8", "fig9"]
    for key, path in figs.items():
        _check_png(path, key)

    # only the full-mode N sweep: fig6a is drawn (ideal panel says "not run"), fig6b with N=70
    full_n = {n: runs[n] for n in paper_runs("fig6a") if n.endswith("-full")}
    figs = paper_figures(full_n, tmp_path / "full")
    assert list(figs) == ["fig6a", "fig6b"]


def test_unknown_paper_figure_is_named():
    with pytest.raises(KeyError, match="fig10"):
        paper_runs("fig10")


def test_run_figures_of_a_user_scenario(tmp_path):
    sc = scenarios.Scenario(
        name="square",
        duration=2.0,
        r0=(0.0, 0.0, 1.0),
        reference=Waypoints(((0.0, (0.0, 0.0, 1.0)), (1.0, (0.5, 0.0, 1.0)))),
        disturbances=(ForceStep(1.0, (0.5, 0.0, 0.0), t_end=1.5),),
        mpc=replace(scenarios.FAST_MPC, N=30),
    )
    res = run(sc, RunSettings(mode="full"))
    paths = run_figures(res, tmp_path / "square-full")
    assert [p.name for p in paths] == [f"{stem}.png" for stem in RUN_FIGURES]
    for stem, p in zip(RUN_FIGURES, paths, strict=True):
        assert p.parent == tmp_path / "square-full"
        _check_png(p, stem)
    assert _red_pixels(imread(paths[1])) > 1000  # constraints.png has the limits


def test_envelope_keeps_every_extreme_and_the_ends():
    rng = np.random.default_rng(0)
    t = np.arange(60001) * 1e-3
    y = np.cumsum(rng.normal(size=t.size))
    y[12345] = 1e3  # a one-sample spike must survive
    te, ye = envelope(t, y, buckets=500)
    assert ye.size <= 2 * 500 + 60001 // 500 + 2
    assert ye.max() == y.max() and ye.min() == y.min()
    assert te[0] == t[0] and te[-1] == t[-1]
    assert np.all(np.diff(te) > 0)
    assert np.array_equal(ye, np.interp(te, t, y))  # a subsequence of the samples
    ts, _ = envelope(t[:100], y[:100], buckets=500)
    assert ts.size == 100


def test_events_of_the_abrupt_run():
    assert events(scenarios.abrupt()) == [
        (10.0, "x step"),
        (20.0, "y step"),
        (30.0, "4 N along +z"),
        (40.0, "x, y, z step"),
    ]
    assert events(scenarios.pulse()) == [(1.0, "x pulse on"), (11.0, "x pulse off")]


# ---------------------------------------------------------------------------------------------
# report.md
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def rows(runs) -> list[dict]:
    return [dict(compute(r), name=name, folder=f"/somewhere/{name}") for name, r in runs.items()]


def _table(text: str, section: str = "## Metrics") -> tuple[list[str], list[list[str]]]:
    body = text.split(section + "\n", 1)[1].split("\n## ", 1)[0]
    lines = [ln for ln in body.splitlines() if ln.startswith("| ")]
    split = [[c.strip() for c in ln.strip().strip("|").split(" | ")] for ln in lines]
    head, sep, body = split[0], split[1], split[2:]
    assert set(sep) == {"---"}
    return head, body


def _pair(cell: str, sep: str) -> list[float]:
    return [float(v) for v in cell.split(sep)]


def test_report_table_has_one_row_per_run_with_its_numbers(rows, written):
    out, figs = written
    text = write_report(rows, figs, out).read_text()
    head, body = _table(text)
    assert head == list(COLUMNS)
    assert [r[0] for r in body] == [m["name"] for m in rows]
    col = {name: i for i, name in enumerate(head)}
    for m, cells in zip(rows, body, strict=True):
        assert len(cells) == len(head)

        def cell(name: str, cells: list[str] = cells) -> str:
            return cells[col[name]]

        assert float(cell("rms [cm]")) == pytest.approx(m["rms_error_settled_m"] * 100, abs=5e-3)
        if m["steps"]:  # the max error of a step command is the step itself: not shown
            assert cell("max [cm]") == STEPS_CELL
        else:
            assert float(cell("max [cm]")) == pytest.approx(
                m["max_error_settled_m"] * 100, abs=5e-3
            )
        assert float(cell("from t [s]")) == m["settle_time_s"]
        t_cmd, t_act, phi = _pair(cell("tilt cmd / real / phi_max [deg]"), " / ")
        assert t_cmd == pytest.approx(m["max_tilt_cmd_deg"], abs=5e-3)
        assert t_act == pytest.approx(m["max_tilt_act_deg"], abs=5e-3)
        assert phi == pytest.approx(m["phi_max_deg"], rel=1e-5)
        lo, hi = _pair(cell("f cmd [N]"), " to ")
        assert (lo, hi) == pytest.approx((m["min_f_cmd_N"], m["max_f_cmd_N"]), abs=5e-3)
        lo, hi = _pair(cell("f real [N]"), " to ")
        assert (lo, hi) == pytest.approx((m["min_f_act_N"], m["max_f_act_N"]), abs=5e-3)
        assert _pair(cell("[f_min, f_max] [N]").strip("[]"), ", ") == [m["f_min_N"], m["f_max_N"]]
        v_cmd, v_act = (int(v) for v in cell("violations cmd / real").split(" / "))
        assert (v_cmd, v_act) == (m["violations_cmd"]["count"], m["violations_act"]["count"])
        assert int(cell("solver failures")) == m["solver_failures"]
        assert float(cell("real-time factor")) == pytest.approx(m["real_time_factor"], abs=0.5)


def test_report_step_table_has_one_row_per_step_and_axis(rows, written):
    out, figs = written
    text = write_report(rows, figs, out).read_text()
    head, body = _table(text, "## Step responses")
    assert head == list(STEP_COLUMNS)
    expected = [(m["name"], st) for m in rows for st in m["steps"]]
    assert len(body) == len(expected) > 0
    # the shortened abrupt run steps x at 1 s, y at 2 s, all three at 3 s
    abrupt = [r for r in body if r[0] == "abrupt-ideal"]
    assert [(r[1], r[2], r[3]) for r in abrupt] == [
        ("1", "x", "0 to 0.5"),
        ("2", "y", "0 to 0.5"),
        ("3", "x", "0.5 to 0"),
        ("3", "y", "0.5 to 0"),
        ("3", "z", "3 to 2.5"),
    ]
    for (name, st), cells in zip(expected, body, strict=True):
        assert cells[0] == name
        rise, over, settle = cells[4:]
        if st["rise_time_s"] is None:
            assert rise == "not reached"
        else:
            assert float(rise) == pytest.approx(st["rise_time_s"], abs=5e-3)
        assert float(over) == pytest.approx(st["overshoot_pct"], abs=0.05)
        if st["settling_time_s"] is None:  # 1 s windows in the short runs: most do not settle
            assert settle == f"not in {st['window_s']:g} s"
        else:
            assert float(settle) == pytest.approx(st["settling_time_s"], abs=5e-3)


def test_report_links_resolve_relative_to_the_report(rows, written):
    out, figs = written
    path = write_report(rows, figs, out)
    assert path == out / "report.md"
    text = path.read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert links == [f"figures/{k}.png" for k in PAPER_FIGURES]
    for link in links:
        assert not Path(link).is_absolute()
        assert (path.parent / link).is_file()
    assert str(out) not in text and "/somewhere" not in text  # no machine paths
    # one section per figure: heading, one caption line (what it shows, the paper's claim), image
    sections = text.split("\n### ")[1:]
    assert len(sections) == len(PAPER_FIGURES)
    for key, sec in zip(PAPER_FIGURES, sections, strict=True):
        heading, blank, caption, blank2, image = sec.strip("\n").split("\n")
        assert heading.startswith(f"Fig. {key[3:]}:")
        assert blank == blank2 == ""
        assert caption.startswith("Shows ") and " The paper (Sec. 4): " in caption
        assert image.endswith(f"(figures/{key}.png)")


def test_report_is_byte_identical_when_written_twice(rows, written, tmp_path):
    out, figs = written
    first = write_report(rows, figs, out).read_bytes()
    second = write_report(rows, figs, out).read_bytes()
    assert first == second
    # the same figures at the same place relative to another report folder: the same text
    other = tmp_path / "elsewhere"
    moved = {}
    for key, p in figs.items():
        q = other / "figures" / p.name
        q.parent.mkdir(parents=True, exist_ok=True)
        q.write_bytes(p.read_bytes())
        moved[key] = q
    assert write_report(rows, moved, other).read_bytes() == first


def test_report_summary_counts_runs_outside_the_limits(rows, tmp_path):
    bad = dict(rows[0], name="bad-run", violations_act={"count": 7})
    text = write_report([*rows, bad], {}, tmp_path).read_text()
    n = len(rows) + 1
    assert f"inside the limits in {n} of {n}, the real thrust in {n - 1} of {n}" in text
    assert "| bad-run |" in text and "| 0 / 7 |" in text
    assert "## Figures" not in text


# ---------------------------------------------------------------------------------------------
# what each paper figure shows (its panels, not only its pixels)
# ---------------------------------------------------------------------------------------------


def _axes_by_ylabel(fig, text: str) -> list:
    return [ax for ax in fig.axes if text in ax.get_ylabel()]


def _lines(ax, label: str) -> list:
    return [ln for ln in ax.get_lines() if ln.get_label() == label]


def test_fig7_has_a_log_error_panel_and_zoomed_tilt_and_thrust(runs):
    fig = paper_figure("fig7", runs)
    assert len(fig.axes) == 8  # 3D path, error, and per run: tilt, thrust, per-axis error
    assert sum(ax.name == "3d" for ax in fig.axes) == 1
    (err,) = _axes_by_ylabel(fig, "|p - r_d|")
    assert err.get_yscale() == "log"
    labels = [ln.get_label() for ln in err.get_lines()]
    assert any(lab.startswith("paper mode") for lab in labels)
    assert any(lab.startswith("preview") for lab in labels)
    tilts = _axes_by_ylabel(fig, "tilt")
    assert len(tilts) == 2
    for ax in tilts + _axes_by_ylabel(fig, "thrust"):
        assert ax.get_xlim() == pytest.approx((0.0, min(ZOOM_S, SHORT)))
        # the real trace lies beneath the commanded one and is thicker, so it is not hidden
        (real,) = [ln for ln in ax.get_lines() if ln.get_label().startswith("real")]
        (cmd,) = [ln for ln in ax.get_lines() if ln.get_label().startswith("commanded")]
        assert real.get_linewidth() > 2 * cmd.get_linewidth()
        assert real.get_zorder() < cmd.get_zorder()


def test_fig6_has_log_error_panels_labelled_with_step_metrics(runs):
    for key, labels in (("fig6a", [f"N = {n}" for n in SWEEP_N]), ("fig6b", ["M = 3", "M = 5"])):
        fig = paper_figure(key, runs)
        assert len(fig.axes) == 4  # position and error, ideal and full mode
        errs = _axes_by_ylabel(fig, "|x - r_{d,x}|")
        assert len(errs) == 2
        for ax in errs:
            assert ax.get_yscale() == "log"
            text = [ln.get_label() for ln in ax.get_lines()]
            for lab in labels:
                assert any(t.startswith(f"{lab}: rise ") and "settling" in t for t in text), lab


def test_fig8_has_an_altitude_inset(runs):
    fig = paper_figure("fig8", runs)
    (ax_z,) = _axes_by_ylabel(fig, "z [m]")
    (ins,) = ax_z.child_axes
    assert "[cm]" in ins.get_ylabel()
    # the short run's command holds z until 3 s; the inset covers the events before that
    lo, hi = ins.get_xlim()
    assert lo < 1.0 and hi == pytest.approx(3.0)
    peaks = [t.get_text() for t in ins.texts]
    assert len(peaks) == 3 and all("ideal +" in p and "full +" in p for p in peaks)


def test_fig9_shows_signed_tilt_components_with_the_pyramid_faces(runs):
    fig = paper_figure("fig9", runs)
    assert len(fig.axes) == 6
    comps = _axes_by_ylabel(fig, "atan2")
    assert len(comps) == 2
    face = math.degrees(math.atan(math.tan(scenarios.FAST_MPC.phi_max) / math.sqrt(2)))
    for ax in comps:
        for lab in ("x real", "y real", "x commanded", "y commanded"):
            assert len(_lines(ax, lab)) == 1, lab
        ys = {
            round(float(ln.get_ydata()[0]), 6) for ln in ax.get_lines() if ln.get_color() == "red"
        }
        assert ys == {round(face, 6), round(-face, 6)}
        lo, hi = ax.get_ylim()
        assert lo < 0 < hi  # signed: the sign change at a reversal shows, not a dip to 0


def test_tilt_components_of_known_vectors():
    f = np.array([[1.0, 0.0, 1.0], [0.0, -1.0, 1.0], [1.0, 1.0, math.sqrt(2.0)], [0, 0, 1.0]])
    np.testing.assert_allclose(
        tilt_components_deg(f),
        [[45.0, 0.0], [0.0, -45.0], [math.degrees(math.atan(1 / math.sqrt(2)))] * 2, [0, 0]],
        atol=1e-12,
    )


# ---------------------------------------------------------------------------------------------
# quadmpc run sweep-N / sweep-M --plot: the comparison figure
# ---------------------------------------------------------------------------------------------


@pytest.fixture()
def short_sweeps(monkeypatch):
    """The sweeps as the CLI expands them, with the same run names, shortened to SHORT s."""
    full = scenarios.sweep
    monkeypatch.setattr(
        scenarios, "sweep", lambda name: tuple(replace(s, duration=SHORT) for s in full(name))
    )


def test_run_sweep_plot_writes_the_comparison_figure(tmp_path, capsys, short_sweeps):
    from quadmpc.sim.cli import main

    out = tmp_path / "out"
    (out / "figures").mkdir(parents=True)
    (out / "figures" / "fig7.png").write_bytes(b"from an earlier reproduce")
    assert main(["run", "sweep-M", "--mode", "ideal", "--out", str(out), "--plot"]) == 0
    png = out / "figures" / "fig6b.png"
    _check_png(png, "fig6b")
    assert "comparison figure" in capsys.readouterr().err
    # beside, not instead of, what was there; no temporary file left
    assert sorted(p.name for p in (out / "figures").iterdir()) == ["fig6b.png", "fig7.png"]
    assert (out / "figures" / "fig7.png").read_bytes() == b"from an earlier reproduce"
    # each run still has its own figures
    for name in ("pulse-N70-M3-ideal", "pulse-N70-M5-ideal", "pulse-ideal"):
        assert (out / name / "figures" / "position.png").is_file(), name


def test_run_sweep_plot_with_renamed_runs_warns_and_draws_nothing(tmp_path, capsys, short_sweeps):
    from quadmpc.sim.cli import main

    out = tmp_path / "out"
    args = ["run", "sweep-M", "--mode", "ideal", "--preview", "--out", str(out), "--plot"]
    assert main(args) == 0
    assert "no fig6b.png" in capsys.readouterr().err
    assert not (out / "figures").exists()
