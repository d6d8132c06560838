"""Reliability studies: long runs, a payload picked up mid-motion, encoder quantization and sensor noise.

Two experiments, each returning plain data (rows of dicts) that ``pinadapt faults`` writes as tables and figures:

- :func:`long_run_study`: the paper's motion forth and back for ``duration`` seconds with each adaptive variant:
  no NaN, the RLS covariance with and without a guard (the literal run's windup), the error per cycle.
- :func:`fault_study`: each controller under a pick-up at 0.3 s, quantization, noise, and all of them at once,
  with the torques saturated at the rated limits.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .controllers import CONTROLLERS
from .metrics import compute_metrics
from .simulate import SimulationSettings, run

#: Encoder resolution of the quantization scenario: a 16-bit absolute encoder, 2 pi / 2^16 [rad].
ENCODER_RESOLUTION = 2 * math.pi / 2**16
#: Measurement noise of the noise scenario: (position [rad], velocity [rad/s]) standard deviations.
NOISE_STD = (1e-4, 1e-2)


@dataclass(frozen=True)
class Variant:
    """A controller configuration by name: registry name plus constructor options."""

    label: str
    controller: str
    options: dict

    def available(self) -> bool:
        return self.controller in CONTROLLERS


#: The adaptive variants of the long-run study.
LONG_RUN_VARIANTS: tuple[Variant, ...] = (
    Variant("adaptive (si, no guard)", "adaptive", {"units": "si", "guard": "none"}),
    Variant("adaptive (deg, no guard)", "adaptive", {"units": "deg", "guard": "none"}),
    Variant("adaptive (deg, trace guard)", "adaptive", {"units": "deg", "guard": "trace"}),
    Variant("adaptive-residual", "adaptive-residual", {}),
)

#: The controllers of the fault study.
FAULT_VARIANTS: tuple[Variant, ...] = (
    Variant("pd", "pd", {}),
    Variant("adaptive (si)", "adaptive", {"units": "si"}),
    Variant("adaptive (deg)", "adaptive", {"units": "deg"}),
    Variant("adaptive (deg, trace guard)", "adaptive", {"units": "deg", "guard": "trace"}),
    Variant("tvlqr-analytic", "tvlqr-analytic", {}),
    Variant("adaptive-residual", "adaptive-residual", {}),
)

#: Fault scenarios: name -> SimulationSettings overrides (payload 2.3 kg in all of them).
SCENARIOS: dict[str, dict] = {
    "carried from start": {},
    "picked up at 0.3 s": {"payload_pickup_time": 0.3},
    "16-bit encoders": {"quantization": ENCODER_RESOLUTION},
    "sensor noise": {"noise_std": NOISE_STD},
    "pick-up + encoders + noise": {
        "payload_pickup_time": 0.3,
        "quantization": ENCODER_RESOLUTION,
        "noise_std": NOISE_STD,
    },
}


def cycle_errors(result, leg_time: float) -> np.ndarray:
    """Max |error| [deg] per joint in each forth-and-back cycle (two legs of ``leg_time`` seconds): (cycles, n)."""
    e = np.abs(np.degrees(result.error))
    t = result.t
    cycles = int(math.floor((t[-1] + 1e-9) / (2 * leg_time)))
    out = np.full((cycles, e.shape[1]), np.nan)
    for c in range(cycles):
        sel = (t >= c * 2 * leg_time) & (t < (c + 1) * 2 * leg_time)
        block = e[sel]
        block = block[np.all(np.isfinite(block), axis=1)]
        if block.size:
            out[c] = block.max(axis=0)
    return out


def long_run_study(
    duration: float = 60.0,
    *,
    payload: float = 2.3,
    period: float = 1e-3,
    dwell: float = 0.5,
    variants: Sequence[Variant] = LONG_RUN_VARIANTS,
    progress: Callable[[str], None] | None = None,
) -> tuple[list[dict], dict]:
    """The paper's motion forth and back for ``duration`` seconds with each variant.

    Returns
    -------
    rows : one dict per variant: max error per joint [deg], error per cycle (first, last, growth ratio),
        max and final trace(P), NaN seen, diverged and reason.
    results : label -> SimulationResult (for figures).
    """
    leg = 1.0 + dwell
    cycles = max(1, int(round(duration / (2 * leg))))
    rows, results = [], {}
    for var in variants:
        if not var.available():
            continue
        if progress:
            progress(f"long run: {var.label}")
        res = run(
            SimulationSettings(controller=var.controller, payload=payload, period=period, cycles=cycles, dwell=dwell,
                               options=dict(var.options))
        )  # fmt: skip
        m = compute_metrics(res)
        ce = cycle_errors(res, leg)
        tr = res.diagnostics.get("trace_P")
        if tr is None:
            tr = res.diagnostics.get("residual_trace_P")
        tr = np.asarray(tr, dtype=float) if tr is not None else np.full(1, np.nan)
        good = ce[np.all(np.isfinite(ce), axis=1)]
        first = good[1] if len(good) > 1 else (good[0] if len(good) else np.full(ce.shape[1], np.nan))
        last = good[-1] if len(good) else np.full(ce.shape[1], np.nan)
        rows.append(
            {
                "variant": var.label,
                "controller": var.controller,
                "options": var.options,
                "duration_s": float(res.t[-1]),
                "cycles": cycles,
                "max_error_deg": m.max_error_deg,
                "second_cycle_max_error_deg": np.asarray(first).tolist(),
                "last_cycle_max_error_deg": np.asarray(last).tolist(),
                "growth_last_over_second": float(np.max(np.asarray(last) / np.maximum(first, 1e-12))),
                "trace_P_max": float(np.nanmax(tr)) if np.isfinite(tr).any() else math.nan,
                "trace_P_final": float(tr[np.isfinite(tr)][-1]) if np.isfinite(tr).any() else math.nan,
                "nan_in_state": bool(np.isnan(res.q[: res.steps + 1]).any()),
                "diverged": res.diverged,
                "reason": res.reason,
                "saturated_steps": m.saturated_steps,
            }
        )
        results[var.label] = res
    return rows, results


def fault_study(
    *,
    payload: float = 2.3,
    period: float = 1e-3,
    seed: int = 0,
    variants: Sequence[Variant] = FAULT_VARIANTS,
    scenarios: dict[str, dict] | None = None,
    progress: Callable[[str], None] | None = None,
) -> tuple[list[dict], dict]:
    """Each controller under each fault scenario of :data:`SCENARIOS`, saturation on.

    Returns rows (one per controller and scenario: max error per joint [deg], error after the motion, peak
    torques, saturated steps, diverged) and the results of the pick-up scenario per controller (for a figure).
    """
    scenarios = SCENARIOS if scenarios is None else scenarios
    rows, pickup = [], {}
    for name, over in scenarios.items():
        for var in variants:
            if not var.available():
                continue
            if progress:
                progress(f"faults: {name} / {var.label}")
            res = run(
                SimulationSettings(controller=var.controller, payload=payload, period=period, seed=seed,
                                   duration=1.5, options=dict(var.options), **over)
            )  # fmt: skip
            m = compute_metrics(res)
            after = res.t >= 1.0
            e_after = np.abs(np.degrees(res.error[after]))
            e_after = e_after[np.all(np.isfinite(e_after), axis=1)]
            rows.append(
                {
                    "scenario": name,
                    "variant": var.label,
                    "controller": var.controller,
                    "max_error_deg": m.max_error_deg,
                    "settle_error_deg": (
                        e_after[-1] if len(e_after) else np.full(len(m.max_error_deg), np.nan)
                    ).tolist(),
                    "peak_torque_nm": m.peak_torque_nm,
                    "saturated_steps": m.saturated_steps,
                    "diverged": m.diverged,
                    "reason": m.reason,
                }
            )
            if "payload_pickup_time" in over and len(over) == 1:
                pickup[var.label] = res
    return rows, pickup


def _fmt(xs) -> str:
    return " ".join(f"{x:.4f}" if math.isfinite(x) else "nan" for x in xs)


def long_run_markdown(rows: list[dict]) -> str:
    """A markdown table of :func:`long_run_study`'s rows."""
    out = [
        "| variant | run [s] | max error deg (j1 j2 j3) | 2nd cycle max deg | last cycle max deg | growth | "
        "max trace(P) | final trace(P) | NaN | diverged |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['variant']} | {r['duration_s']:.1f} | {_fmt(r['max_error_deg'])} | "
            f"{_fmt(r['second_cycle_max_error_deg'])} | {_fmt(r['last_cycle_max_error_deg'])} | "
            f"{r['growth_last_over_second']:.2f} | {r['trace_P_max']:.3g} | {r['trace_P_final']:.3g} | "
            f"{'yes' if r['nan_in_state'] else 'no'} | {r['reason'] or 'no'} |"
        )
    return "\n".join(out) + "\n"


