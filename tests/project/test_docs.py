"""Every code block the documentation shows runs as written (README.md and the site's pages).

The blocks of a page run in the order the page shows them, in one fresh temporary folder per
page that holds a copy of the checkout's ``examples/`` (the pages name files in it, as a reader
in the checkout does), each in a fresh process with the venv's ``bin`` first on ``PATH``:

- ``bash`` blocks: the block is one bash script (``set -e``: every command must succeed); it
  must exit 0, or the code of an ``<!-- exit: N -->`` line just above the block;
- ``console`` blocks: the lines that start with ``$`` are the commands, run the same way;
- ``toml`` blocks: written to the file an ``<!-- file: NAME -->`` line above the block names
  (later blocks of the page may use it), and loaded through the project's own readers: a
  **study** file (one with any of the top-level keys only a study has: ``runs``, ``grid``,
  ``random``, ``set``, ``output``, ``scenario``, ``seed_path``) through the study loader
  ``quadmpc.sim.studies.runner.load`` and the check ``quadmpc study`` makes before its first
  run (``spec.check_first``: every run's configuration read), any other as a **scenario**
  file through ``quadmpc.sim.run.config_file.load``; a **tune** file (one with a ``[space]``)
  through ``quadmpc.sim.studies.tuning.read`` and the check ``quadmpc tune`` makes before its
  first trial (``tuner.check``: every bound and choice flown against the file's own settings);
- ``python`` blocks: executed by the venv's interpreter (``python -c``), exit 0;
- ``text`` blocks: output shown to the reader, not run.

A block in any other language fails (it would be shown and never checked). Exemptions are the
list ``EXEMPT`` below, each with its reason.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
PAGES = [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]
RUN = {"bash", "console", "toml", "python", "text"}
STUDY_KEYS = {"runs", "grid", "random", "set", "output", "scenario", "seed_path"}

EXEMPT = {
    "make setup": "the set-up itself (creates .venv, apt-get installs system packages)",
    "make bench": "the benchmarks take many minutes; each script is on the benchmarks page",
    "xvfb-run": "needs the Debian packages xvfb and mesa-vulkan-drivers (not installed here)",
    "ssh -L": "needs a remote machine to forward its ports from",
    "ray start --head": "starts a Ray cluster, and `ray stop` ends every Ray process of the "
    "machine;"
    " tests/studies/test_study_cluster.py runs the same commands on a private cluster",
    'ds.dataset("results/robust-pulse/runs.parts"': "reads a study while it runs (the parts "
    "folder is gone once it ends); tests/project/test_readme.py runs it on parts as a running "
    "study leaves them",
    "import polars": "polars is not a dependency of quadmpc (the page says so)",
}
"""A block holding the key (a substring) is not run, for the reason given."""

_FENCE = re.compile(r"^(```|~~~)(\w*)[^\n]*\n(.*?)^\1[ \t]*$", re.M | re.S)
_MARK = re.compile(r"<!--\s*(file|exit):\s*(\S+)\s*-->\s*$")


@dataclass(frozen=True)
class Block:
    """A fenced code block of a page: its language, text, line and the markers above it."""

    page: str
    line: int
    lang: str
    code: str
    file: str | None = None
    exit: int = 0


def blocks(text: str, page: str) -> list[Block]:
    """The fenced code blocks of a Markdown text, in order, with their markers."""
    out = []
    for m in _FENCE.finditer(text):
        before = text[: m.start()].rstrip("\n").rsplit("\n", 2)[-2:]
        marks = dict(mk.groups() for ln in before if (mk := _MARK.search(ln)))
        out.append(
            Block(
                page=page,
                line=text.count("\n", 0, m.start()) + 1,
                lang=m.group(2),
                code=m.group(3),
                file=marks.get("file"),
                exit=int(marks.get("exit", 0)),
            )
        )
    return out


def exemption(block: Block) -> str | None:
    for key, reason in EXEMPT.items():
        if key in block.code:
            return reason
    return None


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTEST", "MAKE"))}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env.setdefault("MUJOCO_GL", "egl")
    return env


def run_block(block: Block, folder: Path) -> str | None:
    """Run one block in ``folder``; None if it did what the page says, else why not."""
    where = f"{block.page}:{block.line} ({block.lang})"
    if block.lang not in RUN:
        lang = block.lang or "plain"
        return f"{where}: a {lang!r} block is neither run nor output: use one of {sorted(RUN)}"
    if block.lang == "text":
        return None
    if block.lang == "toml":
        return _load_toml(block, folder, where)
    if block.lang == "python":
        argv = [sys.executable, "-c", block.code]
    else:
        code = block.code
        if block.lang == "console":
            code = "\n".join(ln[1:].lstrip() for ln in code.splitlines() if ln.startswith("$"))
        argv = ["bash", "-e", "-o", "pipefail", "-c", code]
    p = subprocess.run(argv, cwd=folder, env=_env(), capture_output=True, text=True, timeout=300)
    if p.returncode != block.exit:
        tail = (p.stderr or p.stdout).strip().splitlines()[-5:]
        return f"{where}: exit {p.returncode}, the page says {block.exit}:\n" + "\n".join(tail)
    return None


def _load_toml(block: Block, folder: Path, where: str) -> str | None:
    try:
        data = tomllib.loads(block.code)
    except tomllib.TOMLDecodeError as exc:
        return f"{where}: not TOML: {exc}"
    name = block.file or f"_block{block.line}.toml"
    path = folder / name
    path.write_text(block.code)
    kind = "study" if STUDY_KEYS & set(data) else "scenario"
    if "space" in data:
        kind = "tune"  # a study's shape with a [space]
    try:
        if kind == "tune":
            from quadmpc.sim.studies import tuner, tuning

            tuner.check(tuning.read(path))  # what `quadmpc tune` checks before its first trial
        elif kind == "study":
            from quadmpc.sim.studies import runner, spec

            spec.check_first(runner.load(str(path)))  # what `quadmpc study` checks first
        else:
            from quadmpc.sim.run import config_file

            config_file.load(path)
    except Exception as exc:  # the reader's own error, whatever its class
        return f"{where}: the {kind} loader refuses it: {type(exc).__name__}: {exc}"
    return None


def run_page(text: str, page: str, folder: Path) -> tuple[list[str], int, list[str]]:
    """Every block of a page in order: (failures, blocks run, exempted blocks)."""
    failures, exempted, ran = [], [], 0
    for block in blocks(text, page):
        if (reason := exemption(block)) is not None:
            exempted.append(f"{page}:{block.line}: {reason}")
            continue
        ran += 1
        if (why := run_block(block, folder)) is not None:
            failures.append(why)
    return failures, ran, exempted


def _page_folder(tmp_path: Path) -> Path:
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    return tmp_path


@pytest.mark.slow
@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_every_code_block_of_the_page_runs(page, tmp_path):
    t0 = time.monotonic()
    rel = str(page.relative_to(ROOT))
    failures, ran, exempted = run_page(page.read_text(), rel, _page_folder(tmp_path))
    assert not failures, "\n".join(failures)
    print(f"{rel}: {ran} blocks run, {len(exempted)} exempt, {time.monotonic() - t0:.1f} s")


def test_the_exemptions_are_used_and_few():
    """Each exemption matches a block the pages show (a stale one is removed), and they stay a
    small list."""
    shown = [b for p in PAGES for b in blocks(p.read_text(), p.name)]
    for key in EXEMPT:
        assert any(key in b.code for b in shown), f"no block holds {key!r}: drop the exemption"
    assert len(EXEMPT) <= 8


# ------------------------------------------------------------------ the checker can fail
BROKEN = """
```bash
quadmpc run pulse --N 0
```

