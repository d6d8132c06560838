"""Tests of ``pinadapt.controllers.preview``, the saturation preview of ``adaptive-residual``.

Oracles: the planner's box-constrained LQ against the exhaustive enumeration of the active sets of a tiny case
(a double integrator, 3 blocks, its quadratic cost read off by simulation; to 1e-8 relative), and without active
bounds against the unconstrained minimiser; the forecast's fit recovers an exact line to 1e-12 and ignores an
outlier; a run where no clipping is ever forecast is the controller without the option bit for bit; on the
saturation-bound case (1 ms, one period of delay, PUMA 560 friction and armature, the Pinocchio plant) the preview
is what brings the worst joint from that of the reference-tracking controllers (0.418 deg measured without it) to
at most plain `dob`'s (0.246 deg measured; 0.188 deg with the preview), while saturating no more than PD's
allowance (1.1 x PD's + 2). The gates of a new plan, on a unit double integrator with a forecast window (exact
counts of solves): none through an identified input matrix that is not positive definite, none inside the window,
none after a rejected plan until a forecast without clipping.
"""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest

from doc_blocks import run_block
from pinadapt import SimulationSettings, build, run_setup
from pinadapt.controllers.preview import box, column_median, fit_offset, plan_deviation
from pinadapt.experiments import real_loop as rl
from pinadapt.metrics import compute_metrics


def _double_integrator(H: int, T: float = 0.1):
    A = np.broadcast_to(np.array([[1.0, T], [0.0, 1.0]]), (H, 2, 2))
    B = np.broadcast_to(np.array([[0.5 * T * T], [T]]), (H, 2, 1))
    return A, B


