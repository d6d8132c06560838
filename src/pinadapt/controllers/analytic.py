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
import scipy.linalg

from .. import validation as val
from ..model import DISCRETIZATIONS, RobotModel
from .base import Controller, one_step_gain, riccati_step, state_scale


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
    T = reference.period
    idx = np.arange(len(reference.t)) if indices is None else np.asarray(indices, dtype=int)
    n = model.nv
    A = np.empty((len(idx), 2 * n, 2 * n))
    B = np.empty((len(idx), 2 * n, n))
    cache: dict = {}
    for i, k in enumerate(idx):
        key = (reference.q[k].tobytes(), reference.v[k].tobytes(), u_n[k].tobytes())
        if key not in cache:  # holds repeat the same point: linearize it once
            cache[key] = model.linearize_discrete(reference.q[k], reference.v[k], u_n[k], T, method)
        A[i], B[i] = cache[key]
    return A, B


def scale_model(A: np.ndarray, B: np.ndarray, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A, B in scaled state units x_s = S x: A_s = S A S^-1, B_s = S B (works on stacks (..., 2n, .))."""
    return A * S[:, None] / S[None, :], B * S[:, None]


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
        self.S = state_scale(n, units)
        self.units = units
        self.discretization = val.choice("discretization", discretization, DISCRETIZATIONS)

    def reset(self, reference) -> None:
        super().reset(reference)
        A, B = reference_linearization(self.model, reference, self.u_n, self.discretization)
        self.A, self.B = scale_model(A, B, self.S)  # (N+1, 2n, 2n), (N+1, 2n, n), controller units
        self.K, self._cond = self._gains()  # (N+1, n, 2n) in controller units; (N+1,)
        self.K_si = self.K * self.S[None, None, :]  # du = -K_si dx with dx in SI
        self._knorm = np.linalg.norm(self.K_si, ord=2, axis=(1, 2))

    def _gains(self) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def compute(self, k, q, v):
        dx = self.deviation(k, q, v)  # (2n,) SI
        return self.u_n[k].copy(), -self.K_si[k] @ dx  # Eq. (17) / (22)

    def diagnostics(self):
        N = self.reference.steps
        return {"K_norm": self._knorm[:N].copy(), "cond_W": self._cond[:N].copy()}

    def settings(self):
        return {
            **self._weights_settings(),
            "discretization": self.discretization,
        }


class OneStepAnalytic(_AnalyticBase):
    """The paper's one-step gain (Eq. 23) on the nominal model's analytic A(k), B(k)."""

    name = "onestep-analytic"

    def _gains(self):
        Q, R = self.Q, self.R
        K = np.array([one_step_gain(self.A[k], self.B[k], Q, R) for k in range(len(self.A))])
        W = R[None] + np.einsum("kji,jl,klm->kim", self.B, Q, self.B)  # R + B' Q B, (N+1, n, n)
        return K, np.linalg.cond(W)


class TVLQRAnalytic(_AnalyticBase):
    """Finite-horizon time-varying LQ (Eqs. 16-20) along the reference, terminal weight = stationary DARE."""

    name = "tvlqr-analytic"

    def _gains(self):
        A, B, Q, R = self.A, self.B, self.Q, self.R
        N1 = len(A)
        P = scipy.linalg.solve_discrete_are(A[-1], B[-1], Q, R)  # S of Eq. (20)
        self.P_final = P
        K = np.empty((N1, self.n, 2 * self.n))
        cond = np.empty(N1)
        for k in range(N1 - 1, -1, -1):  # Eqs. (18)-(19), backward from P(N+1) = S
            cond[k] = np.linalg.cond(R + B[k].T @ P @ B[k])
            K[k], P = riccati_step(A[k], B[k], Q, R, P)
        return K, cond


def stationary_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Infinite-horizon discrete LQ gain and cost-to-go for a time-invariant (A, B) (scipy's DARE)."""
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return K, P
