"""Which saturation handling ``adaptive-residual`` should default to: its variants on the 12 real-loop cases and on
cases of the PUMA campaign (the ones the published campaign names as missed or diverged, and a seeded random
subset), with PD as the baseline.

    PYTHONPATH=src python scripts/anti_windup_study.py [--subset 100] [--seed 0] [--workers 2] [--no-twelve]
    PYTHONPATH=src python scripts/anti_windup_study.py --mechanism 50

Prints two markdown tables: per variant on the 12 cases (both plants) the worst joint, the saturated steps against
PD's allowance (1.1 x PD's + 2) and divergences; on the campaign cases the count below PD / 5 on every joint, the
divergences and the median / 95th percentile / max of the worst-joint error.
"""

from __future__ import annotations

import argparse
import json
import math
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from pinadapt.campaign.cases import run_batch
from pinadapt.campaign.spec import draw_case, parse, read_toml, settings_for
from pinadapt.experiments import real_loop as rl

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "examples" / "campaign_puma.toml"
PUBLISHED = ROOT / "docs" / "campaign_puma" / "summary.json"

#: (label, options, options without a delay) of the variants compared (each also told the case's delay). The
#: previous default had no bounded residual and, without a delay, no rank guard (``rank_guard=0``); with a delay
#: its guard was on from the start, as now. With a delay every variant runs without the saturation preview (the
#: default there since, studied by ``scripts/preview_study.py``): this study is the anti-windup's alone.
VARIANTS = (
    ("default", {"preview": False}, {}),
    ("no anti-windup", {"anti_windup": False, "preview": False}, {"anti_windup": False}),
    ("previous default", {"bounded_residual": False, "preview": False}, {"bounded_residual": False, "rank_guard": 0.0}),
    (
        "previous, no anti-windup",
        {"anti_windup": False, "bounded_residual": False, "preview": False},
        {"anti_windup": False, "bounded_residual": False, "rank_guard": 0.0},
    ),
)


def options_for(variant, delay: int) -> dict:
    return dict(variant[2] if delay == 0 else variant[1])


def published_cases() -> list[int]:
    """The cases the published campaign names for either form of ``adaptive-residual`` (missed or diverged)."""
    s = json.loads(PUBLISHED.read_text())
    out: set[int] = set()
    for c in s["controllers"]:
        if c["name"] == "adaptive-residual":
            out.update(m["case"] for m in c.get("misses", []))
    return sorted(out)


def campaign_raw(variants) -> dict:
    """The campaign's spec with PD and each variant in both forms (with and without a delay; the table reads the
    form of the case's delay)."""
    raw = read_toml(SPEC)
    ctrls = [{"name": "pd"}]
    for label, with_delay, without in variants:
        for form, opts in (("@d", with_delay), ("@0", without)):
            ctrls.append({"name": "adaptive-residual", "label": label + form, "options": {"delay": "$delay", **opts}})
    return {**raw, "controllers": ctrls, "baseline": "pd"}


def run_cases(raw: dict, cases: list[int], workers: int) -> list[dict]:
    spec = parse(raw)
    labels = [c.label for c in spec.controllers]
    batches = []
    for i in cases:  # PD and each variant's form for the case's delay
        form = "@0" if draw_case(spec, i)["delay"] == 0 else "@d"
        batches.append([(i, [lab for lab in labels if lab == "pd" or lab.endswith(form)])])
    rows: list[dict] = []
    if workers <= 1:
        for b in batches:
            rows += [r for r, _ in run_batch(raw, b)]
        return rows
    with ProcessPoolExecutor(workers) as pool:
        for out in pool.map(run_batch, [raw] * len(batches), batches):
            rows += [r for r, _ in out]
    return rows