<!-- exit: 2 -->
```bash
quadmpc run pulse --N 0
```

```toml
name = "bad"
base = "pulse"
[mpc]
horizon = 3
```

<!-- file: s.toml -->
```toml
name = "study"
base = "pulse"
[grid]
"mpc.nope" = [1, 2]
```

```python
raise SystemExit(3)
```

```sh
echo shown, never run
```

```text
any output
```
"""


def test_the_checker_reports_each_kind_of_broken_block(tmp_path):
    """A command with the wrong exit code, a scenario key the reader refuses, a study factor
    the study loader refuses, Python that fails and a block in a language that is never run
    are each one failure; the command the page marks ``exit: 2`` and the output are not."""
    failures, ran, exempted = run_page(BROKEN, "broken.md", tmp_path)
    assert (ran, exempted) == (7, [])
    lines = [f.split("\n")[0] for f in failures]
    assert len(failures) == 5, lines
    assert lines[0].startswith("broken.md:2 (bash): exit 2, the page says 0")
    assert "scenario loader refuses it" in lines[1] and "horizon" in lines[1]
    assert "study loader refuses it" in lines[2] and "mpc.nope" in lines[2]
    assert "(python): exit 3" in lines[3]
    assert "'sh' block is neither run nor output" in lines[4]
    assert (tmp_path / "s.toml").is_file()  # a file marker writes the file


def test_blocks_reads_fences_and_markers():
    text = (
        "x\n<!-- file: a.toml -->\n~~~toml\nk = 1\n~~~\n\n<!-- exit: 3 -->\n```bash\nfalse\n```\n"
    )
    a, b = blocks(text, "p.md")
    assert (a.lang, a.code, a.file, a.exit, a.line) == ("toml", "k = 1\n", "a.toml", 0, 3)
    assert (b.lang, b.code, b.file, b.exit) == ("bash", "false\n", None, 3)


# ------------------------------------------------------------------ the generated pages
def _hook(name: str):
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        f"docs_hook_{name}", DOCS / "hooks" / f"{name}.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_option_reference_lists_every_option_each_help_prints():
    """Each command's section of the reference holds every option its ``--help`` prints (the
    help text, formatted by argparse, against the reference built from the parser's actions)."""
    from quadmpc.sim import cli

    reference = _hook("reference")
    text = reference.options_markdown()
    sections = dict(re.findall(r"^### `([^`]+)`\n(.*?)(?=^### |\Z)", text, re.M | re.S))
    ap = cli._parser()
    commands = {"quadmpc": ap}
    (sub,) = [a for a in ap._actions if a.__class__.__name__ == "_SubParsersAction"]
    commands |= {f"quadmpc {name}": p for name, p in sub.choices.items()}
    assert set(sections) == set(commands)
    for command, parser in commands.items():
        flags = set(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", parser.format_help())) - {"--help"}
        listed = set(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", sections[command]))
        assert flags <= listed, (command, sorted(flags - listed))
    assert "--tilt-margin" in sections["quadmpc run"] and "--engine" in sections["quadmpc study"]


@pytest.mark.parametrize(
    "table, toml",
    [
        ("top level", ""),
        ("[mpc]", "[mpc]\n"),
        ("[run]", "[run]\n"),
        ("[attitude]", "[attitude]\n"),
        ("[vehicle]", "[vehicle]\n"),
        ("[wind]", "[wind]\n"),
        ("[aero]", "[aero]\n"),
        ("[sensors]", "[sensors]\n"),
        ("[estimator]", "[estimator]\n"),
        ("[[disturbance]]", "[[disturbance]]\n"),
    ],
)
def test_the_scenario_key_reference_is_what_the_reader_accepts(table, toml, tmp_path):
    """The keys the reference lists for a table are the keys the scenario reader names as
    allowed when it refuses an unknown one (its own error message, the user's view)."""
    from quadmpc.errors import ConfigError
    from quadmpc.sim.run import config_file

    listed = {r["key"] for r in dict(_hook("reference").scenario_keys())[table]}
    path = tmp_path / "k.toml"
    path.write_text(f'name = "k"\nbase = "pulse"\n{toml}not_a_key = 1\n')
    with pytest.raises(ConfigError) as exc:
        config_file.load(path)
    allowed = set(str(exc.value).split("allowed keys: ")[1].split(", "))
    if table == "top level":  # the top level's list also names the sections
        allowed -= {"reference", "disturbance", "mpc", "run", "attitude", "controller", "inner"}
        allowed -= {"vehicle", "wind", "aero", "sensors", "estimator"}
        allowed -= {"world", "obstacles", "gates", "vehicles", "avoid"}  # the shared sky's
    assert listed == allowed


def test_the_benchmark_tables_are_the_json_files_numbers(tmp_path):
    """The tables of a results file show its values (a number as 4 significant digits, samples
    as their count), and leave out the keys of a comparison with another checkout."""
    bench = _hook("benchmarks")
    (tmp_path / "b.json").write_text(
        '{"what": "x", "median_s": 0.123456, "wall_s": [1.0, 2.0, 3.0], "baseline_commit": "abc",'
        ' "backends": {"piqp": {"step_us": 84.25, "iterations": 5},'
        ' "daqp": {"step_us": 9.9, "iterations": 1}}}'
    )
    md = bench.bench_tables("b", results=tmp_path)
    assert "| `median_s` | 0.1235 |" in md and "| `wall_s` | 3 samples |" in md
    assert "| backends | step_us | iterations |" in md
    assert "| piqp | 84.25 | 5 |" in md and "| daqp | 9.9 | 1 |" in md
    assert "abc" not in md and "baseline" not in md
    for name in sorted(p.stem for p in (ROOT / "bench" / "results").glob("*.json")):
        assert f"<!-- quadmpc:bench {name} -->" in (DOCS / "benchmarks.md").read_text(), name


def test_the_site_builds_offline():
    """No web font (Material's default fetches Google Fonts) and no plugin but the two that
    read only the checkout."""
    text = (ROOT / "mkdocs.yml").read_text()
    assert re.search(r"^  font: false$", text, re.M)
    plugins = re.search(r"^plugins:\n((?:  .*\n)+)", text, re.M).group(1)
    assert re.findall(r"^  - (\w+)", plugins, re.M) == ["search", "mkdocstrings"]


def test_the_readme_is_a_short_guide_whose_links_resolve():
    """README.md: at most 250 lines, a picture from docs/figures, every relative link to a file
    of the checkout (the site's pages among them), and the command that builds the site."""
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 250
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    local = [link for link in links if "://" not in link]
    assert any(link.startswith("docs/figures/") and link.endswith(".png") for link in local)
    pages = {f"docs/{p.name}" for p in DOCS.glob("*.md")} - {"docs/changelog.md", "docs/index.md"}
    assert pages <= set(local)  # the README links every page (the home page is its twin)
    for link in local:
        assert (ROOT / link).is_file(), link
    assert "make docs" in text
