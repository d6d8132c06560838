"""Tests of ``pinadapt.identification``: the shared-covariance RLS of the paper's Eqs. (14)-(15) and its guards.

Oracles: the batch (exponentially weighted, regularized) least-squares solution that RLS computes recursively;
2n naive scalar-output RLS problems (one per row, each with its own covariance) written out below; the closed
form of the covariance's growth in directions the regressor never visits.
"""

from __future__ import annotations

import numpy as np
import pytest

from pinadapt.exceptions import DivergenceError, InvalidParameterError, UnknownNameError
from pinadapt.identification import (
    DEFAULT_TRACE_MAX,
    GUARDS,
    RecursiveLeastSquares,
    perturbation_rls,
    split_AB,
)

n = 3  # joints: state 2n = 6, regressor 3n = 9, parameters 6 n^2 = 54
p, m = 2 * n, 3 * n


def _system(rng, rho: float = 0.9):
    """A random (A, B) with spectral radius rho (so that the state stays bounded under random inputs)."""
    A = rng.standard_normal((p, p))
    A *= rho / np.max(np.abs(np.linalg.eigvals(A)))
    B = rng.standard_normal((p, n))
    return A, B


def _data(rng, A, B, steps: int, A_of_k=None):
    """Noise-free data x(k+1) = A x(k) + B u(k) with seeded Gaussian inputs (persistently exciting)."""
    x = rng.standard_normal(p)
    Phi, Y = [], []
    for k in range(steps):
        if A_of_k is not None:
            A = A_of_k(k)
        u = rng.standard_normal(n)
        x1 = A @ x + B @ u
        Phi.append(np.concatenate((x, u)))
        Y.append(x1)
        x = x1
    return np.array(Phi), np.array(Y)


def _run(rls, Phi, Y):
    for phi, y in zip(Phi, Y, strict=True):
        rls.update(phi, y)
    return rls


def _theta_true(A, B):
    return np.vstack((A.T, B.T))  # (3n, 2n) = [A B]'


# ---------------------------------------------------------------------------------------------- exact recovery
def test_recovers_constant_system_exactly_from_persistently_exciting_data():
    """r = 1, noise-free data, P(0) = 1e8 I: the estimate equals the true [A B] to 1e-7 (the prior's pull is
    ~ 1/(P0 lambda_min(Phi'Phi)), ~ 1e-10 here), and the prediction error of the last steps vanishes."""
    rng = np.random.default_rng(1)
    A, B = _system(rng)
    Phi, Y = _data(rng, A, B, 200)
    rls = _run(perturbation_rls(n, P0=1e8, forgetting=1.0), Phi, Y)
    A_hat, B_hat = split_AB(rls.Theta, n)
    np.testing.assert_allclose(A_hat, A, atol=1e-7)
    np.testing.assert_allclose(B_hat, B, atol=1e-7)
    assert np.max(np.abs(rls.predict(Phi[-1]) - Y[-1])) < 1e-7


@pytest.mark.parametrize("r", [1.0, 0.95])
def test_equals_weighted_regularized_batch_least_squares(r):
    """RLS with forgetting r is exactly the minimizer of
    sum_k r^(N-1-k) |y_k - Theta' phi_k|^2 + r^N tr((Theta - Theta0)' P0^-1 (Theta - Theta0)),
    Theta_N = (r^N P0^-1 + sum w_k phi_k phi_k')^-1 (r^N P0^-1 Theta0 + sum w_k phi_k y_k'). Tolerance 1e-9
    relative (rounding of 60 rank-one updates)."""
    rng = np.random.default_rng(2)
    A, B = _system(rng)
    Phi, Y = _data(rng, A, B, 60)
    P0 = 10.0
    rls = _run(perturbation_rls(n, P0=P0, forgetting=r), Phi, Y)
    N = len(Phi)
    w = r ** (N - 1 - np.arange(N))
    Theta0 = rls.Theta0
    H = r**N * np.eye(m) / P0 + (Phi * w[:, None]).T @ Phi
    G = r**N * Theta0 / P0 + (Phi * w[:, None]).T @ Y
    Theta_batch = np.linalg.solve(H, G)
    np.testing.assert_allclose(rls.Theta, Theta_batch, rtol=1e-9, atol=1e-9 * np.abs(Theta_batch).max())
    np.testing.assert_allclose(rls.P, np.linalg.inv(H), rtol=1e-8, atol=1e-12)


