"""The re-plan benchmark: :meth:`pinadapt.Tracker.replan` of the model-based controllers mid-motion.

Per robot and model-based controller, on the default motion, the tracker driving pinadapt's plant (stepped
untimed) through half the motion, then re-planned; each figure against ``floor_us`` = the median control period
(``torque()`` + ``applied()``) of the same tracker over the periods before the re-plan:

``replan/<controller>/<robot>``
    the ``Tracker.replan`` call onto a new motion from the reference's state at mid-motion (position and
    velocity) to the old goal in the old remaining time, by the quintic Hermite spline: nothing of it equals the
    old reference. The call only records the new reference; its precompute runs in the periods after.
``replan-period/<controller>/<robot>``
    the worst period (``torque()`` + ``applied()``) of that re-plan's transition (the periods while its
    precompute is sliced, 4 samples per slice), the terminal-weight slice excepted; the note gives the
    transition's length and the worst period per phase.
``replan-terminal/<controller>/<robot>``
    the period of that transition that solves S of Eq. (20) (one scipy DARE, indivisible; TV-LQ controllers).
``replan-process/...``, ``replan-period-process/...``, ``replan-terminal-process/...``
    the same with ``Tracker(..., planner="process")``: the planner process computes the re-plan beside the loop,
    the slices take what has come; the transition's periods start every T on the wall clock, as a real loop's
    (the planner runs at its own pace beside it).
``replan-ahead-period/<controller>/<robot>``, ``replan-ahead-period-process/...``
    the same new motion announced ahead (``Tracker.replan(new, lead=H)``, the switch at mid-motion, H the periods
    the loop's slices need, :meth:`Tracker.lead_needed`): the worst period (CPU time) from the call until the old
    plan is released, the switch's period included; in the loop, or with the planner process (its periods paced
    at T); the note gives H, the switch's period and the worst per slice kind.
``replan-rest/<controller>/<robot>``, ``replan-hold/<controller>/<robot>``
    the call onto the rest of the same motion from mid-motion, and onto the hold after the end again (the
    tracker holding already, as every ``hold`` seconds after the end): the shared end is reused.

Each figure is the median over ``resets`` repetitions (a fresh tracker each), the worst periods one per
repetition.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable

import numpy as np

from ..exceptions import PinadaptError
from ..runs import SimulationSettings, build
from ..tracker import Tracker, hold_reference
from ..trajectory import Reference, sample_reference
from ..waypoints import Waypoints
from .entries import entry
from .harness import BenchConfig, Timing, missing, summarize

#: Controllers whose re-plan is benchmarked (those with a precomputation along the reference).
REPLAN_CONTROLLERS = ("onestep-analytic", "tvlqr-analytic", "adaptive-residual")


def replan_references(reference: Reference, robot) -> dict[str, Reference]:
    """The three new references of the entry for a motion ``reference`` of ``robot`` (a RobotModel): ``replan``,
    ``replan-rest``, ``replan-hold``."""
    half = reference.steps // 2
    T = reference.period
    rest = reference.steps - half
    new = Waypoints([0.0, rest * T], reference.theta[[half, -1]], v=[reference.v[half], np.zeros(robot.nv)])
    tail = slice(half, None)
    return {
        "replan": sample_reference(new, T, rest * T, robot=robot),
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


def time_replan(setup, old: Reference, new: Reference, *, hold: bool,
                planner: str = "loop") -> tuple[float, np.ndarray, dict[str, list]]:  # fmt: skip
    """One re-plan at mid-motion: the call [s]; the median normal period (``torque()`` + ``applied()``) before it,
    (wall, CPU) [s]; and the transition's periods, (wall, CPU) each [s], by what their slice did
    (:attr:`SlicedReplan.last`). CPU is the thread's time (``time.thread_time``), which preemption does not inflate.
    With ``planner="process"`` the transition's periods start every T on the wall clock (as a real loop's: the
    planner process computes beside it at its own pace), and the tracker is closed after."""
    T = old.period
    tracker = Tracker(setup.controller, old, hold=(old.steps + 1) * T if hold else 1.0, planner=planner)
    try:
        return _time_replan(tracker, setup, old, new, hold=hold, paced=planner == "process")
    finally:
        tracker.close()


def period_timer(tracker: Tracker, plant, T: float, clocks: tuple[Callable[[], float], ...]):
    """A function of k that runs the control period k (``torque()``, the plant's step, ``applied()``) and returns
    the time [s] of the tracker's two calls on each clock of ``clocks`` (the plant's step not counted)."""

    def period(k: int) -> tuple[float, ...]:
        c0 = [c() for c in clocks]
        tau = tracker.torque(k * T, plant.q, plant.v)
        c1 = [c() for c in clocks]
        applied, _ = plant.step(tau)
        c2 = [c() for c in clocks]
        tracker.applied(applied)
        return tuple((b - a) + (c() - d) for a, b, d, c in zip(c0, c1, c2, clocks, strict=True))

    return period


def repeated(run: Callable[[], tuple], repeat: int) -> list[tuple]:
    """``run()`` ``repeat`` times after one warm-up, with the garbage collector off; the results of the timed runs."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        return [run() for _ in range(repeat + 1)][1:]
    finally:
        if enabled:
            gc.enable()


