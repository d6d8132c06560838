"""The paper's claims, each with a verdict computed from our runs and the evidence behind it.

A verdict is one of :data:`VERDICTS`. Every rule is in the code below and repeated in the claim's ``rule`` text,
so the report says how each verdict was reached; nothing is decided by hand. Where the paper's controller leaves
something open that changes the answer (the units of the perturbation state), the claim is checked for each
reading and the verdict combines them: *reproduced* when it holds for every reading, *not reproduced* when it
holds for none, *partly* otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..tables import num
from . import paper_values as pv

REPRODUCED, PARTLY, NOT_REPRODUCED = "reproduced", "partly", "not reproduced"
VERDICTS = (REPRODUCED, PARTLY, NOT_REPRODUCED)

#: The status of a claim whose runs were not made (a ``--controllers`` subset): no verdict.
NOT_EVALUATED = "not evaluated"

#: Higher-order terms count as negligible when max_k |HOT_j| / max_k |first-order_j| is below this, per joint.
NEGLIGIBLE_RATIO = 0.1

#: A printed number counts as reproduced when ours is within this factor of it (either way).
MAGNITUDE_FACTOR = 2.0


def combine(verdicts: Sequence[str]) -> str:
    """All reproduced -> reproduced; all not reproduced -> not reproduced; anything else -> partly."""
    if verdicts and all(v == REPRODUCED for v in verdicts):
        return REPRODUCED
    if verdicts and all(v == NOT_REPRODUCED for v in verdicts):
        return NOT_REPRODUCED
    return PARTLY


def _fraction_verdict(ok: int, total: int) -> str:
    """All ``total`` checks hold -> reproduced; none -> not reproduced; some -> partly; no checks -> not evaluated."""
    if total == 0:
        return NOT_EVALUATED
    if ok == total:
        return REPRODUCED
    return NOT_REPRODUCED if ok == 0 else PARTLY


def _rows_by(rows: Sequence[dict]) -> dict[tuple[str, float], dict]:
    return {(r["variant"], float(r["payload_kg"])): r for r in rows}


def _score(r: dict) -> float:
    return math.inf if r["diverged"] else float(r["worst_case_mm"])


def _g(x: float) -> str:
    return num(x, ".3g", inf="inf (diverged)")


def adaptive_variants(rows: Sequence[dict]) -> list[str]:
    """The readings of the paper's adaptive controller present in the rows (``adaptive-si``, ``adaptive-deg``)."""
    return list(dict.fromkeys(r["variant"] for r in rows if r["controller"] == "adaptive"))


def with_replicas(rows: Sequence[dict], replicas: Sequence[dict]) -> list[dict]:
    """Table 1's rows where each adaptive (variant, load) with round-off replicas takes the worst of them: per-joint
    max errors and velocity errors the largest over the replicas, the worst case the largest, diverged if any did.

    A claim that holds for these rows holds for every replica, not for one lucky run.
    """
    out = []
    for r in rows:
        reps = [x for x in replicas if x["variant"] == r["variant"] and x["payload_kg"] == r["payload_kg"]]
        if not reps:
            out.append(r)
            continue
        allr = [r, *reps]
        out.append(
            {
                **r,
                "max_error_deg": np.max([x["max_error_deg"] for x in allr], axis=0).tolist(),
                "max_error_mm": np.max([x["max_error_mm"] for x in allr], axis=0).tolist(),
                "max_velocity_error_deg_s": np.max([x["max_velocity_error_deg_s"] for x in allr], axis=0).tolist(),
                "worst_case_mm": max(float(x["worst_case_mm"]) for x in allr),
                "diverged": any(x["diverged"] for x in allr),
                "replicas": len(allr),
            }
        )
    return out


_BETTER = {
    "id": "better_than_pd",
    "claim": "The adaptive controller performs better than the PD controller for all loads.",
    "source": "Section 3 (Table 1) and Section 4",
    "rule": "per reading: reproduced if its worst-case error sqrt(e1^2+(e2+e3)^2) and every joint's max error are "
    "below the PD's at every load; partly if the worst case is below at some loads (or at all but not "
    "joint by joint); readings combined; an adaptive run with round-off replicas counts as its worst replica",
}


def _not_evaluated(claim: dict, why: str) -> dict:
    return {**claim, "verdict": NOT_EVALUATED, "evidence": [f"not evaluated: {why}"]}


