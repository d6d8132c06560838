"""The comparison over arms: the same controllers on several example-robot-data arms (and the paper's PUMA).

Every arm gets the paper's experiment (Section 3, Table 1, case (c)) scaled to it:

- the *unknown payload* is a point mass at the arm's payload frame (``RobotModel.payload_frame``: the tool or
  flange of the chain) whose mass keeps the paper's payload-to-arm ratio,
  ``m_p = f * (2.3 kg / 29.54 kg) * m_arm = f * 0.0779 * m_arm``, where ``m_arm`` is the total mass of the moving
  links in the URDF (everything the joints carry, the hand included) and ``f`` the load fraction (1: the paper's
  "maximum load", 0.5: its half load). For the PUMA this is exactly the paper's 2.3 kg;
- the nominal model has the paper's *10% inertia error*, alternating in sign link by link: the rotational
  inertia about each link's centre of mass is scaled by (1.1, 0.9, 1.1, 0.9, ...) (the PUMA's (1.1, 0.9, 1.1));
- the motion is the paper's profile (constant acceleration switching sign at half time) over 1 s, along the
  arm's default motion (:func:`pinadapt.trajectory.default_motion`: every joint swings inside its limits).

Nothing is tuned per arm: every controller runs with its defaults (the paper's Q = 0.1 I, R = 1e-6 I, P(0),
r = 0.95, PD Kp = 100, Kv = 20), so the table says how each strategy transfers, including where it loses.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from . import puma_params
from . import validation as val
from .closed_loop import simulate
from .controllers import CONTROLLERS
from .exceptions import InvalidParameterError, PinadaptError, UnknownNameError
from .experiments.replicas import nudge_ulp, replica_note, replica_offsets, row_cell
from .metrics import compute_metrics
from .model import ERD_ARMS, RobotModel, load_robot
from .progress import Progress
from .runs import SimulationSettings, alternating_scale, build
from .tables import markdown_table, num
from .trajectory import default_motion

#: The paper's payload-to-arm mass ratio: its "maximum load (~2.3 kg)" over the PUMA's three links (29.54 kg).
PAPER_LOAD_RATIO: float = puma_params.MAX_LOAD / sum(puma_params.MASSES)

#: Arms of the default comparison: the paper's PUMA as the reference row, then every example-robot-data arm.
DEFAULT_ARMS: tuple[str, ...] = ("puma3", *ERD_ARMS)


@dataclass(frozen=True)
class Variant:
    """One column group of the comparison: a registered controller with fixed options.

    Attributes
    ----------
    label : str, the name in the table.
    controller : str, a key of :data:`pinadapt.controllers.CONTROLLERS`.
    options : dict, keyword arguments of the controller.
    """

    label: str
    controller: str
    options: dict = field(default_factory=dict)


def default_variants() -> list[Variant]:
    """PD, the paper's adaptive controller (SI and degree units), adaptive-residual when registered, TV-LQR."""
    out = [
        Variant("pd", "pd"),
        Variant("adaptive-si", "adaptive", {"units": "si"}),
        Variant("adaptive-deg", "adaptive", {"units": "deg"}),
    ]
    if "adaptive-residual" in CONTROLLERS:
        out.append(Variant("adaptive-residual", "adaptive-residual"))
    out.append(Variant("tvlqr-analytic", "tvlqr-analytic"))
    return out


def variants_by_label(labels: Iterable[str]) -> list[Variant]:
    """The default variants named by ``labels`` (also accepts any registered controller name with its defaults)."""
    known = {v.label: v for v in default_variants()}
    out = []
    for lab in labels:
        if lab in known:
            out.append(known[lab])
        elif lab in CONTROLLERS:
            out.append(Variant(lab, lab))
        else:
            raise UnknownNameError("controller variant", lab, sorted(set(known) | set(CONTROLLERS)))
    return out


def arm_mass(robot: RobotModel) -> float:
    """m_arm: total mass [kg] of the bodies the joints move (bodies 1 .. njoints-1, fixed children merged)."""
    return float(sum(robot.model.inertias[j].mass for j in range(1, robot.model.njoints)))


