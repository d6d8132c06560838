"""The paper's Table 1: every controller x each payload (no load, half, maximum), 10% inertia error, default T.

Our rows stand beside the printed ones (:mod:`pinadapt.experiments.paper_values`). Each row has the columns of
the paper (max tracking error per joint in degrees and mm, final position error in mm) and ours (peak torque,
saturated steps, diverged, and the paper's worst case sqrt(e1^2 + (e2 + e3)^2) in mm).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..tables import csv_text as csv_text_of
from ..tables import markdown_table, num
from . import paper_values as pv
from .runner import Case, CaseResult, ControllerSpec

#: Keys of a row of ``table1.json`` (ours and the paper's), in order.
ROW_KEYS: tuple[str, ...] = (
    "controller",
    "units",
    "payload_kg",
    "period_s",
    "max_error_deg",
    "max_error_mm",
    "final_error_mm",
    "peak_torque_nm",
    "saturated_steps",
    "diverged",
)

#: Letters of the paper's load cases (a) no load, (b) half load, (c) maximum load.
CASE_LETTERS = {0.0: "a", 1.15: "b", 2.3: "c"}


def cases(specs: Sequence[ControllerSpec], payloads: Sequence[float] = pv.PAYLOADS, period: float = 1e-3) -> list[Case]:
    """Table 1's runs: each spec at each payload, with the default inertia error; whole results kept."""
    return [Case(s, payload=float(p), period=period, experiment="table1", keep=True) for s in specs for p in payloads]


def row(cr: CaseResult) -> dict:
    """A ``table1.json`` row from a case's metrics (plus ``variant``, ``label``, ``origin`` and extras)."""
    m, c = cr.metrics, cr.case
    r = {
        "controller": c.spec.controller,
        "units": c.spec.units,
        "payload_kg": c.payload,
        "period_s": c.period,
        "max_error_deg": m["max_error_deg"],
        "max_error_mm": m["max_error_mm"],
        "final_error_mm": m["final_error_mm"],
        "peak_torque_nm": m["peak_torque_nm"],
        "saturated_steps": m["saturated_steps"],
        "diverged": m["diverged"],
    }
    r.update(
        {
            "variant": c.spec.key,
            "label": c.spec.label,
            "origin": c.spec.origin,
            "worst_case_mm": m["worst_case_mm"],
            "rms_error_deg": m["rms_error_deg"],
            "max_velocity_error_deg_s": m["max_velocity_error_deg_s"],
            "reason": m["reason"],
        }
    )
    return r


def table1_json(results: Sequence[CaseResult], settings: dict) -> dict:
    """The object written to ``table1.json``: ``rows`` (ours), ``paper`` (printed), ``settings``."""
    return {
        "rows": [row(cr) for cr in results],
        "paper": pv.paper_rows(),
        "paper_source": {"citation": pv.CITATION, "notes": list(pv.NOTES)},
        "settings": settings,
    }


#: A row with round-off replicas is rounding-sensitive when one joint's max error over them spreads by more than this
#: fraction of its smallest value, or a replica diverges; it is then reported with its spread (PD, the analytic
#: controllers and ``adaptive-residual`` have no replicas: their runs do not amplify rounding).
SENSITIVE_SPREAD = 0.01


def add_replica_spreads(table: dict, replica_rows: Sequence[dict]) -> dict:
    """Attach ``replica_spread`` to each row of ``table`` that has round-off replicas (same variant, load, period).

    ``replica_rows``: the sensitivity sweep's ``roundoff`` rows (P(0) moved by a few ulp, the first unmoved: the
    row's own run). Adds ``count``, per-joint ``max_error_deg_min``/``_median``/``_max`` [deg], ``worst_case_mm_min``/
    ``_max``, ``diverged`` (how many) and ``sensitive`` (see :data:`SENSITIVE_SPREAD`). Returns ``table``.
    """
    for r in table["rows"]:
        reps = [
            x
            for x in replica_rows
            if x["variant"] == r["variant"] and x["payload_kg"] == r["payload_kg"] and x["period_s"] == r["period_s"]
        ]
        if not reps:
            continue
        e = np.array([x["max_error_deg"] for x in reps], dtype=float)  # (replicas, n)
        lo, hi = np.nanmin(e, axis=0), np.nanmax(e, axis=0)
        diverged = sum(bool(x["diverged"]) for x in reps)
        wc = [float(x["worst_case_mm"]) for x in reps]
        sp = {"count": len(reps), "max_error_deg_median": np.nanmedian(e, axis=0).tolist()}
        for key in ("max_error_deg", "max_error_mm", "final_error_mm"):
            v = np.array([x[key] for x in reps], dtype=float)
            sp[f"{key}_min"], sp[f"{key}_max"] = np.nanmin(v, axis=0).tolist(), np.nanmax(v, axis=0).tolist()
        sp.update(worst_case_mm_min=min(wc), worst_case_mm_max=max(wc), diverged=diverged)
        sp["sensitive"] = bool(diverged or np.any(hi > lo * (1 + SENSITIVE_SPREAD)))
        r["replica_spread"] = sp
    return table


