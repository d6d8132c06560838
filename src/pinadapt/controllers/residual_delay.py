"""What ``adaptive-residual`` adds for a loop with a delay of D >= 1 periods: the history it needs, the
time-aligned residual and the prediction over the delay through the committed torques with the identified model.

At step k the controller receives the state of instant j = max(k - D, 0) and has already committed (and been told,
through ``observe``) the torques tau(j), ..., tau(k - 1) applied while that measurement was on its way. With the
nominal model's A(i), B(i), u_n(i) along the reference and the identified residual c + dB tau / tau_s:

- **time-aligned identification**: the residual of the period the new measurement completes, j - 1,

      y(j - 1) = x(j) - A(j-1) x(j-1) - B(j-1) (tau(j-1) - u_n(j-1)),    phi(j - 1) = [1; tau(j-1) / tau_s],

  with x(i) the deviation from the reference *at i* and tau(j - 1) the torque really applied then (clipped);
- **prediction** over the delay, through the committed torques and the *identified* model:

      x_hat(i + 1) = A(i) x_hat(i) + B(i) (tau(i) - u_n(i)) + c + dB tau(i) / tau_s,   i = j, ..., k - 1,

  from x_hat(j) = x(j); the control law of step k then acts on x_hat(k). Predicting with the nominal model alone
  (c = 0, dB = 0) leaves the payload's effect over D periods out of x_hat and saturates the torque for hundreds of
  steps (measured 144 and 189 saturated steps at 5 ms with D = 1 and 2, against 0 and 1).
"""

from __future__ import annotations

import numpy as np


class DelayCompensation:
    """Measurement and torque history of a delayed loop, the aligned residual and the prediction.

    Parameters
    ----------
    delay : D >= 1 [periods]; steps : N, the run's length; A, B : (N+1, 2n, 2n), (N+1, 2n, n) the nominal model
    along the reference (controller units); u_n : (N+1, n) [N m]; inv_tau_s : (n,) 1 / tau_s [1 / (N m)];
    inputs : m, the residual model's torque inputs (n with the B correction, 0 for a bias alone).
    """

    def __init__(self, delay: int, steps: int, A: np.ndarray, B: np.ndarray, u_n: np.ndarray, inv_tau_s, inputs: int):
        self.delay = delay
        N1, p, n = B.shape
        self._x = np.zeros((steps + 1, p))  # x(i), deviation of instant i from the reference at i
        self._tau = np.zeros((steps + 1, n))  # tau(i), applied
        self._phi = np.ones((steps + 1, 1 + n))  # [1; tau(i) / tau_s]
        self._d = 1 + inputs  # the regressor's length: [1; tau / tau_s] or [1]
        self._inv_tau_s = np.asarray(inv_tau_s, dtype=float)
        self._xz = np.zeros(2 * p + n)  # [x(j); x(j-1); du(j-1)]
        # [A(i) B(i)] and B(i) u_n(i), for the prediction x(i+1) = [A B] [x; tau] - B u_n + Theta' phi
        self._AB = list(np.concatenate((A, B), axis=2))
        self._Bu = list(np.einsum("kij,kj->ki", B, u_n))
        self._u_n = u_n
        self._xt = np.zeros(p + n)
        self.last_j = -1

    def instant(self, k: int) -> int:
        """j = max(k - D, 0): the instant the measurement received at step k describes."""
        return k - self.delay if k >= self.delay else 0

    def record(self, k: int, tau: np.ndarray) -> None:
        """The torque applied at step k (``observe``)."""
        self._tau[k] = tau
        np.multiply(tau, self._inv_tau_s, out=self._phi[k, 1:])

    def new_measurement(self, j: int, x: np.ndarray, IAB_prev: np.ndarray | None):
        """Store x(j); the aligned residual y(j-1) and its regressor phi(j-1), or None when j = 0 or not new.

        ``IAB_prev``: [I -A(j-1) -B(j-1)] (2n, 5n), or None for j = 0.
        """
        if j == self.last_j:
            return None
        self.last_j = j
        self._x[j] = x
        if j == 0 or IAB_prev is None:
            return None
        p = len(x)
        xz = self._xz
        xz[:p] = x
        xz[p : 2 * p] = self._x[j - 1]
        np.subtract(self._tau[j - 1], self._u_n[j - 1], out=xz[2 * p :])
        return IAB_prev.dot(xz), self._phi[j - 1, : self._d]

    def predict(self, j: int, k: int, Theta_T: np.ndarray) -> np.ndarray:
        """x_hat(k) from x(j) through tau(j), ..., tau(k-1) with the identified residual ``Theta_T`` = [c dB]."""
        p = self._x.shape[1]
        xt = self._xt
        x = self._x[j]
        for i in range(j, k):
            xt[:p] = x
            xt[p:] = self._tau[i]
            x = self._AB[i].dot(xt)
            x -= self._Bu[i]
            x += Theta_T.dot(self._phi[i, : self._d])
        return x.copy() if k == j else x
