"""Model-based siblings of the paper's controller: the perturbation model from Pinocchio instead of RLS.

``onestep-analytic``: the paper's one-step gain (Eq. 23) with A(k), B(k) from ``computeABADerivatives`` of the
nominal model at the reference (q_d(k), qd_d(k), u_n(k)), discretized over T (Euler, Eq. 6, or exact ZOH).

``tvlqr-analytic``: the finite-horizon time-varying LQ of Eqs. (16)-(20) on the same A(k), B(k), one backward
Riccati pass over the whole reference before the run (too expensive in 1982). The terminal weight S of Eq. (20)
is the stationary (DARE) solution at the last sample of the reference, so the gain at the end of the reference
is the stationary gain of the final pose; a hold appended to the motion (``duration`` longer than the motion) is
part of the reference, and there the backward pass has converged to that stationary gain, so a hold does not
drift.

Both precompute every gain in ``reset``: a control step is one matrix-vector product.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .. import validation as val
from ..linearization import DISCRETIZATIONS, discretize
from ..model import RobotModel
from .base import Controller, Diagnostics, one_step_gain, riccati_pass, solve_dare, state_scale


def reference_linearization(
    model: RobotModel, reference, u_n: np.ndarray, method: str = "zoh", indices=None
) -> tuple[np.ndarray, np.ndarray]:
    """Discrete A(k), B(k) of ``model`` along the reference, about (q_d(k), qd_d(k), u_n(k)), in SI.

    Parameters
    ----------
    model : RobotModel; reference : Reference; u_n : (N+1, n) torques of the linearization points [N m].
    method : ``zoh`` (exact for the held torque) or ``euler`` (the paper's Eq. 6).
    indices : optional sample indices (default all N+1).

    Returns
    -------
    A : (M, 2n, 2n), B : (M, 2n, n) with M = len(indices).
    """
    idx = np.arange(len(reference.t)) if indices is None else np.asarray(indices, dtype=int)
    # A hold repeats the same point: linearize and discretize each run of equal (q, v, u_n) (compared bit for bit)
    # once.
    bits = point_bits(reference, u_n)[idx]
    new = np.ones(len(idx), dtype=bool)
    new[1:] = np.any(bits[1:] != bits[:-1], axis=1)  # differs from the sample before it
    first = np.flatnonzero(new)
    where = None if len(first) == len(idx) else np.cumsum(new) - 1
    k = idx[first]
    A_c, B_c = model.linearize_many(reference.q[k], reference.v[k], u_n[k])
    A, B = discretize(A_c, B_c, reference.period, method)  # all points at once
    return (A, B) if where is None else (A[where], B[where])


def scale_model(A: np.ndarray, B: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A, B in scaled state units x_s = D x, D = diag(scale): A_s = D A D^-1, B_s = D B (on stacks (..., 2n, .)).

    With every factor 1 (SI units) A and B themselves are returned: x * 1 / 1 is x, bit for bit.
    """
    if np.all(scale == 1.0):
        return A, B
    return A * scale[:, None] / scale[None, :], B * scale[:, None]


def point_bits(reference, u_n: np.ndarray, rows: slice = slice(None)) -> np.ndarray:
    """(N+1, nq + 2 nv) the bits of each linearization point [q_d(k) v_d(k) u_n(k)], as unsigned integers.
    (``rows``: those rows of the reference only, ``u_n`` theirs.)"""
    points = np.concatenate((reference.q[rows], reference.v[rows], u_n), axis=1)
    return np.ascontiguousarray(points).view(np.uint64)


def motion_bits(reference, rows: slice = slice(None)) -> np.ndarray:
    """(N+1, nq + 2 nv) the bits of each reference sample [q_d(k) v_d(k) a_d(k)]: equal rows have equal u_n (RNEA).
    (``rows``: those rows only.)"""
    points = np.concatenate((reference.q[rows], reference.v[rows], reference.a[rows]), axis=1)
    return np.ascontiguousarray(points).view(np.uint64)


def common_suffix(a: np.ndarray, b: np.ndarray) -> int:
    """How many last rows of ``a`` and ``b`` (point bits) are equal bit for bit."""
    m = min(len(a), len(b))
    same = np.all(a[len(a) - m :] == b[len(b) - m :], axis=1)
    return m if same.all() else m - 1 - int(np.flatnonzero(~same)[-1])


def suffix_on(motion: np.ndarray, reference) -> int:
    """:func:`common_suffix` of ``motion`` (a plan's :func:`motion_bits`) and the motion bits of ``reference``,
    compared from the end in blocks of 1, 2, 4, ... rows (only those rows gathered)."""
    N1, M = len(reference.t), len(motion)
    L, step = 0, 1
    while L < min(N1, M):
        lo = max(N1 - L - step, 0, N1 - M)
        same = np.all(motion_bits(reference, slice(lo, N1 - L)) == motion[M - N1 + lo : M - L], axis=1)
        if not same.all():
            return L + len(same) - 1 - int(np.flatnonzero(~same)[-1])
        L += len(same)
        step *= 2
    return L


class Precomputed(NamedTuple):
    """What a model-based reset computed from its reference, kept so that a re-plan can reuse it."""

    points: np.ndarray  #: (N+1, w) :func:`point_bits` of the reference
    period: float  #: [s]
    A: np.ndarray  #: (N+1, 2n, 2n) controller units
    B: np.ndarray  #: (N+1, 2n, n)
    K: np.ndarray  #: (N+1, n, 2n) the gains
    P_next: np.ndarray | None  #: (N+1, 2n, 2n) P(k+1) of the TV-LQ (None for the one-step gain)
    P0: np.ndarray | None  #: (2n, 2n) P(0)
    motion: np.ndarray | None = None  #: (N+1, w) :func:`motion_bits` of the reference


def precompute(
    model: RobotModel,
    reference,
    u_n: np.ndarray,
    method: str,
    scale: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    *,
    riccati: bool,
    previous: Precomputed | None = None,
) -> Precomputed:
    """A(k), B(k) in controller units and the gains along ``reference``: the TV-LQ (Eqs. 16-20, ``riccati``) or the
    one-step gain (Eq. 23).

    With ``previous`` (the last reference's, same model, weights and discretization), the samples at the end of
    the new reference that equal the end of the old one bit for bit ((q_d, v_d, u_n), same period) take their
    A, B, K and P(k+1) from it, and the backward pass starts from the kept P at the first of them: the same
    arithmetic on the same numbers, so the same bits as a full reset, for a fraction of its cost (a re-plan onto
    the same hold, or onto the rest of the same motion, costs no linearization and no Riccati step).
    """
    points = point_bits(reference, u_n)
    N1 = len(points)
    prev = previous
    if prev is not None and not (prev.period == reference.period and prev.points.shape[1] == points.shape[1]):
        prev = None
    L = common_suffix(prev.points, points) if prev is not None else 0  # samples shared at the end
    M = len(prev.points) if prev is not None else 0  # the previous reference's N + 1
    parts_A, parts_B = [], []
    if L < N1:
        A, B = reference_linearization(model, reference, u_n, method, indices=np.arange(N1 - L))
        A, B = scale_model(A, B, scale)
        parts_A.append(A)
        parts_B.append(B)
    if prev is not None and L:
        parts_A.append(prev.A[M - L :])
        parts_B.append(prev.B[M - L :])
    A = np.concatenate(parts_A) if len(parts_A) > 1 else parts_A[0]
    B = np.concatenate(parts_B) if len(parts_B) > 1 else parts_B[0]
    if not riccati:
        K = one_step_gain(A[: N1 - L], B[: N1 - L], Q, R)  # all samples at once (stacked A, B)
        if prev is not None and L:
            K = np.concatenate((K, prev.K[M - L :]))
        return Precomputed(points, reference.period, A, B, K, None, None, motion_bits(reference))
    if prev is None or prev.P_next is None or prev.P0 is None or not L:
        K, P_next, P0 = riccati_pass(A, B, Q, R, solve_dare(A[-1], B[-1], Q, R))  # S of Eq. (20)
        return Precomputed(points, reference.period, A, B, K, P_next, P0, motion_bits(reference))
    P_at = prev.P_next[M - L - 1] if L < M else prev.P0  # P(N + 1 - L): the kept pass's P there
    K_end, P_end = prev.K[M - L :], prev.P_next[M - L :]
    if L == N1:
        return Precomputed(points, reference.period, A, B, K_end, P_end, P_at, motion_bits(reference))
    K, P_next, P0 = riccati_pass(A[: N1 - L], B[: N1 - L], Q, R, P_at)
    # P_next[-1] of the pass is P_at, P(k+1) of its last sample; the kept P_end are P(k+1) of the shared samples
    return Precomputed(points, reference.period, A, B, np.concatenate((K, K_end)), np.concatenate((P_next, P_end)), P0,
                       motion_bits(reference))  # fmt: skip


class _AnalyticBase(Controller):
    """Shared by the analytic controllers: A(k), B(k) of the nominal model, gains precomputed in ``reset``.

    Parameters
    ----------
    model : RobotModel, the nominal model.
    Q, R : weights of the LQ criteria (Eq. 16 / Eq. 21), in the units of ``units``.
    units : ``si`` or ``deg``, the units of the state x seen by the criteria.
    discretization : ``zoh`` or ``euler``.

    Diagnostics (per step, leading axis N): K_norm, the spectral norm of the gain in SI units |K S| (as for the
    adaptive controller); cond_W, the condition number of the matrix inverted for the gain (R + B' Q B for the
    one-step gain, R + B' P(k+1) B for the TV-LQR).
    """

    def __init__(self, model: RobotModel, *, Q=0.1, R=1e-6, units: str = "si", discretization: str = "zoh"):
        super().__init__(model)
        n = self.n
        self.Q = val.weight("Q", Q, 2 * n)
        self.R = val.weight("R", R, n)
        self.scale = state_scale(n, units)  # (2n,) SI -> controller units
        self.units = units
        self.discretization = val.choice("discretization", discretization, DISCRETIZATIONS)

    #: Whether the gains are the TV-LQ's (a backward Riccati pass) rather than the one-step gain.
    riccati = False

    def reset(self, reference) -> None:
        self._reset(reference, None)

    def replan(self, reference) -> None:
        """A new reference; what its end shares with the last one bit for bit is reused (:func:`precompute`)."""
        self._reset(reference, getattr(self, "precomputed", None))

    def _reset(self, reference, previous: Precomputed | None) -> None:
        super().reset(reference)
        self.use_plan(precompute(
            self.model, reference, self.u_n, self.discretization, self.scale, self.Q, self.R,
            riccati=self.riccati, previous=previous,
        ))  # fmt: skip

    def use_plan(self, pre: Precomputed, K_si: np.ndarray | None = None) -> None:
        """Install the arrays of a precompute (A, B, the gains, P(k+1)) as the controller's plan (``K_si``: the
        gains times the state scales, if computed already)."""
        self.precomputed = pre
        self.A, self.B = pre.A, pre.B  # (N+1, 2n, 2n), (N+1, 2n, n), controller units
        self.K = pre.K  # (N+1, n, 2n) in controller units
        if pre.P_next is not None:
            self.P_next = pre.P_next
            self.P_final = pre.P_next[-1]  # S of Eq. (20)
        self.K_si = self.K * self.scale[None, None, :] if K_si is None else K_si  # du = -K_si dx with dx in SI

    def _inverted(self, B: np.ndarray, P_next: np.ndarray | None) -> np.ndarray:
        """(N+1, n, n) the matrix each gain inverts (for the cond_W diagnostic), from B(k) and P(k+1)."""
        raise NotImplementedError

    def compute(self, k, q, v):
        dx = self.deviation(k, q, v)  # (2n,) SI
        return self.u_n[k].copy(), -self.K_si[k].dot(dx)  # Eq. (17) / (22); -(K dx) has the bits of (-K) @ dx

    def compute_into(self, k, x, ff_out, fb_out) -> None:
        ref = self.reference
        if ref is not self._stacked_of:  # [q_d | v_d] of this reference, stacked once (None: q is not a vector)
            assert ref is not None  # compute_into() runs after reset()
            self._stacked_of = ref
            self._x_ref = np.hstack((ref.q, ref.v)) if self._same_space else None
            self._dx = np.empty(2 * self.n)
        if self._x_ref is None:
            Controller.compute_into(self, k, x, ff_out, fb_out)
            return
        dx = np.subtract(x, self._x_ref[k], out=self._dx)  # (2n,) SI, the bits of deviation()
        ff_out[...] = self.u_n[k]
        np.negative(self.K_si[k].dot(dx, out=fb_out), out=fb_out)  # Eq. (17) / (22): -(K dx), as compute

    _stacked_of: object = None  # the reference whose stacked samples are _x_ref

    def diagnostics(self) -> Diagnostics:
        N = self.reference.steps if self.reference is not None else 0
        # An SVD per step each: computed when read, from this run's arrays (a later reset replaces them).
        K_si, B, P_next = self.K_si[:N], self.B[:N], getattr(self, "P_next", None)
        P_next = None if P_next is None else P_next[:N]
        return Diagnostics(
            lazy={
                "K_norm": lambda: np.linalg.norm(K_si, ord=2, axis=(1, 2)),
                "cond_W": lambda: np.linalg.cond(self._inverted(B, P_next)),
            }
        )

    def settings(self):
        return {
            **self._weights_settings(),
            "discretization": self.discretization,
        }


class OneStepAnalytic(_AnalyticBase):
    """The paper's one-step gain (Eq. 23) on the nominal model's analytic A(k), B(k)."""

    name = "onestep-analytic"

    def _inverted(self, B, P_next):
        return self.R[None] + np.einsum("kji,jl,klm->kim", B, self.Q, B)  # R + B' Q B


class TVLQRAnalytic(_AnalyticBase):
    """Finite-horizon time-varying LQ (Eqs. 16-20) along the reference, terminal weight = stationary DARE."""

    name = "tvlqr-analytic"
    riccati = True

    def _inverted(self, B, P_next):
        return self.R + np.swapaxes(B, 1, 2) @ P_next @ B  # R + B' P(k+1) B


def stationary_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Infinite-horizon discrete LQ gain and cost-to-go for a time-invariant (A, B) (scipy's DARE)."""
    import scipy.linalg

    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return K, P
