"""The numbers of docs/adaptive.md: controllers x units x payloads, identification errors, and the guard study.

Usage::

    python scripts/adaptive_table.py                  # table of max error per joint, and identification errors
    python scripts/adaptive_table.py --guards         # the covariance-guard study (a few minutes)
    python scripts/adaptive_table.py --all --out docs/adaptive_numbers.md

Every run is the paper's set-up with the package's defaults (PUMA, 1 s motion (0,45,45) -> (90,-45,135) deg,
T = 1 ms, nominal inertia scales (1.1, 0.9, 1.1), torques saturated at the URDF's effort limits); only what a
column names is changed. Nothing here is tuned: the settings are the defaults of the controllers.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

import pinadapt
from pinadapt import analysis
from pinadapt.experiments.replicas import format_spread, outcome_text, replica_offsets, replica_start_deg, ulp_offsets
from pinadapt.identification import DEFAULT_TRACE_MAX
from pinadapt.io import atomic_write_text

PAYLOADS = (0.0, 1.15, 2.3)

#: Replicas per row of the paper's controller in the holds and the guard study (``--replicas``).
REPLICAS = 3

#: (label, controller, options) of the table's rows.
ROWS = (
    ("pd", "pd", {}),
    ("adaptive si", "adaptive", {"units": "si"}),
    ("adaptive deg", "adaptive", {"units": "deg"}),
    ("onestep-analytic si", "onestep-analytic", {"units": "si"}),
    ("onestep-analytic deg", "onestep-analytic", {"units": "deg"}),
    ("tvlqr-analytic si", "tvlqr-analytic", {"units": "si"}),
    ("tvlqr-analytic deg", "tvlqr-analytic", {"units": "deg"}),
)


def _fmt(x: float) -> str:
    if not math.isfinite(x):
        return "nan"
    return f"{x:.4f}" if abs(x) < 100 else f"{x:.1f}"


def _errs(res, t0: float = 0.0, t1: float = math.inf) -> np.ndarray:
    """max |e_j| over t0 <= t <= t1 [deg], (n,)."""
    sel = (res.t >= t0 - 1e-12) & (res.t <= t1 + 1e-12)
    e = res.error[sel]
    e = e[np.all(np.isfinite(e), axis=1)]
    return np.degrees(np.abs(e).max(axis=0)) if len(e) else np.full(res.error.shape[1], np.nan)


def _identification_row(label: str, m: float, res, units: str) -> str:
    """Medians (k >= 100) of the identification errors of one adaptive run, and where A's error sits."""
    d = res.diagnostics
    k = d["compare_k"]
    sel = k >= 100  # after the first 0.1 s (the initial guess A(0) = 0.5 I is forgotten)
    eB, eA, eAd = (d[key][sel] for key in ("B_rel_err_true", "A_rel_err_true", "A_dyn_rel_err_true"))
    n = res.error.shape[1]
    A_hat, A_true = d["A_hat"][k][sel], d["A_true"][sel]  # (M, 2n, 2n)
    E = A_hat - A_true
    share = np.sum(E[:, n:, :n] ** 2, axis=(1, 2)) / np.sum(E**2, axis=(1, 2))  # of ||E||^2 in the qdd/q block
    S = 1.0 if units == "si" else math.degrees(1.0)
    x_q = S * np.abs(res.error[k][sel])  # (M, n) position error, controller units
    b_v = np.abs(d["bias_true"][sel][:, n:])  # (M, n) the affine term, velocity rows
    vals = (
        np.median(eB),
        np.max(eB),
        np.median(eA),
        np.max(eA),
        np.median(eAd),
        np.median(d["B_rel_err_nom_vs_true"][sel]),
        np.median(d["A_rel_err_nom_vs_true"][sel]),
        np.median(share),
        np.median(np.linalg.norm(A_hat[:, n:, :n], axis=(1, 2))),
        np.median(np.linalg.norm(A_true[:, n:, :n], axis=(1, 2))),
        np.median(np.linalg.norm(b_v, axis=1) / np.linalg.norm(x_q, axis=1)),
    )
    return f"| {label} | {m:g} | " + " | ".join(f"{v:.3g}" for v in vals) + " |"


IDENT_HEADER = (
    "| run | payload [kg] | e_B: median | e_B: max | e_A: median | e_A: max | e_A,dyn: median "
    "| e_B nominal vs true | e_A nominal vs true | share of e_A^2 in qdd/q block | norm A_hat qdd/q "
    "| norm A_true qdd/q | norm bias / norm x_q |\n" + "|---" * 13 + "|"
)

