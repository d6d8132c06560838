"""The real-loop study: every controller against the effects of a real arm and a digital loop, on both plants.

The paper's case (the PUMA's 1 s motion, 2.3 kg, the +-10% inertia error, torques clipped at the rated limits),
each controller at T = 1 and 5 ms, with the plant effects of :mod:`pinadapt.effects` one at a time, the PUMA 560
preset, one and two periods of delay, and the preset with one period of delay; on the Pinocchio plant and on the
MuJoCo plant. Every effect is the plant's alone: the controllers' nominal models are those of the paper's case.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .effects import load_preset
from .exceptions import PinadaptError
from .experiments.replicas import merged_row, replica_note, replica_offsets, replica_start_deg, row_cell
from .metrics import compute_metrics
from .progress import Progress
from .reliability import Variant
from .runs import SimulationSettings, run
from .tables import markdown_table, nums

#: Time constant of the actuator-lag case [s]: our choice (a current loop of a few hundred Hz), not a datum of
#: the PUMA 560; a parameter of :func:`real_loop_study`.
LAG = 0.002


@dataclass(frozen=True)
class Case:
    """A real-loop case: a short key, a label and the plant fields of :class:`SimulationSettings`."""

    key: str
    label: str
    overrides: dict = field(default_factory=dict)


def real_loop_cases(lag: float = LAG) -> tuple[Case, ...]:
    """The cases of the study; each effect alone takes the ``puma560`` preset's value (the lag: ``lag`` [s])."""
    p = {k: tuple(v.tolist()) for k, v in load_preset("puma560").items()}
    return (
        Case("none", "none", {}),
        Case("viscous", "viscous", {"viscous": p["viscous"]}),
        Case("coulomb", "Coulomb", {"coulomb": p["coulomb"]}),
        Case("armature", "armature", {"armature": p["armature"]}),
        Case("lag", f"actuator lag {lag * 1e3:g} ms", {"actuator_lag": lag}),
        Case("puma560", "puma560", {"effects": "puma560"}),
        Case("delay1", "delay 1", {"delay": 1}),
        Case("delay2", "delay 2", {"delay": 2}),
        Case("puma560-delay1", "puma560 + delay 1", {"effects": "puma560", "delay": 1}),
    )


#: The controllers of the study: every registered controller, the paper's adaptive one in both unit systems.
REAL_LOOP_VARIANTS: tuple[Variant, ...] = (
    Variant("pd", "pd", "pd", {}),
    Variant("adaptive-si", "adaptive (si)", "adaptive", {"units": "si"}),
    Variant("adaptive-deg", "adaptive (deg)", "adaptive", {"units": "deg"}),
    Variant("onestep", "onestep-analytic", "onestep-analytic", {}),
    Variant("tvlqr", "tvlqr-analytic", "tvlqr-analytic", {}),
    Variant("adaptive-residual", "adaptive-residual", "adaptive-residual", {}),
)

#: The plants compared.
PLANTS = ("pinocchio", "mujoco")


def real_loop_study(
    *,
    payload: float = 2.3,
    periods: Sequence[float] = (1e-3, 5e-3),
    variants: Sequence[Variant] = REAL_LOOP_VARIANTS,
    cases: Sequence[Case] | None = None,
    plants: Sequence[str] = PLANTS,
    progress: Progress | None = None,
    replicas: int = 1,
) -> list[dict]:
    """Every variant under every case at every period on every plant.

    Parameters
    ----------
    payload : float
        The paper's unknown payload [kg].
    periods : sequence of float
        Sampling periods T [s].
    variants : sequence of Variant
        The controllers and their options.
    cases : sequence of Case, optional
        The plant effects (default :func:`real_loop_cases`).
    plants : sequence of str
        ``pinocchio`` and/or ``mujoco``.
    progress : Progress, optional
        Counts one item per run.
    replicas : int
        Runs of each rounding-sensitive variant (the paper's controller), the start of joints 2 and 3 moved by
        0, +1, -1, ... ulp; its row then carries every replica's row under ``"replicas"``.

    Returns
    -------
    list of dict
        One row per run: ``case``, ``case_key``, ``plant``, ``period_s``, ``variant``, ``key``, ``max_error_deg``
        (true state, per joint) [deg], ``peak_torque_nm`` [N m], ``saturated_steps``, ``diverged``, ``reason``. A
        run that is refused (a bad combination) is a row whose ``reason`` says why.
    """
    cases = real_loop_cases() if cases is None else cases
    rows = []
    for plant in plants:
        for T in periods:
            for case in cases:
                for var in variants:
                    offsets = replica_offsets(var.controller, replicas)
                    runs = []
                    for k in offsets:
                        q0 = replica_start_deg(k) if k else None
                        runs.append(_run_row(var, case, plant, T, payload, q0))
                        if progress is not None:
                            rep = f", replica {k:+d}" if k else ""
                            progress.step(f"{plant} T = {T * 1e3:g} ms {case.label} / {var.label}{rep}")
                    rows.append(merged_row(runs, offsets))
    return rows


