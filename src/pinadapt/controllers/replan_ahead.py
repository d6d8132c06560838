"""A re-plan announced ahead of its switch: :class:`AnnouncedReplan` (``Tracker.replan(reference, lead=H)``).

An immediate re-plan (:class:`~pinadapt.controllers.replanning.SlicedReplan`) must have sample k of the new
reference linearized before ``compute(k)``, so its first periods carry a linearization, a ZOH call and the gains
(milliseconds), and the TV-LQ's gains are a stand-in until the whole backward pass is done. Announced H periods
ahead, the controller keeps following the running reference (and its plan: nothing changes for it) while the new
plan is computed beside it, and the new plan goes live at the announced sample, whole: from there the controller
runs on exactly the arrays, and with exactly the learned state, that an immediate ``Controller.replan`` at that
sample would give, so the torques after the switch are those of ``Tracker(..., budget=None)`` re-planned at that
sample, bit for bit (``tests/test_replan_ahead.py``), however the work was spread and whoever did it.

The work, in slices of ``budget`` samples, one slice a period after the command has gone out (the same arithmetic
as :class:`SlicedReplan`, whose steps this reuses; no stand-in): linearize (RNEA and the A_c, B_c of ``budget``
samples), discretize (one ZOH call on up to ZOH_BATCH slices' samples), the one-step gain (``onestep-analytic``),
the shared end's copy, S of Eq. (20) (one scipy DARE), the backward pass (``budget`` steps), ``adaptive-residual``'s
records (``budget`` samples). With a planner process (:mod:`~pinadapt.controllers.replan_feed`) the slices take the
rows that have come (up to FED_ROWS = 8 samples a period: copies) and wait for the others, computing them
themselves only when the periods left before the switch would not suffice for the slices left
(:meth:`AnnouncedReplan.slices_left`); the records stay the loop's. Whatever is missing at the switch is computed
in the switch's period (the same numbers, only slower). After the switch the old plan's records are released a few
per period (their deallocation at once costs milliseconds).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..planner import Planner
from .analytic import Precomputed
from .base import Controller
from .replanning import COPY_WEIGHT, ZOH_BATCH, SlicedReplan
from .residual_plan import PlanRows, Sample

#: The arrays of ``adaptive-residual``'s run logs (:meth:`~pinadapt.controllers.residual_step.ResidualSteps.run_logs`).
LOGS = 5

#: Rows taken from the planner's shared memory a slice (a message carries up to 32: copied in pieces, the cost
#: of a copy, page faults included, grows with its rows).
FED_ROWS = 8

#: The controller's arrays of the old plan (and run) that the switch replaces, released one a period after it.
OLD = ("precomputed", "A", "B", "K", "K_si", "P_next", "PB", "G", "_state_log", "_err_log", "_E_log", "_comp")


def _ceil(x: int, d: int) -> int:
    return -(-max(x, 0) // d)


class AnnouncedReplan(SlicedReplan):
    """The re-plan of ``controller`` onto ``reference`` going live at sample ``switch`` of the running reference.

    Parameters
    ----------
    controller : a :func:`~pinadapt.controllers.replanning.sliceable` controller, running on a plan.
    reference : the new reference (checked by the caller), at the controller's period.
    budget : samples per slice (>= 1).
    switch : the sample of the running reference at which the new one's sample 0 is.
    planner : the planner process, if any.

    Notes
    -----
    The constructor does no work along the reference and leaves the controller alone; :meth:`advance` (after
    each ``observe``) does a slice; :meth:`go_live` (at the switch, before ``compute``) completes what is missing
    and installs. ``installed`` from then on, ``done`` once the old plan's records are released; ``on_demand``
    counts the slices done in the switch's period.
    """

    fed_records = True

    def __init__(self, controller: Controller, reference, *, budget: int, switch: int,
                 planner: Planner | None = None):  # fmt: skip
        super().__init__(controller, reference, budget=budget, standin="none", at=0, planner=planner, live=False)
        if self.feed is not None:
            self.feed.pulls = 0  # one message received a period (:meth:`_fed`), not more in each check
        self.switch = switch
        self.ready = self.installed = False
        self._logs: list = []  # adaptive-residual's run logs, allocated by slices before the switch
        self._log_maker: Any = None
        self._old: list = []  # what the switch replaced, released one a period after the records
        self._mine: dict = {}  # the loop's copies of the planner's record arrays (adaptive-residual)

    # ------------------------------------------------------------------ the control thread's hooks
    def advance(self, k: int) -> None:
        """After ``observe(k)``: one slice (k: the running reference's sample before the switch, the new one's
        after it)."""
        if self.done:
            return
        if self.installed:  # the records a few a period, then the arrays one a period
            self.last = "release"
            if self._release:
                del self._release[-COPY_WEIGHT * self.budget :]
            else:
                self._old.pop()
            self.done = not (self._release or self._old)
            return
        if self.ready:
            self.last = "ready"
            return
        self.slices += 1
        if self.feed is not None:
            took = self._fed()
            if took == "done":
                return
            if took == "wait" and self.slices_left(fed=True) < self.switch - k - 1:
                self.last = "wait"
                return
        self._slice()

    def adopt(self, other: SlicedReplan) -> None:
        """Release in this job's periods what ``other`` has not released yet: its last plan's records, and the
        arrays an announced job replaced (or a superseded re-plan itself, with its arrays)."""
        self._release += other._release
        other._release = []
        if isinstance(other, AnnouncedReplan):
            self._old += other._old
            other._old = []
        else:
            self._old.append(other)

    def go_live(self) -> None:
        """At the switch: complete what is missing (counted in ``on_demand``) and install the plan."""
        if self.shared is None:
            self._share()
        if self.feed is not None:
            self.feed.pulls = 2  # (late: whatever has come is taken)
        while not self.ready:
            self.on_demand += 1
            self._slice()
        c, ref = self.controller, self.reference
        pre = Precomputed(self._points, ref.period, self.A, self.B, self.K, self.P_next, self.P0, self._motion)
        # The old plan's arrays and records, released after the switch (at once: a millisecond of page unmapping)
        self._old += [getattr(c, a, None) for a in OLD]
        self._release += getattr(c, "samples", None) or []
        if self.residual:
            rows = PlanRows(self.PB, self.G, self.K_si, self.dets, self.samples)

            def start() -> None:  # what Controller.replan does, on this plan
                c.reference, c.period, c.u_n = ref, ref.period, self.u_n
                c.use_plan(pre, rows)
                c.start_run(ref, tuple(self._logs))

            c.keeping(start)
        else:
            c.reference, c.period, c.u_n = ref, ref.period, self.u_n
            c.use_plan(pre, K_si=self.K_out)  # (K_si filled by the slices: the bits of K * scale)
        self.installed, self.last = True, "install"
        self.drop()

    # ------------------------------------------------------------------ the slices
    def slices_left(self, fed: bool = False) -> int:
        """The slices still to do in the loop: computing every row here, or (``fed``) taking the planner's rows as
        soon as they come (up to FED_ROWS samples a slice)."""
        own, b = self._own, self.budget
        if fed:
            n = (2 if self.riccati else 3) * _ceil(own - self.linearized, FED_ROWS)
        else:
            n = _ceil(own - self.linearized, b) + _ceil(own - self.discretized, ZOH_BATCH * b)
            if not self.riccati:
                n += _ceil(own - self.front, ZOH_BATCH * b)
        n += _ceil(self.N1 - max(self.front, own), b if self.residual else COPY_WEIGHT * b)
        if self.riccati:
            n += (self.back is None) + _ceil(own if self.back is None else self.back, FED_ROWS if fed else b)
        if self.residual:
            n += _ceil(own - self.rows, FED_ROWS if fed else b) + LOGS - len(self._logs)
        return n + 1

    def _slice(self) -> None:
        """One slice computed here: the next step of the first phase not complete."""
        if self.shared is None:
            self._share()
        own, b = self._own, self.budget
        if self.front < own:
            pending = self.linearized - self.discretized
            if not self.riccati and self.front < self.discretized:
                self._gains(self.discretized)  # the one-step gain (Eq. 23) of the discretized samples
                self.last = "gains"
            elif self.linearized < own and pending < ZOH_BATCH * b:
                self._linearize(b)
            else:
                self._discretize()
                if self.riccati:
                    self.front = self.discretized
        elif self.front < self.N1:
            self._copy(b if self.residual else COPY_WEIGHT * b)
        elif self.riccati and (self.back is None or self.back > 0):
            self._backward()
        elif self.residual and self.rows < own:
            self._finish()
        elif self.residual and len(self._logs) < LOGS:  # the run's logs, one array a slice
            if self._log_maker is None:
                self._log_maker = self.controller.run_logs(self.reference.steps)
            self._logs.append(next(self._log_maker))
            self.last = "logs"
        else:
            self.ready, self.last = True, "ready"

    def _backward(self, count: int | None = None) -> None:
        """The base's backward chunk, and for the analytic controllers the chunk's K in SI (K_si, as ``use_plan``
        would compute it at once)."""
        hi = self.back
        super()._backward(count)
        if not self.residual and hi is not None:
            rows = slice(self.back, hi)
            self.K_out[rows] = self.K[rows] * self.controller.scale[None, None, :]

    def _take_records(self, rows: slice) -> None:
        """``adaptive-residual``'s final records of ``rows`` from the planner's arrays (copied: the shared memory is
        the planner's again after the switch), the records those of :meth:`_records` to the bit."""
        feed, c = self.feed, self.controller
        assert feed is not None and self.P_next is not None
        shm, mine = feed.shm, self._mine
        if not mine:  # the loop's arrays of the records (allocated once; their pages as they are written)
            for name in ("minus_K", "minus_G", "B0", "IAB", "x_ref"):
                mine[name] = np.empty_like(shm[name])
        for name in mine:
            mine[name][rows] = shm[name][rows]
        self.PB[rows], self.G[rows], self.K_si[rows] = shm["PB"][rows], shm["G"][rows], shm["K_si"][rows]
        m = rows.stop - rows.start
        x_ref = list(mine["x_ref"][rows]) if c._same_space else [None] * m
        columns = (list(self.u_n[rows]), x_ref, list(mine["minus_K"][rows]), list(mine["minus_G"][rows]),
                   list(mine["B0"][rows]), list(self.P_next[rows]), list(mine["IAB"][rows]))  # fmt: skip
        self.samples[rows] = list(map(Sample._make, zip(*columns, strict=True)))
        if c.guards_rank:
            self.dets[rows] = self.det_c[rows] = list(shm["det_n"][rows].copy())
        self.rows = rows.stop

    def _fed(self) -> str:
        """One slice from what the planner has sent: ``done`` if it took rows, ``wait`` if the rows it needs have
        not come, ``loop`` if the phase is the loop's own (the shared end's copy, the records, the install)."""
        feed, own = self.feed, self._own
        assert feed is not None
        if self.shared is None:
            self._share()
        feed.pull(1)
        self.last = "fed"
        if self.front < own:  # one copy a slice, of up to FED_ROWS rows
            if self.riccati:
                self.front = self.discretized
            if self.discretized < self.linearized <= feed.forward:
                self._discretize()
            elif not self.riccati and self.front < min(self.discretized, feed.standin):
                self._gains(min(self.discretized, feed.standin, self.front + FED_ROWS))
            elif feed.forward > self.linearized:
                self._linearize(min(feed.forward - self.linearized, FED_ROWS))
            else:
                return "wait"
            if self.riccati:
                self.front = self.discretized
            self.last = "fed"
            return "done"
        if self.residual and self.back == 0 and self.front >= self.N1 and self.rows < own:
            hi = min(own, self.rows + FED_ROWS)
            if not feed.has("records", self.rows, hi):
                return "wait"
            self._take_records(slice(self.rows, hi))
            self.last = "fed"
            return "done"
        if self.front < self.N1 or not self.riccati or self.back == 0:
            return "loop"
        if self.back is None:
            if self.shared:
                return "loop"
            if feed.S is None and not feed.has("backward", own - 1, own):
                return "wait"
            self._backward()  # S from the planner
            self.last = "fed"
            return "done"
        lo = feed.backward
        if lo is not None and lo == 0 and feed.P0 is None:
            lo = 1  # (P(0) not come yet: the rows above it are)
        if lo is None or lo >= self.back:
            return "wait"
        self._backward(self.back - max(lo, self.back - FED_ROWS))
        self.last = "fed"
        return "done"
