"""``adaptive-residual``: the nominal model's analytic linearization plus online identification of its residual.

The project's own controller, not the paper's. The paper identifies the whole perturbation model
x(k+1) = A x(k) + B du(k) (its Eq. 6) from scratch with RLS (Eqs. 14-15). Pinocchio gives A(k), B(k) of the
nominal model for free; what is unknown is only what the nominal model gets wrong (an unknown payload, inertia
errors). So, every sampling period k:

1. nominal torque u_n(k) = RNEA of the nominal model along the reference (the paper's Figure 2, step 3);
2. feedback du_fb(k) = -K(k) x(k), K(k) from the finite-horizon time-varying LQ (Eqs. 16-20) on the exact (ZOH)
   discretization A(k), B(k) of the nominal model along the reference; one backward Riccati pass in ``reset``,
   terminal weight the stationary (DARE) solution at the last sample, so past the motion's end (a hold) the gain is
   the stationary one (as :class:`~pinadapt.controllers.analytic.TVLQRAnalytic`);
3. residual RLS (:class:`ResidualRLS`): the one-step prediction error of the nominal model,

       y(k) = x(k+1) - A(k) x(k) - B(k) du(k)                     (2n,)  [controller units]

   is modelled as ``y = c + dB tau(k) / tau_s`` (``correction="B"``) or ``y = c`` (``correction="none"``),
   regressor phi = [1; tau / tau_s] with the applied torque tau = u_n + du normalized by tau_s, the largest
   |u_n| of each joint along the reference (so every entry of phi is O(1)); forgetting r ~ 0.99, trace guard;
4. cancellation through the input: with the corrected input matrix B_e = B + dB / tau_s and the effective bias at
   this torque, c_e = c + (dB / tau_s)(u_n + du_fb), the input du_c minimizing the cost-to-go of what is left,
   ||B_e du_c + c_e||^2 weighted by P(k+1), is

       du_c = -(B_e' P(k+1) B_e)^-1 B_e' P(k+1) c_e,

   which makes B_e du_c + c_e P(k+1)-orthogonal to range(B_e) and cancels c_e exactly when it lies in range(B_e)
   (a constant torque disturbance does: its ZOH effect is B d). Without correction this is du_c = -G(k) c with
   G(k) = (B' P B)^-1 B' P precomputed;
5. command u_n(k) + du_fb(k) + du_c(k).

Why the regressor holds the *total* torque: with a wrong inertia (payload) the true acceleration is
M_t^-1 (tau - h_t) and the nominal M_n^-1 (tau - h_n), so the residual is (B_t - B_n) tau - (B_t h_t - B_n h_n):
linear in tau with a bias that follows gravity and velocity smoothly. The part that jumps when the reference's
acceleration switches sign, (M_n - M_t) qdd_d, is carried by dB u_n(k), and u_n(k) is known in advance. A bias alone
must re-learn it after every jump, and, because the true input matrix B_t differs from B_n (by a factor 3 on joint 3
with the full payload), a bias-only loop converges at a rate set by that mismatch and the forgetting.

Everything that depends only on the reference (u_n, A, B, K, P(k+1), P(k+1) B, G, tau_s) is precomputed in
``reset``: a step is a few small matrix-vector products, one rank-one RLS update and, with the B correction, one
n x n solve.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from .. import validation as val
from ..exceptions import DivergenceError, InvalidParameterError
from ..identification import RecursiveLeastSquares
from ..model import DISCRETIZATIONS, RobotModel
from .analytic import reference_linearization, scale_model
from .base import Controller, riccati_step, state_scale

#: Residual models: ``none`` (bias c only), ``B`` (bias and a correction of B on the normalized total torque).
CORRECTIONS = ("none", "B")

#: Default LQ state weight per joint, (position, velocity), in the units of ``units`` (SI: rad^-2, (rad/s)^-2).
DEFAULT_Q = (1.0e4, 0.1)


class ResidualRLS:
    """RLS of the residual of a nominal linear model: ``y(k) = c + dB phi_u(k)``, forgetting and trace guard.

    A thin layer over :class:`~pinadapt.identification.RecursiveLeastSquares` (Eqs. 14-15 with a shared
    regressor) with zero initial parameters: Theta = [c'; dB'] of shape (1 + m, p), regressor phi = [1; phi_u].

    Parameters
    ----------
    outputs : int, p, the length of y (2n for the perturbation state).
    inputs : int, m, the length of phi_u (0: bias only).
    P0 : float or (bias, B) pair, initial covariance of the bias entry and of the m correction entries
        (dimensionless when phi_u is normalized); P(0) = diag(P0_bias, P0_B, ..., P0_B).
    forgetting : float in (0, 1], r; the memory is about 1 / (1 - r) samples.
    trace_max : float > 0, the trace guard's bound on trace(P) (default 10 trace(P0)).

    Raises
    ------
    InvalidParameterError
        For a forgetting factor outside (0, 1], a non-positive P0 or trace_max, negative sizes.
    """

    def __init__(self, outputs: int, inputs: int = 0, *, P0=1.0, forgetting: float = 0.99, trace_max=None):
        self.p = val.integer("outputs", outputs, low=1)
        self.m = val.integer("inputs", inputs, low=0)
        P0 = np.asarray(P0, dtype=float)
        if P0.ndim == 0:
            P0 = np.array([float(P0), float(P0)])
        P0 = val.vector("P0", P0, 2)
        if np.any(P0 <= 0):
            raise InvalidParameterError("P0", P0.tolist(), "initial covariances must be > 0")
        self.P0_bias, self.P0_B = float(P0[0]), float(P0[1])
        diag = np.concatenate(([self.P0_bias], np.full(self.m, self.P0_B)))
        self.forgetting = val.scalar("forgetting", forgetting, low=0.0, high=1.0, low_open=True)
        tmax = 10.0 * float(diag.sum()) if trace_max is None else val.positive("trace_max", trace_max)
        self._rls = RecursiveLeastSquares(
            np.zeros((1 + self.m, self.p)), diag, forgetting=self.forgetting, guard="trace", trace_max=tmax
        )
        self.trace_max = tmax
        self._phi = np.ones(1 + self.m)

    def reset(self) -> None:
        """Back to zero parameters and P(0)."""
        self._rls.reset()

    def regressor(self, phi_u: np.ndarray | None = None) -> np.ndarray:
        """phi = [1; phi_u], (1 + m,) (a buffer reused between calls: copy it to keep it)."""
        if self.m:
            self._phi[1:] = phi_u
        return self._phi

    def update(self, phi: np.ndarray, y: np.ndarray) -> np.ndarray:
        """One RLS step (Eqs. 14-15) with regressor ``phi`` and residual ``y``; returns the a-priori error."""
        return self._rls.update(phi, y)

    def predict(self, phi: np.ndarray) -> np.ndarray:
        """c + dB phi_u, (p,)."""
        return self._rls.predict(phi)

    @property
    def Theta(self) -> np.ndarray:
        """[c'; dB'], (1 + m, p): the estimate (a view, writable)."""
        return self._rls.Theta

    @property
    def bias(self) -> np.ndarray:
        """c, (p,) (a view)."""
        return self._rls.Theta[0]

    @property
    def correction(self) -> np.ndarray:
        """dB, (p, m) per unit of phi_u (a view; empty for a bias-only model)."""
        return self._rls.Theta[1:].T

    @property
    def P(self) -> np.ndarray:
        """The covariance, (1 + m, 1 + m)."""
        return self._rls.P

    @property
    def trace(self) -> float:
        return float(np.trace(self._rls.P))


def cancellation_gain(B: np.ndarray, P: np.ndarray) -> np.ndarray:
    """G = (B' P B)^-1 B' P, (n, 2n): du_c = -G c minimizes (B du + c)' P (B du + c).

    The residual B du_c + c is then P-orthogonal to range(B): B' P (B du_c + c) = 0.
    """
    PB = P @ B
    return np.linalg.solve(B.T @ PB, PB.T)


def cancelling_input(B: np.ndarray, P: np.ndarray, c: np.ndarray) -> np.ndarray:
    """du_c = -(B' P B)^-1 B' P c, the input that cancels the bias c in the cost-to-go metric P, (n,)."""
    return -cancellation_gain(B, P) @ c


class AdaptiveResidual(Controller):
    """TV-LQ on the nominal model's analytic ZOH linearization, plus an RLS-identified residual cancelled at the input.

    Parameters
    ----------
    model : RobotModel, the nominal model.
    Q : LQ state weight (2n, 2n), (2n,) or float; default diag(1e4 I, 0.1 I) in SI (rad^-2, (rad/s)^-2):
        a position error of 0.01 rad costs as much as a torque of 1000 N m (a stiff, near-deadbeat loop at
        T = 5-10 ms; the weights are per sample, so the continuous-time bandwidth is set by Q / R, not T).
    R : LQ input weight (n, n), (n,) or float [(N m)^-2] (default 1e-6, the paper's).
    units : ``si`` or ``deg``, units of the state x seen by the LQ and the RLS.
    discretization : ``zoh`` (exact, default) or ``euler`` (the paper's Eq. 6).
    forgetting : RLS forgetting factor r in (0, 1] (default 0.99, a memory of about 100 samples).
    correction : ``B`` (default: bias and a correction of B on the normalized torque) or ``none`` (bias only).
    P0 : initial RLS covariance, a float or a (bias, B) pair. Default: (1, 1e3) with the B correction (the first
        residual is mostly read as an input-gain error, which is what an unknown payload mostly is), 1e3 for a
        bias alone (the first residual taken almost at face value).
    trace_max : bound of the RLS trace guard (default 10 trace(P0)).
    tau_scale : (n,) torque normalization [N m] of the regressor (default: max_k |u_n(k)| per joint, from the
        reference; joints that need no torque get 1e-3 of the largest).
    cancel : apply the cancellation (default True; False keeps the identification running for comparison).

    Diagnostics (leading axis N): ``c_hat`` (N, 2n) the identified bias c in SI (rad, rad/s per sample);
    ``c_effective`` (N, 2n) the bias of the du-linear model at the current torque, c + dB (u_n + du_fb), in SI;
    ``trace_P`` (N,) trace of the RLS covariance; ``tau_comp`` (N, n) the cancelling torque du_c [N m];
    ``dB_norm`` (N,) spectral norm of the B correction (controller units per N m);
    ``prediction_error`` (N,) norm of the a-priori residual error (controller units); ``K_norm`` (N,) |K S|.
    """

    name = "adaptive-residual"

    def __init__(
        self,
        model: RobotModel,
        *,
        Q=None,
        R=1e-6,
        units: str = "si",
        discretization: str = "zoh",
        forgetting: float = 0.99,
        correction: str = "B",
        P0=None,
        trace_max: float | None = None,
        tau_scale=None,
        cancel: bool = True,
    ):
        super().__init__(model)
        n = self.n
        if Q is None:
            Q = np.concatenate((np.full(n, DEFAULT_Q[0]), np.full(n, DEFAULT_Q[1])))
        self.Q = val.weight("Q", Q, 2 * n)
        self.R = val.weight("R", R, n)
        self.S = state_scale(n, units)  # (2n,) SI -> controller units
        self.units = units
        self.discretization = val.choice("discretization", discretization, DISCRETIZATIONS)
        self.correction = val.choice("correction", correction, CORRECTIONS)
        self.cancel = bool(cancel)
        self._tau_scale = None
        if tau_scale is not None:
            ts = val.vector("tau_scale", tau_scale, n)
            if np.any(ts <= 0):
                raise InvalidParameterError("tau_scale", tau_scale, "torque scales must be > 0 [N m]")
            self._tau_scale = ts
        m = n if self.correction == "B" else 0
        if P0 is None:
            P0 = (1.0, 1.0e3) if m else 1.0e3
        self.rls = ResidualRLS(2 * n, m, P0=P0, forgetting=forgetting, trace_max=trace_max)

    # ------------------------------------------------------------------ reference-only precomputation
    def reset(self, reference) -> None:
        super().reset(reference)  # u_n (N+1, n) [N m]
        n = self.n
        A, B = reference_linearization(self.model, reference, self.u_n, self.discretization)
        self.A, self.B = scale_model(A, B, self.S)  # (N+1, 2n, 2n), (N+1, 2n, n), controller units
        N1 = len(self.A)
        Q, R = self.Q, self.R
        P = scipy.linalg.solve_discrete_are(self.A[-1], self.B[-1], Q, R)  # S of Eq. (20)
        self.K = np.empty((N1, n, 2 * n))
        self.P_next = np.empty((N1, 2 * n, 2 * n))  # P(k+1): the cost-to-go after step k
        for k in range(N1 - 1, -1, -1):  # Eqs. (18)-(19), backward
            self.P_next[k] = P
            self.K[k], P = riccati_step(self.A[k], self.B[k], Q, R, P)
        self.PB = self.P_next @ self.B  # (N+1, 2n, n)
        self.G = np.linalg.solve(np.swapaxes(self.B, 1, 2) @ self.PB, np.swapaxes(self.PB, 1, 2))  # (N+1, n, 2n)
        self.K_si = self.K * self.S[None, None, :]  # du_fb = -K_si dx with dx in SI
        if self._tau_scale is not None:
            self.tau_s = self._tau_scale.copy()
        else:
            peak = np.abs(self.u_n).max(axis=0)
            floor = 1e-3 * peak.max() if peak.max() > 0 else 1.0
            self.tau_s = np.maximum(peak, floor)  # (n,) [N m]
        self.rls.reset()
        N = reference.steps
        self._x_prev = None
        self._du_prev = np.zeros(n)
        self._tau_prev = np.zeros(n)
        self._c = np.full((N, 2 * n), np.nan)
        self._c_eff = np.full((N, 2 * n), np.nan)
        self._trace = np.full(N, np.nan)
        self._comp = np.full((N, n), np.nan)
        self._dB = np.full((N, 2 * n, n), np.nan) if self.rls.m else None  # dB per N m, controller units
        self._pred = np.full((N, 2 * n), np.nan)
        self._knorm = np.linalg.norm(self.K_si[:N], ord=2, axis=(1, 2))

    # ------------------------------------------------------------------ one step
    def compute(self, k, q, v):
        x = self.S * self.deviation(k, q, v)  # (2n,) controller units
        rls = self.rls
        if self._x_prev is not None:  # residual of the nominal one-step prediction, then Eqs. (14)-(15)
            y = x - self.A[k - 1] @ self._x_prev - self.B[k - 1] @ self._du_prev  # (2n,)
            phi = rls.regressor(self._tau_prev / self.tau_s)
            self._pred[k] = rls.update(phi, y)
        du_fb = -self.K[k] @ x  # Eq. (17) [N m]
        c = rls.bias  # (2n,)
        if rls.m:
            dB = rls.correction / self.tau_s  # (2n, n) per N m
            c_eff = c + dB @ (self.u_n[k] + du_fb)  # bias of the du-linear model at this torque
            if self.cancel:
                PB_e = self.PB[k] + self.P_next[k] @ dB  # P(k+1) B_e
                W = (self.B[k] + dB).T @ PB_e  # B_e' P B_e, (n, n)
                du_c = -np.linalg.solve(W, PB_e.T @ c_eff)
            else:
                du_c = np.zeros(self.n)
            self._dB[k] = dB
        else:
            c_eff = c
            du_c = -self.G[k] @ c if self.cancel else np.zeros(self.n)
        du = du_fb + du_c
        if not np.all(np.isfinite(du)):
            raise DivergenceError(k, f"non-finite residual compensation (trace(P) = {rls.trace:.3g})")
        self._x_prev = x
        self._c[k] = c / self.S
        self._c_eff[k] = c_eff / self.S
        self._trace[k] = rls.trace
        self._comp[k] = du_c
        return self.u_n[k].copy(), du

    def observe(self, k, tau):
        self._tau_prev = np.asarray(tau, dtype=float).copy()  # applied (after saturation) [N m]
        self._du_prev = self._tau_prev - self.u_n[k]

    def diagnostics(self):
        N = self.reference.steps
        return {
            "c_hat": self._c,
            "c_effective": self._c_eff,
            "trace_P": self._trace,
            "tau_comp": self._comp,
            "dB_norm": self._dB_norm(N),
            "prediction_error": np.linalg.norm(self._pred, axis=1),
            "K_norm": self._knorm,
        }

    def _dB_norm(self, N: int) -> np.ndarray:
        if self._dB is None:
            return np.zeros(N)
        out = np.full(N, np.nan)
        ok = np.all(np.isfinite(self._dB), axis=(1, 2))
        out[ok] = np.linalg.norm(self._dB[ok], ord=2, axis=(1, 2))
        return out

    def settings(self):
        return {
            "controller": self.name,
            "units": self.units,
            "Q": np.diag(self.Q).tolist(),
            "R": np.diag(self.R).tolist(),
            "discretization": self.discretization,
            "forgetting": self.rls.forgetting,
            "correction": self.correction,
            "P0": [self.rls.P0_bias, self.rls.P0_B],
            "trace_max": self.rls.trace_max,
            "tau_scale": None if self._tau_scale is None else self._tau_scale.tolist(),
            "cancel": self.cancel,
        }


__all__ = ["CORRECTIONS", "AdaptiveResidual", "ResidualRLS", "cancellation_gain", "cancelling_input"]
