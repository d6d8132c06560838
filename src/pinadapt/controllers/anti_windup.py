"""Anti-windup of ``adaptive-residual``'s LQ feedback: a realizable reference that returns to the reference.

The LQ of ``adaptive-residual`` is stiff (near deadbeat at T = 1 ms: a 0.4 deg error asks for ~1000 N m). While
the torque is clipped its command keeps asking for what the actuator cannot give, and once the torque is feasible
again it drives the error back at the limit, builds up a velocity error the limit cannot brake in time and
overshoots (measured with the PUMA 560's friction and armature at 1 ms: 0.41 deg of lag out of the infeasible
window, then about 70 more saturated steps and an overshoot of 0.11 deg).

The remedy is the conditioning technique (Hanus, Kinnaert & Henrotte 1987, "Conditioning technique, a general
anti-windup and bumpless transfer method", Automatica 23(6)): the feedback acts on the deviation from a
*realizable* reference x_ref + s, where the offset s (2n, controller units, s = 0 until a torque is clipped) is
moved, after each clipped step, to where the command would have been the applied torque, and otherwise returns to
the reference smoothly. With the command at step k split into the feedback and the rest,

    tau_cmd(k) = r(k) + du_fb(k),   du_fb(k) = -K(k) (x(k) - s(k)),   r(k) = u_n(k) + du_c(k),

and the applied (clipped) torque tau(k), the fraction of the feedback that fits is

    gamma = min over clipped joints j of clip((tau_j(k) - r_j(k)) / du_fb_j(k), 0, 1)

(gamma = 1 on a joint whose feedback points back into the limits: nothing to give up), and the offset is moved
toward the state along the error, so that the LQ's deviation is the one scaled by gamma:

    s'(k) = s(k) + (1 - gamma) (x(k) - s(k)),      x(k) - s'(k) = gamma (x(k) - s(k)).

Between steps the offset returns to 0 as a second-order system per joint, with two time constants: the
velocity's, tau_v (``brake_time``, default 5 ms), and the position's, tau_q (``return_time``, default 50 ms):

    [s_q; s_v](k + 1) = Phi [s_q; s_v](k),    Phi = expm(T [[0, 1], [-w_q w_v, -(w_q + w_v)]]),
    w_q = 1 / tau_q,  w_v = 1 / tau_v,

the exact ZOH of s_q'' = -w_q w_v s_q - (w_q + w_v) s_q': the realizable reference's velocity is its position's
derivative (the LQ is asked to follow a dynamically consistent motion). The two time constants say what the
study measured: out of the infeasible window the arm lags *and* falls further behind, so the velocity offset the
reference inherits must die fast (an offset velocity s_v left to the slow pole drifts the position by about
s_v tau_q more, measured +0.1 deg with one time constant of 50 ms), while the position returns an order of
magnitude slower, so that the return needs a small fraction of the torque (the stiff LQ asked to remove 0.4 deg
at once is what saturated). The defaults are that physical reasoning, not a fit; the study's sensitivity table
shows what other values do. Without clipping s stays 0 and the controller is the one without anti-windup, bit
for bit.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..blas import scipy_linalg

#: Default time constants of the realizable reference's return [s]: its position's and its velocity's.
RETURN_TIME, BRAKE_TIME = 0.05, 0.005


def return_matrix(period: float, return_time: float = RETURN_TIME, brake_time: float = BRAKE_TIME) -> np.ndarray:
    """Phi (2, 2): the ZOH over ``period`` [s] of s_q'' = -w_q w_v s_q - (w_q + w_v) s_q', the overdamped return
    with poles -w_q = -1 / ``return_time`` and -w_v = -1 / ``brake_time`` [s] (critically damped when equal).

    Computed once per (period, return_time, brake_time) and returned read-only (a re-plan builds a new
    :class:`RealizableReference` without a new ``expm``)."""
    return _return_matrix(float(period), float(return_time), float(brake_time))


@lru_cache(maxsize=16)
def _return_matrix(period: float, return_time: float, brake_time: float) -> np.ndarray:
    wq, wv = 1.0 / return_time, 1.0 / brake_time
    # scipy on first use (its BLAS threads capped): importing the controllers must not load it
    Phi = scipy_linalg().expm(period * np.array([[0.0, 1.0], [-wq * wv, -(wq + wv)]]))
    Phi.setflags(write=False)
    return Phi


class RealizableReference:
    """The offset s of the realizable reference and its update from the applied torque.

    Parameters
    ----------
    n : joints; period : T [s]; return_time, brake_time : tau_q, tau_v [s] > 0.
    """

    def __init__(self, n: int, period: float, return_time: float = RETURN_TIME, brake_time: float = BRAKE_TIME):
        self.n = n
        self.Phi = return_matrix(period, return_time, brake_time)
        self.offset = np.zeros(2 * n)  # s, controller units
        self.active = False  # s = 0 exactly until the first clipped step
        self.clipped_steps = 0
        self._e = np.zeros(2 * n)
        self._fb = np.zeros(n)
        self._cmd = np.zeros(n)
        self._minus_K = np.zeros((n, 2 * n))

    def deviation(self, x: np.ndarray) -> np.ndarray:
        """x - s (x itself, the same array, while s has never moved)."""
        if not self.active:
            return x
        return x - self.offset

    def record(self, e: np.ndarray, minus_K: np.ndarray, du_fb: np.ndarray, u: np.ndarray, du: np.ndarray) -> None:
        """The step's deviation e = x - s, its gain -K (n, 2n), feedback du_fb = -K e and command u + du (n,)
        [N m], summed as the loop sums them (so that an unclipped torque equals it exactly)."""
        self._e[:] = e
        self._minus_K = minus_K
        self._fb[:] = du_fb
        np.add(u, du, out=self._cmd)

    def update(self, tau: np.ndarray) -> None:
        """After the step: condition s on the applied torque ``tau`` (n,) [N m], then let it return one period."""
        cmd = self._cmd
        clipped = np.flatnonzero(tau != cmd)
        if len(clipped):
            gamma = self._fractions(tau, clipped)
            n, e = self.n, self._e
            self.offset[:n] += (1.0 - gamma) * e[:n]  # s' = s + (1 - gamma_j) (x - s), joint by joint
            self.offset[n:] += (1.0 - gamma) * e[n:]
            self.active = True
            self.clipped_steps += 1
        if self.active:
            n, s, P = self.n, self.offset, self.Phi
            sq, sv = s[:n].copy(), s[n:].copy()
            s[:n] = P[0, 0] * sq + P[0, 1] * sv
            s[n:] = P[1, 0] * sq + P[1, 1] * sv

    def _fractions(self, tau: np.ndarray, C: np.ndarray) -> np.ndarray:
        """gamma (n,): 1 on the joints not clipped; on the clipped ones C, the fractions of their own deviation
        that make the command the applied torque there, clipped to [0, 1] (see the module's docstring)."""
        n, e = self.n, self._e
        f = self._minus_K[:, :n] * e[:n] + self._minus_K[:, n:] * e[n:]  # f[:, i]: the feedback of joint i's error
        gamma = np.ones(n)
        # sum_(i in C) f[j, i] gamma_i = tau_j - (cmd_j - du_fb_j) - sum_(i not in C) f[j, i],  j in C
        b = tau[C] - self._cmd[C] + f[C][:, C].sum(axis=1)
        try:
            g = np.linalg.solve(f[np.ix_(C, C)], b)
        except np.linalg.LinAlgError:  # a clipped joint with no deviation of its own: give up all of them
            g = np.zeros(len(C))
        gamma[C] = np.clip(np.nan_to_num(g, nan=0.0), 0.0, 1.0)
        return gamma


class ObservedLimits:
    """The actuator's torque limits as the applied torques reveal them, and the realizable part of a torque.

    The controller does not see the plant; what it learns of the limits is what ``observe`` reports: where the
    applied torque of joint j differs from the command, the applied one is the limit on that side. Until then a
    side's limit is unknown (infinite) and :meth:`clip` returns its argument unchanged (the same array).

    ``adaptive-residual`` evaluates its identified residual c + dB tau / tau_s at the realizable part of the
    torque it is about to command: the model is affine in the torque and identified from applied (hence
    realizable) torques only, so evaluating it at an unclipped command of thousands of N m extrapolates dB far
    beyond its data, and the cancellation of that extrapolation raises the command further (measured on the PUMA
    with 1.3-1.5 x its friction at 5 ms: cancelling torques of 100 N m growing to 10^4-10^5 N m within 20 steps).
    """

    def __init__(self, n: int):
        self.low = np.full(n, -np.inf)  # [N m]
        self.high = np.full(n, np.inf)
        self.known = False  # False until a torque was clipped
        self._cmd = np.zeros(n)

    def record(self, u: np.ndarray, du: np.ndarray) -> None:
        """The command u + du (n,) [N m] of the step, summed as the loop sums it."""
        np.add(u, du, out=self._cmd)

    def update(self, tau: np.ndarray) -> None:
        """After the step: the applied torque ``tau`` (n,) [N m]; a clipped joint's applied torque is its limit."""
        cmd = self._cmd
        if not (tau != cmd).any():
            return
        above, below = tau < cmd, tau > cmd
        self.high[above] = tau[above]
        self.low[below] = tau[below]
        self.known = True

    def clip(self, u: np.ndarray) -> np.ndarray:
        """u (n,) [N m] clipped to the limits known so far (u itself while none is)."""
        return np.clip(u, self.low, self.high) if self.known else u


__all__ = ["BRAKE_TIME", "RETURN_TIME", "ObservedLimits", "RealizableReference", "return_matrix"]
