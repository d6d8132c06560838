"""Replicas: the same run with a start value moved by a few units in the last place (ulp).

The unguarded RLS of the paper's ``adaptive`` controller amplifies rounding: another CPU's BLAS kernel, which rounds
the small products of each step differently by 1-3 ulp, ends some runs elsewhere. A run with one input moved by a
few ulp is a faithful stand-in for another machine, and one that can run on this one; a result that moves across
such replicas is reported as its value with the spread over them (:func:`spread`), one that does not as one number.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike


def nudge_ulp(x, steps) -> np.ndarray:
    """``x`` with each entry moved by ``steps`` units in the last place (float64, same shape).

    ``steps`` is an integer or one integer per entry (positive: towards +inf). Each step is one
    :func:`numpy.nextafter`, so the result is exact: the ``|steps|``-th representable number from the entry.
    Zero entries move into the subnormals (5e-324 per step), where any sum with a normal number absorbs them.
    """
    x = np.array(x, dtype=float)
    k = np.broadcast_to(np.asarray(steps, dtype=int), x.shape)
    for _ in range(int(np.abs(k).max(initial=0))):
        move = k != 0
        x = np.where(move, np.nextafter(x, np.where(k > 0, np.inf, -np.inf)), x)
        k = k - np.sign(k)
    return x


def ulp_offsets(count: int) -> list[int]:
    """The first ``count`` offsets of the replica family of a scalar: 0, +1, -1, +2, -2, ... [ulp]."""
    out = [0]
    k = 1
    while len(out) < count:
        out.extend([k, -k])
        k += 1
    return out[:count]


#: The controllers whose results move with rounding (the paper's unguarded RLS amplifies it; measured in
#: docs/rounding.md): the studies run them on replicas.
ROUNDING_SENSITIVE = frozenset({"adaptive"})


def replica_offsets(controller: str, replicas: int) -> list[int]:
    """The ulp offsets of the start at which a run of ``controller`` is made: ``replicas`` of them for a
    rounding-sensitive controller (:data:`ROUNDING_SENSITIVE`), else only the run itself (0)."""
    return ulp_offsets(replicas) if controller in ROUNDING_SENSITIVE else [0]


def spread(values: ArrayLike) -> dict:
    """Median, minimum and maximum of the replicas' values (NaN-aware), with their count."""
    v = np.asarray(values, dtype=float)
    fin = v[np.isfinite(v)]
    if fin.size == 0:
        return {"median": float("nan"), "min": float("nan"), "max": float("nan"), "count": int(v.size)}
    return {
        "median": float(np.median(fin)),
        "min": float(fin.min()),
        "max": float(fin.max()),
        "count": int(v.size),
    }


#: Relative spread over replicas above which a number is called rounding-sensitive.
SENSITIVE_SPREAD = 0.01


def is_sensitive(values: ArrayLike, rel: float = SENSITIVE_SPREAD) -> bool:
    """Whether the replicas' values move by more than ``rel`` (relative), or only some of them are finite.

    A number is rounding-sensitive when it is not the same on every machine: its replicas span more than
    ``max |v| > (1 + rel) min |v|``, or a replica is NaN (it diverged) while another is not.
    """
    v = np.asarray(values, dtype=float)
    fin = np.isfinite(v)
    if not fin.all():
        return bool(fin.any())
    lo, hi = float(np.abs(v).min()), float(np.abs(v).max())
    return hi > lo * (1.0 + rel) if lo > 0 else hi > 0


def format_spread(values: ArrayLike, fmt=lambda x: f"{x:.4g}", rel: float = SENSITIVE_SPREAD) -> str:
    """A number over replicas as text: the first replica's value when it is not rounding-sensitive, else
    ``"median (min-max)"`` of the finite replicas (``values[0]`` is the run itself; ``"(min to max)"`` when a bound
    carries a sign)."""
    v = np.asarray(values, dtype=float)
    if not is_sensitive(v, rel):
        return fmt(float(v[0]))
    s = spread(v)
    bad = int((~np.isfinite(v)).sum())
    if s["min"] == s["max"]:  # one finite value (or equal ones) beside NaN replicas
        return f"{fmt(s['min'])}, {bad} of {v.size} NaN"
    lo, hi = fmt(s["min"]), fmt(s["max"])
    sep = " to " if hi.startswith(("-", "+")) or lo.startswith(("-", "+")) else "-"  # "(-3 to -1)", not "(-3--1)"
    text = f"{fmt(s['median'])} ({lo}{sep}{hi})"
    return text + (f", {bad} of {v.size} NaN" if bad else "")


def replica_start_deg(k: int) -> tuple[float, ...]:
    """The paper's start angles [deg] with joints 2 and 3 moved by (k, -k) ulp: replica ``k`` of the PUMA's runs.

    Joint 1 starts at 0, whose ulp is subnormal and would be absorbed by the first sum, so it stays.
    """
    from .. import puma_params

    return tuple(float(x) for x in nudge_ulp(puma_params.Q_START_DEG, (0, k, -k)))


def outcome_text(stops: Sequence[tuple[str, float]]) -> str:
    """What the replicas' runs did, in one cell: ``stops`` holds each replica's (reason, stop time [s]), reason
    ``""`` for a run that completed.

    ``"no"`` when every replica completed, the first reason when every replica stopped for the same reason at the
    same time, else ``"k of N replicas stop, at t = ... s: <reason without its numbers>"``.
    """
    broke = [(why, t) for why, t in stops if why]
    if not broke:
        return "no"
    if len(broke) == len(stops) and len({t for _, t in broke}) == 1 and len({w for w, _ in broke}) == 1:
        return broke[0][0]
    times = ", ".join(f"{t:.2f}" for _, t in broke)
    why = broke[0][0].split(": ", 1)[-1].split(" (")[0]
    return f"{len(broke)} of {len(stops)} replicas stop, at t = {times} s: {why}"


def row_cell(row: dict, get, fmt) -> str:
    """One table cell of a result row: ``fmt`` of ``get(row)`` (a number, or a vector as numbers joined by spaces);
    for a row that carries its replicas' rows under ``"replicas"``, each entry over them by :func:`format_spread`."""
    reps = row.get("replicas")
    if not reps:
        v = get(row)
        return fmt(v) if np.ndim(v) == 0 else " ".join(fmt(x) for x in v)
    vals = np.array([np.asarray(get(r), dtype=float) for r in reps])
    if vals.ndim == 1:
        return format_spread(vals, fmt)
    return " ".join(format_spread(vals[:, j], fmt) for j in range(vals.shape[1]))


def merged_row(rows: list[dict], offsets: list[int]) -> dict:
    """Replica 0's row, with every replica's row under ``"replicas"`` (and their ulp offsets) when there are
    several."""
    if len(rows) == 1:
        return rows[0]
    return {**rows[0], "replicas": rows, "replica_offsets": list(offsets)}


#: How the replicas of the PUMA studies move the start (:func:`replica_start_deg`).
PUMA_REPLICAS = "the start of joints 2 and 3 moved by 0, +1, -1, ... ulp"


def replica_note(rows: list[dict], how: str = PUMA_REPLICAS) -> str:
    """The sentence under a table some of whose rows are replicas ('' when none is); ``how``: how a replica
    differs from the run."""
    counts = sorted({len(r["replicas"]) for r in rows if r.get("replicas")})
    if not counts:
        return ""
    return (
        f"\nRows of the paper's controller are {' / '.join(map(str, counts))} replicas ({how}, as another "
        "machine's rounding would): a number that moves by more than 1% "
        "over them is given as median (min-max), the others are the same on every replica.\n"
    )
