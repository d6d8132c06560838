"""Measure ``adaptive-residual`` against the targets of issue 5 and print (or write) markdown tables.

Usage::

    python scripts/residual_targets.py                          # T = 1, 5, 10 ms; sign patterns at 5 and 10 ms
    python scripts/residual_targets.py --explore                # + the T = 10 ms variants and the oracle floor
    python scripts/residual_targets.py --periods --sign-periods --no-ablation --noise   # only the noise table
    python scripts/residual_targets.py --periods 0.005 --no-ablation --out /tmp/residual_targets.md

Every run is the package's default set-up: the PUMA, the paper's 1 s motion (0,45,45) -> (90,-45,135) deg,
nominal inertia scales (1.1, 0.9, 1.1), a point-mass payload at the 'tool' frame, torques saturated at the rated
limits (97.6, 186.4, 89.4) N m; only the period, the payload and (table 2) the inertia scales change.

The yardstick (issue 5), per joint: ``bound = min(PD's max error / 5, the paper's adaptive column)``; the paper has
an adaptive column only at half (1.15 kg) and full (2.3 kg) load, so at no load the bound is PD's / 5. PD is run on
the same settings. ``ratio`` is max_j(error_j / bound_j): <= 1 meets the target. The controller's settings are its
defaults (docs/residual.md); nothing here is tuned to the bound.

Ablations (same plant, same reference): ``bias only`` (``correction="none"``), ``no cancel`` (the same TV-LQ and
identification, cancellation off: what the stiff LQ does alone) and ``tvlqr`` (``tvlqr-analytic`` at its defaults).
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time

import numpy as np

from pinadapt.io import atomic_write_text
from pinadapt.metrics import compute_metrics
from pinadapt.runs import run

PAYLOADS = (0.0, 1.15, 2.3)

try:  # the project's transcription of Table 1, when present
    from pinadapt.experiments.paper_values import TABLE1 as _T1

    PAPER_ADAPTIVE = {m: np.array(_T1[("adaptive", m)]["max_error_deg"]) for m in (1.15, 2.3)}
except (ImportError, KeyError, TypeError):  # Lee & Chung (1982), Table 1, adaptive controller, max error [deg]
    PAPER_ADAPTIVE = {1.15: np.array([0.0460, 0.2818, 0.1076]), 2.3: np.array([0.0771, 0.3988, 0.0663])}

ABLATIONS = (
    ("bias only", "adaptive-residual", {"correction": "none"}),
    ("no cancel", "adaptive-residual", {"cancel": False}),
    ("tvlqr", "tvlqr-analytic", {}),
)


def _err(res) -> np.ndarray:
    return np.array(compute_metrics(res).max_error_deg)


def bound(pd_err: np.ndarray, payload: float) -> np.ndarray:
    """Per-joint target [deg]: PD's / 5, and below the paper's adaptive column where it has one."""
    b = pd_err / 5.0
    if payload in PAPER_ADAPTIVE:
        b = np.minimum(b, PAPER_ADAPTIVE[payload])
    return b


def _fmt(a, d=4) -> str:
    return " / ".join(f"{x:.{d}f}" for x in a)


def measure(period: float, payload: float, scale=None, ablation: bool = True, options: dict | None = None) -> dict:
    kw = {"payload": payload, "period": period}
    if scale is not None:
        kw["inertia_scale"] = tuple(scale)
    pd = _err(run(controller="pd", **kw))
    b = bound(pd, payload)
    res = run(controller="adaptive-residual", options=dict(options or {}), **kw)
    m = compute_metrics(res)
    e = np.array(m.max_error_deg)
    row = {
        "period_ms": period * 1e3,
        "payload": payload,
        "scale": scale,
        "pd": pd,
        "bound": b,
        "err": e,
        "ratio": float(np.max(e / b)),
        "worst_joint": int(np.argmax(e / b)) + 1,
        "peak": np.array(m.peak_torque_nm),
        "sat": m.saturated_steps,
        "diverged": res.diverged,
        "step_us": float(np.nanmedian(res.step_time_s) * 1e6),
        "ablation": {},
    }
    if ablation:
        for label, ctrl, opts in ABLATIONS:
            ea = _err(run(controller=ctrl, options=opts, **kw))
            row["ablation"][label] = float(np.max(ea / b))
    return row


#: Variants tried at T = 10 ms (the open case), (label, options).
VARIANTS_10MS = (
    ("default", {}),
    ("Q position 1e5", {"Q": [1e5] * 3 + [0.1] * 3}),
    ("Q velocity 0.01", {"Q": [1e4] * 3 + [0.01] * 3}),
    ("forgetting 0.95", {"forgetting": 0.95}),
    ("forgetting 0.999", {"forgetting": 0.999}),
    ("P0 (1e3, 1e3)", {"P0": (1e3, 1e3)}),
    ("P0 (1e-2, 1e3)", {"P0": (1e-2, 1e3)}),
    ("tau_scale = effort limits", {"tau_scale": (97.6, 186.4, 89.4)}),
    ("bias only", {"correction": "none"}),
)


def oracle_error(period: float, payload: float, scale) -> np.ndarray:
    """Max error [deg] of the same TV-LQ built on the *true* model, blind only in the first sample.

    At k = 0 it applies the nominal model's u_n(0) (as every controller here must: nothing is measured yet); from
    k = 1 on it knows the plant exactly (u_n and A, B of the true robot with its payload). No identification can
    beat this; the gap to it is what the first samples of identification cost.
    """
    from pinadapt.closed_loop import simulate
    from pinadapt.controllers.residual import AdaptiveResidual
    from pinadapt.runs import SimulationSettings, build

    setup = build(SimulationSettings(payload=payload, period=period, inertia_scale=tuple(scale)))
    u0 = setup.nominal.rnea(setup.reference.q[0], setup.reference.v[0], setup.reference.a[0])

    class BlindFirstSample(AdaptiveResidual):
        def compute(self, k, q, v):
            ff, fb = super().compute(k, q, v)
            return (u0.copy(), np.zeros_like(fb)) if k == 0 else (ff, fb)

    res = simulate(BlindFirstSample(setup.true_robot, cancel=False), setup.plant, setup.reference)
    return _err(res)


def explore_10ms(period: float = 1e-2, payload: float = 2.3) -> str:
    scales = ((1.1, 0.9, 1.1), (1.1, 1.1, 0.9))
    bounds = {
        s: bound(_err(run(controller="pd", payload=payload, period=period, inertia_scale=s)), payload) for s in scales
    }
    out = [
        f"| variant (T = {period * 1e3:g} ms, {payload:g} kg) | "
        + " | ".join(f"error [deg], scale {s} | ratio" for s in scales)
        + " |",
        "|---|" + "---|---|" * len(scales),
    ]
    for label, opts in VARIANTS_10MS:
        cells = []
        for s in scales:
            e = _err(run(controller="adaptive-residual", payload=payload, period=period, inertia_scale=s, options=opts))
            cells += [_fmt(e), f"{np.max(e / bounds[s]):.2f}"]
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    cells = []
    for s in scales:
        e = oracle_error(period, payload, s)
        cells += [_fmt(e), f"{np.max(e / bounds[s]):.2f}"]
    out.append("| *oracle: true model from k = 1 (not a controller)* | " + " | ".join(cells) + " |")
    return "\n".join(out)


#: Measurement imperfections of the noise table (plant options).
NOISES = (
    ("noise (1e-5 rad, 1e-3 rad/s)", {"noise_std": (1e-5, 1e-3)}),
    ("quantization 1e-4 rad", {"quantization": 1e-4}),
    ("noise (1e-4 rad, 1e-2 rad/s)", {"noise_std": (1e-4, 1e-2)}),
)
NOISE_CONTROLLERS = (
    ("PD", "pd", {}),
    ("tvlqr-analytic", "tvlqr-analytic", {}),
    ("adaptive-residual", "adaptive-residual", {}),
    ("bias only", "adaptive-residual", {"correction": "none"}),
)


def table_noise(period: float = 5e-3, payload: float = 2.3) -> str:
    out = [
        f"| measurement (T = {period * 1e3:g} ms, {payload:g} kg) | "
        + " | ".join(f"{c[0]}: max error [deg]; peak torque [N m]" for c in NOISE_CONTROLLERS)
        + " |",
        "|---|" + "---|" * len(NOISE_CONTROLLERS),
    ]
    for label, kw in NOISES:
        cells = []
        for _, ctrl, opts in NOISE_CONTROLLERS:
            res = run(controller=ctrl, payload=payload, period=period, options=opts, **kw)
            m = compute_metrics(res)
            cells.append(
                f"{_fmt(m.max_error_deg, 3)}; {_fmt(m.peak_torque_nm, 0)}{' DIVERGED' if res.diverged else ''}"
            )
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def table_targets(rows: list[dict], ablation: bool) -> str:
    head = (
        "| T [ms] | payload [kg] | PD max error [deg] | bound [deg] | adaptive-residual [deg] | ratio (joint) | "
        "peak torque [N m] | sat. steps | step [us] |"
    )
    sep = "|---|---|---|---|---|---|---|---|---|"
    if ablation:
        head += " " + " | ".join(f"ratio {a[0]}" for a in ABLATIONS) + " |"
        sep += "---|" * len(ABLATIONS)
    out = [head, sep]
    for r in rows:
        line = (
            f"| {r['period_ms']:g} | {r['payload']:g} | {_fmt(r['pd'], 3)} | {_fmt(r['bound'])} | {_fmt(r['err'])} | "
            f"**{r['ratio']:.2f}** ({r['worst_joint']}){' DIVERGED' if r['diverged'] else ''} | "
            f"{_fmt(r['peak'], 1)} | {r['sat']} | {r['step_us']:.0f} |"
        )
        if ablation:
            line += " " + " | ".join(f"{r['ablation'][a[0]]:.2f}" for a in ABLATIONS) + " |"
        out.append(line)
    return "\n".join(out)


def table_signs(rows: list[dict]) -> str:
    out = [
        "| T [ms] | inertia scale | PD max error [deg] | bound [deg] | adaptive-residual [deg] | ratio (joint) | "
        "peak torque [N m] | sat. steps |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['period_ms']:g} | ({', '.join(f'{s:g}' for s in r['scale'])}) | {_fmt(r['pd'], 3)} | "
            f"{_fmt(r['bound'])} | {_fmt(r['err'])} | **{r['ratio']:.2f}** ({r['worst_joint']}) | "
            f"{_fmt(r['peak'], 1)} | {r['sat']} |"
        )
    return "\n".join(out)


def table_prior_caveats() -> str:
    """Where the payload-mass prior is off: the payload 0.1 m from the assumed place, and a mid-motion pick-up."""
    lines = [
        "| case | T [ms] | default: error [deg] | ratio | payload-mass prior: error [deg] | ratio |",
        "|---|---|---|---|---|---|",
    ]
    cases = (
        ("payload 0.1 m beyond the assumed place", 1e-2, {"payload_offset": (0.0, 0.0, 0.1)}),
        ("payload 0.1 m beyond the assumed place", 5e-3, {"payload_offset": (0.0, 0.0, 0.1)}),
        ("payload picked up at 0.4 s", 5e-3, {"payload_pickup_time": 0.4}),
    )
    for label, T, over in cases:
        kw = {"payload": 2.3, "period": T, **over}
        b = bound(_err(run(controller="pd", **kw)), 2.3)
        cells = []
        for opts in ({}, {"prior": "payload-mass"}):
            e = _err(run(controller="adaptive-residual", options=opts, **kw))
            cells += [_fmt(e), f"**{np.max(e / b):.2f}**"]
        lines.append(f"| {label} | {T * 1e3:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--periods", type=float, nargs="*", default=[1e-3, 5e-3, 1e-2], help="sampling periods [s]")
    p.add_argument("--sign-periods", type=float, nargs="*", default=[5e-3, 1e-2], help="periods of the 8 patterns")
    p.add_argument("--no-ablation", action="store_true", help="skip the bias-only / no-cancel / tvlqr columns")
    p.add_argument("--explore", action="store_true", help="also the T = 10 ms variants and the oracle floor")
    p.add_argument("--noise", action="store_true", help="also the measurement-noise table (T = 5 ms, 2.3 kg)")
    p.add_argument("--out", default=None, help="also write the markdown here")
    p.add_argument("--prior-caveats", action="store_true", help="also where the payload-mass prior is off")
    p.add_argument("--prior", default="none", help="the controller's prior: none (default) or payload-mass")
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    opts = {} if args.prior == "none" else {"prior": args.prior}
    rows = [measure(T, m, ablation=not args.no_ablation, options=opts) for T in args.periods for m in PAYLOADS]
    signs = [
        measure(T, 2.3, scale=s, ablation=False, options=opts)
        for T in args.sign_periods
        for s in itertools.product((1.1, 0.9), repeat=3)
    ]
    md = [
        "## adaptive-residual against the issue-5 targets",
        "",
        f"Generated by `python scripts/residual_targets.py{'' if args.prior == 'none' else ' --prior ' + args.prior}` "
        f"({time.perf_counter() - t0:.0f} s). bound = min(PD / 5, paper's adaptive column) per joint; "
        "ratio = max over joints of error / bound (<= 1 meets the target), worst joint in parentheses. "
        "Nominal inertia scales (1.1, 0.9, 1.1); torques saturated at the rated limits.",
        "",
        table_targets(rows, not args.no_ablation),
    ]
    if signs:
        md += [
            "",
            "### 2.3 kg, the 8 sign patterns of the +-10% inertia error",
            "",
            table_signs(signs),
        ]
    if args.prior_caveats:
        md += ["", "### Where the payload-mass prior is off (2.3 kg)", "", table_prior_caveats()]
    if args.explore:
        md += [
            "",
            "### T = 10 ms, 2.3 kg: variants tried, and the floor of a perfectly informed TV-LQ",
            "",
            explore_10ms(),
        ]
    if args.noise:
        md += ["", "### Measurement noise and quantization (not a target)", "", table_noise()]
    text = "\n".join(md) + "\n"
    sys.stdout.write(text)
    if args.out:
        atomic_write_text(args.out, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