IDENT_NOTE = (
    "Relative Frobenius errors against the true model (with the payload): e_X = ||X_hat - X_true|| / ||X_true||, "
    "e_A,dyn = ||A_hat - A_true|| / ||A_true - I||; 'nominal vs true' are the nominal model's own errors (what the "
    "controller was told). The qdd/q block is A's lower-left n x n block (velocity rows, position columns). bias = "
    "B_true (u_n - tau_true), the affine term of the true perturbation dynamics about the nominal torques "
    "(velocity rows), against the position error x_q: the size of the qdd/q entries that would explain it. "
    "Medians over k >= 100 (t in [0.1, 1) s), controller units."
)


def table() -> str:
    """Max error [deg] per joint for every row and payload, and the identification errors of the adaptive runs."""
    lines = [
        "| controller | payload [kg] | max error j1 [deg] | j2 | j3 | diverged |",
        "|---|---|---|---|---|---|",
    ]
    ident = [IDENT_HEADER]
    for label, ctrl, opts in ROWS:
        for m in PAYLOADS:
            res = pinadapt.run(controller=ctrl, payload=m, options=dict(opts))
            e = pinadapt.compute_metrics(res).max_error_deg
            why = f"yes: {res.reason}" if res.diverged else "no"
            lines.append(f"| {label} | {m:g} | " + " | ".join(_fmt(x) for x in e) + f" | {why} |")
            if "A_rel_err_true" in res.diagnostics:
                ident.append(_identification_row(label, m, res, opts.get("units", "si")))
    return (
        "### Max tracking error per joint [deg], T = 1 ms, saturation on, default settings\n\n"
        + "\n".join(lines)
        + "\n\n### Identified vs true model along the motion\n\n"
        + IDENT_NOTE
        + "\n\n"
        + "\n".join(ident)
        + "\n"
    )


def validity() -> str:
    """The paper's Figs. 3-5 as numbers: first-order term vs higher-order terms along the motion."""
    lines = [
        "### Linearization validity along the paper's motion (true model, 1 deg, 1 deg/s, 1 N m on every joint)\n",
        "max_k |first-order| and max_k |higher-order| joint accelerations [rad/s^2], and their ratio.\n",
        "| payload [kg] | perturbation | first j1, j2, j3 | higher j1, j2, j3 | ratio j1, j2, j3 |",
        "|---|---|---|---|---|",
    ]
    for m in (0.0, 2.3):
        setup = pinadapt.build(pinadapt.SimulationSettings(payload=m))
        lv = analysis.linearization_validity(setup.true_robot, setup.reference)
        for part, name in (("", "all"), ("_q", "position"), ("_v", "velocity"), ("_tau", "torque")):
            f = np.abs(lv["first_order" + part]).max(axis=0)
            h = np.abs(lv["higher_order" + part]).max(axis=0)
            lines.append(
                f"| {m:g} | {name} | {', '.join(f'{x:.3g}' for x in f)} | {', '.join(f'{x:.3g}' for x in h)} "
                f"| {', '.join(f'{x:.3g}' for x in h / f)} |"
            )
    return "\n".join(lines) + "\n"


HOLD_ROWS = (
    ("adaptive si", "adaptive", {"units": "si"}),
    ("adaptive deg", "adaptive", {"units": "deg"}),
    ("adaptive deg, trace guard", "adaptive", {"units": "deg", "guard": "trace"}),
    ("onestep-analytic deg", "onestep-analytic", {"units": "deg"}),
    ("tvlqr-analytic deg", "tvlqr-analytic", {"units": "deg"}),
)


def holds(duration: float = 8.0, payload: float = 2.3, replicas: int = REPLICAS) -> str:
    """|error| per joint at the end of the motion and through a hold, for the one-step and LQ controllers."""
    times = (1.0, 2.0, 4.0, duration)
    head = " | ".join(f"t = {t:g} s" for t in times)
    lines = [
        f"### Holds: payload {payload:g} kg, 1 s motion then a {duration - 1:g} s hold; |error| j1, j2, j3 [deg]\n",
        f"| controller | {head} | diverged |",
        "|---" * (len(times) + 2) + "|",
    ]
    # the rows of the paper's controller are `replicas` replicas: a number that moves by more than 1% over them is
    # given as median (min-max)
    for label, ctrl, opts in HOLD_ROWS:
        runs = [
            pinadapt.run(
                controller=ctrl, payload=payload, duration=duration, options=dict(opts), q0_deg=replica_start_deg(k)
            )
            for k in replica_offsets(ctrl, replicas)
        ]
        cells = []
        for t in times:
            at = [np.degrees(np.abs(r.error[min(int(round(t / r.period)), len(r.error) - 1)])) for r in runs]
            cells.append(_joints(at))
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {_outcome(runs)} |")
    return "\n".join(lines) + "\n"


