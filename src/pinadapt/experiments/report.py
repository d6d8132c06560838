"""``report.md``: the settings and every choice the paper leaves open, the tables, the figures, the claims with
their verdicts and evidence, and why our magnitudes differ from the printed ones.

Every number in the report comes from the run (:class:`pinadapt.experiments.reproduce.PaperRun`); the text
around the numbers is fixed, the verdicts are computed (:mod:`pinadapt.experiments.claims`).
"""

from __future__ import annotations

import math
import re

import numpy as np

from ..tables import markdown_table, num
from . import claims as claims_mod
from . import paper_values as pv
from . import sensitivity, table1


def _f(x, digits: int = 3) -> str:
    return num(x, f".{digits}g", inf="inf")


#: Median relative error of the identified B against the true arm's below which we call B identified.
IDENTIFIED_REL_ERR = 0.5


def _within(by: dict, variant: str) -> tuple[int, int]:
    """How many printed adaptive max errors [deg] ``variant`` matches within the claims' factor."""
    k = n = 0
    for p in pv.PAYLOADS:
        paper = pv.paper_value("adaptive", p, "max_error_deg")
        if paper is None or (variant, p) not in by:
            continue
        for o, q in zip(by[(variant, p)]["max_error_deg"], paper, strict=True):
            n += 1
            k += 1 / claims_mod.MAGNITUDE_FACTOR <= o / q <= claims_mod.MAGNITUDE_FACTOR
    return k, n


def _vec(xs, digits: int = 3) -> str:
    return "(" + ", ".join(_f(x, digits) for x in xs) + ")" if xs is not None else "-"


def open_choices(settings: dict) -> str:
    """The table of what the paper fixes, what it leaves open, and what we chose."""
    s = settings
    rows = [
        ("Sampling period T", "not given", f"{s['period_s'] * 1e3:g} ms", "T in {1, 2, 5, 10} ms"),
        (
            "Trajectory shape",
            "(0, 45, 45) -> (90, -45, 135) deg in 1 s, stretched at 0.5 s, 'accelerations sharply changed'",
            "constant acceleration switching sign at 0.5 s (velocity peaks at 0.5 s)",
            "-",
        ),
        (
            "Payload place",
            "not given ('link 2 and link 3 are each 0.5 meter long' for the mm)",
            f"point mass at '{s['payload_frame']}', 0.5 m along link 3 from the elbow",
            "tool, mid link 3, elbow",
        ),
        (
            "Inertia error",
            "'+-10% error about its measured inertial values'; masses and centres of mass exact",
            f"nominal rotational inertias x {tuple(s['inertia_scale'])} (signs + - +)",
            "all 8 sign patterns",
        ),
        ("State units of x = [dq; dv]", "not given", "both readings: SI (rad, rad/s; literal) and degrees", "both"),
        (
            "Torque saturation",
            "not mentioned",
            f"at {tuple(s['effort_limits_nm'])} N m (PUMA 560 rated torques), saturated steps counted",
            "-",
        ),
        ("Plant integration", "4th-order Runge-Kutta", s["plant"], "-"),
        ("Start state", "on the reference", "on the reference (x(0) = 0)", "-"),
        ("Final error", "'final position error'", "error at the last sample, t = 1 s (no hold)", "-"),
        ("mm of Table 1", "joint errors at 0.5 m links", f"error x radii {tuple(s['table_radii_m'])} m", "-"),
        (
            "Q, R, P(0), r, A(0), B(0)",
            "0.1 I, 1e-6 I, 1500 I, 0.95, 0.5 I, [0; I]",
            "the same",
            "Q, R, P(0) by decades",
        ),
        ("PD gains", "Kp = 100, Kv = 20", "the same (computed torque on the nominal model)", "-"),
        ("Divergence", "-", f"a run stops when an error exceeds {s['divergence_bound_deg']:g} deg", "-"),
    ]
    return markdown_table(["choice", "the paper", "ours", "swept"], rows)


def verdict_table(claims: list[dict]) -> str:
    rows = [[i, c["claim"], c["source"], f"**{c['verdict']}**"] for i, c in enumerate(claims, 1)]
    return markdown_table(["#", "claim", "source", "verdict"], rows, "r l l l")


