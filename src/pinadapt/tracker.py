"""pinadapt's controllers in one's own loop (a real robot, another simulator): :class:`Tracker`.

The protocol of every controller (:class:`pinadapt.Controller`) is ``reset(reference)``, then each sampling period
k ``compute(k, q, v) -> (tau_ff, tau_fb)`` and ``observe(k, tau_applied)``. :class:`Tracker` wraps it for a loop
that has a clock instead of a step counter, and checks what it is handed:

- ``tau = tracker.torque(t, q, v)`` looks the reference up by time: t [s] is mapped to the nearest sample
  k = round((t - t0) / T), and must lie within ``tolerance`` periods of it (default 0.25 T; a clock that drifts
  further is refused, naming t and the nearest sample). Samples are used in order, each once: a skipped or repeated
  period is refused (the identification assumes consecutive samples).
- ``tracker.applied(tau)`` reports the torque the drives actually applied in that period (after their limits).
  If it is not reported before the next ``torque()``, the commanded torque is taken as applied and
  ``tracker.unreported`` counts how often that happened.
- After the reference's last sample the reference holds its last position at rest (velocity and acceleration 0):
  the tracker re-plans to a hold of ``hold`` seconds (default 1 s), again when that hold runs out, keeping what the
  controller has learned. ``tracker.holding`` says whether it is holding.
- ``tracker.replan(reference, t)`` switches to a new reference whose sample 0 is at time t (default: the next
  period), keeping what the controller has learned (:meth:`pinadapt.Controller.replan`: the residual estimate and
  its covariance for ``adaptive-residual``, the identified A, B for ``adaptive``). For the model-based controllers
  the call does no work along the new reference: its precompute runs ``budget`` samples per period inside
  ``torque()`` and ``applied()``, on a stand-in gain until it is complete
  (:class:`~pinadapt.controllers.replanning.SlicedReplan`; ``tracker.replanning`` is True meanwhile).
  ``budget=None`` re-plans at once (the whole precompute in the call). ``replan(reference, lead=H)`` (or a t
  ahead) announces it: the running reference is followed H more periods while the new plan is computed, which
  goes live whole at the switch, the torques from there those of an immediate re-plan at that sample, bit for bit
  (:class:`~pinadapt.controllers.replan_ahead.AnnouncedReplan`; :meth:`Tracker.lead_needed`).

Inputs are validated at the boundary: q must have nq entries, v and tau nv, all finite; otherwise an
:class:`~pinadapt.InvalidParameterError` names the argument and the problem. A non-finite torque from the
controller raises :class:`~pinadapt.DivergenceError`.
"""

from __future__ import annotations

import math

import numpy as np

from . import validation as val
from .controllers import Controller
from .controllers.replan_ahead import AnnouncedReplan
from .controllers.replanning import DEFAULT_BUDGET, STANDINS, SlicedReplan, sliceable
from .exceptions import DivergenceError, InvalidParameterError
from .planner import Planner
from .trajectory import Reference, check_reference

#: Where a sliced re-plan's indivisible call runs (:class:`Tracker`'s ``planner``).
PLANNERS = ("loop", "process")


def hold_reference(reference: Reference, samples: int) -> Reference:
    """``samples`` + 1 samples at ``reference``'s last position, at rest, at its period."""
    T = reference.period
    n1 = samples + 1
    zeros = np.zeros((n1, reference.v.shape[1]))
    return Reference(
        t=np.arange(n1) * T,
        q=np.repeat(reference.q[-1:], n1, axis=0),
        v=zeros,
        a=zeros.copy(),
        theta=np.repeat(reference.theta[-1:], n1, axis=0),
        period=T,
    )


