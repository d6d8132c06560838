"""Sensitivity of the results to what the paper leaves open and to the paper's own tuning (Section 3).

Four sweeps, each a set of :class:`~pinadapt.experiments.runner.Case`:

``period_sign``
    T in {1, 2, 5, 10} ms x all 8 sign patterns of the +-10% inertia error, at the maximum load, for the PD and
    the adaptive variants (the paper gives neither T nor the pattern).
``payload_place``
    where the 2.3 kg point mass sits: at the tool (0.5 m along link 3, our default), half-way along link 3, at
    the elbow (the origin of DH frame 3); the paper does not say.
``pd_sign_noload``
    the PD without load for the 8 sign patterns: the paper's no-load PD row depends only on the inertia error.
``tuning``
    for the paper's controller (both unit readings), Q, R and P(0) one at a time by decades around the paper's
    values (Q 0.1 I, R 1e-6 I, P(0) 1500 I), and Q and R scaled together by 10.

``roundoff``
    the paper's controller at each load, with P(0) = 1500 I moved by k = 0, +1, -1, +2, -2 units in the last place
    (:mod:`pinadapt.experiments.replicas`): a change far below any physical meaning, of the size by which another
    machine's BLAS rounds, which shows how much of a result is the closed loop amplifying round-off.

The ``QR_x10`` check holds exactly for any A, B: Eq. (23) K = (R + B'QB)^-1 B'QA is unchanged when Q and R are scaled by
the same factor, and Eqs. (14)-(15) do not involve Q or R, so only the ratio R/Q matters for scalar weights.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np

from ..tables import csv_text as csv_text_of
from ..tables import markdown_table, num, nums
from . import paper_values as pv
from .replicas import nudge_ulp, ulp_offsets
from .runner import Case, CaseResult, ControllerSpec

PERIODS_S: tuple[float, ...] = (1e-3, 2e-3, 5e-3, 10e-3)
QUICK_PERIODS_S: tuple[float, ...] = (1e-3, 10e-3)

#: The 8 sign patterns of the +-10% inertia error (link 1, link 2, link 3); ours by default is (+, -, +).
SIGN_PATTERNS: tuple[tuple[float, float, float], ...] = tuple(
    (1.0 + 0.1 * a, 1.0 + 0.1 * b, 1.0 + 0.1 * c) for a, b, c in itertools.product((1, -1), repeat=3)
)
QUICK_SIGN_PATTERNS = ((1.1, 0.9, 1.1),)

#: Decade sweeps around the paper's values (the paper's value is in each).
Q_VALUES: tuple[float, ...] = (0.001, 0.01, 0.1, 1.0, 10.0)
R_VALUES: tuple[float, ...] = (1e-8, 1e-7, 1e-6, 1e-5, 1e-4)
P0_VALUES: tuple[float, ...] = (15.0, 150.0, 1500.0, 15000.0, 150000.0)
QUICK_Q, QUICK_R, QUICK_P0 = (0.1, 1.0), (1e-6,), (1500.0, 15000.0)

#: Where the payload sits: (name, frame, offset in that frame [m]); frame None is the robot's tool frame.
PAYLOAD_PLACES: tuple[tuple[str, str | None, tuple[float, float, float]], ...] = (
    ("tool (0.5 m along link 3)", None, (0.0, 0.0, 0.0)),
    ("mid link 3 (0.25 m)", "dh3", (0.0, 0.0, 0.25)),
    ("elbow (DH frame 3 origin)", "dh3", (0.0, 0.0, 0.0)),
)

#: Ratio max/min of the worst-case error over a decade sweep from which the controller is called sensitive (and
#: at least the spread the round-off replicas show by themselves).
SENSITIVE_RATIO = 2.0

#: Round-off replicas: P(0) moved by the first ROUNDOFF_REPLICAS of 0, +1, -1, +2, -2 ulp (0: the run itself).
ROUNDOFF_REPLICAS = 5
QUICK_ROUNDOFF_REPLICAS = 2


def sign_label(scale: Sequence[float]) -> str:
    return "".join("+" if s > 1 else "-" for s in scale)


def cases(
    pd_and_adaptive: Sequence[ControllerSpec], paper_specs: Sequence[ControllerSpec], *, quick: bool = False
) -> list[Case]:
    """Every case of the four sweeps (metrics only; no whole results kept)."""
    periods = QUICK_PERIODS_S if quick else PERIODS_S
    patterns = QUICK_SIGN_PATTERNS if quick else SIGN_PATTERNS
    out: list[Case] = []
    load = pv.PAYLOADS[-1]
    for s in pd_and_adaptive:
        for T in periods:
            for sc in patterns:
                out.append(Case(s, load, T, tuple(sc), experiment="period_sign", tag=sign_label(sc)))
    for s in pd_and_adaptive:
        for name, frame, off in PAYLOAD_PLACES[: 2 if quick else None]:
            out.append(Case(s, load, payload_frame=frame, payload_offset=off, experiment="payload_place", tag=name))
    pd = [s for s in pd_and_adaptive if s.controller == "pd"]
    for s in pd:
        for sc in patterns:
            out.append(Case(s, 0.0, 1e-3, tuple(sc), experiment="pd_sign_noload", tag=sign_label(sc)))
    for s in paper_specs:
        for p in pv.PAYLOADS[-1:] if quick else pv.PAYLOADS:
            for k in ulp_offsets(QUICK_ROUNDOFF_REPLICAS if quick else ROUNDOFF_REPLICAS):
                p0 = float(nudge_ulp(pv.P0_DIAG, k))
                out.append(Case(s, p, extra=(("P0", p0),), experiment="roundoff", tag=f"P0 {k:+d} ulp"))
    Qs, Rs, P0s = (QUICK_Q, QUICK_R, QUICK_P0) if quick else (Q_VALUES, R_VALUES, P0_VALUES)
    for s in paper_specs:
        seen = set()
        grid = [("Q", q, pv.R_DIAG, pv.P0_DIAG) for q in Qs]
        grid += [("R", pv.Q_DIAG, r, pv.P0_DIAG) for r in Rs]
        grid += [("P0", pv.Q_DIAG, pv.R_DIAG, p) for p in P0s]
        grid += [("QR_x10", 10 * pv.Q_DIAG, 10 * pv.R_DIAG, pv.P0_DIAG)]
        for param, q, r, p in grid:
            key = (param if param == "QR_x10" else "", q, r, p)
            if key in seen:
                continue
            seen.add(key)
            out.append(
                Case(
                    s, load, extra=(("Q", q), ("R", r), ("P0", p)), experiment="tuning",
                    tag=f"{param}: Q={q:g} R={r:g} P0={p:g}",
                )
            )  # fmt: skip
    return out


def rows(results: Sequence[CaseResult]) -> list[dict]:
    """One row per case: the experiment, what varied, and the measures."""
    out = []
    for cr in results:
        c, m = cr.case, cr.metrics
        ex = dict(c.extra)
        sc = cr.settings.get("inertia_scale")
        out.append(
            {
                "experiment": c.experiment,
                "variant": c.spec.key,
                "controller": c.spec.controller,
                "units": c.spec.units,
                "payload_kg": c.payload,
                "period_s": c.period,
                "inertia_scale": sc,
                "sign_pattern": sign_label(sc) if sc is not None else None,
                "payload_place": c.tag if c.experiment == "payload_place" else "tool (0.5 m along link 3)",
                "Q": ex.get("Q"),
                "R": ex.get("R"),
                "P0": ex.get("P0"),
                "tag": c.tag,
                "max_error_deg": m["max_error_deg"],
                "max_error_mm": m["max_error_mm"],
                "max_velocity_error_deg_s": m["max_velocity_error_deg_s"],
                "worst_case_mm": m["worst_case_mm"],
                "final_error_mm": m["final_error_mm"],
                "peak_torque_nm": m["peak_torque_nm"],
                "saturated_steps": m["saturated_steps"],
                "diverged": m["diverged"],
                "reason": m["reason"],
            }
        )
    return out


def _score(r: dict) -> float:
    """The worst-case error [mm] of a row; a diverged run counts as infinitely bad."""
    return math.inf if r["diverged"] else float(r["worst_case_mm"])


def roundoff_summary(table: Sequence[dict]) -> list[dict]:
    """Per paper variant and load: the spread of the round-off replicas (worst case min, max, ratio; the largest
    per-joint max error; the saturated steps)."""
    out = []
    sel = [r for r in table if r["experiment"] == "roundoff"]
    for variant in dict.fromkeys(r["variant"] for r in sel):
        for p in sorted({r["payload_kg"] for r in sel if r["variant"] == variant}):
            rr = [r for r in sel if r["variant"] == variant and r["payload_kg"] == p]
            sc = [_score(r) for r in rr]
            lo, hi = min(sc), max(sc)
            out.append(
                {
                    "variant": variant,
                    "payload_kg": p,
                    "replicas": len(rr),
                    "worst_case_mm": sc,
                    "worst_case_mm_min": lo,
                    "worst_case_mm_max": hi,
                    "ratio_max_min": hi / lo if lo > 0 and math.isfinite(lo) else math.inf,
                    "max_error_deg_max": np.max([r["max_error_deg"] for r in rr], axis=0).tolist(),
                    "saturated_steps": [r["saturated_steps"] for r in rr],
                    "diverged": sum(r["diverged"] for r in rr),
                }
            )
    return out


def tuning_summary(table: Sequence[dict]) -> list[dict]:
    """Per paper variant and parameter (Q, R, P0): the worst-case error over the sweep and max/min ratio.

    A parameter is ``sensitive`` when the ratio is at least :data:`SENSITIVE_RATIO` and at least the ratio the
    round-off replicas of the same variant show at the same load (``noise_ratio``). Also, per variant, the
    largest relative difference between the paper's (Q, R) and (10 Q, 10 R).
    """
    out = []
    noise = {
        (s["variant"], s["payload_kg"]): s["ratio_max_min"] for s in roundoff_summary(table)
    }  # fmt: skip
    tune = [r for r in table if r["experiment"] == "tuning"]
    for variant in dict.fromkeys(r["variant"] for r in tune):
        rv = [r for r in tune if r["variant"] == variant]
        base = [r for r in rv if r["Q"] == pv.Q_DIAG and r["R"] == pv.R_DIAG and r["P0"] == pv.P0_DIAG]
        for param, others in (("Q", ("R", "P0")), ("R", ("Q", "P0")), ("P0", ("Q", "R"))):
            paper = {"Q": pv.Q_DIAG, "R": pv.R_DIAG, "P0": pv.P0_DIAG}
            sweep = [r for r in rv if all(r[o] == paper[o] for o in others) and not r["tag"].startswith("QR_x10")]
            sweep = sorted({r[param]: r for r in sweep}.values(), key=lambda r: r[param])
            scores = [_score(r) for r in sweep]
            finite = [s for s in scores if math.isfinite(s)]
            lo = min(finite) if finite else math.nan
            hi = max(scores) if scores else math.nan
            ratio = hi / lo if finite and lo > 0 else math.inf
            nr = noise.get((variant, sweep[0]["payload_kg"]), 1.0) if sweep else 1.0
            out.append(
                {
                    "variant": variant,
                    "parameter": param,
                    "values": [r[param] for r in sweep],
                    "worst_case_mm": scores,
                    "diverged": [r["diverged"] for r in sweep],
                    "ratio_max_min": ratio,
                    "noise_ratio": nr,
                    "sensitive": bool(ratio >= max(SENSITIVE_RATIO, nr)),
                }
            )
        scaled = [r for r in rv if r["tag"].startswith("QR_x10")]
        if base and scaled:
            a = np.asarray(base[0]["max_error_deg"], float)
            b = np.asarray(scaled[0]["max_error_deg"], float)
            rel = float(np.max(np.abs(a - b) / np.maximum(np.abs(a), 1e-300)))
            out.append(
                {
                    "variant": variant,
                    "parameter": "QR_x10",
                    "relative_difference": rel,
                    "noise_ratio": noise.get((variant, base[0]["payload_kg"]), 1.0),
                }
            )
    return out


def spread_summary(table: Sequence[dict], experiment: str) -> list[dict]:
    """Per variant (and period), the min/max of the worst-case error over the other swept dimension."""
    out = []
    sel = [r for r in table if r["experiment"] == experiment]
    for variant in dict.fromkeys(r["variant"] for r in sel):
        rv = [r for r in sel if r["variant"] == variant]
        for T in sorted({r["period_s"] for r in rv}):
            rt = [r for r in rv if r["period_s"] == T]
            sc = [_score(r) for r in rt]
            out.append(
                {
                    "variant": variant,
                    "period_s": T,
                    "cases": len(rt),
                    "worst_case_mm_min": min(sc),
                    "worst_case_mm_max": max(sc),
                    "diverged": sum(r["diverged"] for r in rt),
                    "max_error_deg_max": np.nanmax([r["max_error_deg"] for r in rt], axis=0).tolist(),
                }
            )
    return out


def _f(x, digits=3) -> str:
    return num(x, f".{digits}g", inf="inf", plain_ints=True)


def _fs(xs) -> str:
    return nums(xs, ".3g", sep=", ", inf="inf", plain_ints=True)


def markdown(sens: dict) -> str:
    """The sensitivity tables in Markdown."""
    table = sens["rows"]
    out = ["## Period T x sign pattern of the +-10% inertia error (maximum load)\n"]
    out.append("Worst-case error sqrt(e1^2 + (e2 + e3)^2) [mm], one column per sign pattern (link 1, 2, 3).\n")
    ps = [r for r in table if r["experiment"] == "period_sign"]
    pats = list(dict.fromkeys(r["sign_pattern"] for r in ps))
    lines = []
    for variant in dict.fromkeys(r["variant"] for r in ps):
        for T in sorted({r["period_s"] for r in ps if r["variant"] == variant}):
            cells = [variant, f"{T * 1e3:g}"]
            for p in pats:
                rr = [r for r in ps if r["variant"] == variant and r["period_s"] == T and r["sign_pattern"] == p]
                cells.append("diverged" if rr and rr[0]["diverged"] else (_f(rr[0]["worst_case_mm"]) if rr else ""))
            lines.append(cells)
    out.append(markdown_table(["controller", "T ms", *pats], lines, ["l"] + ["r"] * (len(pats) + 1)))
    for title, exp, key in (
        ("Where the payload sits (maximum load, T = 1 ms)", "payload_place", "payload_place"),
        ("PD without load, per sign pattern (T = 1 ms)", "pd_sign_noload", "sign_pattern"),
    ):
        rows_ = [r for r in table if r["experiment"] == exp]
        if not rows_:
            continue
        out.append(f"\n## {title}\n")
        head = ["controller", "case", "max error deg (1, 2, 3)", "worst case mm", "peak torque N m", "saturated"]
        lines = [
            [r["variant"], r[key], _fs(r["max_error_deg"]), _f(r["worst_case_mm"]), _fs(r["peak_torque_nm"])]
            + [r["saturated_steps"], "yes" if r["diverged"] else "no"]
            for r in rows_
        ]
        out.append(markdown_table([*head, "diverged"], lines, "l l l r l r l"))
    out.append("\n## The paper's controller: Q, R and P(0) by decades (maximum load, T = 1 ms)\n")
    out.append(
        "One parameter at a time, the others at the paper's values (Q 0.1 I, R 1e-6 I, P(0) 1500 I). Worst-case "
        "error [mm] per value; ratio = largest / smallest over the sweep (a diverged run counts as infinite).\n"
    )
    lines = []
    for s in sens["tuning_summary"]:
        if s["parameter"] == "QR_x10":
            continue
        errs = ", ".join("div." if d else _f(e) for e, d in zip(s["worst_case_mm"], s["diverged"], strict=True))
        lines.append(
            [s["variant"], s["parameter"], _fs(s["values"]), errs, _f(s["ratio_max_min"]), _f(s["noise_ratio"])]
            + ["yes" if s["sensitive"] else "no"]
        )
    head = ["variant", "parameter", "values", "worst case mm", "ratio max/min", "round-off ratio", "sensitive"]
    out.append(markdown_table(head, lines, "l l l l r r l"))
    qr = [s for s in sens["tuning_summary"] if s["parameter"] == "QR_x10"]
    if qr:
        out.append("")
        for s in qr:
            out.append(f"- {s['variant']}: {qr_sentence(s)}")
    ro = sens.get("roundoff_summary") or []
    if ro:
        out.append("\n## Round-off: the paper's controller with P(0) moved by 0, +1, -1, +2, -2 ulp (0, +1 quick)\n")
        out.append(
            "A change of P(0) by one unit in the last place (1500 -> 1500 + 2.3e-13) means nothing physically and is "
            "the size by which another machine's BLAS rounds; the spread it causes is how much the closed loop "
            "amplifies round-off, i.e. how many digits of a single run mean anything.\n"
        )
        head = ["variant", "load kg", "worst case mm per replica", "max/min", "max error deg (worst replica)"]
        lines = [
            [s["variant"], f"{s['payload_kg']:g}", _fs(s["worst_case_mm"]), _f(s["ratio_max_min"])]
            + [_fs(s["max_error_deg_max"]), ", ".join(str(x) for x in s["saturated_steps"])]
            for s in ro
        ]
        out.append(markdown_table([*head, "saturated steps"], lines, "l r l r l l"))
    return "\n".join(out) + "\n"


#: Relative difference below which two runs count as identical (far above round-off of one run).
IDENTICAL = 1e-9


def qr_sentence(s: dict) -> str:
    """What the (10 Q, 10 R) check shows: identical runs, or a difference no larger than round-off's."""
    rel = s["relative_difference"]
    if rel < IDENTICAL:
        return f"Q and R both x10 give the same run (max errors differ by {rel:.1e}): only R/Q matters (Eq. 23)."
    return (
        f"Q and R both x10 change the max errors by {rel:.1e} (relative), although Eq. (23) and Eqs. (14)-(15) "
        "depend only on R/Q: round-off of the scaled solve, amplified by the closed loop (the round-off replicas "
        f"alone spread the worst case by a factor {_f(s['noise_ratio'])})."
    )


