"""Tests of ``pinadapt.controllers.residual_delay`` and of ``adaptive-residual`` with a known loop delay.

Oracles: a synthetic linear system whose residual is known exactly (the aligned residual must return it and the
prediction must reproduce the true state); the delayed loop (``tests/delayed.py``, the shared delay convention)
against PD; ``delay=0`` against the controller without the option.
"""

from __future__ import annotations

import numpy as np
import pytest

import pinadapt
from delayed import Delayed
from pinadapt.controllers import AdaptiveResidual, make_controller
from pinadapt.controllers.residual_delay import DelayCompensation, delay_input_weight
from pinadapt.exceptions import InvalidParameterError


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


@pytest.fixture(scope="module")
def loop():
    """The paper's case at 5 ms over the first 0.6 s (the acceleration switch included), built once."""
    return pinadapt.build(pinadapt.SimulationSettings(payload=2.3, period=5e-3, duration=0.6))


@pytest.fixture(scope="module")
def whole():
    """The paper's case at 5 ms, the whole motion."""
    return pinadapt.build(pinadapt.SimulationSettings(payload=2.3, period=5e-3))


@pytest.mark.parametrize("delay", [1, 2])
def test_knowing_the_delay_keeps_the_loop_below_pd_over_5(whole, delay):
    """With D = 1, 2 the controller that knows its delay stays below PD / 5 on every joint over the whole motion
    (measured: 0.067 0.042 0.094 deg and 0.16 0.091 0.215 deg, the LQ's bandwidth set by the dead time, against
    PD's 1.9 2.1 25 deg and 2.1 2.8 26: at most 0.38 of PD / 5)."""
    loop = whole
    ctrl = Delayed(AdaptiveResidual(loop.nominal, delay=delay), delay)
    res = pinadapt.simulate(ctrl, loop.plant, loop.reference)
    pd = pinadapt.simulate(Delayed(make_controller("pd", loop.nominal), delay), loop.plant, loop.reference)
    assert not res.diverged, res.reason
    e, e_pd = np.abs(res.error).max(axis=0), np.abs(pd.error).max(axis=0)
    assert np.all(e < e_pd / 5), (np.degrees(e), np.degrees(e_pd))


def test_rank_guard_falls_back_to_the_nominal_input_matrix(loop):
    """An identified dB = -B tau_s (B_e = 0, no control authority left) trips the guard: the cancellation is then
    -G(k) c_e through the nominal B, finite."""
    ctrl = AdaptiveResidual(loop.nominal, delay=1)
    ctrl.reset(loop.reference)
    n = ctrl.n
    ctrl.rls.Theta[1:, :] = -(ctrl.B[0] * ctrl.tau_s[None, :]).T  # dB' rows
    ctrl.rls.Theta[0, :] = 1e-3
    x = np.zeros(2 * n)
    du = ctrl._act(0, ctrl.samples[0], x, ctrl.samples[0].u_n)
    assert ctrl._guarded[0]
    assert np.all(np.isfinite(du))


def test_delay_zero_is_the_controller_without_the_option(loop):
    """delay=0 takes the original path: the same torques bit for bit as a controller built without it."""
    a = pinadapt.simulate(AdaptiveResidual(loop.nominal), loop.plant, loop.reference)
    b = pinadapt.simulate(AdaptiveResidual(loop.nominal, delay=0), loop.plant, loop.reference)
    np.testing.assert_array_equal(a.tau, b.tau)
    assert "rank_guarded" not in a.diagnostics


@pytest.mark.parametrize(
    "options, fragment",
    [
        ({"delay": -1}, "delay"),
        ({"delay": 1.5}, "delay"),
        ({"delay": 1, "prior": "payload-mass"}, "not delay-aware"),
        ({"rank_guard": -0.1}, "rank_guard"),
        ({"rank_guard": 2.0}, "rank_guard"),
    ],
)
def test_bad_options(puma, options, fragment):
    with pytest.raises(InvalidParameterError, match=fragment):
        AdaptiveResidual(puma, **options)


def _assumed(T, D, assumed, effects=None, **options):
    return pinadapt.run(
        pinadapt.SimulationSettings(
            controller="adaptive-residual", payload=2.3, period=T, delay=D, effects=effects,
            options={"delay": assumed, **options},
        ),
        compare=False,
    )  # fmt: skip


