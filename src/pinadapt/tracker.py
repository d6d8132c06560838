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
  ``budget=None`` re-plans at once (the whole precompute in the call).

Inputs are validated at the boundary: q must have nq entries, v and tau nv, all finite; otherwise an
:class:`~pinadapt.InvalidParameterError` names the argument and the problem. A non-finite torque from the
controller raises :class:`~pinadapt.DivergenceError`.
"""

from __future__ import annotations

import math

import numpy as np

from . import validation as val
from .controllers import Controller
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
        self.transition = 0
        self.k = -1
        self.unreported = 0
        self.replans = 0
        self.holding = False
        self._start(reference, val.scalar("t0", t0), fresh=True)

    def _start(self, reference: Reference, t0: float, *, fresh: bool) -> None:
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
        """Whether a re-plan's precompute is still in progress (the controller runs on the stand-in gain)."""
        return self._replanning is not None

    def replan(self, reference: Reference, t: float | None = None) -> None:
        """Follow ``reference`` from time t [s] (its sample 0; default the next period), keeping what was learned."""
        if not isinstance(reference, Reference):
            raise InvalidParameterError("reference", type(reference).__name__, "expected a pinadapt Reference")
        if abs(reference.period - self.period) > 1e-6 * self.period:
            raise InvalidParameterError(
                "reference period",
                reference.period,
                f"the tracker runs every {self.period * 1e3:g} ms, the new reference every "
                f"{reference.period * 1e3:g} ms",
            )
        if self._pending is not None:
            self.applied(self._pending)
            self.unreported += 1
        start = self.t0 + (self.k + 1) * self.period if t is None else val.scalar("t", t)
        self._start(reference, start, fresh=False)
        self.holding = False
        self.replans += 1
