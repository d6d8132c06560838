"""Tests of ``pinadapt.controllers.adaptive`` (the paper's controller) and of the one-step gain of Eq. (23).

Oracles: a direct minimization of Eq. (21) (scipy.optimize.minimize, and the normal equations); an offline
replay of Eqs. (14)-(15) from the arrays of a run (the order of Figure 2's steps 7-9, with the applied torque);
the PD baseline on the paper's set-up.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize

import pinadapt
from delayed import Delayed
from pinadapt.controllers import PaperAdaptive
from pinadapt.controllers.base import one_step_cost, one_step_gain
from pinadapt.exceptions import InvalidParameterError, UnknownNameError
from pinadapt.identification import perturbation_rls, split_AB
from replicas import replicas

PAYLOADS = (0.0, 1.15, 2.3)  # the paper's three loads [kg]


@pytest.fixture(scope="module")
def pd_runs():
    return {m: pinadapt.run(compare=False, controller="pd", payload=m) for m in PAYLOADS}


@pytest.fixture(scope="module")
def deg_replicas():
    """The paper's controller in degrees at each load: 11 replicas (tests/replicas.py), the first the run itself.

    Rounding-sensitive: on this machine 2 of 101 replicas at 2.3 kg end at 12-40 deg (worse than PD), the others
    near 0.1 deg; a property of these runs is asserted over the replicas (median), never of one of them.
    """
    return {
        m: replicas(lambda m=m: pinadapt.run(compare=False, controller="adaptive", payload=m, options={"units": "deg"}))
        for m in PAYLOADS
    }


@pytest.fixture(scope="module")
def deg_runs(deg_replicas):
    return {m: runs[0] for m, runs in deg_replicas.items()}


# ---------------------------------------------------------------------------------------------- Eq. (23)
def _random_problem(rng, n=3):
    A = np.eye(2 * n) + 0.1 * rng.standard_normal((2 * n, 2 * n))
    B = rng.standard_normal((2 * n, n))
    L = rng.standard_normal((2 * n, 2 * n))
    Q = L @ L.T + 0.1 * np.eye(2 * n)
    R = np.diag(rng.uniform(0.1, 2.0, n))
    return A, B, Q, R, rng.standard_normal(2 * n)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_one_step_gain_minimizes_eq_21(seed):
    """u = -K x with K of Eq. (23) is the minimizer of J_2 (Eq. 21): it matches BFGS on J_2 (gradient tolerance
    1e-10, so u to ~1e-7) and the normal equations (B'QB + R) u = -B'QA x solved directly (1e-12)."""
    A, B, Q, R, x = _random_problem(np.random.default_rng(seed))
    u_star = -one_step_gain(A, B, Q, R) @ x
    res = scipy.optimize.minimize(lambda u: one_step_cost(A, B, Q, R, x, u), np.zeros(3), method="BFGS", tol=1e-12)
    np.testing.assert_allclose(u_star, res.x, atol=1e-6 * max(1.0, np.abs(u_star).max()))
    assert one_step_cost(A, B, Q, R, x, u_star) <= res.fun + 1e-12
    u_normal = np.linalg.solve(B.T @ Q @ B + R, -B.T @ Q @ A @ x)
    np.testing.assert_allclose(u_star, u_normal, rtol=1e-12, atol=1e-12)


def test_one_step_gain_with_the_papers_tiny_R():
    """With R = 1e-6 I and a 1 ms model (W = R + B'QB badly scaled) Eq. (23) still solves the normal equations
    to 1e-9 relative."""
    rng = np.random.default_rng(7)
    T = 1e-3
    Minv = np.linalg.inv(np.diag([3.0, 2.0, 0.5]) + 0.1 * np.ones((3, 3)))
    A = np.eye(6) + T * np.block([[np.zeros((3, 3)), np.eye(3)], [rng.standard_normal((3, 6))]])
    B = np.vstack((0.5 * T**2 * Minv, T * Minv))
    Q, R, x = 0.1 * np.eye(6), 1e-6 * np.eye(3), rng.standard_normal(6)
    u = -one_step_gain(A, B, Q, R) @ x
    residual = (B.T @ Q @ B + R) @ u + B.T @ Q @ A @ x
    assert np.linalg.norm(residual) <= 1e-9 * np.linalg.norm(B.T @ Q @ A @ x)


# ---------------------------------------------------------------------------------------------- Figure 2
@pytest.mark.rounding
def test_run_follows_figure_2_with_the_applied_torque():
    """Replaying Eqs. (14)-(15) offline from the run's arrays, with x(k) = S (q(k) - q_d(k), v(k) - v_d(k)) and
    du(k) = applied (saturated) torque - u_n(k), reproduces A_hat(k), B_hat(k) of every step (1e-9 relative),
    and du(k) = -K(k) x(k) with K(k) = Eq. (23) on them reproduces the feedback torque (1e-9 relative). The run
    is the 2.3 kg one in degrees, in which the plant saturates."""
    s = pinadapt.SimulationSettings(controller="adaptive", payload=2.3, options={"units": "deg"})
    setup = pinadapt.build(s)
    res = pinadapt.simulate(setup.controller, setup.plant, setup.reference)
    ctrl = setup.controller
    assert not res.diverged
    S = np.degrees(1.0)
    x = S * np.hstack((res.q - res.q_ref, res.v - res.v_ref))  # (N+1, 6)
    du = res.tau - ctrl.u_n[:-1]  # (N, 3) applied minus nominal
    np.testing.assert_array_equal(res.tau_ff, ctrl.u_n[:-1])
    rls = perturbation_rls(3)  # the paper's defaults, as the controller
    d = res.diagnostics
    for k in range(res.steps):
        if k > 0:
            rls.update(np.concatenate((x[k - 1], du[k - 1])), x[k])  # step 8 with dX[k], dU[k-1]
        A, B = split_AB(rls.Theta, 3)
        np.testing.assert_allclose(d["A_hat"][k], A, rtol=1e-9, atol=1e-9 * np.abs(A).max())
        np.testing.assert_allclose(d["B_hat"][k], B, rtol=1e-9, atol=1e-9 * np.abs(B).max())
        fb = -one_step_gain(A, B, ctrl.Q, ctrl.R) @ x[k]  # step 9
        np.testing.assert_allclose(res.tau_fb[k], fb, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(fb).max()))


@pytest.mark.rounding
@pytest.mark.parametrize(
    "options",
    [{"units": "deg"}, {"units": "si", "Q": (0.1 * np.eye(6) + 0.01).tolist(), "R": [1e-6, 2e-6, 5e-7]}],
    ids=["diagonal-Q", "full-Q"],
)
def test_feedback_is_the_textbook_eq_23(options):
    """The step's rearranged Eq. (23) (C = (-Q B)' [A B], W = R - C_B', -K from the solve, du = (-K) x; a diagonal
    Q as a row scaling) gives the torques of the textbook expressions K = solve(R + B' (Q B), (Q B)' A),
    du = -K x on the identified A(k), B(k), for a diagonal and a full Q, to 1e-13 relative (of the largest term
    |K| |x|): the two order their sums differently, and another BLAS kernel rounds either by a few ulp, so equality
    bit for bit (which holds with this machine's kernel) is not a property of the arithmetic."""
    s = pinadapt.SimulationSettings(controller="adaptive", payload=2.3, duration=0.3, options=options)
    setup = pinadapt.build(s)
    res = pinadapt.simulate(setup.controller, setup.plant, setup.reference)
    ctrl, d = setup.controller, res.diagnostics
    x = ctrl.scale * np.hstack((res.q - res.q_ref, res.v - res.v_ref))
    for k in range(res.steps):
        A, B = d["A_hat"][k], d["B_hat"][k]
        QB = ctrl.Q @ B
        K = np.linalg.solve(ctrl.R + B.T @ QB, QB.T @ A)
        scale = np.abs(K).max() * np.abs(x[k]).max()
        np.testing.assert_allclose(res.tau_fb[k], -(K @ x[k]), rtol=1e-13, atol=1e-13 * scale)


def test_a_copy_in_the_middle_of_a_run_continues_as_the_original():
    import copy

    s = pinadapt.SimulationSettings(controller="adaptive", payload=2.3, duration=0.2, options={"units": "deg"})
    setup = pinadapt.build(s)
    res = pinadapt.simulate(setup.controller, setup.plant, setup.reference)
    ctrl = setup.controller
    ctrl.reset(setup.reference)
    for k in range(100):
        ctrl.compute(k, res.q[k], res.v[k])
        ctrl.observe(k, res.tau[k])
    twin = copy.deepcopy(ctrl)
    for k in range(100, res.steps):
        for c in (ctrl, twin):
            ff, fb = c.compute(k, res.q[k], res.v[k])
            c.observe(k, res.tau[k])
            np.testing.assert_array_equal(fb, res.tau_fb[k])


# ---------------------------------------------------------------------------------------------- the paper's claim
@pytest.mark.rounding
def test_deg_units_beat_pd_on_every_joint_for_every_payload(pd_runs, deg_replicas):
    """The paper's Table 1 claim, at T = 1 ms with the torques saturated at the rated limits: the adaptive
    controller with the state in degrees has a smaller max error than PD on every joint, for 0, 1.15, 2.3 kg, in
    the median of 11 replicas (a diverged replica counts as infinitely bad); most replicas complete. One replica
    may end far worse than PD (a few in a hundred do at 2.3 kg), so no single run is asserted."""
    for m in PAYLOADS:
        pd = pinadapt.compute_metrics(pd_runs[m]).max_error_deg
        runs = deg_replicas[m]
        assert sum(r.diverged for r in runs) <= len(runs) // 4, [r.reason for r in runs if r.diverged]
        assert all(r.settings["saturate"] is True for r in runs)
        errs = np.array([np.inf if r.diverged else pinadapt.compute_metrics(r).max_error_deg for r in runs])
        ad = np.median(errs, axis=0)
        for j in range(3):
            assert ad[j] < pd[j], f"payload {m} kg, joint {j + 1}: adaptive median {ad[j]:.4f} deg >= PD {pd[j]:.4f}"


@pytest.mark.rounding
def test_literal_si_reading_is_worse_than_deg_under_load(deg_replicas):
    """The units question: read literally in SI, the one-step criterion has almost no position action, and
    under a load the error is larger than in degrees on every joint (the SI numbers are in docs/adaptive.md);
    degrees as the median of 11 replicas, as one replica in degrees may end far off."""
    for m in (1.15, 2.3):
        si = pinadapt.compute_metrics(pinadapt.run(controller="adaptive", payload=m)).max_error_deg
        errs = [np.inf if r.diverged else pinadapt.compute_metrics(r).max_error_deg for r in deg_replicas[m]]
        deg = np.median(errs, axis=0)
        assert all(a > b for a, b in zip(si, deg, strict=True)), (m, si, deg)


# ---------------------------------------------------------------------------------------------- diagnostics
@pytest.mark.rounding
def test_diagnostics_every_step(deg_runs):
    """trace_P, P's eigenvalue range, cond_W, K_norm, A_hat, B_hat, the prediction error and the guard flag are
    there for every step (finite; the prediction error from step 1, when the first update happens), with the
    paper's start: trace(P(0)) = 9 x 1500, A(0) = 0.5 I."""
    res = deg_runs[2.3]
    d = res.diagnostics
    N = res.steps
    shapes = {
        "trace_P": (N,),
        "P_eig_min": (N,),
        "P_eig_max": (N,),
        "cond_W": (N,),
        "K_norm": (N,),
        "A_hat": (N, 6, 6),
        "B_hat": (N, 6, 3),
        "prediction_error": (N,),
        "guard_active": (N,),
    }
    for key, shape in shapes.items():
        assert d[key].shape == shape, key
        vals = d[key][1:] if key == "prediction_error" else d[key]
        assert np.all(np.isfinite(vals)), key
    assert d["trace_P"][0] == pytest.approx(9 * 1500.0)
    np.testing.assert_array_equal(d["A_hat"][0], 0.5 * np.eye(6))
    assert np.all(d["cond_W"] >= 1.0) and np.all(d["P_eig_min"] > 0) and np.all(d["P_eig_max"] <= d["trace_P"])
    assert not d["guard_active"].any()  # guard 'none'
    assert d["trace_P"][-1] > 1e3 * d["trace_P"][0]  # the windup the guard study is about


@pytest.mark.rounding
def test_trace_guard_bounds_trace_P_in_the_closed_loop():
    """With guard='trace' and its default bound, trace(P) never exceeds the bound on the paper's motion (it
    would grow to ~1e9 without it), and the controller still beats PD at 2.3 kg on every joint."""
    from pinadapt.identification import DEFAULT_TRACE_MAX

    res = pinadapt.run(compare=False, controller="adaptive", payload=2.3, options={"units": "deg", "guard": "trace"})
    d = res.diagnostics
    assert np.all(d["trace_P"] <= DEFAULT_TRACE_MAX * (1 + 1e-12))
    assert d["guard_active"].any()
    assert res.settings["trace_max"] == DEFAULT_TRACE_MAX
    pd = pinadapt.compute_metrics(pinadapt.run(compare=False, controller="pd", payload=2.3)).max_error_deg
    ad = pinadapt.compute_metrics(res).max_error_deg
    assert all(a < b for a, b in zip(ad, pd, strict=True))


@pytest.mark.rounding
def test_default_trace_guard_keeps_P_positive_definite_through_a_hold():
    """The paper's r = 0.95 in degrees, 1 s motion + 5 s hold at 2.3 kg (without a guard P winds up during the hold
    until rounding can make it indefinite; when, is rounding-sensitive: docs/adaptive.md): with the default trace
    bound trace(P) stays bounded, P positive definite with eps * trace(P) far (> 1e3 x) below its smallest
    eigenvalue, and the run completes."""
    res = pinadapt.run(controller="adaptive", payload=2.3, duration=6.0, options={"units": "deg", "guard": "trace"})
    d = res.diagnostics
    assert not res.diverged, res.reason
    assert np.all(d["P_eig_min"] > 1e3 * np.finfo(float).eps * d["trace_P"])  # measured: > 2e4


# ---------------------------------------------------------------------------------------------- divergence
@pytest.mark.rounding
def test_diverging_run_stops_with_reason_and_step():
    """Forgetting 0.5 and no guard: P doubles every step in unexcited directions until rounding in Eq. (15)
    makes it indefinite; the run stops there, with the reason and the step, finite before and NaN after it.
    Where it stops is rounding-sensitive (over replicas, between about 0.6 s, inside the motion, and 1.1 s), so
    every one of 5 replicas is asserted to stop so, within the 2 s run."""
    runs = replicas(
        lambda: pinadapt.run(controller="adaptive", duration=2.0, options={"units": "deg", "forgetting": 0.5}), 5
    )
    for res in runs:
        assert res.diverged
        assert "RLS covariance" in res.reason and f"step {res.steps} " in res.reason, res.reason
        assert 0 < res.steps < 2000
        assert np.isnan(res.diagnostics["trace_P"][res.steps])
        assert np.all(np.isfinite(res.diagnostics["trace_P"][: res.steps]))
        assert np.all(np.isnan(res.tau[res.steps :]))
        assert np.all(np.isfinite(res.tau[: res.steps]))


@pytest.mark.rounding
def test_the_guard_keeps_the_same_run_alive():
    res = pinadapt.run(
        compare=False,
        controller="adaptive",
        duration=2.0,
        options={"units": "deg", "forgetting": 0.5, "guard": "trace"},
    )
    assert not res.diverged, res.reason


# ---------------------------------------------------------------------------------------------- bad parameters
@pytest.fixture(scope="module")
def nominal():
    return pinadapt.load_robot("puma3")


@pytest.mark.parametrize(
    ("options", "name"),
    [
        ({"forgetting": 0.0}, "forgetting"),
        ({"forgetting": 1.5}, "forgetting"),
        ({"Q": -0.1}, "Q"),
        ({"Q": np.diag([1, 1, 1, 1, 1, 0.0])}, "Q"),
        ({"R": 0.0}, "R"),
        ({"R": np.array([[1.0, 2.0], [2.0, 1.0]])}, "R"),
        ({"R": np.array([[1.0, 2.0, 0], [2.0, 1.0, 0], [0, 0, 1]])}, "R"),
        ({"P0": -1.0}, "P0"),
        ({"trace_max": -1.0, "guard": "trace"}, "trace_max"),
    ],
)
def test_bad_numbers_are_refused_by_name(nominal, options, name):
    with pytest.raises(InvalidParameterError) as exc:
        pinadapt.make_controller("adaptive", nominal, **options)
    assert exc.value.name == name


@pytest.mark.parametrize(("options", "kind"), [({"guard": "clip"}, "guard"), ({"units": "rad"}, "units")])
def test_unknown_names_are_refused_with_the_choices(nominal, options, kind):
    with pytest.raises(UnknownNameError) as exc:
        pinadapt.make_controller("adaptive", nominal, **options)
    assert exc.value.kind == kind
    with pytest.raises(UnknownNameError):
        pinadapt.run(compare=False, controller="adaptive", options=options)


# ---------------------------------------------------------------------------------------------- delayed loop
@pytest.fixture(scope="module")
def delayed_setup():
    """The paper's case at 5 ms over 0.6 s (the literal controller diverges at 0.24 s with one period of delay)."""
    return pinadapt.build(pinadapt.SimulationSettings(payload=2.3, period=5e-3, duration=0.6))


def test_aligned_without_delay_is_the_paper_bit_for_bit(delayed_setup):
    s = delayed_setup
    a = pinadapt.simulate(PaperAdaptive(s.nominal, units="deg"), s.plant, s.reference)
    b = pinadapt.simulate(PaperAdaptive(s.nominal, units="deg", aligned=True, delay=0), s.plant, s.reference)
    np.testing.assert_array_equal(a.tau, b.tau)


def test_time_aligned_rls_survives_a_delay_the_paper_does_not(delayed_setup):
    """One period of delay: the literal algorithm (the default, whatever the delay) diverges; identifying with
    time-aligned data and predicting over the delay keeps the error small (measured 0.17 0.08 1.0 deg over the
    whole motion; asserted below 3 deg here, over 0.6 s)."""
    s = delayed_setup
    literal = pinadapt.simulate(Delayed(PaperAdaptive(s.nominal, units="deg", delay=1), 1), s.plant, s.reference)
    aligned = pinadapt.simulate(
        Delayed(PaperAdaptive(s.nominal, units="deg", aligned=True, delay=1), 1), s.plant, s.reference
    )
    assert literal.diverged
    assert not aligned.diverged, aligned.reason
    assert np.degrees(np.abs(aligned.error).max()) < 3.0
