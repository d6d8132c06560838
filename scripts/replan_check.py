"""Re-planning mid-motion with pinadapt.Tracker: what it keeps, what the sliced precompute's stand-in costs in error.

The PUMA with 2.3 kg, adaptive-residual, the paper's motion; at 0.5 s the tracker switches

- to the rest of the same motion: the max error [deg] after the switch for ``replan`` (estimate kept), for a fresh
  controller, and the uninterrupted run's max error;
- to a new 0.6 s motion from the reference's state there (position and velocity) to another goal: the max error
  after the switch for an immediate re-plan (``budget=None``) and for the sliced one with each stand-in
  (``iterate``, ``kept``) and budgets 1, 4, 16, with the length of the transition;

with ``--dare`` instead, the terminal weight S of Eq. (20) by a doubling iteration of our own (the
structure-preserving doubling algorithm, whose steps could each be a slice of the re-plan) against scipy's
``solve_discrete_are`` (which the reset uses), at three samples of each arm's reference, SI and degrees, 1 and 5 ms:
the relative difference of S and of the stationary gain, both DARE residuals and the iterations (the numbers in
docs/own_loop.md);
with ``--controller tvlqr-analytic`` (or another) the same for that controller; with ``--bench`` also the
``replan`` entries of ``pinadapt bench`` for the PUMA, the UR5 and the Panda (the numbers in docs/own_loop.md and
docs/bench.md).

(``--bench-only``: those alone, with the ``replan-...-process`` entries of the planner process and the
``replan-ahead-period[-process]`` entries of a re-plan announced ahead).

Run: python scripts/replan_check.py [--controller NAME] [--bench] | --dare | --bench-only
"""

from __future__ import annotations

import argparse

import numpy as np

import pinadapt
from pinadapt import bench


def drive(tracker, plant, k0: int, steps: int, T: float, reference=None) -> float:
    """``steps`` periods of the loop from sample k0; the max error [deg] against ``reference`` (sample k + 1)."""
    worst = 0.0
    for k in range(steps):
        tracker.applied(plant.step(tracker.torque((k0 + k) * T, plant.q, plant.v))[0])
        if reference is not None:
            worst = max(worst, float(np.abs(plant.q - reference.q[k + 1]).max()))
    return float(np.degrees(worst))


def new_motion(setup, half: int, duration: float = 0.6):
    """From the reference's position and velocity at ``half`` to another goal, at rest after ``duration`` s."""
    ref = setup.reference
    goal = ref.theta[half] + np.sign(ref.v[half]) * np.array([0.5, 0.3, 0.7])
    wp = pinadapt.Waypoints([0.0, duration], [ref.theta[half], goal], v=[ref.v[half], np.zeros(3)])
    return pinadapt.sample_reference(wp, ref.period, robot=setup.nominal)


def after_switch(settings, kind: str, *, fresh: bool = False, budget=4, standin="iterate") -> tuple[float, int]:
    setup = pinadapt.build(settings)
    ref, plant = setup.reference, setup.plant
    half, T = ref.steps // 2, ref.period
    if kind == "rest":
        new = pinadapt.Reference(ref.t[half:] - ref.t[half], ref.q[half:], ref.v[half:], ref.a[half:])
    else:
        new = new_motion(setup, half)
    tracker = pinadapt.Tracker(setup.controller, ref, budget=budget, standin=standin)
    plant.reset(ref.q[0], ref.v[0])
    drive(tracker, plant, 0, half, T)
    if fresh:
        controller = pinadapt.make_controller(settings.controller, setup.nominal)
        tracker = pinadapt.Tracker(controller, new, t0=half * T)
    else:
        tracker.replan(new)
    return drive(tracker, plant, half, new.steps, T, new), tracker.transition


def doubling_dare(A, B, Q, R, max_iterations: int = 60) -> tuple[np.ndarray, int]:
    """The stabilizing DARE solution by the structure-preserving doubling algorithm: from A_0 = A, G_0 = B R^-1 B',
    H_0 = Q, with W = I + G_j H_j: A_j+1 = A_j W^-1 A_j, G_j+1 = G_j + A_j W^-1 G_j A_j', H_j+1 = H_j + A_j' H_j
    W^-1 A_j, H_j -> P (quadratically); stopped when H changes by less than 2^-53 of its largest entry."""
    p = len(A)
    Aj, Gj, Hj = A.copy(), B @ np.linalg.solve(R, B.T), Q.copy()
    Gj = (Gj + Gj.T) / 2
    for j in range(max_iterations):
        V = np.linalg.solve(np.eye(p) + Gj @ Hj, np.concatenate((Aj, Gj), axis=1))
        H = Hj + Aj.T @ (Hj @ V[:, :p])
        Gj = Gj + Aj @ V[:, p:] @ Aj.T
        Aj = Aj @ V[:, :p]
        H, Gj = (H + H.T) / 2, (Gj + Gj.T) / 2
        step = np.abs(H - Hj).max() / np.abs(H).max()
        Hj = H
        if step < 2.0**-53:
            return Hj, j + 1
    raise RuntimeError(f"the doubling iteration did not converge in {max_iterations} steps")