CSV_COLUMNS = (
    "experiment", "variant", "controller", "units", "payload_kg", "period_s", "sign_pattern", "payload_place", "Q",
    "R", "P0", "max_error_deg_1", "max_error_deg_2", "max_error_deg_3", "worst_case_mm", "final_error_mm_1",
    "final_error_mm_2", "final_error_mm_3", "saturated_steps", "diverged",
)  # fmt: skip


def csv_text(sens: dict) -> str:
    lines = []
    for r in sens["rows"]:
        lines.append(
            [
                r["experiment"], r["variant"], r["controller"], r["units"] or "", r["payload_kg"], r["period_s"],
                r["sign_pattern"], r["payload_place"], _blank(r["Q"]), _blank(r["R"]), _blank(r["P0"]),
                *(f"{x:.6g}" for x in r["max_error_deg"]), f"{r['worst_case_mm']:.6g}",
                *(f"{x:.6g}" for x in r["final_error_mm"]), r["saturated_steps"], r["diverged"],
            ]
        )  # fmt: skip
    return csv_text_of(CSV_COLUMNS, lines)


def _blank(x) -> str:
    return "" if x is None else f"{x:g}"


def sensitivity_json(results: Sequence[CaseResult], settings: dict) -> dict:
    table = rows(results)
    return {
        "rows": table,
        "period_sign_summary": spread_summary(table, "period_sign"),
        "tuning_summary": tuning_summary(table),
        "roundoff_summary": roundoff_summary(table),
        "settings": settings,
    }
