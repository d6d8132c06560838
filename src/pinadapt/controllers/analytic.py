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

import numpy as np

from .. import validation as val
from ..model import DISCRETIZATIONS, RobotModel, discretize
from .base import Controller, Diagnostics, backward_riccati, one_step_gain, state_scale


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
    points = np.ascontiguousarray(np.concatenate((reference.q[idx], reference.v[idx], u_n[idx]), axis=1))
    bits = points.view(np.uint64)
    new = np.ones(len(idx), dtype=bool)
    new[1:] = np.any(bits[1:] != bits[:-1], axis=1)  # differs from the sample before it
    first = np.flatnonzero(new)
    where = None if len(first) == len(idx) else np.cumsum(new) - 1
    k = idx[first]
    A_c, B_c = model.linearize_many(reference.q[k], reference.v[k], u_n[k])
    A, B = discretize(A_c, B_c, reference.period, method)  # all points at once
    return (A, B) if where is None else (A[where], B[where])


def scale_model(A: np.ndarray, B: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A, B in scaled state units x_s = D x, D = diag(scale): A_s = D A D^-1, B_s = D B (on stacks (..., 2n, .))."""
    return A * scale[:, None] / scale[None, :], B * scale[:, None]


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

    def reset(self, reference) -> None:
        super().reset(reference)
        A, B = reference_linearization(self.model, reference, self.u_n, self.discretization)
        self.A, self.B = scale_model(A, B, self.scale)  # (N+1, 2n, 2n), (N+1, 2n, n), controller units
        self.K = self._gains()  # (N+1, n, 2n) in controller units
        self.K_si = self.K * self.scale[None, None, :]  # du = -K_si dx with dx in SI

    def _gains(self) -> np.ndarray:
        raise NotImplementedError

    def _inverted(self, B: np.ndarray, P_next: np.ndarray | None) -> np.ndarray:
        """(N+1, n, n) the matrix each gain inverts (for the cond_W diagnostic), from B(k) and P(k+1)."""
        raise NotImplementedError

    def compute(self, k, q, v):
        dx = self.deviation(k, q, v)  # (2n,) SI
        return self.u_n[k].copy(), -self.K_si[k] @ dx  # Eq. (17) / (22)

    def diagnostics(self) -> Diagnostics:
        N = self.reference.steps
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

    def _gains(self):
        return one_step_gain(self.A, self.B, self.Q, self.R)  # all samples at once (stacked A, B)

    def _inverted(self, B, P_next):
        return self.R[None] + np.einsum("kji,jl,klm->kim", B, self.Q, B)  # R + B' Q B


class TVLQRAnalytic(_AnalyticBase):
    """Finite-horizon time-varying LQ (Eqs. 16-20) along the reference, terminal weight = stationary DARE."""

    name = "tvlqr-analytic"

    def _gains(self):
        K, self.P_next = backward_riccati(self.A, self.B, self.Q, self.R)
        self.P_final = self.P_next[-1]  # S of Eq. (20)
        return K

    def _inverted(self, B, P_next):
        return self.R + np.swapaxes(B, 1, 2) @ P_next @ B  # R + B' P(k+1) B


def stationary_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Infinite-horizon discrete LQ gain and cost-to-go for a time-invariant (A, B) (scipy's DARE)."""
    import scipy.linalg

    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return K, P