def scaled_payload(robot: RobotModel, load_fraction: float = 1.0) -> float:
    """The payload [kg] of the paper's ratio: m_p = load_fraction * PAPER_LOAD_RATIO * m_arm."""
    f = val.scalar("load fraction", load_fraction, low=0.0)
    return f * PAPER_LOAD_RATIO * arm_mass(robot)


@dataclass
class ArmRow:
    """One run of the comparison (one arm, one controller variant).

    Attributes
    ----------
    arm, variant, controller : names.
    dof : nv; nq : configuration size (nq > nv with continuous joints).
    payload_kg : the scaled payload; payload_frame : where it sits.
    max_error_deg : max over joints and time of |e_j(k)| [deg]; worst_joint : the joint where it happens.
    ee_max_error_mm : max over time of |p(q) - p(q_d)| of the payload frame [mm] (forward kinematics).
    final_error_deg : max over joints of |e_j(N)| at the end of the run [deg].
    peak_torque_ratio : max over joints of peak |tau_j| / effort limit_j (applied torques, so <= 1 when clipped).
    saturated_steps : periods with a clipped joint.
    diverged : bool; reason : why (empty otherwise).
    replicas : for a rounding-sensitive controller run on replicas (:func:`compare_arms`), every replica's row as a
        dict (the first is this run); empty otherwise.
    """

    arm: str
    variant: str
    controller: str
    dof: int
    nq: int
    payload_kg: float
    payload_frame: str
    max_error_deg: float
    worst_joint: str
    ee_max_error_mm: float
    final_error_deg: float
    peak_torque_ratio: float
    saturated_steps: int
    diverged: bool
    reason: str
    replicas: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)


def arm_settings(
    robot: RobotModel,
    variant: Variant,
    *,
    load_fraction: float = 1.0,
    inertia_error: float = 0.1,
    period: float = 1e-3,
    motion_duration: float | None = None,
    duration: float | None = None,
    plant_settings: dict | None = None,
    start_ulp: int = 0,
) -> SimulationSettings:
    """The settings of one comparison run: the scaled payload at the robot's payload frame, the alternating
    inertia error (none when ``inertia_error`` is 0), the paper's motion profile along the default motion;
    ``plant_settings``: plant fields of :class:`SimulationSettings` (plant, delay, viscous, ..., effects);
    ``start_ulp``: a replica, the default motion's start angles [deg] moved by (k, -k, k, ...) ulp."""
    e = val.scalar("inertia error", inertia_error, low=0.0, high=1.0, high_open=True)
    links = robot.model.njoints - 1
    q0_deg = None
    if start_ulp:
        q0 = np.degrees(default_motion(robot)[0])
        q0_deg = tuple(float(x) for x in nudge_ulp(q0, start_ulp * (-1) ** np.arange(len(q0))))
    return SimulationSettings(
        robot=robot.name if robot.urdf_path is None or robot.name == "puma3" else str(robot.urdf_path),
        controller=variant.controller,
        payload=scaled_payload(robot, load_fraction),
        payload_frame=robot.payload_frame,
        period=period,
        trajectory="paper",
        motion_duration=motion_duration,
        duration=duration,
        inertia_scale=alternating_scale(links, e) if e > 0 else None,
        package_dirs=robot.package_dirs or None,
        options=dict(variant.options),
        q0_deg=q0_deg,
        **(plant_settings or {}),
    )


