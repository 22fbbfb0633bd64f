"""Processes of this machine read from Linux's /proc (no psutil): what the Ray tests use to end
only the processes they started, never every Ray process of the machine (``ray stop``)."""

from pathlib import Path


def processes_naming(*marks: str, descendants: bool = False) -> set[int]:
    """The processes whose command line holds one of ``marks`` (with ``descendants``: and every
    process below them, which a daemon's command line may not name)."""
    named, parent = set(), {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            line = (d / "cmdline").read_bytes().decode(errors="replace").replace("\0", " ")
            if any(m in line for m in marks):
                named.add(int(d.name))
            if descendants:
                parent[int(d.name)] = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
    found, grew = set(named), descendants
    while grew:
        more = {p for p, pp in parent.items() if pp in found and p not in found}
        found |= more
        grew = bool(more)
    return found