def fault_markdown(rows: list[dict]) -> str:
    """A markdown table of :func:`fault_study`'s rows."""
    out = [
        "| scenario | controller | max error deg (j1 j2 j3) | error at 1.5 s deg | peak torque N m | saturated steps "
        "| diverged |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['scenario']} | {r['variant']} | {_fmt(r['max_error_deg'])} | {_fmt(r['settle_error_deg'])} | "
            f"{' '.join(f'{x:.1f}' for x in r['peak_torque_nm'])} | {r['saturated_steps']} | "
            f"{r['reason'] or 'no'} |"
        )
    return "\n".join(out) + "\n"


def plot_errors(results: dict, path, title: str) -> None:
    """Tracking error [deg] per joint over time, one line per controller, one panel per joint (PNG, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .io import atomic_write_bytes

    n = next(iter(results.values())).error.shape[1]
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.2 * n), sharex=True)
    for label, res in results.items():
        for j in range(n):
            axes[j].plot(res.t, np.degrees(res.error[:, j]), lw=1, label=label)
    for j in range(n):
        axes[j].set_ylabel(f"e{j + 1} [deg]")
        axes[j].grid(alpha=0.3)
    axes[0].set_title(title)
    axes[-1].set_xlabel("t [s]")
    axes[0].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def plot_trace(results: dict, path) -> None:
    """trace(P) of the identifiers over a long run, log scale (PNG, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import io

    import matplotlib.pyplot as plt

    from .io import atomic_write_bytes

    fig, ax = plt.subplots(figsize=(8, 3.2))
    for label, res in results.items():
        tr = res.diagnostics.get("trace_P", res.diagnostics.get("residual_trace_P"))
        if tr is None:
            continue
        ax.semilogy(res.t[: len(tr)], np.asarray(tr, dtype=float), lw=1, label=label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("trace(P)")
    ax.set_title("RLS covariance over a long back-and-forth run")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
