"""summary.md and the figures computed over Arrow columns (issue 19): the same text, byte for
byte, and the same figures as the row-by-row summary wrote for four synthetic studies (grid and
choice levels of every kind, failures, missing and NaN metrics, ties, more than 200 failures,
all runs failed). The expected files were written once by ``tests/data/make_summary_expected.py``
on the row-by-row code (commit e4c0443)."""

import json
from pathlib import Path

import pytest

from quadmpc.sim.studies import runner, spec, summary
from quadmpc.sim.studies.store import Table

# make test, not make test-fast: studies, controllers and vehicles end to end
pytestmark = pytest.mark.slow

DATA = Path(__file__).parents[1] / "data" / "summary"
CASES = sorted(p.name for p in DATA.iterdir() if (p / "summary.md").is_file())


def _case(name):
    folder = DATA / name
    st = spec.loads((folder / "study.toml").read_text(), name, None, set(runner.metric_names()))
    t = Table(folder / "runs.parquet", "", [])
    t.load()
    return st, t


def test_the_cases_are_there():
    assert CASES == ["allfail", "mixed", "nogrid", "robustness"]


@pytest.mark.parametrize("name", CASES)
def test_summary_md_is_the_row_by_row_summarys(name):
    st, t = _case(name)
    rows, fcols = runner._summary_rows(st, t)
    assert summary.markdown(st, rows, fcols) == (DATA / name / "summary.md").read_text()


@pytest.mark.parametrize("name", CASES)
def test_figures_show_what_the_row_by_row_figures_showed(name, tmp_path):
    import sys

    sys.path.insert(0, str(DATA.parent))
    try:
        from make_summary_expected import figure_data
    finally:
        sys.path.remove(str(DATA.parent))
    st, t = _case(name)
    rows, fcols = runner._summary_rows(st, t)
    got = figure_data(lambda f: summary.figures(st, rows, fcols, f), tmp_path / "f")
    want = json.loads((DATA / name / "figures.json").read_text())
    assert sorted(got) == sorted(want)
    for fig in want:
        assert json.loads(json.dumps(got[fig])) == want[fig], fig


@pytest.mark.parametrize("name", ["mixed", "robustness"])
def test_worst_runs_are_the_largest_by_metric_ties_by_index(name):
    """Independent of either implementation: the worst runs from a plain sort of the table."""
    import pyarrow.parquet as pq

    st, t = _case(name)
    rows, _ = runner._summary_rows(st, t)
    table = pq.read_table(t.path).to_pylist()
    ok = [r for r in table if r["status"] in summary.FINISHED and r[st.worst_by] is not None]
    want = sorted(ok, key=lambda r: (-r[st.worst_by], r["index"]))[: st.worst_count]
    got = summary.worst(st, rows)
    assert [r["index"] for r in got] == [r["index"] for r in want]
    assert [r[st.worst_by] for r in got] == [r[st.worst_by] for r in want]


def test_rows_in_any_order_give_the_same_summary(tmp_path):
    """Rows out of index order change no statistic: per-point and per-level groups hold the
    same runs, the worst runs tie by index; only the failures are listed in the table's
    order (as the row-by-row summary listed them)."""
    import numpy as np
    import pyarrow.parquet as pq

    st, t = _case("mixed")
    tab = pq.read_table(t.path)
    tab = tab.take(np.random.default_rng(5).permutation(tab.num_rows))
    pq.write_table(tab, tmp_path / "runs.parquet")
    shuffled = Table(tmp_path / "runs.parquet", "", [])
    shuffled.load()
    rows, fcols = runner._summary_rows(st, shuffled)
    assert rows.column("index").to_pylist() != sorted(rows.column("index").to_pylist())
    got = summary.markdown(st, rows, fcols).split("## Failures")
    want = (DATA / "mixed" / "summary.md").read_text().split("## Failures")
    assert got[0] == want[0]  # every table of statistics
    (got_fail, got_worst), (want_fail, want_worst) = (
        p.split("## Worst") for p in got[1:] + want[1:]
    )
    assert got_worst == want_worst
    assert got_fail != want_fail  # listed in the table's order
    assert sorted(got_fail.splitlines()) == sorted(want_fail.splitlines())


def test_an_empty_table_is_a_summary_of_no_runs():
    st, t = _case("mixed")
    rows, fcols = runner._summary_rows(st, t)
    md = summary.markdown(st, rows.slice(0, 0), fcols)
    assert md.startswith(f"# Study mixed\n\n0 of {st.total} runs in the table, 0 failed;")
    assert "| mpc.N = 20, run.preview = false | 0 | 0 | - | nan | nan | nan |" in md
    assert "## Failures\n\nnone\n" in md and md.endswith("by max_tilt_act_deg\n\nnone\n")
    assert summary.worst(st, rows.slice(0, 0)) == []


def test_a_choice_level_is_read_from_its_columns_or_drawn_once_per_draw(monkeypatch):
    """A choice's level is read from the columns that hold the value drawn (a vector over
    path[i], a table as JSON text): no draw at all. Without such a column (here: removed) it
    is drawn again from the run's draw, once per distinct draw (the same at every grid point),
    not once per row (about 30 us a call: 30 s at 10^6 rows)."""
    st, t = _case("mixed")  # 4 grid points x 15 draws
    rows, fcols = runner._summary_rows(st, t)
    calls = []
    real = type(st).level

    def level(self, path, index):
        calls.append(path)
        return real(self, path, index)

    monkeypatch.setattr(type(st), "level", level)
    want = (DATA / "mixed" / "summary.md").read_text()
    assert summary.markdown(st, rows, fcols) == want
    assert calls == []
    no_wind = rows.drop_columns(["wind", "initial_position[2]"])
    md = summary.markdown(st, no_wind, fcols)
    assert {p: calls.count(p) for p in calls} == {"wind": st.runs, "initial_position": st.runs}
    assert md.split("## Failures")[0] == want.split("## Failures")[0]  # the same levels


def test_rows_as_dicts_of_different_keys_keep_every_column():
    """Rows as the engine returns them (a failed run's row has no metric keys) lose nothing
    when the summary turns them into columns, even when the first row has the fewest keys."""
    import pyarrow.parquet as pq

    st, t = _case("mixed")
    rows, fcols = runner._summary_rows(st, t)
    dicts = [{k: v for k, v in r.items() if v is not None} for r in rows.to_pylist()]
    first_failed = next(i for i, r in enumerate(dicts) if r["status"] not in summary.FINISHED)
    dicts.insert(0, dicts.pop(first_failed))
    assert st.worst_by not in dicts[0]
    got = summary.markdown(st, dicts, fcols).split("## Failures")[0]
    want = (DATA / "mixed" / "summary.md").read_text().split("## Failures")[0]
    assert got == want
    assert pq.read_metadata(t.path).num_rows == len(dicts)


def test_summary_bench_runs(tmp_path):
    """bench/bench_study_summary.py, as the README gives it, on a small table; bad --rows is
    one line and exit 2."""
    import subprocess
    import sys

    script = Path(__file__).resolve().parents[2] / "bench" / "bench_study_summary.py"
    out = tmp_path / "s.json"
    cmd = [sys.executable, str(script), "--rows", "3000", "--out", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    got = json.loads(out.read_text())
    assert got["rows"] == 3000 and got["figures"] == 5 and got["worst_runs"] == 3
    assert got["summary_and_figures_s"] > 0
    bad = subprocess.run([*cmd[:2], "--rows", "0"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--rows must be an integer >= 1, got 0" in bad.stderr
    assert "Traceback" not in bad.stderr
