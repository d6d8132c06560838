"""``pinadapt paper``: reproduce the paper's Section 3 (Table 1, sensitivity, Figs. 3-14, report) in one command."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser(
        "paper",
        help="reproduce the paper: Table 1, sensitivity, figures and report.md",
        description="Run every experiment of Lee & Chung (1982), Section 3, and write table1.md/csv/json, "
        "sensitivity.md/csv/json, claims.json, figures/*.png and report.md into --out.",
    )
    p.add_argument("--out", default="results", help="output folder (default results/)")
    p.add_argument("--quick", action="store_true", help="fewer sensitivity cases (a test-sized run)")
    p.add_argument("--no-progress", action="store_true", help="no progress line on stderr")
    p.add_argument(
        "--jobs", type=int, default=None, help="worker processes for the runs and figures (default: one per core)"
    )
    p.add_argument(
        "--controllers",
        nargs="+",
        default=None,
        help="controllers to compare (default all registered): pd adaptive-si adaptive-deg onestep-analytic "
        "tvlqr-analytic adaptive-residual",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .. import validation as val
    from ..experiments import run_paper
    from ..extras import require
    from ..io import check_writable

    require("matplotlib", "pinadapt paper (its figures)")

    out = Path(args.out)
    check_writable(out / "report.md", "--out")
    if args.jobs is not None:
        val.integer("--jobs", args.jobs, low=1)
    pr = run_paper(out, quick=args.quick, jobs=args.jobs, progress=not args.no_progress, controllers=args.controllers)
    counts: dict[str, int] = {}
    for c in pr.claims:
        counts[c["verdict"]] = counts.get(c["verdict"], 0) + 1
    print(f"wrote {len(pr.files)} files and {len(pr.figures)} figures to {out}/ in {pr.runtime_s:.1f} s")
    for c in pr.claims:
        print(f"  [{c['verdict']:>14}] {c['claim']}")
    if pr.missing:
        print(f"not run (controller not registered): {', '.join(pr.missing)}", file=sys.stderr)
    return 0
