"""Tests of ``pinadapt.linearization``: the analytic A_c, B_c of Eq. (5) against finite differences of ABA, and the
Euler (Eq. (6)) and zero-order-hold discretizations against their series and the integrated ODE.

Tolerances are stated per test: central differences 1e-6 relative, the ODE solver's 1e-9, expm's 1e-13.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

import pinadapt
from pinadapt import puma_params as P  # noqa: N812
from pinadapt.linearization import UNIT_ROUNDOFF, _norm_1, discretize, series_terms, zoh_series

#: Central finite differences of ABA: step (in q, v and tau) and tolerance relative to the largest entry.
FD_EPS = 1e-6
FD_RTOL = 1e-6
LOAD = P.MAX_LOAD  # 2.3 kg at the tool


def _rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def test_linearization_matches_central_differences_of_aba(puma):
    """A_c, B_c from computeABADerivatives vs central differences of ABA (step 1e-6, rtol 1e-6)."""
    rng = np.random.default_rng(5)
    for robot in (puma, puma.with_payload(LOAD)):
        for _ in range(20):
            q = rng.uniform(robot.lower_limit, robot.upper_limit)
            v, tau = rng.uniform(-4.0, 4.0, 3), rng.uniform(-60.0, 60.0, 3)
            A_c, B_c = robot.linearize(q, v, tau)
            A_fd = np.zeros((6, 6))
            A_fd[:3, 3:] = np.eye(3)
            B_fd = np.zeros((6, 3))
            for k, e in enumerate(FD_EPS * np.eye(3)):
                A_fd[3:, k] = (robot.aba(q + e, v, tau) - robot.aba(q - e, v, tau)) / (2 * FD_EPS)
                A_fd[3:, 3 + k] = (robot.aba(q, v + e, tau) - robot.aba(q, v - e, tau)) / (2 * FD_EPS)
                B_fd[3:, k] = (robot.aba(q, v, tau + e) - robot.aba(q, v, tau - e)) / (2 * FD_EPS)
            assert _rel_err(A_c, A_fd) <= FD_RTOL
            assert _rel_err(B_c, B_fd) <= FD_RTOL
            np.testing.assert_allclose(B_c[3:], np.linalg.inv(robot.mass_matrix(q)), rtol=1e-10, atol=1e-12)


@pytest.fixture(scope="module")
def stretched_linearization(puma):
    q = np.radians([45.0, 0.0, 90.0])
    v = np.array([1.5, -2.0, 2.5])
    return puma.linearize(q, v, puma.rnea(q, v, np.array([0.5, -1.0, 2.0])))


def test_euler_and_zoh_differ_by_order_t_squared(stretched_linearization):
    """ZOH - Euler = T^2/2 [A_c^2, A_c B_c] + O(T^3): the ratio to T^2 converges, halving T quarters it."""
    A_c, B_c = stretched_linearization
    lead_A, lead_B = A_c @ A_c / 2, A_c @ B_c / 2
    prev = None
    for T in (1e-2, 5e-3, 2.5e-3, 1.25e-3):
        A_e, B_e = discretize(A_c, B_c, T, "euler")
        A_z, B_z = discretize(A_c, B_c, T, "zoh")
        np.testing.assert_array_equal(A_e, np.eye(6) + T * A_c)
        np.testing.assert_array_equal(B_e, T * B_c)
        diff = max(np.abs(A_z - A_e).max(), np.abs(B_z - B_e).max())
        assert _rel_err((A_z - A_e) / T**2, lead_A) < 30 * T  # O(T) relative remainder
        assert _rel_err((B_z - B_e) / T**2, lead_B) < 30 * T
        if prev is not None:
            assert 3.8 < prev / diff < 4.2
        prev = diff


def test_zoh_matches_integrated_linear_ode(stretched_linearization):
    """ZOH = the flow of dx/dt = A_c x + B_c u over T with u held (DOP853 at rtol 1e-12)."""
    A_c, B_c = stretched_linearization
    T = 0.01
    A_z, B_z = discretize(A_c, B_c, T, "zoh")
    X0 = np.hstack([np.eye(6), np.zeros((6, 3))])  # [Phi(0), Gamma(0)]
    drive = np.hstack([np.zeros((6, 6)), B_c])

    def rhs(_t, x):
        return (A_c @ x.reshape(6, 9) + drive).ravel()

    sol = solve_ivp(rhs, (0.0, T), X0.ravel(), method="DOP853", rtol=1e-12, atol=1e-14)
    X = sol.y[:, -1].reshape(6, 9)
    np.testing.assert_allclose(A_z, X[:, :6], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(B_z, X[:, 6:], rtol=1e-9, atol=1e-12)
    # and the block-matrix identity itself
    blk = np.zeros((9, 9))
    blk[:6, :6], blk[:6, 6:] = A_c, B_c
    E = scipy.linalg.expm(T * blk)
    np.testing.assert_allclose(A_z, E[:6, :6], rtol=1e-13, atol=1e-15)


def _expm_zoh(A_c, B_c, T):
    """The ZOH of one matrix pair by scipy's expm of the block (the reference of the series)."""
    p, m = B_c.shape
    blk = np.zeros((p + m, p + m))
    blk[:p, :p], blk[:p, p:] = A_c, B_c
    E = scipy.linalg.expm(T * blk)
    return E[:p, :p], E[:p, p:]


