"""The documentation's examples (README.md and the site's pages, docs/*.md) do what the text
around them says (tests/project/test_docs.py runs every block; here, what they claim)."""

import json
import re
import tomllib
from pathlib import Path

import pytest

from quadmpc.sim.cli import main

# make test, not make test-fast: the command, recordings and viewers
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
GUIDE = (ROOT / "README.md").read_text()
README = "\n".join(
    p.read_text() for p in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
)
"""The README and every page: what the tests below search."""


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README, flags=re.S)


TOML_BLOCKS = [t for t in _blocks("toml") if not {"grid", "space"} & set(tomllib.loads(t))]
"""The scenario files the docs show (not the study files, nor the tune files)."""
EXIT = {"flip": 3}
"""Exit code of the README's scenario files that are meant to fail (by name); others give 0."""


def test_readme_first_lines_give_the_two_commands():
    first = "\n".join(GUIDE.splitlines()[:6])
    assert "make run" in first and "make test" in first


def test_readme_gives_the_set_up_alone_first():
    """The opening commands start with the set-up alone (``make setup``: the environment, no
    run), before ``make run`` (which also runs the whole reproduction) and ``make test``."""
    (opening,) = re.findall(r"```bash\n(.*?)```", GUIDE, flags=re.S)[:1]
    commands = [line.split("#")[0].strip() for line in opening.splitlines()]
    assert commands[:3] == ["make setup", "make run", "make test"], commands
    assert "runs nothing" in opening.splitlines()[0]


def _python_block(marker: str) -> str:
    (code,) = [b for b in _blocks("python") if marker in b]
    return code


def test_readme_python_example_runs(capsys):
    code = _python_block("MPC(MPCConfig(N=70, M=10))")
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)
    res = scope["res"]
    assert res.ok and res.u.shape == (3,) and res.y_pred.shape == (70, 3)
    out = capsys.readouterr().out
    assert "u = [" in out and "m/s^2" in out and "f = [" in out
    # the numbers the text under the snippet quotes
    assert f"u = [{res.u[0]:.4f}, 0, {res.u[2]:.4f}] m/s^2" in README
    assert f"f = [{res.thrust[0]:.4f}, 0, {res.thrust[2]:.4f}] N" in README


def test_readme_has_a_toml_example_per_condition():
    tables = set()
    for text in TOML_BLOCKS:
        tables |= set(tomllib.loads(text))
    assert {"vehicle", "wind", "aero", "sensors", "estimator"} <= tables
    assert any("yaw_deg" in tomllib.loads(t).get("reference", {}) for t in TOML_BLOCKS)


def test_readme_square_example_tracks(tmp_path):
    p = tmp_path / "square.toml"
    (square,) = [t for t in TOML_BLOCKS if tomllib.loads(t).get("name") == "square"]
    p.write_text(square)
    assert main(["run", "--config", str(p), "--out", str(tmp_path / "out")]) == 0
    m = json.loads((tmp_path / "out" / "square-full" / "metrics.json").read_text())
    assert m["violations_cmd"]["count"] == 0
    assert m["rms_error_settled_m"] < 0.5


