"""The harness: a figure (:class:`Timing`), timing of calls, and what a run measures (:class:`BenchConfig`)."""

from __future__ import annotations

import gc
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from .. import validation as val
from ..exceptions import UnknownNameError

#: Controllers benchmarked by default (those not registered are reported as missing).
CONTROLLER_NAMES = ("pd", "adaptive", "onestep-analytic", "tvlqr-analytic", "adaptive-residual")
#: Arms of the per-step benchmark: the paper's PUMA (n = 3), a UR5 (n = 6) and a Panda (n = 7).
ROBOTS = ("puma3", "ur5", "panda")
#: Joint counts of the synthetic chains of the scaling benchmark.
SCALING_N = (3, 4, 5, 6, 7, 12)
#: Controllers timed on the synthetic chains.
SCALING_CONTROLLERS = ("pd", "adaptive", "tvlqr-analytic", "adaptive-residual")


@dataclass
class Timing:
    """One benchmark figure [us]: median and 90th percentile over ``samples`` timed repetitions."""

    name: str
    median_us: float | None
    p90_us: float | None
    samples: int
    floor_us: float | None = None
    ratio: float | None = None
    n: int | None = None
    note: str = ""

    def with_floor(self, floor_us: float | None) -> Timing:
        if floor_us is None or self.median_us is None or not floor_us > 0:
            return self
        return replace(self, floor_us=floor_us, ratio=self.median_us / floor_us)

    def to_dict(self) -> dict:
        d = asdict(self)
        for key in ("floor_us", "ratio", "n"):
            if d[key] is None:
                del d[key]
        if not d["note"]:
            del d["note"]
        return d


def summarize(name: str, seconds: Iterable[float], *, n: int | None = None, note: str = "") -> Timing:
    """Median and p90 [us] of per-call times [s]."""
    s = np.asarray(list(seconds), dtype=float) * 1e6
    if s.size == 0:
        return Timing(name, None, None, 0, n=n, note=note or "no samples")
    return Timing(name, float(np.median(s)), float(np.percentile(s, 90)), int(s.size), n=n, note=note)


def missing(name: str, note: str) -> Timing:
    """A figure that could not be measured, with the reason."""
    return Timing(name, None, None, 0, note=note)


def time_calls(fn: Callable[[], object], repeat: int, warmup: int = 1, number: int = 1) -> np.ndarray:
    """Per-call times [s] of ``fn``: ``warmup`` untimed calls, then ``repeat`` samples of ``number`` calls each."""
    repeat = val.integer("repeat", repeat, low=1)
    number = val.integer("number", number, low=1)
    for _ in range(warmup):
        fn()
    out = np.empty(repeat)
    perf = time.perf_counter
    enabled = gc.isenabled()
    gc.disable()
    try:
        for i in range(repeat):
            t0 = perf()
            for _ in range(number):
                fn()
            out[i] = (perf() - t0) / number
    finally:
        if enabled:
            gc.enable()
    return out


@dataclass
class BenchConfig:
    """What to run and how often.

    Attributes
    ----------
    robots : arms of the per-step benchmarks.
    controllers : controllers benchmarked (unregistered ones are reported as missing).
    replays : timed closed-loop replays per controller (each of N steps) after ``warmup`` untimed ones.
    resets, sims : timed repetitions of ``reset`` and of a whole simulation (after one warm-up).
    floor_reps : timed repetitions of each floor call (after ``floor_reps // 10`` warm-up calls).
    scaling_n : joint counts of the synthetic chains (empty: no scaling benchmark).
    paper : time ``pinadapt paper``; ``paper_timeout`` [s].
    duration : length of a run [s] (None: the motion's 1 s; shorter only for smoke tests).
    campaign, campaign_dask : time the campaign benchmark (with its Dask cluster); ``campaign_rounds``: rounds
        alternating its set-ups and the machine's ceiling.
    peers : time the PD loop in the installed peers (Drake, Robotics Toolbox; :mod:`~pinadapt.bench.peers`).
    skip : names of entries of :data:`~pinadapt.bench.entries.ENTRIES` not to run.
    """

    robots: tuple[str, ...] = ROBOTS
    controllers: tuple[str, ...] = CONTROLLER_NAMES
    replays: int = 5
    warmup: int = 1
    resets: int = 5
    sims: int = 5
    floor_reps: int = 5000
    scaling_n: tuple[int, ...] = SCALING_N
    scaling_controllers: tuple[str, ...] = SCALING_CONTROLLERS
    paper: bool = True
    paper_timeout: float = 900.0
    duration: float | None = None
    payload: dict = field(default_factory=lambda: {"puma3": 2.3})
    skip: tuple[str, ...] = ()
    campaign: bool = True
    campaign_dask: bool = True
    campaign_rounds: int = 3
    peers: bool = True

    def __post_init__(self) -> None:
        # Refuse a bad value before any timing (unregistered controllers stay: they are reported as missing).
        from ..model import available_robots

        for r in self.robots:
            if r not in available_robots() and not (Path(r).suffix or "/" in r):
                raise UnknownNameError("robot", r, available_robots())
        self.replays = val.integer("replays", self.replays, low=1)
        self.campaign_rounds = val.integer("campaign rounds", self.campaign_rounds, low=1)
        self.scaling_n = tuple(val.integer("scaling n", n, low=1) for n in self.scaling_n)
        if self.duration is not None:
            self.duration = val.positive("duration", self.duration)

    @classmethod
    def quick(cls, **overrides) -> BenchConfig:
        """Few repetitions (a rough look in well under a minute, without ``pinadapt paper``, campaigns or peers)."""
        base = {"replays": 1, "resets": 1, "sims": 1, "floor_reps": 500, "paper": False, "campaign": False,
                "campaign_rounds": 1, "peers": False}  # fmt: skip
        return cls(**{**base, **overrides})
