"""What ``adaptive-residual`` adds for a loop with a delay of D >= 1 periods: the history it needs, the
time-aligned residual and the prediction over the delay through the committed torques with the identified model.

At step k the controller receives the state of instant j = max(k - D, 0) and has already committed (and been told,
through ``observe``) the torques tau(j), ..., tau(k - 1) applied while that measurement was on its way. With the
nominal model's A(i), B(i), u_n(i) along the reference and the identified residual c + dB tau / tau_s:

- **time-aligned identification**: the residual of the period the new measurement completes, j - 1,

      y(j - 1) = x(j) - A(j-1) x(j-1) - B(j-1) (tau(j-1) - u_n(j-1)),    phi(j - 1) = [1; tau(j-1) / tau_s],

  with x(i) the deviation from the reference *at i* and tau(j - 1) the torque really applied then (clipped);
- **prediction** over the delay, through the committed torques and the *identified* model:

      x_hat(i + 1) = A(i) x_hat(i) + B(i) (tau(i) - u_n(i)) + c + dB tau(i) / tau_s,   i = j, ..., k - 1,

  from x_hat(j) = x(j); the control law of step k then acts on x_hat(k). Predicting with the nominal model alone
  (c = 0, dB = 0) leaves the payload's effect over D periods out of x_hat and saturates the torque for hundreds of
  steps (measured 144 and 189 saturated steps at 5 ms with D = 1 and 2, against 0 and 1, with the LQ of the
  delay-free loop).

- **a bandwidth for the dead time** (:func:`delay_input_weight`): the LQ is designed with its input weight scaled so
  that its bandwidth times the loop's dead time (D + 1/2) T does not grow with the delay; the prediction removes
  the delay only as far as the identified model is right, and the identified input gain drifts on closed-loop data.

And, with ``estimate_delay`` (the default with D >= 1), what makes the assumed delay self-correcting
(:class:`DelayEstimator`): the same aligned identification run under the assumed delay's neighbours while the
evidence is open, the delay whose RLS predicts best adopted, the neighbours stopped once the assumption is
confirmed and restarted when the active RLS's innovations say it has gone wrong. A wrong assumed delay is not a
small error for this controller: the RLS fed mispaired data reads the torque change between the periods
confused, B (tau(i) - tau(i -+ 1)), as an input-gain error, and the cancellation through that B_e feeds the
oscillation (12-84 deg with the rank guard off; with it, limit cycles at the torque limits:
docs/real_loop_controllers.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from ..exceptions import DivergenceError
from ..identification import ResidualRLS

#: The loop's dead time [s] up to which ``adaptive-residual`` designs its LQ with the input weight R as given: the
#: dead times at which the default weights are measured to work (1 ms with D <= 2: 0.5-2.5 ms; 5 ms without a
#: delay: 2.5 ms, the zero-order hold's half period). See :func:`delay_input_weight`.
DEAD_TIME = 2.5e-3


def delay_input_weight(R: np.ndarray, delay: int, period: float, dead_time: float | None = DEAD_TIME) -> np.ndarray:
    """The LQ's input weight for a loop of ``delay`` D periods of ``period`` T [s]: R (n, n) [(N m)^-2] scaled by
    max(1, (tau_d / tau_0)^4), tau_d = (D + 1/2) T the loop's dead time (the delay and the zero-order hold's half
    period), tau_0 = ``dead_time`` [s].

    The LQ of a double integrator m e'' = u with weights q (position) and r (torque) has its closed-loop poles at a
    bandwidth omega = (q / (r m^2))^(1/4) (times a constant): scaling r by (tau_d / tau_0)^4 divides omega by
    tau_d / tau_0, so that omega tau_d, the phase the dead time costs at the bandwidth, stays at most what it is at
    tau_0. The prediction over the delay removes the dead time only as far as the identified model is right; the
    identified input gain is not (it drifts by a factor of ~2 in the motion's second half, closed-loop data), and a
    loop whose bandwidth ignores its dead time then oscillates (docs/real_loop_controllers.md, design 6.).
    D = 0 (or ``dead_time`` None or 0): R itself.
    """
    if not delay or not dead_time:
        return R
    factor = ((delay + 0.5) * period / dead_time) ** 4
    return R * factor if factor > 1.0 else R


class DelayCompensation:
    """Measurement and torque history of a delayed loop, the aligned residual and the prediction.

    Parameters
    ----------
    delay : D >= 1 [periods]; steps : N, the run's length; A, B : (N+1, 2n, 2n), (N+1, 2n, n) the nominal model
    along the reference (controller units); u_n : (N+1, n) [N m]; inv_tau_s : (n,) 1 / tau_s [1 / (N m)];
    inputs : m, the residual model's torque inputs (n with the B correction, 0 for a bias alone).
    """

    def __init__(self, delay: int, steps: int, A: np.ndarray, B: np.ndarray, u_n: np.ndarray, inv_tau_s, inputs: int):
        self.delay = delay
        N1, p, n = B.shape
        # [x(i) tau(i)] per instant, so that [A(i) B(i)] [x(i); tau(i)] reads a row: x(i) the deviation of instant i
        # from the reference at i (measured, or predicted beyond the last measurement), tau(i) the torque applied
        self._xtau = np.zeros((steps + 1, p + n))
        self._x, self._tau = self._xtau[:, :p], self._xtau[:, p:]
        self._phi = np.ones((steps + 1, 1 + n))  # [1; tau(i) / tau_s]
        self._d = 1 + inputs  # the regressor's length: [1; tau / tau_s] or [1]
        self._inv_tau_s = np.asarray(inv_tau_s, dtype=float)
        self._xz = np.zeros(2 * p + n)  # [x(j); x(j-1); du(j-1)]
        # [A(i) B(i)] and B(i) u_n(i), for the prediction x(i+1) = [A B] [x; tau] - B u_n + Theta' phi
        self._AB = list(np.concatenate((A, B), axis=2))
        self._Bu = list(np.einsum("kij,kj->ki", B, u_n))
        self._u_n = u_n
        self.last_j = -1
        # The views a step uses, made once (a list's row is cheaper to reach than an array's, and a view of a
        # buffer than a new slice): rows of the histories, the regressors phi(i) (1 + m,), the parts of xz.
        self._xtau_rows, self._x_rows, self._tau_rows = list(self._xtau), list(self._x), list(self._tau)
        self._u_n_rows = list(u_n)
        self._phi_rows, self._phi_u_rows = list(self._phi[:, : self._d]), list(self._phi[:, 1:])
        self._xz_x, self._xz_prev, self._xz_du = self._xz[:p], self._xz[p : 2 * p], self._xz[2 * p :]

    def instant(self, k: int) -> int:
        """j = max(k - D, 0): the instant the measurement received at step k describes."""
        return k - self.delay if k >= self.delay else 0

    def record(self, k: int, tau: np.ndarray) -> None:
        """The torque applied at step k (``observe``)."""
        self._tau_rows[k][...] = tau
        np.multiply(tau, self._inv_tau_s, out=self._phi_u_rows[k])

    def row(self, j: int) -> np.ndarray:
        """The history's row of x(j) (2n,), a view (a step writes the measurement straight into it)."""
        return self._x_rows[j]

    def new_measurement(self, j: int, x: np.ndarray, IAB_prev: np.ndarray | None):
        """Store x(j); the aligned residual y(j-1) and its regressor phi(j-1), or None when j = 0 or not new.

        ``x``: x(j) (2n,), or the history's row itself (:meth:`row`, then not copied); ``IAB_prev``:
        [I -A(j-1) -B(j-1)] (2n, 5n), or None for j = 0.
        """
        if j == self.last_j:
            return None
        self.last_j = j
        row = self._x_rows[j]
        if x is not row:
            row[...] = x
        if j == 0 or IAB_prev is None:
            return None
        self._xz_x[...] = row
        self._xz_prev[...] = self._x_rows[j - 1]
        np.subtract(self._tau_rows[j - 1], self._u_n_rows[j - 1], out=self._xz_du)
        return IAB_prev.dot(self._xz), self._phi_rows[j - 1]

    def predict(self, j: int, k: int, Theta_T: np.ndarray) -> np.ndarray:
        """x_hat(k) from x(j) through tau(j), ..., tau(k-1) with the identified residual ``Theta_T`` = [c dB] (a new
        array; x_hat(j+1), ..., x_hat(k-1) are written into the history's rows, which the measurements overwrite)."""
        x_rows, xtau, phi, AB, Bu = self._x_rows, self._xtau_rows, self._phi_rows, self._AB, self._Bu
        if k == j:
            return x_rows[j].copy()
        for i in range(j, k - 1):
            x = AB[i].dot(xtau[i], out=x_rows[i + 1])
            x -= Bu[i]
            x += Theta_T.dot(phi[i])
        x = AB[k - 1].dot(xtau[k - 1])
        x -= Bu[k - 1]
        x += Theta_T.dot(phi[k - 1])
        return x


#: How much better a candidate delay must explain the data before the controller adopts it: its forgotten sum of
#: squared a-priori errors below this fraction of the active delay's.
SWITCH_RATIO = 0.5

#: Steps at which every candidate has had an update before the first comparison.
WARMUP = 1

#: Consecutive steps a candidate must have been the better one by that ratio before it is adopted.
CONFIRM = 3

#: Compared steps, and consecutive ones with every neighbour's J above the active's by 1 / ``SWITCH_RATIO``, after
#: which the assumed delay is confirmed and the neighbours' identification stops (the evidence closed).
CLOSE_AFTER = 20, 10

#: The monitor of a closed evidence: it reopens when the forgotten mean of the active RLS's normalised innovations
#: exceeds this factor times its value when the evidence closed.
REOPEN_FACTOR = 10.0


class DelayEstimator:
    """The loop's delay chosen online among candidates, by how well a time-aligned residual RLS predicts under each.

    For every candidate delay d (the assumed D and its neighbours, d >= 0) the measurement received at step k is
    read as the state of instant j_d = max(k - d, 0); the residual of the period it completes,

        y_d(j_d - 1) = x_d(j_d) - A(j_d-1) x_d(j_d-1) - B(j_d-1) (tau(j_d-1) - u_n(j_d-1)),

    is fed to an RLS of its own (the controller's, same settings), and its normalised a-priori error (innovation)
    nu_d = |e_d|^2 / (r + phi' P phi) is accumulated with the RLS's forgetting r:  J_d(k) = r J_d(k-1) + nu_d(k).
    Under the true delay the torque is paired with the motion it produced and the residual is what the nominal
    model gets wrong (affine in the torque, which the RLS fits); under a wrong one it also holds
    B (tau(i) - tau(i -+ 1)), the torque change between the periods confused, which no c + dB tau of a slowly
    varying [c dB] fits. J sums only the steps at which every candidate had an update (the same periods compared).

    A sequential test with three outcomes, run while the evidence is *open* (from the start):

    - **switch**: the active delay is replaced by d* = argmin_d J_d once J_d* < ``ratio`` J_active has held at
      ``confirm`` consecutive steps (past ``warmup`` compared steps); the controller then takes over that
      candidate's RLS (already identified with its alignment) and its history. The evidence stays open.
    - **confirm** (``close_after`` = (n_min, n_hold)): every neighbour's J_d above J_active / ``ratio`` at n_hold
      consecutive steps, past n_min compared steps: the assumption is confirmed, the neighbours' identification
      stops (the evidence *closed*) and the step costs the plain delay-aware step plus the monitor.
    - otherwise: go on comparing.

    While the evidence is closed, a monitor on the active RLS's own innovations (no extra RLS): their forgotten
    mean m(k) = J_active(k) / W(k), W(k) = r W(k-1) + 1, against its value m_c at the confirmation; when
    m(k) > ``reopen`` m_c the evidence reopens: the neighbours' RLS start again from a copy of the active's
    [Theta P] (so that the comparison starts level), every J from 0. A false alarm only costs the open steps until
    the next confirmation (the switch rule is the same one, with its persistence); a wrong assumption's innovations
    grow with the torque changes it mispairs, which is what the monitor watches.

    The active candidate's RLS is the controller's own (its a-priori errors come through :meth:`active_error`):
    while the active delay never changes, the controller's numbers are those without the estimator, bit for bit.

    Parameters
    ----------
    active : the assumed delay D >= 0; candidates : the delays compared (D among them); steps : N;
    make_rls : a function returning a fresh RLS like the controller's; A, B, u_n : as :class:`DelayCompensation`'s;
    IAB : per sample [I -A(i) -B(i)] (2n, 5n); inv_tau_s : (n,); inputs : m; ratio, warmup, confirm, close_after,
    reopen : above (default: the module's ``SWITCH_RATIO``, ``WARMUP``, ``CONFIRM``, ``CLOSE_AFTER``,
    ``REOPEN_FACTOR``; ``close_after`` False: the evidence never closes).
    """

    def __init__(self, active: int, candidates, steps: int, make_rls, B: np.ndarray, u_n: np.ndarray, IAB: list,
                 inv_tau_s, inputs: int, *, ratio: float | None = None, warmup: int | None = None,
                 confirm: int | None = None, close_after: tuple[int, int] | bool | None = None,
                 reopen: float | None = None):  # fmt: skip
        p, n = B.shape[1:]
        self.active = active
        self.candidates = tuple(sorted(set(candidates)))
        # (the module's constants read here, not bound at definition, so that a study can vary them)
        self.ratio = SWITCH_RATIO if ratio is None else ratio
        self.warmup = WARMUP if warmup is None else warmup
        self.confirm = CONFIRM if confirm is None else confirm
        given = CLOSE_AFTER if close_after is None or close_after is True else close_after
        self.close_after: tuple[int, int] | None = given if isinstance(given, tuple) else None
        self.reopen = REOPEN_FACTOR if reopen is None else reopen
        self._make_rls = make_rls
        self._rls = {d: (make_rls() if d != active else None) for d in self.candidates}
        self._x = {d: np.zeros((steps + 1, p)) for d in self.candidates}  # x_d(i): measurement read as instant i
        self._last = dict.fromkeys(self.candidates, -1)
        self.J = dict.fromkeys(self.candidates, 0.0)
        self.count = 0  # steps at which every candidate's error was accumulated
        self._pending: dict[int, float] = {}
        self._streak = (active, 0)  # (candidate, consecutive steps it has been better by the ratio)
        self._held = 0  # consecutive steps the active has been better than every neighbour by the ratio
        self._r = make_rls().forgetting
        self._tau = np.zeros((steps + 1, n))
        self._phi = np.ones((steps + 1, 1 + n))
        self._d = 1 + inputs
        self._inv_tau_s = np.asarray(inv_tau_s, dtype=float)
        self._u_n = u_n
        self._IAB = IAB
        self._xz = np.zeros(2 * p + n)
        self._p = p
        self.open = len(self.candidates) > 1
        self._W = 0.0  # the forgotten count of the active's innovations in J_active
        self._level = 0.0  # m_c, the active's mean innovation when the evidence closed
        self._alarm = False  # the monitor's verdict, acted on at the next step
        self.switches: list[tuple[int, int, int]] = []  # (step, from, to)
        self.events: list[tuple[int, str]] = []  # (step, "closed" | "reopened")

    @property
    def settled(self) -> bool:
        """Whether the next :meth:`choose` keeps the active delay and no candidate is fed (the evidence closed, no
        alarm raised)."""
        return not self.open and not self._alarm

    def record(self, k: int, tau: np.ndarray) -> None:
        """The torque applied at step k."""
        self._tau[k] = tau
        np.multiply(tau, self._inv_tau_s, out=self._phi[k, 1:])

    def measure(self, k: int, deviation) -> None:
        """The measurement received at step k, as ``deviation(j)`` -> x (2n,) its deviation from the reference at
        instant j (controller units): while the evidence is open, stored under every candidate and fed to every
        candidate's RLS but the active's."""
        if not self.open:
            return
        p = self._p
        for d in self.candidates:
            j = k - d if k >= d else 0
            prev = self._last[d]
            if j == prev:
                continue
            self._last[d] = j
            x = self._x[d]
            x[j] = deviation(j)
            rls = self._rls[d]
            if j == 0 or rls is None or prev != j - 1:  # (after a reopening: x_d(j-1) not recorded)
                continue
            xz = self._xz
            xz[:p] = x[j]
            xz[p : 2 * p] = x[j - 1]
            np.subtract(self._tau[j - 1], self._u_n[j - 1], out=xz[2 * p :])
            try:
                self._add(d, rls.update_inplace(self._phi[j - 1, : self._d], self._IAB[j - 1].dot(xz)), rls)
            except DivergenceError:  # a candidate's RLS fed data it cannot fit: start it again, not the run
                rls.reset()

    def active_error(self, err: np.ndarray, rls) -> None:
        """The a-priori error of the active delay's RLS update (``rls``, the controller's)."""
        self._add(self.active, err, rls)

    def _add(self, d: int, err: np.ndarray, rls) -> None:
        e2 = float(err.dot(err)) / rls.denominator  # |e|^2 / (r + phi' P phi)
        if self.open:
            self._pending[d] = e2
        elif d == self.active and math.isfinite(e2):  # closed: the monitor, on the active's innovation alone
            a, r = self.active, self._r
            self.J[a] = r * self.J[a] + e2
            self._W = r * self._W + 1.0
            self._alarm = self.J[a] > self.reopen * self._level * self._W

    def _accumulate(self) -> bool:
        """Add the last step's innovations to J, only when every candidate had one (the same periods compared);
        Whether anything was added."""
        pending, added = self._pending, False
        if len(pending) == len(self.candidates):
            values = list(pending.values())
            if math.isfinite(sum(values)):
                r, J = self._r, self.J
                for d, e2 in pending.items():
                    J[d] = r * J[d] + e2
                self._W = r * self._W + 1.0
                self.count += 1
                added = True
        pending.clear()
        return added

    def choose(self, k: int, rls):
        """At the start of step k: the delay to act with, and the RLS that goes with it (``rls``, the
        controller's, unless the delay changes; then ``rls`` is kept as the old delay's candidate)."""
        if not self.open:
            if self._alarm:
                self._reopen(k, rls)
            return self.active, rls
        added = self._accumulate()
        if self.count < self.warmup:
            return self.active, rls
        J, a = self.J, self.active
        best = min(self.candidates, key=J.__getitem__)
        if best == a or not J[best] < self.ratio * J[a]:
            self._streak = (a, 0)
            if added and self.close_after is not None:
                self._held = self._held + 1 if all(J[a] < self.ratio * J[d] for d in self.candidates if d != a) else 0
                n_min, n_hold = self.close_after
                if self.count >= n_min and self._held >= n_hold:
                    self._close(k)
            return a, rls
        self._held = 0
        self._streak = (best, self._streak[1] + 1 if self._streak[0] == best else 1)
        if self._streak[1] < self.confirm:
            return a, rls
        new = self._rls[best]
        self._rls[best], self._rls[a] = None, rls
        self.switches.append((k, a, best))
        self.active = best
        return best, new

    def _close(self, k: int) -> None:
        """The assumption confirmed: the neighbours stop; the monitor's level m_c = J_active / W."""
        self.open, self._alarm = False, False
        self._level = self.J[self.active] / self._W if self._W else 0.0
        self._pending.clear()
        self.events.append((k, "closed"))

    def _reopen(self, k: int, rls) -> None:
        """The monitor's alarm: the neighbours start again from the active's [Theta P], every J from 0."""
        self.open = True
        for d in self.candidates:
            if d != self.active:
                other = self._make_rls()
                other.state[...] = rls.state
                self._rls[d] = other
                self._last[d] = -1
            self.J[d] = 0.0
        self._W, self.count, self._held, self._streak = 0.0, 0, 0, (self.active, 0)
        self._alarm = False
        self._last[self.active] = -1
        self.events.append((k, "reopened"))

    def share(self, dc: DelayCompensation) -> None:
        """Read the applied torques from ``dc``'s history (the same numbers: :meth:`record` is then not needed)."""
        self._tau, self._phi = dc._tau, dc._phi

    def takeover(self, dc: DelayCompensation, d: int) -> None:
        """Fill ``dc`` (a fresh compensation for delay d) with the history recorded under d, and share it."""
        last = self._last[d]
        if last >= 0:
            dc._x[: last + 1] = self._x[d][: last + 1]
        dc.last_j = last
        dc._tau[...] = self._tau
        dc._phi[...] = self._phi
        self.share(dc)


class DelayedSteps:
    """The delay-aware steps of :class:`~pinadapt.controllers.residual.AdaptiveResidual` (a mixin: they use its
    plan, RLS and control law): the delayed step, the deviation at an instant, the online delay estimate."""

    # what the steps read and set on the controller (declared for the type checker)
    n: int
    delay: int
    _guard_always: bool
    _rank_guard_given: float | None
    rls: ResidualRLS
    samples: list
    reference: Any
    model: Any
    scale: np.ndarray
    _scaled: bool
    A: np.ndarray
    B: np.ndarray
    u_n: np.ndarray
    tau_s: np.ndarray
    _x: np.ndarray
    _err_log: np.ndarray
    _dc: DelayCompensation | None
    _est: DelayEstimator | None
    _act: Callable[..., np.ndarray]
    _check: Callable[..., None]
    _xdev: np.ndarray
    _delay_log: np.ndarray
    _open_log: np.ndarray

    def _reset_estimator(self, N: int) -> None:
        """The online delay estimate (:class:`~pinadapt.controllers.residual_delay.DelayEstimator`) over the
        assumed delay and its neighbours."""
        rls, n = self.rls, self.n
        if self._rank_guard_given is None:
            self._guard_always = self.delay > 0

        def make_rls():
            return ResidualRLS(2 * n, rls.m, P0=(rls.P0_bias, rls.P0_B), forgetting=rls.forgetting,
                               trace_max=rls.trace_max)  # fmt: skip

        candidates = [d for d in (self.delay - 1, self.delay, self.delay + 1) if 0 <= d < N]
        self._est = DelayEstimator(self.delay, candidates, N, make_rls, self.B, self.u_n,
                                   [s.IAB for s in self.samples], 1.0 / self.tau_s, rls.m)  # fmt: skip
        self._xdev = np.zeros(2 * n)
        self._delay_log = np.full(N, self.delay)
        self._open_log = np.zeros(N, dtype=bool)
        if self._dc is not None:
            self._est.share(self._dc)

    def _deviation(self, j: int, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        """out = D [q (-) q_d(j); v - v_d(j)] (2n,) controller units from the measured x = [q; v] (nq + n,),
        written into ``out``."""
        n, x_ref = self.n, self.samples[j].x_ref
        if x_ref is not None:  # (q and v of the same size: q - q_d(j) and v - v_d(j) at once)
            np.subtract(x, x_ref, out=out)
        else:
            ref, nq = self.reference, len(x) - n
            assert ref is not None
            out[:n] = self.model.difference(ref.q[j], x[:nq])
            np.subtract(x[nq:], ref.v[j], out=out[n:])
        if self._scaled:
            out *= self.scale
        return out

    def _estimate(self, k: int, x: np.ndarray) -> None:
        """Step k of the delay estimate from the measured x = [q; v]: adopt a better-explaining delay (its RLS and
        history), then give the measurement to every candidate."""
        est = self._est
        assert est is not None
        if est.settled:  # (the evidence closed and no alarm: the active delay stays, no candidate is fed)
            self._delay_log[k] = est.active
            return
        active = est.active
        d, self.rls = est.choose(k, self.rls)
        if d != active:
            N = len(self._delay_log)
            self._dc = DelayCompensation(d, N, self.A, self.B, self.u_n, 1.0 / self.tau_s, self.rls.m)
            est.takeover(self._dc, d)
            if self._rank_guard_given is None:
                self._guard_always = d > 0
        if est.open:
            est.measure(k, lambda j: self._deviation(j, x, self._xdev))
            self._open_log[k] = True
        self._delay_log[k] = d

    def _step_delayed(self, k: int, x: np.ndarray) -> np.ndarray:
        """du(k), a step of the delay-aware controller (:mod:`~pinadapt.controllers.residual_delay`) from the
        measured x = [q; v]: identify the period the new measurement completes, predict the state at k through the
        committed torques with the identified model, act on the prediction."""
        dc, rls = self._dc, self.rls
        assert dc is not None
        D = dc.delay
        j = k - D if k >= D else 0  # the instant the measurement describes (DelayCompensation.instant)
        if j != dc.last_j:  # (a measurement already stored is the same state: nothing new to identify from)
            row = self._deviation(j, x, dc.row(j))  # its deviation, straight into the history
            new = dc.new_measurement(j, row, self.samples[j - 1].IAB if j else None)
            if new is not None:
                y, phi = new  # the residual of period j - 1, with the torque applied then
                self._err_log[k] = err = rls.update_inplace(phi, y)
                if self._est is not None:
                    self._est.active_error(err, rls)
        x_hat = dc.predict(j, k, rls.Theta.T)
        s = self.samples[k]
        du = self._act(k, s, x_hat, s.u_n)
        self._check(k, du)
        return du