def _cost(w_blocks, A, B, P, Q, R, x0, block):
    """The plan's cost by simulation (the oracle: no condensation)."""
    x, J = x0.copy(), 0.0
    for i in range(len(A)):
        w = np.atleast_1d(w_blocks[i // block])
        J += x @ Q @ x + w @ R @ w
        x = A[i] @ x + B[i] @ w
    return J + x @ P @ x


def test_the_plan_is_the_box_constrained_optimum_of_a_tiny_case():
    H, block = 6, 2
    A, B = _double_integrator(H)
    Q, R, P = np.diag([10.0, 0.5]), np.array([[0.01]]), np.diag([40.0, 2.0])
    x0 = np.array([1.0, 0.5])
    low = np.full((H, 1), -0.8)
    high = np.linspace(0.3, 1.0, H)[:, None]  # a block's bound: its tightest step's
    lo, hi = np.array([-0.8] * 3), high[::block, 0].copy()
    X, W, active = plan_deviation(A, B, P, Q, R, x0, low, high, block)
    # The cost's Hessian and gradient read off by simulation (exact for a quadratic), then every active set.
    m = 3
    J0 = _cost(np.zeros(m), A, B, P, Q, R, x0, block)
    eye = np.eye(m)
    g = np.array([(_cost(e, A, B, P, Q, R, x0, block) - _cost(-e, A, B, P, Q, R, x0, block)) / 2 for e in eye])
    Hs = np.array([[_cost(eye[i] + eye[j], A, B, P, Q, R, x0, block) - _cost(eye[i], A, B, P, Q, R, x0, block)
                    - _cost(eye[j], A, B, P, Q, R, x0, block) + J0 for j in range(m)] for i in range(m)])  # fmt: skip
    best, best_w = np.inf, None
    for states in itertools.product((-1, 0, 1), repeat=m):
        w = np.where(np.array(states) < 0, lo, np.where(np.array(states) > 0, hi, 0.0))
        free = np.array(states) == 0
        if free.any():
            fixed = ~free
            w[free] = np.linalg.solve(Hs[np.ix_(free, free)], -(g[free] + Hs[np.ix_(free, fixed)] @ w[fixed]))
        if np.all(w >= lo - 1e-12) and np.all(w <= hi + 1e-12):
            J = _cost(w, A, B, P, Q, R, x0, block)
            if J < best:
                best, best_w = J, w
    assert active
    np.testing.assert_allclose(W[::block, 0], best_w, rtol=1e-8, atol=1e-10)
    assert _cost(W[::block, 0], A, B, P, Q, R, x0, block) == pytest.approx(best, rel=1e-10)
    # the planned deviation is the model's response to the planned torque
    x = x0.copy()
    for i in range(H):
        np.testing.assert_allclose(X[i], x, atol=1e-12)
        x = A[i] @ x + B[i] @ W[i]


def test_without_active_bounds_the_plan_is_the_unconstrained_minimiser():
    H = 5
    A, B = _double_integrator(H)
    Q, R, P = np.diag([1.0, 0.1]), np.array([[0.1]]), np.diag([5.0, 1.0])
    x0 = np.array([0.2, -0.1])
    inf = np.full((H, 1), np.inf)
    X, W, active = plan_deviation(A, B, P, Q, R, x0, -inf, inf)
    assert not active
    J = lambda w: _cost(w, A, B, P, Q, R, x0, 1)  # noqa: E731
    for i in range(H):  # stationary: every directional derivative 0 (central differences, exact for a quadratic)
        e = np.eye(H)[i] * 1e-3
        assert (J(W[:, 0] + e) - J(W[:, 0] - e)) / 2e-3 == pytest.approx(0.0, abs=1e-8)


def test_the_forecast_fit_recovers_a_line_and_drops_an_outlier():
    v = np.linspace(0.0, 2.0, 40)[:, None] * np.array([1.0, -1.0])
    d = np.array([30.0, -5.0]) + np.array([8.0, 2.0]) * v
    used = np.ones_like(d, dtype=bool)
    a, b = fit_offset(d, v, used, np.zeros(2))
    np.testing.assert_allclose(a, [30.0, -5.0], atol=1e-12)
    np.testing.assert_allclose(b, [8.0, 2.0], atol=1e-12)
    d[3, 0] += 100.0  # the identification's start, say
    a, b = fit_offset(d, v, used, np.zeros(2))
    np.testing.assert_allclose([a[0], b[0]], [30.0, 8.0], atol=1e-9)
    used[:30, 1] = False  # too few unclipped samples of joint 2: no forecast
    assert fit_offset(d, v, used, np.zeros(2)) is None


def test_the_box_mirrors_an_unobserved_side():
    high, low = box(np.array([-np.inf, -5.0, -np.inf]), np.array([97.6, np.inf, np.inf]))
    np.testing.assert_array_equal(high, [97.6, 5.0, np.inf])
    np.testing.assert_array_equal(low, [-97.6, -5.0, -np.inf])


def _run(options, **kw):
    setup = build(SimulationSettings(controller="adaptive-residual", payload=2.3, options=options, **kw))
    return run_setup(setup, compare=False), setup.controller


def test_a_run_where_no_clipping_is_forecast_is_the_controller_without_the_preview_bit_for_bit():
    """5 ms, puma560, the motion over 2 s: torques are clipped at the identification's start (the limits become
    known), the motion itself never needs more than the limits (no clipping forecast)."""
    kw = dict(period=5e-3, effects="puma560", motion_duration=2.0)
    plain, _ = _run({}, **kw)
    with_preview, ctrl = _run({"preview": True}, **kw)
    assert ctrl._limits.known and ctrl._preview.solves == 0  # the forecast ran and found nothing to plan
    np.testing.assert_array_equal(with_preview.tau, plain.tau)
    np.testing.assert_array_equal(with_preview.q_true, plain.q_true)


def test_the_preview_spreads_the_infeasible_window_and_ends_below_plain_dob():
    """The docs' example as written (1 ms, D = 1, puma560, the Pinocchio plant): measured 0.188 deg with the preview
    against plain dob's 0.246 (0.418 without the preview); asserted: at most dob's worst joint (no tolerance: a
    margin of 0.06 deg measured), below PD / 5 on every joint and within PD's saturation allowance."""
    res = run_block("real_loop_controllers.md", '"preview": True')["res"]
    assert not res.diverged, res.reason
    ours = compute_metrics(res)
    case = rl.LoopCase(1e-3, 1, "puma560")
    dob, pd = rl.run_case(case, "dob"), rl.run_case(case, "pd")
    assert max(ours.max_error_deg) <= dob.worst_deg
    assert ours.saturated_steps <= 1.1 * pd.saturated_steps + 2
    assert all(a < p / 5 for a, p in zip(ours.max_error_deg, pd.max_error_deg, strict=True))


def _window_preview(**kw):
    """A unit double integrator (T = 10 ms) whose reference needs 1.5 N m over steps 120-130 against limits of
    +-1 N m (0.5 N m elsewhere), the residual torque d = 0 (the forecast is u_n itself)."""
    from pinadapt.controllers.anti_windup import ObservedLimits
    from pinadapt.controllers.preview import SaturationPreview

    N, T = 200, 0.01
    A, B = _double_integrator(N + 1, T)
    u_n = np.full((N + 1, 1), 0.5)
    u_n[120:131] = 1.5
    v_ref = np.linspace(0.0, 1.0, N + 1)[:, None]
    P = np.broadcast_to(np.diag([100.0, 1.0]), (N + 1, 2, 2))
    pv = SaturationPreview(T, A, B, P, np.diag([10.0, 0.1]), np.array([[1e-3]]), u_n, v_ref, **kw)
    pv.used[:] = True  # (every past sample unclipped, d = 0)
    lim = ObservedLimits(1)
    lim.low[:], lim.high[:], lim.known = -1.0, 1.0, True
    return pv, lim, B


def test_no_plan_starts_through_an_identified_input_matrix_that_is_not_positive_definite():
    """A drifted identification, B_e = B - 2 B (the velocity gain -T): the gated preview starts no plan; ungated,
    it plans the same window through that gain."""
    Theta = np.zeros((2, 2))  # [c'; dB'] with tau_s = 1: dB = -2 B(k)
    for gated, solves in ((True, 0), (False, 1)):
        pv, lim, B = _window_preview(gated=gated)
        Theta[1] = -2.0 * B[100, :, 0]
        pv.shape(100, np.zeros(2), lim, Theta, np.ones(1))
        assert pv.solves == solves and pv.skipped == 1 - solves
    pv, lim, B = _window_preview()
    pv.shape(100, np.zeros(2), lim, np.zeros((2, 2)), np.ones(1))  # the nominal gain: a plan
    assert pv.solves == 1 and pv.X is not None


def test_no_plan_starts_inside_the_window():
    """At step 120 the forecast torque already exceeds the limit: no lead can be built and the arm lags by what
    the plan would not know, so the gated preview starts none (ungated, it plans from there)."""
    for gated, solves in ((True, 0), (False, 1)):
        pv, lim, _ = _window_preview(gated=gated)
        pv.shape(120, np.zeros(2), lim, np.zeros((2, 2)), np.ones(1))
        assert pv.solves == solves


def test_a_rejected_plan_latches_the_preview_until_a_forecast_without_clipping():
    """With a deviation bound no plan meets (1e-12 rad) the first plan is rejected; the next checks of the same
    window start none (no solve), and the first forecast without clipping (past the window) releases the latch."""
    pv, lim, _ = _window_preview(max_deviation=1e-12)
    Theta, tau_s = np.zeros((2, 2)), np.ones(1)
    pv.shape(100, np.zeros(2), lim, Theta, tau_s)
    assert (pv.solves, pv.rejected, pv.latched) == (1, 1, True)
    for k in range(101, 131):
        pv.shape(k, np.zeros(2), lim, Theta, tau_s)
    assert pv.solves == 1 and pv.skipped == 30 and pv.X is None
    pv.shape(131, np.zeros(2), lim, Theta, tau_s)  # the window is behind: nothing forecast
    assert not pv.latched and pv.solves == 1


def test_the_preview_is_the_default_with_a_delay_and_off_without_one(puma):
    """``preview=None`` (the default): on with a delay D >= 1, off with D = 0 (today's controller) and with the
    payload prior; an explicit value wins; anything but True, False or None is refused."""
    from pinadapt.controllers import AdaptiveResidual
    from pinadapt.exceptions import InvalidParameterError

    arm = puma.copy()
    assert AdaptiveResidual(arm, delay=1).preview is True
    assert AdaptiveResidual(arm, delay=2).settings()["preview"] is True
    assert AdaptiveResidual(arm).preview is False
    assert "preview" not in AdaptiveResidual(arm).settings()
    assert AdaptiveResidual(arm, prior="payload-mass").preview is False
    assert AdaptiveResidual(arm, delay=1, preview=False).preview is False
    assert AdaptiveResidual(arm, preview=True).preview is True
    with pytest.raises(InvalidParameterError, match="preview"):
        AdaptiveResidual(arm, delay=1, preview="yes")


def test_column_median_is_nanmedian_to_the_bit():
    """column_median(r, used) equals np.nanmedian(np.where(used, r, nan), axis=0) exactly: odd and even counts,
    ties, NaN and inf entries, a column with nothing used (NaN, as nanmedian, with its warning)."""
    rng = np.random.default_rng(3)
    for trial in range(300):
        M, n = int(rng.integers(1, 120)), int(rng.integers(1, 5))
        r = np.abs(rng.standard_normal((M, n))) * 10.0 ** rng.integers(-3, 3)
        if trial % 3 == 0:
            r = np.round(r, 1)  # ties
        if trial % 7 == 0:
            r[rng.integers(0, M)] = np.nan
        if trial % 11 == 0:
            r[rng.integers(0, M), 0] = np.inf
        used = rng.random((M, n)) < 0.7
        if trial % 13 == 0:
            used[:, -1] = False
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            expected = np.nanmedian(np.where(used, r, np.nan), axis=0)
            got = column_median(r, used)
        assert got.tobytes() == expected.tobytes(), (trial, got, expected)


def test_applied_torques_that_no_box_explains_start_no_plan():
    """Limits learned as low 0.5 > high 0.4 N m (applied torques off the command on both sides, as a torque
    quantizer or a mismatched replay reports them): no plan and an event, not an exception; the plan itself
    refuses an empty box with the blocks named. (Ungated: the gates stop a new plan there; a plan being followed
    is re-solved without them.)"""
    from pinadapt.exceptions import InvalidParameterError

    pv, lim, _ = _window_preview(gated=False)
    lim.low[:], lim.high[:] = 0.5, 0.4
    e, w = pv.shape(100, np.zeros(2), lim, np.zeros((2, 2)), np.ones(1))
    assert w is None and pv.solves == 0 and pv.X is None
    assert pv.events == [(100, "no torque box", pytest.approx(np.nan, nan_ok=True))]
    A, B = _double_integrator(4)
    with pytest.raises(InvalidParameterError, match=r"empty torque box in blocks \[0\]"):
        plan_deviation(A, B, np.eye(2), np.eye(2), np.eye(1), np.zeros(2), np.array([[-1.0], [1.0], [-1.0], [-1.0]]),
                       np.array([[1.0], [0.5], [1.0], [1.0]]), block=2)  # fmt: skip
