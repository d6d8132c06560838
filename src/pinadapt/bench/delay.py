"""``delay-step/adaptive-residual/D<d>/<robot>``: the delay-aware ``adaptive-residual`` step against the plain one.

One run of the paper's case (2.3 kg) per delay D in (0, 1, 2), on a plant with that delay and the controller told
it; each run's steps, ``compute`` then ``observe``, are replayed with the measurements the controller saw (those
of step k - D) and the torques applied, the delays alternately so that all see the same load. The delayed
figures carry the D = 0 median (the plain controller, bit for bit the one without the option) as their floor, so
their ratio is the delay-aware step's cost relative to the plain step of the same run (target: at most 1.5).
"""

from __future__ import annotations

import numpy as np

from ..closed_loop import simulate
from ..exceptions import PinadaptError
from ..runs import SimulationSettings, build
from .entries import Log, entry, replay_steps
from .harness import BenchConfig, Timing, missing, summarize

#: The delays [periods] timed; the first is the plain step, the others' floor.
DELAYS = (0, 1, 2)


def bench_delay(cfg: BenchConfig, robot: str = "puma3", payload: float = 2.3) -> list[Timing]:
    """The step of ``adaptive-residual`` with D = 0, 1, 2 on ``robot``, replays alternating."""
    runs = {}
    for D in DELAYS:
        s = SimulationSettings(
            robot=robot, controller="adaptive-residual", payload=payload, duration=cfg.duration, delay=D
        )
        try:
            setup = build(s)
            runs[D] = (setup, simulate(setup.controller, setup.plant, setup.reference, delay=D))
        except PinadaptError as exc:
            return [missing(f"delay-step/adaptive-residual/D{d}/{robot}", f"could not run: {exc}") for d in DELAYS]
    samples: dict[int, list[np.ndarray]] = {D: [] for D in DELAYS}
    for _ in range(cfg.warmup):
        for D, (setup, res) in runs.items():
            replay_steps(setup, res, D)
    for _ in range(cfg.replays):
        for D, (setup, res) in runs.items():
            samples[D].append(replay_steps(setup, res, D))
    out = []
    for D in DELAYS:
        setup, res = runs[D]
        note = f"diverged: {res.reason}" if res.diverged else ""
        if D:
            note = (note + "; " if note else "") + "floor: the D = 0 step (target ratio <= 1.5)"
        name = f"delay-step/adaptive-residual/D{D}/{robot}"
        out.append(summarize(name, np.concatenate(samples[D]), n=setup.nominal.nv, note=note))
    plain = out[0].median_us
    return [out[0]] + [t.with_floor(plain) for t in out[1:]]


@entry("delay")
def bench_delay_entry(cfg: BenchConfig, log: Log) -> list[Timing]:
    """:func:`bench_delay` on the PUMA with 2.3 kg."""
    log("delay: adaptive-residual with D = 0, 1, 2")
    return bench_delay(cfg)


__all__ = ["DELAYS", "bench_delay"]