def _run_row(var: Variant, case: Case, plant: str, T: float, payload: float, q0_deg) -> dict:
    """One run of the study as a row (a refused combination is a row whose ``reason`` says why)."""
    s = SimulationSettings(
        controller=var.controller,
        payload=payload,
        period=T,
        plant=plant,
        options=dict(var.options),
        q0_deg=q0_deg,
        **case.overrides,
    )
    row = {"case": case.label, "case_key": case.key, "plant": plant, "period_s": T}
    row.update({"variant": var.label, "key": var.key})
    try:
        m = compute_metrics(run(s))
    except PinadaptError as exc:
        nan = [math.nan] * 3
        row.update(max_error_deg=nan, peak_torque_nm=nan, saturated_steps=0, diverged=True)
        row["reason"] = f"not run: {exc}"
    else:
        row.update(
            max_error_deg=m.max_error_deg,
            peak_torque_nm=m.peak_torque_nm,
            saturated_steps=m.saturated_steps,
            diverged=m.diverged,
            reason=m.reason,
        )
    return row


def _diverged(row: dict) -> str:
    reps = row.get("replicas") or [row]
    broke = [r for r in reps if r["diverged"]]
    if not broke:
        return "no"
    if len(broke) == len(reps) and len({_short(r["reason"]) for r in broke}) == 1:
        return _short(broke[0]["reason"])
    return f"{len(broke)} of {len(reps)}: " + ", ".join(_short(r["reason"]) for r in broke)


def _short(reason: str) -> str:
    """'step 150 (t = 0.1500 s): ...' -> 'at 0.150 s'."""
    if "t = " in reason:
        t = reason.split("t = ", 1)[1].split(" s", 1)[0]
        try:
            return f"at {float(t):.3f} s"
        except ValueError:
            pass
    return reason[:60]


def real_loop_markdown(rows: Sequence[dict]) -> str:
    """One table per period: rows (case, variant), max error per joint and peak torques on each plant."""
    plants = list(dict.fromkeys(r["plant"] for r in rows))
    out = []
    for T in dict.fromkeys(r["period_s"] for r in rows):
        out.append(f"### T = {T * 1e3:g} ms\n")
        head = ["case", "controller"]
        for p in plants:
            head += [f"{p}: max error deg (j1 j2 j3)", "peak torque N m", "sat. steps", "diverged"]
        by = {(r["case"], r["variant"], r["plant"]): r for r in rows if r["period_s"] == T}
        lines = []
        for case, var in dict.fromkeys((r["case"], r["variant"]) for r in rows if r["period_s"] == T):
            line = [case, var]
            for p in plants:
                r = by.get((case, var, p))
                if r is None:
                    line += ["", "", "", ""]
                    continue
                g4 = lambda x: nums([x], ".4g")  # noqa: E731
                line += [
                    row_cell(r, lambda x: x["max_error_deg"], g4),
                    row_cell(r, lambda x: x["peak_torque_nm"], g4),
                    row_cell(r, lambda x: x["saturated_steps"], lambda x: f"{x:g}"),
                    _diverged(r),
                ]
            lines.append(line)
        out += [markdown_table(head, lines), ""]
    return "\n".join(out) + replica_note(list(rows))


def plot_real_loop(rows: Sequence[dict], path) -> None:
    """Worst-joint max error [deg] (log colour) of each variant (rows) under each case (columns), per plant and
    period; diverged runs are marked x."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .io import atomic_write_bytes

    plants = list(dict.fromkeys(r["plant"] for r in rows))
    periods = list(dict.fromkeys(r["period_s"] for r in rows))
    cases = list(dict.fromkeys(r["case"] for r in rows))
    variants = list(dict.fromkeys(r["variant"] for r in rows))
    fig, axes = plt.subplots(len(periods), len(plants), figsize=(5.5 * len(plants), 3.6 * len(periods)), squeeze=False)
    by = {(r["plant"], r["period_s"], r["case"], r["variant"]): r for r in rows}
    im = None
    for i, T in enumerate(periods):
        for j, p in enumerate(plants):
            ax = axes[i, j]
            Z = np.full((len(variants), len(cases)), np.nan)
            for a, v in enumerate(variants):
                for b, c in enumerate(cases):
                    r = by.get((p, T, c, v))
                    if r is None:
                        continue
                    e = np.asarray(r["max_error_deg"], dtype=float)
                    if not r["diverged"] and np.all(np.isfinite(e)):
                        Z[a, b] = np.log10(max(float(e.max()), 1e-6))
                    else:
                        ax.text(b, a, "x", ha="center", va="center", color="red", fontsize=12)
            im = ax.imshow(Z, vmin=-3, vmax=2, cmap="viridis", aspect="auto")
            ax.set_xticks(range(len(cases)), cases, rotation=45, ha="right", fontsize=7)
            ax.set_yticks(range(len(variants)), variants, fontsize=7)
            ax.set_title(f"{p}, T = {T * 1e3:g} ms", fontsize=9)
    if im is not None:
        cb = fig.colorbar(im, ax=axes, shrink=0.8)
        cb.set_label("log10 max error, worst joint [deg] (x: diverged)")
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
