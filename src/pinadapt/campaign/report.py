"""What a campaign's rows say: per-controller summary, the parameters that matter, CSV, markdown and figures.

Per controller (:func:`summarize`): the fraction of cases where it beats the baseline (PD) on every joint (a
smaller max error on each joint, neither run diverged or failed; a case where only the baseline diverged counts
as beaten), the fraction below the baseline / 5 on every joint, the median / 95th percentile / max of the
worst-joint error over the runs that neither diverged nor failed, the divergence and failure counts, and the runs
per second of one worker (from ``timing.jsonl``). The cases that miss the baseline / 5 are listed with their
parameters and, for a diverged run, why.

The parameters that matter (:func:`importance`) are ranked by the absolute Spearman rank correlation between each
scalar parameter (each component of a vector one) and the worst-joint error, averaged over the controllers.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TypeGuard

import numpy as np

from ..tables import csv_text, markdown_table, num
from .spec import Spec

#: Factor of the "below baseline / 5" column.
MARGIN = 5.0
#: Cases named per controller in summary.md.
LISTED = 10


def _ok(r: dict | None) -> TypeGuard[dict]:
    return r is not None and not r["diverged"] and r["error"] is None


def _beats(r: dict | None, b: dict | None, factor: float = 1.0) -> bool:
    if not _ok(r):
        return False
    if not _ok(b):
        return b is not None
    return all(e < be / factor for e, be in zip(r["max_error_deg"], b["max_error_deg"], strict=True))


def flat_params(params: dict) -> dict[str, float]:
    """Numeric parameters as scalars: ``payload``, ``payload_offset[1]``, ... (strings and booleans left out)."""
    out: dict[str, float] = {}
    for k, v in params.items():
        if isinstance(v, bool) or v is None:
            continue
        if isinstance(v, (int, float)):
            out[k] = float(v)
        elif isinstance(v, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            for j, x in enumerate(v):
                out[f"{k}[{j + 1}]"] = float(x)
    return out


def ranks(x: np.ndarray) -> np.ndarray:
    """1-based ranks of ``x``, ties given the mean of their ranks."""
    _, inv, cnt = np.unique(x, return_inverse=True, return_counts=True)
    end = np.cumsum(cnt)
    return (end - (cnt - 1) / 2.0)[inv.ravel()]


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation: the Pearson correlation of the ranks (NaN when either is constant)."""
    rx, ry = ranks(x), ranks(y)
    rx, ry = rx - rx.mean(), ry - ry.mean()
    den = math.sqrt(float(rx @ rx) * float(ry @ ry))
    return float(rx @ ry) / den if den > 0 else math.nan


def importance(spec: Spec, rows: list[dict]) -> list[dict]:
    """Parameters ranked by mean |Spearman rho| with the worst-joint error over the controllers (varying ones)."""
    per: dict[str, list[float]] = {}
    for label in spec.labels():
        rs = [r for r in rows if r["controller"] == label and _ok(r)]
        if len(rs) < 3:
            continue
        y = np.array([r["worst_error_deg"] for r in rs])
        cols: dict[str, list[float]] = {}
        for r in rs:
            for k, v in flat_params(r["params"]).items():
                cols.setdefault(k, []).append(v)
        for k, xs in cols.items():
            x = np.array(xs)
            if len(x) != len(y) or np.ptp(x) == 0 or np.ptp(y) == 0:
                continue
            rho = spearman(x, y)
            if math.isfinite(rho):
                per.setdefault(k, []).append(abs(rho))
    ranked = [{"parameter": k, "abs_spearman": float(np.mean(v))} for k, v in per.items()]
    return sorted(ranked, key=lambda d: (-d["abs_spearman"], d["parameter"]))


def summarize(spec: Spec, rows: list[dict], timing: dict | None = None) -> dict:
    """The summary of a campaign's rows (see the module's docstring); ``timing``: seconds per (case, label)."""
    timing = timing or {}
    by = {(r["case"], r["controller"]): r for r in rows}
    cases = sorted({r["case"] for r in rows})
    base = spec.baseline
    out: dict = {"name": spec.name, "cases": spec.cases, "cases_done": len(cases), "seed": spec.seed}
    out["baseline"] = base
    out["constants"] = {k: d.args[0] for k, d in spec.parameters.items() if d.kind == "constant"}
    ctrls = []
    for entry in spec.controllers:
        label = entry.label
        rs = [by[(i, label)] for i in cases if (i, label) in by]
        worst = np.array([r["worst_error_deg"] for r in rs if _ok(r)])
        d = {
            "controller": label,
            "name": entry.name,
            "options": entry.options,
            "runs": len(rs),
            "diverged": sum(1 for r in rs if r["diverged"]),
            "failed": sum(1 for r in rs if r["error"] is not None),
            "worst_error_deg": {
                "median": float(np.median(worst)) if worst.size else None,
                "p95": float(np.percentile(worst, 95)) if worst.size else None,
                "max": float(worst.max()) if worst.size else None,
            },
        }
        if base is not None and label != base:
            found = [(by.get((i, label)), by.get((i, base))) for i in cases]
            pairs = [(r, b) for r, b in found if r is not None and b is not None]
            n = max(len(pairs), 1)
            d["beats_baseline"] = sum(_beats(r, b) for r, b in pairs) / n
            d[f"below_baseline_over_{MARGIN:g}"] = sum(_beats(r, b, MARGIN) for r, b in pairs) / n
            d["misses"] = [
                {
                    "case": r["case"],
                    "why": _why(r, b),
                    "params": {k: v for k, v in r["params"].items() if k not in out["constants"]},
                }
                for r, b in pairs
                if not _beats(r, b, MARGIN)
            ]
        d["diverged_by"] = {
            name: {_key(v): [sum(1 for r in rs if r["diverged"] and r["params"].get(name) == v),
                             sum(1 for r in rs if r["params"].get(name) == v)] for v in dist.args}
            for name, dist in spec.parameters.items()
            if dist.kind == "choice" and d["diverged"]
        }  # fmt: skip
        secs = [timing[(r["case"], label)] for r in rs if (r["case"], label) in timing]
        d["runs_per_second_per_worker"] = len(secs) / sum(secs) if secs and sum(secs) > 0 else None
        ctrls.append(d)
    out["controllers"] = ctrls
    out["importance"] = importance(spec, rows)
    return out


