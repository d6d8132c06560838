"""``slotine-li``: the adaptive computed torque of Slotine & Li (1987), the field's reference adaptive controller.

J.-J. E. Slotine and W. Li, "On the adaptive control of robot manipulators", Int. J. Robotics Research 6(3),
1987. With the tracking error e = q (-) q_d, de = v - v_d and a diagonal Lambda > 0:

    s = de + Lambda e                        (the sliding variable)
    v_r = v_d - Lambda e,  a_r = a_d - Lambda de   (the reference velocity and acceleration, v = v_r + s)
    tau = Y(q, v, v_r, a_r) theta_hat - K_D s
    d/dt theta_hat = -Gamma Y(q, v, v_r, a_r)' s

where Y theta = M(q) a_r + C(q, v) v_r + g(q) is linear in the inertial parameters theta (10 per body: mass,
first moment m c, rotational inertia about the joint frame, Pinocchio's ``Inertia.toDynamicParameters`` order).
With V = 1/2 s' M s + 1/2 theta_tilde' Gamma^-1 theta_tilde and the skew symmetry of dM/dt - 2 C, dV/dt = -s' K_D s
in continuous time.

Y comes from Pinocchio's ``computeJointTorqueRegressor`` (the regressor of RNEA, Y_rnea(q, v, a) theta = M a +
C(q, v) v + g). C(q, v) w is symmetric bilinear in (v, w) for the Christoffel C that Pinocchio's
``computeCoriolisMatrix`` returns, so polarisation gives it exactly from two velocity-only regressors:

    C(q, v) v_r = 1/4 [C(q, v + v_r)(v + v_r) - C(q, v - v_r)(v - v_r)]
    Y(q, v, v_r, a_r) = Y_rnea(q, 0, a_r) + 1/4 [Y_rnea(q, v + v_r, 0) - Y_rnea(q, v - v_r, 0)]

(gravity cancels in the difference and is carried once by the first term). Discretised at the sampling period T
with the torque held over the period (forward Euler on the estimate):

    tau(k) = Y(k) theta_hat(k) - K_D s(k),   theta_hat(k + 1) = theta_hat(k) - T Gamma Y(k)' s(k).

theta_hat(0) holds the nominal model's parameters. ``bodies="payload"`` adapts the 10 parameters of the body that
carries the payload frame (the others stay nominal); ``bodies="all"`` adapts every body's.

Gains: K_D = Kd diag(D_n(q_d(0))) [N m s/rad] (Kd [1/s] normalised by the nominal inertia at the start, so that
one number suits every joint and arm), Lambda [1/s], Gamma = diag(gamma sigma^2 / m) with the parameters' natural
sizes sigma (:func:`adaptation_scale`, the same normalisation for the adaptation). Their defaults per sampling
period come from ``scripts/tune_peers.py`` (:data:`DEFAULT_GAINS`).

``aligned=True`` with ``delay=D`` is the time-aligned form for a loop that delivers the state D periods late
(:mod:`pinadapt.controllers.timing`): e, de of the instant the measurement describes, Y at the reference-shifted
state. With D = 0 it is the plain form bit for bit.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .. import validation as val
from ..exceptions import InvalidParameterError
from ..model import RobotModel
from ..payload import frame_index
from .base import Controller
from .timing import aligned_deviation, check_delay, check_delay_fits

#: ``bodies`` choices: the payload's body only, or all bodies.
BODIES = ("payload", "all")

#: Tuned defaults per sampling period [s] and form (``scripts/tune_peers.py --controller slotine-li``): Lambda
#: [1/s], Kd [1/s] (K_D = Kd diag(D_n(q_d(0)))), gamma (Gamma = diag(gamma sigma^2 / m)). A period between two
#: entries takes the nearest one on a log scale.
DEFAULT_GAINS: dict[float, dict[str, dict[str, float]]] = {
    1e-3: {
        "plain": {"Lambda": 160.0, "Kd": 40.0, "gamma": 3.0},
        "aligned": {"Lambda": 160.0, "Kd": 40.0, "gamma": 10.0},
    },
    5e-3: {"plain": {"Lambda": 80.0, "Kd": 10.0, "gamma": 1.0}, "aligned": {"Lambda": 80.0, "Kd": 20.0, "gamma": 3.0}},
    1e-2: {"plain": {"Lambda": 10.0, "Kd": 20.0, "gamma": 3.0}, "aligned": {"Lambda": 40.0, "Kd": 10.0, "gamma": 1.0}},
}


def default_gains(period: float, table: dict, aligned: bool = False) -> dict[str, float]:
    """The gains of ``table`` for the form (``plain``/``aligned``) at the tabulated period nearest to ``period``
    on a log scale."""
    best = min(table, key=lambda T: abs(np.log(T / period)))
    return dict(table[best]["aligned" if aligned else "plain"])


def gain(name: str, value, n: int) -> np.ndarray:
    """A gain given as one number or one per joint, each finite and > 0."""
    arr = np.full(n, val.scalar(name, value)) if np.ndim(value) == 0 else val.vector(name, value, n)
    if np.any(arr <= 0):
        raise InvalidParameterError(name, value if np.ndim(value) == 0 else list(value), "gains must be > 0")
    return arr


def body_parameters(model: pin.Model) -> np.ndarray:
    """The inertial parameters of every body, (10 (njoints - 1),), Pinocchio's dynamic-parameter order."""
    return np.concatenate([model.inertias[j].toDynamicParameters() for j in range(1, model.njoints)])


