"""The paper's adaptive controller: RLS-identified perturbation model and one-step optimal gain.

Each sampling period (the paper's Figure 2):

3. nominal torque u_n(k) = RNEA of the nominal model along the reference;
4. applied torque u_a(k) = u_n(k) + du(k);
7. perturbation state x(k+1) = [q(k+1) - q_d(k+1); qd(k+1) - qd_d(k+1)] (in ``units``);
8. RLS update of A, B (Eqs. 14-15) with x(k+1), x(k) and du(k) (the torque actually applied, minus u_n);
9. gain K = (R + B' Q B)^-1 B' Q A (Eq. 23) and du(k+1) = -K x(k+1) (Eq. 22).
"""

from __future__ import annotations

import numpy as np

from .. import validation as val
from ..exceptions import DivergenceError
from ..identification import perturbation_rls, split_AB
from ..model import RobotModel
from .base import Controller, one_step_gain, state_scale


class PaperAdaptive(Controller):
    """Lee & Chung's adaptive perturbation controller.

    Parameters
    ----------
    model : RobotModel, nominal model (gives only the nominal torques).
    Q : (2n, 2n), (2n,) or float, state weight of Eq. (21) (paper: 0.1 I).
    R : (n, n), (n,) or float, input weight (paper: 1e-6 I).
    P0 : float, initial RLS covariance scale (paper: 1500 -> 1500 I, 3n x 3n).
    forgetting : float in (0, 1], the paper's r (0.95).
    A0 : float, initial A = A0 I (paper 0.5); B(0) = [0; I].
    units : ``si`` (rad, rad/s; the literal reading) or ``deg`` (the state in degrees).
    guard : RLS covariance guard, ``none`` (paper), ``trace`` or ``eig``.
    trace_max : bound of the guard (default trace(P0)).
    """

    name = "adaptive"

    def __init__(
        self,
        model: RobotModel,
        *,
        Q=0.1,
        R=1e-6,
        P0: float = 1500.0,
        forgetting: float = 0.95,
        A0: float = 0.5,
        units: str = "si",
        guard: str = "none",
        trace_max: float | None = None,
    ):
        super().__init__(model)
        n = self.n
        self.Q = val.weight("Q", Q, 2 * n)
        self.R = val.weight("R", R, n)
        self.P0 = val.positive("P0", P0)
        self.A0 = val.scalar("A0", A0)
        self.units = units
        self.S = state_scale(n, units)  # (2n,) SI -> controller units
        self.rls = perturbation_rls(n, A0=self.A0, P0=self.P0, forgetting=forgetting, guard=guard, trace_max=trace_max)

    def reset(self, reference) -> None:
        super().reset(reference)
        self.rls.reset()
        N, n = reference.steps, self.n
        self._x_prev = None
        self._u_prev = np.zeros(n)
        self._trace = np.full(N, np.nan)
        self._cond = np.full(N, np.nan)
        self._knorm = np.full(N, np.nan)
        self._A = np.full((N, 2 * n, 2 * n), np.nan)
        self._B = np.full((N, 2 * n, n), np.nan)
        self._pred_err = np.full(N, np.nan)

    def compute(self, k, q, v):
        x = self.S * self.deviation(k, q, v)  # Step 7, Eq. (7): y(k) = x(k)
        rls = self.rls
        if self._x_prev is not None:  # Step 8: identify with x(k), x(k-1), du(k-1)
            phi = np.concatenate((self._x_prev, self._u_prev))  # Eq. (11)
            err = rls.update(phi, x)  # Eqs. (14)-(15)
            self._pred_err[k] = float(np.linalg.norm(err))
        A, B = split_AB(rls.Theta, self.n)
        # Step 9: one-step optimal gain, Eq. (23), and the variational torque, Eq. (22).
        QB = self.Q @ B
        W = self.R + B.T @ QB
        K = np.linalg.solve(W, QB.T @ A)
        du = -K @ x
        if not np.all(np.isfinite(du)):
            raise DivergenceError(k, f"non-finite variational torque (trace(P) = {np.trace(rls.P):.3g})")
        self._x_prev = x
        self._trace[k] = np.trace(rls.P)
        self._cond[k] = np.linalg.cond(W)
        self._knorm[k] = np.linalg.norm(K, 2)
        self._A[k] = A
        self._B[k] = B
        return self.u_n[k].copy(), du

    def observe(self, k, tau):
        self._u_prev = tau - self.u_n[k]  # du(k) as applied, after saturation

    def diagnostics(self):
        return {
            "trace_P": self._trace,
            "cond_W": self._cond,
            "K_norm": self._knorm,
            "A_hat": self._A,
            "B_hat": self._B,
            "prediction_error": self._pred_err,
        }

    def settings(self):
        return {
            "controller": self.name,
            "units": self.units,
            "Q": np.diag(self.Q).tolist(),
            "R": np.diag(self.R).tolist(),
            "P0": self.P0,
            "forgetting": self.rls.r,
            "A0": self.A0,
            "guard": self.rls.guard,
            "trace_max": self.rls.trace_max,
        }


__all__ = ["PaperAdaptive", "one_step_gain"]
