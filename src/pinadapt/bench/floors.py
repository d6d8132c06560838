"""The floors: the bare calls a control step or a plant period cannot avoid, timed beside the figures."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin

from ..runs import Setup


def floor_functions(setup: Setup, seed: int = 0) -> dict[str, Callable[[], object]]:
    """The bare calls of one step, each a closure over realistic arguments (a mid-run reference sample).

    ``rnea``, ``aba``: one Pinocchio call; ``pd``: RNEA and CRBA, the calls of the PD step's two torques (the
    feed-forward RNEA(q, v, qdd_d) and the feedback D(q) w); ``rk4``: the four ABA of an RK4 period;
    ``linearize``: RNEA and ``computeABADerivatives``; ``rls``: Eqs. (14)-(15) as numpy expressions; ``gain``:
    Eq. (23) and Eq. (22); ``adaptive``: ``rls`` then ``gain``; ``feedback``: dx and -K dx (the analytic
    controllers' step); ``residual``: the adaptive-residual step (residual, its RLS update, -K x and the cancelling
    n x n solve).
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
    aba, rnea, crba = pin.aba, pin.rnea, pin.crba

    def f_rnea():
        return rnea(model, data, q, v, a)

    def f_aba():
        return aba(model, data, q, v, tau)

    def f_pd():
        rnea(model, data, q, v, a)
        return crba(model, data, q)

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
        "pd": f_pd,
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
    "pd": "pd",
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


def bare_pd_loop(setup: Setup) -> Callable[[], np.ndarray]:
    """The barest Python form of ``setup``'s PD closed loop: ``run() -> X`` (N + 1, 2n), the states [q | v].

    Per period only the floor's Pinocchio calls (RNEA and CRBA of the PD step, the four ABA of the plant's RK4
    period) and the arithmetic between them: [Kp e; Kv de] = [Kp; Kv] ([q_d; v_d] - [q; v]) and w = Kv de + Kp e
    (three numpy calls), tau = RNEA(q, v, qdd_d) + D(q) w (two), and the plant's stacked RK4 kernel
    (:func:`pinadapt.plant.stacked_rk4`) with tau held, into the row of the next state. No records of the
    torques or the errors, no checks, no clipping (the run must not saturate), no timing: what a Python loop
    cannot do without. Its states are :func:`pinadapt.simulate`'s bit for bit (tests/test_bench.py).
    """
    from ..controllers.pd import PDComputedTorque
    from ..plant import stacked_rk4

    ctrl, plant, ref = setup.controller, setup.plant, setup.reference
    if not isinstance(ctrl, PDComputedTorque) or ctrl.model.nq != ctrl.n or plant.substeps != 1:
        raise ValueError("the bare loop is the PD on an arm whose q is a vector, one RK4 step per period")
    nominal, true = ctrl.model.model, plant.robot.model
    nd, td = nominal.createData(), true.createData()
    n, N = ctrl.n, ref.steps
    rk4 = stacked_rk4(true, td, ref.period, 1)
    Xd, acc = np.hstack((ref.q, ref.v)), ref.a
    gains = np.concatenate((ctrl.Kp, ctrl.Kv))
    e, w, fb, tau = np.empty(2 * n), np.empty(n), np.empty(n), np.empty(n)
    ep, ev = e[:n], e[n:]
    x0 = np.concatenate((ref.q[0], ref.v[0]))

    def run() -> np.ndarray:
        X = np.empty((N + 1, 2 * n))
        X[0] = x0
        rnea, crba, add, sub, mul = pin.rnea, pin.crba, np.add, np.subtract, np.multiply
        x = X[0]
        for k in range(N):
            q, v = x[:n], x[n:]
            sub(Xd[k], x, out=e)
            mul(e, gains, out=e)
            add(ev, ep, out=w)
            crba(nominal, nd, q).dot(w, out=fb)
            add(rnea(nominal, nd, q, v, acc[k]), fb, out=tau)
            x = rk4(x, tau, X[k + 1])
        return X

    return run
