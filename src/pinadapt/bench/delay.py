"""``delay-step/adaptive-residual/D<d>/<robot>``: the delay-aware ``adaptive-residual`` step against the plain one.

One run of the paper's case (2.3 kg) per delay D in (0, 1, 2), on a plant with that delay and the controller told
it; each run's steps, ``compute`` then ``observe``, are replayed with the measurements the controller saw (those
of step k - D) and the torques applied, the delays alternately so that all see the same load. The delayed
figures carry the D = 0 median (the plain controller, bit for bit the one without the option) as their floor, so
their ratio is the delay-aware step's cost relative to the plain step of the same run (target: at most 1.5).
``delay-step/adaptive-residual/D1-estimate/<robot>`` is the D = 1 step with the online delay estimate
(``estimate_delay``: the candidates 0 and 2 identified next to it), against the same floor.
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

#: The variants timed: (name, delay, estimate_delay); the first is the floor.
VARIANTS = tuple((f"D{d}", d, False) for d in DELAYS) + (("D1-estimate", 1, True),)


def bench_delay(cfg: BenchConfig, robot: str = "puma3", payload: float = 2.3) -> list[Timing]:
    """The step of ``adaptive-residual`` with D = 0, 1, 2 on ``robot``, replays alternating."""
    runs = {}
    for key, D, estimate in VARIANTS:
        s = SimulationSettings(
            robot=robot, controller="adaptive-residual", payload=payload, duration=cfg.duration, delay=D,
            options={"estimate_delay": True} if estimate else {},
        )  # fmt: skip
        try:
            setup = build(s)
            runs[key] = (setup, simulate(setup.controller, setup.plant, setup.reference, delay=D), D)
        except PinadaptError as exc:
            return [missing(f"delay-step/adaptive-residual/{v[0]}/{robot}", f"could not run: {exc}") for v in VARIANTS]
    samples: dict[str, list[np.ndarray]] = {key: [] for key in runs}
    for _ in range(cfg.warmup):
        for setup, res, D in runs.values():
            replay_steps(setup, res, D)
    for _ in range(cfg.replays):
        for key, (setup, res, D) in runs.items():
            samples[key].append(replay_steps(setup, res, D))
    out = []
    for key, (setup, res, D) in runs.items():
        note = f"diverged: {res.reason}" if res.diverged else ""
        if D:
            note = (note + "; " if note else "") + "floor: the D = 0 step (target ratio <= 1.5)"
        name = f"delay-step/adaptive-residual/{key}/{robot}"
        out.append(summarize(name, np.concatenate(samples[key]), n=setup.nominal.nv, note=note))
    plain = out[0].median_us
    return [out[0]] + [t.with_floor(plain) for t in out[1:]]


@entry("delay")
def bench_delay_entry(cfg: BenchConfig, log: Log) -> list[Timing]:
    """:func:`bench_delay` on the PUMA with 2.3 kg."""
    log("delay: adaptive-residual with D = 0, 1, 2 and D = 1 estimated")
    return bench_delay(cfg)


__all__ = ["DELAYS", "VARIANTS", "bench_delay"]
