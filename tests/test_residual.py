"""Tests of controllers/residual.py: the residual RLS, the bias cancellation and the ``adaptive-residual`` loop."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pinadapt.closed_loop import simulate
from pinadapt.controllers import CONTROLLERS, make_controller
from pinadapt.controllers.analytic import stationary_gain
from pinadapt.controllers.cancellation import cancellation_gain, cancelling_input, det_below, stacked_cancellation
from pinadapt.controllers.residual import AdaptiveResidual, ResidualRLS, payload_regressor
from pinadapt.exceptions import DivergenceError, InvalidParameterError, UnknownNameError
from pinadapt.identification import RecursiveLeastSquares
from pinadapt.metrics import compute_metrics
from pinadapt.runs import SimulationSettings, build, run


def _linear_system(rng, p=6, m=3):
    """A stable random (A, B) pair: A = 0.9 Q (Q orthogonal), B Gaussian."""
    Qm, _ = np.linalg.qr(rng.standard_normal((p, p)))
    return 0.9 * Qm, rng.standard_normal((p, m))


def _spd(rng, p):
    X = rng.standard_normal((p, p))
    return X @ X.T + p * np.eye(p)


# ---------------------------------------------------------------------------- the residual RLS
def test_rls_recovers_bias_and_B_correction_of_a_linear_system():
    rng = np.random.default_rng(0)
    A, B = _linear_system(rng)
    c = rng.standard_normal(6)  # the unknown bias
    dB = 0.3 * rng.standard_normal((6, 3))  # the unknown input-matrix error
    rls = ResidualRLS(6, 3, P0=1e3, forgetting=0.99)
    x = np.zeros(6)
    for _ in range(400):
        u = rng.standard_normal(3)  # persistently exciting input
        x1 = A @ x + (B + dB) @ u + c  # the true system
        y = x1 - A @ x - B @ u  # residual of the nominal (A, B)
        rls.update(rls.regressor(u), y)
        x = x1
    # noise-free data: only the prior P0^-1 r^k remains, ~1e-3 * 0.99^400 = 2e-5 relative to the data
    np.testing.assert_allclose(rls.bias, c, atol=1e-5)
    np.testing.assert_allclose(rls.correction, dB, atol=1e-5)


def test_rls_bias_only_tracks_a_step_with_forgetting_and_not_without():
    rng = np.random.default_rng(1)
    A, B = _linear_system(rng)
    c1, c2 = rng.standard_normal(6), rng.standard_normal(6)
    est = {}
    for r in (0.95, 1.0):
        rls = ResidualRLS(6, 0, P0=1e3, forgetting=r)
        x = np.zeros(6)
        for k in range(500):
            c = c1 if k < 200 else c2  # the bias jumps at k = 200
            u = rng.standard_normal(3)
            x1 = A @ x + B @ u + c
            rls.update(rls.regressor(), x1 - A @ x - B @ u)
            x = x1
        est[r] = rls.bias.copy()
    # r = 0.95: the 200 old samples weigh 0.95^300 = 2e-7 of the new ones
    np.testing.assert_allclose(est[0.95], c2, atol=1e-5)
    # r = 1: the plain mean 0.4 c1 + 0.6 c2, far from c2
    np.testing.assert_allclose(est[1.0], 0.4 * c1 + 0.6 * c2, atol=1e-2)
    assert np.linalg.norm(est[1.0] - c2) > 0.3 * np.linalg.norm(c2 - c1)


def test_rls_trace_guard_bounds_the_covariance():
    rls = ResidualRLS(2, 2, P0=1.0, forgetting=0.9, trace_max=50.0)
    phi = np.array([1.0, 0.0, 0.0])  # only the bias direction is excited: the others grow by 1/r
    for _ in range(200):
        rls.update(phi, np.ones(2))
    assert rls.trace == pytest.approx(50.0, rel=1e-9)  # the guard is active and holds
    # the guard scales P as a whole, so it also slows the bias (measured 2e-4 off after 200 samples)
    np.testing.assert_allclose(rls.bias, 1.0, atol=1e-3)


def test_rls_is_the_generic_rls_with_its_trace_guard():
    """ResidualRLS only names the pieces of identification.RecursiveLeastSquares: the same numbers, bit for bit."""
    rng = np.random.default_rng(5)
    P0 = np.array([1.0, 1e3, 1e3, 1e3])
    rls = ResidualRLS(6, 3, P0=(1.0, 1e3), forgetting=0.95, trace_max=200.0)
    ref = RecursiveLeastSquares(np.zeros((4, 6)), P0, forgetting=0.95, guard="trace", trace_max=200.0)
    for k in range(300):
        u = rng.standard_normal(3) * (0.01 if k % 50 < 25 else 1.0)  # stretches of poor excitation: guard acts
        phi = np.concatenate(([1.0], u))
        y = rng.standard_normal(6)
        np.testing.assert_array_equal(rls.update(phi, y), ref.update(phi, y))
    assert ref.guard_count > 0 and rls.guard_count == ref.guard_count
    np.testing.assert_array_equal(rls.Theta, ref.Theta)
    np.testing.assert_array_equal(rls.P, ref.P)
    np.testing.assert_array_equal(rls.bias, ref.Theta[0])
    np.testing.assert_array_equal(rls.correction, ref.Theta[1:].T)


def test_rls_covariance_stays_exactly_symmetric():
    """Eq. (15) is followed by P <- (P + P') / 2 (as X + X'), exactly symmetric whatever the rounding."""
    rng = np.random.default_rng(6)
    rls = ResidualRLS(6, 3, P0=(1.0, 1e3), forgetting=0.99)
    for _ in range(500):
        rls.update(rls.regressor(rng.standard_normal(3)), rng.standard_normal(6))
    np.testing.assert_array_equal(rls.P, rls.P.T)
    assert np.linalg.eigvalsh(rls.P).min() > 0


def test_rls_refuses_a_non_finite_residual_and_keeps_its_state():
    rls = ResidualRLS(2, 1, P0=1.0)
    rls.update(rls.regressor([0.5]), np.array([1.0, 2.0]))
    Theta, P = rls.Theta.copy(), rls.P.copy()
    with pytest.raises(DivergenceError, match="a-priori error is not finite") as exc:
        rls.update(rls.regressor([0.5]), np.array([np.nan, 2.0]))
    assert exc.value.step == 2
    np.testing.assert_array_equal(rls.Theta, Theta)
    np.testing.assert_array_equal(rls.P, P)
    # an infinite regressor is named as such, not as an overflow of the covariance
    with pytest.raises(DivergenceError, match="regressor phi is not finite"), np.errstate(invalid="ignore"):
        rls.update(rls.regressor([np.inf]), np.array([1.0, 2.0]))


# ---------------------------------------------------------------------------- the cancellation
def test_cancelling_input_leaves_a_residual_P_orthogonal_to_range_B():
    rng = np.random.default_rng(2)
    B = rng.standard_normal((6, 3))
    P = _spd(rng, 6)
    c = rng.standard_normal(6)
    du = cancelling_input(B, P, c)
    left = B @ du + c
    np.testing.assert_allclose(B.T @ P @ left, 0.0, atol=1e-10 * np.linalg.norm(P) * np.linalg.norm(c))
    # and it is the minimizer of the P-weighted cost: no perturbation does better
    cost = left @ P @ left
    for _ in range(20):
        d = du + 0.1 * rng.standard_normal(3)
        assert (B @ d + c) @ P @ (B @ d + c) >= cost


def test_cancelling_input_cancels_a_bias_in_range_B_exactly():
    rng = np.random.default_rng(3)
    B = rng.standard_normal((6, 3))
    P = _spd(rng, 6)
    d = rng.standard_normal(3)
    np.testing.assert_allclose(cancelling_input(B, P, B @ d), -d, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(cancellation_gain(B, P) @ B, np.eye(3), atol=1e-10)


def test_stacked_cancellation_is_the_one_sample_input_and_guards_a_lost_rank():
    """From E = [B -c] it is cancelling_input(B, P, c) (1e-12); with B_e of rank 2 of 3 the guard (any positive
    floor) and, without one, the singular fallback both give -G c through the nominal input matrix (1e-12)."""
    rng = np.random.default_rng(4)
    B = rng.standard_normal((6, 3))
    P = _spd(rng, 6)
    c = rng.standard_normal(6)
    du, how = stacked_cancellation(np.column_stack((B, -c)), P, -cancellation_gain(B, P))
    np.testing.assert_allclose(du, cancelling_input(B, P, c), atol=1e-12)
    assert how == "solved"
    B_lost = B.copy()
    B_lost[:, 2] = 0.0  # no authority left on one input
    minus_G = -cancellation_gain(B, P)
    guarded, how = stacked_cancellation(np.column_stack((B_lost, -c)), P, minus_G, det_floor=1e-9)
    assert how == "guarded"
    np.testing.assert_allclose(guarded, minus_G @ c, atol=1e-12)
    with np.errstate(all="ignore"):
        singular, how = stacked_cancellation(np.column_stack((B_lost, -c)), P, minus_G)
    assert how == "singular"
    np.testing.assert_allclose(singular, minus_G @ c, atol=1e-12)


def test_det_below_is_the_verdict_of_numpy_det():
    """det_below(M, n, floor) == (np.linalg.det(M[:n, :n]) < floor) exactly: random, scaled, rank-deficient and
    non-finite blocks (n = 1..4), floors far from det, within 1e-12 of it (where np.linalg.det decides) and at it."""
    rng = np.random.default_rng(7)
    cases = 0
    for n in (1, 2, 3, 4):
        for trial in range(60):
            M = rng.standard_normal((n + 1, n + 1)) * 10.0 ** rng.integers(-40, 40)
            if trial % 5 == 1:
                M[:n, n - 1] = M[:n, 0]  # rank lost
            if trial % 11 == 2:
                M[0, 0] = np.nan if trial % 2 else np.inf
            with np.errstate(all="ignore"):
                ref = np.linalg.det(M[:n, :n])
                for floor in (ref * 0.5, ref * 2.0, ref, ref * (1 + 1e-12), ref * (1 - 1e-12), 0.0, -abs(ref), 1.0):
                    assert det_below(M, n, floor) == bool(ref < floor), (n, M, floor)
                    cases += 1
    assert cases == 4 * 60 * 8


def test_controller_cancellation_with_B_correction_is_P_orthogonal(puma):
    """The step's du_c with an identified (c, dB): B_e' P(k+1) (B_e du_c + c_e) = 0 with B_e = B + dB."""
    rng = np.random.default_rng(4)
    s = SimulationSettings(controller="adaptive-residual", period=1e-2, duration=0.2)
    setup = build(s)
    ctrl = setup.controller
    ctrl.reset(setup.reference)
    ctrl.rls.Theta[:] = 1e-3 * rng.standard_normal(ctrl.rls.Theta.shape)  # a given identified residual
    k = 7
    q = setup.reference.q[k] + 1e-3
    v = setup.reference.v[k] - 1e-3
    x = ctrl.deviation(k, q, v)  # units "si": S = 1
    ctrl._x_prev = None  # no update at this step: keep the given Theta
    ff, du = ctrl.compute(k, q, v)
    du_fb = -ctrl.K[k] @ x
    du_c = du - du_fb
    np.testing.assert_allclose(du_c, ctrl.diagnostics()["tau_comp"][k], atol=1e-12)
    dB = ctrl.rls.correction / ctrl.tau_s
    c_e = ctrl.rls.bias + dB @ (ff + du_fb)
    B_e, P = ctrl.B[k] + dB, ctrl.P_next[k]
    left = B_e @ du_c + c_e
    np.testing.assert_allclose(B_e.T @ P @ left, 0.0, atol=1e-9 * np.linalg.norm(B_e.T @ P @ c_e))
    # the diagnostics, derived after the run from what the step recorded, are those of this state
    d = ctrl.diagnostics()
    np.testing.assert_allclose(d["c_hat"][k], ctrl.rls.bias, rtol=1e-15)
    np.testing.assert_allclose(d["c_effective"][k], c_e, rtol=1e-12, atol=1e-15)
    assert d["trace_P"][k] == pytest.approx(np.trace(ctrl.rls.P), rel=1e-15)
    assert d["dB_norm"][k] == pytest.approx(np.linalg.norm(dB, 2), rel=1e-12)
    assert np.all(np.isnan(d["c_hat"][k + 1])) and np.isnan(d["prediction_error"][k])  # not run / no update


def _textbook_step(ctrl, rls, k, x, x_prev, du_prev, tau_prev):
    """The step written as in the module docstring (np.linalg.solve, no stacking), for comparison."""
    if x_prev is not None:
        y = x - ctrl.A[k - 1] @ x_prev - ctrl.B[k - 1] @ du_prev
        rls.update(np.concatenate(([1.0], tau_prev / ctrl.tau_s)), y)
    du_fb = -ctrl.K[k] @ x
    c, dB = rls.Theta[0], rls.Theta[1:].T / ctrl.tau_s
    c_e = c + dB @ (ctrl.u_n[k] + du_fb)
    PB_e = ctrl.PB[k] + ctrl.P_next[k] @ dB
    du_c = -np.linalg.solve((ctrl.B[k] + dB).T @ PB_e, PB_e.T @ c_e)
    return du_fb + du_c, c, c_e


def test_step_equals_the_textbook_formulas_along_a_run():
    """Replaying a closed-loop run (T = 5 ms, 2.3 kg), the optimized step gives the textbook step's torques.

    The textbook RLS is identification.RecursiveLeastSquares (guard 'trace'). They differ by rounding only:
    measured 1e-13 of the largest torque (1e-12 on c, which a weakly excited RLS amplifies).
    """
    s = SimulationSettings(controller="adaptive-residual", payload=2.3, period=5e-3, duration=0.5)
    setup = build(s)
    res = simulate(setup.controller, setup.plant, setup.reference)
    ctrl = setup.controller
    ctrl.reset(setup.reference)
    P0 = np.diag([ctrl.rls.P0_bias] + [ctrl.rls.P0_B] * 3)
    rls = RecursiveLeastSquares(np.zeros((4, 6)), P0, forgetting=0.99, guard="trace", trace_max=ctrl.rls.trace_max)
    x_prev = du_prev = tau_prev = None
    du, du_ref, c_ref, ce_ref = [], [], [], []
    for k in range(res.steps):
        q, v, tau = res.q[k], res.v[k], res.tau[k]
        du.append(ctrl.compute(k, q, v)[1])
        ctrl.observe(k, tau)
        x = ctrl.deviation(k, q, v)
        d, c, c_e = _textbook_step(ctrl, rls, k, x, x_prev, du_prev, tau_prev)
        du_ref.append(d)
        c_ref.append(c.copy())
        ce_ref.append(c_e)
        x_prev, du_prev, tau_prev = x, tau - ctrl.u_n[k], tau
    du, du_ref = np.array(du), np.array(du_ref)
    np.testing.assert_allclose(du, du_ref, rtol=0, atol=1e-10 * np.abs(du_ref).max())
    np.testing.assert_allclose(du, res.tau_fb, rtol=0, atol=1e-10 * np.abs(du_ref).max())  # replay = run
    diag = ctrl.diagnostics()
    c_ref = np.array(c_ref)
    np.testing.assert_allclose(diag["c_hat"], c_ref, rtol=0, atol=1e-9 * np.abs(c_ref).max())
    np.testing.assert_allclose(diag["c_effective"], ce_ref, rtol=0, atol=1e-9 * np.abs(ce_ref).max())


def test_non_finite_measurement_stops_the_step_where_it_happens():
    s = SimulationSettings(controller="adaptive-residual", period=1e-2, duration=0.1)
    setup = build(s)
    ctrl, ref = setup.controller, setup.reference
    ctrl.reset(ref)
    for k in range(4):
        ctrl.compute(k, ref.q[k], ref.v[k])
        ctrl.observe(k, ctrl.u_n[k])
    q = ref.q[4].copy()
    q[1] = np.nan
    with pytest.raises(DivergenceError) as exc:
        ctrl.compute(4, q, ref.v[4])
    assert exc.value.step == 4


# ---------------------------------------------------------------------------- the closed loop on the PUMA
@pytest.mark.parametrize("payload", [0.0, 1.15, 2.3])
def test_closed_loop_beats_pd_by_five_at_5ms(payload):
    """T = 5 ms, torques saturated at the rated limits: every joint's max error <= PD's / 5.

    Measured (scripts/residual_targets.py): at most 0.03 of PD's on every joint, so the bound has a margin ~7.
    """
    pd = compute_metrics(run(controller="pd", payload=payload, period=5e-3))
    res = run(controller="adaptive-residual", payload=payload, period=5e-3)
    m = compute_metrics(res)
    assert not res.diverged, res.reason
    assert np.all(np.array(m.max_error_deg) <= np.array(pd.max_error_deg) / 5)
    assert m.saturated_steps == 0
    d = res.diagnostics
    N, n = res.tau.shape
    assert d["c_hat"].shape == (N, 2 * n) and d["tau_comp"].shape == (N, n) and d["trace_P"].shape == (N,)
    assert np.all(np.isfinite(d["tau_comp"])) and np.all(d["trace_P"] > 0)
    assert np.all(np.isfinite(res.step_time_s))


def test_bias_only_also_beats_pd_by_five_at_full_load():
    pd = compute_metrics(run(controller="pd", payload=2.3, period=5e-3))
    m = compute_metrics(run(controller="adaptive-residual", payload=2.3, period=5e-3, options={"correction": "none"}))
    assert np.all(np.array(m.max_error_deg) <= np.array(pd.max_error_deg) / 5)


def test_cancellation_carries_the_payload():
    """With the full payload, the cancellation halves the worst error of the same LQ without it, and the applied
    torque approaches the true plant's inverse dynamics along the reference (an oracle the controller never sees).
    """
    s = SimulationSettings(controller="adaptive-residual", payload=2.3, period=5e-3)
    setup = build(s)
    ref = setup.reference
    res = simulate(setup.controller, setup.plant, ref)
    off = simulate(AdaptiveResidual(setup.nominal, cancel=False), setup.plant, ref)
    e_on = np.max(compute_metrics(res).max_error_deg)
    e_off = np.max(compute_metrics(off).max_error_deg)
    assert e_on <= 0.5 * e_off  # measured 0.027 vs 0.090 deg
    N = ref.steps
    tau_true = np.array([setup.true_robot.rnea(ref.q[k], ref.v[k], ref.a[k]) for k in range(N)])
    payload_part = tau_true - setup.controller.u_n[:N]  # what the nominal model misses [N m]
    miss = res.tau[10:] - tau_true[10:]  # after the first 10 samples (50 ms)
    rms = lambda a: np.sqrt(np.mean(a**2, axis=0))  # noqa: E731
    assert np.all(rms(miss) <= 0.25 * rms(payload_part[10:]))  # measured <= 0.16 (joint 1), 0.03 (joint 3)


def test_stationary_gain_past_the_motion_end(puma):
    s = SimulationSettings(controller="adaptive-residual", period=1e-2, duration=1.5)
    setup = build(s)
    ctrl = setup.controller
    ctrl.reset(setup.reference)
    K_inf, _ = stationary_gain(ctrl.A[-1], ctrl.B[-1], ctrl.Q, ctrl.R)
    np.testing.assert_allclose(ctrl.K[-1], K_inf, rtol=1e-8, atol=1e-8 * np.abs(K_inf).max())
    # 0.5 s of hold: the backward pass has converged to the stationary gain at the motion's end
    k_end = int(round(1.0 / 1e-2)) + 1  # the first hold sample (at t = 1 s the reference still decelerates)
    np.testing.assert_allclose(ctrl.K[k_end], K_inf, rtol=1e-5, atol=1e-5 * np.abs(K_inf).max())


# ---------------------------------------------------------------------------- prior="payload-mass"
#: The paper's adaptive column at full load [deg] (Lee & Chung 1982, Table 1), part of issue 5's bound.
PAPER_ADAPTIVE_FULL = np.array([0.0771, 0.3988, 0.0663])


def test_payload_regressor_is_exact_in_the_mass(puma):
    """m Y_p and m M_p equal RNEA and the mass matrix of the model carrying m, minus the model's (1e-10 relative)."""
    ref = build(SimulationSettings(period=1e-2)).reference
    Y_p, M_p = payload_regressor(puma, ref, "tool", (0.05, 0.0, 0.1))
    heavy = puma.with_payload(2.3, "tool", (0.05, 0.0, 0.1))
    for k in (0, 37, 50, 99):
        q, v, a = ref.q[k], ref.v[k], ref.a[k]
        dtau = heavy.rnea(q, v, a) - puma.rnea(q, v, a)
        np.testing.assert_allclose(2.3 * Y_p[k], dtau, rtol=1e-10, atol=1e-10 * np.abs(dtau).max())
        dM = heavy.mass_matrix(q) - puma.mass_matrix(q)
        np.testing.assert_allclose(2.3 * M_p[k], dM, rtol=1e-10, atol=1e-10 * np.abs(dM).max())