def dare_study() -> None:
    """The doubling DARE against scipy's at three samples of each arm's reference (SI, degrees; 1 and 5 ms)."""
    import scipy.linalg

    def gain(A, B, Q, R, P):
        return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)

    def residual(A, B, Q, R, P):
        r = A.T @ P @ A - P + Q - A.T @ P @ B @ gain(A, B, Q, R, P)
        return np.abs(r).max() / np.abs(P).max()

    for robot in ("puma3", "ur5", "panda"):
        for options, period in (({}, 1e-3), ({"units": "deg"}, 1e-3), ({}, 5e-3)):
            s = pinadapt.SimulationSettings(robot=robot, controller="tvlqr-analytic", period=period, options=options,
                                            payload=2.3 if robot == "puma3" else 1.0)  # fmt: skip
            setup = pinadapt.build(s)
            c = setup.controller
            c.reset(setup.reference)
            worst = [0.0, 0.0, 0.0, 0.0, 0]
            for k in (0, len(c.A) // 2, len(c.A) - 1):
                A, B = c.A[k], c.B[k]
                P0 = scipy.linalg.solve_discrete_are(A, B, c.Q, c.R)
                P, iterations = doubling_dare(A, B, c.Q, c.R)
                K0, K = gain(A, B, c.Q, c.R, P0), gain(A, B, c.Q, c.R, P)
                now = [np.abs(P - P0).max() / np.abs(P0).max(), np.abs(K - K0).max() / np.abs(K0).max(),
                       residual(A, B, c.Q, c.R, P), residual(A, B, c.Q, c.R, P0), iterations]  # fmt: skip
                worst = [max(a, b) for a, b in zip(worst, now, strict=True)]
            units = options.get("units", "si")
            print(f"{robot} {units:3s} T = {period * 1e3:g} ms: S differs by {worst[0]:.1e}, the stationary gain by "
                  f"{worst[1]:.1e} (relative); residual doubling {worst[2]:.1e}, scipy {worst[3]:.1e}; "
                  f"{worst[4]} iterations")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--controller", default="adaptive-residual")
    parser.add_argument("--bench", action="store_true", help="also the bench's replan entries (puma3, ur5, panda)")
    parser.add_argument("--dare", action="store_true", help="only the doubling DARE against scipy's")
    parser.add_argument("--bench-only", action="store_true", help="only the bench's replan entries")
    args = parser.parse_args()
    pinadapt.limit_blas_threads(1)
    if args.dare:
        dare_study()
        return
    if args.bench_only:
        print_bench()
        return
    s = pinadapt.SimulationSettings(controller=args.controller, payload=2.3)
    full = float(np.degrees(np.abs(pinadapt.run(s, compare=False).error).max()))
    print(f"{args.controller}, PUMA 2.3 kg; uninterrupted run, max |e|: {full:.6f} deg")
    print(f"rest of the motion at 0.5 s, estimate kept: max |e| after {after_switch(s, 'rest')[0]:.6f} deg")
    print(
        f"rest of the motion at 0.5 s, fresh controller: max |e| after {after_switch(s, 'rest', fresh=True)[0]:.6f} deg"
    )
    print(f"new motion at 0.5 s, immediate re-plan: max |e| after {after_switch(s, 'new', budget=None)[0]:.6f} deg")
    for standin in ("iterate", "kept"):
        for budget in (1, 4, 16):
            e, n = after_switch(s, "new", budget=budget, standin=standin)
            print(f"new motion at 0.5 s, sliced {budget:2d}/period, {standin:7s}: max |e| after {e:.6f} deg, "
                  f"transition {n} periods")  # fmt: skip
    if args.bench:
        print_bench()


def print_bench() -> None:
    """The bench's replan entries for the PUMA, the UR5 and the Panda (with the planner process too)."""
    cfg = bench.BenchConfig(controllers=bench.REPLAN_CONTROLLERS)
    for t in bench.bench_replan(cfg, lambda line: None):
        print(f"{t.name:42s} {t.median_us:9.0f} us  normal period {t.floor_us:5.0f} us  ratio {t.ratio:6.2f} {t.note}")


if __name__ == "__main__":
    main()
