"""The sampled-data plant: the *true* robot, integrated over each period with the torque held.

This is steps 5-6 of the paper's Figure 2: the torque u(k) is held over [kT, (k+1)T) (zero-order hold), the
forward dynamics (Pinocchio's ABA) are integrated with fourth-order Runge-Kutta in ``substeps`` steps, and the
state x(k+1) is measured. The plant clips the torque at the effort limits (and counts it), and can quantize and
perturb what it measures, with a seeded generator.

The effects of a real arm (:mod:`pinadapt.effects`: viscous and smooth Coulomb friction, rotor inertia, a
first-order actuator lag) are options of the plant, all off by default; with friction or a lag on, RK4 evaluates
the friction at every stage and takes the lagged torque from its exact solution over the step.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from . import validation as val
from .effects import COULOMB_VELOCITY, PlantEffects, with_armature
from .exceptions import InvalidParameterError
from .model import RobotModel

#: Finest encoder step accepted [rad]: 1e3 rad / 1e-12 rad = 1e15 stays below 2^53 = 9.0e15.
MIN_QUANTIZATION = 1e-12


#: What copies and pickles of a plant leave out: the stacked RK4 (its buffers) and the stacked state's bookkeeping.
_REMADE = ("_rk4", "_z", "_zq", "_zv", "_shape_of", "_data_of")


class Plant:
    """The simulated arm.

    Parameters
    ----------
    robot : RobotModel
        The true robot (with its payload): the controller never sees it.
    period : float
        Sampling period T [s].
    substeps : int
        RK4 steps per period (>= 1).
    torque_limit : "urdf", None or (nv,) array
        Saturation [N m]: the URDF's effort limits, none, or given values.
    quantization : float or (nv,) array, optional
        Encoder resolution [rad]: measured positions are rounded to it.
    noise_std : (float, float), optional
        Standard deviation of Gaussian noise on measured positions [rad] and velocities [rad/s].
    seed : int
        Seed of the measurement noise.
    viscous : (nv,) array, optional
        Viscous friction B [N m s/rad]: joint torque -B v.
    coulomb : (nv,) array, optional
        Coulomb friction F [N m], smooth: joint torque -F tanh(v / coulomb_velocity).
    coulomb_velocity : float
        Velocity scale v_s of the smooth Coulomb model [rad/s] (default 0.01).
    armature : (nv,) array, optional
        Rotor inertia reflected through the gearbox [kg m^2], added to the diagonal of the mass matrix.
    actuator_lag : float
        Time constant T_a of a first-order lag between the clipped command and the joint torque [s] (0: none).
        The actuator starts in steady state with the first command.
    effects : str, optional
        A preset of :func:`pinadapt.effects.presets` (e.g. ``"puma560"``); explicit values override it.
    """

    def __init__(
        self,
        robot: RobotModel,
        period: float,
        *,
        substeps: int = 1,
        torque_limit="urdf",
        quantization=None,
        noise_std=None,
        seed: int = 0,
        viscous=None,
        coulomb=None,
        coulomb_velocity: float = COULOMB_VELOCITY,
        armature=None,
        actuator_lag: float = 0.0,
        effects: str | None = None,
    ):
        self.effects = PlantEffects.make(
            robot.nv,
            viscous=viscous,
            coulomb=coulomb,
            coulomb_velocity=coulomb_velocity,
            armature=armature,
            actuator_lag=actuator_lag,
            effects=effects,
        )
        robot = with_armature(robot, self.effects.armature)
        self._dynamic = self.effects.friction or self.effects.actuator_lag > 0.0  # the extended-state RK4
        self.robot = robot
        self.period = val.positive("period", period)
        self.substeps = val.integer("substeps", substeps, low=1)
        n = robot.nv
        if isinstance(torque_limit, str):
            if torque_limit != "urdf":
                raise InvalidParameterError("torque_limit", torque_limit, "expected 'urdf', None or values")
            self.torque_limit = robot.effort_limit.copy()
        elif torque_limit is None:
            self.torque_limit = np.full(n, np.inf)
        else:
            lim = np.asarray(torque_limit, dtype=float)
            lim = np.full(n, float(lim)) if lim.ndim == 0 else lim
            if lim.shape != (n,) or np.any(np.isnan(lim)) or np.any(lim <= 0):
                raise InvalidParameterError("torque_limit", torque_limit, f"expected {n} values > 0")
            self.torque_limit = lim
        self.quantization = None
        if quantization is not None:
            qz = np.asarray(quantization, dtype=float)
            qz = np.full(n, float(qz)) if qz.ndim == 0 else val.vector("quantization", qz, n)
            if np.any(qz <= 0) or not np.all(np.isfinite(qz)):
                raise InvalidParameterError("quantization", quantization, "must be finite and > 0 [rad]")
            if np.any(qz < MIN_QUANTIZATION):
                raise InvalidParameterError(
                    "quantization",
                    quantization,
                    f"must be >= {MIN_QUANTIZATION:g} rad: a finer step makes angle / step overflow or exceed the "
                    "integers a double holds exactly (2^53)",
                )
            self.quantization = qz
        self.noise_std = None
        if noise_std is not None:
            ns = val.vector("noise_std", noise_std, 2)
            if np.any(ns < 0):
                raise InvalidParameterError("noise_std", noise_std, "must be >= 0")
            self.noise_std = ns
        self.seed = val.integer("seed", seed)
        self._model = robot.model
        self._data = robot.model.createData()
        self.reset(robot.neutral(), np.zeros(n))

    def reset(self, q0: np.ndarray, v0: np.ndarray) -> None:
        """Set the true state and restart the noise generator."""
        self.q = val.vector("q0", q0, self.robot.nq).copy()
        self.v = val.vector("v0", v0, self.robot.nv).copy()
        # the generator (and numpy.random, ~20 ms to import) only where there is noise to draw
        self.rng = np.random.default_rng(self.seed) if self.noise_std is not None else None
        self.saturated_steps = 0
        self.tau_actuator = None  # the lagged actuator torque [N m] (set by the first step)

    def __getstate__(self) -> dict:
        # copies and pickles keep q and v only: the stage buffer's views and the stacked state are remade from them
        return {k: v for k, v in self.__dict__.items() if k not in _REMADE}

    @property
    def state(self) -> np.ndarray:
        """The true state [q; v] (nq + nv,): the plant's own array when it holds it stacked (read it, do not write)."""
        z = self._z
        if z is not None and self.q is self._zq and self.v is self._zv:
            return z
        return np.concatenate((self.q, self.v))

    def saturate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Clip ``tau`` at the torque limits; returns the applied torque and the (nv,) mask of clipped joints."""
        tau, sat, _ = self._clip(tau)
        return tau, sat

    def _clip(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """:meth:`saturate`, and whether any joint was clipped."""
        lim = self.torque_limit
        sat = np.abs(tau) > lim
        if not np.count_nonzero(sat):  # |tau| <= lim (or NaN) everywhere: clipping would return tau's values
            return tau.copy(), sat, False
        if lim is not self._lim:
            self._limits(lim)
        return tau.clip(self._neg_lim, lim), sat, True  # the method: a third of np.clip's call overhead, same values

    _lim = None  # the torque_limit array whose negation and inverse are _neg_lim and _inv_lim

    def _f(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return pin.aba(self._model, self._data, q, v, tau)

    def step(self, tau_cmd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance one period with ``tau_cmd`` held (after saturation).

        Returns
        -------
        tau : (nv,) applied torque [N m]
        saturated : (nv,) bool
        """
        tau, sat, clipped = self._clip(tau_cmd)
        if clipped:
            self.saturated_steps += 1
        self._advance(tau, None)
        return tau, sat

    def step_into(
        self, tau_cmd: np.ndarray, state_out: np.ndarray, tau_rows: np.ndarray, sat_rows: np.ndarray, k: int
    ) -> np.ndarray | None:
        """:meth:`step`, writing the new state [q; v] into ``state_out`` and, when a joint is clipped, the clipped
        torque and the clipped-joint mask into row ``k`` of ``tau_rows`` and ``sat_rows`` (e.g. a run's records):
        the same numbers, fewer calls per period.

        ``sat_rows[k]`` must hold zeros (it is written only when a joint is clipped, and so is ``tau_rows[k]``).
        Returns the applied torque: ``tau_rows[k]`` when a joint was clipped, else ``tau_cmd`` itself (whose values
        the clipping would return); or None, doing nothing, when ``tau_cmd`` is not finite. The plant's state is then
        ``state_out`` itself (q and v are views of it): write it only through the plant.
        """
        lim = self.torque_limit
        if lim is not self._lim:  # -lim and 1 / lim, kept while the limits stay the same array
            self._limits(lim)
        w = self._w
        np.multiply(tau_cmd, self._inv_lim, out=w)
        # sum_j (tau_j / lim_j)^2 <= 1 - 1e-10 (its rounding is ~n 1e-16 relative) only if every tau_j is finite and
        # |tau_j| < lim_j: nothing is clipped; otherwise (NaN, inf, beyond a limit) the exact tests
        applied = tau_cmd
        if not w.dot(w) <= 0.9999999999:
            if not math.isfinite(tau_cmd.dot(self._zero)):  # NaN iff an entry is not finite
                return None
            sat = sat_rows[k]
            np.greater(np.abs(tau_cmd), lim, out=sat)
            if np.count_nonzero(sat):
                applied = tau_cmd.clip(self._neg_lim, lim, out=tau_rows[k])
                self.saturated_steps += 1
        rk4 = self._rk4
        if rk4 is None or self._model is not self._shape_of or self._data is not self._data_of:
            self._advance(applied, state_out)
            return applied
        z = self._z
        if z is None or self.q is not self._zq or self.v is not self._zv:  # the state was set from outside
            z = np.concatenate((self.q, self.v))
        rk4(z, applied, state_out)  # the stacked RK4 of _advance, inline: one call fewer per period
        nq = self._nv
        self._z, self.q, self.v = state_out, state_out[:nq], state_out[nq:]
        self._zq, self._zv = self.q, self.v
        return applied

    def _limits(self, lim: np.ndarray) -> None:
        self._lim, self._neg_lim = lim, -lim
        with np.errstate(divide="ignore"):
            self._inv_lim = 1.0 / lim  # 0 for an infinite limit
        self._w, self._zero = np.empty(lim.shape), np.zeros(lim.shape)

    def _advance(self, tau: np.ndarray, state_out: np.ndarray | None) -> None:
        """Integrate one period with the applied torque ``tau`` held; the new state into ``state_out`` if given."""
        model = self._model
        if model is not self._shape_of or self._data is not self._data_of:  # nv and the RK4 of this model and data
            self._configure(model)
        rk4 = self._rk4
        if rk4 is not None:
            z = self._z
            if z is None or self.q is not self._zq or self.v is not self._zv:  # the state was set from outside
                z = np.concatenate((self.q, self.v))
            z = rk4(z, tau, state_out)
            nq = self._nv
            self._z, self.q, self.v = z, z[:nq], z[nq:]
            self._zq, self._zv = self.q, self.v
            return
        h = self.period / self.substeps  # [s]
        h2, h6 = 0.5 * h, h / 6.0
        if self._dynamic:
            self._step_effects(model, self._data, tau, h, h2, h6)
        else:
            self._step_manifold(model, self._data, tau, h, h2, h6)
        if state_out is not None:  # the state held stacked in state_out, as the stacked RK4 holds it
            nq = self.q.shape[0]
            state_out[:nq], state_out[nq:] = self.q, self.v
            self._z, self.q, self.v = state_out, state_out[:nq], state_out[nq:]
            self._zq, self._zv = self.q, self.v

    def _configure(self, model) -> None:
        """Keep nv (a Pinocchio attribute costs as much as a small numpy call) and the stacked RK4 of ``model`` (with
        the period and the substeps, which are set at construction)."""
        self._shape_of, self._data_of, self._nv = model, self._data, model.nv
        stacked = model.nq == model.nv and not self._dynamic
        self._rk4 = stacked_rk4(model, self._data, self.period / self.substeps, self.substeps) if stacked else None

    #: The model and data whose nv and stacked RK4 are _nv and _rk4.
    _shape_of = _data_of = None
    _nv = 0
    _rk4 = None
    #: The stacked state [q; v], and the views of it that q and v are.
    _z: np.ndarray | None = None
    _zq: np.ndarray | None = None
    _zv: np.ndarray | None = None

    def _step_manifold(self, model, data, tau, h, h2, h6) -> None:
        """RK4 on (q, v) with q on its manifold: q-increments are tangent vectors, added by ``pin.integrate``."""
        q, v = self.q, self.v
        aba, integrate = pin.aba, pin.integrate
        for _ in range(self.substeps):
            # ABA returns its buffer: copy.
            a1 = aba(model, data, q, v, tau).copy()
            v1 = v
            q2 = integrate(model, q, h2 * v1)
            v2 = v + h2 * a1
            a2 = aba(model, data, q2, v2, tau).copy()
            q3 = integrate(model, q, h2 * v2)
            v3 = v + h2 * a2
            a3 = aba(model, data, q3, v3, tau).copy()
            q4 = integrate(model, q, h * v3)
            v4 = v + h * a3
            a4 = aba(model, data, q4, v4, tau)
            q = integrate(model, q, h6 * (v1 + 2.0 * v2 + 2.0 * v3 + v4))
            v = v + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        self.q, self.v = q, v

    def _step_effects(self, model, data, u, h, h2, h6) -> None:
        """RK4 on (q, v) with friction and the actuator lag: tau_joint = tau_a(t) + friction(v).

        With u held over the step, T_a dtau_a/dt = u - tau_a has the exact solution
        tau_a(t) = u + (tau_a(0) - u) exp(-t / T_a); the stages take it at t = 0, h/2, h/2, h and the step ends on
        it (RK4 on the lag itself would lose accuracy, and beyond h = 2.8 T_a stability, at a stiff lag). Without a
        lag tau_a = u. q-increments go through ``pin.integrate`` (q + dq on a vector space).
        """
        eff = self.effects
        lag = eff.actuator_lag
        fric = eff.friction_torque
        aba, integrate = pin.aba, pin.integrate
        q, v = self.q, self.v
        ta = (u.copy() if self.tau_actuator is None else self.tau_actuator) if lag else u
        e_half, e_full = (math.exp(-h2 / lag), math.exp(-h / lag)) if lag else (0.0, 0.0)
        for _ in range(self.substeps):
            d = ta - u
            t_mid, t_end = u + d * e_half, u + d * e_full  # tau_a(h/2), tau_a(h)
            a1 = aba(model, data, q, v, ta + fric(v)).copy()
            v1 = v
            q2, v2 = integrate(model, q, h2 * v1), v + h2 * a1
            a2 = aba(model, data, q2, v2, t_mid + fric(v2)).copy()
            q3, v3 = integrate(model, q, h2 * v2), v + h2 * a2
            a3 = aba(model, data, q3, v3, t_mid + fric(v3)).copy()
            q4, v4 = integrate(model, q, h * v3), v + h * a3
            a4 = aba(model, data, q4, v4, t_end + fric(v4)).copy()
            q = integrate(model, q, h6 * (v1 + 2.0 * v2 + 2.0 * v3 + v4))
            v = v + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            ta = t_end
        self.q, self.v = q, v
        if lag:
            self.tau_actuator = ta

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """The measured state: the true one, quantized and with noise where configured (copies)."""
        q, v = self.q.copy(), self.v.copy()
        if self.quantization is None and self.noise_std is None:
            return q, v
        robot = self.robot
        theta = robot.to_angles(q) if robot.nq != robot.nv else q
        if self.noise_std is not None and self.rng is not None:
            theta = theta + self.rng.normal(0.0, self.noise_std[0], robot.nv)
            v = v + self.rng.normal(0.0, self.noise_std[1], robot.nv)
        if self.quantization is not None:
            theta = np.round(theta / self.quantization) * self.quantization
        q = robot.from_angles(theta) if robot.nq != robot.nv else theta
        return q, v

    def energy(self) -> float:
        """Kinetic plus potential energy of the true state [J]."""
        pin.computeAllTerms(self._model, self._data, self.q, self.v)
        return float(pin.computeKineticEnergy(self._model, self._data, self.q, self.v)) + float(
            pin.computePotentialEnergy(self._model, self._data, self.q)
        )