def claim_better_than_pd(rows: Sequence[dict]) -> dict:
    by = _rows_by(rows)
    loads = sorted({float(r["payload_kg"]) for r in rows})
    if not adaptive_variants(rows) or not any(v == "pd" for v, _ in by):
        return _not_evaluated(_BETTER, "needs the PD and the paper's adaptive controller")
    per, ev = {}, []
    for v in adaptive_variants(rows):
        better_wc = [_score(by[(v, p)]) < _score(by[("pd", p)]) for p in loads]
        better_all = [
            (not by[(v, p)]["diverged"])
            and all(a < b for a, b in zip(by[(v, p)]["max_error_deg"], by[("pd", p)]["max_error_deg"], strict=True))
            for p in loads
        ]
        ok = sum(better_wc)
        verdict = _fraction_verdict(ok, len(loads))
        if verdict == REPRODUCED and not all(better_all):
            verdict = PARTLY
        per[v] = verdict
        detail = ", ".join(f"{p:g} kg: {_g(_score(by[(v, p)]))} vs {_g(_score(by[('pd', p)]))} mm" for p in loads)
        reps = max((by[(v, p)].get("replicas", 1) for p in loads), default=1)
        ev.append(
            f"{v}{f' (worst of up to {reps} round-off replicas)' if reps > 1 else ''}: worst-case error below the "
            f"PD's at {ok}/{len(loads)} loads, every joint below at "
            f"{sum(better_all)}/{len(loads)} ({detail}) -> {verdict}"
        )
    return {
        **_BETTER,
        "per_reading": per,
        "verdict": combine(list(per.values())),
        "evidence": ev,
    }


def claim_under_one_degree(rows: Sequence[dict]) -> dict:
    by = _rows_by(rows)
    load = pv.PAYLOADS[-1]
    per, ev = {}, []
    if not any((v, load) in by for v in adaptive_variants(rows)):
        return _not_evaluated(
            {"id": "under_one_degree", "claim": "With the maximum load (~2.3 kg) the adaptive controller's position "
             "and velocity errors are below one degree at every set point.", "source": "Section 3", "rule": "-"},
            "needs the paper's adaptive controller at 2.3 kg",
        )  # fmt: skip
    for v in adaptive_variants(rows):
        r = by[(v, load)]
        pos = max(r["max_error_deg"])
        vel = max(r["max_velocity_error_deg_s"])
        ok_p, ok_v = (not r["diverged"]) and pos < 1.0, (not r["diverged"]) and vel < 1.0
        verdict = REPRODUCED if ok_p and ok_v else (PARTLY if ok_p or ok_v else NOT_REPRODUCED)
        per[v] = verdict
        reps = f" (worst of {r['replicas']} round-off replicas)" if "replicas" in r else ""
        ev.append(
            f"{v} at {load:g} kg{reps}: max position error {pos:.4g} deg, max velocity error {vel:.4g} deg/s "
            f"-> {verdict}"
        )
    return {
        "id": "under_one_degree",
        "claim": "With the maximum load (~2.3 kg) the adaptive controller's position and velocity errors are below "
        "one degree at every set point.",
        "source": "Section 3 (the reason for the 1-degree perturbation of Figs. 3-5)",
        "rule": "per reading at 2.3 kg: reproduced if max |e| < 1 deg and max |de/dt| < 1 deg/s on every joint; "
        "partly if only one holds; readings combined; the worst of the round-off replicas counts",
        "per_reading": per,
        "verdict": combine(list(per.values())),
        "evidence": ev,
    }


def claim_linearization(validity: dict | None) -> dict:
    base = {
        "id": "linearization_valid",
        "claim": "For a 1-degree perturbation the higher-order terms of the linearization are negligible along the "
        "whole motion, so the perturbation equations are valid for the trajectory.",
        "source": "Section 3, Figs. 3-5",
        "rule": f"per joint, ratio max_k |higher-order| / max_k |first-order| (acceleration) < {NEGLIGIBLE_RATIO:g}: "
        "reproduced if for every joint, partly if for some",
    }
    if validity is None:
        return {**base, "verdict": NOT_REPRODUCED, "evidence": ["not computed (no linearization validity)"]}
    ratio = np.asarray(validity["ratio"], float)
    ok = int(np.sum(ratio < NEGLIGIBLE_RATIO))
    verdict = _fraction_verdict(ok, len(ratio))
    ev = [
        "ratio per joint (joint perturbation 1 deg, 1 deg/s, 1 N m, true model with 2.3 kg): "
        + ", ".join(f"{x:.3g}" for x in ratio)
    ]
    for part in ("q", "v", "tau"):
        f, h = validity.get(f"first_order_{part}"), validity.get(f"higher_order_{part}")
        if f is not None and h is not None:
            rp = np.max(np.abs(h), axis=0) / np.maximum(np.max(np.abs(f), axis=0), 1e-300)
            ev.append(f"{part} alone: " + ", ".join(f"{x:.3g}" for x in rp))
    return {**base, "verdict": verdict, "evidence": ev, "ratio": ratio.tolist()}


