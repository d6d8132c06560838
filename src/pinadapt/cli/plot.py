"""``pinadapt plot run.npz``: a saved run's tracking errors, torques and, for adaptive runs, trace(P) and the
identified vs analytic A, B, as PNG files."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser(
        "plot",
        help="draw a saved run (.npz): errors, torques, trace(P), identified vs analytic A/B",
        description="Draw a run saved by `pinadapt simulate --save run.npz` to PNG files in --out: "
        "<prefix>_errors.png, <prefix>_torques.png and, for runs that identify A and B, <prefix>_trace_P.png and "
        "<prefix>_identified.png (the analytic A, B of the true arm, rebuilt from the run's settings).",
    )
    p.add_argument("run", help="a run saved with `pinadapt simulate --save`")
    p.add_argument("--out", default=None, help="output folder (default: the run's folder)")
    p.add_argument("--prefix", default=None, help="file name prefix (default: the run's file name)")
    p.add_argument("--no-identified", action="store_true", help="skip the identified vs analytic A/B figure")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..exceptions import InvalidParameterError, PinadaptError
    from ..extras import require
    from ..runs import build

    require("matplotlib", "pinadapt plot")
    from ..experiments import identified
    from ..io import check_writable
    from ..loading import check_robot_source
    from ..plots import plot_run
    from ..result import SimulationResult

    src = Path(args.run)
    if not src.is_file():
        raise PinadaptError(f"{str(src)!r} is not a file (expected a run saved with `pinadapt simulate --save`)")
    out = Path(args.out) if args.out else src.parent
    prefix = args.prefix or src.stem
    check_writable(out / f"{prefix}_errors.png", "--out")
    result = SimulationResult.load(src)
    for key in ("robot", "robot_source"):  # a hostile run could name any file on the machine: never read it
        check_robot_source(result.settings.get(key, ""), repr(str(src)))
    setup, limits, comparison = None, None, None
    try:  # the models of the run, for the torque limits and the analytic A, B
        setup = build(identified.settings_of(result))
        limits = setup.plant.torque_limit.tolist() if result.settings.get("saturate", True) else None
    except (PinadaptError, TypeError, ValueError) as exc:  # settings of another version, or tampered with
        if isinstance(exc, InvalidParameterError) and exc.name == "trajectory_sha256":
            raise  # the run's trajectory file has changed since: refused, never drawn against another reference
        print(f"pinadapt plot: warning: cannot rebuild the run's models ({exc}); drawing without them", file=sys.stderr)
    if (
        not args.no_identified
        and "A_hat" in result.diagnostics
        and (setup is not None or "A_true" in result.diagnostics)
    ):
        comparison = identified.comparison(result, setup)
    for path in plot_run(result, out, prefix=prefix, comparison=comparison, limits=limits):
        print(path)
    return 0
