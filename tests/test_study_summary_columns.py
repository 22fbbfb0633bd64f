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

DATA = Path(__file__).parent / "data" / "summary"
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
