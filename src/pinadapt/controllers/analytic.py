"""Model-based siblings of the paper's controller: the perturbation model from Pinocchio instead of RLS.

``onestep-analytic``: the paper's one-step gain (Eq. 23) with A(k), B(k) from ``computeABADerivatives`` of the
nominal model at the reference (q_d(k), qd_d(k), u_n(k)), discretized over T (Euler, Eq. 6, or exact ZOH).

``tvlqr-analytic``: the finite-horizon time-varying LQ of Eqs. (16)-(20) on the same A(k), B(k), one backward
Riccati pass over the whole reference before the run (too expensive in 1982). The terminal weight S is the
stationary (DARE) solution at the final pose, so the gain at the end, and during a hold, is the stationary one.

Both precompute every gain in ``reset``: a control step is one matrix-vector product.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from .. import validation as val
from ..model import DISCRETIZATIONS, RobotModel
from .base import Controller, one_step_gain, riccati_step, state_scale


def reference_linearization(
    model: RobotModel, reference, u_n: np.ndarray, method: str = "zoh"
) -> tuple[np.ndarray, np.ndarray]:
    """Discrete A(k) (N+1, 2n, 2n) and B(k) (N+1, 2n, n) of the nominal model along the reference (SI)."""
    T = reference.period
    N1 = len(reference.t)
    n = model.nv
    A = np.empty((N1, 2 * n, 2 * n))
    B = np.empty((N1, 2 * n, n))
    cache: dict = {}
    for k in range(N1):
        key = (reference.q[k].tobytes(), reference.v[k].tobytes(), u_n[k].tobytes())
        if key not in cache:  # holds repeat the same point: linearize it once
            cache[key] = model.linearize_discrete(reference.q[k], reference.v[k], u_n[k], T, method)
        A[k], B[k] = cache[key]
    return A, B


def scale_model(A: np.ndarray, B: np.ndarray, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A, B in scaled state units x_s = S x: A_s = S A S^-1, B_s = S B (works on stacks)."""
    return A * S[:, None] / S[None, :], B * S[:, None]


class _AnalyticBase(Controller):
    def __init__(self, model: RobotModel, *, Q=0.1, R=1e-6, units: str = "si", discretization: str = "zoh"):
        super().__init__(model)
        n = self.n
        self.Q = val.weight("Q", Q, 2 * n)
        self.R = val.weight("R", R, n)
        self.units = units
        self.S = state_scale(n, units)
        self.discretization = val.choice("discretization", discretization, DISCRETIZATIONS)

    def reset(self, reference) -> None:
        super().reset(reference)
        A, B = reference_linearization(self.model, reference, self.u_n, self.discretization)
        self.A, self.B = scale_model(A, B, self.S)
        self.K = self._gains()  # (N+1, n, 2n), in controller units
        self.K_si = self.K * self.S[None, None, :]  # du = -K_si dx with dx in SI
        self._knorm = np.linalg.norm(self.K, ord=2, axis=(1, 2))

    def _gains(self) -> np.ndarray:
        raise NotImplementedError

    def compute(self, k, q, v):
        dx = self.deviation(k, q, v)
        return self.u_n[k].copy(), -self.K_si[k] @ dx

    def diagnostics(self):
        N = self.reference.steps
        return {"K_norm": self._knorm[:N].copy()}

    def settings(self):
        return {
            "controller": self.name,
            "units": self.units,
            "Q": np.diag(self.Q).tolist(),
            "R": np.diag(self.R).tolist(),
            "discretization": self.discretization,
        }


class OneStepAnalytic(_AnalyticBase):
    """The paper's one-step gain (Eq. 23) on the nominal model's analytic A(k), B(k)."""

    name = "onestep-analytic"

    def _gains(self):
        return np.array([one_step_gain(self.A[k], self.B[k], self.Q, self.R) for k in range(len(self.A))])


class TVLQRAnalytic(_AnalyticBase):
    """Finite-horizon time-varying LQ (Eqs. 16-20) along the reference, terminal weight = stationary DARE."""

    name = "tvlqr-analytic"

    def _gains(self):
        A, B, Q, R = self.A, self.B, self.Q, self.R
        N1 = len(A)
        P = scipy.linalg.solve_discrete_are(A[-1], B[-1], Q, R)  # S of Eq. (20)
        self.P_final = P
        K = np.empty((N1, self.n, 2 * self.n))
        for k in range(N1 - 1, -1, -1):  # Eqs. (18)-(19), backward
            K[k], P = riccati_step(A[k], B[k], Q, R, P)
        return K


def stationary_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Infinite-horizon discrete LQ gain and cost-to-go for a time-invariant (A, B)."""
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return K, P
