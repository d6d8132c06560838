"""``pinadapt robots``: the robots ``--robot`` accepts, with their degrees of freedom."""

from __future__ import annotations

import argparse


def add_parser(sub) -> None:
    p = sub.add_parser("robots", help="list the robots --robot accepts")
    p.add_argument("--no-load", action="store_true", help="names only, without loading each model")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..model import available_robots, load_robot

    for name, desc in available_robots().items():
        if args.no_load:
            print(f"{name:<10} {desc}")
            continue
        try:
            r = load_robot(name)
            print(f"{name:<10} {r.nv} dof (nq {r.nq})  payload frame {r.payload_frame!r}  {desc}")
        except Exception as exc:  # a missing optional package must not hide the other robots
            print(f"{name:<10} unavailable: {exc}")
    return 0