def claim_joint_two(rows: Sequence[dict]) -> dict:
    by = _rows_by(rows)
    lo, hi = pv.PAYLOADS[0], pv.PAYLOADS[-1]
    checks, ev = [], []
    for v in ["pd", *adaptive_variants(rows)]:
        if (v, lo) not in by or (v, hi) not in by:
            continue
        inc = np.asarray(by[(v, hi)]["peak_torque_nm"]) - np.asarray(by[(v, lo)]["peak_torque_nm"])
        a = int(np.argmax(inc)) == 1
        b = int(np.argmax(by[(v, hi)]["max_error_mm"])) == 1
        checks += [a, b]
        ev.append(
            f"{v}: peak torque increase 0 -> 2.3 kg = {', '.join(f'{x:.1f}' for x in inc)} N m (largest on joint "
            f"{int(np.argmax(inc)) + 1}); max error at 2.3 kg = "
            f"{', '.join(f'{x:.2f}' for x in by[(v, hi)]['max_error_mm'])} mm (largest on joint "
            f"{int(np.argmax(by[(v, hi)]['max_error_mm'])) + 1})"
        )
    return {
        "id": "joint_two",
        "claim": "With the maximum load the applied torques increase considerably, especially in joint two, so joint "
        "two has a larger error than the other two.",
        "source": "Section 3, Figs. 12-14 and Table 1",
        "rule": "for the PD and each adaptive reading: (a) the increase of the peak torque from no load to 2.3 kg is "
        "largest on joint 2, (b) joint 2 has the largest max error in mm at 2.3 kg; reproduced if all hold, "
        "partly if some",
        "verdict": _fraction_verdict(sum(checks), len(checks)),
        "evidence": ev,
    }


def claim_sensitive(tuning_summary: Sequence[dict], ratio: float) -> dict:
    per: dict = {}
    ev, count, total = [], 0, 0
    if not tuning_summary:
        return _not_evaluated(
            {"id": "sensitive_QRP0", "claim": "Given A(0) and B(0), the adaptive controller's performance is quite "
             "sensitive to Q, R and P(0).", "source": "Section 3 (last paragraph)", "rule": "-"},
            "needs the paper's adaptive controller",
        )  # fmt: skip
    for s in tuning_summary:
        if s["parameter"] == "QR_x10":
            from .sensitivity import qr_sentence

            ev.append(f"{s['variant']}: {qr_sentence(s)}")
            continue
        total += 1
        count += bool(s["sensitive"])
        per.setdefault(s["variant"], {})[s["parameter"]] = s["ratio_max_min"]
        ev.append(
            f"{s['variant']} {s['parameter']} over {s['values'][0]:g}..{s['values'][-1]:g}: worst-case error "
            f"{', '.join('div.' if d else f'{e:.3g}' for e, d in zip(s['worst_case_mm'], s['diverged'], strict=True))}"
            f" mm (max/min {_g(s['ratio_max_min'])}; round-off alone {_g(s.get('noise_ratio', 1.0))}) -> "
            f"{'sensitive' if s['sensitive'] else 'not sensitive'}"
        )
    return {
        "id": "sensitive_QRP0",
        "claim": "Given A(0) and B(0), the adaptive controller's performance is quite sensitive to Q, R and P(0).",
        "source": "Section 3 (last paragraph)",
        "rule": f"per reading and parameter, swept by decades around the paper's value with the others fixed: "
        f"sensitive if the worst-case error changes by a factor >= {ratio:g} (or a run diverges) and by more than the "
        "round-off replicas alone change it; reproduced if every (reading, parameter) is sensitive, partly if some",
        "per_reading": per,
        "verdict": _fraction_verdict(count, total),
        "evidence": ev,
    }


