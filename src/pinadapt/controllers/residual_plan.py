"""What ``adaptive-residual`` precomputes per reference sample: :class:`Sample` records, built by :func:`plan_rows`.

From the reference-only arrays of a model-based precompute (u_n, A(k), B(k), K(k), P(k+1); see
:func:`~pinadapt.controllers.analytic.precompute`) the controller derives, per sample k, P(k+1) B(k), the
cancellation gain G(k) = (B' P(k+1) B)^-1 B' P(k+1) and the records its step reads. :func:`plan_rows` builds them
for any range of samples with the same stacked numpy calls (each matrix of a stack gets the bits it gets alone), so
a reset builds them all at once and a sliced re-plan (:mod:`~pinadapt.controllers.replanning`) a chunk per control
period, to the same bits.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .base import cholesky_solve


class Sample(NamedTuple):
    """What a step of :class:`~pinadapt.controllers.residual.AdaptiveResidual` needs at reference sample k
    (controller units)."""

    u_n: np.ndarray  #: (n,) nominal torque [N m]
    x_ref: np.ndarray | None  #: (2n,) [q_d(k); v_d(k)] (None on a model whose q and v differ in size)
    minus_K: np.ndarray  #: (n, 2n) -K(k), the LQ gain negated
    minus_G: np.ndarray  #: (n, 2n) -G(k), the cancellation gain negated (bias-only model)
    B0: np.ndarray  #: (2n, n+1) [B(k) 0]
    P_next: np.ndarray  #: (2n, 2n) P(k+1), the cost-to-go after step k
    IAB: np.ndarray  #: (2n, 5n) [I -A(k) -B(k)]: the residual y(k) = IAB(k) [x(k+1); x(k); du(k)]


class PlanRows(NamedTuple):
    """Rows lo..hi-1 of the per-sample plan (leading axis hi - lo)."""

    PB: np.ndarray  #: (M, 2n, n) P(k+1) B(k)
    G: np.ndarray  #: (M, n, 2n) the cancellation gain
    K_si: np.ndarray  #: (M, n, 2n) the LQ gain for a deviation in SI
    det_n: list  #: det(B' P(k+1) B) per row (for the rank guard; empty when not asked for)
    samples: list[Sample]  #: the records


def frame_rows(reference, u_n: np.ndarray, A: np.ndarray, B: np.ndarray, same_space: bool, lo: int) -> list:
    """The columns of rows lo..lo+M-1 that need only u_n, A, B: u_n, x_ref, [B 0], [I -A -B] (u_n, A, B (M, ...))."""
    M, p, _ = B.shape
    hi = lo + M
    if same_space:
        x_ref = list(np.concatenate((reference.q[lo:hi], reference.v[lo:hi]), axis=1))
    else:
        x_ref = [None] * M
    n = B.shape[2]
    B0 = np.zeros((M, p, n + 1))
    B0[:, :, :n] = B
    IAB = np.empty((M, p, 2 * p + n))  # [I -A -B], written in place (negation is exact)
    IAB[:, :, :p] = np.eye(p)
    np.negative(A, out=IAB[:, :, p : 2 * p])
    np.negative(B, out=IAB[:, :, 2 * p :])
    return [list(u_n), x_ref, list(B0), list(IAB)]


def plan_rows(
    reference,
    u_n: np.ndarray,
    A: np.ndarray,
    B: np.ndarray,
    K: np.ndarray,
    P_next: np.ndarray,
    scale: np.ndarray,
    *,
    same_space: bool,
    lo: int = 0,
    dets: bool = False,
) -> PlanRows:
    """The plan of the samples lo..lo+M-1 from their u_n, A, B, K, P(k+1) (each (M, ...), controller units)."""
    PB = P_next @ B  # (M, 2n, n)
    BPB = np.swapaxes(B, 1, 2) @ PB
    G, det = cholesky_solve(BPB, np.swapaxes(PB, 1, 2))  # (M, n, 2n) and det(B' P B), all rows at once
    u, x_ref, B0, IAB = frame_rows(reference, u_n, A, B, same_space, lo)
    columns = (u, x_ref, list(-K), list(-G), B0, list(P_next), IAB)
    samples = list(map(Sample._make, zip(*columns, strict=True)))
    det_n = list(det) if dets else []
    return PlanRows(PB, G, K * scale[None, None, :], det_n, samples)