def campaign_table(rows: list[dict], variants, title: str) -> str:
    by = {(r["case"], r["controller"]): r for r in rows}
    cases = sorted({r["case"] for r in rows})
    lines = [
        f"{title} ({len(cases)} cases):",
        "",
        "| variant | below PD / 5 | diverged | median [deg] | p95 [deg] | max [deg] | saturated steps (median) |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, *_ in variants:
        below = div = 0
        worst, sat = [], []
        for i in cases:
            b = by[(i, "pd")]
            r = by[(i, label + ("@0" if b["params"]["delay"] == 0 else "@d"))]
            if r["diverged"] or r["error"]:
                div += 1
                continue
            worst.append(r["worst_error_deg"])
            sat.append(r["saturated_steps"])
            below += all(e < p / 5 for e, p in zip(r["max_error_deg"], b["max_error_deg"], strict=True))
        w = np.array(worst) if worst else np.array([math.nan])
        lines.append(
            f"| {label} | {below} | {div} | {np.median(w):.3g} | {np.percentile(w, 95):.3g} | {w.max():.3g} "
            f"| {np.median(sat) if sat else math.nan:g} |"
        )
    return "\n".join(lines)


def twelve_table(variants) -> str:
    cases = rl.study_cases(plants=rl.PLANTS)
    lines = [
        "The 12 cases on both plants (worst joint [deg]; saturated steps (PD's allowance); a case over it marked):",
        "",
        "| case | PD / 5 worst | " + " | ".join(v[0] for v in variants) + " |",
        "|---|---|" + "---|" * len(variants),
    ]
    for c in cases:
        pd = rl.run_case(c, "pd")
        allow = 1.1 * pd.saturated_steps + 2
        cells = []
        for v in variants:
            o = rl.run_case(c, "adaptive-residual", options_for(v, c.delay))
            over = " **over**" if o.saturated_steps > allow else ""
            w = "diverged" if o.diverged else f"{o.worst_deg:.3g}"
            cells.append(f"{w}; {o.saturated_steps} ({allow:.0f}){over}")
        lines.append(f"| {c.label} | {max(pd.max_error_deg) / 5:.3g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def mechanism(case: int = 50) -> str:
    """The peak cancelling torque |du_c| of campaign case ``case`` per variant: what the unbounded residual and the
    missing guard do in an infeasible window."""
    from pinadapt import build, run_setup
    from pinadapt.metrics import compute_metrics

    raw = campaign_raw(VARIANTS)
    spec = parse(raw)
    params = draw_case(spec, case)
    form = "@0" if params["delay"] == 0 else "@d"
    lines = [f"Campaign case {case}: the peak cancelling torque |du_c| [N m] per joint, and the outcome:", ""]
    for entry in spec.controllers:
        if not entry.label.endswith(form):
            continue
        res = run_setup(build(settings_for(spec, case, entry, params)), compare=False)
        m = compute_metrics(res)
        peak = np.nanmax(np.abs(res.diagnostics["tau_comp"]), axis=0)
        end = m.reason if m.diverged else " ".join(f"{e:.3g}" for e in m.max_error_deg) + " deg"
        lines.append(f"- {entry.label[:-2]}: {' '.join(f'{p:.3g}' for p in peak)}; {end}")
    # the nominal model's torque along the reference, against the limits: the window is not in it
    from pinadapt.runs import SimulationSettings

    setup = build(SimulationSettings(controller="adaptive-residual", payload=2.3, period=1e-3, effects="puma560"))
    setup.controller.reset(setup.reference)
    peak_un = np.abs(setup.controller.u_n).max(axis=0)
    un = " ".join(f"{x:.1f}" for x in peak_un)
    lim = " ".join(f"{x:.1f}" for x in setup.nominal.effort_limit)
    lines += ["", f"The 12 cases' reference (1 ms): peak |u_n| of the nominal model {un} N m, limits {lim} N m"]
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subset", type=int, default=100, help="random cases of the campaign (default 100)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random subset (default 0)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-twelve", action="store_true", help="skip the 12 real-loop cases")
    ap.add_argument("--variants", type=int, default=len(VARIANTS), help="the first N variants only")
    ap.add_argument("--mechanism", type=int, default=None, metavar="CASE", help="only the peak |du_c| of one case")
    a = ap.parse_args(argv)
    if a.mechanism is not None:
        print(mechanism(a.mechanism))
        return
    variants = VARIANTS[: a.variants]
    if not a.no_twelve:
        print(twelve_table(variants), "\n", flush=True)
    raw = campaign_raw(variants)
    named = published_cases()
    print(campaign_table(run_cases(raw, named, a.workers), variants, "Campaign cases the published run names"))
    print(flush=True)
    n = read_toml(SPEC)["cases"]
    subset = sorted(np.random.default_rng(a.seed).choice(n, size=a.subset, replace=False).tolist())
    print(campaign_table(run_cases(raw, subset, a.workers), variants, f"A random subset (seed {a.seed})"))


if __name__ == "__main__":
    main()
