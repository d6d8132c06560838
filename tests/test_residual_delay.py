"""Tests of ``pinadapt.controllers.residual_delay``: the delayed loop's history, aligned residual and prediction.

Oracle: a synthetic linear system whose residual is known exactly (the aligned residual must return it and the
prediction must reproduce the true state).
"""

from __future__ import annotations

import numpy as np

from pinadapt.controllers.residual_delay import DelayCompensation


def test_aligned_residual_and_prediction_on_a_known_system():
    """x(i+1) = A x + B (tau - u_n) + c + dB tau / tau_s exactly: the aligned residual of period j - 1 is
    c + dB tau(j-1) / tau_s (to 1e-12) and the prediction from x(j) through tau(j..k-1) is x(k) (to 1e-12)."""
    rng = np.random.default_rng(0)
    n, p, N, D = 2, 4, 12, 3
    A = np.eye(p) + 0.05 * rng.standard_normal((N + 1, p, p))
    B = 0.1 * rng.standard_normal((N + 1, p, n))
    u_n = rng.standard_normal((N + 1, n))
    tau_s = np.array([2.0, 3.0])
    Theta_T = 0.01 * rng.standard_normal((p, 1 + n))  # [c dB]
    dc = DelayCompensation(D, N, A, B, u_n, 1.0 / tau_s, inputs=n)
    x = np.zeros((N + 1, p))
    x[0] = rng.standard_normal(p)
    tau = rng.standard_normal((N, n))
    for i in range(N):
        phi = np.concatenate(([1.0], tau[i] / tau_s))
        x[i + 1] = A[i] @ x[i] + B[i] @ (tau[i] - u_n[i]) + Theta_T @ phi
    IAB = [np.concatenate((np.eye(p), -A[i], -B[i]), axis=1) for i in range(N + 1)]
    for k in range(N):
        j = dc.instant(k)
        new = dc.new_measurement(j, x[j], IAB[j - 1] if j else None)
        if j >= 1 and new is not None:
            y, phi = new
            np.testing.assert_allclose(y, Theta_T @ phi, atol=1e-12)
            np.testing.assert_allclose(phi, np.concatenate(([1.0], tau[j - 1] / tau_s)), atol=0)
        np.testing.assert_allclose(dc.predict(j, k, Theta_T), x[k], atol=1e-12)
        dc.record(k, tau[k])