# ---------------------------------------------------------------------------------------------- tracking
def test_forgetting_tracks_a_slowly_changing_system_and_r_1_lags():
    """A(k) drifts linearly by 0.4 (Frobenius) over 3000 steps. r = 0.95 tracks it (final error < 1e-2, the lag
    of a ~20-step memory); r = 1 averages over the whole history and lags (final error > 10x that of r = 0.95)."""
    rng = np.random.default_rng(3)
    A0, B = _system(rng, rho=0.7)
    D = rng.standard_normal((p, p))
    D *= 0.4 / np.linalg.norm(D)
    steps = 3000
    A_of_k = lambda k: A0 + D * k / steps  # noqa: E731
    Phi, Y = _data(rng, A0, B, steps, A_of_k)
    A_end = A_of_k(steps - 1)
    errs = {}
    for r in (0.95, 1.0):
        rls = _run(perturbation_rls(n, P0=1e4, forgetting=r), Phi, Y)
        errs[r] = np.linalg.norm(split_AB(rls.Theta, n)[0] - A_end)
    assert errs[0.95] < 1e-2
    assert errs[1.0] > 10 * errs[0.95]
    assert errs[1.0] > 0.05  # it really lags: a good part of the 0.4 drift is missing


# ---------------------------------------------------------------------------------------------- shared covariance
def _naive_rows(Theta0, P0, r, Phi, Y, guard="none", trace_max=None):
    """The oracle: 2n separate scalar-output RLS problems, Eqs. (14)-(15) written out row by row, each row l
    with its own covariance P_l, with the same guard rule applied to each P_l."""
    thetas = [Theta0[:, l].copy() for l in range(Theta0.shape[1])]
    Ps = [np.eye(len(Theta0)) * P0 for _ in thetas]
    for phi, y in zip(Phi, Y, strict=True):
        for l in range(len(thetas)):
            P = Ps[l]
            denom = float(phi @ P @ phi) + r
            thetas[l] = thetas[l] - P @ phi / denom * (phi @ thetas[l] - y[l])  # Eq. (14), one row
            P = (P - np.outer(P @ phi, phi @ P) / denom) / r  # Eq. (15), its own P
            if guard == "trace" and np.trace(P) > trace_max:
                P = P * trace_max / np.trace(P)
            Ps[l] = P
    return np.column_stack(thetas), Ps


@pytest.mark.parametrize("guard", ["none", "trace"])
def test_shared_covariance_equals_2n_scalar_rls_problems(guard):
    """All 2n rows share the regressor, so their covariances stay equal and the vectorized update is the same as
    2n scalar RLS problems (tolerance 1e-9 relative), with or without the trace guard (bound 50, which acts)."""
    rng = np.random.default_rng(4)
    A, B = _system(rng)
    Phi, Y = _data(rng, A, B, 150)
    Phi[60:] *= 1e-3  # poor excitation for a while: P grows, the guard acts
    rls = perturbation_rls(n, P0=5.0, forgetting=0.95, guard=guard, trace_max=50.0)
    _run(rls, Phi, Y)
    Theta_naive, Ps = _naive_rows(rls.Theta0, 5.0, 0.95, Phi, Y, guard, 50.0)
    np.testing.assert_allclose(rls.Theta, Theta_naive, rtol=1e-9, atol=1e-9 * np.abs(Theta_naive).max())
    for P in Ps:
        np.testing.assert_allclose(rls.P, P, rtol=1e-9, atol=1e-9 * np.abs(P).max())
    if guard == "trace":
        assert rls.guard_count > 0


def _textbook_update(Theta, P, phi, y, r, guard, trace_max):
    """Eqs. (14)-(15) as the plain numpy expressions (new arrays every step): the oracle of the in-place update."""
    Pphi = P @ phi
    g = Pphi / (float(phi @ Pphi) + r)
    err = Theta.T @ phi - y
    Theta = Theta - g[:, None] * err
    P = (P - g[:, None] * Pphi) / r
    P = 0.5 * (P + P.T)
    if guard == "trace" and np.trace(P) > trace_max:
        P = P * (trace_max / np.trace(P))
    elif guard == "eig":
        w, V = np.linalg.eigh(P)
        if w.max() > trace_max / len(P):
            P = (V * np.minimum(w, trace_max / len(P))) @ V.T
    return Theta, P, -err


@pytest.mark.parametrize("guard", GUARDS)
def test_in_place_update_is_the_textbook_expressions_bit_for_bit(guard):
    """The in-place update on the [Theta | P] block performs the operations of the textbook expressions in the same
    order: Theta, P and the returned error are *equal* (not close) to theirs after every one of 300 updates, with
    stretches of poor excitation in which the guards act. (The paper's closed loop amplifies a 1-ulp change.)"""
    rng = np.random.default_rng(7)
    A, B = _system(rng)
    Phi, Y = _data(rng, A, B, 300)
    Phi[100:200] *= 1e-4
    rls = perturbation_rls(n, P0=50.0, forgetting=0.95, guard=guard, trace_max=20.0)
    Theta, P = rls.Theta.copy(), rls.P.copy()
    for phi, y in zip(Phi, Y, strict=True):
        e = rls.update(phi, y)
        Theta, P, e_ref = _textbook_update(Theta, P, phi, y, 0.95, guard, 20.0)
        np.testing.assert_array_equal(e, e_ref)
        np.testing.assert_array_equal(rls.Theta, Theta)
        np.testing.assert_array_equal(rls.P, P)
    assert guard == "none" or rls.guard_count > 0


