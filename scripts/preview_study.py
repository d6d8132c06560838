"""The saturation preview of ``adaptive-residual`` on the real-loop study's cases: without and with it, against
PD's allowance and the best peer (``slotine-li`` either form and body set, ``dob`` either form).

    PYTHONPATH=src python scripts/preview_study.py [--periods 1e-3 5e-3] [--plants pinocchio mujoco] [--stretch]

Prints a markdown table: per case, the worst joint and the max error per joint of ``adaptive-residual`` without
and with ``preview=True``, their saturated steps against PD's allowance (1.1 x PD's + 2), the best peer and whether
each form is at most every peer's worst joint. ``--stretch`` adds the 10 ms cases with ``puma560``.
"""

from __future__ import annotations

import argparse

from pinadapt.experiments import real_loop as rl

PEERS = ("slotine-li", "slotine-li-aligned", "slotine-li-all", "slotine-li-all-aligned", "dob", "dob-aligned")


def fmt(errs) -> str:
    return " ".join(f"{x:.3g}" for x in errs)


def row(case: rl.LoopCase) -> str:
    pd = rl.run_case(case, "pd")
    peers = rl.run_study([case], PEERS)
    best = min(peers, key=lambda o: o.worst_deg)
    allow = 1.1 * pd.saturated_steps + 2
    cells = []
    for opts in ({}, {"preview": True}):
        o = rl.run_case(case, "adaptive-residual", opts)
        err = "diverged" if o.diverged else fmt(o.max_error_deg)
        below = not o.diverged and all(a < p / 5 for a, p in zip(o.max_error_deg, pd.max_error_deg, strict=True))
        sat = f"{o.saturated_steps}{'' if o.saturated_steps <= allow else ' **over**'}"
        peer = "yes" if o.worst_deg <= best.worst_deg else "**no**"
        cells += [err, sat, peer + ("" if below else " (not < PD/5)")]
    return (f"| {case.label} | {cells[0]} | {cells[1]} | {cells[2]} | {cells[3]} | {cells[4]} | {cells[5]} "
            f"| {allow:.0f} | {best.controller} {best.worst_deg:.3g} |")  # fmt: skip


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--periods", type=float, nargs="+", default=list(rl.PERIODS))
    p.add_argument("--plants", nargs="+", default=list(rl.PLANTS), choices=rl.PLANTS)
    p.add_argument("--stretch", action="store_true", help="add the 10 ms cases with puma560")
    args = p.parse_args(argv)
    cases = rl.study_cases(periods=args.periods, plants=args.plants)
    if args.stretch:
        cases += rl.study_cases(periods=(1e-2,), effects=("puma560",), plants=args.plants)
    print("| case | without: max error [deg] | sat. | <= every peer | with preview: max error [deg] | sat. "
          "| <= every peer | PD allowance | best peer (worst joint) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    for c in cases:
        print(row(c), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