class Tracker:
    """A controller driven by one's own loop: ``tau = torque(t, q, v)``, ``applied(tau)``, ``replan(reference)``.

    Parameters
    ----------
    controller : Controller
        A controller on the nominal model (e.g. ``make_controller(name, model)``).
    reference : Reference
        The motion at the loop's period (the controller is reset on it here).
    t0 : float
        The time [s] of the reference's sample 0 on the caller's clock (default 0).
    tolerance : float
        How far t may be from the nearest sample, in periods, in [0, 0.5) (default 0.25).
    hold : float
        Length [s] of each hold segment after the end (default 1 s).
    budget : int or None
        Samples of a re-plan's precompute per control period (default 4, >= 1), or None: re-plan at once.
    standin : str
        The gain used until a re-plan's precompute is complete: ``iterate`` (default) or ``kept``
        (:mod:`~pinadapt.controllers.replanning`).
    planner : str
        Where a sliced re-plan's arithmetic runs: ``loop`` (default: in the slices) or ``process``: also in a
        :class:`~pinadapt.planner.Planner` process beside the loop, started here and stopped by :meth:`close`
        (or a ``with`` block, or at exit), whose results the slices take when they have come
        (:mod:`~pinadapt.controllers.replan_feed`: the same schedule and the same bits, a smaller cost).

    Attributes
    ----------
    k : int
        The sample of the last ``torque()`` in the current reference (-1 before the first).
    unreported : int
        Periods whose applied torque was not reported (the command was taken as applied).
    holding : bool
        Whether the reference has ended and the tracker holds its last position.
    replans : int
        Number of re-plannings (including the holds).
    transition : int
        Periods of the last re-plan run while its precompute was in progress (0 when re-planned at once).
    """

    def __init__(self, controller: Controller, reference: Reference, *, t0: float = 0.0, tolerance: float = 0.25,
                 hold: float = 1.0, budget: int | None = DEFAULT_BUDGET, standin: str = "iterate",
                 planner: str = "loop"):  # fmt: skip
        if not isinstance(controller, Controller):
            raise InvalidParameterError("controller", type(controller).__name__, "expected a pinadapt Controller")
        if not isinstance(reference, Reference):
            raise InvalidParameterError("reference", type(reference).__name__, "expected a pinadapt Reference")
        self.controller = controller
        self.model = controller.model
        self.tolerance = val.scalar("tolerance", tolerance, low=0.0, high=0.5, high_open=True)
        self.hold = val.positive("hold", hold)
        self.budget = None if budget is None else val.integer("budget", budget, low=1)
        self.standin = val.choice("standin", standin, STANDINS)
        self.planner: Planner | None = None
        if val.choice("planner", planner, PLANNERS) == "process" and self.budget is not None:
            self.planner = Planner()  # its start-up (an interpreter, numpy, scipy) paid here, not in a period
            self.planner.submit("model", id(self.model.model), self.model.model)  # the arm, once
        self._replanning: SlicedReplan | None = None
        #: An announced re-plan: (its switch sample in the running reference, the reference, its t0, its job or
        #: None when it re-plans at once at the switch).
        self._announced: tuple[int, Reference, float, AnnouncedReplan | None] | None = None
        self._releasing: AnnouncedReplan | None = None  # an installed announced re-plan releasing the old records
        self.transition = 0
        self.k = -1
        self.unreported = 0
        self.replans = 0
        self.holding = False
        self._start(reference, val.scalar("t0", t0), fresh=True)

    def _start(self, reference: Reference, t0: float, *, fresh: bool, checked: bool = False) -> None:
        if not checked:
            check_reference(reference, self.model)
        running, self._replanning = self._replanning, None
        if fresh:
            self.controller.reset(reference)
        elif self.budget is None or not sliceable(self.controller):
            self.controller.replan(reference)
        else:
            self._replanning = SlicedReplan(self.controller, reference, budget=self.budget, standin=self.standin,
                                            at=self.k + 1, running=running, planner=self.planner)  # fmt: skip
        self.transition = 0
        self.reference, self.t0, self.period = reference, t0, reference.period
        self.k = -1
        self._pending: np.ndarray | None = None  # the command of step k while its applied torque is not reported

    # ------------------------------------------------------------------ the loop
    def step_of(self, t: float) -> int:
        """The sample k of time t [s] in the current reference (checked against the tolerance)."""
        t = val.scalar("t", t)
        x = (t - self.t0) / self.period
        k = int(math.floor(x + 0.5))
        if abs(x - k) > self.tolerance:
            raise InvalidParameterError(
                "t",
                t,
                f"is {abs(x - k):.3f} periods from the nearest sample (k = {k}, t = {self.t0 + k * self.period:.6g} s);"
                f" the tolerance is {self.tolerance:g} periods of T = {self.period:g} s",
            )
        return k

    def torque(self, t: float, q, v) -> np.ndarray:
        """The torque command (nv,) [N m] for the measured state (q (nq,), v (nv,)) at time t [s]."""
        q = val.vector("q", q, self.model.nq)
        v = val.vector("v", v, self.model.nv)
        k = self.step_of(t)
        if self._pending is not None:
            self.applied(self._pending)  # not reported: the command counts as applied
            self.unreported += 1
        if self._announced is not None and k == self._announced[0] == self.k + 1:  # an announced re-plan's switch
            self._switch()
            k = self.step_of(t)
        if k >= self.reference.steps:  # past the last step of this reference: hold its last position
            end = self.t0 + self.reference.steps * self.period
            self._start(hold_reference(self.reference, max(1, round(self.hold / self.period))), end, fresh=False)
            self.holding = True
            self.replans += 1
            k = self.step_of(t)
        if k != self.k + 1:
            if k < 0:
                problem = f"is before the reference starts (t0 = {self.t0:g} s)"
            elif k <= self.k:
                problem = f"is sample k = {k} again (the last was k = {self.k}): one torque() per period"
            else:
                problem = f"skips samples {self.k + 1}..{k - 1}: call torque() once every period T = {self.period:g} s"
            raise InvalidParameterError("t", t, problem)
        job = self._replanning
        if job is not None:
            job.prepare(k)  # sample k's share of a re-plan in progress (normally done already) and its stand-in gain
        if job is not None or self._announced is not None or self._releasing is not None:
            self.transition += 1
        ff, fb = self.controller.compute(k, q, v)
        tau = np.add(ff, fb)
        if not np.all(np.isfinite(tau)):
            raise DivergenceError(k, f"the controller returned a non-finite torque {tau}")
        self.k = k
        self._pending = tau
        return tau.copy()

    def applied(self, tau) -> None:
        """Report the torque (nv,) [N m] actually applied over the last period (after the drives' limits)."""
        if self.k < 0 or (self._pending is None):
            raise InvalidParameterError("applied", "tau", "report the applied torque once after each torque() call")
        tau = val.vector("tau", tau, self.model.nv)
        self.controller.observe(self.k, tau)
        self._pending = None
        ahead = self._announced[3] if self._announced is not None else self._releasing
        if ahead is not None:  # a slice of the announced re-plan, after the command has gone out
            ahead.advance(self.k)
            if ahead.done:
                self._releasing = None
            if ahead.last not in ("wait", "ready"):
                return
        job = self._replanning
        if job is not None:  # a slice of the re-plan in progress, after the command has gone out
            job.advance(self.k)
            if job.done:
                self._replanning = None

    def close(self) -> None:
        """Stop the planner process, if any (idempotent; also at the end of a ``with`` block and at exit)."""
        if self.planner is not None:
            self.planner.close()

    def __enter__(self) -> Tracker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def replanning(self) -> bool:
        """Whether a re-plan's work is still in progress: an immediate one's precompute (the controller runs on the
        stand-in gain), an announced one before its switch or releasing the old plan after it."""
        return self._replanning is not None or self._announced is not None or self._releasing is not None

    @property
    def announced(self) -> AnnouncedReplan | None:
        """The announced re-plan before its switch (None when there is none or it re-plans at once there)."""
        return None if self._announced is None else self._announced[3]

    def lead_needed(self, reference: Reference) -> int:
        """The periods an announced re-plan onto ``reference`` takes in the loop's slices (an upper estimate: with
        the planner process the loop waits for its rows instead; 0 when the controller re-plans at once)."""
        if self.budget is None or not sliceable(self.controller):
            return 0
        job = AnnouncedReplan(self.controller, reference, budget=self.budget, switch=0)  # (nothing computed)
        job._share()
        return job.slices_left()

    def _switch(self) -> None:
        """The announced re-plan's switch: its plan goes live (what is missing computed now)."""
        assert self._announced is not None
        _, reference, t0, job = self._announced
        self._announced = None
        if job is None:  # re-planned at once here
            self._start(reference, t0, fresh=False, checked=True)
            return
        running, self._replanning = self._replanning, None
        job.go_live()
        if running is not None:  # superseded: its records and arrays to release too
            running.drop()
            job.adopt(running)
        self._releasing = job
        self.reference, self.t0, self.period = reference, t0, reference.period
        self.k = -1
        self._pending = None

    def replan(self, reference: Reference, t: float | None = None, *, lead: int | None = None) -> None:
        """Follow ``reference`` from time t [s] (its sample 0; default the next period), keeping what was learned.

        With t later than the next period, or ``lead`` = H periods (t = the next period + H T), the re-plan is
        *announced*: the running reference is followed until t, the new plan is computed in the periods before
        (sliced, or by the planner process) and goes live at t, whole: the torques from t on are those of an
        immediate re-plan at t, bit for bit (:mod:`~pinadapt.controllers.replan_ahead`). t must be on the sample
        grid (within ``tolerance``) and at most at the running reference's end.
        """
        if not isinstance(reference, Reference):
            raise InvalidParameterError("reference", type(reference).__name__, "expected a pinadapt Reference")
        if abs(reference.period - self.period) > 1e-6 * self.period:
            raise InvalidParameterError(
                "reference period",
                reference.period,
                f"the tracker runs every {self.period * 1e3:g} ms, the new reference every "
                f"{reference.period * 1e3:g} ms",
            )
        if t is not None and lead is not None:
            raise InvalidParameterError("lead", lead, "give the switch as t or as lead, not both")
        if self._pending is not None:
            self.applied(self._pending)
            self.unreported += 1
        following = self.k + 1
        if lead is not None:
            switch = following + val.integer("lead", lead, low=0)
            start = self.t0 + switch * self.period
        elif t is None:
            switch, start = following, self.t0 + following * self.period
        else:
            start = val.scalar("t", t)
            switch = max(following, self.step_of(start))
        if self._announced is not None:  # superseded
            if self._announced[3] is not None:
                self._announced[3].drop()
            self._announced = None
        if switch > following:
            self._announce(reference, switch, start, "t" if lead is None else "lead")
        else:
            self._start(reference, start, fresh=False)
        self.holding = False
        self.replans += 1

    def _announce(self, reference: Reference, switch: int, start: float, name: str) -> None:
        if switch > self.reference.steps:
            end = self.t0 + self.reference.steps * self.period
            raise InvalidParameterError(
                name,
                start if name == "t" else switch - self.k - 1,
                f"switches at t = {start:.6g} s, after the running reference's end (t = {end:.6g} s, "
                f"{self.reference.steps - self.k - 1} periods ahead): announce a re-plan at most there",
            )
        check_reference(reference, self.model)
        job = None
        if self.budget is not None and sliceable(self.controller):
            job = AnnouncedReplan(self.controller, reference, budget=self.budget, switch=switch, planner=self.planner)
        self._announced = (switch, reference, start, job)
        if self._releasing is not None:  # (a job before still releasing: the new one takes its lists)
            if job is not None:
                job.adopt(self._releasing)
            self._releasing = None
        self.transition = 0
