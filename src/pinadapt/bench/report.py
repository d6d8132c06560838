"""Reports of a benchmark run: the table, the scaling figure and the growth exponents."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..tables import markdown_table, num


def result_map(report: dict) -> dict[str, dict]:
    """Results of a report by name."""
    return {r["name"]: r for r in report["results"]}


def format_table(report: dict, *, markdown: bool = False) -> str:
    """The results as a text (or markdown) table: name, median, p90, floor, ratio [us]."""
    rows = [
        (
            r["name"],
            num(r["median_us"], ".1f", none=""),
            num(r["p90_us"], ".1f", none=""),
            num(r.get("floor_us"), ".1f", none=""),
            num(r.get("ratio"), ".2f", none=""),
            r.get("note", ""),
        )
        for r in report["results"]
    ]
    head = ("name", "median [us]", "p90 [us]", "floor [us]", "ratio", "note")
    if markdown:
        return markdown_table(head, rows, align="l r r r r l")
    w = [max(len(row[i]) for row in [head, *rows]) for i in range(5)]
    fmt = f"{{:<{w[0]}}}  {{:>{w[1]}}}  {{:>{w[2]}}}  {{:>{w[3]}}}  {{:>{w[4]}}}  {{}}"
    return "\n".join(fmt.format(*row).rstrip() for row in [head, *rows])


def scaling_points(report: dict, prefix: str) -> tuple[np.ndarray, np.ndarray]:
    """(n, median_us) of the synthetic-chain results named ``<prefix>/chain<n>``, sorted by n."""
    pts = []
    for r in report["results"]:
        name = r["name"]
        if name.startswith(prefix + "/chain") and r["median_us"] is not None:
            pts.append((int(name.rsplit("chain", 1)[1]), r["median_us"]))
    pts.sort()
    return np.array([p[0] for p in pts], dtype=int), np.array([p[1] for p in pts], dtype=float)


def plot_scaling(report: dict, path: str | Path) -> Path:
    """Log-log figure of the per-call cost against the number of joints (synthetic chains; named arms as marks)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..plots import save_figure

    series = [
        ("step/adaptive", "adaptive step (Eqs. 14-15, 23)", "C0", "-"),
        ("floor/adaptive", "floor: RLS + gain as numpy expressions", "C0", ":"),
        ("step/adaptive-residual", "adaptive-residual step", "C4", "-"),
        ("step/pd", "PD computed-torque step", "C1", "-"),
        ("plant-step", "plant RK4 period", "C2", "-"),
        ("floor/rk4", "floor: 4 ABA", "C2", ":"),
        ("floor/rnea", "floor: 1 RNEA", "C3", ":"),
        ("floor/pd", "floor: RNEA + CRBA (the PD step)", "C1", ":"),
    ]
    arms = {"puma3": ("o", "PUMA (3)"), "ur5": ("s", "UR5 (6)"), "panda": ("^", "Panda (7)")}
    res = result_map(report)
    fig = Figure(figsize=(9.0, 4.8))  # Agg canvas, no pyplot: the caller's backend is left alone
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for prefix, label, color, style in series:
        n, us = scaling_points(report, prefix)
        if n.size:
            ax.plot(n, us, style, color=color, marker=".", label=label)
        for arm, (marker, _) in arms.items():
            r = res.get(f"{prefix}/{arm}")
            if r and r["median_us"] is not None and r.get("n"):
                ax.plot([r["n"]], [r["median_us"]], marker, color=color, mfc="none", ms=7)
    for _, (marker, label) in arms.items():
        ax.plot([], [], marker, color="k", mfc="none", label=label)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ticks = sorted({n for p, *_ in series for n in scaling_points(report, p)[0]})
    if ticks:
        ax.set_xticks(ticks)
        ax.set_xticklabels([str(t) for t in ticks])
        ax.minorticks_off()
    ax.set_xlabel("joints n (synthetic chains; hollow marks: real arms)")
    ax.set_ylabel("median time per call [us]")
    ax.set_title("Cost per sampling period against n")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    return save_figure(fig, path, dpi=120)  # atomic: a temporary file beside it, then a rename


def growth_exponent(report: dict, prefix: str) -> float | None:
    """Least-squares slope of log(median) against log(n) over the synthetic chains (cost ~ n^slope)."""
    n, us = scaling_points(report, prefix)
    if n.size < 2:
        return None
    return float(np.polyfit(np.log(n), np.log(us), 1)[0])
