"""Tune the literature's peers (``slotine-li``, ``dob``) per sampling period by a grid and a score.

The score of a gain point is the worst joint's maximum error [deg] (of the true state) over the study's cases of
that period on the Pinocchio plant: the paper's case (2.3 kg, inertia scales (1.1, 0.9, 1.1), rated torque limits)
with delay 0, 1, 2 periods and plant effects none and ``puma560``; a diverged run scores infinity
(:func:`pinadapt.experiments.real_loop.tune` over :data:`~pinadapt.experiments.real_loop.TUNING_GRIDS`). The
plain form is scored on those cases as it is; the aligned form knows each case's delay. The best point per
period and form is printed as a Python literal for the controller's ``DEFAULT_GAINS``.

    PYTHONPATH=src python scripts/tune_peers.py --controller slotine-li --periods 0.001 0.005 0.01
    PYTHONPATH=src python scripts/tune_peers.py --controller dob --forms aligned --top 5
    PYTHONPATH=src python scripts/tune_peers.py --controller dob --periods 0.001 --values Kp=200,400,800
"""

from __future__ import annotations

import argparse
import sys
import time

from pinadapt.experiments import real_loop


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--controller", choices=sorted(real_loop.TUNING_GRIDS), required=True)
    p.add_argument("--periods", type=float, nargs="+", default=[1e-3, 5e-3, 1e-2], help="sampling periods [s]")
    p.add_argument("--forms", nargs="+", choices=("plain", "aligned"), default=["plain", "aligned"])
    p.add_argument("--bodies", default="payload", help="slotine-li's adapted bodies (payload or all)")
    p.add_argument("--top", type=int, default=3, help="how many of the best points to print")
    p.add_argument("--values", nargs="+", default=[], metavar="NAME=V1,V2", help="replace a gain's values in the grid")
    args = p.parse_args(argv)
    grid = dict(real_loop.TUNING_GRIDS[args.controller])
    for item in args.values:
        name, _, vals = item.partition("=")
        if name not in grid or not vals:
            p.error(f"--values: expected NAME=V1,V2 with NAME one of {', '.join(grid)}, got {item!r}")
        grid[name] = tuple(float(x) for x in vals.split(","))
    if any(T <= 0 for T in args.periods):
        p.error("--periods must be > 0")
    chosen: dict[float, dict] = {}
    for T in args.periods:
        # the hardest cases first (effects, then the longest delay): most points are then stopped after one or two
        cases = sorted(real_loop.study_cases(periods=(T,)), key=lambda c: (c.effects is None, -c.delay))
        for form in args.forms:
            options = {"aligned": form == "aligned"}
            if args.controller == "slotine-li":
                options["bodies"] = args.bodies
            t0 = time.perf_counter()
            ranked = real_loop.tune(args.controller, cases, grid, options=options)
            print(f"T = {T * 1e3:g} ms, {form}: {len(ranked)} points x {len(cases)} cases in "
                  f"{time.perf_counter() - t0:.0f} s", file=sys.stderr)  # fmt: skip
            for s, gains in ranked[: args.top]:
                print(f"  score {s:.4f} deg  {gains}")
            chosen.setdefault(T, {})[form] = ranked[0][1]
    print("DEFAULT_GAINS = {")
    for T, forms in chosen.items():
        print(f"    {T!r}: {forms!r},")
    print("}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