def claim_stable(all_adaptive: Sequence[dict]) -> dict:
    n = len(all_adaptive)
    if n == 0:
        return _not_evaluated(
            {"id": "stable", "claim": "Identifying the parameters and designing the control in each sampling period "
             "gives an asymptotically stable control system.", "source": "Section 2.4", "rule": "-"},
            "needs the paper's adaptive controller",
        )  # fmt: skip
    div = [r for r in all_adaptive if r["diverged"]]
    worst = max((max(r["max_error_deg"]) for r in all_adaptive if not r["diverged"]), default=math.nan)
    ev = [f"{n - len(div)}/{n} runs of the paper's controller (both readings; Table 1 and every sweep) stayed within "
          f"the 90-deg divergence bound; largest max error among them {worst:.3g} deg"]  # fmt: skip
    for r in div[:5]:
        ev.append(f"diverged: {r['variant']} {r.get('experiment', 'table1')} {r.get('tag', '')} {r['reason']}")
    return {
        "id": "stable",
        "claim": "Identifying the parameters and designing the control in each sampling period gives an "
        "asymptotically stable control system.",
        "source": "Section 2.4",
        "rule": "over every run of the paper's controller: reproduced if none diverged (error beyond 90 deg or "
        "non-finite), partly if some did, not reproduced if all did; a bounded 1-s run does not show asymptotic "
        "stability, only its absence when it diverges",
        "verdict": _fraction_verdict(n - len(div), n),
        "evidence": ev,
    }


def claim_magnitudes(rows: Sequence[dict]) -> dict:
    by = _rows_by(rows)
    checks, ev = [], []
    for v in ["pd", *adaptive_variants(rows)]:
        base = "pd" if v == "pd" else "adaptive"
        for p in pv.PAYLOADS:
            if (v, p) not in by:
                continue
            for key in ("max_error_deg", "max_error_mm", "final_error_mm"):
                paper = pv.paper_value(base, p, key)
                if paper is None:
                    continue
                ours = by[(v, p)][key]
                ratios = [o / q if q > 0 else math.inf for o, q in zip(ours, paper, strict=True)]
                ok = [1 / MAGNITUDE_FACTOR <= x <= MAGNITUDE_FACTOR for x in ratios]
                checks += ok
                if key == "max_error_deg" or (key == "max_error_mm" and p == 0.0 and base == "adaptive"):
                    ev.append(f"{v} {p:g} kg {key}: ours/paper = {', '.join(f'{x:.3g}' for x in ratios)}")
    verdict = _fraction_verdict(sum(checks), len(checks))
    ev.insert(0, f"{sum(checks)}/{len(checks)} printed numbers matched within a factor {MAGNITUDE_FACTOR:g}")
    return {
        "id": "table1_magnitudes",
        "claim": "Table 1's numbers (max error in deg and mm, final error in mm, for the PD and the adaptive "
        "controller at each load).",
        "source": "Table 1",
        "rule": f"each printed number against ours (the PD; each adaptive reading against the paper's adaptive): "
        f"matched if within a factor {MAGNITUDE_FACTOR:g}; reproduced if all match, partly if some",
        "verdict": verdict,
        "evidence": ev,
    }


def claim_grows_with_load(rows: Sequence[dict]) -> dict:
    by = _rows_by(rows)
    checks, ev = [], []
    for v in ["pd", *adaptive_variants(rows)]:
        sc = [_score(by[(v, p)]) for p in pv.PAYLOADS if (v, p) in by]
        if len(sc) < 2:
            continue
        ok = all(a < b for a, b in zip(sc, sc[1:], strict=False))
        checks.append(ok)
        ev.append(f"{v}: worst-case error " + " -> ".join(_g(x) for x in sc) + " mm over 0, 1.15, 2.3 kg")
    return {
        "id": "grows_with_load",
        "claim": "Both controllers' errors grow with the load (Table 1: the worst case grows from no load to half "
        "to full load for the PD and, from half to full, for the adaptive controller).",
        "source": "Table 1",
        "rule": "for the PD and each adaptive reading: the worst-case error grows strictly with the load; "
        "reproduced if for all, partly if some",
        "verdict": _fraction_verdict(sum(checks), len(checks)),
        "evidence": ev,
    }


def evaluate(table1_rows: Sequence[dict], sens: dict | None, validity: dict | None, ratio: float) -> list[dict]:
    """Every claim with its verdict, in report order."""
    replicas = [r for r in sens["rows"] if r["experiment"] == "roundoff"] if sens is not None else []
    worst = with_replicas(table1_rows, replicas)
    out = [
        claim_better_than_pd(worst),
        claim_under_one_degree(worst),
        claim_linearization(validity),
        claim_joint_two(table1_rows),
    ]
    if sens is not None:
        out.append(claim_sensitive(sens["tuning_summary"], ratio))
    all_adaptive = [dict(r, experiment="table1") for r in table1_rows if r["controller"] == "adaptive"]
    if sens is not None:
        all_adaptive += [r for r in sens["rows"] if r["controller"] == "adaptive"]
    out.append(claim_stable(all_adaptive))
    out.append(claim_grows_with_load(table1_rows))
    out.append(claim_magnitudes(table1_rows))
    return out
