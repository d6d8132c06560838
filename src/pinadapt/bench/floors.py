"""The floors: the bare calls a control step or a plant period cannot avoid, timed beside the figures."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin

from ..runs import Setup


def floor_functions(setup: Setup, seed: int = 0) -> dict[str, Callable[[], object]]:
    """The bare calls of one step, each a closure over realistic arguments (a mid-run reference sample).

    ``rnea``, ``aba``: one Pinocchio call; ``rk4``: the four ABA of an RK4 period; ``linearize``: RNEA and
    ``computeABADerivatives``; ``rls``: Eqs. (14)-(15) as numpy expressions; ``gain``: Eq. (23) and Eq. (22);
    ``adaptive``: ``rls`` then ``gain``; ``feedback``: dx and -K dx (the analytic controllers' step);
    ``residual``: the adaptive-residual step (residual, its RLS update, -K x and the cancelling n x n solve).
    """
    robot = setup.nominal
    model, data = robot.model, robot.model.createData()
    ref = setup.reference
    k = len(ref.t) // 2
    q, v, a = ref.q[k].copy(), ref.v[k].copy(), ref.a[k].copy()
    tau = pin.rnea(model, data, q, v, a).copy()
    n = robot.nv
    rng = np.random.default_rng(seed)
    # RLS state: Theta (3n, 2n), P (3n, 3n) SPD, regressor phi (3n,), measured y (2n,); forgetting r.
    Theta = np.vstack((0.5 * np.eye(2 * n), np.hstack((np.zeros((n, n)), np.eye(n)))))
    G = rng.normal(size=(3 * n, 3 * n))
    P = 10.0 * np.eye(3 * n) + G @ G.T
    phi, y, r = rng.normal(size=3 * n), rng.normal(size=2 * n), 0.95
    # Gain: A (2n, 2n), B (2n, n), Q = 0.1 I, R = 1e-6 I, x (2n,).
    A = Theta[: 2 * n].T.copy()
    B = Theta[2 * n :].T.copy()
    Q, R, x = 0.1 * np.eye(2 * n), 1e-6 * np.eye(n), rng.normal(size=2 * n)
    K = rng.normal(size=(n, 2 * n))
    qd, vd = ref.q[k], ref.v[k]
    aba, rnea = pin.aba, pin.rnea

    def f_rnea():
        return rnea(model, data, q, v, a)

    def f_aba():
        return aba(model, data, q, v, tau)

    def f_rk4():
        aba(model, data, q, v, tau)
        aba(model, data, q, v, tau)
        aba(model, data, q, v, tau)
        return aba(model, data, q, v, tau)

    def f_linearize():
        rnea(model, data, q, v, a)
        return pin.computeABADerivatives(model, data, q, v, tau)

    def f_rls():
        Pphi = P @ phi
        g = Pphi / (phi @ Pphi + r)
        err = Theta.T @ phi - y
        return Theta - np.outer(g, err), (P - np.outer(g, Pphi)) / r  # Eqs. (14), (15)

    def f_gain():
        QB = Q @ B
        return -np.linalg.solve(R + B.T @ QB, QB.T @ A) @ x  # Eqs. (23), (22)

    def f_adaptive():
        f_rls()
        return f_gain()

    def f_feedback():
        return -K @ np.concatenate((q - qd, v - vd))

    # adaptive-residual (B correction): residual RLS on phi = [1; tau / tau_s] (n + 1,) with 2n outputs, TV-LQ
    # feedback and the cancelling input du_c = -(B_e' P B_e)^-1 B_e' P c_e, all from precomputed A, B, K, P(k+1);
    # Eqs. (14)-(15) as the numpy expressions of ``rls``.
    m = n + 1
    Theta_r = 1e-3 * rng.normal(size=(m, 2 * n))  # [c'; dB']
    P_r, P_out = np.eye(m), np.empty((m, m))
    phi_r = rng.normal(size=m)
    P_next = np.eye(2 * n) + 0.1 * (G[: 2 * n, : 2 * n] @ G[: 2 * n, : 2 * n].T)
    IAB = np.hstack((np.eye(2 * n), -A, -B))  # residual y = [I -A -B] [x; x_prev; du_prev]
    xz = rng.normal(size=5 * n)
    PhiA = np.vstack((np.zeros(n + 1), np.hstack((np.diag(1.0 / (np.abs(tau) + 1.0)), np.zeros((n, 1))))))
    PhiA[:, n] = phi_r  # (m, n + 1): [B_e, c_e] = Theta' PhiA + [B, 0]
    B0 = np.hstack((B, np.zeros((2 * n, 1))))

    def f_residual():
        y = IAB @ xz
        Pphi = P_r @ phi_r
        g = Pphi / (phi_r @ Pphi + r)
        Theta_n = Theta_r - np.outer(g, Theta_r.T @ phi_r - y)  # Eq. (14)
        np.divide(P_r - np.outer(g, Pphi), r, out=P_out)  # Eq. (15)
        du_fb = -K @ x  # Eq. (17)
        E = Theta_n.T @ PhiA + B0
        M = E.T @ (P_next @ E)
        return du_fb - np.linalg.solve(M[:n, :n], M[:n, n])

    return {
        "rnea": f_rnea,
        "aba": f_aba,
        "rk4": f_rk4,
        "linearize": f_linearize,
        "rls": f_rls,
        "gain": f_gain,
        "adaptive": f_adaptive,
        "feedback": f_feedback,
        "residual": f_residual,
    }


#: Which floor a controller's step and reset are measured against (per sample for the reset).
STEP_FLOOR = {
    "pd": "rnea",
    "adaptive": "adaptive",
    "onestep-analytic": "feedback",
    "tvlqr-analytic": "feedback",
    "adaptive-residual": "residual",
}
RESET_FLOOR = {
    "adaptive": "rnea",
    "onestep-analytic": "linearize",
    "tvlqr-analytic": "linearize",
    "adaptive-residual": "linearize",
}
