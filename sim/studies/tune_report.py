"""A tuning's results: ``trials.csv``, ``best.toml``, ``report.md``, ``result.json`` and the
figures ``pareto.png`` and ``importances.png`` in its folder.

The best trial: the complete trial whose constraints all hold with the best value (a Pareto
front: the front's trial with the best first value). It is re-flown with the file's own
configuration (trial 0) on the held-out seeds, on the tuning's engine; the report says how much
of its advantage over trial 0 on the training seeds survives there.
"""

from __future__ import annotations

import csv
import io
import json
import math
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from quadmpc.sim.studies import spec as specs_mod
from quadmpc.sim.studies.tuning import REPORT_METRICS, Tune, _optuna, per_seed

BATCH_KEY = "batch:"
"""A batch's results in the study's attributes: ``batch:<b>`` -> {trial number: record}."""


def _records(study: Any) -> dict[int, dict[str, Any]]:
    out = {}
    for k, v in study.user_attrs.items():
        if k.startswith(BATCH_KEY):
            out[int(k[len(BATCH_KEY) :])] = v
    return out


def _counted(study: Any, tune: Tune) -> list[Any]:
    """The trials of the batches written (not those abandoned), in order."""
    records = _records(study)
    numbers = {int(n) for r in records.values() for n in r}
    return [t for t in study.get_trials(deepcopy=False) if t.number in numbers]


def result_of(t: Any) -> dict[str, Any]:
    """A told trial's result (its seeds' runs, constraints, error, MPC period); {} for one
    that was not told (abandoned, interrupted)."""
    return t.user_attrs.get("result") or {}


def feasible(t: Any) -> bool:
    """Whether a trial's constraints all hold (<= 0; no constraints: true)."""
    c = result_of(t).get("constraints") or []
    return all(v is not None and v <= 0 for v in c)


def _sign(tune: Tune) -> list[float]:
    return [1.0 if d == "minimize" else -1.0 for d in tune.objective.directions]


def best_trial(tune: Tune, trials: list[Any]) -> Any:
    """The best complete trial whose constraints hold (None: there is none)."""
    optuna = _optuna()
    ok = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE and feasible(t)]
    if not ok:
        return None
    sign = _sign(tune)
    if not tune.objective.multi:
        return min(ok, key=lambda t: (sign[0] * t.values[0], t.number))
    front = pareto_front([[s * v for s, v in zip(sign, t.values, strict=True)] for t in ok])
    return min((ok[i] for i in front), key=lambda t: (sign[0] * t.values[0], t.number))


def pareto_front(points: list[list[float]]) -> list[int]:
    """Indices of the points no other point dominates (every coordinate minimized)."""
    a = np.asarray(points, dtype=float)
    out = []
    for i in range(len(a)):
        dominated = np.any(np.all(a <= a[i], axis=1) & np.any(a < a[i], axis=1))
        if not dominated:
            out.append(i)
    return out


def _mean(runs: list[dict[str, Any]], m: str) -> float:
    vals = [r.get(m) for r in runs]
    vals = [float(v) for v in vals if v is not None]
    return float(np.mean(vals)) if vals else math.nan


def _max(runs: list[dict[str, Any]], m: str) -> float:
    vals = [float(r[m]) for r in runs if r.get(m) is not None]
    return float(np.max(vals)) if vals else math.nan


def trials_csv(tune: Tune, trials: list[Any]) -> str:
    """Every trial: number, state, batch, the parameters, the values, the constraints, the
    error and each seed's metrics (``seed<S>.<metric>``)."""
    names = [d.name for d in tune.space]
    seeds = list(tune.seeds) or [None]
    metrics: list[str] = []
    for t in trials:
        for r in result_of(t).get("runs", []):
            metrics.extend(k for k in r if k not in ("seed", "status", "error"))
    metrics = list(dict.fromkeys(metrics))
    head = ["number", "state", "batch", "paper", *names, *tune.objective.names]
    head += [f"constraint: {c.text}" for c in tune.objective.constraints]
    head += ["feasible", "error"]
    for s in seeds:
        tag = "run" if s is None else f"seed{s}"
        head += [f"{tag}.status", *(f"{tag}.{m}" for m in metrics)]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head)
    for t in trials:
        values = t.values if t.values is not None else [None] * len(tune.objective.names)
        row = [t.number, t.state.name, t.user_attrs.get("batch"), bool(t.user_attrs.get("paper"))]
        row += [t.params.get(n) for n in names] + list(values)
        cons = result_of(t).get("constraints") or [None] * len(tune.objective.constraints)
        row += [
            *cons,
            feasible(t) if t.values is not None else "",
            result_of(t).get("error") or t.user_attrs.get("error", ""),
        ]
        runs = {r.get("seed"): r for r in result_of(t).get("runs", [])}
        for s in seeds:
            r = runs.get(s, {})
            row += [r.get("status", "")] + [r.get(m) for m in metrics]
        w.writerow(["" if v is None else v for v in row])
    return buf.getvalue()