def spread_text(r: dict, j: int | None = None, digits: int = 4, key: str = "max_error_deg") -> str:
    """' (lo-hi over N replicas)' of ``key`` for joint ``j`` (all joints if None) of a rounding-sensitive row, else
    ''."""
    sp = r.get("replica_spread")
    if not sp or not sp["sensitive"]:
        return ""
    js = range(len(sp[f"{key}_min"])) if j is None else [j]
    lo, hi = sp[f"{key}_min"], sp[f"{key}_max"]
    ranges = " ".join(f"{_fmt(lo[i], digits)}-{_fmt(hi[i], digits)}" for i in js)
    div = f", {sp['diverged']} diverged" if sp["diverged"] else ""
    return f" ({ranges} over {sp['count']} replicas{div})"


def _fmt(x, digits: int) -> str:
    return num(x, f".{digits}f", inf="nan")


def markdown(table: dict) -> str:
    """Table 1 in Markdown: one line per controller, load and joint, the paper's printed values beside ours."""
    header = [
        *("load", "controller", "joint", "max error deg", "paper deg", "max error mm", "paper mm", "final mm"),
        *("paper final mm", "peak torque N m", "saturated steps", "diverged"),
    ]
    cells = []
    for r in table["rows"]:
        ctrl = r["variant"] + (" (ours)" if r.get("origin") == "ours" else "")
        load = f"({CASE_LETTERS.get(r['payload_kg'], '?')}) {r['payload_kg']:g} kg"
        paper_key = "pd" if r["variant"] == "pd" else ("adaptive" if r["controller"] == "adaptive" else None)
        p = {k: (pv.paper_value(paper_key, r["payload_kg"], k) if paper_key else None) for k in
             ("max_error_deg", "max_error_mm", "final_error_mm")}  # fmt: skip
        for j in range(len(r["max_error_deg"])):
            first = j == 0

            def pj(key, digits, j=j, p=p):
                v = p[key]
                return _fmt(v[j], digits) if v is not None else "-"

            mm = _fmt(r["max_error_mm"][j], 2) + spread_text(r, j, 2, "max_error_mm")
            final = _fmt(r["final_error_mm"][j], 2) + spread_text(r, j, 2, "final_error_mm")
            deg = _fmt(r["max_error_deg"][j], 4) + spread_text(r, j)
            cells.append(
                [load if first else "", ctrl if first else "", j + 1, deg, pj("max_error_deg", 4), mm]
                + [pj("max_error_mm", 2), final, pj("final_error_mm", 2)]
                + [_fmt(r["peak_torque_nm"][j], 1), r["saturated_steps"] if first else ""]
                + [("yes" if r["diverged"] else "no") if first else ""]
            )
    lines = [markdown_table(header, cells, "l l r r r r r r r r r l")]
    s = table["settings"]
    head = (
        f"Table 1, reproduced: {s['robot']}, paper trajectory in {s['motion_duration_s']:g} s, T = "
        f"{s['period_s'] * 1e3:g} ms, nominal inertia scales {tuple(s['inertia_scale'])}, payload a point mass at "
        f"'{s['payload_frame']}' (0.5 m along link 3 beyond the elbow) + {tuple(s['payload_offset_m'])} m, torque "
        f"saturation at {tuple(s['effort_limits_nm'])} N m. 'paper' columns: Lee & Chung (1982), Table 1 (the "
        "paper's adaptive controller beside both of our readings of it; '-' where the paper has no value). "
        "mm = error x (1.0, 1.0, 0.5) m; '(ours)': not the paper's controller. Where a run amplifies rounding "
        "(its max errors move by more than "
        f"{SENSITIVE_SPREAD:.0%} when P(0) moves by a few ulp, as on another machine), its max and final errors "
        "are followed by their range over its round-off replicas; its torque and saturation are one replica's.\n"
    )
    notes = "\n".join(f"- {n}" for n in table["paper_source"]["notes"])
    return head + "\n" + "\n".join(lines) + "\n\nNotes on the printed table:\n\n" + notes + "\n"