def test_theta_and_p_are_live_views_that_accept_assignment():
    rls = perturbation_rls(n)
    Theta, P = rls.Theta, rls.P
    rls.update(np.ones(m), np.ones(p))
    assert Theta is rls.Theta and P is rls.P  # updated in place
    rls.P = 2.0 * np.eye(m)
    np.testing.assert_array_equal(P, 2.0 * np.eye(m))
    assert rls.trace == pytest.approx(2.0 * m)


# ---------------------------------------------------------------------------------------------- windup and guards
def test_covariance_grows_as_r_to_the_minus_k_where_not_excited():
    """With phi always in span(e_1), the covariance in every other direction is P0 r^-k exactly (Eq. 15)."""
    r, P0, steps = 0.95, 2.0, 100
    rls = RecursiveLeastSquares(np.zeros((m, p)), P0, forgetting=r)
    phi = np.zeros(m)
    phi[0] = 1.0
    for _ in range(steps):
        rls.update(phi, np.ones(p))
    np.testing.assert_allclose(np.diag(rls.P)[1:], P0 * r**-steps, rtol=1e-12)
    assert rls.P[0, 0] < P0  # the excited direction shrinks


def _windup(rls, steps):
    phi = np.zeros(rls.P.shape[0])
    phi[0] = 1.0
    tr = []
    for _ in range(steps):
        rls.update(phi, np.ones(rls.Theta.shape[1]))
        tr.append(np.trace(rls.P))
    return np.array(tr)


def test_trace_guard_bounds_trace_and_keeps_shape():
    """'trace': trace(P) <= trace_max after every update (to rounding, 1e-12 relative); P is only scaled, so the
    ratio of two unexcited diagonal entries stays 1."""
    rls = RecursiveLeastSquares(np.zeros((m, p)), 1.0, forgetting=0.9, guard="trace", trace_max=100.0)
    tr = _windup(rls, 300)
    assert np.all(tr <= 100.0 * (1 + 1e-12))
    assert rls.guard_active and rls.guard_count > 0
    assert rls.P[1, 1] == pytest.approx(rls.P[2, 2], rel=1e-12)


def test_eig_guard_caps_eigenvalues():
    """'eig': every eigenvalue of P <= trace_max / dim (1e-9 relative)."""
    rls = RecursiveLeastSquares(np.zeros((m, p)), 1.0, forgetting=0.9, guard="eig", trace_max=90.0)
    _windup(rls, 300)
    assert np.linalg.eigvalsh(rls.P).max() <= 10.0 * (1 + 1e-9)


def test_default_trace_bound():
    """The 'trace' guard's default bound is DEFAULT_TRACE_MAX; 'eig' and 'none' keep trace(P0)."""
    assert RecursiveLeastSquares(np.zeros((m, p)), 1500.0, guard="trace").trace_max == DEFAULT_TRACE_MAX
    assert RecursiveLeastSquares(np.zeros((m, p)), 1500.0, guard="eig").trace_max == pytest.approx(1500.0 * m)
    assert DEFAULT_TRACE_MAX > 1500.0 * m  # above the paper's initial trace: the guard leaves the start alone


@pytest.mark.filterwarnings("ignore:overflow encountered")
def test_overflow_raises_divergence_with_the_step():
    """r = 0.5 and no guard: the m - 1 = 8 unexcited diagonal entries double every update, P0 2^k, so with
    P0 = 1 trace(P) = 8 2^k + (excited part) overflows first at k = 1021 (8 2^1021 = 2^1024 > max float):
    that update raises, naming itself."""
    rls = RecursiveLeastSquares(np.zeros((m, p)), 1.0, forgetting=0.5, guard="none")
    with pytest.raises(DivergenceError) as exc:
        _windup(rls, 2000)
    assert exc.value.step == 1024 - 3
    assert "overflow" in exc.value.reason and "forgetting 0.5" in exc.value.reason


def test_guard_prevents_the_overflow():
    for guard in ("trace", "eig"):
        rls = RecursiveLeastSquares(np.zeros((m, p)), 1.0, forgetting=0.5, guard=guard, trace_max=1e6)
        tr = _windup(rls, 2000)
        assert np.all(np.isfinite(tr)) and tr.max() <= 1e6 * (1 + 1e-12)