def best_table(tune: Tune, trial: Any) -> dict[str, Any]:
    """The best trial's configuration as a scenario file's table (the first training seed at
    ``seed_path``), which ``quadmpc run --config`` runs as it is."""
    params = None if trial.user_attrs.get("paper") else dict(trial.params)
    seeds = tune.seeds[:1]
    st = tune.trial_study(params, seeds, "best")
    table = st.run_table(0)
    table["name"] = f"{tune.name}-best"
    return table


def _fly_heldout(
    tune: Tune, best: Any, paper: Any, fly: Callable[[list[Any]], list[dict[str, Any]]]
) -> dict[str, list[dict[str, Any]]]:
    seeds = tune.heldout_seeds
    if not seeds:
        return {}
    names = dict.fromkeys([*REPORT_METRICS, *tune.objective.used])
    specs, owners = [], []
    for who, t in (("best", best), ("paper", paper)):
        params = None if t.user_attrs.get("paper") else dict(t.params)
        st = tune.trial_study(params, seeds, f"heldout-{who}")
        for sp in specs_mod.expand(st):
            specs.append(dict_replace(sp, len(specs)))
            owners.append(who)
    rows = fly(specs)
    out: dict[str, list[dict[str, Any]]] = {"best": [], "paper": []}
    k = {"best": 0, "paper": 0}
    for who, r in zip(owners, rows, strict=True):
        item = {"seed": seeds[k[who]], "status": r["status"], "error": r.get("error") or ""}
        k[who] += 1
        for m in names:
            item[m] = r.get(f"metric.{m}")
        out[who].append(item)
    return out


def dict_replace(sp: Any, index: int) -> Any:
    from dataclasses import replace

    return replace(sp, index=index)


def _values_on(tune: Tune, runs: list[dict[str, Any]]) -> list[float] | None:
    from quadmpc.sim.studies.summary import FINISHED

    if not runs or any(r["status"] not in FINISHED for r in runs):
        return None
    vals = per_seed([{f"metric.{k}": v for k, v in r.items()} for r in runs], tune.objective.used)
    return tune.objective.values(vals)


def write(
    tune: Tune, study: Any, folder: Path, fly: Callable[[list[Any]], list[dict[str, Any]]]
) -> dict[str, Any]:
    """Write the tuning's files; returns result.json's content. ``fly(specs) -> rows``: the
    tuning's engine, for the held-out re-flight."""
    # imported on use, for import cost: mujoco, tomli_w
    import tomli_w

    from quadmpc.sim.output.folders import write_atomically, write_file_atomically

    optuna = _optuna()
    trials = _counted(study, tune)  # the abandoned ones are in trials.csv only
    write_file_atomically(folder / "trials.csv", trials_csv(tune, study.get_trials(deepcopy=False)))
    paper = next((t for t in trials if t.user_attrs.get("paper")), None)
    best = best_trial(tune, trials)
    states = {s.name: sum(t.state == s for t in trials) for s in optuna.trial.TrialState}
    result: dict[str, Any] = {
        "name": tune.name,
        "objective": list(tune.objective.names),
        "directions": list(tune.objective.directions),
        "trials": {k: v for k, v in states.items() if v},
        "best": None,
        "paper": None,
    }

    def summary(t: Any) -> dict[str, Any]:
        runs = result_of(t).get("runs", [])
        return {
            "number": t.number,
            "params": dict(t.params),
            "values": None if t.values is None else list(t.values),
            "feasible": feasible(t),
            "train": {m: _mean(runs, m) for m in ("rms_error_settled_m", "qp_median_us")}
            | {"qp_p99_us_max": _max(runs, "qp_p99_us")},
        }

    if paper is not None:
        result["paper"] = summary(paper)
    heldout: dict[str, list[dict[str, Any]]] = {}
    if best is not None:
        result["best"] = summary(best)
        table = best_table(tune, best)
        head = (
            f"# The best configuration of tuning {tune.name} (trial {best.number}): "
            "quadmpc run --config best.toml\n"
        )
        write_file_atomically(folder / "best.toml", head + tomli_w.dumps(table))
        if paper is not None:
            heldout = _fly_heldout(tune, best, paper, fly)
    gain = survived = None
    if best is not None and paper is not None and paper.values is not None:
        s = _sign(tune)[0]
        d_train = s * (paper.values[0] - best.values[0])
        gain = d_train / abs(paper.values[0]) if paper.values[0] else None
        result["gain"] = gain
        if heldout:
            vb, vp = _values_on(tune, heldout["best"]), _values_on(tune, heldout["paper"])
            result["heldout"] = {
                who: {
                    "values": v,
                    "rms_error_settled_m": _mean(heldout[who], "rms_error_settled_m"),
                    "qp_p99_us_max": _max(heldout[who], "qp_p99_us"),
                    "runs": heldout[who],
                }
                for who, v in (("best", vb), ("paper", vp))
            }
            if vb is not None and vp is not None and d_train:
                survived = s * (vp[0] - vb[0]) / d_train
            result["survived"] = survived
    importances = _importances(tune, study, trials)
    result["importances"] = importances
    write_file_atomically(folder / "result.json", json.dumps(result, indent=2, default=str) + "\n")
    write_file_atomically(
        folder / "report.md", _markdown(tune, trials, best, paper, result, importances)
    )
    write_atomically(
        folder / "figures", lambda f: _figures(tune, trials, best, paper, importances, f)
    )
    return result


