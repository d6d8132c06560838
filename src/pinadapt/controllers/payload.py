"""The payload-mass prior of ``adaptive-residual``: one physical parameter, the mass of a point payload.

A point mass m at a known place changes the torque along the reference by m Y_p(q, qd, qdd) and the inertia by
m M_p(q), both exact in m (:func:`payload_regressor`). The nominal model's one-step error is then
y(k) ~ -B(k) Y_p(k) m with Y_p taken at the *measured* mean acceleration of the sample,
a(k) = (qd(k+1) - qd(k)) / T:  Y_p(k) ~ Y_p(q_d, qd_d, qdd_d) + M_p (a(k) - qdd_d(k)). Mapped to torque by the
cancellation gain G (G B = I) and normalized by tau_s, z(k) = -diag(1/tau_s) G(k) y(k) ~ h(k) m, a scalar RLS
(Eqs. 14-15 with one parameter and n outputs) identifies m; :class:`PayloadMassEstimator` implements it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .. import validation as val
from ..exceptions import DivergenceError
from ..model import RobotModel


def payload_regressor(model: RobotModel, reference, frame: str | None = None, offset=(0.0, 0.0, 0.0)):
    """Torque and inertia of a unit point mass along the reference: tau = Y_p m, dM = M_p m, exact in m.

    A point mass m at ``offset`` in ``frame`` adds m (1, c, c c') to the 10 inertial parameters pi of the body
    carrying it, and the joint torque is linear in them (tau = Y(q, qd, qdd) pi, Pinocchio's
    ``computeJointTorqueRegressor``). So RNEA of the model with 1 kg there, minus RNEA of the model, is the payload
    column Y_p(q, qd, qdd) [N m / kg], and likewise for the mass matrix.

    Returns
    -------
    Y_p : (N+1, n) [N m / kg] at (q_d(k), qd_d(k), qdd_d(k)); M_p : (N+1, n, n) [kg m^2 / kg] at q_d(k).
    """
    one = model.with_payload(1.0, frame, offset)
    Y_p = np.array(
        [one.rnea(q, v, a) - model.rnea(q, v, a) for q, v, a in zip(reference.q, reference.v, reference.a, strict=True)]
    )
    M_p = np.array([one.mass_matrix(q) - model.mass_matrix(q) for q in reference.q])
    return Y_p, M_p


class PayloadSample(NamedTuple):
    """What the estimator needs at sample k (per kg of payload; tau_s the regressor's torque scale [N m])."""

    Y_p: np.ndarray  #: (n,) [N m / kg] the payload's torque along the reference, fed forward
    W: np.ndarray  #: (n, n) M_p M_n^-1: a torque at the nominal inertia -> its increment at M_n + m M_p
    h_d: np.ndarray  #: (n,) Y_p / tau_s: the regressor at the reference acceleration
    h_0: np.ndarray  #: (n,) (Y_p - M_p qdd_d) / tau_s: the regressor's part independent of the measured velocity
    H_v: np.ndarray  #: (n, n) M_p / (T tau_s): the regressor's part per unit velocity change [s / rad]
    BY_p: np.ndarray  #: (2n,) B(k) Y_p(k): the payload's torque seen in the state
    B_ts: np.ndarray  #: (2n, n) B(k) diag(tau_s)
    G_s: np.ndarray  #: (n, 2n) diag(1/tau_s) G(k): the residual mapped to normalized torque


class PayloadMassEstimator:
    """Scalar RLS (Eqs. 14-15 with one parameter) of the mass m of a point payload at a known frame.

    Parameters
    ----------
    P0 : float > 0, initial variance of m_hat [kg^2] (1e3: the first residual taken at face value).
    forgetting : float in (0, 1], r.

    Attributes
    ----------
    m_hat : float, current estimate [kg]; P : float, its variance [kg^2]; samples : list of :class:`PayloadSample`
    along the reference (after :meth:`reset`).
    """

    def __init__(self, P0: float = 1.0e3, forgetting: float = 0.99):
        self.P0 = val.positive("P0_mass", P0)
        self.forgetting = val.scalar("forgetting", forgetting, low=0.0, high=1.0, low_open=True)
        self.m_hat, self.P = 0.0, self.P0
        self.samples: list[PayloadSample] = []

    def reset(self, Y_p, M_p, M_n, a_ref, period: float, B, G, tau_s) -> None:
        """Precompute the per-sample terms along a reference and go back to m_hat = 0, P = P0.

        Parameters
        ----------
        Y_p, M_p : from :func:`payload_regressor`, (N+1, n), (N+1, n, n).
        M_n : (N+1, n, n) the nominal mass matrix along the reference [kg m^2].
        a_ref : (N+1, n) the reference acceleration [rad/s^2]; period : T [s].
        B : (N+1, 2n, n) input matrices, G : (N+1, n, 2n) cancellation gains, in the controller's units.
        tau_s : (n,) torque scale of the regressor [N m].
        """
        # W = M_p M_n^-1 (M symmetric: W' = M_n^-1 M_p)
        W = np.swapaxes(np.linalg.solve(M_n, M_p), 1, 2)
        inv_ts = 1.0 / tau_s
        columns = (
            Y_p,
            W,
            Y_p * inv_ts,
            (Y_p - np.einsum("kij,kj->ki", M_p, a_ref)) * inv_ts,
            M_p * (inv_ts[None, :, None] / period),
            np.einsum("kij,kj->ki", B, Y_p),
            B * tau_s[None, None, :],
            G * inv_ts[None, :, None],
        )
        self.samples = [PayloadSample(*row) for row in zip(*(list(c) for c in columns), strict=True)]
        self.m_hat, self.P = 0.0, self.P0

    def update(self, j: int, y: np.ndarray, dv: np.ndarray) -> np.ndarray:
        """Update m_hat from the residual y(j) of the torque u_n + m_hat Y_p; return what m_hat does not explain.

        ``y`` is x(j+1) - A x(j) - B (tau(j) - u_n(j) - m_old Y_p(j)), the residual left by the payload model used
        at step j (the full residual of the nominal model is y - B Y_p(j) m_old); ``dv`` = qd(j+1) - qd(j) [rad/s].

        Raises
        ------
        DivergenceError
            (step j + 1) when the estimate is no longer finite.
        """
        s = self.samples[j]
        m_old = self.m_hat
        # h = Y_p(q_d, qd_d, a) / tau_s at the measured mean acceleration a = dv / T, (n,) per kg
        h = s.H_v.dot(dv)
        h += s.h_0
        # z = -diag(1/tau_s) G y_full ~ h m (G B = I), y_full = y - B Y_p m_old: the a-priori error z - h m_old
        e = (s.h_d - h) * m_old - s.G_s.dot(y)
        self.P = P = 1.0 / (self.forgetting / self.P + float(h.dot(h)))  # Eq. (15), one parameter
        self.m_hat = m = m_old + P * float(h.dot(e))  # Eq. (14)
        if not math.isfinite(m):
            raise DivergenceError(j + 1, f"non-finite payload mass estimate (P = {P:.3g})")
        # what m_hat does not explain: y_full + B Y m = y - B Y_p m_old + B diag(tau_s) h m
        return s.B_ts.dot(h * m) + y - s.BY_p * m_old


__all__ = ["PayloadMassEstimator", "PayloadSample", "payload_regressor"]
