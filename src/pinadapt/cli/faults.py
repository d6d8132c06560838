"""``pinadapt faults``: long runs, a payload picked up mid-motion, quantization and noise (tables and figures)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("faults", help="reliability study: long runs, payload pick-up, encoders, noise")
    p.add_argument("--out", default="results/faults", help="output folder (default results/faults)")
    p.add_argument("--duration", type=float, default=60.0, help="length of the long runs [s] (default 60)")
    p.add_argument("--period", type=float, default=1e-3, help="sampling period T [s]")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor noise")
    p.add_argument("--no-long", action="store_true", help="skip the long runs")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .. import validation as val
    from ..io import atomic_write_json, atomic_write_text, check_writable
    from ..reliability import fault_markdown, fault_study, long_run_markdown, long_run_study, plot_errors, plot_trace

    out = Path(args.out)
    check_writable(out / "faults.json", "--out")
    val.positive("--duration", args.duration)
    val.positive("--period", args.period)

    def progress(msg: str) -> None:
        if not args.quiet:
            print(f"[faults] {msg}", file=sys.stderr, flush=True)

    rows, pickup = fault_study(period=args.period, seed=args.seed, progress=progress)
    atomic_write_json(out / "faults.json", {"rows": rows, "period_s": args.period, "seed": args.seed})
    md = "# Faults: payload 2.3 kg, torques saturated at the rated limits\n\n" + fault_markdown(rows)
    if pickup:
        plot_errors(pickup, out / "faults_pickup.png", "2.3 kg picked up at t = 0.3 s")
        md += "\n![pick-up](faults_pickup.png)\n"
    if not args.no_long:
        lrows, lres = long_run_study(args.duration, period=args.period, progress=progress)
        atomic_write_json(out / "long_runs.json", {"rows": lrows, "duration_s": args.duration})
        md += f"\n# Long runs: {args.duration:g} s of the paper's motion forth and back, 2.3 kg\n\n"
        md += long_run_markdown(lrows)
        if lres:
            plot_trace(lres, out / "long_run_trace.png")
            md += "\n![trace(P)](long_run_trace.png)\n"
    atomic_write_text(out / "faults.md", md)
    print(md)
    return 0
