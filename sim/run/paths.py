"""The files a user names (``[reference] path``, ``[vehicle] model``, a controller's
``FILE.py:factory``, ``--out``): made absolute by one rule, and a path that cannot be resolved
refused with a :class:`~quadmpc.errors.ConfigError` naming the setting.

A loop of symbolic links (``a -> b -> a``, or a link to itself) is the case that needs this:
:meth:`pathlib.Path.resolve` raises ``RuntimeError("Symlink loop from ...")`` on it up to Python
3.12 and returns it unresolved from 3.13 on, so the loop is found by ``stat`` (``ELOOP``), the
same on every version. A file that is merely missing is not refused here: its reader names it
(``no such file``), as before.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

from quadmpc.errors import ConfigError


def _loop(name: str, path: Path) -> ConfigError:
    return ConfigError(
        f": {path}: a loop of symbolic links (it leads, link after link, back to itself, "
        "never to a file or folder)",
        field=name,
    )


def resolve_path(name: str, path: str | os.PathLike[str], base: Path | None = None) -> Path:
    """``path`` (``~`` expanded) taken from ``base`` when relative (the working folder without
    one), absolute and with its symbolic links resolved.

    Parameters
    ----------
    name : str
        The setting, for the message (``reference.path``, ``vehicle.model``, ``--out``).
    path : str or PathLike
        The path as the user gave it.
    base : Path or None
        The folder a relative path is taken from (a scenario file's); None: the working folder.

    Raises
    ------
    ConfigError
        If the path is a loop of symbolic links, or goes through one (``ELOOP``), or cannot be
        resolved at all; the message names ``name`` and the path.
    """
    p = Path(path).expanduser()
    if base is not None and not p.is_absolute():
        p = Path(base) / p
    try:
        os.stat(p)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise _loop(name, p) from None
        # anything else (a missing file, a folder that cannot be read) is its reader's to name
    except ValueError:  # an embedded NUL byte
        raise ConfigError(
            f": {str(p)!r} is not a file path (it holds a NUL byte)", field=name
        ) from None
    try:
        return p.resolve()
    except RuntimeError:  # Python <= 3.12: a loop (that appeared after the stat above)
        raise _loop(name, p) from None
    except OSError as exc:
        raise ConfigError(f": cannot resolve {p}: {exc.strerror or exc}", field=name) from None


def check_out(out: str | os.PathLike[str], name: str = "--out") -> Path:
    """``--out`` (``name``), the folder results go into, as a Path: refused (ConfigError) when it
    is a loop of symbolic links, or exists and is not a folder. It need not exist yet."""
    out = Path(out)
    resolve_path(name, out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f": {out} exists and is not a folder", field=name)
    return out
