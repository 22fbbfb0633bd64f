"""CHANGELOG.md follows Keep a Changelog 1.1.0 (https://keepachangelog.com/en/1.1.0/).

The rules checked here are that format's: a ``# Changelog`` title and a paragraph naming the
format and Semantic Versioning; ``## [Unreleased]`` first, then released versions as
``## [X.Y.Z] - YYYY-MM-DD``, newest first (descending semver, ISO 8601 dates that do not go
forward in time); inside a version only the six change types (Added, Changed, Deprecated,
Removed, Fixed, Security), each at most once and none empty; every change one line starting
with ``- ``. The project's own rule for the file: a change is one short line in the user's words
(no commit hashes, no wrapped continuation lines). And the release on top is the version the
package reports: ``importlib.metadata.version("quadmpc")`` and ``quadmpc --version`` in a
fresh process.
"""

import itertools
import re
import subprocess
import sys
from datetime import date
from importlib.metadata import version
from pathlib import Path

import pytest

CHANGE_TYPES = ("Added", "Changed", "Deprecated", "Removed", "Fixed", "Security")
# Semantic Versioning 2.0.0's regular expression (semver.org, "Is there a suggested regular
# expression"), without build metadata, which has no precedence.
SEMVER = re.compile(
    r"(0|[1-9]\d*)\.(0|[1-9]\d*)\.(0|[1-9]\d*)"
    r"(?:-((?:0|[1-9]\d*|\d*[a-zA-Z-][0-9a-zA-Z-]*)(?:\.(?:0|[1-9]\d*|\d*[a-zA-Z-][0-9a-zA-Z-]*))*))?"
)
RELEASE = re.compile(rf"## \[(?P<v>{SEMVER.pattern})\] - (?P<d>\d{{4}}-\d{{2}}-\d{{2}})")
LINK_DEF = re.compile(r"\[(?P<label>[^\]]+)\]: \S+")
# A commit hash: 7-40 hex digits with at least one digit and one letter a-f.
HASH = re.compile(r"\b(?=[0-9a-f]*\d)(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}\b")
MAX_ENTRY = 160  # characters: one short sentence, never a paragraph on one line


def _root() -> Path:
    for folder in Path(__file__).resolve().parents:
        if (folder / "pyproject.toml").is_file():
            return folder
    raise AssertionError("no pyproject.toml above the tests")


def _precedence(v: str) -> tuple:
    """Semantic Versioning 2.0.0 section 11: numbers compare numerically, a pre-release
    version has lower precedence than its release, identifiers compare one by one."""
    m = SEMVER.fullmatch(v)
    assert m, v
    core = tuple(int(m.group(i)) for i in (1, 2, 3))
    if m.group(4) is None:
        return (core, (1,))
    parts = tuple((0, int(p), "") if p.isdigit() else (1, 0, p) for p in m.group(4).split("."))
    return (core, (0, parts))


def parse(text: str) -> tuple[list[tuple[str, date | None, dict[str, list[str]]]], list[str]]:
    """The versions (name, date, change type -> entries) and the problems found.

    Every rule of the module docstring that can be seen in the text is checked here; an empty
    problem list means the file is in Keep a Changelog form.
    """
    problems: list[str] = []
    lines = text.splitlines()
    if not lines or lines[0] != "# Changelog":
        problems.append("line 1 must be '# Changelog'")
    head = "\n".join(lines[: next((i for i, s in enumerate(lines) if s.startswith("## ")), 0)])
    for needle in ("keepachangelog.com/en/1.1.0", "semver.org"):
        if needle not in head:
            problems.append(f"the header paragraph must link {needle}")
    versions: list[tuple[str, date | None, dict[str, list[str]]]] = []
    section: str | None = None
    links: list[str] = []
    for n, line in enumerate(lines, start=1):
        if n == 1 or (not versions and not line.startswith("## ")):
            continue  # the title and the header paragraph
        if line.startswith("## "):
            if line == "## [Unreleased]":
                if versions:
                    problems.append(f"line {n}: [Unreleased] must come first")
                versions.append(("Unreleased", None, {}))
            elif m := RELEASE.fullmatch(line):
                try:
                    day = date.fromisoformat(m.group("d"))
                except ValueError:
                    problems.append(f"line {n}: {m.group('d')} is no date")
                    day = None
                versions.append((m.group("v"), day, {}))
            else:
                problems.append(f"line {n}: a version heading is '## [X.Y.Z] - YYYY-MM-DD': {line}")
                versions.append((line, None, {}))
            section = None
        elif line.startswith("### "):
            name = line[4:]
            if name not in CHANGE_TYPES:
                problems.append(f"line {n}: {name!r} is not one of {', '.join(CHANGE_TYPES)}")
            if name in versions[-1][2]:
                problems.append(f"line {n}: a second '{name}' in {versions[-1][0]}")
            versions[-1][2][name] = []
            section = name
        elif line.startswith("#"):
            problems.append(f"line {n}: only '##' versions and '###' change types: {line}")
        elif LINK_DEF.fullmatch(line):
            links.append(LINK_DEF.fullmatch(line).group("label"))
        elif line.startswith("- "):
            if section is None:
                problems.append(f"line {n}: an entry outside a change type")
                continue
            if links:
                problems.append(f"line {n}: an entry after the link definitions")
            versions[-1][2][section].append(line[2:])
            if len(line) > MAX_ENTRY:
                problems.append(f"line {n}: {len(line)} characters (at most {MAX_ENTRY})")
            if HASH.search(line):
                problems.append(f"line {n}: a commit hash ({HASH.search(line).group()})")
        elif line.strip():
            problems.append(f"line {n}: not '- ' entry, heading or blank (a wrapped line?)")
    if not versions or versions[0][0] != "Unreleased":
        problems.append("no '## [Unreleased]' section first")
    for name, _, sections in versions:
        for kind, entries in sections.items():
            if not entries:
                problems.append(f"{name}: '### {kind}' has no entry")
    released = [(v, d) for v, d, _ in versions[1:] if SEMVER.fullmatch(v)]
    for (newer, d_newer), (older, d_older) in itertools.pairwise(released):
        if _precedence(newer) <= _precedence(older):
            problems.append(f"versions out of order: {newer} above {older}")
        if d_newer and d_older and d_newer < d_older:
            problems.append(f"dates out of order: {newer} ({d_newer}) above {older} ({d_older})")
    if links:  # optional in the format; when given, one per version heading and no other
        names = [v for v, _, _ in versions]
        if sorted(links) != sorted(names):
            problems.append(f"link definitions {links} do not match the versions {names}")
    return versions, problems