def _importances(tune: Tune, study: Any, trials: list[Any]) -> dict[str, float] | str:
    """PED-ANOVA importances (Optuna's default evaluator, numpy only) of the first value over
    the complete trials; a text saying why there are none."""
    optuna = _optuna()
    done = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    if len(done) < 3:
        return f"{len(done)} complete trials: too few for importances"
    if len(tune.space) < 2:
        return f"one parameter ({tune.space[0].name}): its importance is 1 by definition"
    view = optuna.create_study(directions=list(tune.objective.directions))
    view.add_trials(done)
    sign = _sign(tune)[0]
    try:
        with warnings.catch_warnings():  # "computes the importances ... to achieve low target"
            warnings.simplefilter("ignore", UserWarning)
            imp = optuna.importance.get_param_importances(
                view,
                evaluator=optuna.importance.PedAnovaImportanceEvaluator(),
                target=lambda t: sign * t.values[0],  # lower is better, either direction
            )
    except (RuntimeError, ValueError) as exc:
        return f"no importances: {exc}"
    return {k: float(v) for k, v in imp.items()}


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _markdown(
    tune: Tune,
    trials: list[Any],
    best: Any,
    paper: Any,
    result: dict[str, Any],
    importances: dict[str, float] | str,
) -> str:
    optuna = _optuna()
    names = [d.name for d in tune.space]
    vnames = list(tune.objective.names)
    lines = [f"# Tuning {tune.name}", ""]
    counts = ", ".join(f"{v} {k.lower()}" for k, v in result["trials"].items())
    lines += [
        f"{len(trials)} trials ({counts}); objective: "
        + ", ".join(f"{d} {n}" for d, n in zip(tune.objective.directions, vnames, strict=True))
        + f" ({tune.objective.aggregate} over {tune.runs_per_trial} training seed(s))"
        + (
            "; constraints: " + ", ".join(c.text for c in tune.objective.constraints)
            if tune.objective.constraints
            else ""
        )
        + ". Sampler: multivariate TPE"
        + (" (multi-objective)" if tune.objective.multi else "")
        + ", seeded per batch; pruner: "
        + ("MedianPruner between seeds." if tune.objective.prunable else "none."),
        "",
        "## Best trials",
        "",
    ]
    done = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    sign = _sign(tune)
    done.sort(key=lambda t: (not feasible(t), sign[0] * t.values[0], t.number))
    head = ["trial", *names, *vnames, "QP p99 max [us]", "feasible"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for t in done[:10]:
        runs = result_of(t).get("runs", [])
        cells = [str(t.number) + (" (paper)" if t.user_attrs.get("paper") else "")]
        cells += [_fmt(t.params.get(n)) for n in names] + [_fmt(v) for v in t.values]
        cells += [_fmt(_max(runs, "qp_p99_us")), "yes" if feasible(t) else "no"]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [""]
    if paper is not None:
        pv = "failed" if paper.values is None else ", ".join(_fmt(v) for v in paper.values)
        lines += [f"The file's own configuration (the paper's), trial {paper.number}: {pv}.", ""]
    if best is None:
        lines += ["No complete trial meets the constraints: no best configuration.", ""]
    else:
        lines += [
            f"Best: trial {best.number}, "
            + ", ".join(f"{n} = {_fmt(best.params.get(n))}" for n in names)
            + f": {', '.join(_fmt(v) for v in best.values)} (best.toml).",
            "",
        ]
        if result.get("gain") is not None:
            lines += [
                f"Gain over the paper's configuration: {100 * result['gain']:.1f} % of its "
                f"{vnames[0]}.",
                "",
            ]
    if "heldout" in result:
        h = result["heldout"]
        lines += [
            f"## Held-out re-flight ({len(tune.heldout_seeds)} seeds: "
            + ", ".join(map(str, tune.heldout_seeds))
            + ")",
            "",
            f"| configuration | {vnames[0]} (training) | {vnames[0]} (held-out) | "
            + ("" if vnames[0] == "rms_error_settled_m" else "rms_error_settled_m (held-out) | ")
            + "QP p99 max [us] (held-out) |",
            "|---|---|---|---|" + ("" if vnames[0] == "rms_error_settled_m" else "---|"),
        ]
        for who, t in (("best", best), ("paper", paper)):
            v = h[who]["values"]
            rms = (
                ""
                if vnames[0] == "rms_error_settled_m"
                else f" {_fmt(h[who]['rms_error_settled_m'])} |"
            )
            lines.append(
                f"| {who} (trial {t.number}) | {_fmt(t.values[0])} | "
                f"{_fmt(None if v is None else v[0])} |{rms} {_fmt(h[who]['qp_p99_us_max'])} |"
            )
        sv = result.get("survived")
        lines += [
            "",
            "Advantage over the paper's configuration that survives on the held-out seeds: "
            + ("-" if sv is None else f"{100 * sv:.0f} %")
            + " (held-out gap / training gap).",
            "",
        ]
    lines += ["## Parameter importances (PED-ANOVA, first value)", ""]
    if isinstance(importances, str):
        lines += [importances, ""]
    else:
        lines += [f"- {k}: {v:.3f}" for k, v in importances.items()] + [""]
    return "\n".join(lines)


def _figures(
    tune: Tune,
    trials: list[Any],
    best: Any,
    paper: Any,
    importances: dict[str, float] | str,
    folder: Path,
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    optuna = _optuna()
    folder.mkdir(parents=True, exist_ok=True)
    done = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    ymetric = "rms_error_settled_m"
    fig, ax = plt.subplots(figsize=(7, 4.5))
    pts = []
    for t in done:
        runs = result_of(t).get("runs", [])
        x, y = _max(runs, "qp_p99_us") / 1000.0, _mean(runs, ymetric)
        if math.isfinite(x) and math.isfinite(y):
            pts.append((x, y, t))
    if not pts:
        ax.text(0.5, 0.5, "no complete trial", ha="center", va="center", transform=ax.transAxes)
    else:
        xs = np.array([p[0] for p in pts])
        ys = np.array([p[1] for p in pts])
        ok = np.array([feasible(p[2]) for p in pts])
        ax.scatter(xs[ok], ys[ok], s=18, c="tab:blue", alpha=0.6, label="trial (constraints hold)")
        if np.any(~ok):
            ax.scatter(
                xs[~ok], ys[~ok], s=18, marker="x", c="tab:gray", label="trial (a constraint fails)"
            )
        held = [i for i in range(len(pts)) if ok[i]]
        front = [held[i] for i in pareto_front([[xs[j], ys[j]] for j in held])] if held else []
        front.sort(key=lambda i: xs[i])
        ax.plot(xs[front], ys[front], "-o", c="tab:red", ms=5, label="Pareto front (they hold)")
        for t, mark, label in ((paper, "s", "paper's (trial 0)"), (best, "*", "best")):
            hit = [p for p in pts if t is not None and p[2].number == t.number]
            if hit:
                ax.scatter(
                    [hit[0][0]],
                    [hit[0][1]],
                    s=140,
                    marker=mark,
                    facecolors="none",
                    edgecolors="k",
                    linewidths=1.5,
                    label=label,
                    zorder=5,
                )
        periods = {result_of(p[2]).get("period_s") for p in pts}
        for per in periods:
            if per is not None and math.isfinite(per) and per * 1000 <= 2 * xs.max():
                ax.axvline(
                    per * 1000, ls="--", c="k", lw=0.8, label=f"MPC period {per * 1000:g} ms"
                )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.legend(fontsize=8)
    ax.set_xlabel("QP solve time p99 (worst training seed) [ms]")
    ax.set_ylabel(f"{ymetric} (mean over seeds) [m]")
    ax.set_title(f"{tune.name}: error against QP time, {len(done)} complete trials")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(folder / "pareto.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 1.2 + 0.45 * max(1, len(tune.space))))
    if isinstance(importances, str):
        ax.text(0.5, 0.5, importances, ha="center", va="center", transform=ax.transAxes, wrap=True)
        ax.set_axis_off()
    else:
        keys = list(importances)[::-1]
        ax.barh(keys, [importances[k] for k in keys], color="tab:blue")
        ax.set_xlabel("importance (PED-ANOVA, normalized)")
    ax.set_title(f"{tune.name}: parameter importances\nfor {tune.objective.names[0]}", fontsize=10)
    fig.tight_layout()
    fig.savefig(folder / "importances.png", dpi=110)
    plt.close(fig)
