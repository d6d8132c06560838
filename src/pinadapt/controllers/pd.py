"""PD computed-torque control, the paper's baseline (its reference [15]).

tau = D(q) (qdd_d + Kv (qd_d - qd) + Kp (q_d - q)) + h(q, qd), with the *nominal* D and h (RNEA of the nominal model).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .. import validation as val
from ..model import RobotModel
from .base import Controller


class PDComputedTorque(Controller):
    """Computed torque with PD feedback of the position and velocity errors.

    Parameters
    ----------
    model : RobotModel, the nominal model.
    Kp : float or (n,), position gain [1/s^2] (paper: 100).
    Kv : float or (n,), velocity gain [1/s] (paper: 20).
    """

    name = "pd"

    def __init__(self, model: RobotModel, Kp=100.0, Kv=20.0):
        super().__init__(model)
        n = self.n
        self.Kp = np.full(n, val.positive("Kp", Kp)) if np.ndim(Kp) == 0 else val.vector("Kp", Kp, n)
        self.Kv = np.full(n, val.positive("Kv", Kv)) if np.ndim(Kv) == 0 else val.vector("Kv", Kv, n)
        if np.any(self.Kp <= 0) or np.any(self.Kv <= 0):
            raise val.InvalidParameterError("Kp/Kv", (Kp, Kv), "gains must be > 0")

    def reset(self, reference) -> None:
        # No nominal torques along the reference needed: the computed torque is evaluated at the measured state.
        self.reference = reference
        self.period = reference.period
        self._same_space = self.model.nq == self.model.nv
        self._m, self._d = self.model.model, self.model.data

    def compute(self, k, q, v):
        ref = self.reference
        if self._same_space:
            e = ref.q[k] - q  # e = q_d - q [rad] (exactly -(q - q_d))
        else:
            e = -self.model.difference(ref.q[k], q)
        de = ref.v[k] - v  # de = qd_d - qd [rad/s]
        tau_ff = pin.rnea(self._m, self._d, q, v, ref.a[k]).copy()  # D(q) qdd_d + h(q, qd) [N m]
        # (n, n): Pinocchio's C++ CRBA fills the upper triangle; its Python ``crba`` returns the whole matrix, the
        # lower triangle mirrored from the upper one (checked in tests/test_pd.py)
        D = pin.crba(self._m, self._d, q)
        tau_fb = D.dot(self.Kv * de + self.Kp * e)  # (the method: a third of @'s call cost here, the same gemv)
        return tau_ff, tau_fb

    def settings(self) -> dict:
        return {"controller": self.name, "Kp": self.Kp.tolist(), "Kv": self.Kv.tolist()}