def adaptation_scale(model: pin.Model) -> np.ndarray:
    """Gamma's per-parameter scale, (10 (njoints - 1),): sigma_i^2 / m_b for the parameters of body b.

    sigma = (m, m l, m l, m l, m l^2 x 6) are the natural sizes of a body's mass, first moment and inertia, with
    l = sqrt(trace(I_o) / (2 m)) its radius of gyration about the joint frame. Dividing by m makes the adaptation
    loop's frequency, ~ sqrt(M^-1 Y Gamma Y'), about the same for a heavy shoulder and a light wrist
    ((m g l)^2 / (m m l^2) = g^2 per unit of gamma), so one gamma suits every body and arm.
    """
    out = []
    for j in range(1, model.njoints):
        Y = model.inertias[j]
        m = Y.mass
        c = np.asarray(Y.lever)
        tr_o = float(np.trace(Y.inertia)) + 2.0 * m * float(c @ c)  # trace of the inertia about the joint frame
        ell2 = tr_o / (2.0 * m)
        out.append(np.concatenate(([m], np.full(3, m * ell2), np.full(6, m * ell2 * ell2))))
    return np.concatenate(out)


class SlotineLi(Controller):
    """Slotine & Li's adaptive computed torque on Pinocchio's joint-torque regressor.

    Diagnostics: ``theta_hat`` (N, p), the adapted parameters after each step's update; ``s`` (N, n) [rad/s].

    Parameters
    ----------
    model : RobotModel, the nominal model (theta_hat(0) is its parameters).
    Lambda : float or (n,), sliding-surface slope [1/s] (default: :data:`DEFAULT_GAINS` for the period).
    Kd : float or (n,), damping of s, normalised: K_D = Kd diag(D_n(q_d(0))) [1/s] (default: tuned).
    gamma : float >= 0 or (p,), normalised adaptation gain over the p adapted parameters,
        Gamma = diag(gamma sigma^2 / m) (:func:`adaptation_scale`; 0 freezes the estimate: a fixed-parameter
        Slotine-Li controller) (default: tuned).
    bodies : ``payload`` (the body carrying the payload frame) or ``all``.
    aligned : time-aligned form for a delayed loop (see :mod:`pinadapt.controllers.timing`).
    delay : D, the loop delay [periods] the aligned form assumes (ignored by the plain form).
    """

    name = "slotine-li"

    def __init__(
        self,
        model: RobotModel,
        *,
        Lambda=None,
        Kd=None,
        gamma=None,
        bodies: str = "payload",
        aligned: bool = False,
        delay: int = 0,
    ):
        super().__init__(model)
        self.bodies = val.choice("bodies", bodies, BODIES)
        self.aligned = bool(aligned)
        self.delay = check_delay(delay)
        m = model.model
        nb = m.njoints - 1
        if self.bodies == "payload":
            jp = m.frames[frame_index(m, model.payload_frame)].parentJoint
            self.idx = np.arange(10 * (jp - 1), 10 * jp)
        else:
            self.idx = np.arange(10 * nb)
        self.theta0 = body_parameters(m)
        self._given = {"Lambda": Lambda, "Kd": Kd, "gamma": gamma}
        for key, x in self._given.items():
            if x is not None:
                self._gains_from(key, x)  # validate now, before any run

    def _gains_from(self, key: str, x):
        if key == "gamma":
            arr = np.asarray(x, dtype=float)
            arr = val.vector("gamma", arr, len(self.idx)) if arr.ndim else np.array([val.scalar("gamma", x)])
            if np.any(arr < 0):
                raise InvalidParameterError("gamma", x if arr.size == 1 else list(x), "must be >= 0")
            return arr
        return gain(key, x, self.n)

    def reset(self, reference) -> None:
        self.reference = reference
        self.period = T = reference.period
        check_delay_fits(self.delay if self.aligned else 0, reference.steps)
        g = default_gains(T, DEFAULT_GAINS, self.aligned)
        g.update({k: x for k, x in self._given.items() if x is not None})
        self.Lambda = gain("Lambda", g["Lambda"], self.n)
        self.Kd = gain("Kd", g["Kd"], self.n)
        gam = self._gains_from("gamma", g["gamma"])
        self.gamma = np.broadcast_to(gam, self.idx.shape).copy()
        self.Gamma = self.gamma * adaptation_scale(self.model.model)[self.idx]  # diag(Gamma)
        self._m, self._d = self.model.model, self.model.data
        self.KD = self.Kd * np.diag(self.model.mass_matrix(reference.q[0]))  # [N m s/rad]
        self.theta = self.theta0.copy()
        self._Tgamma = T * self.Gamma
        self._zero = np.zeros(self.n)
        self._D = self.delay if self.aligned else 0
        N = reference.steps
        self._theta_log = np.full((N, len(self.idx)), np.nan)
        self._s_log = np.full((N, self.n), np.nan)

    def regressor(self, q, v, v_r, a_r) -> np.ndarray:
        """Y(q, v, v_r, a_r) (n, 10 nb): Y theta = M(q) a_r + C(q, v) v_r + g(q), C by polarisation."""
        m, d, z = self._m, self._d, self._zero
        Y = pin.computeJointTorqueRegressor(m, d, q, z, a_r).copy()  # M a_r + g
        Yp = pin.computeJointTorqueRegressor(m, d, q, v + v_r, z).copy()  # C(v + v_r)(v + v_r) + g
        Ym = pin.computeJointTorqueRegressor(m, d, q, v - v_r, z)  # C(v - v_r)(v - v_r) + g
        Y += 0.25 * (Yp - Ym)
        return Y

    def compute(self, k, q, v):
        ref = self.reference
        _, e, de, qh, vh = aligned_deviation(self.model, ref, k, self._D, q, v)
        lam = self.Lambda
        s = de + lam * e
        v_r = ref.v[k] - lam * e
        a_r = ref.a[k] - lam * de
        Y = self.regressor(qh, vh, v_r, a_r)
        tau = Y @ self.theta
        fb = -self.KD * s
        idx = self.idx
        self.theta[idx] -= self._Tgamma * (Y[:, idx].T @ s)  # theta_hat(k + 1), forward Euler
        self._theta_log[k] = self.theta[idx]
        self._s_log[k] = s
        return tau, fb

    def diagnostics(self):
        return {"theta_hat": self._theta_log.copy(), "s": self._s_log.copy()}

    def settings(self):
        return {
            "controller": self.name,
            "Lambda": self.Lambda.tolist(),
            "Kd": self.Kd.tolist(),
            "gamma": self.gamma.tolist(),
            "bodies": self.bodies,
            "aligned": self.aligned,
            "delay": self.delay,
        }
