"""A re-plan whose precompute is spread over the control periods: :class:`SlicedReplan`.

A model-based controller (``onestep-analytic``, ``tvlqr-analytic``, ``adaptive-residual``) precomputes along its
reference the nominal torques u_n(k) (RNEA), the ZOH linearization A(k), B(k) and, for the TV-LQ, the backward
Riccati pass of Eqs. (18)-(20) from the terminal weight S = DARE(A(N), B(N)); ``adaptive-residual`` then its
per-sample records (:mod:`~pinadapt.controllers.residual_plan`). Done at once (``Controller.replan``) this costs a
reset of the new motion's length. A :class:`SlicedReplan` does the same arithmetic on the same numbers a slice per
control period instead, ``budget`` samples per slice, in three phases:

1. **forward**, k = 0, 1, ...: u_n(k), A(k), B(k) (and the one-step gain, Eq. 23). The samples at the end that
   equal the last plan's bit for bit (q_d, v_d, a_d) are copied from it, with their gains and cost-to-go;
2. **backward**, k = N, N-1, ...: the Riccati pass in chunks, each started from the P(k+1) of the chunk after it
   (the same steps as one pass). Its start S is one indivisible scipy call (``solve_discrete_are``), a slice of its
   own, and is not needed when the new reference ends on the last plan's samples (P is then taken from it);
3. **finish** (``adaptive-residual``): the records P(k+1) B(k), G(k) and the per-sample steps, in chunks.

Then the plan is installed at once, the same arrays, bit for bit, as ``Controller.replan``'s.

Until then the controller runs on the new reference with everything exact but the TV-LQ's K(k) and P(k+1) (and
``adaptive-residual``'s cancellation gain G(k) from them), which need the whole backward pass. Sample k is always
through the forward phase before ``compute(k)`` (the first slice computes sample 0 itself), so the nominal
feed-forward u_n(k) and the identification's A(k), B(k) are the exact ones. The stand-in for K(k), P(k+1)
(``standin``):

``iterate`` (default)
    P~ starts at the cost-to-go the last plan had at the sample where the new motion starts (the robot is there;
    same Q, R), and each period takes one Riccati step (Eqs. 18-19) at the new sample's A(k), B(k):
    K~(k) = (R + B' P~ B)^-1 B' P~ A, then P~ <- A' P~ A + Q - A' P~ B K~(k). P~ plays P(k+1). This is value
    iteration toward the stationary cost-to-go of the current linearization, which is what the TV-LQ's P(k+1) is
    close to wherever the motion changes slowly against the loop's convergence (a stiff loop converges within a
    few samples).
``kept``
    the last plan's K and P(k+1) at that sample, frozen.

On the shared end (the rest of the motion, a hold) K(k) and P(k+1) are exact from the start. The learned state is
kept as by ``Controller.replan``; what differs from an immediate re-plan is only what the stand-in gains did during
the transition. A ``budget`` of samples, not of time, keeps the switch at the same period on every machine. (A
re-plan announced ahead needs no stand-in: :mod:`~pinadapt.controllers.replan_ahead`.)
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from ..linearization import discretize
from ..planner import Planner
from .analytic import (
    Precomputed,
    _AnalyticBase,
    motion_bits,
    scale_model,
    suffix_on,
)
from .base import Controller, one_step_gain, riccati_pass, solve_dare
from .replan_feed import Feed, nbytes, views
from .residual import AdaptiveResidual
from .residual_plan import PlanRows, plan_rows

#: Stand-ins for the TV-LQ's gain and cost-to-go until the backward pass is complete.
STANDINS = ("iterate", "kept")

#: Default samples per slice.
DEFAULT_BUDGET = 4

#: Samples copied from the last plan (the shared end) that count as one computed sample of a slice.
COPY_WEIGHT = 8

#: The discretization (one ``zoh_series`` call, whose cost hardly depends on the number of matrices) runs on the
#: samples of up to this many linearization slices at once.
ZOH_BATCH = 2


def _copy(a: np.ndarray | None) -> np.ndarray | None:
    return None if a is None else a.copy()


def sliceable(controller: Controller) -> bool:
    """Whether ``controller``'s re-plan can be sliced (the model-based ones; ``adaptive-residual`` without a delay,
    the delay estimate or the payload-mass prior, whose precomputes need the whole reference: those re-plan at
    once)."""
    if isinstance(controller, AdaptiveResidual):
        return controller.delay == 0 and not controller.estimate_delay and controller.payload is None
    return isinstance(controller, _AnalyticBase)


class SlicedReplan:
    """The re-plan of ``controller`` onto ``reference``, precomputed ``budget`` samples per slice.

    Parameters
    ----------
    controller : a :func:`sliceable` controller, already running on a plan.
    reference : the new reference (checked by the caller), at the controller's period.
    budget : samples per slice (>= 1).
    standin : ``iterate`` or ``kept`` (see the module).
    at : the sample of the running reference at which the new one starts (its cost-to-go seeds the stand-in).
    running : the re-plan in progress, if any (its stand-in seeds this one; its last complete plan is reused).

    Notes
    -----
    The constructor does no work along the reference (O(1)); :meth:`prepare` (before ``compute(k)``) and
    :meth:`advance` (after ``observe(k)``) do the rest. ``done`` once the plan is installed; ``on_demand`` counts
    the steps whose sample was not ready and was computed in :meth:`prepare` (the first, normally).
    """

    #: Whether the planner also computes ``adaptive-residual``'s per-sample arrays (the loop then makes the records
    #: of them: :class:`~pinadapt.controllers.replan_ahead.AnnouncedReplan`).
    fed_records = False

    def __init__(self, controller: Controller, reference, *, budget: int, standin: str, at: int,
                 running: SlicedReplan | None = None, planner: Planner | None = None,
                 live: bool = True):  # fmt: skip
        c: Any = controller  # a model-based controller: _AnalyticBase or AdaptiveResidual
        self.controller = c
        self.planner = planner
        self._ticket: int | None = None  # the planner's job (the whole re-plan, in parts)
        self.feed: Feed | None = None
        self._fed_to = 0  # samples [0, _fed_to) may have been linearized by the planner (no A_c, B_c here)
        if running is not None:
            running.drop()
        self.done = False
        self.previous: Precomputed | None = None
        self.reference, self.budget, self.standin = reference, budget, standin
        self.riccati = isinstance(c, AdaptiveResidual) or bool(getattr(c, "riccati", False))
        self.residual = isinstance(c, AdaptiveResidual)
        self.P_tilde: np.ndarray | None = None  # the stand-in's cost-to-go, P~ (plays P(k+1))
        self.K_tilde: np.ndarray | None = None
        if running is not None and not running.done:
            self.previous = running.previous
            self.P_tilde, self.K_tilde = running.P_tilde, running.K_tilde
        else:
            self.previous = getattr(c, "precomputed", None)
            if self.riccati and self.previous is not None:
                i = min(max(at, 0), len(c.K) - 1)
                self.P_tilde, self.K_tilde = c.P_next[i], c.K[i]
        N1, n = len(reference.t), c.n
        p = 2 * n
        self.N1 = N1
        self.shared: int | None = None  # samples at the end equal to the last plan's (set by the first slice)
        self.linearized = 0  # samples [0, linearized) have u_n and A_c, B_c
        self.discretized = 0  # ... and A, B
        self.front = 0  # ... and their (stand-in or exact) gains and records: ready for compute()
        self.back: int | None = None  # samples [back, N1 - shared) are through the backward pass
        self.rows = 0  # samples [0, rows) have their final records (``adaptive-residual``)
        self.slices = self.on_demand = 0
        #: What the last slice did: ``first`` (the gains of the samples the first step discretized),
        #: ``linearize`` (and the gains of discretized samples), ``gains`` (those alone), ``discretize``, ``copy``,
        #: ``terminal`` (S of Eq. (20), one scipy DARE), ``backward``, ``finish`` or ``install``.
        self.last = ""
        self.u_n, self.A, self.B = np.empty((N1, n)), np.empty((N1, p, p)), np.empty((N1, p, n))
        self.A_c, self.B_c = np.empty((N1, p, p)), np.empty((N1, p, n))  # continuous time, SI
        self.K = np.empty((N1, n, p))
        self.P_next = np.empty((N1, p, p)) if self.riccati else None
        self.P0: np.ndarray | None = None
        self._P_chunk: np.ndarray | None = None  # P at the start of the backward pass's next chunk (its end)
        self._release: list = []  # the last plan's records, released a few per slice (at once: milliseconds)
        w = reference.q.shape[1] + 2 * n
        self._points = np.empty((N1, w), np.uint64)  # point_bits and motion_bits of the reference, row by row
        self._motion = np.empty((N1, w), np.uint64)
        self.K_out = np.empty((N1, n, p))  # the analytic controllers' K_si (SI), stand-in or exact
        self.samples: list = [None] * N1 if self.residual else []  # adaptive-residual's records
        self.det_c: list = [0.0] * N1 if self.residual and c.guards_rank else []  # ... their det(B' P B)
        if self.residual:
            self.PB, self.G, self.K_si = np.empty((N1, p, n)), np.empty((N1, n, p)), np.empty((N1, n, p))
            self.dets: list = [0.0] * N1 if c.guards_rank else []
        if live:  # (an announced re-plan goes live at its switch: replan_ahead.py)
            self._go_live()
        if planner is not None:
            self._submit()

    def _go_live(self) -> None:
        """The controller onto the new reference, on this re-plan's arrays (its learned state kept)."""
        c, ref = self.controller, self.reference
        if self.residual:
            assert isinstance(c, AdaptiveResidual)
            c.keeping(self._begin_residual)
        else:
            c.reference, c.period, c.u_n = ref, ref.period, self.u_n
            c.K_si = self.K_out

    def drop(self) -> None:
        """Stop the planner's work on this re-plan (superseded or complete)."""
        if self.planner is not None and self._ticket is not None:
            self.planner.discard(self._ticket)
            self._ticket = None

    def _begin_residual(self) -> None:
        c, ref = self.controller, self.reference
        assert isinstance(c, AdaptiveResidual)
        c.reference, c.period, c.u_n = ref, ref.period, self.u_n
        self._release = list(getattr(c, "samples", []))
        c.samples, c._det_n = self.samples, self.det_c  # filled by the forward phase
        c.start_run(ref)

    # ------------------------------------------------------------------ the control thread's hooks
    def prepare(self, k: int) -> None:
        """Before ``compute(k)``: sample k ready (normally it is: the slices run ahead)."""
        if self.done:
            return
        if self.shared is None:
            self._share()
        if self.front <= k:
            self.on_demand += 1
        while self.front <= k:
            if self.front >= self._own:
                self._copy(k + 1 - self.front)
                continue
            if self.linearized <= k:  # a slice ahead, so that the next step needs no second ZOH call
                self._linearize(k + 1 + self.budget - self.linearized)
            if self.discretized <= k:
                self._discretize()
            self._gains(k + 1)

    def advance(self, k: int) -> None:
        """After ``observe(k)``: one slice of the current phase; installs the plan after the last."""
        if self.done:
            return
        if self.shared is None:
            self._share()
        self.slices += 1
        if self._release:
            del self._release[-COPY_WEIGHT * self.budget :]
        if self.front < self.N1:
            self._forward(k)
        elif self.riccati and (self.back is None or self.back > 0):
            self._backward()
        elif self.residual and self.rows < self._own:
            self._finish()
        else:
            self._install()

    # ------------------------------------------------------------------ the phases
    @property
    def _own(self) -> int:
        """The samples computed for the new reference (those before the shared end)."""
        return self.N1 - (self.shared or 0)

    def _share(self) -> None:
        """How many samples at the end equal the last plan's (:func:`common_suffix` of the motion bits), compared
        from the end in blocks of 1, 2, 4, ... rows: a new motion, which differs at its last sample, costs a few
        calls, not a pass over the reference."""
        prev, ref = self.previous, self.reference
        L = 0
        if prev is not None and prev.motion is not None and prev.period == ref.period:
            if not (self.riccati and prev.P_next is None):
                L = suffix_on(prev.motion, ref)
        self.shared = L

    def _forward(self, k: int) -> None:
        """One forward slice after step k: discretize the linearized samples (one ZOH call on a batch of up to
        ZOH_BATCH slices' worth, earlier when step k + 2 + budget would need them); or linearize ``budget`` more
        and give ``budget`` discretized ones their gains; or copy the shared end. The first slice gives the samples
        the first step discretized their gains, so that step 1 finds its sample ready."""
        own, budget = self._own, self.budget
        pending = self.linearized - self.discretized
        if self.front >= own:
            self._copy(budget if self.residual else COPY_WEIGHT * budget)
        elif self.front <= k + 1:  # (after the first step: its sample and the next were discretized before it)
            if self.linearized <= k + 1:
                self._linearize(budget)
            if self.discretized <= k + 1:
                self._discretize()
            self._gains(self.discretized)
            self.last = "first"
        elif pending and (
            self.linearized == own or pending >= ZOH_BATCH * budget or self.discretized <= k + 2 + budget
        ):
            self._discretize()
        else:
            self.last = "gains"
            if self.linearized < own:
                self._linearize(budget)
            self._gains(min(self.discretized, self.front + budget))

    def _linearize(self, count: int) -> None:
        """u_n(k) (RNEA) and the continuous-time A_c(k), B_c(k) of the next ``count`` samples (a run of equal points
        (q_d, v_d, u_n), as in a hold, linearized once)."""
        self.last = "linearize"
        c, ref, lo = self.controller, self.reference, self.linearized
        hi = min(self._own, lo + count)
        feed = self.feed
        if feed is not None and feed.has("forward", lo, hi):  # (A, B too: _discretize takes them)
            rows = slice(lo, hi)
            self.u_n[rows], self._points[rows], self._motion[rows] = (
                feed.u_n[rows],
                feed.points[rows],
                feed.motion[rows],
            )
            self.linearized = self._fed_to = hi
            return
        rnea, model, data = pin.rnea, c.model.model, c.model.data
        for k in range(lo, hi):
            self.u_n[k] = rnea(model, data, ref.q[k], ref.v[k], ref.a[k])
        first = max(lo - 1, 0)  # compared with the sample before the slice
        bits = np.concatenate((ref.q[first:hi], ref.v[first:hi], self.u_n[first:hi]), axis=1).view(np.uint64)
        self._points[lo:hi] = bits[lo - first :]  # (the rows of point_bits)
        self._motion[lo:hi] = motion_bits(ref, slice(lo, hi))
        new = np.any(bits[1:] != bits[:-1], axis=1)
        if not lo:
            new = np.concatenate(([True], new))
        elif self._fed_to >= lo:  # the sample before came from the planner without its A_c, B_c: linearized anew
            new[0] = True
        distinct = lo + np.flatnonzero(new)
        if len(distinct):
            self.A_c[distinct], self.B_c[distinct] = c.model.linearize_many(
                ref.q[distinct], ref.v[distinct], self.u_n[distinct]
            )
        for j in (lo + np.flatnonzero(~new)).tolist():  # a repeated point: the matrices of the sample before
            self.A_c[j], self.B_c[j] = self.A_c[j - 1], self.B_c[j - 1]
        self.linearized = hi

    def _discretize(self) -> None:
        """A(k), B(k) (ZOH or Euler, controller units) of the samples linearized since the last call: one call,
        whose cost hardly depends on the number of matrices."""
        self.last = "discretize"
        c, rows, feed = self.controller, slice(self.discretized, self.linearized), self.feed
        if feed is not None and feed.has("forward", rows.start, rows.start + 1):  # the rows that have come
            fed = slice(rows.start, min(rows.stop, feed.forward))  # (those linearized from the feed among them)
            self.A[fed], self.B[fed] = feed.A[fed], feed.B[fed]
            self.discretized = fed.stop
            if fed.stop == rows.stop:
                return
            rows = slice(fed.stop, rows.stop)  # linearized here: discretized here
        A, B = discretize(self.A_c[rows], self.B_c[rows], self.reference.period, c.discretization)  # own bits each
        self.A[rows], self.B[rows] = scale_model(A, B, c.scale)
        self.discretized = self.linearized

    def _gains(self, hi: int) -> None:
        """The gains of the discretized samples front..hi-1: the one-step gain (Eq. 23), exact; or the TV-LQ's
        stand-in (and ``adaptive-residual``'s records with it)."""
        c, rows = self.controller, slice(self.front, hi)
        if hi <= self.front:
            return
        feed = self.feed
        if not self.riccati:
            if feed is not None and feed.has("standin", self.front, hi):
                self.K[rows] = feed.K_s[rows]
            else:
                self.K[rows] = one_step_gain(self.A[rows], self.B[rows], c.Q, c.R)  # stacked, each its own bits
            self.K_out[rows] = self.K[rows] * c.scale[None, None, :]
        else:
            self._stand_in(rows)
        self.front = hi

    def _stand_in(self, rows: slice) -> None:
        """The stand-in gains (and ``adaptive-residual``'s records with them) of the samples ``rows``."""
        c, lo, hi = self.controller, rows.start, rows.stop
        assert self.P_tilde is not None and self.K_tilde is not None  # (a plan always precedes a re-plan)
        m = hi - lo
        if self.standin == "kept":
            K = np.broadcast_to(self.K_tilde, (m,) + self.K_tilde.shape)
            P = np.broadcast_to(self.P_tilde, (m,) + self.P_tilde.shape)
        elif self.feed is not None and self.feed.P_s is not None and self.feed.has("standin", lo, hi):
            K, P = self.feed.K_s[rows], self.feed.P_s[rows]
            self.P_tilde, self.K_tilde = self.feed.P_tilde_after(hi), K[-1]
        else:  # one Riccati step (Eqs. 18-19) per sample, forward in k: the pass over the samples reversed
            K_r, P_r, self.P_tilde = riccati_pass(self.A[rows][::-1], self.B[rows][::-1], c.Q, c.R, self.P_tilde)
            K, P = K_r[::-1], P_r[::-1]
            self.K_tilde = K[-1]
        if self.residual:
            plan = plan_rows(self.reference, self.u_n[rows], self.A[rows], self.B[rows], K, P, c.scale,
                             same_space=c._same_space, lo=lo, dets=c.guards_rank)  # fmt: skip
            self.samples[rows] = plan.samples
            if plan.det_n:
                self.det_c[rows] = plan.det_n
        else:
            self.K_out[rows] = K * c.scale[None, None, :]

    def _copy(self, count: int) -> None:
        """The next ``count`` samples of the shared end: u_n, A, B, K and P(k+1) from the last plan (and
        ``adaptive-residual``'s final records of them)."""
        self.last = "copy"
        c, ref, lo = self.controller, self.reference, self.front
        hi = min(self.N1, lo + count)
        rows, prev = slice(lo, hi), self.previous
        assert prev is not None
        src = slice(len(prev.points) - self.N1 + lo, len(prev.points) - self.N1 + hi)
        w = ref.q.shape[1] + ref.v.shape[1]
        self.u_n[rows] = prev.points[src, w:].view(np.float64)
        self.A[rows], self.B[rows], self.K[rows] = prev.A[src], prev.B[src], prev.K[src]
        assert prev.motion is not None  # (a shared end was found on it)
        self._points[rows], self._motion[rows] = prev.points[src], prev.motion[src]
        if self.P_next is not None and prev.P_next is not None:
            self.P_next[rows] = prev.P_next[src]
        if self.residual:
            self._records(rows)
        else:
            self.K_out[rows] = self.K[rows] * c.scale[None, None, :]
        self.front = self.linearized = self.discretized = hi

    def _records(self, rows: slice) -> None:
        """``adaptive-residual``'s final records of ``rows`` (exact gains), in place of any stand-in ones."""
        c = self.controller
        assert self.P_next is not None
        plan = plan_rows(self.reference, self.u_n[rows], self.A[rows], self.B[rows], self.K[rows],
                         self.P_next[rows], c.scale, same_space=c._same_space, lo=rows.start,
                         dets=c.guards_rank)  # fmt: skip
        self.PB[rows], self.G[rows], self.K_si[rows] = plan.PB, plan.G, plan.K_si
        self.samples[rows] = plan.samples
        if plan.det_n:
            self.dets[rows] = self.det_c[rows] = plan.det_n

    def _solve_terminal(self) -> np.ndarray:
        """S of Eq. (20): from the planner's backward pass if it has come (its P(N+1)), else one scipy call here."""
        c, feed, own = self.controller, self.feed, self._own
        if feed is not None and feed.has("backward", own - 1, own):
            return feed.P_next[own - 1]
        if feed is not None and feed.S is not None:
            A, B, S = feed.S
            if np.array_equal(A, self.A[-1]) and np.array_equal(B, self.B[-1]):
                return S
        return solve_dare(self.A[-1], self.B[-1], c.Q, c.R)  # S of Eq. (20): one indivisible call

    def _submit(self) -> None:
        """Hand the planner the whole job (:func:`~pinadapt.controllers.replan_feed.plan_parts`)."""
        c, ref, prev = self.controller, self.reference, self.previous
        assert self.planner is not None
        self._share()
        own, L = self._own, self.shared or 0
        P_start = None
        if self.riccati and L and prev is not None and prev.P_next is not None:
            M = len(prev.points)
            P_start = prev.P_next[M - L - 1] if L < M else prev.P0
        job = {"q": ref.q[:own], "v": ref.v[:own], "a": ref.a[:own], "period": ref.period, "own": own,
               "discretization": c.discretization, "scale": c.scale.copy(), "Q": c.Q, "R": c.R, "riccati": self.riccati,
               "standin": self.standin, "P_tilde": _copy(self.P_tilde), "P_start": _copy(P_start)}  # fmt: skip
        records = self.residual and self.fed_records
        if records:
            job.update(records=True, same_space=c._same_space, dets=c.guards_rank)
        job["layout"] = shape = (self.N1, c.n, self._points.shape[1], self.riccati, records)
        offset, buffer = self.planner.region(nbytes(shape))
        job["region"] = (offset, len(buffer))
        self._ticket = self.planner.submit("plan", id(c.model.model), job)
        self.feed = Feed(self.planner, self._ticket, views(buffer, shape), self.riccati, own)

    def _backward(self, count: int | None = None) -> None:
        """A chunk of ``count`` (default ``budget``) steps of the Riccati pass, backward from the end of the samples
        computed; first its start P (the kept cost-to-go at the shared end, or S = DARE, Eq. (20), a slice of its
        own)."""
        c, own = self.controller, self._own
        assert self.P_next is not None
        self.last = "backward"
        if self.back is None:
            prev = self.previous
            if self.shared and prev is not None and prev.P_next is not None:
                M, L = len(prev.points), self.shared
                self._P_chunk = prev.P_next[M - L - 1] if L < M else prev.P0
            else:
                self._P_chunk = self._solve_terminal()
                self.last = "terminal"
            self.back = own
            if own == 0:
                self.P0 = self._P_chunk
            return
        hi = self.back
        lo = max(0, hi - (count or self.budget))
        assert self._P_chunk is not None
        feed = self.feed
        if feed is not None and feed.has("backward", lo, hi):
            K, P_next, P0 = feed.K[lo:hi], feed.P_next[lo:hi], feed.P_before(lo)
        else:
            K, P_next, P0 = riccati_pass(self.A[lo:hi], self.B[lo:hi], c.Q, c.R, self._P_chunk)
        self.K[lo:hi], self.P_next[lo:hi] = K, P_next
        self._P_chunk = P0
        self.back = lo
        if lo == 0:
            self.P0 = P0

    def _finish(self, count: int | None = None) -> None:
        """``adaptive-residual``: the final records of the next ``count`` (default ``budget``) computed samples (the
        pass is complete, so from here their gains are the exact ones)."""
        self.last = "finish"
        lo = self.rows
        hi = min(self._own, lo + (count or self.budget))
        self._records(slice(lo, hi))
        self.rows = hi

    def _install(self) -> None:
        """The plan, installed at once as the controller's (the arrays a :meth:`Controller.replan` would install)."""
        self.last = "install"
        c, ref = self.controller, self.reference
        pre = Precomputed(self._points, ref.period, self.A, self.B, self.K, self.P_next, self.P0, self._motion)
        if self.residual:
            c.use_plan(pre, PlanRows(self.PB, self.G, self.K_si, self.dets, self.samples))
        else:
            # K_si, the K_out the controller runs on: the one-step gains and the shared end's are exact there
            # already (K * scale, computed by their slices); the TV-LQ's new samples give their stand-ins way
            if self.riccati:
                own = slice(0, self._own)
                self.K_out[own] = self.K[own] * c.scale[None, None, :]
            c.use_plan(pre, K_si=self.K_out)
        self.done = True
        self.drop()