def claim_details(claims: list[dict]) -> str:
    out = []
    for i, c in enumerate(claims, 1):
        out.append(f"### {i}. {c['claim']}\n")
        out.append(f"*Source:* {c['source']}. *Verdict:* **{c['verdict']}**.")
        if c.get("per_reading"):
            pr = c["per_reading"]
            if all(isinstance(v, str) for v in pr.values()):
                out.append(" *Per reading:* " + ", ".join(f"{k}: {v}" for k, v in pr.items()) + ".")
        out.append(f"\n\n*Rule:* {c['rule']}.\n")
        out.append("*Evidence:*\n")
        out += [f"- {e}" for e in c["evidence"]]
        out.append("")
    return "\n".join(out)


def explanation(pr) -> str:
    """Why our magnitudes differ from the printed ones: computed from the run."""
    t1 = pr.table1["rows"]
    by = {(r["variant"], r["payload_kg"]): r for r in t1}
    out = []
    ex = pr.explanation
    if ex:
        out.append(
            "**The PD.** With the computed torque on the nominal model the error obeys e'' + Kv e' + Kp e = "
            "D^(q_d)^-1 dtau, dtau = RNEA_true - RNEA_nominal along the reference (`experiments/explain.py`). "
            "Integrating this linear system predicts the PD's max errors from the models alone:\n"
        )
        head = ["load kg", "predicted deg", "closed loop deg", "paper deg", "peak dtau N m"]
        rows = [
            [f"{L['payload_kg']:g}", _vec(L["predicted_deg"]), _vec(L["measured_deg"]), _vec(L["paper_deg"])]
            + [_vec(L["peak_mismatch_nm"])]
            for L in ex["loads"]
        ]
        out.append(markdown_table(head, rows, "r l l l l"))
        pred = np.array([L["predicted_deg"] for L in ex["loads"]])
        meas = np.array([L["measured_deg"] for L in ex["loads"]])
        rel = float(np.max(np.abs(pred - meas) / np.maximum(meas, 1e-12)))
        if rel < 0.25:
            out.append(
                f"\nThe prediction is within {rel * 100:.0f}% of the closed loop at every load and joint: our PD "
                "errors are the model mismatch filtered by the PD's error dynamics (omega_n = 10 rad/s, zeta = 1)."
            )
        else:
            out.append(
                f"\nThe prediction differs from the closed loop by up to {rel * 100:.0f}%: beyond the linear error "
                "dynamics, saturation or the nonlinearity of large errors matter."
            )
        g = ex.get("growth")
        if g and "paper_deg" in g:
            out.append(
                f" From no load to {g['to_kg']:g} kg our PD error grows by {_vec(g['ours_deg'])} deg, the paper's by "
                f"{_vec(g['paper_deg'])} deg. Since the error is linear in the payload's torque, the paper's growth "
                f"is what a payload of {_vec(g['equivalent_payload_kg'])} kg (per joint) at our payload place would "
                "give"
                + (
                    ": the paper's payload loaded the arm far less than a 2.3 kg point mass 0.5 m beyond the elbow "
                    "(its place and inertia are not printed; the payload-place sweep moves it towards the elbow)."
                    if max(g["equivalent_payload_kg"]) < 0.5 * g["to_kg"]
                    else "."
                )
            )
        if (0.0 in [L["payload_kg"] for L in ex["loads"]]) and ex["loads"][0]["paper_deg"]:
            L0 = ex["loads"][0]
            ratio = np.asarray(L0["measured_deg"]) / np.asarray(L0["paper_deg"])
            out.append(
                f" Without load only the inertia error acts; ours/paper = {_vec(ratio)}; the sign pattern of the "
                "+-10% error, which the paper does not give, moves these (PD without load, per sign pattern, in the "
                "sensitivity tables)."
            )
        out.append("")
    variants = [v for v in ("adaptive-si", "adaptive-deg") if (v, pv.PAYLOADS[-1]) in by]
    if variants:
        out.append(
            "**The paper's adaptive controller.** The paper does not say in which units the perturbation state "
            "enters Eqs. (14)-(23). The units change the one-step gain: with x in degrees, B (and so B'QB against "
            "R) is 57.3 times larger, i.e. R/Q is effectively 3283 times smaller, a much stiffer loop. At 2.3 kg:"
        )
        for v in variants:
            r = by[(v, pv.PAYLOADS[-1])]
            idt = pr.identification.get(v, {})
            printed = _vec(pv.paper_value("adaptive", pv.PAYLOADS[-1], "max_error_deg"), 4)
            out.append(
                f"\n- {v}: max error {_vec(r['max_error_deg'], 4)} deg{table1.spread_text(r)} (paper {printed}),"
                f" peak torque {_vec(r['peak_torque_nm'])} N m, {r['saturated_steps']} saturated steps"
                + (
                    f"; identified B vs the true arm's: median relative error {_f(idt.get('B_rel_err_true'))} "
                    f"(the nominal model's own: {_f(idt.get('B_rel_err_nom_vs_true'))}); identified A, error "
                    f"relative to its dynamics part A - I: {_f(idt.get('A_dyn_rel_err_true'))}"
                    if idt
                    else ""
                )
            )
        ro = [x for x in pr.sensitivity.get("roundoff_summary", []) if x["variant"] in variants]
        if ro:
            out.append(
                "\nRound-off: with P(0) moved by a few ulp the worst case spreads over "
                + "; ".join(
                    f"{x['variant']} {x['payload_kg']:g} kg: {_f(x['worst_case_mm_min'])}..{_f(x['worst_case_mm_max'])}"
                    f" mm (x{_f(x['ratio_max_min'])})"
                    for x in ro
                )
                + ". A spread far above 1 means the closed loop amplifies round-off (chaotic or nearly so): only "
                "the order of magnitude of such a run means anything, and the claims above use the worst replica."
            )
        load = pv.PAYLOADS[-1]
        if ("onestep-analytic", load) in by and ("adaptive-si", load) in by:
            a, o = by[("adaptive-si", load)], by[("onestep-analytic", load)]
            ratio = a["worst_case_mm"] / o["worst_case_mm"] if o["worst_case_mm"] > 0 else math.inf
            out.append(
                f"\nThe same Eq. (23) with the same Q, R in SI units on the nominal model's exact A(k), B(k) (no "
                f"identification: `onestep-analytic`) gives a worst-case error of {_f(o['worst_case_mm'])} mm at "
                f"{load:g} kg against {_f(a['worst_case_mm'])} mm for adaptive-si (ratio {_f(ratio)}): "
                + (
                    "the literal reading's large errors come from the gain that the paper's Q and R give with the "
                    "state in rad and rad/s, not from the identification."
                    if 1 / 3 <= ratio <= 3
                    else "the identification changes the result as much as the gain does."
                )
            )
        gains = pr.explanation.get("one_step_gains") if pr.explanation else None
        if gains:
            out.append(
                "\nEq. (21) weighs x(k+1) only, and u(k) reaches q(k+1) only through ~T^2/2 D^-1, so the one-step "
                "gain is mostly velocity damping. On the exact A, B of the arm with 2.3 kg at the stretched pose "
                "(diagonals, in SI: du = -K dx):\n"
            )
            head = ["units", "position gain N m/rad", "velocity gain N m s/rad", "diag B'QB (vs R = 1e-6)"]
            rows = [[u, _vec(g["position_gain"]), _vec(g["velocity_gain"]), _vec(g["BQB"])] for u, g in gains.items()]
            out.append(markdown_table(head, rows))
            out.append("\nFor comparison the PD's gains are D^(q) Kp and D^(q) Kv, i.e. 100 and 20 times the inertia.")
        converged = {v: pr.identification.get(v, {}).get("B_rel_err_true", math.nan) < IDENTIFIED_REL_ERR
                     for v in variants}  # fmt: skip
        close = {v: _within(by, v) for v in variants}
        if not all(converged.values()):
            out.append(
                "\nThe RLS starts from A(0) = 0.5 I and B(0) = [0; I], neither near the true A ~ I + T A_c, "
                "B ~ T [0; D^-1], and is excited only by the small tracking errors. For "
                + ", ".join(v for v, c in converged.items() if not c)
                + f" the identified B stays more than {IDENTIFIED_REL_ERR:g} (relative) from the true arm's over most "
                "of the motion (figures `identified_*.png`): the gain of Eq. (23) comes from a poorly identified "
                "model, so the performance is set by Q, R, P(0) and the units more than by the arm."
            )
        out.append(
            "\nPrinted adaptive max errors (deg) matched within a factor "
            f"{claims_mod.MAGNITUDE_FACTOR:g}: " + ", ".join(f"{v} {k}/{n}" for v, (k, n) in close.items()) + "."
        )
    return "\n".join(out)


