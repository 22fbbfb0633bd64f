"""Study summary and figures: a row for every factor level, figures laid out in a grid that say
what is empty, and built-in studies that tabulate what varies (issue items 12 and 13)."""

import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pyarrow.parquet as pq
import pytest

from quadmpc.sim.studies import runner, spec, summary
from quadmpc.sim.studies.builtin import BUILTIN
from quadmpc.sim.studies.columns import factor_columns
from quadmpc.sim.studies.store import Table

# make test, not make test-fast: studies, controllers and vehicles end to end
pytestmark = pytest.mark.slow

NAMES = set(runner.metric_names())

LEVELS = """
name = "levels"
base = "pulse"
seed = 2
runs = {runs}
[set]
duration = 1.0
settle_time = 0.5
"run.mode" = "ideal"
{grid}
[random]
"wind" = {{ choice = [{{ mean = [1, 0, 0] }}, {{ mean = [0, 1, 0] }}] }}
"initial_position" = {{ choice = [[0, 0, 10], [0.2, 0, 10]] }}
"mpc.M" = {{ choice = [5, 10, 5] }}
"mpc.phi_max_deg" = {{ uniform = [8, 10] }}
"""


# the distinct levels of LEVELS' choice factors, as the file lists them (5 is listed twice)
CHOICES = {
    "wind": [{"mean": [1, 0, 0]}, {"mean": [0, 1, 0]}],
    "initial_position": [[0, 0, 10], [0.2, 0, 10]],
    "mpc.M": [5, 10],
}


def _study(runs=30, grid=""):
    return spec.loads(LEVELS.format(runs=runs, grid=grid), "levels", None, NAMES)


def _rows(st, status=lambda i: "ok", metric=lambda i, m: float(i % 7) + 0.5, viol=lambda i: 0):
    """The study's rows as the results table holds them: written to runs.parquet and read
    back (a resumed study's rows: vectors spread over path[i], tables as JSON)."""
    t = Table(Path("unused"), "", list(st.metrics))
    rows, specs = [], []
    for i in range(st.total):
        point, draw = divmod(i, st.runs)
        rs = SimpleNamespace(
            index=i, point=point, draw=draw, seed=st.run_seed(draw), factors=st.factors(i)
        )
        ok = status(i) == "ok"
        row = {"index": i, "status": status(i), "error": "" if ok else "boom"}
        if ok:
            row.update({f"metric.{m}": metric(i, m) for m in st.metrics})
            row[f"metric.{spec.VIOLATION_METRIC}"] = viol(i)
        rows.append(row)
        specs.append(rs)
    t.add(rows, specs)
    return t


def _round_trip(t, tmp_path):
    t.path = tmp_path / "runs.parquet"
    t.write()
    back = Table(t.path, "", [])
    back.load()
    return pq.read_table(t.path).to_pylist(), back.factor_names


def _level_rows(md):
    """``label -> (runs, first median)`` from the overview tables of summary.md."""
    out = {}
    for line in md.splitlines():
        cells = [c.strip() for c in line.strip("|").split(" | ")]
        if len(cells) > 4 and " = " in cells[0] and cells[1].isdigit():
            out.setdefault(cells[0], (int(cells[1]), cells[4]))
    return out


def _label(path, v):
    """How summary.md names a level, written out here: the study file's TOML for booleans,
    vectors and tables, numbers as they are."""
    text = {
        "False": "false",
        "True": "true",
        "{'mean': [1, 0, 0]}": "{ mean = [1, 0, 0] }",
        "{'mean': [0, 1, 0]}": "{ mean = [0, 1, 0] }",
    }.get(str(v), str(v))
    return f"{path} = {text}"


def _count_at(table_rows, path, value):
    """Runs whose factor columns hold ``value`` (the store's own layout of a value)."""
    cols = factor_columns({path: value})
    return sum(all(r.get(c) == v for c, v in cols.items()) for r in table_rows)


# --------------------------------------------------------------------------- item 12
def test_level_is_the_position_of_each_runs_value():
    st = _study(runs=25, grid='[grid]\n"sensors.position_noise_m" = [0.0, 0.01]\n')
    for i in range(st.total):
        f = st.factors(i)
        for path, values in st.level_factors().items():
            assert values[st.level(path, i)] == f[path]
    with pytest.raises(KeyError):
        st.level("mpc.phi_max_deg", 0)  # a continuous factor has no levels


