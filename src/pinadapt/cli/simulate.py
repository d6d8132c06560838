"""``pinadapt simulate``: one closed-loop run, a short table, optional JSON metrics and ``.npz`` log."""

from __future__ import annotations

import argparse
import math

from ._common import add_run_options, settings_from_args


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="run one closed-loop simulation and print its metrics")
    add_run_options(p)
    p.add_argument(
        "--json",
        default=None,
        help="write the metrics and settings to this JSON file (- for stdout: the table goes to stderr)",
    )
    p.add_argument("--save", default=None, help="write the whole run to this .npz file (- for stdout)")
    p.set_defaults(func=run)


def metrics_payload(result, metrics, units: list[str] | None = None) -> dict:
    """The JSON object of ``simulate --json``: metrics per joint, scalars and the settings.

    ``units``: the unit of each joint's coordinate (``rad`` or ``m``, :attr:`pinadapt.RobotModel.dof_units`); the
    ``*_deg`` values of a prismatic joint are then degrees of metres, read them with ``joint_units``.
    """
    m = metrics.to_dict()
    keys = (
        "max_error_deg", "max_error_mm", "final_error_mm", "rms_error_deg", "peak_torque_nm", "saturated_steps",
        "diverged", "reason", "wall_time_s", "worst_case_mm", "ee_max_error_mm", "step_time_us",
    )  # fmt: skip
    out = {k: m[k] for k in keys}
    if units is not None:
        out["joint_units"] = list(units)
    out["settings"] = result.settings
    return _strict_json(out)


def _strict_json(obj):
    """``obj`` with every non-finite float replaced by None: ``json`` would write NaN, which is not JSON."""
    if isinstance(obj, dict):
        return {k: _strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict_json(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def format_table(result, metrics, units: list[str] | None = None) -> str:
    """A short human-readable table of the run, each joint in its own units.

    ``units``: the unit of each joint's coordinate (``rad`` or ``m``). A revolute joint's errors are in deg and its
    torque in N m; a prismatic joint's errors in mm and its force in N. The columns in mm along the paper's link radii
    (its Table 1) are printed for the paper's PUMA only; for any other arm the last line gives the end-effector
    (payload frame) error from forward kinematics instead.
    """
    n = len(metrics.max_error_deg)
    units = list(units) if units is not None else ["rad"] * n
    paper = result.settings.get("robot") == "puma3"
    head = f"{'joint':>5} {'max |e|':>12} {'rms |e|':>12}"
    head += f" {'max |e| mm':>11} {'final mm':>9}" if paper else f" {'final |e|':>12}"
    lines = [
        f"{result.settings.get('robot')} / {result.settings.get('controller')}  payload "
        f"{result.settings.get('payload', 0):g} kg  T = {result.period * 1e3:g} ms  {result.steps} steps",
        head + f" {'peak |tau|':>14}",
    ]
    for j in range(n):
        if units[j] == "m":  # the "deg" metrics of a prismatic joint are degrees of metres: back to mm
            to = 1e3 * math.pi / 180.0
            unit, effort = "mm", "N"
            final = metrics.final_error_mm[j] / result_radius(result, j)  # [mm]
        else:
            to, unit, effort = 1.0, "deg", "N m"
            final = math.degrees(metrics.final_error_mm[j] / result_radius(result, j) / 1e3)  # [deg]
        peak, rms = metrics.max_error_deg[j] * to, metrics.rms_error_deg[j] * to
        row = f"{j + 1:>5} {peak:>8.4f} {unit:<3} {rms:>8.4f} {unit:<3}"
        if paper:
            row += f" {metrics.max_error_mm[j]:>11.2f} {metrics.final_error_mm[j]:>9.2f}"
        else:
            row += f" {final:>8.4f} {unit:<3}"
        lines.append(row + f" {metrics.peak_torque_nm[j]:>10.2f} {effort}")
    if not paper and math.isfinite(metrics.ee_max_error_mm):
        lines.append(
            f"end effector: max error {metrics.ee_max_error_mm:.3f} mm (forward kinematics of the payload frame)"
        )
    lines.append(
        f"saturated steps {metrics.saturated_steps}   diverged {metrics.diverged}   loop {metrics.wall_time_s:.3f} s"
        f"   controller step {metrics.step_time_us:.1f} us (median)"
    )
    if metrics.diverged:
        lines.append(f"diverged: {metrics.reason}")
    return "\n".join(lines)


def result_radius(result, j: int) -> float:
    """The radius [m] by which the metrics turned joint j's error into a distance (the run's ``table_radii``)."""
    radii = result.settings.get("table_radii") or []
    return float(radii[j]) if j < len(radii) and radii[j] else 1.0


def _run_time(settings) -> float:
    """The run's length [s] as its settings give it (for a trajectory file: at least the default motion's)."""
    from .. import puma_params

    if settings.duration is not None:
        return float(settings.duration)
    motion = settings.motion_duration or puma_params.MOTION_DURATION
    return (motion + settings.dwell) * 2 * settings.cycles if settings.cycles else motion


def run(args: argparse.Namespace) -> int:
    import sys

    from ..metrics import compute_metrics
    from ..runs import build, run_setup

    to_stdout = False  # stdout carries the table, or the one output sent there with "-" (the table then on stderr)
    if args.json or args.save:  # the output module only for a run with outputs
        from ..exceptions import InvalidParameterError
        from ..io import check_writable, is_stdout

        for path, name in ((args.json, "--json"), (args.save, "--save")):
            if path:
                check_writable(path, name)
        if is_stdout(args.json) and is_stdout(args.save):
            raise InvalidParameterError("--json/--save", "-", "only one of them can go to stdout (-)")
        to_stdout = is_stdout(args.json) or is_stdout(args.save)
    settings = settings_from_args(args)
    setup = build(settings)
    # The true arm's kinematics give the end-effector (payload frame) error; the payload does not change them.
    robot = setup.true_robot
    if args.save and not is_stdout(args.save):  # the destination must have room for the result, before the run
        from ..budget import result_bytes

        steps = _run_time(settings) / settings.period
        size = result_bytes(steps, robot.model.nq, robot.model.nv, settings.controller)
        check_writable(args.save, "--save", size=size)
    result = run_setup(setup)
    metrics = compute_metrics(result, robot=robot)
    print(format_table(result, metrics, robot.dof_units), file=sys.stderr if to_stdout else sys.stdout)
    if args.json:
        from ..io import atomic_write_json

        atomic_write_json(args.json, metrics_payload(result, metrics, robot.dof_units))
    if args.save:
        result.save(args.save)
    return 0