def render(pr) -> str:
    """The whole report."""
    s = pr.table1["settings"]
    claims = pr.claims
    counts = {v: sum(c["verdict"] == v for c in claims) for v in (*claims_mod.VERDICTS, claims_mod.NOT_EVALUATED)}
    md = [
        "# Lee & Chung (1982), Section 3, reproduced",
        "",
        f"Generated by `pinadapt paper --out {pr.out}{' --quick' if pr.quick else ''}` (pinadapt "
        f"{s['versions']['pinadapt']}, Pinocchio {s['versions']['pinocchio']}) in {pr.runtime_s:.1f} s "
        f"({len(pr.table1['rows'])} Table 1 runs, {len(pr.sensitivity['rows'])} sensitivity runs). Every number "
        "below is computed by that command; the verdicts are computed from the numbers by "
        "`pinadapt/experiments/claims.py`. Nothing was tuned to match the printed table.",
        "",
        f"Paper: {pv.CITATION}.",
        "",
    ]
    if pr.quick:
        md += ["**Quick run**: fewer sensitivity cases than the full command; use the full run for conclusions.", ""]
    if pr.missing:
        md += [f"Not run (controller not registered): {', '.join(pr.missing)}.", ""]
    md += [
        "## Verdicts",
        "",
        f"{counts['reproduced']} reproduced, {counts['partly']} partly, {counts['not reproduced']} not reproduced"
        + (
            f", {counts['not evaluated']} not evaluated (their controllers were not run)."
            if counts["not evaluated"]
            else "."
        ),
        "",
        verdict_table(claims),
        "",
        "Controllers: `pd` is the paper's baseline; `adaptive-si` is the paper's controller read literally (state in "
        "rad, rad/s); `adaptive-deg` the same with the state in degrees (a reading the paper does not exclude); "
        "`onestep-analytic`, `tvlqr-analytic` and `adaptive-residual` are **ours, not the paper's**: the one-step "
        "gain and a time-varying LQ on the nominal model's analytic A, B, and the project's own adaptive answer.",
        "",
        "## Settings and the choices the paper leaves open",
        "",
        open_choices(s),
        "",
        "## Table 1",
        "",
        table1.markdown(pr.table1),
        "",
        "## Why our magnitudes differ from the paper's",
        "",
        explanation(pr),
        "",
        "## Linearization validity (Figs. 3-5)",
        "",
    ]
    v = pr.validity
    if v:
        md += [
            "Along the reference, with 2.3 kg, every sample perturbed by 1 deg in position, 1 deg/s in velocity and "
            "1 N m in torque on every joint (the paper's torque perturbation is not printed): max over the motion of "
            "the first-order term A_c dx + B_c du and of the higher-order remainder, per joint [rad/s^2].",
            "",
        ]
        head = ["joint", "max first order", "max higher order", "ratio", "ratio, q alone", "v alone", "tau alone"]
        rows = [
            [j + 1, _f(v["max_first_order"][j]), _f(v["max_higher_order"][j]), _f(v["ratio"][j])]
            + [_f(v.get(key, [math.nan] * 3)[j]) for key in ("ratio_q", "ratio_v", "ratio_tau")]
            for j in range(len(v["ratio"]))
        ]
        md += [markdown_table(head, rows, "r"), ""]
    sens_md = re.sub(r"(?m)^## ", "### ", sensitivity.markdown(pr.sensitivity))  # nested under "Sensitivity"
    md += ["## Sensitivity", "", sens_md, "", "## Claims: rules and evidence", ""]
    md += [claim_details(claims), "## Figures", ""]
    for path, caption in pr.figures:
        md += [f"**{caption}**", "", f"![{caption}]({path})", ""]
    md += [
        "## Files",
        "",
        "`table1.md|csv|json` (ours and the printed values; JSON: `rows`, `paper`, `settings`), "
        "`sensitivity.md|csv|json`, `claims.json`, `figures/*.png`, this report.",
        "",
        "Time [s] (wall, from the start until each is done; the runs and the figures overlap in the worker "
        "processes; the sums and CPU times as named): "
        + ", ".join(f"{k} {t:.1f}" for k, t in pr.timings.items())
        + ".",
        "",
    ]
    return "\n".join(md)