@pytest.mark.parametrize("payload", [0.0, 2.3])
def test_payload_mass_prior_identifies_the_mass(payload):
    """T = 10 ms, nominal inertias off by 10%: m_hat after one sample within 0.1 kg, past 50 ms within 0.05 kg.

    Measured: 2.356 kg after one sample and 2.257-2.316 after (0.006-0.018 kg at no payload); the rest is the 10%
    inertia error read as payload.
    """
    res = run(controller="adaptive-residual", payload=payload, period=1e-2, options={"prior": "payload-mass"})
    assert not res.diverged, res.reason
    m_hat = res.diagnostics["m_hat"]
    assert m_hat.shape == (len(res.tau),) and m_hat[0] == 0.0
    assert abs(m_hat[1] - payload) <= 0.1
    assert np.all(np.abs(m_hat[5:] - payload) <= 0.05)


def test_payload_mass_prior_meets_the_10ms_bound_that_the_default_misses():
    """T = 10 ms, 2.3 kg: every joint below the paper's adaptive column (and PD's / 5), no saturation, and the worst
    joint at most 0.6 of the default's.

    Measured (scripts/residual_targets.py): 0.0069 / 0.0046 / 0.0421 deg against 0.0771 / 0.3988 / 0.0663 (joint 3
    at 0.64 of it, the blind first sample); the default reaches 0.1010 on joint 3.
    """
    kw = {"payload": 2.3, "period": 1e-2}
    pd = np.array(compute_metrics(run(controller="pd", **kw)).max_error_deg)
    res = run(controller="adaptive-residual", options={"prior": "payload-mass"}, **kw)
    m = compute_metrics(res)
    e = np.array(m.max_error_deg)
    assert np.all(e <= np.minimum(pd / 5, PAPER_ADAPTIVE_FULL))
    assert m.saturated_steps == 0
    e_default = np.array(compute_metrics(run(controller="adaptive-residual", **kw)).max_error_deg)
    assert e.max() <= 0.6 * e_default.max()


