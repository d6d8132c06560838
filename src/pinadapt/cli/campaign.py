"""``pinadapt campaign SPEC --out DIR``: a robustness campaign (Monte Carlo over uncertain plants), resumable."""

from __future__ import annotations

import argparse


def add_parser(sub) -> None:
    p = sub.add_parser(
        "campaign",
        help="every controller on many drawn plants: results.jsonl, summary, CSV and figures (resumable)",
        description="Run a campaign spec (TOML); rerun the same command to resume an interrupted one.",
    )
    p.add_argument("spec", help="the campaign spec (TOML), e.g. examples/campaign_puma.toml")
    p.add_argument("--out", required=True, help="output folder (results.jsonl, summary.md, ...); resumed if present")
    p.add_argument("--cases", type=int, default=None, help="run the first N cases of the spec")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default one per core)")
    p.add_argument(
        "--scheduler",
        default=None,
        help="'local' (a Dask LocalCluster on 127.0.0.1) or tcp://HOST:PORT of a running `dask scheduler`",
    )
    p.add_argument(
        "--scheduler-timeout", type=float, default=None, help="seconds to wait for the scheduler (default 10)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .. import campaign

    timeout = campaign.SCHEDULER_TIMEOUT if args.scheduler_timeout is None else args.scheduler_timeout
    res = campaign.run(
        args.spec,
        args.out,
        workers=args.workers,
        scheduler=args.scheduler,
        cases=args.cases,
        progress=not args.quiet,
        scheduler_timeout=timeout,
    )
    print((res.files["summary.md"]).read_text(), end="")
    print(
        f"# {res.ran} cases run, {res.resumed} resumed, {res.wall_time_s:.1f} s; files in {args.out}: "
        + ", ".join(res.files)
    )
    return 0