CSV_COLUMNS = (
    "variant", "controller", "units", "origin", "payload_kg", "period_s", "joint", "max_error_deg", "max_error_mm",
    "final_error_mm", "peak_torque_nm", "saturated_steps", "diverged", "paper_max_error_deg", "paper_max_error_mm",
    "paper_final_error_mm",
)  # fmt: skip


def csv_text(table: dict) -> str:
    """Table 1 as CSV, one line per controller, load and joint (paper columns empty where not printed)."""
    lines = []
    for r in table["rows"]:
        paper_key = r["variant"] if r["variant"] == "pd" else ("adaptive" if r["controller"] == "adaptive" else None)
        for j in range(len(r["max_error_deg"])):
            pvals = []
            for k in ("max_error_deg", "max_error_mm", "final_error_mm"):
                v = pv.paper_value(paper_key, r["payload_kg"], k) if paper_key else None
                pvals.append("" if v is None else v[j])
            lines.append(
                [
                    r["variant"], r["controller"], r["units"] or "", r["origin"], r["payload_kg"], r["period_s"], j + 1,
                    f"{r['max_error_deg'][j]:.6g}", f"{r['max_error_mm'][j]:.6g}", f"{r['final_error_mm'][j]:.6g}",
                    f"{r['peak_torque_nm'][j]:.6g}", r["saturated_steps"], r["diverged"], *pvals,
                ]
            )  # fmt: skip
    return csv_text_of(CSV_COLUMNS, lines)


def summary_markdown(table: dict) -> str:
    """The main table, compact: max error per joint [deg] of every controller at each load, the paper's beside.

    One line per controller and load (joints 1, 2, 3 in one cell), plus the paper's printed PD and adaptive rows.
    """
    loads = sorted({r["payload_kg"] for r in table["rows"]})
    header = ["controller", *(f"({CASE_LETTERS.get(p, '?')}) {p:g} kg" for p in loads), "saturated steps"]
    cells = []

    def cell(v) -> str:
        return "-" if v is None else " ".join(_fmt(x, 4) for x in v)

    for key, label in (("pd", "**paper, PD**"), ("adaptive", "**paper, adaptive**")):
        vals = [pv.paper_value(key, p, "max_error_deg") for p in loads]
        cells.append([label, *(cell(v) for v in vals), "-"])
    variants = list(dict.fromkeys(r["variant"] for r in table["rows"]))
    for var in variants:
        rows = {r["payload_kg"]: r for r in table["rows"] if r["variant"] == var}
        origin = next(iter(rows.values())).get("origin")
        label = var + (" (ours)" if origin == "ours" else "")
        line = [label]
        for p in loads:
            r = rows.get(p)
            div = " (diverged)" if r is not None and r["diverged"] else ""
            line.append("-" if r is None else cell(r["max_error_deg"]) + spread_text(r) + div)
        line.append(" / ".join(str(rows[p]["saturated_steps"]) if p in rows else "-" for p in loads))
        cells.append(line)
    lines = [markdown_table(header, cells, "l")]
    s = table["settings"]
    head = (
        f"Max tracking error per joint [deg] (joints 1 2 3), T = {s['period_s'] * 1e3:g} ms, nominal inertia scales "
        f"{tuple(s['inertia_scale'])}, payload at '{s['payload_frame']}', torques saturated at the rated limits. "
        "The paper's no-load adaptive row survives only in mm, so it has no degrees here. A rounding-sensitive "
        "row is followed by the range of each joint over its round-off replicas (P(0) moved by a few ulp).\n"
    )
    return head + "\n" + "\n".join(lines) + "\n"
