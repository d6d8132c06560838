"""Reference motions: rest-to-rest joint trajectories that give position, velocity and acceleration.

All profiles share one shape: ``theta(t) = theta_0 + s(t / t_f) * (theta_f - theta_0)`` with a scalar profile
``s`` rising from 0 to 1, so every joint starts and stops together. Before t = 0 the reference is theta_0 at rest,
after t_f it holds theta_f at rest.

Angles are in the tangent space (nv values, [rad]); :func:`sample_reference` turns them into configurations with
``RobotModel.from_angles`` for arms whose nq != nv.
"""

from __future__ import annotations

import inspect
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from . import puma_params
from . import validation as val
from .exceptions import InvalidParameterError, TrajectoryError

if TYPE_CHECKING:
    from .model import RobotModel


class Trajectory(ABC):
    """A rest-to-rest joint motion from ``q0`` to ``qf`` [rad] in ``duration`` [s]."""

    #: Registry name.
    name: str = ""

    def __init__(self, q0, qf, duration: float):
        self.q0 = val.vector("q0", q0)
        self.qf = val.vector("qf", qf, self.q0.shape[0])
        self.duration = val.positive("duration", duration)
        self.delta = self.qf - self.q0

    @abstractmethod
    def profile(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """s, ds/dtau, d2s/dtau2 for normalized times tau in [0, 1]."""

    def sample(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration at times t [s].

        Returns
        -------
        q, qd, qdd : (len(t), n) arrays [rad], [rad/s], [rad/s^2] (or (n,) for a scalar t)
        """
        t_arr = np.atleast_1d(np.asarray(t, dtype=float))
        tf = self.duration
        tau = np.clip(t_arr / tf, 0.0, 1.0)
        s, ds, dds = self.profile(tau)
        inside = (t_arr >= 0.0) & (t_arr <= tf)
        ds = np.where(inside, ds, 0.0) / tf
        dds = np.where(inside, dds, 0.0) / tf**2
        q = self.q0 + s[:, None] * self.delta
        qd = ds[:, None] * self.delta
        qdd = dds[:, None] * self.delta
        if np.ndim(t) == 0:
            return q[0], qd[0], qdd[0]
        return q, qd, qdd

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(q0={np.degrees(self.q0).round(3).tolist()} deg, "
            f"qf={np.degrees(self.qf).round(3).tolist()} deg, duration={self.duration:g} s)"
        )


class ConstantAcceleration(Trajectory):
    """The paper's motion: constant acceleration that switches sign at half time (bang-bang).

    ``s = 2 tau^2`` for tau < 1/2, ``s = 1 - 2 (1 - tau)^2`` after: the velocity peaks at half time (twice the
    mean velocity) and the acceleration jumps from +4/t_f^2 to -4/t_f^2 times the distance.
    """

    name = "paper"

    def profile(self, tau):
        first = tau < 0.5
        s = np.where(first, 2.0 * tau**2, 1.0 - 2.0 * (1.0 - tau) ** 2)
        ds = np.where(first, 4.0 * tau, 4.0 * (1.0 - tau))
        dds = np.where(first, 4.0, -4.0)
        return s, ds, dds


class Quintic(Trajectory):
    """Minimum-jerk quintic: zero velocity and acceleration at both ends, ``s = 10 tau^3 - 15 tau^4 + 6 tau^5``."""

    name = "quintic"

    def profile(self, tau):
        s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        ds = 30 * tau**2 - 60 * tau**3 + 30 * tau**4
        dds = 60 * tau - 180 * tau**2 + 120 * tau**3
        return s, ds, dds


class Trapezoidal(Trajectory):
    """Trapezoidal velocity: constant acceleration for a fraction ``blend`` of the time, cruise, deceleration.

    Parameters
    ----------
    blend : float in (0, 0.5]; 0.5 is the paper's bang-bang profile.
    """

    name = "trapezoidal"

    def __init__(self, q0, qf, duration: float, blend: float = 0.25):
        super().__init__(q0, qf, duration)
        self.blend = val.scalar("blend", blend, low=0.0, high=0.5, low_open=True)

    def profile(self, tau):
        b = self.blend
        v = 1.0 / (1.0 - b)  # cruise ds/dtau so that s(1) = 1
        a = v / b
        s = np.where(
            tau < b,
            0.5 * a * tau**2,
            np.where(tau <= 1.0 - b, 0.5 * a * b**2 + v * (tau - b), 1.0 - 0.5 * a * (1.0 - tau) ** 2),
        )
        ds = np.where(tau < b, a * tau, np.where(tau <= 1.0 - b, v, a * (1.0 - tau)))
        dds = np.where(tau < b, a, np.where(tau <= 1.0 - b, 0.0, -a))
        return s, ds, dds


TRAJECTORIES: dict[str, type[Trajectory]] = {cls.name: cls for cls in (ConstantAcceleration, Quintic, Trapezoidal)}


def make_trajectory(name: str, q0, qf, duration: float, **options) -> Trajectory:
    """A trajectory by registry name.

    Parameters
    ----------
    name : str
        A key of :data:`TRAJECTORIES` (``paper``, ``quintic``, ``trapezoidal``).
    q0, qf : array_like, shape (nv,)
        Start and goal joint angles [rad] (tangent coordinates from the neutral configuration).
    duration : float
        Time of the motion [s].
    **options
        Options of that trajectory class (e.g. ``blend`` for ``trapezoidal``); others are refused.

    Returns
    -------
    Trajectory
        Rest-to-rest motion; ``sample(t)`` gives angles [rad], velocities [rad/s], accelerations [rad/s^2].
    """
    val.choice("trajectory", name, TRAJECTORIES)
    cls = TRAJECTORIES[name]
    accepted = [p for p in inspect.signature(cls.__init__).parameters if p not in ("self", "q0", "qf", "duration")]
    extra = sorted(set(options) - set(accepted))
    if extra:
        raise InvalidParameterError(
            extra[0],
            options[extra[0]],
            f"not an option of trajectory {name!r}; it takes: {', '.join(accepted) or 'none'}",
        )
    return cls(q0, qf, duration, **options)


def paper_trajectory(name: str = "paper") -> Trajectory:
    """The paper's motion: (0, 45, 45) deg to (90, -45, 135) deg in 1 s; fully stretched at 0.5 s.

    Parameters
    ----------
    name : str
        The profile (default ``paper``: constant acceleration switching sign at half time).

    Returns
    -------
    Trajectory
        The PUMA's three-joint motion [rad].
    """
    return make_trajectory(
        name, np.radians(puma_params.Q_START_DEG), np.radians(puma_params.Q_GOAL_DEG), puma_params.MOTION_DURATION
    )


@dataclass
class Reference:
    """A trajectory sampled at the controller's period: k = 0 .. N, checked on construction.

    Attributes
    ----------
    t : (N+1,) ndarray
        Times [s], strictly increasing with a constant step ``period`` (to 1e-6 of it).
    q : (N+1, nq) ndarray
        Configurations [rad, m for prismatic joints].
    v : (N+1, nv) ndarray
        Velocities [rad/s, m/s].
    a : (N+1, nv) ndarray
        Accelerations [rad/s^2, m/s^2].
    theta : (N+1, nv) ndarray
        Joint angles in the tangent space [rad]; optional when nq == nv (then q).
    period : float
        Sampling period T [s]; optional (then t[1] - t[0]).

    Raises
    ------
    InvalidParameterError
        For arrays of the wrong shape, non-finite entries, fewer than two samples, times that do not increase or
        a step that is not ``period`` -- at construction, naming the array.
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    theta: np.ndarray = None  # type: ignore[assignment]  # None: q (nq == nv), set in __post_init__
    period: float = None  # type: ignore[assignment]  # None: t[1] - t[0], set in __post_init__

    def __post_init__(self):
        t = _array("reference t", self.t, 1)
        if len(t) < 2:
            raise InvalidParameterError("reference t", self.t, f"needs at least 2 samples, got {len(t)}")
        steps = np.diff(t)
        if not np.all(steps > 0):
            k = int(np.argmin(steps > 0))
            raise InvalidParameterError(
                "reference t", f"t[{k}] = {t[k]:g}, t[{k + 1}] = {t[k + 1]:g}", "times must strictly increase"
            )
        T = float(steps[0]) if self.period is None else val.positive("reference period", self.period)
        worst = float(np.abs(steps - T).max())
        if worst > GRID_TOLERANCE * T:
            raise InvalidParameterError(
                "reference t",
                f"steps from {steps.min():g} to {steps.max():g} s",
                f"must be sampled every period T = {T:g} s (to {GRID_TOLERANCE:g} T); resample it first "
                "(pinadapt.Samples(..., resample=True))",
            )
        n1 = len(t)
        q = _array("reference q", self.q, 2, rows=n1)
        v = _array("reference v", self.v, 2, rows=n1)
        a = _array("reference a", self.a, 2, rows=n1, cols=v.shape[1])
        if self.theta is None:
            if q.shape[1] != v.shape[1]:
                raise InvalidParameterError(
                    "reference theta",
                    None,
                    f"needed when nq ({q.shape[1]}) != nv ({v.shape[1]}): the joint angles (N+1, nv) [rad]",
                )
            theta = q.copy()
        else:
            theta = _array("reference theta", self.theta, 2, rows=n1, cols=v.shape[1])
        self.t, self.q, self.v, self.a, self.theta, self.period = t, q, v, a, theta, T

    @property
    def steps(self) -> int:
        """N, the number of sampling periods."""
        return len(self.t) - 1

    @property
    def duration(self) -> float:
        """Length [s] of the reference, t[N] - t[0]."""
        return float(self.t[-1] - self.t[0])


#: How far [fraction of the period] the sample times of a :class:`Reference` may stray from a uniform grid.
GRID_TOLERANCE = 1e-6


def _array(name: str, value, ndim: int, rows: int | None = None, cols: int | None = None) -> np.ndarray:
    """``value`` as a finite float array of ``ndim`` dimensions, with ``rows`` rows and ``cols`` columns if given."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(name, type(value).__name__, "expected an array of numbers") from exc
    if arr.ndim != ndim:
        raise InvalidParameterError(name, f"shape {arr.shape}", f"expected a {ndim}-d array")
    if rows is not None and arr.shape[0] != rows:
        raise InvalidParameterError(name, f"shape {arr.shape}", f"expected {rows} rows (one per sample of t)")
    if cols is not None and arr.shape[1] != cols:
        raise InvalidParameterError(name, f"shape {arr.shape}", f"expected {cols} columns (one per joint)")
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise InvalidParameterError(name, f"entry {idx} = {arr[idx]}", "must be finite (no NaN or infinity)")
    return arr


def check_reference(reference: Reference, robot, period: float | None = None) -> None:
    """Refuse a reference that does not fit ``robot`` (its nq, nv) or whose period is not ``period``.

    Raises
    ------
    InvalidParameterError
        Naming the mismatch and both values (a 5 ms reference on a 1 ms plant is refused, never run).
    """
    if reference.q.shape[1] != robot.nq or reference.v.shape[1] != robot.nv:
        raise InvalidParameterError(
            "reference",
            f"q {reference.q.shape[1]} columns, v {reference.v.shape[1]}",
            f"robot {robot.name!r} has nq = {robot.nq}, nv = {robot.nv}",
        )
    if period is not None and abs(reference.period - period) > GRID_TOLERANCE * period:
        raise InvalidParameterError(
            "reference period",
            reference.period,
            f"the reference is sampled every {reference.period * 1e3:g} ms but the plant's period is "
            f"{period * 1e3:g} ms; sample it at the plant's period (or resample it)",
        )


def default_motion(robot: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    """Start and goal angles (nv,) [rad] of the default motion: the paper's for the PUMA; else a swing in the limits.

    For another arm every degree of freedom moves by 2 h_j in alternating directions (+, -, +, ...) about a centre
    c_j: theta_0 = c - sign h, theta_f = c + sign h, so that every joint is exercised. The swing is
    h_j = min(0.3 rad, 0.4 (upper_j - lower_j)) and the centre is the URDF's zero posture moved inside the limits
    with a margin of h_j / 4, c_j = clip(0, lower_j + 1.25 h_j, upper_j - 1.25 h_j) (0 for continuous joints).
    The zero posture rather than the middle of the range: it keeps the gravity torques low (TALOS's arm, lifted
    sideways at mid-range, would exceed its effort limits). Angles are tangent-space coordinates from the neutral
    configuration (``RobotModel.from_angles``): q = theta for revolute and prismatic joints.
    """
    if robot.name == "puma3":
        return np.radians(puma_params.Q_START_DEG), np.radians(puma_params.Q_GOAL_DEG)
    model = robot.model
    centre = np.zeros(robot.nv)  # [rad]
    half = np.full(robot.nv, 0.3)  # [rad]
    lo, hi = robot.lower_limit, robot.upper_limit  # (nq,)
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nq != jm.nv:  # continuous joint, q = (cos, sin): unlimited
            continue
        for c in range(jm.nv):
            iq, iv = jm.idx_q + c, jm.idx_v + c
            span = hi[iq] - lo[iq]
            if np.isfinite(span):
                half[iv] = min(0.3, 0.4 * span)
                centre[iv] = min(max(0.0, lo[iq] + 1.25 * half[iv]), hi[iq] - 1.25 * half[iv])
    sign = np.where(np.arange(robot.nv) % 2 == 0, 1.0, -1.0)
    return centre - sign * half, centre + sign * half


def sample_reference(trajectory: Trajectory, period: float, duration: float | None = None, robot=None) -> Reference:
    """Sample ``trajectory`` every ``period`` seconds over ``duration`` (default: the motion's own).

    Parameters
    ----------
    trajectory : Trajectory
        The motion to sample.
    period : float
        Sampling period T [s].
    duration : float, optional
        Length of the reference [s]; past the motion's end it holds the goal.
    robot : RobotModel, optional
        Maps angles to configurations (needed when nq != nv); without it q == theta.

    Returns
    -------
    Reference
        Samples k = 0 .. N of t [s], q, v [rad/s], a [rad/s^2] and theta [rad].
    """
    T = val.positive("period", period)
    D = trajectory.duration if duration is None else val.positive("duration", duration)
    # N periods cover the whole duration: a period that does not divide it ends the run up to T - 1e-9 T late,
    # never early (round() would stop a 1 s motion at 0.999 s with T = 3 ms, before the goal).
    N = int(math.ceil(D / T - 1e-9))
    if N < 1 or T > D * (1 + 1e-9):
        raise InvalidParameterError("period", period, f"longer than the run ({D:g} s)")
    t = np.arange(N + 1) * T
    theta, v, a = trajectory.sample(t)
    if robot is not None and robot.nq != robot.nv:
        q = np.array([robot.from_angles(th) for th in theta])
    else:
        q = theta.copy()
    return Reference(t=t, q=q, v=v, a=a, theta=theta, period=T)


def check_feasible(robot, reference: Reference, *, torque_margin: float = 1.0, velocity: bool = True) -> None:
    """Refuse a reference outside the joint limits, beyond the velocity limits (where the URDF gives them, > 0), or
    whose nominal torques exceed the effort limits. ``velocity=False`` skips the velocity limits (the built-in
    motions: their default 1 s swing of 0.6 rad peaks at 1.2 rad/s, beyond e.g. the Kinova URDF's 0.628 rad/s,
    and the published numbers are on them).

    Raises
    ------
    TrajectoryError
        Naming the offending joint, the value and the limit.
    """
    model = robot.model
    names = [model.names[j] for j in range(1, model.njoints) for _ in range(model.joints[j].nv)]  # per dof
    lo, hi = robot.lower_limit, robot.upper_limit
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nq != jm.nv:  # a continuous joint, q = (cos, sin): no position limit
            continue
        for c in range(jm.nq):
            iq = jm.idx_q + c
            qmin, qmax = reference.q[:, iq].min(), reference.q[:, iq].max()
            if np.isfinite(lo[iq]) and qmin < lo[iq] - 1e-9:
                raise TrajectoryError(
                    f"joint {model.names[j]!r} goes to {np.degrees(qmin):.2f} deg, below its lower limit "
                    f"{np.degrees(lo[iq]):.2f} deg",
                    joint=model.names[j],
                    value=float(qmin),
                )
            if np.isfinite(hi[iq]) and qmax > hi[iq] + 1e-9:
                raise TrajectoryError(
                    f"joint {model.names[j]!r} goes to {np.degrees(qmax):.2f} deg, above its upper limit "
                    f"{np.degrees(hi[iq]):.2f} deg",
                    joint=model.names[j],
                    value=float(qmax),
                )
    vmax = np.array(model.velocityLimit, dtype=float) if velocity else np.zeros(robot.nv)
    for i in range(robot.nv):
        peak = float(np.abs(reference.v[:, i]).max())
        if vmax[i] > 0 and np.isfinite(vmax[i]) and peak > vmax[i] * (1 + 1e-9):
            raise TrajectoryError(
                f"the velocity of joint {names[i]!r} reaches {peak:.3f} (rad or m)/s, beyond its limit {vmax[i]:.3f}",
                joint=names[i],
                value=peak,
            )
    limit = robot.effort_limit * torque_margin
    taus = robot.rnea_many(reference.q, reference.v, reference.a)  # (N + 1, nv) [N m], each row rnea's bits
    over = np.any(np.abs(taus) > limit, axis=1)
    if over.any():
        k = int(np.argmax(over))  # the first sample over a limit
        tau = taus[k]
        j = int(np.argmax(np.abs(tau) / limit))
        raise TrajectoryError(
            f"the nominal torque of joint {names[j]!r} reaches {tau[j]:.2f} N m at t = {reference.t[k]:.3f} s, "
            f"beyond its effort limit {limit[j]:.2f} N m",
            joint=names[j],
            value=float(tau[j]),
        )


class BackAndForth(Trajectory):
    """A motion repeated forth and back: ``base`` from q0 to qf, a rest of ``dwell`` seconds, back, rest, ...

    Parameters
    ----------
    base : Trajectory, one leg (its q0, qf and duration).
    cycles : number of forth-and-back cycles (each two legs).
    dwell : rest at each end [s], >= 0.
    """

    name = "back-and-forth"

    def __init__(self, base: Trajectory, cycles: int = 1, dwell: float = 0.5):
        self.base = base
        self.cycles = val.integer("cycles", cycles, low=1)
        self.dwell = val.scalar("dwell", dwell, low=0.0)
        self.leg = base.duration + self.dwell
        super().__init__(base.q0, base.q0, 2 * self.cycles * self.leg)

    def profile(self, tau):  # pragma: no cover - sample() is overridden
        raise NotImplementedError

    def sample(self, t):
        t_arr = np.atleast_1d(np.asarray(t, dtype=float))
        tc = np.clip(t_arr, 0.0, self.duration)
        leg = np.minimum(np.floor(tc / self.leg), 2 * self.cycles - 1)
        local = tc - leg * self.leg
        q, qd, qdd = self.base.sample(local)
        back = (leg % 2 == 1)[:, None]
        q = np.where(back, self.base.q0 + self.base.qf - q, q)
        qd = np.where(back, -qd, qd)
        qdd = np.where(back, -qdd, qdd)
        if np.ndim(t) == 0:
            return q[0], qd[0], qdd[0]
        return q, qd, qdd
