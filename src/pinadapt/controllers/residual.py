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

Everything that depends only on the reference (u_n, A, B, K, P(k+1), P(k+1) B, G, tau_s and the stacked forms
below) is precomputed in ``reset``. A step is then about 35 numpy calls on arrays of at most 10 x 4, all of them
small enough that the call, not the arithmetic, is the cost (0.3 us each here), so the step is written to need
few of them:

- x(k), x(k-1) and du(k-1) sit side by side in one buffer xz, so the residual is one product
  y(k-1) = [I -A(k-1) -B(k-1)] xz;
- the RLS state is one array [Theta'; P]: one product gives [Theta' phi; P phi], one rank-one correction updates
  both (Eqs. 14-15 in square-root form, see :meth:`ResidualRLS._update`);
- E = [B_e -c_e] comes from one product [c dB] Phi (Phi holds 1 / tau_s and the torque u_n + du_fb), and
  E' P(k+1) E holds both B_e' P B_e and B_e' P c_e, so du_c is one product pair and one n x n solve (numpy's gesv
  kernel, without np.linalg.solve's 3 us of wrapper);
- the diagnostics are copies of [Theta'; P], E, the RLS's [Theta' phi - y; P phi] and du_c per step;
  :meth:`AdaptiveResidual.diagnostics` derives c_hat, dB, trace(P) and the norms from them after the run.

Measured (PUMA, T = 1 ms, 2.3 kg, 2 shared cores, one BLAS thread; ``pinadapt bench --robots puma3
--controllers adaptive-residual``): a median step of about 13 us with the B correction and 8 us bias only, against
45 us and 28 us for the first version. The numbers are that version's up to rounding: replayed runs agree to
1e-12 of the largest torque, except for the weakly excited ones (no payload, T = 1 ms) where the identified c and
dB differ by up to 4e-11 of their size and the torques by 8e-12, which is how much that version itself moves when
its input torques change by one ulp.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from .. import validation as val
from ..exceptions import DivergenceError, InvalidParameterError
from ..model import DISCRETIZATIONS, RobotModel
from .analytic import reference_linearization, scale_model
from .base import Controller, riccati_step, state_scale

#: numpy's own LAPACK gesv kernel behind np.linalg.solve, for one right-hand side, without the wrapper's checks
#: and error state: 3.7 us -> 0.7 us on a 3 x 3 system, the same numbers. A singular matrix gives NaN (and
#: numpy's RuntimeWarning) instead of LinAlgError; the step then calls np.linalg.solve, which raises as before.
_solve1 = getattr(getattr(np.linalg, "_umath_linalg", None), "solve1", np.linalg.solve)

#: Residual models: ``none`` (bias c only), ``B`` (bias and a correction of B on the normalized total torque).
CORRECTIONS = ("none", "B")

#: Priors of the residual: ``none`` (the generic residual RLS alone) or ``payload-mass`` (an unknown point mass at a
#: known frame, one physical parameter identified first, see :class:`AdaptiveResidual`).
PRIORS = ("none", "payload-mass")

#: Largest |tau_j / tau_s_j| a sample enters the residual RLS with: a sample beyond it (a torque of more than ten
#: times the reference's largest, e.g. a loop whose arm is held while it reports the command as applied) has its
#: regressor and residual both divided by |phi_u|_inf / PHI_MAX, which keeps phi' P phi bounded and P positive
#: definite (the same equation, weighted less). Runs within it are unchanged.
PHI_MAX = 10.0

#: Default LQ state weight per joint, (position, velocity), in the units of ``units`` (SI: rad^-2, (rad/s)^-2).
DEFAULT_Q = (1.0e4, 0.1)


class ResidualRLS:
    """RLS of the residual of a nominal linear model: ``y(k) = c + dB phi_u(k)``, forgetting and trace guard.

    Eqs. (14)-(15) with a shared regressor (the algorithm of :class:`~pinadapt.identification.RecursiveLeastSquares`
    with ``guard="trace"``, equal to rounding) and zero initial parameters: Theta = [c'; dB'] of shape (1 + m, p),
    regressor phi = [1; phi_u]. Written for a small regressor updated every sampling period: the estimate and the
    covariance are stacked in one array [Theta'; P] of shape (p + 1 + m, 1 + m), so that one product gives
    [Theta' phi; P phi] and one rank-one correction updates both (Eq. 14 and the numerator of Eq. 15), in place.

    Parameters
    ----------
    outputs : int, p, the length of y (2n for the perturbation state).
    inputs : int, m, the length of phi_u (0: bias only).
    P0 : float or (bias, B) pair, initial covariance of the bias entry and of the m correction entries
        (dimensionless when phi_u is normalized); P(0) = diag(P0_bias, P0_B, ..., P0_B).
    forgetting : float in (0, 1], r; the memory is about 1 / (1 - r) samples.
    trace_max : float > 0, the trace guard's bound on trace(P) (default 10 trace(P0)): after Eq. (15), if
        trace(P) > trace_max, P is scaled by trace_max / trace(P).

    Attributes
    ----------
    updates : number of updates since the last reset; guard_count : how many of them the guard scaled P.

    Raises
    ------
    InvalidParameterError
        For a forgetting factor outside (0, 1], a non-positive P0 or trace_max, negative sizes.
    """

    def __init__(self, outputs: int, inputs: int = 0, *, P0=1.0, forgetting: float = 0.99, trace_max=None):
        self.p = p = val.integer("outputs", outputs, low=1)
        self.m = m = val.integer("inputs", inputs, low=0)
        P0 = np.asarray(P0, dtype=float)
        if P0.ndim == 0:
            P0 = np.array([float(P0), float(P0)])
        P0 = val.vector("P0", P0, 2)
        if np.any(P0 <= 0):
            raise InvalidParameterError("P0", P0.tolist(), "initial covariances must be > 0")
        self.P0_bias, self.P0_B = float(P0[0]), float(P0[1])
        diag = np.concatenate(([self.P0_bias], np.full(m, self.P0_B)))
        self._P0 = val.weight("P0", diag, 1 + m)  # (1 + m, 1 + m)
        self.forgetting = val.scalar("forgetting", forgetting, low=0.0, high=1.0, low_open=True)
        self.trace_max = 10.0 * float(diag.sum()) if trace_max is None else val.positive("trace_max", trace_max)
        d = 1 + m
        self._inv_r = 1.0 / self.forgetting
        # The state: TP = [Theta'; P], (p + d, d); every name below is a view into it, updated in place.
        self._TP = np.zeros((p + d, d))
        self._ThetaT, self._P = self._TP[:p], self._TP[p:]  # Theta' = [c dB], (p, d); P, (d, d)
        self._c = self._TP[:p, 0]  # c, (p,)
        self._DT = self._TP[:p, 1:]  # dB per unit of phi_u, (p, m)
        self._Pdiag = self._TP.reshape(-1)[p * d :: d + 1]  # the diagonal of P, (d,)
        # v = [0 (p); phi (d)]: w . v = phi' P phi, and NaN if the a-priori error in w[:p] is not finite.
        self._v = np.zeros(p + d)
        self._phi = self._v[p:]
        self._phi_u = self._phi[1:]
        self._w = np.full(p + d, np.nan)  # [Theta' phi - y; P phi] of the last update, see _update
        self.reset()

    def reset(self) -> None:
        """Back to zero parameters, P(0) and the regressor [1; 0]."""
        self._ThetaT[:] = 0.0
        self._P[:] = self._P0
        self._phi[0], self._phi_u[:] = 1.0, 0.0
        self.updates = 0
        self.guard_count = 0

    def regressor(self, phi_u: np.ndarray | None = None) -> np.ndarray:
        """phi = [1; phi_u], (1 + m,) (a buffer reused between calls: copy it to keep it)."""
        self._phi[0] = 1.0
        if self.m:
            self._phi_u[:] = phi_u
        return self._phi

    def update(self, phi: np.ndarray, y: np.ndarray) -> np.ndarray:
        """One RLS step (Eqs. 14-15) with regressor ``phi`` and residual ``y``; returns the a-priori error.

        Returns
        -------
        (p,) y - Theta' phi, with Theta before the update (a new array).

        Raises
        ------
        DivergenceError
            (step = the number of this update) when phi' P phi + r is not positive and finite (P has lost positive
            definiteness or overflowed) or the a-priori error is not finite (a non-finite y or Theta).
        """
        if phi is not self._phi:
            self._phi[:] = phi
        self._update(np.asarray(y, dtype=float))
        return -self._w[: self.p]  # y - Theta' phi

    def _update(self, y: np.ndarray) -> None:
        """Eqs. (14)-(15) with the regressor already in ``self._phi``; leaves [Theta' phi - y; P phi] in ``_w``.

        With s = sqrt(phi' P phi + r) and h = P phi / s, the gain of Eq. (14) is g = h / s and Eq. (15)'s
        correction g phi' P = h h'. So one outer product [(Theta' phi - y) / s; h] h' corrects both blocks of
        [Theta'; P], and its P block h h' is exactly symmetric: P stays symmetric without a symmetrization.
        """
        p, TP = self.p, self._TP
        self._w = w = TP.dot(self._phi)  # [Theta' phi; P phi], (p + d,)
        w[:p] -= y  # err = phi' theta_l - y_l for every output l
        denom = self._v.dot(w) + self.forgetting  # phi' P phi + r (+ 0 * err: NaN if err is not finite)
        if not (denom > 0.0 and math.isfinite(denom)):  # also catches NaN
            raise self._divergence(denom, w)
        ws = w / math.sqrt(denom)  # [err / s; h], (p + d,)
        # Eq. (14): Theta' - err g'; Eq. (15): P - h h'. The outer product [err / s; h] h' as a (p+d, 1) (1, d)
        # matrix product, which is faster than a broadcast multiply.
        TP -= ws[:, None].dot(ws[None, p:])
        P = self._P
        P *= self._inv_r  # Eq. (15): / r
        self.updates += 1
        tr = sum(self._Pdiag.tolist())  # trace(P), summed in np.trace's order
        if tr > self.trace_max:  # the trace guard
            P *= self.trace_max / tr
            self.guard_count += 1

    def _divergence(self, denom, w) -> DivergenceError:
        self.updates += 1
        p = self.p
        if np.all(np.isfinite(w[p:])) and not np.all(np.isfinite(w[:p])):
            what = "a-priori error is not finite (a non-finite residual y or estimate Theta)"
        else:
            what = "covariance " + ("lost positive definiteness" if np.isfinite(denom) else "overflowed")
        return DivergenceError(
            self.updates,
            f"RLS {what} (phi' P phi + r = {denom:.3g}, trace(P) = {np.trace(self._P):.3g}, "
            f"forgetting {self.forgetting:g}, guard 'trace')",
        )

    def predict(self, phi: np.ndarray) -> np.ndarray:
        """c + dB phi_u, (p,)."""
        return self._ThetaT @ phi

    @property
    def Theta(self) -> np.ndarray:
        """[c'; dB'], (1 + m, p): the estimate (a view, writable)."""
        return self._ThetaT.T

    @property
    def bias(self) -> np.ndarray:
        """c, (p,) (a view)."""
        return self._c

    @property
    def correction(self) -> np.ndarray:
        """dB, (p, m) per unit of phi_u (a view; empty for a bias-only model)."""
        return self._DT

    @property
    def P(self) -> np.ndarray:
        """The covariance, (1 + m, 1 + m) (a view, updated in place)."""
        return self._P

    @property
    def trace(self) -> float:
        return float(np.trace(self._P))


def cancellation_gain(B: np.ndarray, P: np.ndarray) -> np.ndarray:
    """G = (B' P B)^-1 B' P, (n, 2n): du_c = -G c minimizes (B du + c)' P (B du + c).

    The residual B du_c + c is then P-orthogonal to range(B): B' P (B du_c + c) = 0.
    """
    PB = P @ B
    return np.linalg.solve(B.T @ PB, PB.T)


def cancelling_input(B: np.ndarray, P: np.ndarray, c: np.ndarray) -> np.ndarray:
    """du_c = -(B' P B)^-1 B' P c, the input that cancels the bias c in the cost-to-go metric P, (n,)."""
    return -cancellation_gain(B, P) @ c


def payload_regressor(model: RobotModel, reference, frame: str | None = None, offset=(0.0, 0.0, 0.0)):
    """Torque and inertia of a unit point mass along the reference: tau = Y_p m, dM = M_p m, exact in m.

    A point mass m at ``offset`` in ``frame`` adds m (1, c, c c') to the 10 inertial parameters pi of the body
    carrying it, and the joint torque is linear in them (tau = Y(q, qd, qdd) pi, Pinocchio's
    ``computeJointTorqueRegressor``). So RNEA of the model with 1 kg there, minus RNEA of the model, is the payload
    column Y_p(q, qd, qdd) [N m / kg], and likewise for the mass matrix.

    Returns
    -------
    Y_p : (N+1, n) [N m / kg] at (q_d(k), qd_d(k), qdd_d(k)); M_p : (N+1, n, n) [kg m^2 / kg] at q_d(k).
    """
    one = model.with_payload(1.0, frame, offset)
    Y_p = np.array(
        [one.rnea(q, v, a) - model.rnea(q, v, a) for q, v, a in zip(reference.q, reference.v, reference.a, strict=True)]
    )
    M_p = np.array([one.mass_matrix(q) - model.mass_matrix(q) for q in reference.q])
    return Y_p, M_p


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
    prior : ``none`` (default) or ``payload-mass``: before the generic residual RLS, identify the mass m of an unknown
        point payload at ``payload_frame`` / ``payload_offset`` (a structural prior: where it sits is assumed known,
        how heavy is not) and feed it forward; see below.
    payload_frame, payload_offset : where the prior's payload sits (default: the model's payload frame, offset 0).
    P0_mass : initial variance of m_hat [kg^2] (default 1e3: the first residual taken at face value).

    With ``prior="payload-mass"``, a payload m changes the torque by m Y_p(q, qd, qdd) and the inertia by m M_p(q)
    (:func:`payload_regressor`, exact). The nominal model's one-step error is then y(k) ~ -B(k) Y_p(k) m, where Y_p
    is taken at the *measured* mean acceleration of the sample, a(k) = (qd(k+1) - qd(k)) / T:
    Y_p(k) ~ Y_p(q_d, qd_d, qdd_d) + M_p (a(k) - qdd_d(k)). Mapped to torque by the cancellation gain
    (G B = I), z(k) = -G(k) y(k) ~ Y_p(k) m, normalized by tau_s, gives a scalar RLS with forgetting r (Eqs. 14-15
    with one parameter and n outputs). One sample fixes m (two different torques are needed to tell a bias from an
    input-gain error; one mass explains both). Then

        tau(k) = u_n(k) + m_hat Y_p(q_d(k), qd_d(k), qdd_d(k)) + (I + m_hat M_p M_n^-1)(du_fb + du_c),

    the payload's torque along the reference fed forward and the LQ's action scaled from the nominal to the loaded
    inertia (computed torque's D(q), here M_n + m_hat M_p), while the generic residual RLS identifies what m_hat Y_p
    does not explain (the inertia errors), from y(k) + B(k) Y_p(k) m_hat.

    Diagnostics (leading axis N): ``c_hat`` (N, 2n) the identified bias c in SI (rad, rad/s per sample);
    ``c_effective`` (N, 2n) the bias of the du-linear model at the current torque, c + dB (u_n + du_fb), in SI;
    ``trace_P`` (N,) trace of the RLS covariance; ``tau_comp`` (N, n) the cancelling torque du_c [N m];
    ``dB_norm`` (N,) spectral norm of the B correction (controller units per N m);
    ``prediction_error`` (N,) norm of the a-priori residual error (controller units); ``K_norm`` (N,) |K S|;
    with ``prior="payload-mass"`` also ``m_hat`` (N,) [kg], the payload mass used at step k.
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
        prior: str = "none",
        payload_frame: str | None = None,
        payload_offset=(0.0, 0.0, 0.0),
        P0_mass: float = 1.0e3,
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
        self.prior = val.choice("prior", prior, PRIORS)
        self.payload_frame = payload_frame or model.payload_frame
        self.payload_offset = tuple(float(o) for o in val.vector("payload offset", payload_offset, 3))
        self.P0_mass = val.positive("P0_mass", P0_mass)
        if self.prior == "payload-mass":
            model.with_payload(1.0, self.payload_frame, self.payload_offset)  # an unknown or fixed frame raises here

    # ------------------------------------------------------------------ reference-only precomputation
    def reset(self, reference) -> None:
        super().reset(reference)  # u_n (N+1, n) [N m]
        n, p = self.n, 2 * self.n
        A, B = reference_linearization(self.model, reference, self.u_n, self.discretization)
        self.A, self.B = scale_model(A, B, self.S)  # (N+1, 2n, 2n), (N+1, 2n, n), controller units
        N1 = len(self.A)
        Q, R = self.Q, self.R
        P = scipy.linalg.solve_discrete_are(self.A[-1], self.B[-1], Q, R)  # S of Eq. (20)
        self.K = np.empty((N1, n, p))
        self.P_next = np.empty((N1, p, p))  # P(k+1): the cost-to-go after step k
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
        self._nu = 1.0  # the divisor of the last regressor (PHI_MAX)
        self.singular_steps = 0  # steps whose cancellation fell back to the nominal B (singular B_e' P B_e)
        # For the step, what it needs at sample k, as lists of per-k arrays (indexing a list is 6 times cheaper
        # than indexing an array); negation is exact.
        eye = np.broadcast_to(np.eye(p), self.A.shape)
        self._IAB = list(np.concatenate((eye, -self.A, -self.B), axis=2))  # [I -A(k) -B(k)], (2n, 5n)
        self._minus_K = list(-self.K)  # (n, 2n)
        self._minus_G = list(-self.G)  # (n, 2n)
        self._B0 = list(np.concatenate((self.B, np.zeros((N1, p, 1))), axis=2))  # [B(k) 0], (2n, n+1)
        self._P_next = list(self.P_next)  # (2n, 2n)
        self._u_n = list(self.u_n)  # (n,)
        self._minus_tau_s = -self.tau_s
        self._q_ref, self._v_ref = reference.q, reference.v
        if self._same_space:
            self._x_ref = list(np.concatenate((reference.q, reference.v), axis=1))  # [q_d(k); v_d(k)], (2n,)
        self._scaled = bool(np.any(self.S != 1.0))
        # xz = [x(k); x(k-1); du(k-1)], (5n,): the residual y(k-1) is [I -A(k-1) -B(k-1)] xz.
        self._xz = np.zeros(2 * p + n)
        self._x, self._x_q, self._x_v = self._xz[:p], self._xz[:n], self._xz[n:p]
        self._xz_prev, self._du_prev = self._xz[p : 2 * p], self._xz[2 * p :]
        self._x_prev = None  # x(k-1) once there is one (then the view _xz_prev)
        # Phi, (n+1, n+1), with [c dB] Phi + [B 0] = [B_e -c_e]: rows [0 ... 0 -1] and [diag(1/tau_s) -u/tau_s].
        # (Stored as Phi', so that the column that changes every step is a contiguous row.)
        self._Phi_T = np.zeros((n + 1, n + 1))
        self._Phi_T[n, 0] = -1.0
        self._Phi_T[:n, 1:] = np.diag(1.0 / self.tau_s)
        self._Phi_u = self._Phi_T[n, 1:]
        self._zero = np.zeros(n)
        # Per-step records (diagnostics() derives c_hat, dB and trace(P) from [Theta'; P] after each update).
        N, d = reference.steps, 1 + self.rls.m
        self._TP_log = np.full((N, p + d, d), np.nan)  # [Theta'; P] after step k's update
        self._w_log = np.full((N, p + d), np.nan)  # [Theta' phi - y; P phi] of step k's update
        self._E_log = np.full((N, p, n + 1), np.nan)  # [B_e -c_e] (B correction only)
        self._comp = np.full((N, n), np.nan)
        self._knorm = np.linalg.norm(self.K_si[:N], ord=2, axis=(1, 2))
        self._mass = self.prior == "payload-mass"
        if self._mass:
            Y_p, M_p = payload_regressor(self.model, reference, self.payload_frame, self.payload_offset)
            M_n = np.array([self.model.mass_matrix(q) for q in reference.q])  # (N+1, n, n)
            # W = M_p M_n^-1: du at the nominal inertia -> at M_n + m M_p (M symmetric: W' = M_n^-1 M_p)
            W = np.swapaxes(np.linalg.solve(M_n, M_p), 1, 2)
            self._Y_p, self._M_p, self._W = list(Y_p), list(M_p), list(W)
            # For _update_mass, with the regressor h = diag(1/tau_s) Y_p at the measured acceleration:
            # h(k) = h_0(k) + H_v(k) (qd(k+1) - qd(k)), h_0 = (Y_p - M_p qdd_d) / tau_s, H_v = M_p / (T tau_s)
            inv_ts = 1.0 / self.tau_s
            T = reference.period
            self._h_d = list(Y_p * inv_ts)  # h at the reference acceleration, (n,) per kg
            self._h_0 = list((Y_p - np.einsum("kij,kj->ki", M_p, reference.a)) * inv_ts)  # (n,) per kg
            self._H_v = list(M_p * (inv_ts[None, :, None] / T))  # (n, n) [kg m^2 s^-1 / (kg N m)]
            self._BY_p = list(np.einsum("kij,kj->ki", self.B, Y_p))  # B(k) Y_p(k), (2n,) per kg
            self._B_ts = list(self.B * self.tau_s[None, None, :])  # B(k) diag(tau_s), (2n, n)
            self._G_s = list(self.G * inv_ts[None, :, None])  # diag(1/tau_s) G(k), (n, 2n)
            self._r_mass = self.rls.forgetting
            self.m_hat, self.P_mass = 0.0, self.P0_mass
            self._v_prev = np.zeros(n)
            self._m_log = np.full(N, np.nan)

    def replan(self, reference) -> None:
        """A new reference, keeping the residual estimate [c dB], its covariance P and the payload mass m_hat.

        The torque scales tau_s are kept too (dB is identified per unit of tau / tau_s): the new reference's own
        largest torques would change what the kept dB means.
        """
        rls = self.rls
        kept = (rls._TP.copy(), rls.updates, rls.guard_count)
        mass = (self.m_hat, self.P_mass) if getattr(self, "_mass", False) else None
        own, self._tau_scale = self._tau_scale, getattr(self, "tau_s", self._tau_scale)
        try:
            self.reset(reference)
        finally:
            self._tau_scale = own
        rls._TP[...] = kept[0]
        rls.updates, rls.guard_count = kept[1], kept[2]
        if mass is not None and self._mass:
            self.m_hat, self.P_mass = mass

    # ------------------------------------------------------------------ one step
    def compute(self, k, q, v):
        x, u_n = self._x, self._u_n[k]  # x(k) = S [q (-) q_d(k); v - v_d(k)], (2n,) controller units
        if self._same_space:
            self._x_q[:] = q
            self._x_v[:] = v
            x -= self._x_ref[k]
        else:
            self._x_q[:] = self.model.difference(self._q_ref[k], q)
            np.subtract(v, self._v_ref[k], out=self._x_v)
        if self._scaled:
            x *= self.S
        rls = self.rls
        if self._x_prev is not None:
            # y = x(k) - A(k-1) x(k-1) - B(k-1) du(k-1) (2n,), then Eqs. (14)-(15) with phi from observe()
            y = self._IAB[k - 1].dot(self._xz)
            if self._mass:
                y = self._update_mass(k - 1, y, v)
            if self._nu != 1.0:
                y = y / self._nu  # the regressor was divided by nu in observe()
            rls._update(y)
            self._w_log[k] = rls._w
        if self._mass:
            self._v_prev[:] = v
            self._m_log[k] = m_hat = self.m_hat
            u_n = u_n + m_hat * self._Y_p[k]  # the payload's torque along the reference, fed forward
        du_fb = self._minus_K[k].dot(x)  # Eq. (17): -K(k) x(k) [N m]
        if rls.m:
            # E = [B_e -c_e] = [B 0] + [c dB] Phi: B_e = B + dB / tau_s, c_e = c + (dB / tau_s) (u_n + du_fb)
            np.divide(u_n + du_fb, self._minus_tau_s, out=self._Phi_u)
            E = rls._ThetaT.dot(self._Phi_T.T)  # (2n, n+1)
            E += self._B0[k]
            if self.cancel:
                n = self.n
                M = E.T.dot(self._P_next[k].dot(E))  # [B_e -c_e]' P(k+1) [B_e -c_e], (n+1, n+1)
                du_c = _solve1(M[:n, :n], M[:n, n])  # du_c = -(B_e' P B_e)^-1 B_e' P c_e
            else:
                du_c = self._zero
            self._E_log[k] = E
        else:
            du_c = self._minus_G[k].dot(rls._c) if self.cancel else self._zero  # -G(k) c
        du = du_fb + du_c
        if self._mass:
            du += m_hat * self._W[k].dot(du)  # (I + m_hat M_p M_n^-1) du: the LQ's action at the loaded inertia
        if not math.isfinite(sum(du.tolist())) and rls.m and self.cancel and math.isfinite(sum(du_fb.tolist())):
            # B_e' P B_e is singular (an identified input gain of ~0: the arm does not respond to its torque, as
            # when it is held): cancel c_e through the nominal B instead, -G(k) c_e, and count it.
            self.singular_steps += 1
            du_c = self._minus_G[k].dot(-E[:, n])
            du = du_fb + du_c
            if self._mass:
                du += m_hat * self._W[k].dot(du)
        if not math.isfinite(sum(du.tolist())):  # a sum of finite numbers is finite (short of 1e308)
            raise DivergenceError(k, f"non-finite residual compensation (trace(P) = {rls.trace:.3g})")
        self._TP_log[k] = rls._TP
        self._comp[k] = du_c
        self._x_prev = xp = self._xz_prev
        xp[:] = x  # x(k) is the next step's x(k-1)
        return u_n.copy(), du

    def _update_mass(self, j: int, y: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Update m_hat from the residual y(j) of the torque u_n + m_hat Y_p; return what m_hat does not explain.

        ``y`` is x(j+1) - A x(j) - B (tau(j) - u_n(j) - m_old Y_p(j)), the residual left by the payload model used
        at step j; the full residual of the nominal model is y - B Y_p(j) m_old.
        """
        m_old = self.m_hat
        # h = Y_p(q_d, qd_d, a) / tau_s at the measured mean acceleration a = (qd(j+1) - qd(j)) / T, (n,) per kg
        h = self._H_v[j].dot(v - self._v_prev)
        h += self._h_0[j]
        # z = -diag(1/tau_s) G y_full ~ h m (G B = I), y_full = y - B Y_p m_old: the a-priori error z - h m_old
        e = (self._h_d[j] - h) * m_old - self._G_s[j].dot(y)
        self.P_mass = P = 1.0 / (self._r_mass / self.P_mass + float(h.dot(h)))  # Eq. (15), one parameter
        self.m_hat = m = m_old + P * float(h.dot(e))  # Eq. (14)
        if not math.isfinite(m):
            raise DivergenceError(j + 1, f"non-finite payload mass estimate (P = {P:.3g})")
        # what m_hat does not explain: y_full + B Y m = y - B Y_p m_old + B diag(tau_s) h m
        return self._B_ts[j].dot(h * m) + y - self._BY_p[j] * m_old

    def observe(self, k, tau):
        np.subtract(tau, self._u_n[k], out=self._du_prev)  # du(k) = tau(k) - u_n(k), applied (after saturation)
        if self._mass:
            self._du_prev -= self.m_hat * self._Y_p[k]  # ... minus the payload's feed-forward
        if self.rls.m:
            phi_u = self.rls._phi_u
            np.divide(tau, self.tau_s, out=phi_u)  # the next update's phi = [1; tau(k) / tau_s]
            big = max(map(abs, phi_u.tolist()))
            if big > PHI_MAX or self._nu != 1.0:
                self._nu = nu = max(big / PHI_MAX, 1.0)  # (not finite: left to the RLS's own check)
                self.rls._phi[0] = 1.0 / nu
                phi_u /= nu

    def diagnostics(self):
        p, S = 2 * self.n, self.S
        TP = self._TP_log  # (N, 2n + d, d): [Theta'; P] = [c dB; P] after each step's update
        c = TP[:, :p, 0]
        return {
            "c_hat": c / S,
            "c_effective": (-self._E_log[:, :, -1] if self.rls.m else c) / S,
            "trace_P": np.trace(TP[:, p:], axis1=1, axis2=2),
            "tau_comp": self._comp,
            "dB_norm": self._dB_norm(),
            "prediction_error": np.linalg.norm(self._w_log[:, :p], axis=1),
            "K_norm": self._knorm,
            **({"m_hat": self._m_log} if self._mass else {}),
        }

    def _dB_norm(self) -> np.ndarray:
        TP = self._TP_log
        if not self.rls.m:
            return np.zeros(len(TP))
        dB = TP[:, : 2 * self.n, 1:] / self.tau_s  # (N, 2n, n) per N m
        out = np.full(len(TP), np.nan)
        ok = np.all(np.isfinite(dB), axis=(1, 2))
        out[ok] = np.linalg.norm(dB[ok], ord=2, axis=(1, 2))
        return out

    def settings(self):
        return {
            **self._weights_settings(),
            "discretization": self.discretization,
            "forgetting": self.rls.forgetting,
            "correction": self.correction,
            "P0": [self.rls.P0_bias, self.rls.P0_B],
            "trace_max": self.rls.trace_max,
            "tau_scale": None if self._tau_scale is None else self._tau_scale.tolist(),
            "cancel": self.cancel,
            # the prior's keys only when it is used: a default run's settings stay as they were
            **(
                {
                    "prior": self.prior,
                    "payload_frame": self.payload_frame,
                    "payload_offset": list(self.payload_offset),
                    "P0_mass": self.P0_mass,
                }
                if self.prior != "none"
                else {}
            ),
        }


__all__ = [
    "CORRECTIONS",
    "PRIORS",
    "AdaptiveResidual",
    "ResidualRLS",
    "cancellation_gain",
    "cancelling_input",
    "payload_regressor",
]
