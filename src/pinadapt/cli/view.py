"""``pinadapt view``: watch a run in meshcat (served on 127.0.0.1 only), or write a self-contained HTML animation."""

from __future__ import annotations

import argparse
import time
import warnings

from ._common import add_run_options, settings_from_args


def add_parser(sub) -> None:
    p = sub.add_parser("view", help="watch a run in a meshcat browser view (loopback only) or write an HTML file")
    add_run_options(p, controller_default="adaptive")
    v = p.add_argument_group("view")
    v.add_argument("--run", default=None, help="show this saved run (.npz from `simulate --save`) instead")
    v.add_argument("--html", default=None, help="write a self-contained HTML animation here and exit")
    v.add_argument("--speed", type=float, default=1.0, help="playback speed factor (default 1)")
    v.add_argument("--no-loop", action="store_true", help="play once instead of looping")
    v.add_argument("--port", type=int, default=None, help="HTTP port of the viewer (default: first free from 7000)")
    v.add_argument("--measured", action="store_true", help="draw the measured state instead of the true one")
    v.add_argument("--seconds", type=float, default=None, help="serve this long, then exit (default: until Ctrl-C)")
    p.set_defaults(func=run)


def _robot_for(args: argparse.Namespace, result):
    from ..model import load_robot

    explicit = args.urdf or (args.robot if args.robot != "puma3" or not args.run else None)
    source = explicit or result.settings.get("robot_source") or result.settings.get("robot") or "puma3"
    if not explicit:
        from ..loading import check_robot_source

        check_robot_source(source, repr(str(args.run)))
    dirs = args.package_dir or result.settings.get("package_dirs")
    return load_robot(source, package_dirs=dirs, payload_frame=args.payload_frame)


def run(args: argparse.Namespace) -> int:
    from .. import validation as val
    from ..extras import require
    from ..io import check_writable
    from ..result import SimulationResult
    from ..runs import run as run_sim
    from ..viewer import html_from_result, view_result

    with warnings.catch_warnings():  # meshcat's server module imports a deprecated pyzmq module
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        for module in ("meshcat", "trimesh"):
            require(module, "pinadapt view")

    speed = val.positive("--speed", args.speed)
    if args.html:
        check_writable(args.html, "--html")
    if args.seconds is not None:
        val.positive("--seconds", args.seconds)
    if args.run:
        result = SimulationResult.load(args.run)
    else:
        result = run_sim(settings_from_args(args))
        if result.diverged:
            print(f"note: the run diverged: {result.reason}")
    robot = _robot_for(args, result)
    if args.html:
        path = html_from_result(result, robot, args.html, measured=args.measured, speed=speed, loop=not args.no_loop)
        print(f"wrote {path}")
        return 0
    viewer = view_result(result, robot, speed=speed, loop=not args.no_loop, measured=args.measured, port=args.port)
    with viewer:
        print(f"meshcat viewer: {viewer.url}  (127.0.0.1 only; Ctrl-C to stop)", flush=True)
        start = time.monotonic()
        try:
            while args.seconds is None or time.monotonic() - start < args.seconds:
                time.sleep(0.2)
        except KeyboardInterrupt:
            print("stopping the viewer")
    return 0
