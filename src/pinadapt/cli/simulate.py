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
    """A short human-readable table of the run.

    ``units``: the unit of each joint's coordinate (``rad`` or ``m``); a prismatic joint's row gives its errors in
    mm and its force in N, and says so.
    """
    n = len(metrics.max_error_deg)
    units = list(units) if units is not None else ["rad"] * n
    lines = [
        f"{result.settings.get('robot')} / {result.settings.get('controller')}  payload "
        f"{result.settings.get('payload', 0):g} kg  T = {result.period * 1e3:g} ms  {result.steps} steps",
        f"{'joint':>5} {'max |e| deg':>12} {'max |e| mm':>11} {'final mm':>9} {'rms deg':>9} {'peak |tau| Nm':>14}",
    ]
    for j in range(n):
        if units[j] == "m":  # the "deg" metrics of a prismatic joint are degrees of metres: back to mm
            mm = 1e3 * math.radians(metrics.max_error_deg[j])
            final = metrics.final_error_mm[j] / result_radius(result, j)
            rms = 1e3 * math.radians(metrics.rms_error_deg[j])
            lines.append(
                f"{j + 1:>5} {mm:>9.4f} mm {mm:>11.2f} {final:>9.2f} {rms:>6.4f} mm "
                f"{metrics.peak_torque_nm[j]:>12.2f} N   (prismatic: mm and N)"
            )
            continue
        lines.append(
            f"{j + 1:>5} {metrics.max_error_deg[j]:>12.4f} {metrics.max_error_mm[j]:>11.2f} "
            f"{metrics.final_error_mm[j]:>9.2f} {metrics.rms_error_deg[j]:>9.4f} {metrics.peak_torque_nm[j]:>14.2f}"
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


def run(args: argparse.Namespace) -> int:
    import sys

    from ..closed_loop import run as run_sim
    from ..exceptions import InvalidParameterError
    from ..io import atomic_write_json, check_writable, is_stdout
    from ..metrics import compute_metrics
    from ..model import load_robot

    for path, name in ((args.json, "--json"), (args.save, "--save")):
        if path:
            check_writable(path, name)
    if is_stdout(args.json) and is_stdout(args.save):
        raise InvalidParameterError("--json/--save", "-", "only one of them can go to stdout (-)")
    settings = settings_from_args(args)
    result = run_sim(settings)
    # The robot's kinematics give the end-effector (payload frame) error; the payload does not change them.
    robot = load_robot(settings.robot, package_dirs=settings.package_dirs, payload_frame=settings.payload_frame)
    metrics = compute_metrics(result, robot=robot)
    # stdout carries the table, or the one output sent there with "-" (then the table goes to stderr)
    to_stdout = is_stdout(args.json) or is_stdout(args.save)
    print(format_table(result, metrics, robot.dof_units), file=sys.stderr if to_stdout else sys.stdout)
    if args.json:
        atomic_write_json(args.json, metrics_payload(result, metrics, robot.dof_units))
    if args.save:
        result.save(args.save)
    return 0