def _time_replan(tracker, setup, old, new, *, hold: bool, paced: bool) -> tuple[float, np.ndarray, dict[str, list]]:
    plant, T = setup.plant, old.period
    plant.reset(old.q[0], old.v[0])
    wall = time.perf_counter
    half = old.steps if hold else old.steps // 2
    period = period_timer(tracker, plant, T, (wall, time.thread_time))
    normal = np.array([period(k) for k in range(half)])
    k = half - 1
    while hold and (k < old.steps or tracker.replanning):  # holding past the end, its own transition done
        k += 1
        period(k)
    t0 = wall()
    tracker.replan(new)
    call = wall() - t0
    phases: dict[str, list] = {}
    deadline = wall()
    while (job := tracker._replanning) is not None:
        k += 1
        if paced:
            deadline += T
            time.sleep(max(0.0, deadline - wall()))
        times = period(k)
        phases.setdefault(job.last, []).append(times)
    return call, np.median(normal[len(normal) // 2 :], axis=0), phases


#: Periods before an announced re-plan's call paced at T (the normal periods of ``replan-ahead-period``).
PACED = 50


def time_announced(setup, old: Reference, new: Reference, *, planner: str = "loop",
                   after: int = 100) -> tuple[int, float, dict[str, list]]:  # fmt: skip
    """A re-plan onto ``new`` announced so that it switches at mid-motion: the lead H [periods]; the median normal
    period (CPU) [s] over the ``PACED`` periods before the call and the ``after`` periods after the transition; and
    the transition's CPU times [s] by what their slice did (``switch`` for the switch's period). Those periods
    start every T on the wall clock, as a real loop's (a period after a sleep costs more than one after another:
    cold caches), in the loop as with the planner process."""
    T = old.period
    with Tracker(setup.controller, old, planner=planner) as tracker:
        plant = setup.plant
        plant.reset(old.q[0], old.v[0])
        half = old.steps // 2
        lead = max(1, min(tracker.lead_needed(new), half - 1))
        timed = period_timer(tracker, plant, T, (time.thread_time,))

        def period(k: int) -> float:
            return timed(k)[0]

        deadline = time.perf_counter()

        def paced(k: int) -> float:
            nonlocal deadline
            deadline += T
            time.sleep(max(0.0, deadline - time.perf_counter()))
            return period(k)

        call = half - lead
        for k in range(call - PACED):
            period(k)
        deadline = time.perf_counter()
        normal = [paced(k) for k in range(max(0, call - PACED), call)]
        tracker.replan(new, lead=lead)
        phases: dict[str, list] = {}
        k = call - 1
        while tracker.replanning:
            k += 1
            job = tracker.announced or tracker._releasing
            took = paced(k)
            kind = "switch" if k == half else (job.last if job is not None else "normal")
            phases.setdefault(kind, []).append(took)
        normal += [paced(k + 1 + i) for i in range(after) if k + 1 + i < old.steps]
    return lead, float(np.median(normal)), phases


def announced_figures(setup, new: Reference, repeat: int, label: str, planner: str = "loop") -> list[Timing]:
    """``replan-ahead-period[-process]/<label>``: the worst period of an announced re-plan, ``repeat`` times after
    a warm-up (the median of the worst periods; the floor the median normal period)."""
    worst, normals, switch = [], [], []
    per_kind: dict[str, list[float]] = {}
    runs = repeated(lambda: time_announced(setup, setup.reference, new, planner=planner), repeat)
    lead = runs[-1][0]
    for _, normal, phases in runs:
        normals.append(normal)
        worst.append(max(max(ts) for ts in phases.values()))
        switch += phases.get("switch", [])
        for p, ts in phases.items():
            per_kind.setdefault(p, []).append(max(ts))
    floor = float(np.median(normals))
    kinds = ", ".join(f"{p} {np.median(ts) * 1e6:.0f}" for p, ts in per_kind.items())
    note = (
        f"CPU time; {new.steps} steps announced {lead} periods ahead; switch {np.median(switch) * 1e6:.0f} us; "
        f"worst per slice kind [us]: {kinds}"
    )
    tag = "-process" if planner == "process" else ""
    out = summarize(f"replan-ahead-period{tag}/{label}", worst, n=setup.nominal.nv, note=note)
    return [out.with_floor(floor * 1e6)]


@entry("replan")
def bench_replan(cfg: BenchConfig, log: Callable[[str], None]) -> list[Timing]:
    """``replan/...``, ``replan-period/...``, ``replan-terminal/...``, ``replan-rest/...`` and ``replan-hold/...``
    for the model-based controllers of ``cfg``."""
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
            for kind, new in news.items():
                out += replan_figures(setup, kind, new, cfg.resets, f"{name}/{robot}")
            out += replan_figures(setup, "replan", news["replan"], cfg.resets, f"{name}/{robot}", planner="process")
            for planner in ("loop", "process"):
                out += announced_figures(setup, news["replan"], cfg.resets, f"{name}/{robot}", planner=planner)
    return out


def replan_figures(setup, kind: str, new: Reference, repeat: int, label: str, planner: str = "loop") -> list[Timing]:
    """The figures of one kind of re-plan (``replan``, ``replan-rest``, ``replan-hold``), ``repeat`` times after a
    warm-up; per repetition the call, the normal period and (``replan``) the transition's worst periods. With
    ``planner="process"`` the names end in ``-process`` (``replan-process/...``, ``replan-period-process/...``)."""
    tag = "-process" if planner == "process" else ""
    old = new if kind == "replan-hold" else setup.reference
    calls, normals, worst, worst_wall, terminal = [], [], [], [], []
    per_phase: dict[str, list[float]] = {}
    length = 0
    runs = repeated(lambda: time_replan(setup, old, new, hold=kind == "replan-hold", planner=planner), repeat)
    for call, normal, phases in runs:
        calls.append(call)
        normals.append(normal)
        rest = np.array([t for p, ts in phases.items() if p != "terminal" for t in ts]).reshape(-1, 2)
        worst_wall.append(rest[:, 0].max(initial=0.0))
        worst.append(rest[:, 1].max(initial=0.0))
        terminal += [t[1] for t in phases.get("terminal", [])]
        for p, ts in phases.items():
            per_phase.setdefault(p, []).append(max(t[1] for t in ts))
        length = sum(map(len, phases.values()))
    floor_wall, floor_cpu = np.median(normals, axis=0) * 1e6
    n, steps = setup.nominal.nv, f"{new.steps} steps"
    out = [summarize(f"{kind}{tag}/{label}", calls, n=n, note=steps).with_floor(float(floor_wall))]
    if kind == "replan":
        kinds = ", ".join(f"{p} {np.median(ts) * 1e6:.0f}" for p, ts in per_phase.items())
        note = (
            f"CPU time; {steps}, transition {length} periods; worst per slice kind [us]: {kinds}; "
            f"wall time: worst {np.median(worst_wall) * 1e6:.0f} us, normal {floor_wall:.0f} us"
        )
        out.append(summarize(f"replan-period{tag}/{label}", worst, n=n, note=note).with_floor(float(floor_cpu)))
        if terminal:
            note = "CPU time of the slice of one scipy solve_discrete_are"
            out.append(
                summarize(f"replan-terminal{tag}/{label}", terminal, n=n, note=note).with_floor(float(floor_cpu))
            )
    return out