def run_arm(robot: RobotModel | str, variant: Variant, **scenario) -> ArmRow:
    """One comparison run of ``variant`` on ``robot`` (a name or a loaded model); ``scenario``: see
    :func:`arm_settings` (load_fraction, inertia_error, period, motion_duration, duration, plant_settings,
    start_ulp)."""
    model = load_robot(robot) if isinstance(robot, str) else robot
    s = arm_settings(model, variant, **scenario)
    setup = build(s, robot=model)
    res = simulate(setup.controller, setup.plant, setup.reference, settings=s.to_dict(), delay=s.delay)
    m = compute_metrics(res, robot=setup.true_robot)
    e = np.asarray(m.max_error_deg)
    j = int(np.nanargmax(e)) if np.any(np.isfinite(e)) else 0
    peak = np.asarray(m.peak_torque_nm) / setup.true_robot.effort_limit
    final = np.abs(res.error[res.steps])
    return ArmRow(
        arm=model.name,
        variant=variant.label,
        controller=variant.controller,
        dof=model.nv,
        nq=model.nq,
        payload_kg=s.payload,
        payload_frame=setup.true_robot.payload_frame,
        max_error_deg=float(e[j]),
        worst_joint=_dof_names(model)[j],
        ee_max_error_mm=float(m.ee_max_error_mm),
        final_error_deg=float(np.degrees(np.nanmax(final))) if np.any(np.isfinite(final)) else math.nan,
        peak_torque_ratio=float(np.nanmax(peak)) if np.any(np.isfinite(peak)) else math.nan,
        saturated_steps=m.saturated_steps,
        diverged=m.diverged,
        reason=m.reason,
    )


def _dof_names(robot: RobotModel) -> list[str]:
    """The joint name of each tangent-space coordinate (nv names)."""
    m = robot.model
    return [m.names[j] for j in range(1, m.njoints) for _ in range(m.joints[j].nv)]


def compare_arms(
    arms: Iterable[str] = DEFAULT_ARMS,
    variants: Sequence[Variant] | None = None,
    *,
    load_fraction: float = 1.0,
    inertia_error: float = 0.1,
    period: float = 1e-3,
    motion_duration: float | None = None,
    duration: float | None = None,
    progress: Progress | None = None,
    plant_settings: dict | None = None,
    replicas: int = 1,
) -> list[ArmRow]:
    """Every variant on every arm (``plant_settings``: the plant fields of :class:`SimulationSettings`).

    Every input is checked and every arm loaded before the first run, so a bad name or value fails at once; a run
    that is refused (a default motion beyond an arm's effort limits, ...) becomes a row that says why.
    ``progress`` (a :class:`~pinadapt.progress.Progress` over ``len(arms) * len(variants)`` runs) is advanced
    after each run. ``replicas``: runs of each rounding-sensitive variant (the paper's controller), the start moved
    by 0, +1, -1, ... ulp; its row keeps them all in ``replicas``.

    Returns
    -------
    rows : one :class:`ArmRow` per (arm, variant), arms in the given order.
    """
    variants = list(variants) if variants is not None else default_variants()
    for v in variants:
        if v.controller not in CONTROLLERS:
            raise UnknownNameError("controller", v.controller, CONTROLLERS)
    val.scalar("load fraction", load_fraction, low=0.0)
    val.scalar("inertia error", inertia_error, low=0.0, high=1.0, high_open=True)
    val.positive("period", period)
    for name, x in (("motion duration", motion_duration), ("duration", duration)):
        if x is not None:
            val.positive(name, x)
    scenario = dict(
        load_fraction=load_fraction,
        inertia_error=inertia_error,
        period=period,
        motion_duration=motion_duration,
        duration=duration,
        plant_settings=plant_settings,
    )
    models = [load_robot(arm) for arm in arms]
    rows: list[ArmRow] = []
    for model in models:
        for v in variants:
            try:
                row = run_arm(model, v, **scenario)
                offsets = replica_offsets(v.controller, replicas)
                if len(offsets) > 1:
                    others = []
                    for k in offsets[1:]:
                        others.append(run_arm(model, v, start_ulp=k, **scenario))
                        if progress is not None:
                            progress.step(f"{model.name} / {v.label}, replica {k:+d}")
                    row.replicas = [r.to_dict() for r in (row, *others)]
            except PinadaptError as exc:  # e.g. a motion beyond the effort limits: a row that says so
                row = ArmRow(
                    arm=model.name,
                    variant=v.label,
                    controller=v.controller,
                    dof=model.nv,
                    nq=model.nq,
                    payload_kg=scaled_payload(model, load_fraction),
                    payload_frame=model.payload_frame,
                    max_error_deg=math.nan,
                    worst_joint="",
                    ee_max_error_mm=math.nan,
                    final_error_deg=math.nan,
                    peak_torque_ratio=math.nan,
                    saturated_steps=0,
                    diverged=True,
                    reason=f"not run: {exc}",
                )
            rows.append(row)
            if progress is not None:
                progress.step(f"{model.name} / {v.label}")
    return rows


