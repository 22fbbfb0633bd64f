"""Whether two trees of quadmpc fly the same runs bit for bit.

A refactor must not change a single number a run produces. This script flies one fixed set of
configurations -- the paper's four scenarios, an N/M sweep point, the thrust sets, the
conditions (wind, sensors, the Kalman filter, a lighter vehicle, rotor lag), PX4's and the
SE(3) controller, a built-in and a Menagerie vehicle, a study with random factors, and a run
through ``quadmpc run`` in a fresh process -- in this checkout and in another git revision,
and compares what they give: every array of every run (byte for byte), every metric, the run
names, the written ``config.toml`` and ``timeseries.csv``, and the study's table. Only what
measures the machine (wall times, QP and controller times) is left out.

Usage::

    python bench/identical.py --ref main            # this checkout against main
    python bench/identical.py --ref b77352e --out bench/results/identical.json

The other revision is exported with ``git worktree`` and installed (no dependencies, no
build isolation) into a temporary folder that is put first on ``PYTHONPATH``; both sides run
in this interpreter's environment. Exit 0 when everything is identical, 1 when anything
differs (the differences are printed, at most 40 lines, and written to ``--out``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# What a run measures about the machine, not about the flight.
TIMING_FIELDS = ("qp_time", "ctrl_time", "ctrl_time_row", "wall_s")
TIMING_METRICS = (
    "controller_median_us",
    "controller_p99_us",
    "qp_median_us",
    "qp_p99_us",
    "real_time_factor",
    "wall_s",
)
TIMING_COLUMNS = ("qp_us", "ctrl_us")

CONDITIONS = {
    "base": "pulse",
    "duration": 12.0,
    "run": {"mode": "full"},
    "wind": {"mean": [1.0, -0.5, 0.0]},
    "sensors": {"rate_hz": 100.0, "position_noise_m": 0.005, "seed": 3},
    "estimator": {"kind": "kalman"},
    "vehicle": {"mass_kg": 0.95},
}

RUNS: list[tuple[str, object, dict]] = [
    ("pulse", "pulse", {"mode": "full"}),
    ("spiral", "spiral", {"mode": "full"}),
    ("spiral-printed", "spiral-printed", {"mode": "ideal", "preview": True}),
    ("abrupt", "abrupt", {"mode": "full"}),
    ("sweep-point", "pulse", {"mode": "ideal", "N": 40, "M": 5}),
    ("facets-margin", "pulse", {"mode": "full", "facets": 8, "tilt_margin": 2.0}),
    ("circumscribed", "abrupt", {"mode": "full", "constraint": "circumscribed", "solver": "daqp"}),
    ("cone", "abrupt", {"mode": "full", "constraint": "cone"}),
    ("conditions", CONDITIONS, {"rotor_lag": 0.02}),
    ("px4", "spiral", {"mode": "full", "controller": "px4", "px4_rate": 100.0}),
    ("px4-ff", "pulse", {"mode": "full", "controller": "px4", "px4_feedforward": True}),
    ("se3", "spiral", {"mode": "full", "controller": "se3"}),
    ("x2", "pulse", {"mode": "full", "vehicle": "x2"}),
    ("cf2", {"base": "pulse", "duration": 8.0, "run": {"mode": "full"}}, {"vehicle": "cf2"}),
]

STUDY = {
    "name": "identical",
    "base": "pulse",
    "seed": 7,
    "runs": 6,
    "seed_path": "sensors.seed",
    "set": {"run.mode": "full", "duration": 8.0, "sensors.rate_hz": 100.0},
    "random": {
        "mpc.phi_max_deg": {"uniform": [7, 10]},
        "wind.mean": {"normal": {"mean": [0, 0, 0], "std": [1, 1, 0]}},
        "sensors.position_noise_m": {"uniform": [0.0, 0.01]},
    },
}

CLI_RUN = ["run", "pulse", "--mode", "ideal", "--tilt-margin", "2", "--N", "50"]

PROBE = r"""
import csv, hashlib, io, json, os, subprocess, sys, tempfile, warnings
from pathlib import Path
import numpy as np
import quadmpc

cfg = json.loads(sys.argv[1])
out = {"origin": str(Path(quadmpc.__file__).parent), "runs": {}}

def digest(a):
    a = np.ascontiguousarray(a)
    if a.dtype.kind in "OUS":
        return hashlib.sha256(repr(a.tolist()).encode()).hexdigest()
    return f"{a.dtype.str}{a.shape}:" + hashlib.sha256(a.tobytes()).hexdigest()

for label, scenario, settings in cfg["runs"]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = quadmpc.run(scenario, **settings)
    arrays = {}
    for k, v in sorted(vars(r.raw).items()):
        if k in cfg["timing_fields"]:
            continue
        if isinstance(v, np.ndarray):
            arrays[k] = digest(v)
        elif isinstance(v, (int, float, str, bool)) or v is None:
            arrays[k] = repr(v)
    metrics = {k: repr(v) for k, v in sorted(r.metrics.items()) if k not in cfg["timing_metrics"]}
    out["runs"][label] = {"name": r.name, "status": r.status, "arrays": arrays, "metrics": metrics}

