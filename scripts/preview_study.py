"""The saturation preview of ``adaptive-residual`` on the real-loop study's cases: without and with it, against
PD's allowance and the best peer (``slotine-li`` either form and body set, ``dob`` either form).

    PYTHONPATH=src python scripts/preview_study.py [--periods 1e-3 5e-3] [--plants pinocchio mujoco] [--stretch]
    PYTHONPATH=src python scripts/preview_study.py --campaign [--subset 100] [--seed 0] [--workers 2]
    PYTHONPATH=src python scripts/preview_study.py --mismatch

Prints a markdown table: per case, the worst joint and the max error per joint of ``adaptive-residual`` with
``preview=False`` and ``preview=True`` (the default: on with a delay D >= 1), their saturated steps against PD's
allowance (1.1 x PD's + 2), the best peer and whether each form is at most every peer's worst joint.
``--stretch`` adds the 10 ms cases with ``puma560``.

``--campaign`` prints instead the PUMA campaign's comparison (``scripts/anti_windup_study.py``'s tables): without
the preview (``preview=False``), with it, and with it ungated (``preview_gated=False``, a plan wherever clipping
is forecast), on the cases the published campaign names for any form of ``adaptive-residual`` and on a seeded
random subset.
``--mismatch``: the assumed delay one period off, with the preview (``--mechanism CASE``: one campaign case's plans
and gates).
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
    for opts in ({"preview": False}, {"preview": True}):
        o = rl.run_case(case, "adaptive-residual", opts)
        err = "diverged" if o.diverged else fmt(o.max_error_deg)
        below = not o.diverged and all(a < p / 5 for a, p in zip(o.max_error_deg, pd.max_error_deg, strict=True))
        sat = f"{o.saturated_steps}{'' if o.saturated_steps <= allow else ' **over**'}"
        peer = "yes" if o.worst_deg <= best.worst_deg else "**no**"
        cells += [err, sat, peer + ("" if below else " (not < PD/5)")]
    return (f"| {case.label} | {cells[0]} | {cells[1]} | {cells[2]} | {cells[3]} | {cells[4]} | {cells[5]} "
            f"| {allow:.0f} | {best.controller} {best.worst_deg:.3g} |")  # fmt: skip


#: (label, options with a delay, options without) of the campaign comparison.
CAMPAIGN_VARIANTS = (
    ("without the preview", {"preview": False}, {"preview": False}),
    ("preview", {"preview": True}, {"preview": True}),
    ("preview ungated", {"preview": True, "preview_gated": False}, {"preview": True, "preview_gated": False}),
)


def campaign(subset: int, seed: int, workers: int) -> None:
    import numpy as np

    import anti_windup_study as aw  # (this folder: the campaign's cases, runs and table)

    raw = aw.campaign_raw(CAMPAIGN_VARIANTS)
    named = aw.published_cases()
    rows = aw.run_cases(raw, named, workers)
    print(aw.campaign_table(rows, CAMPAIGN_VARIANTS, "Campaign cases the published run names"), "\n", flush=True)
    cases = sorted(np.random.default_rng(seed).choice(aw.read_toml(aw.SPEC)["cases"], subset, replace=False).tolist())
    print(aw.campaign_table(aw.run_cases(raw, cases, workers), CAMPAIGN_VARIANTS, f"A random subset (seed {seed})"))


def mismatch() -> None:
    """The assumed delay one period off the loop's (both directions, >= 0), with the preview, on the 12 cases of
    both plants: below PD on every joint? (The default otherwise: the delay estimate with an assumed delay >= 1.)"""
    n = below = 0
    for c in rl.study_cases(plants=rl.PLANTS):
        pd = rl.run_case(c, "pd")
        for assumed in (c.delay - 1, c.delay + 1):
            if assumed >= 0:
                o = rl.run_case(c, "adaptive-residual", {"delay": assumed, "preview": True})
                ok = not o.diverged and all(a < p for a, p in zip(o.max_error_deg, pd.max_error_deg, strict=True))
                n, below = n + 1, below + ok
                print(f"| {c.label} | {assumed} | {fmt(o.max_error_deg)} | {o.saturated_steps} | "
                      f"{'yes' if ok else '**no**'} |", flush=True)  # fmt: skip
    print(f"\n{below} of {n} below PD on every joint")


def mechanism(case: int) -> str:
    """Campaign case ``case``: per variant its worst joint and saturated steps, and the preview's events (the plans
    made or rejected with their largest position deviation, the gates that closed)."""
    import math

    import numpy as np

    import anti_windup_study as aw
    from pinadapt import build, make_controller, run_setup
    from pinadapt.campaign.spec import draw_case, parse, settings_for
    from pinadapt.controllers import with_plant_delay
    from pinadapt.metrics import compute_metrics

    spec = parse(aw.campaign_raw(CAMPAIGN_VARIANTS))
    params = draw_case(spec, case)
    form = "@0" if params["delay"] == 0 else "@d"
    lines, setup = [f"Campaign case {case} ({params['period'] * 1e3:g} ms, delay {params['delay']}):", ""], None
    for entry in spec.controllers:
        if not entry.label.endswith(form):
            continue
        s = settings_for(spec, case, entry, params)
        setup = setup or build(s)
        ctrl = make_controller(entry.name, setup.nominal, **with_plant_delay(entry.name, s.options, s.delay))
        m = compute_metrics(run_setup(setup, ctrl, settings=s, compare=False))
        lines.append(f"- {entry.label[:-2]}: {' '.join(f'{e:.3g}' for e in m.max_error_deg)} deg, "
                     f"{m.saturated_steps} saturated steps")  # fmt: skip
        pv = getattr(ctrl, "_preview", None)
        events = {}  # (what, deviation) -> the steps it happened at, in order
        for k, what, dev in pv.events if pv is not None else ():
            events.setdefault(what, []).append(f"{k}" + ("" if math.isnan(dev) else f" ({np.degrees(dev):.2f} deg)"))
        for what, ks in events.items():
            lines.append(f"  - {what}: steps {', '.join(ks[:6])}{' ...' if len(ks) > 6 else ''}")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--periods", type=float, nargs="+", default=list(rl.PERIODS))
    p.add_argument("--plants", nargs="+", default=list(rl.PLANTS), choices=rl.PLANTS)
    p.add_argument("--stretch", action="store_true", help="add the 10 ms cases with puma560")
    p.add_argument("--campaign", action="store_true", help="only the PUMA campaign's cases (see above)")
    p.add_argument("--subset", type=int, default=100, help="random campaign cases (default 100)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random subset (default 0)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--mechanism", type=int, default=None, metavar="CASE", help="only one campaign case's events")
    p.add_argument("--mismatch", action="store_true", help="only the assumed delay one period off, with the preview")
    args = p.parse_args(argv)
    if args.mismatch:
        print("| case | assumed delay | with preview [deg] | sat. | below PD |\n|---|---|---|---|---|")
        mismatch()
        return 0
    if args.mechanism is not None:
        print(mechanism(args.mechanism))
        return 0
    if args.campaign:
        campaign(args.subset, args.seed, args.workers)
        return 0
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
