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

How a step is computed with few numpy calls: :mod:`~pinadapt.controllers.residual_step`.
"""

from __future__ import annotations

import numpy as np

from .. import validation as val
from ..exceptions import InvalidParameterError
from ..identification import ResidualRLS
from ..linearization import DISCRETIZATIONS
from ..model import RobotModel
from .analytic import Precomputed, precompute
from .anti_windup import BRAKE_TIME, RETURN_TIME
from .base import Controller, state_scale
from .payload import PayloadMassEstimator, payload_regressor
from .preview import HORIZON
from .residual_delay import DEAD_TIME, DelayCompensation, DelayedSteps, DelayEstimator, delay_input_weight
from .residual_plan import PlanRows, Sample, plan_rows
from .residual_step import PHI_MAX, ResidualSteps
from .timing import check_delay, check_delay_fits

#: Residual models: ``none`` (bias c only), ``B`` (bias and a correction of B on the normalized total torque).
CORRECTIONS = ("none", "B")

#: Priors of the residual: ``none`` (the generic residual RLS alone) or ``payload-mass`` (an unknown point mass at a
#: known frame, one physical parameter identified first, see :class:`AdaptiveResidual`).
PRIORS = ("none", "payload-mass")

#: Default LQ state weight per joint, (position, velocity), in the units of ``units`` (SI: rad^-2, (rad/s)^-2).
DEFAULT_Q = (1.0e4, 0.1)


class AdaptiveResidual(DelayedSteps, ResidualSteps, Controller):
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
    preview : the saturation preview (:mod:`~pinadapt.controllers.preview`; default: on with a delay D >= 1, off
        with D = 0 or the payload prior): where the torque forecast online exceeds the limits the torques revealed,
        the deviation from the reference is planned over ``preview_horizon`` [s] (default 0.4) and tracked.
        ``preview_gated`` (default True): a new plan starts only ahead of the window, through a positive definite
        identified input matrix and not after a rejected plan of the same window (False: wherever clipping is
        forecast, the preview as first built).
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
        preview: bool | None = None,
        preview_horizon: float = HORIZON,
        preview_gated: bool = True,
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
        if preview is not None and not isinstance(preview, (bool, np.bool_)):
            raise InvalidParameterError("preview", preview, "must be True, False or None (the default)")
        self.preview = (self.delay > 0 and prior == "none") if preview is None else bool(preview)
        if self.preview and prior != "none":
            raise InvalidParameterError("preview", preview, "is not combined with prior='payload-mass'")
        self.preview_horizon = val.positive("preview_horizon", preview_horizon)
        self.preview_gated = bool(preview_gated)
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
            **(
                {"preview": True, "preview_horizon": self.preview_horizon, "preview_gated": self.preview_gated}
                if self.preview
                else {}
            ),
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


__all__ = ["CORRECTIONS", "PHI_MAX", "PRIORS", "AdaptiveResidual", "ResidualRLS", "Sample", "payload_regressor"]
