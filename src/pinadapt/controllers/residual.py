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
3. residual RLS (:class:`~pinadapt.identification.ResidualRLS`): the nominal model's one-step prediction error
   y(k) = x(k+1) - A(k) x(k) - B(k) du(k) (2n,) [controller units] is modelled as ``y = c + dB tau(k) / tau_s``
   (``correction="B"``) or ``y = c`` (``correction="none"``), regressor phi = [1; tau / tau_s] with the applied
   torque tau = u_n + du normalized by tau_s, the largest |u_n| of each joint along the reference (so every entry
   of phi is O(1)); forgetting r ~ 0.99, trace guard;
4. cancellation through the input: with the corrected input matrix B_e = B + dB / tau_s and the effective bias at
   this torque, c_e = c + (dB / tau_s) sat(u_n + du_fb) (sat: clipped to the torque limits once observed), the
   input du_c minimizing the cost-to-go of what is left,
   ||B_e du_c + c_e||^2 weighted by P(k+1), is du_c = -(B_e' P(k+1) B_e)^-1 B_e' P(k+1) c_e, which makes
   B_e du_c + c_e P(k+1)-orthogonal to range(B_e) and cancels c_e exactly when it lies in range(B_e) (a constant
   torque disturbance does: its ZOH effect is B d). Bias only: du_c = -G(k) c, G(k) = (B' P B)^-1 B' P precomputed;
5. command u_n(k) + du_fb(k) + du_c(k).

The regressor holds the *total* torque: the residual of a wrong inertia, (B_t - B_n) tau - (B_t h_t - B_n h_n), is
affine in it (docs/residual.md). :mod:`pinadapt.controllers.cancellation` is step 4 for one sample.

Everything that depends only on the reference (u_n, A, B, K, P(k+1), G, tau_s and the stacked forms below) is
precomputed in ``reset``, one :class:`Sample` per reference sample. A step is then about 35 numpy calls on arrays of
at most 10 x 4, small enough that the call, not the arithmetic, is the cost, so the step is written to need few:

- x(k), x(k-1) and du(k-1) sit side by side in one buffer xz, so the residual is one product
  y(k-1) = [I -A(k-1) -B(k-1)] xz;
- the RLS (:class:`~pinadapt.identification.ResidualRLS`, Eqs. 14-15) updates its state [Theta | P] in place;
- E = [B_e -c_e] comes from one product [c dB] Phi (Phi holds 1 / tau_s and the torque u_n + du_fb), and
  E' P(k+1) E holds both B_e' P B_e and B_e' P c_e, so du_c is one product pair and one n x n solve;
- the diagnostics are copies of the RLS state, E, the a-priori error and du_c per step;
  :meth:`AdaptiveResidual.diagnostics` derives c_hat, dB, trace(P) and the norms from them after the run.
"""

from __future__ import annotations

import math

import numpy as np

from .. import validation as val
from ..exceptions import DivergenceError, InvalidParameterError
from ..identification import ResidualRLS
from ..linearization import DISCRETIZATIONS
from ..model import RobotModel
from .analytic import Precomputed, precompute
from .anti_windup import BRAKE_TIME, RETURN_TIME, ObservedLimits, RealizableReference
from .base import Controller, Diagnostics, state_scale
from .cancellation import stacked_cancellation
from .payload import PayloadMassEstimator, payload_regressor
from .preview import HORIZON, MAX_DEVIATION, SaturationPreview
from .residual_delay import DEAD_TIME, DelayCompensation, DelayedSteps, DelayEstimator, delay_input_weight
from .residual_plan import PlanRows, Sample, plan_rows
from .timing import check_delay, check_delay_fits

#: Residual models: ``none`` (bias c only), ``B`` (bias and a correction of B on the normalized total torque).
CORRECTIONS = ("none", "B")

#: Priors of the residual: ``none`` (the generic residual RLS alone) or ``payload-mass`` (an unknown point mass at a
#: known frame, one physical parameter identified first, see :class:`AdaptiveResidual`).
PRIORS = ("none", "payload-mass")

#: Largest |tau_j / tau_s_j| a sample enters the residual RLS with: a sample beyond it (a torque of more than ten
#: times the reference's largest, e.g. a loop whose arm is held while it reports the command as applied) has its
#: regressor and residual both divided by |phi_u|_inf / PHI_MAX, which keeps phi' P phi bounded and P positive
#: definite (the same equation, weighted less). A sample within it enters with its own weight.
PHI_MAX = 10.0

#: Default LQ state weight per joint, (position, velocity), in the units of ``units`` (SI: rad^-2, (rad/s)^-2).
DEFAULT_Q = (1.0e4, 0.1)


class AdaptiveResidual(DelayedSteps, Controller):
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
    delay : D >= 0, the loop's delay [periods] (default 0; in a simulation built from settings, the plant's).
        With D >= 1 (:mod:`~pinadapt.controllers.residual_delay`) the residual is identified from time-aligned
        data (the period the measurement completes, with the torque applied then) and the control law acts on the
        state predicted over the delay through the committed torques with the identified model. D = 0 is the
        controller without the option, bit for bit. Not combined with ``prior="payload-mass"``.
    estimate_delay : correct the assumed delay online (default: on with an assumed delay D >= 1, off with D = 0
        or the payload prior): while the evidence is open the time-aligned identification also runs under D - 1
        and D + 1 and the delay whose RLS predicts clearly better is adopted; once the assumption is confirmed the
        neighbours stop and a monitor on the active RLS's innovations reopens the evidence
        (:class:`~pinadapt.controllers.residual_delay.DelayEstimator`). While another delay is never adopted the
        controller is the one without the option, bit for bit. Diagnostics ``delay`` (N,): the delay acted on at
        step k; ``delay_evidence_open`` (N,): whether the neighbours were identified at step k.
    rank_guard : rho in [0, 1], the guard of the cancellation where the identified input matrix loses rank: when
        det(B_e' P(k+1) B_e) < rho det(B' P(k+1) B), du_c = -G(k) c_e through the nominal B instead. Default 1e-3,
        with a delay from the start, without one from the first clipped torque (a clipped torque is the same from
        step to step, and dB drifts along that unexcited direction until B_e loses rank). 0: off.
    anti_windup : the LQ feedback acts on the deviation from a realizable reference conditioned on the applied
        (clipped) torque (:mod:`~pinadapt.controllers.anti_windup`); default on (off with the payload prior).
        Without clipping the controller is the one without it, bit for bit.
    return_time, brake_time : tau_q, tau_v [s], the time constants of the realizable reference's position and
        velocity returning to the reference's (default 0.05 and 0.005).
    bounded_residual : evaluate the identified residual at the torque the actuator can apply, u_n + du_fb clipped
        to the limits the applied torques have revealed (:class:`~pinadapt.controllers.anti_windup.ObservedLimits`),
        not at an unclipped command (default True; not with the payload prior). Without clipping: no change.
    dead_time : tau_0 [s] (default 2.5e-3), with a delay D >= 1: the LQ is designed with R scaled by
        max(1, ((D + 1/2) T / tau_0)^4), which keeps its bandwidth times the loop's dead time at most what it is at
        tau_0 (:func:`~pinadapt.controllers.residual_delay.delay_input_weight`; measured at 5 ms with ``puma560``:
        48 and 71 saturated steps with D = 1 and 2 become 32 and 33). None or 0: R as given. No effect with D = 0.
        D is the assumed delay; with ``estimate_delay`` the LQ keeps the assumed delay's design until a re-plan,
        which takes the adopted one.

    With ``prior="payload-mass"`` the payload's mass is identified first, by a scalar RLS on the nominal model's
    one-step error mapped to torque (:mod:`~pinadapt.controllers.payload`; one sample fixes m, where two different
    torques are needed to tell a bias from an input-gain error). Then

        tau(k) = u_n(k) + m_hat Y_p(q_d(k), qd_d(k), qdd_d(k)) + (I + m_hat M_p M_n^-1)(du_fb + du_c),

    the payload's torque along the reference fed forward and the LQ's action scaled from the nominal to the loaded
    inertia (computed torque's D(q), here M_n + m_hat M_p), while the generic residual RLS identifies what m_hat Y_p
    does not explain (the inertia errors), from y(k) + B(k) Y_p(k) m_hat.

    Diagnostics (leading axis N): ``c_hat`` (N, 2n) the identified bias c in SI (rad, rad/s per sample);
    ``c_effective`` (N, 2n) the bias of the du-linear model at the current torque, c + dB (u_n + du_fb), in SI;
    ``trace_P`` (N,) trace of the RLS covariance; ``tau_comp`` (N, n) the cancelling torque du_c [N m];
    ``dB_norm`` (N,) spectral norm of the B correction (controller units per N m);
    ``prediction_error`` (N,) norm of the a-priori residual error (controller units); ``K_norm`` (N,) |K S|;
    with ``prior="payload-mass"`` also ``m_hat`` (N,) [kg], the payload mass used at step k; with a rank guard
    ``rank_guarded`` (N,) whether it replaced B_e at step k.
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
        delay: int = 0,
        rank_guard: float | None = None,
        anti_windup: bool | None = None,
        return_time: float = RETURN_TIME,
        brake_time: float = BRAKE_TIME,
        estimate_delay: bool | None = None,
        bounded_residual: bool = True,
        preview: bool = False,
        preview_horizon: float = HORIZON,
        dead_time: float | None = DEAD_TIME,
    ):
        super().__init__(model)
        n = self.n
        self.delay = check_delay(delay)
        if self.delay and prior != "none":
            raise InvalidParameterError(
                "prior", prior, f"is not delay-aware: with delay = {self.delay} use prior='none' (or delay 0)"
            )
        if estimate_delay is not None and not isinstance(estimate_delay, (bool, np.bool_)):
            raise InvalidParameterError("estimate_delay", estimate_delay, "must be True, False or None (the default)")
        auto = estimate_delay is None
        self.estimate_delay = (self.delay > 0 and prior == "none") if auto else bool(estimate_delay)
        if self.estimate_delay and prior != "none":
            raise InvalidParameterError("estimate_delay", estimate_delay, "is not combined with prior='payload-mass'")
        self._rank_guard_given = rank_guard
        self.rank_guard = 1e-3 if rank_guard is None else val.scalar("rank_guard", rank_guard, low=0.0, high=1.0)
        self._guard_always = rank_guard is not None or self.delay > 0  # (else armed by the first clipped torque)
        self.anti_windup = (prior == "none") if anti_windup is None else bool(anti_windup)
        if self.anti_windup and prior != "none":
            raise InvalidParameterError("anti_windup", anti_windup, "is not combined with prior='payload-mass'")
        self.return_time = val.positive("return_time", return_time)
        self.brake_time = val.positive("brake_time", brake_time)
        self.bounded_residual = bool(bounded_residual)
        self.preview = bool(preview)
        if self.preview and prior != "none":
            raise InvalidParameterError("preview", preview, "is not combined with prior='payload-mass'")
        self.preview_horizon = val.positive("preview_horizon", preview_horizon)
        self.dead_time = None if dead_time is None else val.scalar("dead_time", dead_time, low=0.0)
        if Q is None:
            Q = np.concatenate((np.full(n, DEFAULT_Q[0]), np.full(n, DEFAULT_Q[1])))
        self.Q = val.weight("Q", Q, 2 * n)
        self.R = val.weight("R", R, n)
        self.scale = state_scale(n, units)  # (2n,) SI -> controller units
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
        self.payload: PayloadMassEstimator | None = None
        if self.prior == "payload-mass":
            model.with_payload(1.0, self.payload_frame, self.payload_offset)  # an unknown or fixed frame raises here
            self.payload = PayloadMassEstimator(self.P0_mass, self.rls.forgetting)

    # ------------------------------------------------------------------ reference-only precomputation
    def reset(self, reference) -> None:
        self._reset(reference, None)

    def _reset(self, reference, previous: Precomputed | None) -> None:
        super().reset(reference)  # u_n (N+1, n) [N m]
        R = delay_input_weight(self.R, self.delay, reference.period, self.dead_time)  # the delay's bandwidth
        planned: np.ndarray | None = getattr(self, "_R_plan", None)
        if previous is not None and planned is not None and not np.array_equal(R, planned):
            previous = None  # (a re-plan after the delay estimate adopted another delay: other weights)
        self._R_plan = R
        pre = precompute(
            self.model, reference, self.u_n, self.discretization, self.scale, self.Q, R, riccati=True,
            previous=previous)  # fmt: skip
        assert pre.P_next is not None  # (the TV-LQ's)
        rows = plan_rows(reference, self.u_n, pre.A, pre.B, pre.K, pre.P_next, self.scale,
                         same_space=self._same_space, dets=self.guards_rank)  # fmt: skip
        self.use_plan(pre, rows)
        self.start_run(reference)
        N = reference.steps
        if self.delay:
            check_delay_fits(self.delay, N)
            self._dc: DelayCompensation | None = DelayCompensation(
                self.delay, N, self.A, self.B, self.u_n, 1.0 / self.tau_s, self.rls.m
            )
        self._est: DelayEstimator | None = None
        if self.estimate_delay:
            self._reset_estimator(N)
        if self.payload is not None:
            Y_p, M_p = payload_regressor(self.model, reference, self.payload_frame, self.payload_offset)
            M_n = np.array([self.model.mass_matrix(q) for q in reference.q])  # (N+1, n, n)
            self.payload.reset(Y_p, M_p, M_n, reference.a, reference.period, self.B, self.G, self.tau_s)
            self._v_prev = np.zeros(self.n)
            self._m_log = np.full(N, np.nan)

    @property
    def guards_rank(self) -> bool:
        """Whether det(B' P(k+1) B) is needed per sample (the rank guard, also under the delay estimate)."""
        return bool((self.rank_guard or self.estimate_delay) and self.rls.m and self.cancel)

    def use_plan(self, pre: Precomputed, rows: PlanRows) -> None:
        """Install the reference-only arrays of a precompute and the per-sample plan built from them."""
        self.precomputed = pre
        self.A, self.B = pre.A, pre.B  # (N+1, 2n, 2n), (N+1, 2n, n), controller units
        self.K, self.P_next = pre.K, pre.P_next  # K(k), P(k+1)
        self.PB, self.G, self.K_si = rows.PB, rows.G, rows.K_si  # K_si: du_fb = -K_si dx with dx in SI
        self.samples = rows.samples  # what a step needs at sample k (indexing a list is cheaper than an array)
        self._det_n = rows.det_n  # det(B' P(k+1) B) for the rank guard

    def start_run(self, reference) -> None:
        """The run's state on ``reference`` (torque scales, RLS, buffers, logs), none of it from the plan."""
        n, p = self.n, 2 * self.n
        if self._tau_scale is not None:
            self.tau_s = self._tau_scale.copy()
        else:
            peak = np.abs(self.u_n).max(axis=0)
            floor = 1e-3 * peak.max() if peak.max() > 0 else 1.0
            self.tau_s = np.maximum(peak, floor)  # (n,) [N m]
        self.rls.reset()
        self._nu = 1.0  # the divisor of the last regressor (PHI_MAX)
        self.singular_steps = 0  # steps whose cancellation fell back to the nominal B (singular B_e' P B_e)
        self._minus_tau_s = -self.tau_s
        self._scaled = bool(np.any(self.scale != 1.0))
        # xz = [x(k); x(k-1); du(k-1)], (5n,): the residual y(k-1) is [I -A(k-1) -B(k-1)] xz.
        self._xz = np.zeros(2 * p + n)
        self._x, self._x_q, self._x_v = self._xz[:p], self._xz[:n], self._xz[n:p]
        self._xz_prev, self._du_prev = self._xz[p : 2 * p], self._xz[2 * p :]
        self._have_prev = False  # whether xz holds x(k-1) and du(k-1) (from the second step on)
        # The RLS regressor phi = [1; tau(k) / tau_s], filled by observe().
        self._phi = np.zeros(1 + self.rls.m)
        self._phi[0] = 1.0
        # Phi, (n+1, n+1), with [c dB] Phi + [B 0] = [B_e -c_e]: rows [0 ... 0 -1] and [diag(1/tau_s) -u/tau_s].
        # (Stored as Phi', so that the column that changes every step is a contiguous row.)
        self._Phi_T = np.zeros((n + 1, n + 1))
        self._Phi_T[n, 0] = -1.0
        self._Phi_T[:n, 1:] = np.diag(1.0 / self.tau_s)
        self._Phi_u = self._Phi_T[n, 1:]
        self._zero = np.zeros(n)
        # Per-step records (diagnostics() derives c_hat, dB and trace(P) from the RLS state after each update).
        N = reference.steps
        self._state_log = np.full((N,) + self.rls.state.shape, np.nan)  # [Theta | P] after step k's update
        self._err_log = np.full((N, p), np.nan)  # a-priori error Theta' phi - y of step k's update
        self._E_log = np.full((N, p, n + 1), np.nan)  # [B_e -c_e] (B correction only)
        self._comp = np.full((N, n), np.nan)
        self._dc = None
        self._guarded = np.zeros(N, dtype=bool)
        self._aw = None  # anti-windup: the realizable reference (s = 0 until a torque is clipped)
        if self.anti_windup:
            self._aw = RealizableReference(n, reference.period, self.return_time, self.brake_time)
        self._limits = ObservedLimits(n) if self.payload is None else None  # the torque limits seen so far
        self._preview = None  # saturation preview: the deviation planned where the forecast torque exceeds them
        if self.preview and self.rls.m and self.cancel and self._limits is not None:
            R = getattr(self, "_R_plan", self.R)  # the LQ's input weight (with a delay, the dead time's)
            self._preview = SaturationPreview(reference.period, self.A, self.B, self.P_next, self.Q, R,
                                              self.u_n, reference.v, horizon=self.preview_horizon,
                                              max_deviation=MAX_DEVIATION * self.scale[0])  # fmt: skip

    def replan(self, reference) -> None:
        """A new reference, keeping the residual estimate [c dB], its covariance P and the payload mass m_hat.

        The torque scales tau_s are kept too (dB is identified per unit of tau / tau_s): the new reference's own
        largest torques would change what the kept dB means. With ``estimate_delay`` the delay adopted so far
        becomes the assumed one (the estimate goes on around it, with fresh candidates).
        """
        self.keeping(lambda: self._reset(reference, getattr(self, "precomputed", None)))  # the shared end reused

    def keeping(self, start) -> None:
        """Call ``start()`` (a reset onto a new reference) keeping what was learned: [c dB], P, tau_s, m_hat, and
        with ``estimate_delay`` the delay adopted, which becomes the assumed one."""
        est = getattr(self, "_est", None)
        if est is not None:
            self.delay = est.active
        rls = self.rls
        kept = (rls.Theta.copy(), rls.P.copy(), rls.updates, rls.guard_count)
        mass = (self.payload.m_hat, self.payload.P) if self.payload is not None else None
        own, self._tau_scale = self._tau_scale, getattr(self, "tau_s", self._tau_scale)
        try:
            start()
        finally:
            self._tau_scale = own
        rls.Theta[...], rls.P[...] = kept[0], kept[1]
        rls.updates, rls.guard_count = kept[2], kept[3]
        if mass is not None and self.payload is not None:
            self.payload.m_hat, self.payload.P = mass

    # ------------------------------------------------------------------ one step
    def compute(self, k, q, v):
        if self._est is not None:
            self._estimate(k, q, v)
        if self._dc is not None:
            return self._compute_delayed(k, q, v)
        s = self.samples[k]
        x, u_n = self._x, s.u_n  # x(k) = D [q (-) q_d(k); v - v_d(k)], (2n,) controller units
        if self._same_space:
            self._x_q[:] = q
            self._x_v[:] = v
            x -= s.x_ref
        else:
            self._x_q[:] = self.model.difference(self.reference.q[k], q)
            np.subtract(v, self.reference.v[k], out=self._x_v)
        if self._scaled:
            x *= self.scale
        rls, payload = self.rls, self.payload
        if self._have_prev:
            # y = x(k) - A(k-1) x(k-1) - B(k-1) du(k-1) (2n,), then Eqs. (14)-(15) with phi from observe()
            y = self.samples[k - 1].IAB.dot(self._xz)
            if payload is not None:
                y = payload.update(k - 1, y, v - self._v_prev)  # what the payload's mass does not explain
            if self._nu != 1.0:
                y = y / self._nu  # the regressor was divided by nu in observe()
            self._err_log[k] = rls.update_inplace(self._phi, y)
            if self._est is not None:
                self._est.active_error(self._err_log[k], rls)
        if payload is not None:
            self._v_prev[:] = v
            self._m_log[k] = m_hat = payload.m_hat
            u_n = u_n + m_hat * payload.samples[k].Y_p  # the payload's torque along the reference, fed forward
        du = self._act(k, s, x, u_n)
        if payload is not None:
            du += m_hat * payload.samples[k].W.dot(du)  # (I + m_hat M_p M_n^-1) du: the LQ's action loaded
        self._check(k, du)
        self._have_prev = True
        self._xz_prev[:] = x  # x(k) is the next step's x(k-1)
        return u_n.copy(), du

    def _act(self, k: int, s: Sample, x: np.ndarray, u_n: np.ndarray) -> np.ndarray:
        """du(k) = du_fb + du_c: the LQ feedback on the state x and the cancellation of the identified residual."""
        rls, aw = self.rls, self._aw
        e = x if aw is None else aw.deviation(x)  # x - s: the deviation from the realizable reference
        pv, lim, w = self._preview, self._limits, None
        if pv is not None and lim is not None and lim.known:  # (the deviation from a planned one, and its torque)
            e, w = pv.shape(k, e, lim, rls.Theta, self.tau_s)
        du_fb = s.minus_K.dot(e)  # Eq. (17): -K(k) x(k) [N m]
        if rls.m:
            # E = [B_e -c_e] = [B 0] + [c dB] Phi: B_e = B + dB / tau_s, c_e = c + (dB / tau_s) sat(u_n + du_fb)
            u = self._limits.clip(u_n + du_fb) if self.bounded_residual and self._limits else u_n + du_fb
            np.divide(u, self._minus_tau_s, out=self._Phi_u)
            E = rls.Theta.T.dot(self._Phi_T.T)  # (2n, n+1)
            E += s.B0
            if self.cancel:
                floor = self.rank_guard * self._det_n[k] if self._guard_armed() else None
                du_c, how = stacked_cancellation(E, s.P_next, s.minus_G, floor)
                self._guarded[k] = how == "guarded"
                self.singular_steps += how == "singular"
            else:
                du_c = self._zero
            self._E_log[k] = E
        else:
            du_c = s.minus_G.dot(rls.bias) if self.cancel else self._zero  # -G(k) c
        self._comp[k] = du_c
        du = du_fb + du_c
        if w is not None:
            du += w  # the planned torque beyond the required one, past the cancellation
        if aw is not None:
            aw.record(e, s.minus_K, du_fb, u_n, du)
        if self._limits is not None:
            self._limits.record(u_n, du)
        return du

    def _guard_armed(self) -> bool:
        lim = self._limits
        return bool(self.rank_guard) and (self._guard_always or (lim is not None and lim.known))

    def _check(self, k: int, du: np.ndarray) -> None:
        """Stop on a non-finite torque; record the RLS state of step k."""
        if not math.isfinite(sum(du.tolist())):  # a sum of finite numbers is finite (short of 1e308)
            raise DivergenceError(k, f"non-finite residual compensation (trace(P) = {self.rls.trace:.3g})")
        self._state_log[k] = self.rls.state

    def observe(self, k, tau):
        if self._aw is not None:
            self._aw.update(tau)  # anti-windup: the realizable reference conditioned on the applied torque
        if self._limits is not None:
            self._limits.update(tau)
            if self._preview is not None and self._limits.known:
                self._preview.observe(k, tau, self._limits)
        if self._est is not None and self._dc is None:  # (with a compensation the estimate reads its history)
            self._est.record(k, tau)
        if self._dc is not None:
            self._dc.record(k, tau)
            return
        np.subtract(tau, self.samples[k].u_n, out=self._du_prev)  # du(k) = tau(k) - u_n(k), as applied
        if self.payload is not None:
            self._du_prev -= self.payload.m_hat * self.payload.samples[k].Y_p  # ... minus the payload's feed-forward
        if self.rls.m:
            phi_u = self._phi[1:]
            np.divide(tau, self.tau_s, out=phi_u)  # the next update's phi = [1; tau(k) / tau_s]
            big = max(map(abs, phi_u.tolist()))
            if big > PHI_MAX or self._nu != 1.0:
                self._nu = nu = max(big / PHI_MAX, 1.0)  # (not finite: left to the RLS's own check)
                self._phi[0] = 1.0 / nu
                phi_u /= nu

    def diagnostics(self) -> Diagnostics:
        p, scale = 2 * self.n, self.scale
        state = self._state_log  # (N, d, 2n + d): [Theta | P] = [c' ; dB' | P] after each step's update
        c = state[:, 0, :p]
        K_si, kept, tau_s = self.K_si[: len(state)], state.copy(), self.tau_s
        return Diagnostics(
            {
                "c_hat": c / scale,
                "c_effective": (-self._E_log[:, :, -1] if self.rls.m else c) / scale,
                "trace_P": np.trace(state[:, :, p:], axis1=1, axis2=2),
                "tau_comp": self._comp,
                "prediction_error": np.linalg.norm(self._err_log, axis=1),
                **({"m_hat": self._m_log} if self.payload is not None else {}),
                **({"rank_guarded": self._guarded} if self._guard_armed() else {}),
                **(
                    {"delay": self._delay_log.copy(), "delay_evidence_open": self._open_log.copy()}
                    if self._est is not None
                    else {}
                ),  # fmt: skip
            },
            # an SVD per step each: computed when read, from this run's arrays (a later reset replaces them)
            lazy={
                "dB_norm": lambda: self._dB_norm(kept, tau_s),
                "K_norm": lambda: np.linalg.norm(K_si, ord=2, axis=(1, 2)),
            },
        )

    def _dB_norm(self, state: np.ndarray, tau_s: np.ndarray) -> np.ndarray:
        if not self.rls.m:
            return np.zeros(len(state))
        dB = state[:, 1:, : 2 * self.n].transpose(0, 2, 1) / tau_s  # (N, 2n, n) per N m
        out = np.full(len(state), np.nan)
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
            "anti_windup": self.anti_windup,
            "return_time": self.return_time,
            "brake_time": self.brake_time,
            "bounded_residual": self.bounded_residual,
            **({"preview": True, "preview_horizon": self.preview_horizon} if self.preview else {}),
            **({"estimate_delay": self.estimate_delay} if self.delay or self.estimate_delay else {}),
            **({"dead_time": self.dead_time} if self.delay or self.estimate_delay else {}),
            # the prior's keys only when it is used: a run without the prior records none of them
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


__all__ = ["CORRECTIONS", "PRIORS", "AdaptiveResidual", "ResidualRLS", "Sample", "payload_regressor"]
