"""Re-planning mid-motion with pinadapt.Tracker: keep the learned residual (replan) or start afresh.

The PUMA with 2.3 kg, adaptive-residual, the paper's motion; at 0.5 s the tracker switches to the rest of the same
motion. Prints the max error [deg] after the switch for ``replan`` (estimate kept), for a fresh controller, and the
uninterrupted run's max error (the numbers in docs/own_loop.md).

Run: python scripts/replan_check.py
"""

from __future__ import annotations

import numpy as np

import pinadapt


def after_switch(fresh: bool, settings: pinadapt.SimulationSettings) -> float:
    setup = pinadapt.build(settings)
    ref, plant = setup.reference, setup.plant
    half, T = ref.steps // 2, ref.period
    tail = pinadapt.Reference(ref.t[half:] - ref.t[half], ref.q[half:], ref.v[half:], ref.a[half:])
    tracker = pinadapt.Tracker(setup.controller, ref)
    plant.reset(ref.q[0], ref.v[0])
    for k in range(half):
        tracker.applied(plant.step(tracker.torque(k * T, plant.q, plant.v))[0])
    if fresh:
        controller = pinadapt.make_controller(settings.controller, setup.nominal)
        tracker = pinadapt.Tracker(controller, tail, t0=half * T)
    else:
        tracker.replan(tail)
    worst = 0.0
    for k in range(tail.steps):
        tracker.applied(plant.step(tracker.torque((half + k) * T, plant.q, plant.v))[0])
        worst = max(worst, float(np.abs(plant.q - tail.q[k + 1]).max()))
    return float(np.degrees(worst))


def main() -> None:
    pinadapt.limit_blas_threads(1)
    s = pinadapt.SimulationSettings(controller="adaptive-residual", payload=2.3)
    full = float(np.degrees(np.abs(pinadapt.run(s, compare=False).error).max()))
    print(f"uninterrupted run, max |e|: {full:.6f} deg")
    print(f"replan at 0.5 s (estimate kept), max |e| after: {after_switch(False, s):.6f} deg")
    print(f"fresh controller at 0.5 s, max |e| after: {after_switch(True, s):.6f} deg")


if __name__ == "__main__":
    main()
