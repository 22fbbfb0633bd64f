"""MkDocs hook: the changelog page is CHANGELOG.md at the repository's root, included whole.

``docs/changelog.md`` holds the marker line ``<!-- quadmpc:changelog -->``; the hook puts the
file's text there when the page is read, so the site and the file cannot differ.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

MARKER = "<!-- quadmpc:changelog -->"
ROOT = Path(__file__).resolve().parents[2]


def on_page_markdown(markdown: str, **kwargs: Any) -> str:
    """Replace the marker by CHANGELOG.md."""
    if MARKER in markdown:
        markdown = markdown.replace(MARKER, (ROOT / "CHANGELOG.md").read_text())
    return markdown