TWO_GRID = '[grid]\n"mpc.N" = [20, 40]\n"run.preview" = [false, true]\n'


@pytest.mark.parametrize(
    ("grid", "levels"),
    [("", CHOICES), (TWO_GRID, {"mpc.N": [20, 40], "run.preview": [False, True], **CHOICES})],
)
def test_every_level_of_every_factor_has_its_runs_and_statistics(tmp_path, grid, levels):
    st = _study(grid=grid)
    rows, cols = _round_trip(_rows(st), tmp_path)
    md = summary.markdown(st, rows, cols)
    got = _level_rows(md)
    for path, values in levels.items():
        for v in values:
            label = _label(path, v)
            assert label in got, (label, sorted(got))
            runs, median = got[label]
            assert runs == _count_at(rows, path, v) > 0, label
            assert median != "nan", label
    # the choice [5, 10, 5] has two levels, 5 drawn about twice as often as 10
    assert got["mpc.M = 5"][0] + got["mpc.M = 10"][0] == st.total
    assert got["mpc.M = 5"][0] > got["mpc.M = 10"][0]


def test_study_command_summary_counts_match_the_table(tmp_path):
    """The user's path: `quadmpc study FILE --out DIR` in a fresh process; every level row of
    summary.md counts the runs that runs.parquet has at that level, with numbers."""
    p = tmp_path / "levels.toml"
    p.write_text(LEVELS.format(runs=6, grid='[grid]\n"mpc.N" = [20, 40]\n'))
    exe = Path(sys.executable).parent / "quadmpc"
    cmd = [str(exe), "study", str(p), "--out", str(tmp_path / "o"), "--engine", "serial"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    folder = tmp_path / "o" / "levels"
    rows = pq.read_table(folder / "runs.parquet").to_pylist()
    assert len(rows) == 12 and {r["status"] for r in rows} == {"ok"}
    got = _level_rows((folder / "summary.md").read_text())
    labels = 0
    for path, values in {"mpc.N": [20, 40], **CHOICES}.items():
        for v in values:
            runs, median = got[_label(path, v)]
            assert runs == _count_at(rows, path, v), (path, v)
            if runs:
                float(median)  # a number, not nan
                assert median != "nan"
            labels += 1
    assert labels == 2 + 2 + 2 + 2  # mpc.N, wind, initial_position, mpc.M (5 listed twice)


# --------------------------------------------------------------------------- item 13: figures
@pytest.fixture()
def drawn(monkeypatch):
    """What each figure shows: its visible panels and all its text, by file name."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    seen = {}
    real = Figure.savefig

    def savefig(self, fname, *a, **k):
        axes = [ax for ax in self.axes if ax.get_visible()]
        texts = [t.get_text() for ax in axes for t in ax.texts]
        texts += [ax.get_title() for ax in axes] + [
            self._suptitle.get_text() if self._suptitle else ""
        ]
        text = " ".join(" ".join(texts).split())  # wrapped lines as one line
        seen[Path(fname).name] = SimpleNamespace(panels=len(axes), text=text)
        return real(self, fname, *a, **k)

    monkeypatch.setattr(Figure, "savefig", savefig)
    return seen


def _png_size(path):
    from PIL import Image

    with Image.open(path) as im:
        return im.size


def test_robustness_scatter_is_a_grid_without_the_constant_factor(tmp_path, drawn):
    st = runner.load("robustness")
    rng = np.random.default_rng(1)
    t = _rows(st, metric=lambda i, m: float(rng.normal(1, 0.1)))
    rows, cols = _round_trip(t, tmp_path)
    summary.figures(st, rows, cols, tmp_path / "f")
    continuous = [c for c in cols if st.random[c.split("[")[0]].kind != "choice"]
    constant = [c for c in continuous if len({r[c] for r in rows}) == 1]
    assert constant == ["wind.mean[2]"]  # std 0 in the study file
    for m in st.metrics:
        f = drawn[f"scatter-{m}.png"]
        assert f.panels == len(continuous) - 1 == 9
        assert "wind.mean[2] = 0" in f.text  # named, not drawn
        w, h = _png_size(tmp_path / "f" / f"scatter-{m}.png")
        assert w <= round(3 * 4.2 * 90) and h <= round(
            3 * 3.4 * 90
        )  # 3 x 3 panels, not 10 in a row


def test_a_study_whose_runs_all_failed_says_so_in_every_figure(tmp_path, drawn):
    st = runner.load("horizons")
    rows, cols = _round_trip(_rows(st, status=lambda i: "error"), tmp_path)
    written = summary.figures(st, rows, cols, tmp_path / "f")
    assert {p.name for p in written} == {f"box-{m}.png" for m in st.metrics} | {"violations.png"}
    for name, f in drawn.items():
        assert f"no run finished ({st.total} of {st.total} failed" in f.text, name
        assert f.panels == 1, name


def test_violations_figure_says_there_were_none_or_shows_each_violating_run(tmp_path, drawn):
    st = _study(runs=10)
    rows, cols = _round_trip(_rows(st), tmp_path)
    summary.figures(st, rows, cols, tmp_path / "f")
    assert "no run violated a real limit" in drawn["violations.png"].text
    assert "0 of 10 finished runs" in drawn["violations.png"].text
    rows, cols = _round_trip(_rows(st, viol=lambda i: 5 * i if i in (3, 7) else 0), tmp_path)
    summary.figures(st, rows, cols, tmp_path / "g")
    assert "2 of 10 finished runs violated" in drawn["violations.png"].text


def test_a_metric_that_is_the_same_in_every_run_is_one_sentence(tmp_path, drawn):
    st = _study(runs=10)
    rows, cols = _round_trip(_rows(st, metric=lambda i, m: 1.0 + 1e-9 * i), tmp_path)
    summary.figures(st, rows, cols, tmp_path / "f")
    f = drawn["box-rms_error_settled_m.png"]
    assert f.panels == 1 and "is the same in all 10 values" in f.text


def test_box_panels_one_per_factor_with_more_than_one_level_and_bounded_size(tmp_path, drawn):
    grid = (
        '[grid]\n"mpc.N" = ['
        + ", ".join(str(n) for n in range(20, 60))
        + ']\n"run.preview" = [false]\n'
    )
    st = _study(runs=2, grid=grid)
    rows, cols = _round_trip(_rows(st), tmp_path)
    summary.figures(st, rows, cols, tmp_path / "f")
    f = drawn["box-rms_error_settled_m.png"]
    # mpc.N (40 levels), wind, initial_position, mpc.M; run.preview has one value: named
    assert f.panels == 4 and "run.preview = false" in f.text
    w, h = _png_size(tmp_path / "f" / "box-rms_error_settled_m.png")
    assert w <= round(3 * 4.2 * 90) and h <= round(4 * 3.4 * 90)


# --------------------------------------------------------------------------- item 13: studies
def test_facets_runs_each_thrust_set_once():
    """The cone has no facets: a facets x constraint product ran it once per facet count."""
    runs = spec.expand(runner.load("facets"))
    sets = [(r.scenario.mpc.constraint, r.scenario.mpc.facets) for r in runs]
    assert sum(c == "cone" for c, _ in sets) == 1
    polys = {s for s in sets if s[0] != "cone"}
    assert polys == {(c, n) for c in ("pyramid", "circumscribed") for n in (4, 6, 8, 16)}
    assert len(polys) == len(sets) - 1  # no set twice
    assert {r.settings.mode for r in runs} == {"full"}


def test_horizons_tabulates_metrics_that_tell_the_horizons_apart(tmp_path):
    """A shortened horizons study (ideal mode, the grid's corners, 8 s): every metric it
    tabulates differs between its runs (max_error_settled_m was the 1 m step in every run)."""
    import quadmpc

    text = BUILTIN["horizons"]
    text = re.sub(r'"mpc.N" = \[.*\]', '"mpc.N" = [20, 80]', text)
    text = re.sub(r'"mpc.M" = \[.*\]', '"mpc.M" = [3, 10]', text)
    text = re.sub(r'"run.mode" = \[.*\]', '"run.mode" = ["ideal"]', text)
    text = text.replace("seed = 1\n", "seed = 1\n[set]\nduration = 8.0\n", 1)
    p = tmp_path / "h.toml"
    p.write_text(text)
    rows = quadmpc.study(p, tmp_path / "o", engine="serial").table.to_pylist()
    assert len(rows) == 4
    st = spec.read(p, NAMES)
    for m in st.metrics:
        vals = [r[m] for r in rows]
        assert None not in vals, m
        assert max(vals) - min(vals) > 1e-3 * max(abs(v) for v in vals), (m, vals)
