"""The study table at scale (issue 19): append-only parts, compaction, lazy runs, progress."""

import io
import json
import time
import zlib

import numpy as np
import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest

import quadmpc
from quadmpc.sim.studies import runner, spec, store
from quadmpc.sim.studies.store import Table, TableError

# make test, not make test-fast: studies, controllers and vehicles end to end
pytestmark = pytest.mark.slow

NAMES = set(runner.metric_names())

LAZY = """
name = "lazy"
base = "pulse"
seed = 7
runs = 4
[set]
duration = 0.05
settle_time = 0.0
"run.mode" = "ideal"
[grid]
"mpc.N" = [20, 40]
[random]
"mpc.phi_max_deg" = { uniform = [6, 10] }
"initial_position" = { normal = { mean = [0, 0, 10], std = [0.1, 0.2, 0.3] } }
"mpc.M" = { choice = [5, 10] }
"""


def _draws(seed, j, path):
    """The documented rule (spec module docstring), written out: draw j of factor ``path``."""
    return np.random.default_rng(np.random.SeedSequence([seed, j, zlib.crc32(path.encode())]))


def test_lazy_runs_and_the_table_hold_todays_expansion(tmp_path, monkeypatch):
    """The runs built lazily in the workers (past EAGER_RUNS) have the draws of the eager
    ``expand`` (the function a study used before) and of the documented seeding rule."""
    p = tmp_path / "lazy.toml"
    p.write_text(LAZY)
    st = spec.read(p, NAMES)
    old = spec.expand(st)
    lazy = [r.build() for r in spec.Runs(st, range(st.total))]
    assert [(s.index, s.point, s.draw, s.seed, s.factors) for s in lazy] == [
        (s.index, s.point, s.draw, s.seed, s.factors) for s in old
    ]
    for s in old:  # independent of the code: the seeding rule of the docs
        j = s.draw
        assert s.factors["mpc.phi_max_deg"] == _draws(7, j, "mpc.phi_max_deg").uniform(6, 10)
        pos = _draws(7, j, "initial_position").normal([0, 0, 10], [0.1, 0.2, 0.3])
        assert s.factors["initial_position"] == pos.tolist()
        assert s.factors["mpc.M"] == [5, 10][_draws(7, j, "mpc.M").integers(2)]
        assert s.factors["mpc.N"] == [20, 40][s.point]
        ss = np.random.SeedSequence([7, j]).generate_state(1, dtype=np.uint32)[0]
        assert s.seed == int(ss)
    monkeypatch.setattr(spec, "EAGER_RUNS", 2)  # runs 2.. are checked and built lazily
    quadmpc.study(p, tmp_path / "o", engine="serial")
    t = pq.read_table(tmp_path / "o" / "lazy" / "runs.parquet").to_pylist()
    assert [r["index"] for r in t] == list(range(8))
    for row, s in zip(t, old, strict=True):
        want = {"point": s.point, "draw": s.draw, "seed": s.seed, **store.factor_columns(s.factors)}
        assert {k: row[k] for k in want} == want
        assert row["status"] == "ok"


def test_a_run_found_invalid_during_the_study_is_an_invalid_row(tmp_path, monkeypatch):
    """Past EAGER_RUNS a bad configuration is found when its run is built: a row with status
    ``invalid`` and the reason, and the study goes on; within EAGER_RUNS it stops the study
    before any run (a ConfigError: exit 2 from the command)."""
    text = LAZY.replace('"mpc.M" = { choice = [5, 10] }', '"mpc.M" = { choice = [5, 0] }')
    text = text.replace("seed = 7", "seed = 12")  # draw 2 takes M = 0
    p = tmp_path / "bad.toml"
    p.write_text(text)
    st = spec.read(p, NAMES)
    bad = [i for i in range(st.total) if st.factors(i)["mpc.M"] == 0]
    assert bad == [2, 6]  # runs 0 and 1 are fine: the first checks pass
    with pytest.raises(quadmpc.ConfigError, match=r"mpc\.M = 0"):
        quadmpc.study(p, tmp_path / "a", engine="serial")
    assert not (tmp_path / "a").exists()
    monkeypatch.setattr(spec, "EAGER_RUNS", 2)
    monkeypatch.setattr(spec, "first_runs_of_each_level", lambda s: [0])  # not run 4: lazily
    quadmpc.study(p, tmp_path / "b", engine="serial")
    rows = pq.read_table(tmp_path / "b" / "lazy" / "runs.parquet").to_pylist()
    status = {r["index"]: r["status"] for r in rows}
    assert sorted(status) == list(range(8))
    assert [i for i, s in status.items() if s == "invalid"] == bad
    assert all(status[i] == "ok" for i in status if i not in bad)
    assert "mpc.M" in rows[bad[0]]["error"]
    assert f"| {bad[0]} | invalid |" in (tmp_path / "b" / "lazy" / "summary.md").read_text()