@pytest.mark.parametrize("assumed", [0, 2])
def test_a_delay_assumed_one_period_off_corrects_itself(assumed):
    """1 ms, D = 1, PUMA 560 friction and armature: assuming 0 with the assumption fixed limit-cycles at the torque
    limits (185 saturated steps; 12-84 deg without the rank guard); with
    ``estimate_delay`` the true delay is adopted within the first 20 steps (measured: step 5 for 0, 8 for 2; the
    step moves by one with a 1-ulp start, hence the bound), the run does not diverge and stays below PD on every
    joint (measured 0.414 0.005 0.006 and 0.416 0.053 0.018 deg against PD's 11.6 15.9 34.6: a factor of 25 to
    5000, far beyond rounding; also with the start nudged by 1-3 ulp)."""
    res = _assumed(1e-3, 1, assumed, "puma560", estimate_delay=True)
    pd = pinadapt.run(controller="pd", payload=2.3, period=1e-3, delay=1, effects="puma560", compare=False)
    assert not res.diverged, res.reason
    delay = np.asarray(res.diagnostics["delay"])
    assert delay[0] == assumed and np.all(delay[20:] == 1), np.flatnonzero(np.diff(delay))
    e, e_pd = np.abs(res.error).max(axis=0), np.abs(pd.error).max(axis=0)
    assert np.all(e < e_pd), (np.degrees(e), np.degrees(e_pd))


@pytest.mark.parametrize("D", [0, 1])
def test_estimating_a_delay_that_is_right_changes_nothing(D):
    """When the assumed delay is the loop's, no candidate explains the data better: the active delay never changes
    and the torques are those without ``estimate_delay``, bit for bit (5 ms, D = 0: the controller without the
    delay option; D = 1: the delay-aware one, where the estimate is the default). The evidence closes: the
    neighbours are identified at a minority of the steps (measured: closed at step 22-23, reopened once by the
    monitor at step 102-103 and closed again 21 steps later, 43-44 of 200 steps open; bounds: closed by step 40,
    at most half the steps open)."""
    a = _assumed(5e-3, D, D, estimate_delay=False)
    b = _assumed(5e-3, D, D) if D else _assumed(5e-3, D, D, estimate_delay=True)
    np.testing.assert_array_equal(b.diagnostics["delay"], D)
    np.testing.assert_array_equal(a.tau, b.tau)
    assert "delay" not in a.diagnostics
    opened = np.asarray(b.diagnostics["delay_evidence_open"])
    assert opened[0] and not opened[:41].all() and opened.sum() <= len(opened) // 2, np.flatnonzero(np.diff(opened))


def test_the_estimate_is_the_default_with_an_assumed_delay(loop):
    """On with D >= 1, off with D = 0 (today's controller) and with the payload prior; recorded in the settings
    whenever D >= 1, so that a recorded run is rebuilt with the same choice."""
    assert AdaptiveResidual(loop.nominal, delay=1).estimate_delay is True
    assert AdaptiveResidual(loop.nominal).estimate_delay is False
    assert AdaptiveResidual(loop.nominal, prior="payload-mass").estimate_delay is False
    assert AdaptiveResidual(loop.nominal, delay=2, estimate_delay=False).settings()["estimate_delay"] is False
    assert "estimate_delay" not in AdaptiveResidual(loop.nominal).settings()


def test_estimate_delay_bad_values(loop):
    with pytest.raises(InvalidParameterError, match="estimate_delay"):
        AdaptiveResidual(loop.nominal, estimate_delay="yes")
    with pytest.raises(InvalidParameterError, match="estimate_delay"):
        AdaptiveResidual(loop.nominal, estimate_delay=True, prior="payload-mass")


def test_the_docs_example_of_the_self_correcting_assumption_runs():
    """The Python block of docs/real_loop_controllers.md that uses ``estimate_delay`` runs as written; the delay it
    adopts is the loop's and it does not diverge (1 ms, D = 1 assumed 0, puma560: measured 0.414 0.005 0.006 deg)."""
    from doc_blocks import run_block

    res = run_block("real_loop_controllers.md", "estimate_delay")["res"]
    assert not res.diverged, res.reason
    assert res.diagnostics["delay"][-1] == 1