def test_loss_of_positive_definiteness_is_reported():
    """A covariance made indefinite (as rounding does when cond(P) ~ 1/eps) stops the update with the reason."""
    rls = RecursiveLeastSquares(np.zeros((m, p)), 1.0, forgetting=0.95)
    rls.P[0, 0] = -10.0
    phi = np.zeros(m)
    phi[0] = 1.0
    with pytest.raises(DivergenceError, match="positive definiteness") as exc:
        rls.update(phi, np.zeros(p))
    assert exc.value.step == 1


# ---------------------------------------------------------------------------------------------- set-up and input
def test_paper_initial_values_and_layout():
    """A(0) = 0.5 I, B(0) = [0; I], P(0) = 1500 I (9 x 9), r = 0.95; Theta = [A B]' so Theta' phi = A x + B u."""
    rls = perturbation_rls(n)
    A, B = split_AB(rls.Theta, n)
    np.testing.assert_array_equal(A, 0.5 * np.eye(p))
    np.testing.assert_array_equal(B, np.vstack((np.zeros((n, n)), np.eye(n))))
    np.testing.assert_array_equal(rls.P, 1500.0 * np.eye(m))
    assert rls.r == 0.95 and rls.guard == "none"
    rng = np.random.default_rng(5)
    x, u = rng.standard_normal(p), rng.standard_normal(n)
    np.testing.assert_allclose(rls.predict(np.concatenate((x, u))), A @ x + B @ u, rtol=1e-14)


def test_reset_restores_the_start():
    rls = perturbation_rls(n)
    rls.update(np.ones(m), np.ones(p))
    rls.reset()
    np.testing.assert_array_equal(rls.Theta, rls.Theta0)
    np.testing.assert_array_equal(rls.P, rls.P0)
    assert rls.updates == 0


@pytest.mark.parametrize("r", [0.0, -0.1, 1.0001, 2.0, float("nan")])
def test_forgetting_outside_0_1_is_refused(r):
    with pytest.raises(InvalidParameterError) as exc:
        perturbation_rls(n, forgetting=r)
    assert exc.value.name == "forgetting"


def test_bad_arguments_are_named():
    with pytest.raises(UnknownNameError) as exc:
        perturbation_rls(n, guard="clip")
    assert exc.value.kind == "guard" and exc.value.choices == sorted(GUARDS)
    with pytest.raises(InvalidParameterError) as exc:
        RecursiveLeastSquares(np.zeros((m, p)), -np.ones(m))
    assert exc.value.name == "P0"
    with pytest.raises(InvalidParameterError) as exc:
        RecursiveLeastSquares(np.zeros((m, p)), 1.0, guard="trace", trace_max=0.0)
    assert exc.value.name == "trace_max"
    with pytest.raises(InvalidParameterError) as exc:
        RecursiveLeastSquares(np.zeros(m), 1.0)
    assert exc.value.name == "Theta0"
    with pytest.raises(InvalidParameterError) as exc:
        perturbation_rls(n, B0=np.ones((n, n)))
    assert exc.value.name == "B0"


def test_copies_and_pickles_continue_as_the_original():
    """Theta and P are views of one state block: a deep copy or a pickle round trip must remake them, so that the
    copy's updates move its own Theta and P (equal, bit for bit, to the original's)."""
    import copy
    import pickle

    rng = np.random.default_rng(8)
    A, B = _system(rng)
    Phi, Y = _data(rng, A, B, 40)
    rls = perturbation_rls(n, guard="trace", trace_max=1e4)
    _run(rls, Phi[:20], Y[:20])
    copies = [copy.deepcopy(rls), pickle.loads(pickle.dumps(rls))]
    _run(rls, Phi[20:], Y[20:])
    for c in copies:
        _run(c, Phi[20:], Y[20:])
        np.testing.assert_array_equal(c.Theta, rls.Theta)
        np.testing.assert_array_equal(c.P, rls.P)
        assert c.Theta.base is c._M and c.updates == rls.updates


def test_update_refuses_outputs_and_regressors_of_the_wrong_shape():
    """A scalar or (1,) y used to broadcast over every output (no error, a wrong update): refused by name."""
    rls = perturbation_rls(n)
    for name, phi, y in (("y", np.ones(m), 1.0), ("y", np.ones(m), np.ones(1)), ("phi", np.ones(m + 1), np.ones(p))):
        with pytest.raises(InvalidParameterError) as exc:
            rls.update(phi, y)
        assert exc.value.name == name
    assert rls.updates == 0 and np.array_equal(rls.P, rls.P0)  # nothing was updated