def stacked_rk4(model, data, h: float, substeps: int):
    """RK4 on the stacked state z = [q; v] (2n,) when q is a vector (nq == nv, as in Controller.deviation).

    Returns ``rk4(z, tau, out) -> z'``: ``substeps`` RK4 steps of size ``h`` [s] from z with the torque ``tau``
    held, the last one written into ``out`` (a new array when ``out`` is None; z itself is not written). The stage
    states z_i and derivatives [v_i; a_i] are rows [q_i, v_i, a_i] of one (4, 3n) buffer allocated here, so each
    stage is one product and one sum on 2n entries; the operations, and their order, are those of RK4 on q and v
    separately (q_i = q + c v_(i-1) is what ``pin.integrate`` computes on a vector space), bit for bit:
    z_(i+1) = z + c_i [v_i; a_i], z' = z + h/6 (d_1 + 2 d_2 + 2 d_3 + d_4), summed left to right (one reduction
    over the four rows d_i, which numpy adds in row order).
    """
    n = model.nv
    S = np.empty((4, 3 * n))
    v1, a1, d1 = S[0, n : 2 * n], S[0, 2 * n :], S[0, n:]
    (q2, v2, a2, z2, d2), (q3, v3, a3, z3, d3), (q4, v4, a4, z4, d4) = [
        (S[i, :n], S[i, n : 2 * n], S[i, 2 * n :], S[i, : 2 * n], S[i, n:]) for i in (1, 2, 3)
    ]
    D = S[:, n:]
    # [v_2 a_2 q_3 v_3 a_3], contiguous: d_2 and d_3 doubled by one product (q_3 with them: it is not read again
    # in the period, and the next period's stage 3 overwrites it)
    d23 = S.reshape(-1)[4 * n : 9 * n]
    # the step sizes as (2n,) arrays and 2 as a 0-d array: a ufunc call with an array operand costs a third less
    # than with a Python float, for the same products; the outputs passed by position (no keyword parsing)
    h2v, hv, h6v, two = np.full(2 * n, 0.5 * h), np.full(2 * n, h), np.full(2 * n, h / 6.0), np.array(2.0)
    t = np.empty(2 * n)
    aba, add, mul, total = pin.aba, np.add, np.multiply, np.add.reduce

    def period(z: np.ndarray, tau: np.ndarray, out: np.ndarray | None) -> np.ndarray:
        # Row i of S is [q_i, v_i, a_i]; a_i is copied out of ABA's result; d_i = [v_i; a_i].
        q, v = z[:n], z[n:]
        v1[...] = v
        a1[...] = aba(model, data, q, v, tau)
        add(z, d1 * h2v, z2)  # z_2 = z + h/2 d_1
        a2[...] = aba(model, data, q2, v2, tau)
        add(z, d2 * h2v, z3)  # z_3 = z + h/2 d_2
        a3[...] = aba(model, data, q3, v3, tau)
        add(z, d3 * hv, z4)  # z_4 = z + h d_3
        a4[...] = aba(model, data, q4, v4, tau)
        mul(d23, two, d23)  # 2 d_2 and 2 d_3 (exact)
        total(D, axis=0, out=t)  # d_1 + 2 d_2 + 2 d_3 + d_4, left to right
        mul(t, h6v, t)
        # a new array unless written into out: the states handed out earlier stay as they were
        return z + t if out is None else add(z, t, out)

    if substeps == 1:
        return period

    def rk4(z: np.ndarray, tau: np.ndarray, out: np.ndarray | None) -> np.ndarray:
        for _ in range(substeps - 1):
            z = period(z, tau, None)
        return period(z, tau, out)

    return rk4