def test_delay_estimator_adopts_the_true_delay_on_a_known_system():
    """x(i+1) = A x + B (tau - u_n) + c + dB tau / tau_s exactly, measured one period late, the controller assuming
    none: the candidate d = 1 explains the data (its a-priori errors vanish as its RLS identifies [c dB] exactly)
    and is adopted within the first 10 steps, once, and the RLS handed over (identified with that alignment, then
    fed by the adopted delay) ends at the true [c dB] (to 1e-8, entries ~1e-2; noise-free data, P0 = 1e6)."""
    from pinadapt.controllers.residual_delay import DelayEstimator
    from pinadapt.identification import ResidualRLS

    rng = np.random.default_rng(1)
    n, p, N = 2, 4, 60
    A = np.eye(p) + 0.05 * rng.standard_normal((N + 1, p, p))
    B = 0.1 * rng.standard_normal((N + 1, p, n))
    u_n = rng.standard_normal((N + 1, n))
    tau_s = np.array([2.0, 3.0])
    Theta_T = 0.01 * rng.standard_normal((p, 1 + n))  # [c dB]
    tau = rng.standard_normal((N + 1, n))  # a rich input: every alignment but the true one is told apart
    x = np.zeros((N + 1, p))
    for i in range(N):
        x[i + 1] = A[i] @ x[i] + B[i] @ (tau[i] - u_n[i]) + Theta_T @ np.concatenate(([1.0], tau[i] / tau_s))
    IAB = [np.concatenate((np.eye(p), -A[i], -B[i]), axis=1) for i in range(N + 1)]

    def make_rls():
        return ResidualRLS(p, n, P0=(1e6, 1e6))  # a prior that weighs nothing after a few samples

    est = DelayEstimator(0, (0, 1), N, make_rls, B, u_n, IAB, 1.0 / tau_s, n)
    rls, adopted = make_rls(), None
    for k in range(N):
        d, rls = est.choose(k, rls)
        if d == 1 and adopted is None:
            adopted = k
        measured = x[max(k - 1, 0)]  # the loop's delay: one period
        est.measure(k, lambda j, m=measured: m)
        # the active delay's own identification: d = 0 pairs the latest two measurements with tau(k - 1), d = 1
        # (once adopted) with tau(k - 2), the torque of the period they describe
        i = k - 1 - d
        if i >= 0 and k >= 1 + d:
            phi = np.concatenate(([1.0], tau[i] / tau_s))
            y = IAB[i] @ np.concatenate((measured, x[max(k - 2, 0)], tau[i] - u_n[i]))
            est.active_error(rls.update_inplace(phi, y), rls)
        est.record(k, tau[k])
    assert adopted is not None and adopted <= 10, est.J
    assert est.switches == [(adopted, 0, 1)]
    np.testing.assert_allclose(rls.Theta.T, Theta_T, atol=1e-8)


def test_a_closed_evidence_reopens_on_the_monitor_alone():
    """The evidence closes after CLOSE_AFTER compared steps with the active delay the better by 1 / ratio at each of
    the last ones (a synthetic case: neighbours' innovations 100 x the active's); closed, the neighbours are not
    fed; an active innovation mean above REOPEN_FACTOR x its level at the closing reopens it, the neighbours' RLS
    restarted from the active's [Theta P] and every J from 0."""
    from pinadapt.controllers.residual_delay import CLOSE_AFTER, REOPEN_FACTOR, DelayEstimator
    from pinadapt.identification import ResidualRLS

    n, p, N = 1, 2, 200
    B, u_n = np.zeros((N + 1, p, n)), np.zeros((N + 1, n))

    def make_rls():
        return ResidualRLS(p, n, P0=(1.0, 1.0))

    est = DelayEstimator(1, (0, 1, 2), N, make_rls, B, u_n, [None] * (N + 1), np.ones(n), n)
    active = make_rls()
    active.state[...] = np.arange(active.state.size, dtype=float).reshape(active.state.shape)
    active.denominator = 1.0
    small, large = np.full(p, 1e-3), np.full(p, 1.0)
    k = 0
    while est.open:
        est.choose(k, active)
        for d in (0, 2):
            est._add(d, large, active)
        est.active_error(small, active)
        k += 1
        assert k < 100
    n_min, n_hold = CLOSE_AFTER
    assert est.count == n_min and est.events == [(k - 1, "closed")]
    for _ in range(50):  # the same level: no alarm
        est.active_error(small, active)
        est.choose(k, active)
        k += 1
    assert not est.open
    est.active_error(np.sqrt(REOPEN_FACTOR * 4.0 * 50) * small, active)  # one innovation far above the level
    est.choose(k, active)
    assert est.open and est.events[-1] == (k, "reopened") and est.count == 0
    assert all(v == 0.0 for v in est.J.values())
    for d in (0, 2):
        np.testing.assert_array_equal(est._rls[d].state, active.state)
        assert est._rls[d] is not active