def _rows(n, start=0, status="ok"):
    return [
        {
            "index": i,
            "point": 0,
            "draw": i,
            "seed": 1000 + i,
            "factors": {"mpc.phi_max_deg": 6.0 + i / n, "initial_position": [0.0, 0.0, i]},
            "status": status,
            "error": "",
            "metric.rms_error_settled_m": i / 10,
            "metric.violations_act.count": i % 3,
            "run_wall_s": 0.01,
        }
        for i in range(start, start + n)
    ]


def _table(folder, digest="d1"):
    return Table(folder / "runs.parquet", digest, ["rms_error_settled_m", "violations_act.count"])


def test_a_batch_costs_its_own_rows_not_the_table_so_far(tmp_path, monkeypatch):
    """Every batch of 8 rows written at once (no flush interval): the rows written in all,
    merges included, grow as n log n (a table rewritten per batch: n^2 / 16, 62,500 here),
    the parts folder stays small, and the compacted runs.parquet has each row once, in order."""
    monkeypatch.setattr(store, "FLUSH_INTERVAL_S", 0.0)
    written = []
    real = store._write_atomically

    def counting(t, path, tmp_dir, **kw):
        written.append(t.num_rows)
        real(t, path, tmp_dir, **kw)

    monkeypatch.setattr(store, "_write_atomically", counting)
    t = _table(tmp_path)
    n, most_files = 1000, 0
    order = np.random.default_rng(0).permutation(n)  # rows arrive out of order (local, Ray)
    for k in range(0, n, 8):
        rows = _rows(n)
        t.add([rows[i] for i in order[k : k + 8]])
        assert t.maybe_flush()
        t.flush(wait=True)
        most_files = max(most_files, len(list(t.parts.iterdir())))
    part_rows = sum(written)
    assert part_rows <= 5 * n  # each row in its part, then merged at most log_8(125) + 1 times
    assert most_files <= 3 * store.MERGE_FANIN
    t.compact()
    back = pq.read_table(t.path)
    assert back.column("index").to_pylist() == list(range(n))
    assert back.schema.metadata[store.DIGEST_KEY] == b"d1"
    assert not t.parts.exists()


def test_partial_results_are_whole_rows_for_a_reader(tmp_path, monkeypatch):
    """While a study runs, pyarrow.dataset reads runs.parts/ as one table of whole rows: a
    temporary file of a write in progress is outside it, and a crash between a merge and its
    clean-up (the merged parts still there) leaves no duplicate for --resume."""
    monkeypatch.setattr(store, "FLUSH_INTERVAL_S", 0.0)
    t = _table(tmp_path)
    for k in range(store.MERGE_FANIN):
        t.add(_rows(10, 10 * k))
        t.flush(wait=True)
    (tmp_path / ".runs.k1ll3d.parquet.tmp").write_bytes(b"half a part")
    got = ds.dataset(tmp_path / store.PARTS_DIR, format="parquet").to_table()
    assert sorted(got.column("index").to_pylist()) == list(range(80))
    (merged,) = list(t.parts.iterdir())  # the 8 parts of tier 0 became one of tier 1
    replaced = json.loads(pq.read_schema(merged).metadata[store.REPLACES_KEY])
    assert len(replaced) == store.MERGE_FANIN
    first = pa.Table.from_pylist(pq.read_table(merged).to_pylist()[:10], pq.read_schema(merged))
    pq.write_table(first, t.parts / replaced[0])  # as if killed before removing it
    again = _table(tmp_path)
    again.load(total=80)  # no "two rows with index 0"
    assert again.done == set(range(80))
    again.compact()
    assert pq.read_table(again.path).column("index").to_pylist() == list(range(80))


def test_resume_refuses_a_foreign_or_damaged_part(tmp_path):
    t = _table(tmp_path, "mine")
    t.add(_rows(5))
    t.flush(wait=True)
    (part,) = list(t.parts.iterdir())
    other = _table(tmp_path / "other", "theirs")
    other.add(_rows(5, 5))
    other.flush(wait=True)
    (theirs,) = list(other.parts.iterdir())
    foreign = t.parts / "part-00000009-t0.parquet"
    foreign.write_bytes(theirs.read_bytes())
    with pytest.raises(TableError, match="holds the rows of another study"):
        _table(tmp_path, "mine").load(total=10)
    foreign.write_bytes(part.read_bytes()[:100])
    with pytest.raises(TableError, match="it is damaged"):
        _table(tmp_path, "mine").load(total=10)
    foreign.unlink()
    fine = _table(tmp_path, "mine")
    fine.load(total=10)
    assert fine.done == set(range(5))


