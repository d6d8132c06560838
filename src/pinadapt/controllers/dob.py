"""``dob``: computed torque with a disturbance observer, the industrial answer to an unknown payload.

The nominal model D_n, h_n is wrong by an unknown payload and inertia errors; whatever it gets wrong is lumped into
a torque disturbance w acting on the nominal model,

    D_n(q) qdd + h_n(q, qd) = tau + w,

and the control law cancels an estimate w_hat of it:

    tau = D_n(q) (a_d + Kv de + Kp e) + h_n(q, qd) - w_hat,    e = q_d (-) q, de = qd_d - qd,

so that, where w_hat = w, the nominal model's computed torque meets the true plant (the loop of
:class:`~pinadapt.controllers.pd.PDComputedTorque` with the disturbance removed). The observer compares the motion
measured over one period with the torque applied during it: with the torque held over [(j - 1) T, j T) and the mean
acceleration (v(j) - v(j - 1)) / T,

    w_obs(j) = D_n(q(j - 1)) (v(j) - v(j - 1)) / T + h_n(q(j - 1), v(j - 1)) - tau(j - 1),

and w_hat is its first-order low pass with cutoff omega_c [rad/s] (an exact discretisation of 1 / (1 + s / omega_c)
for a sampled input): w_hat(j) = w_hat(j - 1) + alpha (w_obs(j) - w_hat(j - 1)), alpha = 1 - exp(-omega_c T).
w_hat(0) = 0.

Plain form: the latest two measurements are paired with the latest applied torque, whatever the loop's delay.
``aligned=True`` with ``delay=D`` (:mod:`pinadapt.controllers.timing`): the measurement received at k describes
j = k - D; the observer pairs it with the torque applied at j - 1, the errors e, de are those of instant j, and D_n,
h_n are evaluated at the reference-shifted state. With D = 0 the two forms are the same computation.

Gains (Kp [1/s^2], Kv [1/s], cutoff [rad/s]) default per sampling period to :data:`DEFAULT_GAINS`, from
``scripts/tune_peers.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from .. import validation as val
from ..model import RobotModel
from .base import Controller
from .slotine_li import default_gains, gain
from .timing import TorqueHistory, aligned_deviation, check_delay, check_delay_fits

#: Tuned defaults per sampling period [s] and form (``scripts/tune_peers.py --controller dob``).
DEFAULT_GAINS: dict[float, dict[str, dict[str, float]]] = {
    1e-3: {
        "plain": {"Kp": 800.0, "Kv": 80.0, "cutoff": 1000.0},
        "aligned": {"Kp": 800.0, "Kv": 80.0, "cutoff": 1000.0},
    },
    5e-3: {"plain": {"Kp": 200.0, "Kv": 80.0, "cutoff": 50.0}, "aligned": {"Kp": 400.0, "Kv": 80.0, "cutoff": 1000.0}},
    1e-2: {"plain": {"Kp": 200.0, "Kv": 20.0, "cutoff": 50.0}, "aligned": {"Kp": 100.0, "Kv": 40.0, "cutoff": 1000.0}},
}


class DisturbanceObserver(Controller):
    """Computed torque on the nominal model plus a first-order disturbance observer.

    Diagnostics: ``w_hat`` (N, n) [N m], the disturbance estimate used at each step.

    Parameters
    ----------
    model : RobotModel, the nominal model.
    Kp : float or (n,), position gain [1/s^2]; Kv : float or (n,), velocity gain [1/s] (defaults: tuned).
    cutoff : float > 0, the observer's bandwidth omega_c [rad/s] (default: tuned).
    aligned : time-aligned form for a delayed loop; delay : D [periods] it assumes.
    """

    name = "dob"

    def __init__(self, model: RobotModel, *, Kp=None, Kv=None, cutoff=None, aligned: bool = False, delay: int = 0):
        super().__init__(model)
        self.aligned = bool(aligned)
        self.delay = check_delay(delay)
        self._given = {"Kp": Kp, "Kv": Kv, "cutoff": cutoff}
        for key, x in self._given.items():
            if x is not None:
                gain(key, x, self.n)

    def reset(self, reference) -> None:
        self.reference = reference
        self.period = T = reference.period
        self._D = self.delay if self.aligned else 0
        check_delay_fits(self._D, reference.steps)
        g = default_gains(T, DEFAULT_GAINS, self.aligned)
        g.update({k: x for k, x in self._given.items() if x is not None})
        n = self.n
        self.Kp, self.Kv = gain("Kp", g["Kp"], n), gain("Kv", g["Kv"], n)
        self.cutoff = val.positive("cutoff", g["cutoff"])
        self.alpha = -math.expm1(-self.cutoff * T)
        self._m, self._d = self.model.model, self.model.data
        self._lower = np.tril_indices(n, -1)
        self.w_hat = np.zeros(n)
        self._prev: tuple[np.ndarray, np.ndarray] | None = None  # (q, v) of the previous measured instant
        self._prev_j = -1
        self._hist = TorqueHistory(reference.steps, n)
        self._last = np.zeros(n)  # the torque applied at the previous step (plain form)
        self._log = np.full((reference.steps, n), np.nan)

    def observe(self, k, tau):
        self._hist.push(k, tau)
        self._last = tau

    def _mass(self, q):
        D = pin.crba(self._m, self._d, q)
        D[self._lower] = D.T[self._lower]
        return D

    def compute(self, k, q, v):
        ref = self.reference
        j, e, de, qh, vh = aligned_deviation(self.model, ref, k, self._D, q, v)
        if k > 0 and (self._D == 0 or j > self._prev_j):
            q0, v0 = self._prev
            tau0 = self._last if self._D == 0 else self._hist.at(j - 1)
            # the observed mismatch over the previous period: D_n (mean acceleration) + h_n - tau
            w_obs = pin.rnea(self._m, self._d, q0, v0, (v - v0) / self.period) - tau0
            self.w_hat += self.alpha * (w_obs - self.w_hat)
        self._prev, self._prev_j = (np.array(q, copy=True), np.array(v, copy=True)), j
        ff = pin.rnea(self._m, self._d, qh, vh, ref.a[k]).copy()  # D_n a_d + h_n [N m]
        fb = self._mass(qh) @ (-(self.Kv * de) - self.Kp * e) - self.w_hat
        self._log[k] = self.w_hat
        return ff, fb

    def diagnostics(self):
        return {"w_hat": self._log.copy()}

    def settings(self):
        return {
            "controller": self.name,
            "Kp": self.Kp.tolist(),
            "Kv": self.Kv.tolist(),
            "cutoff": self.cutoff,
            "aligned": self.aligned,
            "delay": self.delay,
        }
