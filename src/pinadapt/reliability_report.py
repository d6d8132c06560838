"""Tables and figures of the reliability studies (:mod:`pinadapt.reliability`), as ``pinadapt faults`` writes them.

A row that carries ``"replicas"`` (the same run with its start moved by a few ulp, see
:mod:`pinadapt.experiments.replicas`) shows each number that moves by more than 1% over them as
``median (min-max)``, the others as one number.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .experiments.replicas import outcome_text, replica_note, row_cell
from .reliability import FAULT_RUN_DURATION, trace_of
from .tables import markdown_table, num, nums


# ------------------------------------------------------------------------------------------------- tables
def _fmt(xs, digits: int = 4) -> str:
    return nums(xs, f".{digits}f", inf="nan")


def _g(x: float) -> str:
    return num(x, ".3g", nan="-", inf="-")


def _key(row: dict, key: str, fmt) -> str:
    return row_cell(row, lambda x: x[key], fmt)


def _outcome(row: dict, stop_key: str) -> str:
    reps = row.get("replicas") or [row]
    return outcome_text([(r["reason"] or "", r[stop_key]) for r in reps])


def _last(xs) -> float:
    return xs[-1] if len(xs) else math.nan


def long_run_markdown(rows: list[dict]) -> str:
    """A markdown table of :func:`~pinadapt.reliability.long_run_study`'s rows."""
    f4 = lambda x: _fmt([x]) if np.isfinite(x) else "nan"  # noqa: E731
    head = [
        *("variant", "run [s]", "max error deg (j1 j2 j3)", "2nd cycle max deg", "last cycle max deg", "last/2nd"),
        *("creep deg/cycle", "error at last rest deg", "max trace(P)", "final trace(P)"),
        *("trace(P) growth per rest (median, max)", "NaN", "diverged"),
    ]
    lines = []
    for r in rows:
        c = functools.partial(_key, r)
        nan = {bool(x["nan_in_state"]) for x in r.get("replicas") or [r]}
        lines.append(
            [r["variant"], c("duration_s", lambda x: f"{x:.1f}"), c("max_error_deg", f4)]
            + [c("second_cycle_max_error_deg", f4), c("last_cycle_max_error_deg", f4)]
            + [c("growth_last_over_second", lambda x: f"{x:.2f}"), c("creep_deg_per_cycle", lambda x: f"{x:+.4f}")]
            + [row_cell(r, lambda x: _last(x["rest_error_deg"]), f4), c("trace_P_max", _g), c("trace_P_final", _g)]
            + [f"{c('trace_P_dwell_growth_median', _g)}, {c('trace_P_dwell_growth_max', _g)}"]
            + ["/".join("yes" if x else "no" for x in sorted(nan)), _outcome(r, "duration_s")]
        )
    return markdown_table(head, lines) + "\n" + replica_note(rows)


def fault_markdown(rows: list[dict]) -> str:
    """A markdown table of :func:`~pinadapt.reliability.fault_study`'s rows."""
    f4 = lambda x: _fmt([x]) if np.isfinite(x) else "nan"  # noqa: E731
    head = ["scenario", "controller", "max error deg (j1 j2 j3)", f"error at {FAULT_RUN_DURATION:g} s deg"]
    lines = []
    for r in rows:
        c = functools.partial(_key, r)
        lines.append(
            [r["scenario"], r["variant"], c("max_error_deg", f4), c("settle_error_deg", f4)]
            + [c("peak_torque_nm", lambda x: f"{x:.1f}"), c("saturated_steps", lambda x: f"{x:g}")]
            + [_outcome(r, "stop_s")]
        )
    return markdown_table([*head, "peak torque N m", "saturated steps", "diverged"], lines) + "\n" + replica_note(rows)


# ------------------------------------------------------------------------------------------------- figures
def _figure(nrows: int, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, height))
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, axes


def _save_png(fig, path) -> None:
    from .plots import save_figure

    fig.tight_layout()
    save_figure(fig, path, dpi=110)


#: Floor of the log-scale error plots [deg].
ERROR_FLOOR_DEG = 1e-4


def plot_errors(results: dict, path, title: str) -> None:
    """|tracking error| [deg] per joint over time (log scale), one line per controller, one panel per joint."""
    n = next(iter(results.values())).error.shape[1]
    fig, axes = _figure(n, 2.2 * n)
    for label, res in results.items():
        e = np.maximum(np.abs(np.degrees(res.error)), ERROR_FLOOR_DEG)
        for j in range(n):
            axes[j].semilogy(res.t, e[:, j], lw=1, label=label)
    for j in range(n):
        axes[j].set_ylabel(f"|e{j + 1}| [deg]")
        axes[j].grid(alpha=0.3, which="both")
    axes[0].set_title(title)
    axes[-1].set_xlabel("t [s]")
    axes[0].legend(fontsize=7, ncol=2)
    _save_png(fig, path)


def plot_trace(results: dict, path) -> None:
    """trace(P) of the identifiers over a long run, log scale (PNG)."""
    fig, (ax,) = _figure(1, 3.2)
    for label, res in results.items():
        tr = trace_of(res)
        if tr is None:
            continue
        ax.semilogy(res.t[: len(tr)], tr, lw=1, label=label)
    _finish(fig, ax, path, "t [s]", "trace(P)", "RLS covariance over a long back-and-forth run")


def _finish(fig, ax, path, xlabel: str, ylabel: str, title: str) -> None:
    """Label a one-panel log-scale figure, grid and legend it, and write it to ``path`` (PNG)."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    _save_png(fig, path)


def plot_cycles(rows: list[dict], path) -> None:
    """Max |error| [deg] (over the joints) per forth-and-back cycle, one line per variant, log scale (PNG)."""
    fig, (ax,) = _figure(1, 3.4)
    for r in rows:
        y = np.maximum(np.asarray(r["cycle_max_error_deg"], dtype=float), ERROR_FLOOR_DEG)
        ax.semilogy(np.arange(1, len(y) + 1), y, marker="o", ms=3, lw=1, label=r["variant"])
    labels = ("cycle (forth, rest, back, rest)", "max |e| in the cycle [deg]", "Tracking error from cycle to cycle")
    _finish(fig, ax, path, *labels)
