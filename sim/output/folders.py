"""Write a run to ``<out>/<run-name>/``: timeseries.csv, metrics.json, config.toml,
commands.csv.

A run folder is written under a temporary name and renamed into place only when every file is
complete, so a failed or interrupted run never overwrites an earlier run's results.

Temporary names carry the writer's process id: ``.<name>.<pid>.<random>.tmp`` (folders and
files) and ``.<name>.old-<pid>`` (results being replaced). A process killed outright (SIGKILL,
power loss) leaves them behind; :func:`remove_stale_temps` removes those whose process is gone.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import shutil
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from quadmpc.sim.run import config_file
from quadmpc.sim.run.metrics import compute, tilt_deg, yaw_deg
from quadmpc.sim.run.result import RunResult

CSV_COLUMNS = (
    "t",
    "x",
    "y",
    "z",
    "vx",
    "vy",
    "vz",
    "x_ref",
    "y_ref",
    "z_ref",
    "fx_cmd",
    "fy_cmd",
    "fz_cmd",
    "f_cmd",
    "tilt_cmd_deg",
    "f_act",
    "tilt_act_deg",
    "mrp_ref_x",
    "mrp_ref_y",
    "mrp_ref_z",
    "qp_status",
    "qp_iter",
    "qp_us",
    "ctrl_us",
    # conditions beyond the paper (issue 7): what the MPC used, the air, the heading
    "x_est",
    "y_est",
    "z_est",
    "vx_est",
    "vy_est",
    "vz_est",
    "wind_x",
    "wind_y",
    "wind_z",
    "fx_drag",
    "fy_drag",
    "fz_drag",
    "yaw_ref_deg",
    "yaw_deg",
)


def mpc_rate_table(run: RunResult) -> dict[str, np.ndarray]:
    """The MPC-rate columns of ``timeseries.csv`` as arrays (one row per MPC step).

    f_act and tilt_act_deg are the real thrust during the first physics step after each MPC
    update (in ideal mode, the applied force).
    """
    spm = round(run.mpc_config.ts / run.dt)
    fa = run.f_act[::spm][: run.t.size]
    return {
        "t": run.t,
        "x": run.x[:, 0],
        "y": run.x[:, 2],
        "z": run.x[:, 4],
        "vx": run.x[:, 1],
        "vy": run.x[:, 3],
        "vz": run.x[:, 5],
        "x_ref": run.r_d[:, 0],
        "y_ref": run.r_d[:, 1],
        "z_ref": run.r_d[:, 2],
        "fx_cmd": run.f_cmd[:, 0],
        "fy_cmd": run.f_cmd[:, 1],
        "fz_cmd": run.f_cmd[:, 2],
        "f_cmd": np.linalg.norm(run.f_cmd, axis=1),
        "tilt_cmd_deg": tilt_deg(run.f_cmd),
        "f_act": np.linalg.norm(fa, axis=1),
        "tilt_act_deg": tilt_deg(fa),
        "mrp_ref_x": run.mrp_ref[:, 0],
        "mrp_ref_y": run.mrp_ref[:, 1],
        "mrp_ref_z": run.mrp_ref[:, 2],
        "qp_status": run.qp_status,
        "qp_iter": run.qp_iter,
        "qp_us": run.qp_time * 1e6,
        "ctrl_us": (
            run.ctrl_time_row * 1e6
            if run.ctrl_time_row is not None
            else np.full(run.t.size, np.nan)
        ),
        "x_est": run.x_est[:, 0],
        "y_est": run.x_est[:, 2],
        "z_est": run.x_est[:, 4],
        "vx_est": run.x_est[:, 1],
        "vy_est": run.x_est[:, 3],
        "vz_est": run.x_est[:, 5],
        "wind_x": run.wind[:, 0],
        "wind_y": run.wind[:, 1],
        "wind_z": run.wind[:, 2],
        "fx_drag": run.f_drag[:, 0],
        "fy_drag": run.f_drag[:, 1],
        "fz_drag": run.f_drag[:, 2],
        "yaw_ref_deg": np.degrees(run.yaw_ref),
        "yaw_deg": yaw_deg(run.quat[::spm][: run.t.size]),
    }


COMMAND_COLUMNS = ("t", "fx_cmd", "fy_cmd", "fz_cmd", "f_cmd", "tilt_cmd_deg", "ctrl_us")
"""Columns of ``commands.csv``: every command of the run's controller, one row per ``update``
at its own period (PX4's 50 Hz, or Ts), where ``timeseries.csv`` holds the one in force at each
MPC step t_k."""


def command_table(run: RunResult) -> dict[str, np.ndarray]:
    """The columns of ``commands.csv`` (empty when the run kept no controller commands)."""
    f = run.f_cmd_ctrl if run.f_cmd_ctrl is not None else np.zeros((0, 3))
    t = run.t_ctrl if run.t_ctrl is not None else np.zeros(0)
    wall = run.ctrl_time if run.ctrl_time is not None else np.full(len(f), np.nan)
    return {
        "t": t,
        "fx_cmd": f[:, 0],
        "fy_cmd": f[:, 1],
        "fz_cmd": f[:, 2],
        "f_cmd": np.linalg.norm(f, axis=1),
        "tilt_cmd_deg": tilt_deg(f) if len(f) else np.zeros(0),
        "ctrl_us": wall * 1e6,
    }


def _write_csv(
    path: Path, table: dict[str, np.ndarray], columns: tuple[str, ...] = CSV_COLUMNS
) -> None:
    cols = [table[c] for c in columns]
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for row in zip(*cols, strict=True):
            w.writerow(
                [
                    v
                    if isinstance(v, str)
                    else (int(v) if isinstance(v, np.integer) else f"{v:.9g}")
                    for v in row
                ]
            )


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_TEMP_NAME = re.compile(r"^\..+\.(?P<pid>[0-9]+)\.[A-Za-z0-9_]+\.tmp$|^\..+\.old-(?P<old>[0-9]+)$")


def _temp_prefix(target: Path) -> str:
    return f".{target.name}.{os.getpid()}."


def temp_owner(path: Path) -> int | None:
    """The process id in a temporary name of this module (or of the recorder), else None."""
    m = _TEMP_NAME.match(Path(path).name)
    if m is None:
        return None
    return int(m.group("pid") or m.group("old"))


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    except OSError:
        return True  # cannot tell: keep it
    return True


def remove_stale_temps(folder: Path) -> list[Path]:
    """Remove temporary files and folders in ``folder`` whose owner process no longer runs.

    Only names of the form written here (with a process id) are considered; one whose process
    is alive is left alone (it may be another run writing into the same folder). A process id
    reused by an unrelated process keeps its entry too: nothing is removed that might be in use.

    Returns
    -------
    list of Path
        What was removed.
    """
    folder = Path(folder)
    removed: list[Path] = []
    try:
        entries = list(folder.iterdir())
    except OSError:  # no folder yet, or not readable: nothing to clean
        return removed
    for entry in entries:
        pid = temp_owner(entry)
        if pid is None or _alive(pid):
            continue
        try:
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()
        except OSError:
            continue  # best effort: a leftover is no reason to fail the run
        removed.append(entry)
    return removed


def write_file_atomically(target: Path, text: str) -> Path:
    """Write ``text`` to ``target`` through a temporary sibling and a rename."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=_temp_prefix(target), suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual file mode
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


def write_atomically(target: Path, fill: Callable[[Path], None]) -> Path:
    """Create ``target`` (a folder) by filling a temporary sibling and renaming it.

    If ``fill`` raises, the temporary folder is removed and an existing ``target`` is untouched.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=_temp_prefix(target), suffix=".tmp", dir=target.parent))
    old = None
    try:
        fill(tmp)
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; give the usual folder mode
        if target.exists():
            old = target.with_name(f".{target.name}.old-{os.getpid()}")
            target.rename(old)
        tmp.rename(target)
    except BaseException:
        if old is not None and not target.exists():
            old.rename(target)  # put the earlier results back
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
        if old.exists():
            warnings.warn(f"could not remove the replaced results in {old}", stacklevel=2)
    return target


def strict_json(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (JSON has no NaN or Infinity)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [strict_json(v) for v in value]
    return value


def metrics_json(metrics: dict[str, Any]) -> str:
    """metrics.json's text: strict JSON (``allow_nan=False``), non-finite values as null."""
    return json.dumps(strict_json(metrics), indent=2, allow_nan=False) + "\n"


def write_run(
    run: RunResult,
    out: Path,
    name: str | None = None,
    extras: Callable[[Path], None] | None = None,
    metrics: dict[str, Any] | None = None,
) -> tuple[Path, dict[str, Any]]:
    """Write the run's files to ``out/<name>/``; returns the folder and the metrics.

    ``extras(folder)`` may add files (figures, a recording) inside the same atomic write.
    ``metrics``: the run's :func:`compute` already made (else computed here).
    """
    name = name or run.name
    metrics = compute(run) if metrics is None else metrics
    table = mpc_rate_table(run)
    toml_text = config_file.dump(run.scenario, run.settings, run.scenario.name, run.mpc_config)

    def fill(folder: Path) -> None:
        _write_csv(folder / "timeseries.csv", table)
        _write_csv(folder / "commands.csv", command_table(run), COMMAND_COLUMNS)
        (folder / "metrics.json").write_text(metrics_json(metrics))
        (folder / "config.toml").write_text(toml_text, encoding="utf-8")
        if extras is not None:
            extras(folder)

    return write_atomically(Path(out) / name, fill), metrics
