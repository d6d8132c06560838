"""Options shared by the subcommands that run a simulation (simulate, view, plot, bench)."""

from __future__ import annotations

import argparse

from ..exceptions import InvalidParameterError


def add_run_options(p: argparse.ArgumentParser, *, controller_default: str = "pd") -> None:
    """The options of one closed-loop run (see :class:`pinadapt.SimulationSettings`)."""
    g = p.add_argument_group("run")
    g.add_argument("--robot", default="puma3", help="puma3, an example-robot-data arm (see `pinadapt robots`)")
    g.add_argument("--urdf", default=None, help="a URDF file instead of --robot")
    g.add_argument("--package-dir", action="append", default=None, help="folder for package:// meshes (repeatable)")
    g.add_argument("--controller", default=controller_default, help="pd, adaptive, onestep-analytic, ...")
    g.add_argument("--payload", type=float, default=0.0, help="unknown payload of the plant [kg] (default 0)")
    g.add_argument("--payload-frame", default=None, help="frame holding the payload (default: tool / chain end)")
    g.add_argument("--period", type=float, default=1e-3, help="sampling period T [s] (default 0.001)")
    g.add_argument("--substeps", type=int, default=1, help="RK4 steps per period in the plant")
    g.add_argument("--trajectory", default="paper", help="paper, quintic or trapezoidal (from --q0 to --qf)")
    g.add_argument(
        "--waypoints",
        default=None,
        metavar="FILE.csv",
        help="waypoints t,q1,...,qn[,v1,...,vn] (s; deg, m for prismatic joints), monotone C2 quintic spline",
    )
    g.add_argument(
        "--trajectory-file",
        default=None,
        metavar="FILE",
        help="samples: .csv t,q1..qn[,v1..vn[,a1..an]] (s; deg or m) or .npz t, q[, v, a] (SI)",
    )
    g.add_argument("--resample", action="store_true", help="interpolate --trajectory-file samples to --period")
    g.add_argument("--q0", type=float, nargs="+", default=None, help="start joint angles [deg]")
    g.add_argument("--qf", type=float, nargs="+", default=None, help="goal joint angles [deg]")
    g.add_argument("--motion-duration", type=float, default=None, help="duration of the motion [s] (default 1)")
    g.add_argument("--duration", type=float, default=None, help="length of the run [s] (default: the motion's)")
    g.add_argument(
        "--inertia-scale",
        type=float,
        nargs="+",
        default=None,
        help="nominal inertia factor per link (default +-10%% alternating: 1.1 0.9 1.1 ...; 1 for a perfect model)",
    )
    g.add_argument("--no-saturation", action="store_true", help="do not clip torques at the effort limits")
    g.add_argument("--quantization", type=float, default=None, help="encoder resolution [rad]")
    g.add_argument("--noise", type=float, nargs=2, default=None, metavar=("SQ", "SV"), help="noise std [rad] [rad/s]")
    g.add_argument("--seed", type=int, default=0, help="seed of the measurement noise")
    add_plant_options(p)
    c = p.add_argument_group("controller options")
    c.add_argument("--units", default=None, help="state units of the adaptive/LQ controllers: si or deg")
    c.add_argument("--guard", default=None, help="RLS covariance guard: none, trace, eig")
    c.add_argument("--forgetting", type=float, default=None, help="RLS forgetting factor r in (0, 1]")
    c.add_argument("--Q", type=float, default=None, help="state weight (scalar x I)")
    c.add_argument("--R", type=float, default=None, help="input weight (scalar x I)")
    c.add_argument(
        "--P0",
        type=float,
        nargs="+",
        default=None,
        help="initial RLS covariance (scalar x I; adaptive-residual: BIAS B)",
    )
    c.add_argument("--trace-max", type=float, default=None, help="bound of the RLS trace guard")
    c.add_argument("--correction", default=None, help="adaptive-residual residual model: B or none")
    c.add_argument("--prior", default=None, help="adaptive-residual prior: none or payload-mass")
    c.add_argument("--prior-frame", default=None, help="frame of the payload-mass prior (default: the payload frame)")
    c.add_argument("--prior-offset", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"), help="its offset [m]")
    c.add_argument("--P0-mass", type=float, default=None, help="initial variance of the prior's mass [kg^2]")
    c.add_argument("--tau-scale", type=float, nargs="+", default=None, help="regressor torque scales [N m] per joint")
    c.add_argument("--no-cancel", action="store_true", help="adaptive-residual: identify but do not cancel")
    c.add_argument("--Kp", type=float, default=None, help="PD position gain")
    c.add_argument("--Kv", type=float, default=None, help="PD velocity gain")
    c.add_argument("--discretization", default=None, help="euler or zoh (analytic controllers)")
    c.add_argument("--Lambda", type=float, default=None, help="slotine-li: sliding-surface slope [1/s]")
    c.add_argument("--Kd", type=float, default=None, help="slotine-li: damping of s, x diag(D_n(q_d(0))) [1/s]")
    c.add_argument("--gamma", type=float, default=None, help="slotine-li: adaptation gain (x I)")
    c.add_argument("--bodies", default=None, help="slotine-li: parameters adapted, payload or all")
    c.add_argument("--cutoff", type=float, default=None, help="dob: observer bandwidth [rad/s]")
    c.add_argument("--aligned", action="store_true", default=None, help="slotine-li, dob: time-aligned form")
    c.add_argument(
        "--assumed-delay",
        dest="assumed_delay",
        type=int,
        default=None,
        help="the loop delay [periods] a delay-aware controller assumes (default: the plant's)",
    )
    e = c.add_mutually_exclusive_group()
    e.add_argument(
        "--estimate-delay",
        dest="estimate_delay",
        action="store_true",
        default=None,
        help="adaptive-residual: correct the assumed delay online (it and its neighbours compared; the default "
        "with an assumed delay >= 1)",
    )
    e.add_argument(
        "--fixed-delay",
        dest="fixed_delay",
        action="store_true",
        default=None,
        help="adaptive-residual: keep the assumed delay (no online estimate)",
    )


def add_plant_options(p: argparse.ArgumentParser) -> None:
    """The real-loop options of the plant (see :mod:`pinadapt.effects`), all off by default."""
    from ..effects import presets

    g = p.add_argument_group("plant")
    g.add_argument("--plant", default="pinocchio", help="pinocchio (default) or mujoco (the extra pinadapt[mujoco])")
    g.add_argument("--delay", type=int, default=0, help="whole periods between measurement and torque (default 0)")
    g.add_argument("--viscous", type=float, nargs="+", default=None, metavar="B", help="viscous friction [N m s/rad]")
    g.add_argument("--coulomb", type=float, nargs="+", default=None, metavar="F", help="Coulomb friction [N m]")
    g.add_argument(
        "--coulomb-velocity", type=float, default=0.01, help="v_s of the smooth Coulomb F tanh(v/v_s) [rad/s]"
    )
    g.add_argument("--armature", type=float, nargs="+", default=None, metavar="J", help="rotor inertia [kg m^2]")
    g.add_argument("--actuator-lag", type=float, default=0.0, help="first-order actuator lag [s] (default 0)")
    g.add_argument("--effects", default=None, help="named preset of plant effects: " + ", ".join(presets()))


def plant_settings_from_args(args: argparse.Namespace) -> dict:
    """The plant fields of :class:`pinadapt.SimulationSettings` from parsed options, checked (counts: by the run)."""
    from .. import validation as val
    from ..effects import presets
    from ..runs import PLANTS

    val.choice("plant", args.plant, PLANTS)
    if args.plant == "mujoco":
        from ..mujoco_plant import require_mujoco

        require_mujoco()
    val.integer("--delay", args.delay)
    arrays = {}
    for k in ("viscous", "coulomb", "armature"):
        x = getattr(args, k)
        if x is not None:
            arr = val.vector("--" + k, x)
            if (arr < 0).any():
                raise InvalidParameterError("--" + k, x, "every value must be >= 0")
            arrays[k] = tuple(arr.tolist())
    val.positive("--coulomb-velocity", args.coulomb_velocity)
    val.scalar("--actuator-lag", args.actuator_lag, low=0.0)
    if args.effects is not None:
        val.choice("effects preset", args.effects, presets())
    return dict(
        plant=args.plant,
        delay=args.delay,
        viscous=arrays.get("viscous"),
        coulomb=arrays.get("coulomb"),
        coulomb_velocity=args.coulomb_velocity,
        armature=arrays.get("armature"),
        actuator_lag=args.actuator_lag,
        effects=args.effects,
    )


def plant_arguments(args: argparse.Namespace) -> list[str]:
    """The plant options of ``args`` that differ from their defaults, as command-line words (to echo a command)."""
    words = []
    for k, default in (("plant", "pinocchio"), ("delay", 0), ("coulomb_velocity", 0.01), ("actuator_lag", 0.0)):
        if getattr(args, k) != default:
            words += ["--" + k.replace("_", "-"), f"{getattr(args, k):g}" if k != "plant" else args.plant]
    for k in ("viscous", "coulomb", "armature"):
        if getattr(args, k) is not None:
            words += ["--" + k, *(f"{x:g}" for x in getattr(args, k))]
    if args.effects is not None:
        words += ["--effects", args.effects]
    return words


#: parsed name -> controller keyword (the CLI option is ``--`` + the parsed name with ``-`` for ``_``).
_OPTIONS = {
    **{k: k for k in ("units", "guard", "forgetting", "Q", "R", "P0", "Kp", "Kv", "discretization", "trace_max")},
    **{k: k for k in ("correction", "prior", "P0_mass", "tau_scale")},
    "prior_frame": "payload_frame",
    "prior_offset": "payload_offset",
    "no_cancel": "cancel",
    **{k: k for k in ("Lambda", "Kd", "gamma", "bodies", "cutoff", "aligned")},
    "assumed_delay": "delay",
    "estimate_delay": "estimate_delay",
    "fixed_delay": "estimate_delay",
}


def settings_from_args(args: argparse.Namespace):
    """A :class:`pinadapt.SimulationSettings` from parsed options (validated by the API)."""
    from .. import validation as val
    from ..controllers import CONTROLLERS
    from ..runs import SimulationSettings

    if args.controller not in CONTROLLERS:
        val.choice("controller", args.controller, CONTROLLERS)
    options, flags = {}, {}
    for dest, key in _OPTIONS.items():
        x = getattr(args, dest, None)
        if x is None or x is False:
            continue
        if dest in ("no_cancel", "fixed_delay"):
            x = False
        elif dest == "P0" and len(x) == 1:
            x = x[0]
        options[key] = x
        flags[key] = "--" + dest.replace("_", "-")
    accepted = _accepted_options(CONTROLLERS[args.controller])
    extra = sorted(set(options) - accepted, key=lambda k: flags[k])
    if extra:
        names = {v: "--" + d.replace("_", "-") for d, v in _OPTIONS.items()}
        raise InvalidParameterError(
            flags[extra[0]],
            options[extra[0]],
            f"not an option of controller {args.controller!r}; "
            f"it takes: {', '.join(sorted(names[a] for a in accepted if a in names)) or 'none'}",
        )
    for k in ("period", "motion_duration", "duration"):
        x = getattr(args, k, None)
        if x is not None:
            val.positive("--" + k.replace("_", "-"), x)
    if args.payload is not None and args.payload < 0:
        raise InvalidParameterError("--payload", args.payload, "must be >= 0 [kg]")
    robot = args.urdf if args.urdf else args.robot
    return SimulationSettings(
        robot=robot,
        controller=args.controller,
        payload=args.payload,
        payload_frame=args.payload_frame,
        period=args.period,
        substeps=args.substeps,
        trajectory=args.trajectory,
        waypoints=getattr(args, "waypoints", None),
        trajectory_file=getattr(args, "trajectory_file", None),
        resample=bool(getattr(args, "resample", False)),
        q0_deg=tuple(args.q0) if args.q0 else None,
        qf_deg=tuple(args.qf) if args.qf else None,
        motion_duration=args.motion_duration,
        duration=args.duration,
        inertia_scale=tuple(args.inertia_scale) if args.inertia_scale else "default",
        saturate=not args.no_saturation,
        quantization=args.quantization,
        noise_std=tuple(args.noise) if args.noise else None,
        seed=args.seed,
        package_dirs=tuple(args.package_dir) if args.package_dir else None,
        options=options,
        **plant_settings_from_args(args),
    )


def _accepted_options(cls) -> set[str]:
    import inspect

    return {p for p in inspect.signature(cls.__init__).parameters if p not in ("self", "model")}


#: Most replicas ``--replicas`` takes (each is a whole run of every variant of the paper's controller).
MAX_REPLICAS = 21


def add_replicas_option(p) -> None:
    """``--replicas N``: runs of each variant of the paper's controller (the rounding-sensitive one)."""
    p.add_argument(
        "--replicas", type=int, default=3,
        help="runs of each variant of the paper's controller, the start moved by 0, +1, -1, ... ulp: its "
        "rounding-sensitive numbers are given with their spread (default 3; 1: one run, no spread)",
    )  # fmt: skip


def replicas_from_args(args) -> int:
    """``--replicas``, checked: an integer in [1, MAX_REPLICAS]."""
    from .. import validation as val
    from ..exceptions import InvalidParameterError

    if val.integer("--replicas", args.replicas, low=1) > MAX_REPLICAS:
        raise InvalidParameterError("--replicas", args.replicas, f"must be at most {MAX_REPLICAS}")
    return int(args.replicas)
