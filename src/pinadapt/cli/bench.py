"""``pinadapt bench``: control-step latency, plant and simulation speed, growth with n, against the floor.

Run on demand; the machine's other load shows in the numbers, so compare ratios measured in the same run.
"""

from __future__ import annotations

import argparse


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="benchmark control steps, the plant, whole runs and `pinadapt paper`")
    p.add_argument("--json", default=None, help="write the machine description and the results to this JSON file")
    p.add_argument("--quick", action="store_true", help="few repetitions and no `pinadapt paper` (a rough look)")
    p.add_argument("--figure", default=None, help="draw the scaling figure (cost against n) to this PNG")
    p.add_argument("--markdown", action="store_true", help="print the table as markdown")
    p.add_argument("--robots", nargs="+", default=None, help="arms of the per-step benchmark (default puma3 ur5 panda)")
    p.add_argument("--controllers", nargs="+", default=None, help="controllers (default: all five)")
    p.add_argument("--scaling", type=int, nargs="*", default=None, help="joint counts of the synthetic chains")
    p.add_argument("--replays", type=int, default=None, help="timed closed-loop replays per controller")
    p.add_argument("--paper", dest="paper", action="store_true", default=None, help="time `pinadapt paper`")
    p.add_argument("--no-paper", dest="paper", action="store_false", help="do not time `pinadapt paper`")
    p.add_argument("--campaign", dest="campaign", action="store_true", default=None, help="time campaigns")
    p.add_argument("--no-campaign", dest="campaign", action="store_false", help="do not time campaigns")
    p.add_argument("--no-dask", action="store_true", help="time campaigns without the Dask cluster")
    p.add_argument(
        "--campaign-rounds", type=int, default=None, help="rounds of the campaign set-ups and the machine's ceiling"
    )
    p.add_argument("--duration", type=float, default=None, help="length of each run [s] (default 1; for smoke tests)")
    p.add_argument("--threads", type=int, default=1, help="BLAS threads (default 1: faster on tiny matrices)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:

    from .. import bench
    from ..io import atomic_write_json, check_writable
    from ..progress import Progress

    if args.json:
        check_writable(args.json, "--json")
    if args.figure:
        from ..extras import require

        check_writable(args.figure, "--figure")
        require("matplotlib", "pinadapt bench --figure")
    bench.limit_blas_threads(args.threads)
    overrides: dict = {}
    if args.robots is not None:
        overrides["robots"] = tuple(args.robots)
    if args.controllers is not None:
        overrides["controllers"] = tuple(args.controllers)
        overrides["scaling_controllers"] = tuple(args.controllers)
    if args.scaling is not None:
        overrides["scaling_n"] = tuple(args.scaling)
    if args.replays is not None:
        overrides["replays"] = args.replays
    if args.duration is not None:
        overrides["duration"] = args.duration
    if args.paper is not None:
        overrides["paper"] = args.paper
    if args.campaign is not None:
        overrides["campaign"] = args.campaign
    if args.no_dask:
        overrides["campaign_dask"] = False
    if args.campaign_rounds is not None:
        overrides["campaign_rounds"] = args.campaign_rounds
    cfg = bench.BenchConfig.quick(**overrides) if args.quick else bench.BenchConfig(**overrides)

    bar = Progress(len(bench.entries_to_run(cfg)), unit="entries")
    report = bench.run_benchmarks(cfg, threads=args.threads, progress=bar)
    print(f"# {report['machine']['description']}; BLAS threads {args.threads}")
    print(bench.format_table(report, markdown=args.markdown))
    for prefix in ("step/adaptive", "step/pd", "plant-step", "floor/rnea"):
        p = bench.growth_exponent(report, prefix)
        if p is not None:
            print(f"# {prefix}: cost ~ n^{p:.2f} over the synthetic chains")
    if args.json:
        atomic_write_json(args.json, report)
    if args.figure:
        bench.plot_scaling(report, args.figure)
    return 0