def test_payload_mass_prior_settings_and_bad_values(puma):
    ctrl = make_controller("adaptive-residual", puma.copy(), prior="payload-mass", payload_offset=(0, 0, 0.1))
    st = ctrl.settings()
    json.dumps(st)
    assert st["prior"] == "payload-mass" and st["payload_frame"] == "tool" and st["payload_offset"] == [0, 0, 0.1]
    assert "prior" not in AdaptiveResidual(puma.copy()).settings()  # a default run's settings are unchanged
    with pytest.raises(UnknownNameError):
        AdaptiveResidual(puma.copy(), prior="payload-inertia")
    with pytest.raises(UnknownNameError):
        AdaptiveResidual(puma.copy(), prior="payload-mass", payload_frame="nowhere")
    with pytest.raises(InvalidParameterError):
        AdaptiveResidual(puma.copy(), prior="payload-mass", P0_mass=0.0)
    with pytest.raises(InvalidParameterError):
        AdaptiveResidual(puma.copy(), prior="payload-mass", payload_offset=(0.0, 0.1))


# ---------------------------------------------------------------------------- parameters
def test_registered_and_settings_json(puma):
    assert CONTROLLERS["adaptive-residual"] is AdaptiveResidual
    ctrl = make_controller("adaptive-residual", puma.copy(), forgetting=0.98, correction="none")
    st = ctrl.settings()
    json.dumps(st)
    assert st["forgetting"] == 0.98 and st["correction"] == "none"