def _run_adaptive(units: str, guard: str, trace_max, forgetting: float, duration: float, payload: float = 2.3,
                  dx0: np.ndarray | None = None, ulp: int = 0):  # fmt: skip
    """One run of the paper's controller; ``ulp`` moves the start of joints 2 and 3 by (ulp, -ulp) ulp (a
    replica, docs/rounding.md), ``dx0`` [rad] moves the plant's start (the reference is unchanged)."""
    opts = {"units": units, "guard": guard, "forgetting": forgetting}
    if trace_max is not None:
        opts["trace_max"] = trace_max
    q0 = replica_start_deg(ulp)
    s = pinadapt.SimulationSettings(controller="adaptive", payload=payload, duration=duration, options=opts, q0_deg=q0)
    setup = pinadapt.build(s)
    plant = setup.plant
    if dx0 is not None:
        reset = plant.reset
        plant.reset = lambda q0, v0: reset(q0 + dx0, v0)
    return pinadapt.simulate(setup.controller, plant, setup.reference)


def _replicas(count: int, *args) -> list:
    return [_run_adaptive(*args, ulp=k) for k in ulp_offsets(count)]


def _joints(errs: list[np.ndarray]) -> str:
    """Per-joint max errors over replicas: each joint one number, or its spread where it is rounding-sensitive."""
    E = np.array(errs)
    return ", ".join(format_spread(E[:, j], _fmt) for j in range(E.shape[1]))


def _outcome(runs) -> str:
    return outcome_text([(r.reason if r.diverged else "", r.steps * r.period) for r in runs])


GUARD_CONFIGS = (
    ("none", "none", None),
    ("trace 1.35e4 (= trace P0)", "trace", 1.35e4),
    ("trace 1e5", "trace", 1e5),
    ("trace 1e6", "trace", 1e6),
    ("trace 1e7", "trace", 1e7),
    ("trace 1e8", "trace", 1e8),
    ("trace 1e10", "trace", 1e10),
    ("eig cap 1500 (= P0)", "eig", None),
    ("eig cap 1.1e7", "eig", 1e8),
)
NONE, TRACE_DEFAULT = GUARD_CONFIGS[0], (f"trace default {DEFAULT_TRACE_MAX:g}", "trace", None)
EIG_P0, EIG_HIGH = GUARD_CONFIGS[-2], GUARD_CONFIGS[-1]


def _peak(x: np.ndarray, upto: int) -> float:
    x = x[:upto]
    x = x[np.isfinite(x)]
    return float(x.max()) if len(x) else math.nan


