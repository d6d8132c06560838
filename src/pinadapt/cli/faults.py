"""``pinadapt faults``: long runs, a payload picked up mid-motion, quantization and noise (tables and figures).

Writes into ``--out``: ``faults.json`` and ``long_runs.json`` (the rows), ``faults.md`` (both tables),
``faults_pickup.png`` (|error| of each controller under the pick-up), ``long_run_trace.png`` (trace(P) over the
long runs) and ``long_run_cycles.png`` (max error per cycle). Every file is written atomically, after the runs.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from ._common import add_plant_options, plant_arguments, plant_settings_from_args


def add_parser(sub) -> None:
    from ..reliability import FAULT_SCENARIOS, FAULT_VARIANTS, LONG_RUN_VARIANTS

    p = sub.add_parser("faults", help="reliability study: long runs, payload pick-up, encoders, noise")
    p.add_argument("--out", default="results/faults", help="output folder (default results/faults)")
    p.add_argument("--duration", type=float, default=60.0, help="length of the long runs [s] (default 60)")
    p.add_argument("--dwell", type=float, default=0.5, help="rest at each end of the long runs' legs [s] (default 0.5)")
    p.add_argument("--period", type=float, default=1e-3, help="sampling period T [s]")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor noise")
    p.add_argument(
        "--variants",
        nargs="+",
        default=None,
        metavar="KEY",
        help="controllers of the fault study (default all): " + ", ".join(v.key for v in FAULT_VARIANTS),
    )
    p.add_argument(
        "--scenarios",
        nargs="+",
        default=None,
        metavar="KEY",
        help="fault scenarios (default all): " + ", ".join(s.key for s in FAULT_SCENARIOS),
    )
    p.add_argument(
        "--long-variants",
        nargs="+",
        default=None,
        metavar="KEY",
        help="variants of the long runs (default all): " + ", ".join(v.key for v in LONG_RUN_VARIANTS),
    )
    p.add_argument("--no-long", action="store_true", help="skip the long runs")
    p.add_argument("--no-faults", action="store_true", help="skip the fault scenarios")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    add_plant_options(p)
    p.set_defaults(func=run)


def _command(args: argparse.Namespace) -> str:
    """The command line that reproduces these files (options as parsed)."""
    parts = [
        "pinadapt",
        "faults",
        "--out",
        str(args.out),
        "--duration",
        f"{args.duration:g}",
        "--dwell",
        f"{args.dwell:g}",
    ]
    parts += ["--period", f"{args.period:g}", "--seed", str(args.seed)]
    for opt in ("variants", "scenarios", "long_variants"):
        if getattr(args, opt):
            parts += ["--" + opt.replace("_", "-"), *getattr(args, opt)]
    parts += [f"--{f.replace('_', '-')}" for f in ("no_long", "no_faults") if getattr(args, f)]
    parts += plant_arguments(args)
    return " ".join(shlex.quote(p) for p in parts)


def run(args: argparse.Namespace) -> int:
    from .. import validation as val
    from ..exceptions import InvalidParameterError
    from ..io import atomic_write_json, atomic_write_text, check_writable
    from ..reliability import (
        FAULT_SCENARIOS,
        FAULT_VARIANTS,
        LONG_RUN_VARIANTS,
        fault_markdown,
        fault_study,
        long_run_markdown,
        long_run_study,
        plot_cycles,
        plot_errors,
        plot_trace,
        select,
    )

    # Everything is checked before the first run: a bad option never costs minutes of simulation.
    if args.no_long and args.no_faults:
        raise InvalidParameterError("--no-long/--no-faults", True, "together they leave nothing to run; give one")
    out = Path(args.out)
    check_writable(out / "faults.json", "--out")
    val.positive("--duration", args.duration)
    val.positive("--period", args.period)
    val.scalar("--dwell", args.dwell, low=0.0)
    val.integer("--seed", args.seed)
    variants = select(FAULT_VARIANTS, args.variants, "fault variant")
    scenarios = select(FAULT_SCENARIOS, args.scenarios, "fault scenario")
    long_variants = select(LONG_RUN_VARIANTS, args.long_variants, "long-run variant")
    plant = plant_settings_from_args(args)
    pickups = [s.key for s in scenarios if "payload_pickup_time" in s.overrides]
    if plant["plant"] == "mujoco" and not args.no_faults and pickups:
        raise InvalidParameterError("--plant", "mujoco", "the pick-up scenarios run on the pinocchio plant only")

    def progress(msg: str) -> None:
        if not args.quiet:
            print(f"[faults] {msg}", file=sys.stderr, flush=True)

    command = _command(args)
    rows, pickup, lrows, lres = [], {}, [], {}
    if not args.no_faults:
        rows, pickup = fault_study(
            period=args.period,
            seed=args.seed,
            variants=variants,
            scenarios=scenarios,
            progress=progress,
            plant_settings=plant,
        )
    if not args.no_long:
        lrows, lres = long_run_study(
            args.duration,
            period=args.period,
            dwell=args.dwell,
            variants=long_variants,
            progress=progress,
            plant_settings=plant,
        )

    # All runs done: write the files (each atomically: a temporary file, then a rename).
    md = f"<!-- generated by `{command}` -->\n\n"
    if not args.no_faults:
        atomic_write_json(out / "faults.json", {"rows": rows, "period_s": args.period, "seed": args.seed})
        md += "# Faults: payload 2.3 kg, torques saturated at the rated limits\n\n" + fault_markdown(rows)
        if pickup:
            plot_errors(pickup, out / "faults_pickup.png", "2.3 kg picked up at t = 0.3 s")
            md += "\n![pick-up](faults_pickup.png)\n"
    if not args.no_long:
        atomic_write_json(out / "long_runs.json", {"rows": lrows, "duration_s": args.duration, "period_s": args.period})
        md += (
            f"\n# Long runs: {args.duration:g} s of the paper's motion forth and back, {args.dwell:g} s rests, "
            "2.3 kg\n\n"
        )
        md += long_run_markdown(lrows)
        if lres:
            plot_trace(lres, out / "long_run_trace.png")
            plot_cycles(lrows, out / "long_run_cycles.png")
            md += "\n![trace(P)](long_run_trace.png)\n\n![error per cycle](long_run_cycles.png)\n"
    atomic_write_text(out / "faults.md", md)
    print(md)
    return 0
