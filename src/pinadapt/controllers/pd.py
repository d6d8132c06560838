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
        n, nq = self.n, self.model.nq
        self._same_space = nq == n
        self._m, self._d = self.model.model, self.model.data
        self._a = reference.a
        # [q_d | qd_d] (N+1, 2n) and [Kp; Kv] (2n,) to form [Kp e; Kv de] with two calls, into e (2n,)
        self._xd: np.ndarray | None = np.hstack((reference.q, reference.v)) if self._same_space else None
        self._gains = np.concatenate((self.Kp, self.Kv))
        self._e = np.empty(2 * n)
        self._ep, self._ev, self._w = self._e[:n], self._e[n:], np.empty(n)
        self._nq = nq

    def compute(self, k, q, v):
        tau_ff, tau_fb = np.empty(self.n), np.empty(self.n)
        self.compute_into(k, np.concatenate((q, v)), tau_ff, tau_fb)
        return tau_ff, tau_fb

    def compute_into(self, k, x, ff_out, fb_out) -> None:
        nq = self._nq
        q, v = x[:nq], x[nq:]
        if self._xd is not None:  # q is a vector
            e = np.subtract(self._xd[k], x, out=self._e)  # [e; de] = [q_d - q; qd_d - qd] [rad, rad/s]
            np.multiply(e, self._gains, out=e)  # [Kp e; Kv de]
            w = np.add(self._ev, self._ep, out=self._w)  # Kv de + Kp e (the sum is commutative, bit for bit)
        else:
            ref = self.reference
            assert ref is not None  # compute_into() runs after reset()
            e = -self.model.difference(ref.q[k], q)  # e = q_d (-) q
            w = self.Kv * (ref.v[k] - v) + self.Kp * e
        ff_out[...] = pin.rnea(self._m, self._d, q, v, self._a[k])  # D(q) qdd_d + h(q, qd) [N m]
        # (n, n): Pinocchio's C++ CRBA fills the upper triangle; its Python ``crba`` returns a new matrix, the lower
        # triangle mirrored from the upper one (checked in tests/test_pd.py)
        pin.crba(self._m, self._d, q).dot(w, out=fb_out)  # D (Kv de + Kp e): the method, a third of @'s call cost

    def settings(self) -> dict:
        return {"controller": self.name, "Kp": self.Kp.tolist(), "Kv": self.Kv.tolist()}