with tempfile.TemporaryDirectory() as tmp:
    res = quadmpc.study(cfg["study"], Path(tmp) / "s", jobs=2)
    table = res.table if hasattr(res, "table") else res
    cols = [c for c in table.column_names if not any(t in c for t in cfg["timing_metrics"])]
    out["study"] = {c: repr(table.column(c).to_pylist()) for c in sorted(cols)}

    d = Path(tmp) / "cli"
    p = subprocess.run([os.path.join(os.path.dirname(sys.executable), "quadmpc"), *cfg["cli"],
                        "--out", str(d)], capture_output=True, text=True,
                       env=dict(os.environ))
    entry = {"exit": p.returncode,
             "folders": sorted(x.name for x in d.iterdir()) if d.exists() else []}
    for f in entry["folders"]:
        folder = d / f
        entry["files"] = sorted(x.name for x in folder.iterdir())
        entry["config.toml"] = (folder / "config.toml").read_text()
        rows = list(csv.DictReader(io.StringIO((folder / "timeseries.csv").read_text())))
        keep = [c for c in rows[0] if c not in cfg["timing_columns"]]
        entry["timeseries.csv"] = hashlib.sha256(
            "\n".join(",".join(row[c] for c in keep) for row in rows).encode()).hexdigest()
        m = json.loads((folder / "metrics.json").read_text())
        entry["metrics.json"] = {k: repr(v) for k, v in sorted(m.items())
                                 if k not in cfg["timing_metrics"]}
    out["cli"] = entry
print(json.dumps(out))
"""


def probe(pythonpath: str | None) -> dict:
    """Fly every configuration in a fresh interpreter, with ``pythonpath`` first on the path."""
    cfg = {
        "runs": RUNS,
        "study": STUDY,
        "cli": CLI_RUN,
        "timing_fields": TIMING_FIELDS,
        "timing_metrics": TIMING_METRICS,
        "timing_columns": TIMING_COLUMNS,
    }
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = pythonpath + os.pathsep + env.get("PYTHONPATH", "")
    with tempfile.TemporaryDirectory() as cwd:  # nowhere near either checkout
        p = subprocess.run(
            [sys.executable, "-c", PROBE, json.dumps(cfg)],
            capture_output=True,
            text=True,
            cwd=cwd,
            env=env,
        )
    if p.returncode != 0:
        sys.exit(f"identical.py: the probe failed ({pythonpath or 'this checkout'}):\n{p.stderr}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def install_ref(ref: str, tmp: Path) -> Path:
    """``ref`` exported and installed into ``tmp/site``; returns that folder."""
    tree = tmp / "tree"
    subprocess.run(
        ["git", "-C", str(ROOT), "worktree", "add", "--detach", "--quiet", str(tree), ref],
        check=True,
    )
    try:
        site = tmp / "site"
        subprocess.run(
            [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
             "--no-build-isolation", "--target", str(site), str(tree)],
            check=True,
            env={k: v for k, v in os.environ.items() if k != "PIP_CONSTRAINT"},
        )  # fmt: skip
    finally:
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], check=False
        )
    return site


def differences(a: object, b: object, where: str = "") -> list[str]:
    """Every path at which ``a`` and ``b`` differ (nested dicts compared key by key)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for k in sorted(set(a) | set(b)):
            if k == "origin":
                continue
            if k not in a or k not in b:
                out.append(f"{where}/{k}: only in {'this checkout' if k in a else 'the ref'}")
            else:
                out += differences(a[k], b[k], f"{where}/{k}")
        return out
    return [] if a == b else [f"{where}: {str(a)[:60]!r} != {str(b)[:60]!r}"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ref", default="main", help="the git revision to compare with")
    ap.add_argument("--out", type=Path, help="write the comparison as JSON")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        site = install_ref(args.ref, Path(tmp))
        theirs = probe(str(site))
        if not theirs["origin"].startswith(str(site)):
            sys.exit(f"identical.py: the ref's probe imported quadmpc from {theirs['origin']}")
    ours = probe(None)
    diff = differences(ours, theirs)
    n_runs = len(ours["runs"])
    verdict = {
        "against_ref": args.ref,  # (the docs leave the revision out of their table)
        "runs": n_runs,
        "study_columns": len(ours["study"]),
        "identical": not diff,
        "differences": diff,
    }
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(verdict, indent=2) + "\n")
    for line in diff[:40]:
        print(line)
    print(
        f"{n_runs} runs, a study of {STUDY['runs']} and a CLI run against {args.ref}: "
        + ("identical" if not diff else f"{len(diff)} differences")
    )
    return 0 if not diff else 1


if __name__ == "__main__":
    sys.exit(main())