@pytest.mark.parametrize("robot", ["puma3", "ur5"])
def test_zoh_series_matches_expm_per_sample(robot):
    """The batched Taylor series of zoh_series against scipy's expm of each sample alone: 1e-12 relative (1-norm of
    [A B]) along a reference, at T = 1 ms (no scaling), 50 ms and 1 s (scaled and squared). Observed ~1e-16 to
    2e-13."""
    st = pinadapt.build(pinadapt.SimulationSettings(robot=robot, duration=0.3, controller="pd"))
    ref, m = st.reference, st.nominal
    k = np.arange(0, len(ref.t), 15)
    u = np.array([m.rnea(ref.q[i], ref.v[i], ref.a[i]) for i in k])
    A_c, B_c = m.linearize_many(ref.q[k], ref.v[k], u)
    for T in (1e-3, 0.05, 1.0):
        A, B = discretize(A_c, B_c, T, "zoh")
        for i in range(len(k)):
            A0, B0 = _expm_zoh(A_c[i], B_c[i], T)
            W, W0 = np.hstack((A[i], B[i])), np.hstack((A0, B0))
            assert np.abs(W - W0).sum(axis=0).max() <= 1e-12 * np.abs(W0).sum(axis=0).max(), (T, i)


def test_zoh_series_of_a_subset_has_the_same_bits_and_stacks_keep_their_shape():
    """Each matrix is summed with its own number of terms and scaling: a subset (or one matrix alone) gets the bits
    it gets in the whole stack; a (2, 3, p, p) stack comes back with that leading shape."""
    rng = np.random.default_rng(5)
    A_c = rng.standard_normal((24, 6, 6)) * rng.uniform(0.1, 300.0, (24, 1, 1))  # norms from < 1 to >> 1 at T
    B_c = rng.standard_normal((24, 6, 3))
    A, B = zoh_series(A_c, B_c, 0.01)
    for sel in ([3], [0, 7, 11], list(range(1, 24, 2))):
        A1, B1 = zoh_series(A_c[sel], B_c[sel], 0.01)
        np.testing.assert_array_equal(A1, A[sel])
        np.testing.assert_array_equal(B1, B[sel])
    A2, B2 = zoh_series(A_c.reshape(2, 12, 6, 6)[:, :3], B_c.reshape(2, 12, 6, 3)[:, :3], 0.01)
    assert A2.shape == (2, 3, 6, 6) and B2.shape == (2, 3, 6, 3)
    np.testing.assert_array_equal(A2[1, 2], A[14])
    for i in range(24):  # and every one of them against expm, most of them scaled and squared
        A0, B0 = _expm_zoh(A_c[i], B_c[i], 0.01)
        np.testing.assert_allclose(np.hstack((A[i], B[i])), np.hstack((A0, B0)), rtol=0, atol=1e-12 * np.abs(A0).max())


def test_the_norm_of_a_long_stack_has_the_bits_of_numpys_reduction():
    """The 1-norms that choose the terms and the scaling: a long stack adds its rows one call per row, in the order
    of numpy's reduction over that axis (the same bits, hence the same terms and scalings)."""
    rng = np.random.default_rng(2)
    for K, p, w in ((17, 6, 9), (200, 14, 21), (1001, 12, 18), (40, 1, 2)):
        X = rng.standard_normal((K, p, w)) * 10.0 ** rng.uniform(-6, 6, (K, p, w))
        assert _norm_1(X).tobytes() == np.abs(X).sum(axis=1).max(axis=1).tobytes()


def test_series_terms_meet_their_bound():
    """The chosen number of terms m bounds the truncation by 2^-53 and m - 1 does not (so it is the fewest)."""
    theta = np.array([1e-6, 1e-3, 0.06, 0.5, 1.0])
    m = series_terms(theta)
    assert list(m) == sorted(m) and m[-1] <= 18

    def bound(t, j):
        return t ** (j + 1) / math.factorial(j + 1) / (1 - t / (j + 2)) * math.exp(t)

    for t, j in zip(theta, m, strict=True):
        assert bound(t, j) <= UNIT_ROUNDOFF and (j == 1 or bound(t, j - 1) > UNIT_ROUNDOFF)


def test_linearize_discrete_is_discretize_of_linearize(puma):
    q, v, tau = np.array([0.1, 0.4, 1.3]), np.array([0.5, -1.0, 0.3]), np.array([3.0, 20.0, 5.0])
    for method in ("euler", "zoh"):
        A, B = puma.linearize_discrete(q, v, tau, 0.01, method=method)
        A2, B2 = discretize(*puma.linearize(q, v, tau), 0.01, method)
        np.testing.assert_array_equal(A, A2)
        np.testing.assert_array_equal(B, B2)