def guard_study(replicas: int = REPLICAS) -> str:
    """trace(P) and errors over the motion and a 30 s hold, for each guard; then stronger forgetting; then the
    sensitivity to tiny changes of the start state."""
    n = replicas
    g3 = lambda x: f"{x:.3g}"  # noqa: E731
    out = [
        "### Windup: r = 0.95, payload 2.3 kg, 1 s motion then a 30 s hold at the goal\n",
        "max trace(P) up to t; max cond(P) = max_k eig_max/eig_min; max error [deg] in the motion (t <= 1 s), "
        f"and in the hold up to 11 s and 31 s. Each row is {n} replicas (the start of joints 2 and 3 moved by "
        f"{ulp_offsets(n)} ulp, docs/rounding.md): a number that moves by more than 1% over them is given as "
        "median (min-max); the others are the same on every replica.\n",
        "| units | guard | tr P @1 s | tr P max 11 s | tr P max 31 s | cond P max 31 s | err motion j1, j2, j3 "
        "| err hold <= 11 s | err hold <= 31 s | diverged |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for units in ("si", "deg"):
        for label, guard, tmax in GUARD_CONFIGS:
            runs = _replicas(n, units, guard, tmax, 0.95, 31.0)
            tr = [r.diagnostics["trace_P"] for r in runs]
            cond = [np.abs(r.diagnostics["P_eig_max"] / r.diagnostics["P_eig_min"]) for r in runs]
            peaks = [format_spread([_peak(x, k) for x in tr], g3) for k in (1000, 11000, 31000)]
            cells = [_joints([_errs(r, a, b) for r in runs]) for a, b in ((0, 1), (1, 11), (1, 31))]
            out.append(
                f"| {units} | {label} | {' | '.join(peaks)} | {format_spread([_peak(c, 31000) for c in cond], g3)} "
                f"| {' | '.join(cells)} | {_outcome(runs)} |"
            )
            print(out[-1], file=sys.stderr, flush=True)
    out += [
        "\n### Stronger forgetting, 1 s motion then a 10 s hold, payload 2.3 kg\n",
        f"{n} replicas per row, as above.\n",
        "| units | r | guard | tr P max | max error j1, j2, j3 [deg] | diverged |",
        "|---|---|---|---|---|---|",
    ]
    for units in ("si", "deg"):
        for r in (0.9, 0.8, 0.5):
            for label, guard, tmax in (NONE, TRACE_DEFAULT, EIG_P0):
                runs = _replicas(n, units, guard, tmax, r, 11.0)
                trp = format_spread([_peak(x.diagnostics["trace_P"], 11000) for x in runs], g3)
                out.append(
                    f"| {units} | {r:g} | {label} | {trp} | {_joints([_errs(x) for x in runs])} | {_outcome(runs)} |"
                )
                print(out[-1], file=sys.stderr, flush=True)
    rng = np.random.default_rng(20240611)
    sizes = (1e-9, 1e-6)  # [rad]
    seeds = 6
    out += [
        "\n### Sensitivity to tiny changes of the start state: r = 0.95, payload 2.3 kg, 1 s motion + 4 s hold\n",
        f"The plant starts {sizes} rad off the reference on each joint (random signs, {seeds} draws per size, "
        "seeded); the reference is unchanged. Spread = max / min over the draws of the max error [deg] of each "
        "joint over the whole run (1 = insensitive).\n",
        "| units | guard | delta [rad] | max error j1 range | j2 range | j3 range | spread j1, j2, j3 "
        "| tr P max range |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for units in ("si", "deg"):
        for label, guard, tmax in (NONE, TRACE_DEFAULT, EIG_P0, EIG_HIGH):
            for size in sizes:
                errs, trs = [], []
                for _ in range(seeds):
                    dx0 = size * rng.choice((-1.0, 1.0), size=3)
                    res = _run_adaptive(units, guard, tmax, 0.95, 5.0, dx0=dx0)
                    errs.append(_errs(res))
                    trs.append(_peak(res.diagnostics["trace_P"], res.steps))
                E = np.array(errs)
                lo, hi = E.min(axis=0), E.max(axis=0)
                rngs = [f"{_fmt(a)}-{_fmt(b)}" for a, b in zip(lo, hi, strict=True)]
                out.append(
                    f"| {units} | {label} | {size:g} | " + " | ".join(rngs)
                    + f" | {', '.join(f'{x:.3g}' for x in hi / lo)} | {min(trs):.3g}-{max(trs):.3g} |"
                )  # fmt: skip
                print(out[-1], file=sys.stderr, flush=True)
    return "\n".join(out) + "\n"


def _write(text: str, out: str | None) -> None:
    """The markdown to ``out`` (atomically, as every pinadapt output), or to stdout."""
    if out:
        atomic_write_text(out, text)
    else:
        print(text)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--guards", action="store_true", help="the covariance-guard study only")
    p.add_argument("--all", action="store_true", help="the table and the guard study")
    p.add_argument("--out", default=None, help="write the markdown here (default: stdout)")
    p.add_argument("--replicas", type=int, default=REPLICAS, help="replicas per row of the guard study (default 3)")
    a = p.parse_args(argv)
    if a.replicas < 1:
        print(f"adaptive_table.py: --replicas must be >= 1, got {a.replicas}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    parts = [f"(default trace bound DEFAULT_TRACE_MAX = {DEFAULT_TRACE_MAX:g})\n"]
    if not a.guards or a.all:
        parts.append(table())
        parts.append(validity())
        parts.append(holds(replicas=a.replicas))
    if a.guards or a.all:
        parts.append(guard_study(a.replicas))
    parts.append(f"\n(generated by scripts/adaptive_table.py in {time.perf_counter() - t0:.0f} s)\n")
    _write("\n".join(parts), a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