def _num(x: float, fmt: str) -> str:
    return num(x, fmt, nan="-", inf="-")


def format_markdown(rows: Sequence[ArmRow]) -> str:
    """The comparison as a Markdown table, one line per run, the best max error of each arm in bold."""
    head = [
        *("arm", "dof (nq)", "payload [kg]", "controller", "max \\|e\\| [deg] (joint)", "end-effector max error [mm]"),
        *("final \\|e\\| [deg]", "peak \\|tau\\| / limit", "saturated steps", "diverged"),
    ]
    best: dict[str, float] = {}
    for r in rows:
        if not r.diverged and math.isfinite(r.max_error_deg):
            best[r.arm] = min(best.get(r.arm, math.inf), r.max_error_deg)
    lines = []
    for r in rows:
        d = r.to_dict()

        def cell(key: str, fmt: str, d=d) -> str:
            return row_cell(d, lambda x: x[key], lambda v: _num(v, fmt))

        err = cell("max_error_deg", ".3g")
        if r.arm in best and r.max_error_deg == best[r.arm] and not r.diverged:
            err = f"**{err}**"
        reps = r.replicas or [d]
        broke = [rep for rep in reps if rep["diverged"]]
        div = "no" if not broke else ("yes: " + _short(r.reason or broke[0]["reason"]))
        if broke and len(broke) < len(reps):
            div = f"{len(broke)} of {len(reps)} replicas: " + _short(broke[0]["reason"])
        lines.append(
            [r.arm, f"{r.dof} ({r.nq})", f"{r.payload_kg:.3f}", r.variant, f"{err} ({r.worst_joint})"]
            + [cell("ee_max_error_mm", ".3g"), cell("final_error_deg", ".3g"), cell("peak_torque_ratio", ".2f")]
            + [cell("saturated_steps", "g"), div]
        )
    return (
        markdown_table(head, lines)
        + "\n"
        + replica_note(
            [r.to_dict() for r in rows], "every joint's start moved by k (+1, -1, +1, ...) ulp, k = 0, +1, -1, ..."
        )
    )


#: Markers around the generated part of a Markdown file (``pinadapt arms --update FILE``).
BEGIN_MARK = "<!-- BEGIN generated by `pinadapt arms` -->"
END_MARK = "<!-- END generated by `pinadapt arms` -->"


def replace_generated(text: str, block: str) -> str:
    """``text`` with the part between :data:`BEGIN_MARK` and :data:`END_MARK` replaced by ``block``.

    Raises
    ------
    InvalidParameterError
        When the markers are missing or out of order (nothing is replaced silently elsewhere).
    """
    i, j = text.find(BEGIN_MARK), text.find(END_MARK)
    if i < 0 or j < i:
        raise InvalidParameterError(
            "--update", "file", f"expected the markers {BEGIN_MARK!r} ... {END_MARK!r} around the generated table"
        )
    return text[: i + len(BEGIN_MARK)] + "\n" + block.rstrip("\n") + "\n" + text[j:]


def _short(reason: str, width: int = 90) -> str:
    reason = reason.replace("|", "/")
    return reason if len(reason) <= width else reason[: width - 3] + "..."


__all__ = [
    "DEFAULT_ARMS",
    "PAPER_LOAD_RATIO",
    "ArmRow",
    "Variant",
    "arm_mass",
    "arm_settings",
    "compare_arms",
    "default_variants",
    "format_markdown",
    "replace_generated",
    "run_arm",
    "scaled_payload",
    "variants_by_label",
]
