"""``plant-run/<plant>/<robot>``: the MuJoCo plant against the Pinocchio plant on one 1-s run's torques."""

from __future__ import annotations

import functools

from .entries import Log, closed_loop, entry
from .harness import BenchConfig, Timing, missing, summarize, time_calls


def bench_plants(cfg: BenchConfig, robot: str = "puma3", payload: float = 2.3) -> list[Timing]:
    """One 1-s PD run's applied torques replayed through each plant (the plant alone), alternately.

    ``plant-run/mujoco/<robot>`` carries the Pinocchio plant's median as its floor, so its ratio is the cost of the
    MuJoCo plant relative to the Pinocchio plant; the replays alternate so that both see the same load.
    """
    try:
        from ..mujoco_plant import MujocoPlant, require_mujoco

        require_mujoco()
    except Exception as exc:  # the extra is not installed: the entry says so
        return [missing(f"plant-run/mujoco/{robot}", str(exc))]
    setup, result = closed_loop(robot, "pd", payload=payload, duration=cfg.duration)
    s = setup.settings
    plants = {
        "pinocchio": setup.plant,
        "mujoco": MujocoPlant(setup.true_robot, period=s.period, substeps=s.substeps),
    }
    q0, v0, taus = setup.reference.q[0], setup.reference.v[0], list(result.tau[: result.steps])

    def replay(plant) -> None:
        plant.reset(q0, v0)
        for tau in taus:
            plant.step(tau)

    samples: dict[str, list[float]] = {k: [] for k in plants}
    for _ in range(max(2, cfg.sims)):
        for k, p in plants.items():
            samples[k].extend(time_calls(functools.partial(replay, p), 1, warmup=1))
    n = setup.nominal.nv
    pin_t = summarize(f"plant-run/pinocchio/{robot}", samples["pinocchio"], n=n)
    mj_t = summarize(f"plant-run/mujoco/{robot}", samples["mujoco"], n=n, note="floor: the pinocchio plant")
    return [pin_t, mj_t.with_floor(pin_t.median_us)]


@entry("plants")
def bench_plants_entry(cfg: BenchConfig, log: Log) -> list[Timing]:
    """:func:`bench_plants` on the PUMA with 2.3 kg."""
    log("plants: pinocchio and mujoco")
    return bench_plants(cfg)


__all__ = ["bench_plants"]