@pytest.mark.parametrize(
    "text", TOML_BLOCKS, ids=[tomllib.loads(t).get("name", "?") for t in TOML_BLOCKS]
)
def test_readme_toml_example_runs(text, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # where MuJoCo would drop a MUJOCO_LOG.TXT
    d = tomllib.loads(text)
    name = d["name"]
    p = tmp_path / f"{name}.toml"
    p.write_text(text)
    code = main(["run", "--config", str(p), "--out", str(tmp_path / "out")])
    assert code == EXIT.get(name, 0)
    # <name>-<mode>, and the tags of what the example sets (another inner loop: its label)
    (folder,) = (tmp_path / "out").iterdir()
    assert folder.name.startswith(f"{name}-{d.get('run', {}).get('mode', 'full')}")
    m = json.loads((folder / "metrics.json").read_text())
    assert (folder / "timeseries.csv").exists() and (folder / "config.toml").exists()
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    if code == 3:
        assert m["status"] == "diverged" and m["diverged_at_s"] is not None
        assert m["diverged_cause"]
    else:
        assert m["status"] == "ok" and m["diverged_at_s"] is None
        assert m["violations_cmd"]["count"] == 0
    # what the README says about these examples
    if name == "heading":
        assert m["heading_error_max_deg"] < 1e-7
    if name == "heavier":
        assert (m["vehicle_mass_kg"], m["mpc_mass_kg"]) == (1.2, 1.0)
    if name == "windy":
        assert m["wind_mean_mps"] == 2.0 and m["wind_beyond_limits"] is False
    if name == "kalman":
        assert 0 < m["estimation_error_rms_m"] < 0.02


def test_model_readme_rotor_drag_matches_the_mjcf():
    from quadmpc.sim.conditions.aero import DEFAULT_DRAG
    from quadmpc.sim.run.model import load_model, vehicle_params

    text = (Path(__file__).resolve().parents[2] / "models" / "quadrotor" / "README.md").read_text()
    k = vehicle_params(load_model()).rotor_drag
    assert tuple(k) == DEFAULT_DRAG
    assert f'data="{k[0]:g} {k[1]:g} {k[2]:g}"' in text
    assert f'data="{k[0]:g} {k[1]:g} {k[2]:g}"' in README
    for name in ("LICENSE", "CHANGELOG.md", "quadrotor.png"):
        assert f"`{name}`" in text


def test_readme_reads_runs_parquet_with_pyarrow(tmp_path, monkeypatch, capsys):
    """The runs.parquet snippet, on the README's own example study (shortened to 1 s runs)."""
    (study,) = re.findall(r"~~~toml\n(.*?)~~~", README, flags=re.S)
    short = study.replace("duration = 4.0", "duration = 1.0")
    short = short.replace("settle_time = 2.0", "settle_time = 0.5")
    assert short.count("= 1.0") > study.count("= 1.0")  # both replaced
    monkeypatch.chdir(tmp_path)  # the snippet reads results/robust-pulse/runs.parquet
    (tmp_path / "robust.toml").write_text(short)
    assert main(["study", "robust.toml", "--engine", "serial"]) == 0
    capsys.readouterr()
    scope: dict = {}
    exec(compile(_python_block("runs.parquet"), "README.md", "exec"), scope)
    out = capsys.readouterr().out.splitlines()
    assert scope["runs"].num_rows == 8 and scope["ok"].num_rows == 8  # 2 N x 2 modes x 2 draws
    assert out[0].startswith("8 runs; columns ['index', 'point', 'draw', 'seed'")
    assert out[1].startswith("8 ok, rms settled ")
    assert scope["worst"]["max_tilt_act_deg"] == max(scope["ok"]["max_tilt_act_deg"].to_pylist())
    assert out[2].startswith("worst tilt: run ")


def test_readme_run_names_are_what_the_command_writes(monkeypatch, tmp_path):
    """Every ``quadmpc run ... # -> results/NAME/`` line of the README names the folder that
    command writes (the run itself replaced by a record of its name)."""
    from types import SimpleNamespace

    from quadmpc.sim.run import execute
    from quadmpc.sim.run.cascade import RunResult

    names: list[str] = []

    def fake_run_one(sc, settings, out, label, **kwargs):
        names.append(RunResult.name.fget(SimpleNamespace(scenario=sc, settings=settings)))
        return {"status": "ok"}, SimpleNamespace(name=names[-1])

    monkeypatch.setattr(execute, "run_one", fake_run_one)
    lines = re.findall(r"^quadmpc run ([^#\n]*?)\s+#[^\n]*?-> results/([^/\s]+)/", README, re.M)
    assert len(lines) >= 6
    for argv, name in lines:
        names.clear()
        assert main(["run", *argv.split(), "--out", str(tmp_path / "o")]) == 0, argv
        assert names == [name], argv


def test_readme_cone_cost_matches_its_table():
    """The claim under the constraint-set table: the cone's median solve time against the
    square pyramid's, over the full-mode rows the README prints."""
    medians: dict[tuple[str, str], float] = {}
    for row in re.findall(r"^\| (.+?) \| full \| (pyramid 4|cone) \| (.+) \|$", README, re.M):
        case, label, rest = row
        solve = rest.split(" | ")[-2]  # "median / p99 [us]"
        medians[(case, label)] = float(solve.split(" / ")[0])
    cases = {c for c, _ in medians}
    assert cases == {"pulse", "spiral", "spiral (preview)", "abrupt"}
    ratios = [medians[(c, "cone")] / medians[(c, "pyramid 4")] for c in cases]
    lo, hi = re.search(r"The exact cone costs ([\d.]+)-([\d.]+) times", README).groups()
    assert (f"{min(ratios):.1f}", f"{max(ratios):.1f}") == (lo, hi)


def test_readme_robustness_line_names_what_the_study_draws():
    """The README's one-line comment on ``quadmpc study robustness`` against the built-in study:
    every random factor is named, and the filter it turns on."""
    from quadmpc.sim.studies.builtin import BUILTIN

    study = tomllib.loads(BUILTIN["robustness"])
    words = {
        "initial_position": "start",
        "mpc.phi_max_deg": "tilt limit",
        "run.rotor_lag_tau": "rotor lag",
        "vehicle.mass_kg": "mass",
        "wind.mean": "wind",
        "sensors.position_noise_m": "mocap noise",
    }
    assert set(study["random"]) == set(words)  # a new factor needs a word here and in README
    (comment,) = re.findall(r"^\| `quadmpc study robustness[^`]*` \| (.*?) \|$", README, re.M)
    assert comment.startswith(f"{study['runs']} draws: ")
    for word in words.values():
        assert word in comment, word
    assert study["set"]["estimator.kind"] == "kalman" and "Kalman filter on" in comment


def test_readme_controller_example_is_the_example_file():
    """The README shows examples/pd_controller.py whole; the file is what the tests fly."""
    root = Path(__file__).resolve().parents[2]
    code = _python_block("class PD:")
    assert code == (root / "examples" / "pd_controller.py").read_text()


# ------------------------------------------------------------------ From Python and pytest
def test_readme_python_api_snippets_run(tmp_path, monkeypatch, capsys):
    """The section's two snippets, as written, and what the text around them says."""
    import quadmpc

    monkeypatch.chdir(tmp_path)
    three = _python_block('quadmpc.run("pulse"')
    assert len([ln for ln in three.splitlines() if ln.strip()]) == 3
    scope: dict = {}
    exec(compile(three, "README.md", "exec"), scope)
    status, settle = capsys.readouterr().out.split()
    assert status == "ok" and settle.startswith("2.46")  # the comment's number
    exec(compile(_python_block("short = quadmpc.run"), "README.md", "exec"), scope)
    assert (tmp_path / "results" / "spiral-full-preview" / "metrics.json").is_file()
    assert scope["rows"].num_rows == 100 and 0 < scope["tilt"] <= 12.0
    with pytest.raises(quadmpc.ConfigError) as exc:
        quadmpc.run("pulse", tilt_margin=-1)
    assert f"`{exc.value}`" in " ".join(README.split())


def test_readme_pytest_snippet_is_the_example():
    """The test shown is examples/test_my_tuning.py's own (tests/api/test_pytest_plugin.py runs
    that file through the installed plugin)."""
    (code,) = [b for b in _blocks("python") if "def test_" in b]
    example = (Path(__file__).resolve().parents[2] / "examples" / "test_my_tuning.py").read_text()
    assert code in example


def test_readme_reads_partial_results_with_pyarrow_dataset(tmp_path, monkeypatch, capsys):
    """The runs.parts snippet, on parts as a running study leaves them: two parts (one row in
    both, as right after a merge), a part being written outside the folder."""
    from quadmpc.sim.studies.store import Table

    monkeypatch.chdir(tmp_path)
    folder = tmp_path / "results" / "robust-pulse"
    t = Table(folder / "runs.parquet", "d", ["rms_error_settled_m"])
    for rows in ([0, 1, 2], [2, 3]):
        t.add(
            [
                {
                    "index": i,
                    "point": 0,
                    "draw": i,
                    "seed": i,
                    "factors": {"mpc.N": 20},
                    "status": "error" if i == 3 else "ok",
                    "metric.rms_error_settled_m": 0.1,
                }
                for i in rows
            ]
        )
        t.flush(wait=True)
    (folder / ".runs.x.parquet.tmp").write_bytes(b"a part being written")
    exec(compile(_python_block("import pyarrow.dataset as ds"), "README.md", "exec"), {})
    assert capsys.readouterr().out == "4 runs done, 1 failed\n"


def test_readme_counts_the_runs_reproduce_does():
    """The README's counts of ``quadmpc reproduce``'s runs (it said 58 where the command ran
    82) are those of the plan the command runs (reproduce.reproduce_runs: the paper's runs, and the
    constraint-set comparison's runs that are not among them)."""
    from quadmpc.sim.run import reproduce

    plan, _, extra = reproduce.reproduce_runs()
    text = " ".join(README.split())
    counts = re.findall(r"`reproduce` \((\d+) runs: the paper's (\d+) and (\d+) for", text)
    counts += re.findall(r"the paper's (\d+) runs and (\d+) more", text)
    totals = re.findall(r"(\d+) runs, the figures and `report.md`", text)
    assert len(counts) == 2 and len(totals) == 1, (counts, totals)
    assert counts[0] == (str(len(plan) + len(extra)), str(len(plan)), str(len(extra)))
    assert counts[1] == (str(len(plan)), str(len(extra)))
    assert totals == [str(len(plan) + len(extra))]
