"""The re-plan benchmark: :meth:`pinadapt.Tracker.replan` of the model-based controllers mid-motion.

Per robot and model-based controller, on the default motion, each figure the time of one ``Tracker.replan`` (the
tracker built, and the controller reset on the motion, untimed before each repetition):

``replan/<controller>/<robot>``
    onto a new motion that starts where the reference is at mid-motion (at rest there) and goes back to the start
    in half the motion's time: nothing of it coincides with the old reference, so it costs a reset of its length.
``replan-rest/<controller>/<robot>``
    onto the rest of the same motion from mid-motion: every sample coincides with the end of the old reference,
    so its linearization, gains and cost-to-go are reused (the same bits as a reset).
``replan-hold/<controller>/<robot>``
    onto the hold after the motion's end, the tracker holding already (what it does every ``hold`` seconds after
    the end): the same samples again.

Each carries ``floor_us`` = (N_new + 1) times ``floor/linearize`` of the robot timed beside it, as a reset does.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable

import numpy as np

from ..exceptions import PinadaptError
from ..runs import SimulationSettings, build
from ..tracker import Tracker, hold_reference
from ..trajectory import Reference, make_trajectory, sample_reference
from .entries import entry
from .floors import floor_functions
from .harness import BenchConfig, Timing, missing, summarize, time_calls

#: Controllers whose re-plan is benchmarked (those with a precomputation along the reference).
REPLAN_CONTROLLERS = ("onestep-analytic", "tvlqr-analytic", "adaptive-residual")


def replan_references(reference: Reference, robot) -> dict[str, Reference]:
    """The three new references of the entry for a motion ``reference`` of ``robot`` (a RobotModel): ``replan``,
    ``replan-rest``, ``replan-hold``."""
    half = reference.steps // 2
    T = reference.period
    back = make_trajectory("quintic", reference.theta[half], reference.theta[0], half * T / 2)
    tail = slice(half, None)
    return {
        "replan": sample_reference(back, T, half * T / 2, robot=robot),
        "replan-rest": Reference(
            reference.t[tail] - reference.t[half],
            reference.q[tail],
            reference.v[tail],
            reference.a[tail],
            theta=reference.theta[tail],
            period=T,
        ),
        "replan-hold": hold_reference(reference, reference.steps // 2),
    }


def time_replans(controller, old: Reference, new: Reference, repeat: int) -> np.ndarray:
    """Times [s] of ``Tracker.replan(new)``, each on a tracker freshly built on ``old`` (untimed)."""
    out = np.empty(repeat)
    perf = time.perf_counter
    enabled = gc.isenabled()
    gc.disable()
    try:
        for i in range(repeat + 1):  # the first is a warm-up
            tracker = Tracker(controller, old)
            t0 = perf()
            tracker.replan(new)
            if i:
                out[i - 1] = perf() - t0
    finally:
        if enabled:
            gc.enable()
    return out


@entry("replan")
def bench_replan(cfg: BenchConfig, log: Callable[[str], None]) -> list[Timing]:
    """``replan/...``, ``replan-rest/...`` and ``replan-hold/...`` for the model-based controllers of ``cfg``."""
    out: list[Timing] = []
    for robot in cfg.robots:
        for name in (c for c in cfg.controllers if c in REPLAN_CONTROLLERS):
            log(f"  replan {name} on {robot}")
            try:
                setup = build(
                    SimulationSettings(
                        robot=robot, controller=name, payload=cfg.payload.get(robot, 0.0), duration=cfg.duration
                    )
                )
                news = replan_references(setup.reference, setup.nominal)
            except PinadaptError as exc:
                out.append(missing(f"replan/{name}/{robot}", f"could not run: {exc}"))
                continue
            linearize = floor_functions(setup)["linearize"]
            floor = float(np.median(time_calls(linearize, cfg.floor_reps, max(1, cfg.floor_reps // 10)))) * 1e6
            for kind, new in news.items():
                old = new if kind == "replan-hold" else setup.reference
                times = time_replans(setup.controller, old, new, cfg.resets)
                t = summarize(f"{kind}/{name}/{robot}", times, n=setup.nominal.nv, note=f"{new.steps} steps")
                out.append(t.with_floor((new.steps + 1) * floor))
    return out
