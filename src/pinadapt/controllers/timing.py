"""Time alignment for delayed loops: which instant a measurement describes, and the state it implies now.

With a loop delay of D whole periods, ``compute(k, q, v)`` receives the state measured at step k - D (the history
before the start is the initial state). A controller that compares that state with the reference at k makes an
error of about D T max|qd_d| by itself (0.18 deg per period at 1 ms on the paper's motion). A *time-aligned*
controller instead:

- compares the measurement with the reference of the instant it describes, j = max(k - D, 0):
  e(j) = q(j) (-) q_d(j), de(j) = v(j) - v_d(j);
- evaluates its model at the *reference-shifted* state, the reference at k carrying the last measured deviation,
  q_hat(k) = q_d(k) (+) e(j), v_hat(k) = v_d(k) + de(j) (a zeroth-order prediction of the deviation);
- pairs observed motion with the torques applied during it (``TorqueHistory``).

With D = 0 every function here returns its inputs themselves, so an aligned controller with no delay is its plain
form bit for bit.
"""

from __future__ import annotations

import numpy as np

from .. import validation as val
from ..exceptions import InvalidParameterError


def check_delay(delay) -> int:
    """The loop delay D [whole periods] as an int >= 0 (``InvalidParameterError`` otherwise)."""
    if isinstance(delay, float) and not delay.is_integer():
        raise InvalidParameterError("delay", delay, f"must be a whole number of periods >= 0, got {delay!r}")
    return val.integer("delay", delay, low=0)


def check_delay_fits(delay: int, steps: int) -> None:
    """Refuse a delay of at least the run's length (no measurement would ever reach the controller)."""
    if delay >= steps:
        raise InvalidParameterError(
            "delay", delay, f"is longer than the run ({steps} periods): must be < {steps} periods"
        )


def aligned_deviation(model, reference, k: int, delay: int, q: np.ndarray, v: np.ndarray):
    """The measured deviation at the instant it describes and the reference-shifted state at k.

    Parameters
    ----------
    model : RobotModel (for the configuration-space difference and integration).
    reference : Reference; k : current step; delay : D >= 0.
    q, v : the measurement received at step k (it describes step j = max(k - D, 0)).

    Returns
    -------
    j : int, the step the measurement describes.
    e, de : (nv,) q (-) q_d(j) [rad], v - v_d(j) [rad/s].
    q_hat, v_hat : the state at k implied by that deviation (q and v themselves when D = 0).
    """
    j = k - delay if k >= delay else 0
    same = model.nq == model.nv
    e = q - reference.q[j] if same else model.difference(reference.q[j], q)
    de = v - reference.v[j]
    if delay == 0:
        return j, e, de, q, v
    q_hat = reference.q[k] + e if same else model.integrate(reference.q[k], e)
    return j, e, de, q_hat, reference.v[k] + de


class TorqueHistory:
    """The torques applied at every step of a run, to pair a measurement with the torque applied then.

    ``push(k, tau)`` records the torque applied at step k; ``at(j)`` returns it (zeros before the start).
    """

    def __init__(self, steps: int, n: int):
        self._tau = np.zeros((steps + 1, n))
        self._zero = np.zeros(n)

    def push(self, k: int, tau: np.ndarray) -> None:
        self._tau[k] = tau

    def at(self, j: int) -> np.ndarray:
        return self._tau[j] if j >= 0 else self._zero