def test_a_replan_keeps_the_adopted_delay(loop):
    """Assuming 0 on a loop of 1 (5 ms, 0.6 s): the estimate adopts 1; a replan then assumes 1 (its candidates 0
    and 2), with the delay-aware prediction of one period."""
    ctrl = AdaptiveResidual(loop.nominal, delay=0, estimate_delay=True)
    res = pinadapt.simulate(Delayed(ctrl, 1), loop.plant, loop.reference)
    assert not res.diverged, res.reason
    assert res.diagnostics["delay"][-1] == 1
    ctrl.replan(loop.reference)
    assert ctrl.delay == 1 and ctrl._dc is not None and ctrl._dc.delay == 1
    assert ctrl._est is not None and ctrl._est.candidates == (0, 1, 2) and ctrl._est.active == 1


def test_the_input_weight_follows_the_dead_time():
    """R x max(1, ((D + 1/2) T / tau_0)^4), exactly; R itself (the same array) where the factor is 1 or D = 0."""
    R = np.diag([1e-6, 2e-6, 3e-6])
    assert delay_input_weight(R, 0, 1e-2) is R
    assert delay_input_weight(R, 2, 1e-3) is R  # dead time 2.5 ms = tau_0
    assert delay_input_weight(R, 1, 5e-3, None) is R
    np.testing.assert_allclose(delay_input_weight(R, 1, 5e-3), R * 81.0, rtol=1e-14)  # (7.5 / 2.5)^4
    np.testing.assert_allclose(delay_input_weight(R, 2, 1e-2, 5e-3), R * 625.0, rtol=1e-14)  # (25 / 5)^4


@pytest.mark.rounding
@pytest.mark.parametrize("D", [1, 2])
def test_a_bandwidth_that_follows_the_dead_time_keeps_the_saturation_to_pd_s(D):
    """5 ms, PUMA 560 friction and armature, Pinocchio plant: the infeasible window alone costs ~31 periods; with
    the LQ designed for no delay the identified input gain drifts (to 0.2-0.5 of the true one on joint 3) and the
    loop oscillates at the torque limits (measured 48 and 71 saturated steps for D = 1 and 2, 0.829 deg on joint
    3 with D = 2); with R scaled by the dead time 32 and 33, within PD's allowance 1.1 x 33 + 2 = 38.3 and
    1.1 x 34 + 2 = 39.4 by 6 steps, worst joint 0.36 deg. Asserted on 3 replicas (start nudged by 0, +-1 ulp):
    within the allowance, no joint at 0.5 deg or more, and with ``dead_time=None`` more saturated steps."""
    from replicas import replicas

    def make(options):
        return lambda: pinadapt.compute_metrics(pinadapt.run(controller="adaptive-residual", payload=2.3,
            period=5e-3, delay=D, effects="puma560", options=options, compare=False))  # fmt: skip

    pd = pinadapt.compute_metrics(pinadapt.run(controller="pd", payload=2.3, period=5e-3, delay=D, effects="puma560",
                                               compare=False))  # fmt: skip
    allowance = 1.1 * pd.saturated_steps + 2
    for m, before in zip(replicas(make({}), count=3), replicas(make({"dead_time": None}), count=3), strict=True):
        assert not m.diverged
        assert m.saturated_steps <= allowance < before.saturated_steps, (m.saturated_steps, before.saturated_steps)
        assert max(m.max_error_deg) < 0.5, m.max_error_deg


def test_dead_time_is_checked(puma):
    with pytest.raises(InvalidParameterError, match="dead_time"):
        AdaptiveResidual(puma, delay=1, dead_time=-1e-3)
