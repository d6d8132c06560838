"""Replicas: the same run with a start value moved by a few units in the last place (ulp).

The unguarded RLS of the paper's ``adaptive`` controller amplifies rounding: another CPU's BLAS kernel, which rounds
the small products of each step differently by 1-3 ulp, ends some runs elsewhere. A run with one input moved by a
few ulp is a faithful stand-in for another machine, and one that can run on this one; a result that moves across
such replicas is reported as its value with the spread over them (:func:`spread`), one that does not as one number.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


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


def spread(values: Sequence[float]) -> dict:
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
