"""One-call runs from a settings object: :class:`SimulationSettings` -> :func:`build` -> :class:`Setup` -> :func:`run`.

:func:`build` makes everything a run needs (true plant with its payload, nominal model with its inertia error,
trajectory, controller) from :class:`SimulationSettings`; :func:`run_setup` steps it with
:func:`pinadapt.closed_loop.simulate` and records the values actually used in the result's settings.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from . import budget, puma_params
from . import validation as val
from .closed_loop import simulate
from .controllers import CONTROLLERS, Controller, make_controller, with_plant_delay
from .controllers.timing import check_delay_fits
from .effects import COULOMB_VELOCITY, resolve
from .exceptions import InvalidParameterError
from .faults import PayloadPickupPlant
from .model import RobotModel, load_robot
from .plant import Plant
from .result import SimulationResult
from .trajectory import (
    TRAJECTORIES,
    BackAndForth,
    Reference,
    Trajectory,
    check_feasible,
    check_reference,
    default_motion,
    make_trajectory,
    sample_reference,
)

if TYPE_CHECKING:  # the waypoints module (and hashlib) is imported only by the runs that read one
    from .waypoints import Samples, Waypoints

#: Plants of :class:`SimulationSettings` (``mujoco`` needs the ``mujoco`` extra).
PLANTS = ("pinocchio", "mujoco")


def _waypoints() -> ModuleType:
    """:mod:`pinadapt.waypoints`, imported on first use (a run on a built-in trajectory never needs it)."""
    from . import waypoints

    return waypoints


@dataclass
class SimulationSettings:
    """Every parameter of one run; defaults are the paper's set-up (and ours where it is silent).

    Attributes
    ----------
    robot : str
        ``puma3``, an example-robot-data arm (:func:`pinadapt.available_robots`), or a URDF path.
    controller : str
        A name of :data:`pinadapt.controllers.CONTROLLERS`.
    payload : float
        Unknown payload mass [kg] carried by the plant (a point mass).
    payload_frame : str or None
        The frame it sits at (default: the robot's ``payload_frame``, ``tool`` for the PUMA).
    payload_offset : tuple of 3 floats
        Its position in that frame [m].
    period : float
        Sampling period T [s] (the paper does not give it; default 1 ms).
    substeps : int
        RK4 steps per period in the plant.
    trajectory : str, Trajectory, Samples or Reference
        ``paper``, ``quintic`` or ``trapezoidal`` (from ``q0_deg`` to ``qf_deg``), or one's own:
        :class:`pinadapt.Waypoints`, :class:`pinadapt.Samples`, any :class:`pinadapt.trajectory.Trajectory`, or a
        :class:`pinadapt.Reference` already sampled at ``period`` (a reference at another period is refused).
    waypoints : str or None
        A CSV file ``t,q1,...,qn[,v1,...,vn]`` of waypoints (deg, m for prismatic joints), instead.
    trajectory_file : str or None
        A CSV (same columns, optionally then a1..an) or .npz (t, q, v, a in SI) of samples, instead.
    trajectory_sha256 : str or None
        The sha256 the ``waypoints`` or ``trajectory_file`` file must have (set by :meth:`from_record` from a
        recorded run): a file whose content changed since is refused, naming both hashes.
    resample : bool
        Interpolate samples that are not on the period's grid (default: refuse them, naming both periods).
    q0_deg, qf_deg : tuple of float or None
        Start and goal [deg] (default: the paper's motion for the PUMA, :func:`default_motion` otherwise).
    motion_duration : float or None
        Time of the motion [s] (default: the paper's 1 s).
    duration : float or None
        Length of the run [s] (default: the motion's, cycles included).
    inertia_scale : tuple of float, ``"default"`` or None
        The nominal model's per-link inertia factors (default: the paper's 10% error as (1.1, 0.9, 1.1) for the
        PUMA, the same alternating pattern (1.1, 0.9, 1.1, 0.9, ...) otherwise); None for a perfect model.
    saturate : bool
        Clip torques at the URDF's effort limits.
    quantization : float or None
        Encoder resolution [rad].
    noise_std : tuple of 2 floats or None
        Standard deviations of the measurement noise (position [rad], velocity [rad/s]).
    seed : int
        Seed of the measurement noise.
    cycles : int
        0 for one motion; k > 0 for k forth-and-back cycles of it.
    dwell : float
        Rest [s] at each end of a cycle.
    payload_pickup_time : float or None
        None (the payload is carried from the start, as in the paper) or the time [s] at which the plant picks it
        up.
    package_dirs : tuple of str or None
        Folders where a URDF's ``package://`` meshes are looked up.
    check_feasible : bool
        Refuse, before the run, a reference outside the joint limits or beyond the nominal model's effort limits
        (and, for one's own motions, beyond the velocity limits).
    options : dict
        Keyword arguments for the controller (units, guard, Q, R, P0, forgetting, ...).
    plant : str
        ``pinocchio`` (Pinocchio's ABA) or ``mujoco`` (MuJoCo's forward dynamics, the ``mujoco`` extra).
    delay : int
        Whole periods D between a measurement and the torque computed from it (the controller at step k gets
        the state measured at step k - D; :func:`pinadapt.simulate`).
    viscous : tuple of float or None
        Per-joint viscous friction B [N m s/rad] of the plant (torque -B v).
    coulomb : tuple of float or None
        Per-joint Coulomb friction F [N m] (torque -F tanh(v / coulomb_velocity)).
    coulomb_velocity : float
        The smooth Coulomb model's velocity scale v_s [rad/s].
    armature : tuple of float or None
        Per-joint rotor inertia reflected to the joint [kg m^2], added to the plant's mass matrix.
    actuator_lag : float
        Time constant of a first-order lag between command and joint torque [s] (0: none).
    effects : str or None
        A preset of :func:`pinadapt.effects.presets` (``puma560``); the explicit values above override it.
        Every effect is the plant's alone: the controllers' nominal models stay as they are.
    """

    robot: str = "puma3"
    controller: str = "pd"
    payload: float = 0.0
    payload_frame: str | None = None
    payload_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    period: float = 1e-3
    substeps: int = 1
    trajectory: str | Trajectory | Samples | Reference = "paper"
    waypoints: str | None = None
    trajectory_file: str | None = None
    trajectory_sha256: str | None = None
    resample: bool = False
    q0_deg: tuple[float, ...] | None = None
    qf_deg: tuple[float, ...] | None = None
    motion_duration: float | None = None
    duration: float | None = None
    inertia_scale: tuple[float, ...] | None | str = "default"
    saturate: bool = True
    quantization: float | None = None
    noise_std: tuple[float, float] | None = None
    seed: int = 0
    cycles: int = 0
    dwell: float = 0.5
    payload_pickup_time: float | None = None
    package_dirs: tuple[str, ...] | None = None
    check_feasible: bool = True
    options: dict = field(default_factory=dict)
    plant: str = "pinocchio"
    delay: int = 0
    viscous: tuple[float, ...] | None = None
    coulomb: tuple[float, ...] | None = None
    coulomb_velocity: float = COULOMB_VELOCITY
    armature: tuple[float, ...] | None = None
    actuator_lag: float = 0.0
    effects: str | None = None

    @classmethod
    def from_record(cls, record: dict) -> SimulationSettings:
        """The settings of a recorded run (a result's ``settings``, e.g. from a saved result), to run it again.

        Every recorded field of these settings is taken (the robot from ``robot_source``, the path it was loaded
        from). A trajectory read from a file keeps the sha256 recorded with it as ``trajectory_sha256``, so that
        :func:`build` refuses the file if its content changed. A trajectory given as arrays or as an object cannot be
        rebuilt from its record and is refused (pass it again as ``trajectory=``).
        """
        names = cls.__dataclass_fields__
        values = {k: v for k, v in record.items() if k in names}
        if "robot_source" in record:
            values["robot"] = record["robot_source"]
        traj = values.get("trajectory", "paper")
        from_file = bool(values.get("waypoints") or values.get("trajectory_file"))
        if not from_file and traj not in TRAJECTORIES:
            raise InvalidParameterError(
                "trajectory",
                traj,
                "the recorded run's trajectory was given as an object or arrays: pass it again as trajectory=",
            )
        if from_file:
            values["trajectory"] = "paper"  # (the placeholder of a run from a file)
            source = record.get("trajectory_source") or {}
            values["trajectory_sha256"] = source.get("sha256", values.get("trajectory_sha256"))
        for k, v in values.items():  # JSON lists back to the tuples of the fields
            if isinstance(v, list) and k != "options":
                values[k] = tuple(v)
        return cls(**values)

    def to_dict(self) -> dict:
        """The settings as JSON-able values; a trajectory object is recorded by its kind (``waypoints``, ...)."""
        traj = self.trajectory
        d = asdict(replace(self, trajectory="paper"))
        d["trajectory"] = traj if isinstance(traj, str) else _kind(traj)
        for k in ("viscous", "coulomb", "armature"):
            if d[k] is not None:
                d[k] = np.asarray(d[k], dtype=float).tolist()
        d["options"] = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.options.items()}
        return d


@dataclass
class Setup:
    """What :func:`build` makes of settings: the models, the plant, the reference and the controller."""

    true_robot: RobotModel
    nominal: RobotModel
    plant: Plant
    reference: Reference
    controller: Controller
    settings: SimulationSettings
    #: How the reference was given: None for a built-in motion, else kind, source (a file or "array") and sha256.
    trajectory_source: dict | None = None


def alternating_scale(links: int, error: float = 0.1) -> tuple[float, ...]:
    """The paper's +-10% inertia error on ``links`` links: (1 + e, 1 - e, 1 + e, ...), the PUMA's (1.1, 0.9, 1.1)."""
    return tuple(1.0 + error if i % 2 == 0 else 1.0 - error for i in range(links))


def build(settings: SimulationSettings, robot: RobotModel | None = None) -> Setup:
    """Build the true robot, the nominal model, the plant, the reference and the controller.

    Parameters
    ----------
    settings : SimulationSettings
        Every parameter of the run (SI units: kg, m, s; angles of ``q0_deg``/``qf_deg`` in deg).
    robot : RobotModel, optional
        An already loaded model to use instead of loading ``settings.robot`` (which is then a label).

    Returns
    -------
    Setup
        ``true_robot`` (with the payload), ``nominal`` (the controller's model, with the inertia error),
        ``plant``, ``reference`` (sampled at ``settings.period``), ``controller`` and ``settings``.
    """
    s = settings
    if s.controller not in CONTROLLERS:
        from .exceptions import UnknownNameError

        raise UnknownNameError("controller", s.controller, CONTROLLERS)
    if isinstance(s.trajectory, str) and not (s.waypoints or s.trajectory_file):
        if s.trajectory in _OWN:
            raise InvalidParameterError(
                "trajectory",
                s.trajectory,
                "this run's trajectory was given as arrays and cannot be rebuilt from its settings; pass it again",
            )
        val.choice("trajectory", s.trajectory, TRAJECTORIES)
    elif not isinstance(s.trajectory, (str, Trajectory, Reference, _waypoints().Samples)):
        raise InvalidParameterError(
            "trajectory",
            type(s.trajectory).__name__,
            "expected a name (paper, quintic, trapezoidal), Waypoints, Samples, a Trajectory or a Reference",
        )
    if robot is None:
        robot = load_robot(s.robot, package_dirs=s.package_dirs, payload_frame=s.payload_frame)
    true_robot = robot.with_payload(s.payload, s.payload_frame, s.payload_offset) if s.payload else robot
    scale = s.inertia_scale
    if isinstance(scale, str):
        if scale != "default":
            raise InvalidParameterError("inertia_scale", scale, "expected 'default', None or one factor per link")
        scale = puma_params.INERTIA_SCALE if robot.name == "puma3" else alternating_scale(robot.model.njoints - 1)
    nominal = robot.with_inertia_scale(scale) if scale is not None else robot.copy()
    reference, source = _reference(s, robot)
    if s.check_feasible:
        check_feasible(nominal, reference, velocity=source is not None)  # velocity limits: own motions
    val.choice("plant", s.plant, PLANTS)
    val.integer("delay", s.delay)
    eff = resolve(s, robot.nv)
    plant_options: dict[str, Any] = dict(
        period=s.period,
        substeps=s.substeps,
        torque_limit="urdf" if s.saturate else None,
        quantization=s.quantization,
        noise_std=s.noise_std,
        seed=s.seed,
        viscous=eff.viscous,
        coulomb=eff.coulomb,
        coulomb_velocity=eff.coulomb_velocity,
        armature=eff.armature,
        actuator_lag=eff.actuator_lag,
    )
    if s.plant == "mujoco":
        from .mujoco_plant import MujocoPlant

        if s.payload_pickup_time is not None:
            raise InvalidParameterError("plant", s.plant, "the payload pick-up runs on the pinocchio plant only")
        plant: Plant = MujocoPlant(true_robot, **plant_options)
    elif s.payload_pickup_time is not None:
        plant = PayloadPickupPlant(robot, true_robot, s.payload_pickup_time, **plant_options)
    else:
        plant = Plant(true_robot, **plant_options)
    # a delay-aware controller assumes the plant's delay by default
    controller = make_controller(s.controller, nominal, **with_plant_delay(s.controller, s.options, s.delay))
    delay = getattr(controller, "delay", None)
    if isinstance(delay, int):  # a delay-aware controller: refuse it before the run
        check_delay_fits(delay, reference.steps)
    return Setup(true_robot, nominal, plant, reference, controller, s, source)


#: Recorded kinds of one's own trajectories (``SimulationSettings.to_dict``).
_OWN = ("waypoints", "samples", "reference", "trajectory")


def _kind(traj) -> str:
    if isinstance(traj, Reference):
        return "reference"
    return getattr(traj, "name", "") if getattr(traj, "name", "") in _OWN else "trajectory"


def _reference(s: SimulationSettings, robot: RobotModel) -> tuple[Reference, dict | None]:
    """The run's reference at ``s.period`` and how it was given (None for a built-in motion)."""
    n = robot.nv
    traj = s.trajectory
    if s.waypoints and s.trajectory_file:
        raise InvalidParameterError("waypoints", s.waypoints, "give waypoints or a trajectory file, not both")
    if s.waypoints or s.trajectory_file:
        if not (isinstance(traj, str) and traj in ("paper", *_OWN)):
            raise InvalidParameterError("trajectory", _kind(traj), "give a trajectory or a file, not both")
        wp = _waypoints()
        loaded: Waypoints | Samples = (
            wp.read_waypoints(s.waypoints, robot)
            if s.waypoints
            else wp.read_samples(str(s.trajectory_file), robot, resample=s.resample)
        )
        path = s.waypoints or s.trajectory_file
        if s.trajectory_sha256 is not None and loaded.sha256 != s.trajectory_sha256:
            raise InvalidParameterError(
                "trajectory_sha256",
                path,
                f"{'waypoints' if s.waypoints else 'trajectory_file'} {path} has changed since the run was recorded: "
                f"its sha256 is {loaded.sha256}, the record's {s.trajectory_sha256}",
            )
        traj = loaded
    if not isinstance(traj, str):
        for name in ("q0_deg", "qf_deg", "motion_duration"):
            if getattr(s, name) is not None:
                raise InvalidParameterError(name, getattr(s, name), "applies to the built-in trajectories only")
    if isinstance(traj, Reference):
        if s.cycles or s.duration is not None:
            raise InvalidParameterError("trajectory", "a Reference", "is used as sampled: no cycles or duration")
        check_reference(traj, robot, s.period)
        sha = _waypoints().array_hash(traj.t, traj.q, traj.v, traj.a)
        return traj, {"kind": "reference", "source": "array", "sha256": sha}
    if not isinstance(traj, str):
        from .waypoints import Samples, samples_reference  # (a run on a built-in trajectory does not import them)

        if isinstance(traj, Samples):
            if s.cycles:
                raise InvalidParameterError("cycles", s.cycles, "applies to trajectories, not to samples")
            if s.resample:
                traj.resample = True
            return samples_reference(traj, s.period, robot, s.duration), traj.record()
    if isinstance(traj, str):
        q0, qf = default_motion(robot)
        if s.q0_deg is not None:
            q0 = np.radians(val.vector("q0", s.q0_deg, n))
        if s.qf_deg is not None:
            qf = np.radians(val.vector("qf", s.qf_deg, n))
        mdur = (
            puma_params.MOTION_DURATION
            if s.motion_duration is None
            else val.positive("motion duration", s.motion_duration)
        )
        traj, source = make_trajectory(traj, q0, qf, mdur), None
    else:
        if traj.q0.shape != (n,):
            raise InvalidParameterError(
                "trajectory", f"{traj.q0.shape[0]} joints", f"robot {robot.name!r} has nv = {n}"
            )
        source = traj.record() if hasattr(traj, "record") else {"kind": _kind(traj), "source": "array"}
    if s.cycles:
        traj = BackAndForth(traj, s.cycles, s.dwell)
    run_time = s.duration if s.duration is not None else traj.duration
    period = val.positive("period", s.period)
    budget.check_run(
        math.ceil(val.positive("duration", run_time) / period - 1e-9),
        robot.nq,
        robot.nv,
        substeps=val.integer("substeps", s.substeps, low=1),
        controller=s.controller,
        period=period,
        hint="shorten the run (duration, cycles, dwell), lengthen the period or use fewer substeps",
    )
    return sample_reference(traj, s.period, run_time, robot), source


def run(settings: SimulationSettings | None = None, *, compare: bool = True, **overrides) -> SimulationResult:
    """Build and simulate one run, recording its settings: the one way to run from settings.

    Parameters
    ----------
    settings : SimulationSettings, optional
        The run's parameters (default: the paper's set-up, :class:`SimulationSettings()`).
    compare : bool
        Add the identified-vs-analytic A, B comparison to an identifying controller's diagnostics (default True;
        it costs about 0.1 s per simulated second).
    **overrides
        Fields of :class:`SimulationSettings` replacing those of ``settings`` (e.g. ``controller="adaptive"``,
        ``payload=2.3`` [kg], ``period=1e-3`` [s], ``trajectory=Waypoints(...)``); an unknown name raises
        ``InvalidParameterError``.

    Returns
    -------
    SimulationResult
        Times [s], states [rad, rad/s], torques [N m], errors [rad] and the controller's diagnostics.

    Examples
    --------
    >>> import pinadapt
    >>> res = pinadapt.run(controller="pd", payload=2.3)            # doctest: +SKIP
    >>> pinadapt.compute_metrics(res).max_error_deg                 # doctest: +SKIP
    """
    s = settings or SimulationSettings()
    if overrides:
        unknown = set(overrides) - set(SimulationSettings.__dataclass_fields__)
        if unknown:
            raise InvalidParameterError(
                "settings",
                sorted(unknown),
                f"unknown fields; valid: {', '.join(SimulationSettings.__dataclass_fields__)}",
            )
        s = SimulationSettings(**{**s.__dict__, **overrides})
    return run_setup(build(s), compare=compare)


def run_setup(
    setup: Setup,
    controller: Controller | None = None,
    *,
    settings: SimulationSettings | None = None,
    compare: bool = True,
) -> SimulationResult:
    """Simulate a built :class:`Setup` and record in the result's settings the values actually used.

    Parameters
    ----------
    setup : Setup
        From :func:`build` (its plant, reference and nominal model can be reused across runs).
    controller : Controller, optional
        A controller on ``setup.nominal`` to run instead of ``setup.controller``.
    settings : SimulationSettings, optional
        The settings to record (default ``setup.settings``; pass the run's own when ``setup`` is shared).
    compare : bool
        Add the identified-vs-analytic A, B comparison to an identifying controller's diagnostics (default True;
        it costs about 0.1 s per simulated second).

    Returns
    -------
    SimulationResult
        The run, its settings completed with the robot, trajectory source, payload frame, inertia scales and
        plant effects actually used.
    """
    s = setup.settings if settings is None else settings
    ctrl = setup.controller if controller is None else controller
    res = simulate(ctrl, setup.plant, setup.reference, settings=s.to_dict(), delay=s.delay)
    if compare and "A_hat" in res.diagnostics and "B_hat" in res.diagnostics:
        from . import analysis  # identified A, B beside the analytic ones, for the runs that identify them

        analysis.add_comparison(res, setup.true_robot, setup.nominal, setup.reference)
    if setup.trajectory_source is not None:
        res.settings["trajectory_source"] = setup.trajectory_source
    res.settings["controller"] = ctrl.name
    res.settings["robot"] = setup.true_robot.name
    res.settings["robot_source"] = str(s.robot)
    res.settings["table_radii"] = setup.true_robot.table_radii.tolist()
    # Echo the values used, not their placeholders ("default" scales, None for the robot's payload frame).
    res.settings["payload_frame"] = setup.true_robot.payload_frame
    res.settings["inertia_scale"] = setup.nominal.inertia_scale.tolist()
    effects = getattr(setup.plant, "effects", None)
    if effects is not None:
        res.settings["plant_effects"] = effects.describe()  # the values used (a preset resolved)
    return res