def test_changelog_is_in_keep_a_changelog_form():
    versions, problems = parse((_root() / "CHANGELOG.md").read_text(encoding="utf-8"))
    assert not problems, "\n".join(problems)
    assert len(versions) >= 2, "no released version below [Unreleased]"


@pytest.mark.slow
def test_newest_release_is_the_package_version():
    versions, _ = parse((_root() / "CHANGELOG.md").read_text(encoding="utf-8"))
    released = [v for v, _, _ in versions[1:]]
    assert released, "no released version"
    assert released[0] == version("quadmpc")
    exe = Path(sys.executable).parent / "quadmpc"
    assert exe.is_file(), f"the console script {exe} is not installed"
    res = subprocess.run([str(exe), "--version"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == f"quadmpc {released[0]}"


GOOD = """# Changelog

All notable changes to this project will be documented in this file.

The format is based on [Keep a Changelog](https://keepachangelog.com/en/1.1.0/),
and this project adheres to [Semantic Versioning](https://semver.org/spec/v2.0.0.html).

## [Unreleased]

## [1.0.0] - 2026-01-02

### Added
- A thing.

### Fixed
- Another thing.

## [1.0.0-rc.1] - 2026-01-01

### Added
- A first thing.
"""


def test_a_file_in_the_format_passes():
    versions, problems = parse(GOOD)
    assert problems == []
    assert [v for v, _, _ in versions] == ["Unreleased", "1.0.0", "1.0.0-rc.1"]
    assert versions[1][2] == {"Added": ["A thing."], "Fixed": ["Another thing."]}


@pytest.mark.parametrize(
    ("edit", "problem"),
    [
        (("### Fixed", "### Fixed (the audit)"), "is not one of"),
        (("- Another thing.", "- Another thing, wrapped\n  onto a second line."), "wrapped"),
        (("- A thing.", "* A thing."), "wrapped"),
        (("## [1.0.0] - 2026-01-02", "## [0.9.0] - 2026-01-02"), "versions out of order"),
        (("## [1.0.0] - 2026-01-02", "## [1.0.0] - 2025-12-31"), "dates out of order"),
        (("## [1.0.0] - 2026-01-02", "## [1.0.0] - 2026-02-30"), "is no date"),
        (("## [1.0.0] - 2026-01-02", "## [1.0.0] - the paper"), "a version heading"),
        (("## [Unreleased]\n", ""), "[Unreleased]"),
        (("- A thing.", "- A thing (b77352e)."), "commit hash"),
        (("- A thing.", "- A thing" + " and more" * 20 + "."), "characters"),
        (("### Fixed\n- Another thing.\n", "### Fixed\n"), "has no entry"),
        (("### Fixed", "### Added"), "a second 'Added'"),
        (("(https://keepachangelog.com/en/1.1.0/)", "(https://example.org/)"), "keepachangelog"),
        (("- A first thing.\n", "- A first thing.\n\n[1.0.0]: v1.0.0\n"), "link definitions"),
    ],
)
def test_each_rule_is_enforced(edit, problem):
    old, new = edit
    assert old in GOOD
    _, problems = parse(GOOD.replace(old, new, 1))
    assert any(problem in p for p in problems), problems