def test_a_resumed_study_keeps_every_row_in_the_parts_while_it_runs(tmp_path):
    """--resume links runs.parquet into runs.parts/ as part 0: a reader of the parts sees
    the rows of before and the new ones; the end compacts them into runs.parquet."""
    t = _table(tmp_path)
    t.add(_rows(4))
    t.compact()
    again = _table(tmp_path)
    again.load(total=8)
    again.start()
    again.add(_rows(4, 4))
    again.flush(wait=True)
    got = ds.dataset(tmp_path / store.PARTS_DIR, format="parquet").to_table()
    assert sorted(got.column("index").to_pylist()) == list(range(8))
    assert pq.read_table(t.path).num_rows == 4  # runs.parquet is unchanged until the end
    again.compact()
    assert pq.read_table(t.path).column("index").to_pylist() == list(range(8))


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_the_progress_line_is_written_at_a_fixed_rate():
    """With no batch arriving for a second the line is still rewritten (it shows the rate
    and ETA changing); many updates within a period give one line."""
    s = _Tty()
    p = runner.Progress(100, 0, s)
    for k in range(1000):  # a thousand batches in a moment: no thousand lines
        p.update(k // 10, 0)
    time.sleep(3.2 * runner.PROGRESS_PERIOD_S)
    p.close()
    lines = s.getvalue().count("\r")
    assert 3 <= lines <= 5, s.getvalue()
    assert "99/100 runs" in s.getvalue().split("\r")[-1]


def test_compaction_by_index_ranges_equals_the_whole_table_sorted(tmp_path, monkeypatch):
    """runs.parquet is written one range of indices at a time (the whole table is never in
    memory): the result equals the parts concatenated and sorted by index, with parts whose
    columns differ (one lacks a metric, one has it null-typed) and ranges that span parts."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    from quadmpc.sim.studies import parquet_files, store

    monkeypatch.setattr(parquet_files, "SORT_CHUNK_ROWS", 7)  # many ranges over 60 rows
    rng = np.random.default_rng(4)
    order = rng.permutation(60)
    parts = []
    for k, chunk in enumerate(np.array_split(order, 4)):
        cols = {"index": pa.array(chunk, pa.int64()), "status": ["ok"] * len(chunk)}
        if k != 1:
            cols["m"] = pa.array(chunk * 0.5) if k != 2 else pa.nulls(len(chunk))
        parts.append(pa.table(cols))
    files = []
    for k, t in enumerate(parts):
        f = tmp_path / f"p{k}.parquet"
        pq.write_table(t, f, row_group_size=5)
        files.append(f)
    out = tmp_path / "runs.parquet"
    parquet_files._write_sorted(files, out, tmp_path, {store.DIGEST_KEY: "d"})
    got = pq.read_table(out)
    want = parquet_files._concat(parts)
    want = want.take(pc.sort_indices(want["index"]))
    assert got.column_names == want.column_names
    assert got.to_pylist() == want.to_pylist()
    assert got["index"].to_pylist() == list(range(60))
    assert (got.schema.metadata or {})[store.DIGEST_KEY] == b"d"
    assert len(pq.ParquetFile(out).metadata.to_dict()["row_groups"]) == -(-60 // 7)


MIXED = """
name = "mixed"
base = "pulse"
seed = 2
runs = 2
[set]
duration = 0.1
settle_time = 0.0
"run.mode" = "ideal"
[grid]
"run.controller" = ["mpc", "px4"]
"""


def _parts_of(text, folder):
    """The study's runs as a study writes them (its own Table, as ``_prepare`` makes it), one
    part per row: an mpc run (``px4_rate_hz`` null), a px4 run (a number), then a killed run
    (every metric null). The study's Table."""
    from quadmpc.sim.studies import engine

    p = folder / "study.toml"
    folder.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    st = spec.read(p, NAMES)
    table = runner._prepare(folder / "out" / st.name, st, resume=False)
    table.add_factor_names(st.factors(0))
    runs = [r.build() for r in spec.Runs(st, range(st.total))]
    for s in runs[0], runs[2]:  # the first draw of each controller
        table.add([engine.execute(s)])
        table.flush(wait=True)
    table.add([engine.killed_row(runs[3], "killed")], specs=[runs[3]])
    table.flush(wait=True)
    return table


def test_every_part_and_the_table_have_one_schema_with_each_metrics_real_type(tmp_path):
    """Audit 3 item 13: a metric null in one part was typed null there and double in the next,
    so whole-table reads of runs.parts/ (pyarrow.dataset, DuckDB, polars) failed, also over two
    studies; runs.parquet typed a metric null throughout as null. Now every part has the one
    schema the metrics declare (quadmpc.sim.run.metrics.Metrics)."""
    import duckdb

    a = _parts_of(MIXED, tmp_path / "a")
    b = _parts_of(MIXED.replace('["mpc", "px4"]', '["px4", "mpc"]'), tmp_path / "b")
    files = sorted(a.parts.glob("*.parquet"))
    assert len(files) == 3
    schemas = {pq.read_schema(f).remove_metadata() for f in files}
    assert len(schemas) == 1, "every part has the same schema"
    got = ds.dataset(a.parts, format="parquet").to_table()
    assert sorted(got["index"].to_pylist()) == [0, 2, 3]
    px4 = dict(zip(got["index"].to_pylist(), got["px4_rate_hz"].to_pylist(), strict=True))
    assert px4[0] is None and px4[2] > 0 and px4[3] is None
    both = ds.dataset([str(f) for f in (*files, *b.parts.glob("*.parquet"))]).to_table()
    assert both.num_rows == 6
    con = duckdb.connect()
    glob = str(tmp_path / "*" / "out" / "mixed" / store.PARTS_DIR / "*.parquet")
    rows = con.execute(f"SELECT * FROM read_parquet('{glob}')").fetchall()
    assert len(rows) == 6
    try:
        import polars as pl
    except ImportError:
        pl = None
    if pl is not None:
        assert pl.scan_parquet(glob).collect().height == 6
    a.compact()
    final = pq.read_schema(a.path).remove_metadata()
    assert final == next(iter(schemas))
    from quadmpc.sim.run.metrics import metric_types
    from quadmpc.sim.studies import columns

    declared = metric_types()
    for name, hint in declared.items():
        want = pa.string() if hint not in (float, int, bool, str) else columns._ARROW[hint]
        assert final.field(name).type == want, name
    assert not [f.name for f in final if pa.types.is_null(f.type)]
    assert pq.read_table(a.path)["heading_error_rms_deg"].type == pa.float64()  # null throughout


@pytest.mark.parametrize("with_table", [False, True])
def test_a_garbage_part_is_named_by_resume_not_runs_parquet(tmp_path, with_table):
    """Audit 3 item 14: a garbage file in runs.parts/ made --resume blame runs.parquet (which
    did not exist). The message names the file that cannot be read and what to do with it;
    nothing is changed."""
    t = _table(tmp_path)
    t.add(_rows(5))
    if with_table:  # a resumed study killed: runs.parquet, and its rows linked in as part 0
        t.compact()
        t = _table(tmp_path)
        t.load(total=10)
        t.start()
        t.add(_rows(5, 5))
    t.flush(wait=True)
    t.close()
    garbage = t.parts / "part-00000007-t0.parquet"
    garbage.write_bytes(b"PAR1 not a Parquet file at all")
    before = {f.name: f.read_bytes() for f in tmp_path.rglob("*") if f.is_file()}
    with pytest.raises(TableError) as err:
        _table(tmp_path).load(total=10)
    msg = str(err.value)
    assert msg.startswith(f"--resume: cannot read {garbage} ("), msg
    assert "runs.parquet" not in msg
    assert f"move it out of {store.PARTS_DIR}/" in msg and "another --out" in msg
    assert {f.name: f.read_bytes() for f in tmp_path.rglob("*") if f.is_file()} == before


def test_read_partial_reads_while_parts_are_merged_away(tmp_path, monkeypatch):
    """Audit 3 item 13: a part merged away between listing the folder and reading it gave a
    reader FileNotFoundError. read_partial (the documented way to read a running study) lists
    and reads again, and leaves out the parts a merged part replaces (no row twice)."""
    monkeypatch.setattr(store, "FLUSH_INTERVAL_S", 0.0)
    t = _table(tmp_path)
    for k in range(store.MERGE_FANIN - 1):
        t.add(_rows(10, 10 * k))
        t.flush(wait=True)
    real = ds.dataset
    merged = []

    def dataset(*args, **kw):  # the study writes its 8th part, merging all 8, right now
        if not merged:
            merged.append(True)
            t.add(_rows(10, 70))
            t.flush(wait=True)
            assert len(list(t.parts.iterdir())) == 1
        return real(*args, **kw)

    monkeypatch.setattr(ds, "dataset", dataset)
    got = store.read_partial(tmp_path)
    assert merged and sorted(got["index"].to_pylist()) == list(range(80))
    monkeypatch.setattr(ds, "dataset", real)
    (part,) = list(t.parts.iterdir())  # as if killed between a merge and its clean-up:
    first = json.loads(pq.read_schema(part).metadata[store.REPLACES_KEY])[0]
    pq.write_table(pq.read_table(part).slice(0, 10), t.parts / first)
    assert sorted(store.read_partial(tmp_path)["index"].to_pylist()) == list(range(80))