@pytest.mark.parametrize(
    "options",
    [
        {"forgetting": 0.0},
        {"forgetting": 1.01},
        {"forgetting": -0.5},
        {"forgetting": float("nan")},
        {"trace_max": -1.0},
        {"trace_max": 0.0},
        {"P0": -1.0},
        {"P0": (1.0, 0.0)},
        {"P0": (1.0, 2.0, 3.0)},
        {"tau_scale": (1.0, 0.0, 1.0)},
        {"tau_scale": (1.0, 1.0)},
        {"Q": np.ones(5)},
        {"R": -1.0},
    ],
)
def test_bad_parameters_raise_package_errors(puma, options):
    with pytest.raises(InvalidParameterError):
        AdaptiveResidual(puma.copy(), **options)


def test_unknown_choices_raise_unknown_name(puma):
    with pytest.raises(UnknownNameError):
        AdaptiveResidual(puma.copy(), correction="A")
    with pytest.raises(UnknownNameError):
        AdaptiveResidual(puma.copy(), discretization="tustin")
    with pytest.raises(UnknownNameError):
        AdaptiveResidual(puma.copy(), units="furlong")


def test_rls_bad_sizes():
    with pytest.raises(InvalidParameterError):
        ResidualRLS(0, 1)
    with pytest.raises(InvalidParameterError):
        ResidualRLS(2, -1)
