"""One sampling period of ``adaptive-residual``: the run's buffers, the step, the torque's record and the diagnostics.

:class:`ResidualSteps` is the per-step half of :class:`~pinadapt.controllers.residual.AdaptiveResidual` (a mixin:
it reads the plan and the RLS that the controller's ``reset`` installs); the control law itself, steps 1-5, is
explained in :mod:`~pinadapt.controllers.residual`.

Everything that depends only on the reference (u_n, A, B, K, P(k+1), G, tau_s and the stacked forms below) is
precomputed in ``reset``, one :class:`Sample` per reference sample. A step is then about 35 numpy calls on arrays of
at most 10 x 4, small enough that the call, not the arithmetic, is the cost, so the step is written to need few:

- x(k), x(k-1) and du(k-1) sit side by side in one buffer xz, so the residual is one product
  y(k-1) = [I -A(k-1) -B(k-1)] xz;
- the RLS (:class:`~pinadapt.identification.ResidualRLS`, Eqs. 14-15) updates its state [Theta | P] in place;
- E = [B_e -c_e] comes from one product [c dB] Phi (Phi holds 1 / tau_s and the torque u_n + du_fb), and
  E' P(k+1) E holds both B_e' P B_e and B_e' P c_e, so du_c is one product pair and one n x n solve;
- the diagnostics are copies of the RLS state, E, the a-priori error and du_c per step;
  :meth:`ResidualSteps.diagnostics` derives c_hat, dB, trace(P) and the norms from them after the run.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np

from ..exceptions import DivergenceError
from ..identification import ResidualRLS
from .anti_windup import ObservedLimits, RealizableReference
from .base import Diagnostics
from .cancellation import stacked_cancellation
from .payload import PayloadMassEstimator
from .preview import MAX_DEVIATION, SaturationPreview
from .residual_delay import DelayCompensation, DelayEstimator
from .residual_plan import Sample

#: Largest |tau_j / tau_s_j| a sample enters the residual RLS with: a sample beyond it (a torque of more than ten
#: times the reference's largest, e.g. a loop whose arm is held while it reports the command as applied) has its
#: regressor and residual both divided by |phi_u|_inf / PHI_MAX, which keeps phi' P phi bounded and P positive
#: definite (the same equation, weighted less). A sample within it enters with its own weight.
PHI_MAX = 10.0


class ResidualSteps:
    """The per-step methods of :class:`~pinadapt.controllers.residual.AdaptiveResidual` (a mixin: they use its
    plan, RLS and options): the run's buffers (``start_run``), ``compute``, ``observe`` and ``diagnostics``."""

    # what the steps read and set on the controller (declared for the type checker)
    n: int
    rls: ResidualRLS
    payload: PayloadMassEstimator | None
    samples: list
    reference: Any
    model: Any
    scale: np.ndarray
    u_n: np.ndarray
    A: np.ndarray
    B: np.ndarray
    P_next: Any  # (N+1, 2n, 2n) P(k+1)
    Q: np.ndarray
    R: np.ndarray
    K_si: np.ndarray
    cancel: bool
    anti_windup: bool
    return_time: float
    brake_time: float
    bounded_residual: bool
    preview: bool
    preview_horizon: float
    preview_gated: bool
    rank_guard: float
    _guard_always: bool
    _same_space: bool
    _det_n: list
    _tau_scale: np.ndarray | None
    _dc: DelayCompensation | None
    _est: DelayEstimator | None
    _delay_log: np.ndarray
    _open_log: np.ndarray
    _v_prev: np.ndarray
    _m_log: np.ndarray
    _estimate: Any
    _step_delayed: Any

    def run_logs(self, N: int) -> Iterator[np.ndarray]:
        """The per-step records of a run of N steps, not yet written (NaN; ``_guarded`` False), one by one."""
        n, p = self.n, 2 * self.n
        for shape in ((N,) + self.rls.state.shape, (N, p), (N, p, n + 1), (N, n)):
            yield np.full(shape, np.nan)
        yield np.zeros(N, dtype=bool)

    def start_run(self, reference, logs: tuple | None = None) -> None:
        """The run's state on ``reference`` (torque scales, RLS, buffers, logs: ``logs`` from :meth:`run_logs` if
        allocated ahead), none of it from the plan."""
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
        # _state_log: [Theta | P] after step k's update; _err_log: its a-priori error Theta' phi - y; _E_log:
        # [B_e -c_e] (B correction only); _comp; _guarded.
        logs = logs if logs is not None else tuple(self.run_logs(reference.steps))
        self._state_log, self._err_log, self._E_log, self._comp, self._guarded = logs
        self._dc = None
        self._aw = None  # anti-windup: the realizable reference (s = 0 until a torque is clipped)
        if self.anti_windup:
            self._aw = RealizableReference(n, reference.period, self.return_time, self.brake_time)
        self._limits = ObservedLimits(n) if self.payload is None else None  # the torque limits seen so far
        self._preview = None  # saturation preview: the deviation planned where the forecast torque exceeds them
        if self.preview and self.rls.m and self.cancel and self._limits is not None:
            R = getattr(self, "_R_plan", self.R)  # the LQ's input weight (with a delay, the dead time's)
            self._preview = SaturationPreview(reference.period, self.A, self.B, self.P_next, self.Q, R,
                                              self.u_n, reference.v, horizon=self.preview_horizon,
                                              max_deviation=MAX_DEVIATION * self.scale[0],
                                              gated=self.preview_gated)  # fmt: skip

    def compute(self, k, q, v):
        if self._est is not None or self._dc is not None:  # (the delay-aware steps read the stacked [q; v])
            x = np.concatenate((q, v))
            if self._est is not None:
                self._estimate(k, x)
            if self._dc is not None:
                du = self._step_delayed(k, x)
                return self.samples[k].u_n.copy(), du
        return self._compute_plain(k, q, v)

    def compute_into(self, k: int, x: np.ndarray, ff_out: np.ndarray, fb_out: np.ndarray) -> None:
        """:meth:`compute` from the stacked measured state x = [q; v], u_n(k) and du(k) written into ``ff_out`` and
        ``fb_out`` (the same numbers)."""
        if self._est is not None:
            self._estimate(k, x)
        if self._dc is not None:
            fb_out[...] = self._step_delayed(k, x)
            ff_out[...] = self.samples[k].u_n
            return
        nq = len(x) - self.n
        ff_out[...], fb_out[...] = self._compute_plain(k, x[:nq], x[nq:])

    def _compute_plain(self, k, q, v):
        """The step without a delay: (u_n(k) (+ the payload's feed-forward), du(k))."""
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