def _key(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _why(r: dict, b: dict | None) -> str:
    if r["error"] is not None:
        return f"not run: {r['error']}"
    if r["diverged"]:
        return f"diverged: {r['reason']}"
    if b is None or not _ok(b):
        return "baseline missing"
    ratio = [e / be if be > 0 else math.inf for e, be in zip(r["max_error_deg"], b["max_error_deg"], strict=True)]
    j = int(np.argmax(ratio))
    return f"joint {j + 1}: {r['max_error_deg'][j]:.3g} deg = {ratio[j]:.2g} x the baseline's"


def summary_markdown(summary: dict) -> str:
    """The summary as a markdown table, the parameters that matter, and the cases that miss baseline / 5."""
    key = f"below_baseline_over_{MARGIN:g}"
    base = summary["baseline"]
    lines = [
        f"# Campaign {summary['name']}: {summary['cases_done']} of {summary['cases']} cases (seed {summary['seed']})",
        "",
        f"Worst-joint error = max over joints of the max |error| [deg], over the runs that neither diverged nor "
        f"failed; beats {base} = a smaller max error on every joint.",
        "",
    ]
    header = [
        *("controller", f"beats {base}", f"below {base} / {MARGIN:g}"),
        *("median [deg]", "p95 [deg]", "max [deg]", "diverged", "failed", "runs/s/worker"),
    ]
    rows = []
    for c in summary["controllers"]:
        w = c["worst_error_deg"]
        beat = num(c.get("beats_baseline"), ".1%") if "beats_baseline" in c else "(baseline)"
        below = num(c.get(key), ".1%") if key in c else "-"
        rows.append(
            [c["controller"], beat, below, num(w["median"]), num(w["p95"]), num(w["max"])]
            + [c["diverged"], c["failed"], num(c["runs_per_second_per_worker"], ".2f")]
        )
    lines.append(markdown_table(header, rows))
    imp = summary["importance"][:5]
    if imp:
        lines += ["", "Parameters that matter (mean |Spearman rho| with the worst-joint error over the controllers):"]
        lines += [f"{d['parameter']} {d['abs_spearman']:.2f}" for d in imp]
        lines[-len(imp) :] = ["; ".join(lines[-len(imp) :])]
    for c in summary["controllers"]:
        for name, counts in c.get("diverged_by", {}).items():
            parts = ", ".join(f"{v}: {k} of {n}" for v, (k, n) in counts.items())
            lines += ["", f"{c['controller']} diverged by {name}: {parts}."]
    if summary.get("constants"):
        lines += ["", "Fixed: " + ", ".join(f"{k} {_short(v)}" for k, v in summary["constants"].items()) + "."]
    for c in summary["controllers"]:
        misses = c.get("misses")
        if not misses:
            continue
        lines += ["", f"## {c['controller']}: {len(misses)} cases not below {base} / {MARGIN:g}", ""]
        for m in misses[:LISTED]:
            p = ", ".join(f"{k} {_short(v)}" for k, v in m["params"].items())
            lines.append(f"- case {m['case']}: {m['why']} ({p})")
        if len(misses) > LISTED:
            lines.append(f"- ... and {len(misses) - LISTED} more (summary.json lists them all)")
    return "\n".join(lines) + "\n"


def _short(v) -> str:
    if isinstance(v, float):
        return num(v)
    if isinstance(v, list):
        return "(" + " ".join(_short(x) for x in v) + ")"
    return str(v)


def results_csv(spec: Spec, rows: list[dict]) -> str:
    """One CSV line per run: case, controller, the flattened parameters, worst joint and error, per-joint metrics."""
    pkeys: list[str] = []
    for r in rows:
        for k in flat_params(r["params"]):
            if k not in pkeys:
                pkeys.append(k)
    skeys = sorted({k for r in rows for k, v in r["params"].items() if isinstance(v, (str, bool))})
    n = max((len(r["max_error_deg"]) for r in rows if r["max_error_deg"]), default=0)
    per = ("max_error_deg", "rms_error_deg", "final_error_mm", "peak_torque_nm")
    head = ["case", "controller", *skeys, *pkeys, "worst_joint", "worst_error_deg"]
    head += [f"{k}[{j + 1}]" for k in per for j in range(n)]
    head += ["saturated_steps", "steps", "diverged", "reason", "error"]
    lines = []
    for r in rows:
        fp = flat_params(r["params"])
        line = [r["case"], r["controller"], *(r["params"].get(k, "") for k in skeys)]
        line += [repr(fp[k]) if k in fp else "" for k in pkeys]
        line += [r["worst_joint"] or "", "" if r["worst_error_deg"] is None else repr(r["worst_error_deg"])]
        for k in per:
            vals = r[k] or []
            line += [("" if j >= len(vals) or vals[j] is None else repr(vals[j])) for j in range(n)]
        line += [
            "" if r["saturated_steps"] is None else r["saturated_steps"],
            r["steps"],
            r["diverged"],
            r["reason"],
            r["error"] or "",
        ]
        lines.append(line)
    return csv_text(head, lines)


def plot_cdf(spec: Spec, rows: list[dict], summary: dict):
    """The CDF of the worst-joint error per controller (log x; diverged and failed runs count as beyond the
    axis, so a curve tops out below 1)."""
    from ..plots import COLORS, new_figure

    fig, axes = new_figure(1, 1, width=7.0, height=4.0)
    ax = axes[0, 0]
    for k, c in enumerate(summary["controllers"]):
        rs = [r for r in rows if r["controller"] == c["controller"]]
        w = np.sort([r["worst_error_deg"] for r in rs if _ok(r)])
        if not rs:
            continue
        frac = np.arange(1, w.size + 1) / len(rs)
        bad = c["diverged"] + c["failed"]
        label = c["controller"] + (f" ({bad} diverged/failed)" if bad else "")
        ax.step(w, frac, where="post", color=COLORS[k % len(COLORS)], label=label)
    ax.set_xscale("log")
    ax.set_xlabel("worst-joint max |error| [deg]")
    ax.set_ylabel("fraction of cases")
    ax.set_ylim(0, 1.02)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(f"{spec.name}: {summary['cases_done']} cases", fontsize=10)
    return fig


def plot_scatter(spec: Spec, rows: list[dict], summary: dict):
    """The worst-joint error against the two parameters that matter most (or fewer when fewer vary)."""
    from ..plots import COLORS, new_figure

    top = [d["parameter"] for d in summary["importance"][:2]]
    fig, axes = new_figure(1, max(len(top), 1), width=10.0, height=4.0, sharex=False)
    labels = spec.labels()
    for a, name in enumerate(top):
        ax = axes[0, a]
        values = sorted({flat_params(r["params"]).get(name, math.nan) for r in rows if _ok(r)})
        categorical = len(values) <= 6  # a choice: the controllers side by side at each value
        for k, label in enumerate(labels):
            rs = [r for r in rows if r["controller"] == label and _ok(r)]
            x = np.array([flat_params(r["params"]).get(name, math.nan) for r in rs])
            if categorical:
                x = np.searchsorted(values, x) + (k - (len(labels) - 1) / 2) * 0.8 / len(labels)
            y = [r["worst_error_deg"] for r in rs]
            ax.scatter(x, y, s=6, color=COLORS[k % len(COLORS)], label=label, alpha=0.7)
        if categorical:
            ax.set_xticks(range(len(values)), [f"{v:g}" for v in values])
        rho = summary["importance"][a]["abs_spearman"]
        ax.set_xlabel(f"{name} (mean |rho| {rho:.2f})")
        ax.set_yscale("log")
        ax.set_ylabel("worst-joint max |error| [deg]")
        ax.grid(True, which="both", alpha=0.3)
    if top:
        axes[0, 0].legend(fontsize=7)
    else:
        axes[0, 0].text(0.5, 0.5, "no parameter varies", ha="center", transform=axes[0, 0].transAxes)
    return fig


def write_reports(spec: Spec, rows: list[dict], summary: dict, out: Path, *, figures: bool = True) -> dict:
    """Write results.csv, summary.json, summary.md (and cdf.png, scatter.png) in ``out``; returns the paths."""
    from ..io import atomic_write_json, atomic_write_text
    from ..plots import save_figure

    files = {
        "results.csv": atomic_write_text(out / "results.csv", results_csv(spec, rows)),
        "summary.json": atomic_write_json(out / "summary.json", summary),
        "summary.md": atomic_write_text(out / "summary.md", summary_markdown(summary)),
    }
    if figures:
        files["cdf.png"] = save_figure(plot_cdf(spec, rows, summary), Path(out) / "cdf.png")
        files["scatter.png"] = save_figure(plot_scatter(spec, rows, summary), Path(out) / "scatter.png")
    return files


__all__ = [
    "flat_params",
    "importance",
    "plot_cdf",
    "plot_scatter",
    "ranks",
    "results_csv",
    "spearman",
    "summarize",
    "write_reports",
]
