"""Running many closed-loop cases fast: the controllers compared, one case, a cache of set-ups, a progress line.

A :class:`Case` is one closed-loop run of :func:`pinadapt.closed_loop.simulate`. Cases that share a plant (robot,
payload, inertia error, period, trajectory) share one :func:`pinadapt.runs.build`: the true robot, the nominal
model, the plant and the sampled reference are made once, and only the controller is made per case, on that
nominal model. With ``jobs > 1`` the cases run in worker processes (each with its own cache).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from typing import TypeVar

import numpy as np

from ..blas import limit_blas_threads
from ..controllers import CONTROLLERS, make_controller
from ..loading import load_robot
from ..metrics import compute_metrics
from ..model import RobotModel
from ..progress import Progress
from ..result import SimulationResult
from ..runs import Setup, SimulationSettings, build, run_setup

_T = TypeVar("_T")


# ---------------------------------------------------------------------------------------------------- controllers
@dataclass(frozen=True)
class ControllerSpec:
    """One controller as the experiments compare it.

    Attributes
    ----------
    key : short unique name used in tables and file names (``adaptive-deg``).
    controller : registry name (:data:`pinadapt.controllers.CONTROLLERS`).
    options : constructor options, as sorted (name, value) pairs.
    label : human-readable name.
    origin : ``paper`` (the paper's controller or baseline, literally), ``paper-reading`` (the paper's controller
        under a reading of what it leaves open), or ``ours`` (not in the paper).
    """

    key: str
    controller: str
    options: tuple[tuple[str, object], ...] = ()
    label: str = ""
    origin: str = "paper"

    @property
    def options_dict(self) -> dict:
        return dict(self.options)

    @property
    def units(self) -> str | None:
        """State units of the controller (None for the PD, which has none)."""
        if self.controller == "pd":
            return None
        return str(self.options_dict.get("units", "si"))

    @property
    def is_paper_adaptive(self) -> bool:
        return self.controller == "adaptive"


#: Every controller the experiments compare, in table order. ``adaptive-residual`` is used when it is registered.
ALL_SPECS: tuple[ControllerSpec, ...] = (
    ControllerSpec("pd", "pd", (), "PD computed torque (paper's baseline)", "paper"),
    ControllerSpec("adaptive-si", "adaptive", (("units", "si"),), "paper's adaptive, literal (SI state)", "paper"),
    ControllerSpec(
        "adaptive-deg", "adaptive", (("units", "deg"),), "paper's adaptive, state in degrees", "paper-reading"
    ),
    ControllerSpec("onestep-analytic", "onestep-analytic", (), "one-step gain on the nominal model (ours)", "ours"),
    ControllerSpec("tvlqr-analytic", "tvlqr-analytic", (), "TV-LQR on the nominal model (ours)", "ours"),
    ControllerSpec(
        "adaptive-residual", "adaptive-residual", (), "adaptive-residual (the project's own, not the paper's)", "ours"
    ),
)


def available_specs(keys: Iterable[str] | None = None) -> list[ControllerSpec]:
    """The specs among ``keys`` (default: all) whose controller is registered, in table order.

    Raises
    ------
    UnknownNameError
        For a key that is not a spec.
    """
    from ..exceptions import UnknownNameError

    by_key = {s.key: s for s in ALL_SPECS}
    if keys is None:
        keys = list(by_key)
    out = []
    for k in keys:
        if k not in by_key:
            raise UnknownNameError("experiment controller", k, by_key)
        if by_key[k].controller in CONTROLLERS:
            out.append(by_key[k])
    return out


def spec(key: str) -> ControllerSpec:
    return {s.key: s for s in ALL_SPECS}[key]


# ---------------------------------------------------------------------------------------------------- cases
@dataclass(frozen=True)
class Case:
    """One closed-loop run.

    Attributes
    ----------
    spec : the controller and its options; ``extra`` adds or overrides options (``Q``, ``R``, ``P0``, ...).
    payload : unknown payload of the plant [kg].
    period : sampling period T [s].
    inertia_scale : the nominal model's per-link inertia factors (``"default"``: the paper's 10% pattern).
    payload_frame, payload_offset : where the payload sits (default: the robot's tool frame, no offset).
    experiment : which experiment the case belongs to (``table1``, ``period``, ...); tag : a free label.
    keep : keep the whole :class:`SimulationResult` (for figures), not only its metrics.
    """

    spec: ControllerSpec
    payload: float = 0.0
    period: float = 1e-3
    inertia_scale: tuple[float, ...] | str | None = "default"
    payload_frame: str | None = None
    payload_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    extra: tuple[tuple[str, object], ...] = ()
    experiment: str = ""
    tag: str = ""
    keep: bool = False

    def settings(self) -> SimulationSettings:
        return SimulationSettings(
            controller=self.spec.controller,
            payload=self.payload,
            payload_frame=self.payload_frame,
            payload_offset=self.payload_offset,
            period=self.period,
            inertia_scale=self.inertia_scale,
            options={**self.spec.options_dict, **dict(self.extra)},
        )

    @property
    def plant_key(self) -> tuple:
        """What the plant, the nominal model and the reference depend on (everything but the controller)."""
        return (self.payload, self.period, self.inertia_scale, self.payload_frame, self.payload_offset)

    def describe(self) -> str:
        parts = [self.experiment, self.spec.key, f"{self.payload:g} kg", f"T={self.period * 1e3:g} ms"]
        if self.tag:
            parts.append(self.tag)
        return " ".join(p for p in parts if p)


@dataclass
class CaseResult:
    """What a case produced: its metrics (a dict of :class:`pinadapt.metrics.Metrics` fields plus
    ``max_velocity_error_deg_s``), its settings, and the whole run when the case asked to keep it."""

    case: Case
    metrics: dict
    settings: dict
    result: SimulationResult | None = None
    seconds: float = 0.0
    cpu_s: float = 0.0  # CPU time of the run in its process [s]


def velocity_error_deg_s(result: SimulationResult) -> list[float]:
    """max_k |qd_j(k) - qd_d,j(k)| per joint [deg/s] over the good samples."""
    dv = result.v - result.v_ref  # (N+1, nv) [rad/s]
    good = np.all(np.isfinite(dv), axis=1)
    if not good.any():
        return [math.nan] * dv.shape[1]
    return np.degrees(np.abs(dv[good]).max(axis=0)).tolist()


# ---------------------------------------------------------------------------------------------------- running
def default_jobs() -> int:
    """Worker processes by default: one per core this process may run on."""
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


_SETUPS: dict[tuple, Setup] = {}
_ROBOTS: dict[str | None, RobotModel] = {}  # the loaded PUMA per payload frame, copied for each set-up


def _setup_for(case: Case) -> Setup:
    key = case.plant_key
    if key not in _SETUPS:
        if len(_SETUPS) > 64:  # bounded: a sweep visits each plant once or twice
            _SETUPS.clear()
        s = replace(case, spec=ALL_SPECS[0], extra=()).settings()  # built with the PD
        if s.payload_frame not in _ROBOTS:
            _ROBOTS[s.payload_frame] = load_robot(s.robot, package_dirs=s.package_dirs, payload_frame=s.payload_frame)
        # a copy of the loaded model instead of reading the URDF again (the same model: 18 of a build's 28 ms)
        _SETUPS[key] = build(s, robot=_ROBOTS[s.payload_frame].copy())
    return _SETUPS[key]


def run_case(case: Case) -> CaseResult:
    """Simulate one case on the cached plant of its kind; the result's settings are those of ``pinadapt.run``."""
    t0, c0 = time.perf_counter(), time.process_time()
    setup = _setup_for(case)
    s = case.settings()
    controller = make_controller(s.controller, setup.nominal, **s.options)
    res = run_setup(setup, controller, settings=s, compare=False)  # the settings pinadapt.run records
    m = compute_metrics(res).to_dict()
    m["max_velocity_error_deg_s"] = velocity_error_deg_s(res)
    return CaseResult(
        case, m, res.settings, res if case.keep else None, time.perf_counter() - t0, time.process_time() - c0
    )


def run_key(case: Case) -> tuple:
    """What a case's run depends on: the controller with its options (its constructor's defaults filled in), the
    payload and where it sits, the period and the inertia factors (``"default"`` resolved: every case runs on the
    paper's PUMA, whose default is :data:`pinadapt.puma_params.INERTIA_SCALE`). Two cases with the same key are the
    same simulation; the labels (``experiment``, ``tag``) and ``keep`` do not enter."""
    import inspect

    from .. import puma_params

    params = inspect.signature(CONTROLLERS[case.spec.controller].__init__).parameters.values()
    options = {p.name: p.default for p in params if p.default is not inspect.Parameter.empty}
    options.update(case.spec.options_dict)
    options.update(dict(case.extra))
    scale = puma_params.INERTIA_SCALE if case.inertia_scale == "default" else case.inertia_scale
    return (
        case.spec.controller,
        tuple(sorted((k, _frozen(v)) for k, v in options.items())),
        case.payload,
        case.period,
        _frozen(scale),
        case.payload_frame,
        _frozen(case.payload_offset),
    )


def _frozen(value):
    """``value`` as a hashable, comparable object (arrays and sequences as tuples of their elements)."""
    if isinstance(value, np.ndarray):
        return ("array", value.shape, tuple(value.ravel().tolist()))
    if isinstance(value, (list, tuple)):
        return tuple(_frozen(v) for v in value)
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else value


def _cost_order(cases: Sequence[Case]) -> list[int]:
    """Indices of ``cases``, longest runs first (by steps: the shortest period first), cases of one plant together:
    a pool that takes the long runs first ends on short ones, with no worker left waiting for one long run."""
    return sorted(range(len(cases)), key=lambda i: (cases[i].period, repr(cases[i].plant_key), i))


def _derived(case: Case, done: CaseResult) -> CaseResult:
    """``done``'s run as the result of ``case``, an equal case (:func:`run_key`): its metrics, the settings the run
    recorded with ``case``'s own options (as its own run records them: the defaults it names stay named) and, when
    ``case`` keeps it, the run itself."""
    settings = {**done.settings, "options": case.settings().to_dict()["options"]}
    return CaseResult(case, dict(done.metrics), settings, done.result if case.keep else None, done.seconds, done.cpu_s)


class CaseBatch:
    """Cases submitted to a :class:`WorkerPool` (or run in this process when it has one job), each distinct run once.

    A case equal to an earlier one of the batch (:func:`run_key`) is not simulated again: it gets the earlier case's
    metrics and recorded settings (:func:`_derived`). :meth:`results` waits for them, in the order given.
    """

    def __init__(self, pool: WorkerPool, cases: Sequence[Case], progress: Progress | None = None):
        self.given = list(cases)
        self.cases = list(cases)  # the cases run (a run is kept when any of its cases keeps it)
        self.progress = progress
        self.pool = pool
        first: dict[tuple, int] = {}
        self.source: list[int] = []  # index of the case whose run each case uses
        for i, c in enumerate(self.given):
            j = first.setdefault(run_key(c), i)
            self.source.append(j)
            if c.keep and not self.cases[j].keep:
                self.cases[j] = replace(self.cases[j], keep=True)
        unique = [i for i, j in enumerate(self.source) if i == j]
        self.unique = [unique[i] for i in _cost_order([self.cases[u] for u in unique])]
        ex = pool.executor
        self.futures = {i: ex.submit(run_case, self.cases[i]) for i in self.unique} if ex is not None else {}
        self.runs: dict[int, CaseResult] = {}

    def results(self, first: int | None = None) -> list[CaseResult]:
        """The results of the first ``first`` cases (default all), in the order given; waits only for their runs
        (runs them here, with one job)."""
        given = self.given[:first]
        needed = sorted({self.source[i] for i in range(len(given))} - set(self.runs))
        if self.pool.executor is None:
            for i in [u for u in self.unique if u in set(needed)]:
                self._done(i, run_case(self.cases[i]))
        else:
            from concurrent.futures import as_completed

            waiting = {self.futures[i]: i for i in needed}
            for f in as_completed(waiting):
                self._done(waiting[f], f.result())
        out = []
        for i, c in enumerate(given):
            cr = self.runs[self.source[i]]
            out.append(cr if cr.case is c else _derived(c, cr))
        return out

    def _done(self, i: int, cr: CaseResult) -> None:
        self.runs[i] = cr
        if self.progress is not None:
            shared = self.source.count(i) - 1
            note = f" (and {shared} equal case{'s' if shared > 1 else ''})" if shared else ""
            self.progress.step(f"{self.cases[i].describe()}  {cr.seconds:.2f} s{note}", n=1 + shared)


class WorkerPool:
    """``jobs`` worker processes (forked where the platform allows it, BLAS held to one thread), or none with
    ``jobs`` 1, for :class:`CaseBatch` and :meth:`submit`; a context manager."""

    def __init__(self, jobs: int = 1):
        self.jobs = max(1, int(jobs))
        self.executor = None
        if self.jobs > 1:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            methods = multiprocessing.get_all_start_methods()
            ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
            self.executor = ProcessPoolExecutor(max_workers=self.jobs, mp_context=ctx, initializer=limit_blas_threads)

    def submit(self, fn: Callable[..., _T], *args) -> Callable[[], _T]:
        """Start ``fn(*args)`` in a worker (here, when called, with one job); returns a function giving its value."""
        if self.executor is None:
            return lambda: fn(*args)
        return self.executor.submit(fn, *args).result

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc) -> None:
        if self.executor is not None:
            self.executor.shutdown(wait=True, cancel_futures=exc[0] is not None)


def run_cases(
    cases: Sequence[Case], *, jobs: int = 1, progress: Progress | None = None, on_done: Callable | None = None
) -> list[CaseResult]:
    """Run ``cases`` (results returned in the order given); equal cases (:func:`run_key`) are simulated once.

    Parameters
    ----------
    jobs : worker processes (1: in this process).
    progress : advanced once per case.
    """
    with WorkerPool(jobs if len(cases) > 1 else 1) as pool:
        return CaseBatch(pool, cases, progress).results()
