"""Tests of ``pinadapt.controllers.anti_windup`` and of ``adaptive-residual`` with and without it.

Oracles: the conditioning's defining equation (after a clipped step the command recomputed on the realizable
reference equals the applied torque on the clipped joints, to 1e-9 N m); the return's ZOH against its ODE's
closed form (1e-12); without clipping the controller equals the one without anti-windup bit for bit; on the
saturation-bound case (1 ms, PUMA 560 friction and armature) it saturates fewer steps than without (a margin of
a quarter of the ~55 steps it removes, so that a few steps of rounding either way cannot flip it). The observed
limits: exactly the applied torques of the clipped joints and sides, nothing else. A run never clipped is the same
bit for bit without the anti-windup, the bounded residual and the rank guard; a campaign case that diverged before
them (5 ms, friction x 1.47) ends below PD / 2 on every joint (measured 0.21, 0.008 and 0.004 of PD).
"""

from __future__ import annotations

import numpy as np
import pytest

from pinadapt import SimulationSettings, build, run_setup
from pinadapt.controllers import make_controller
from pinadapt.controllers.anti_windup import ObservedLimits, RealizableReference, return_matrix
from pinadapt.exceptions import InvalidParameterError
from pinadapt.metrics import compute_metrics


def test_the_conditioned_command_is_the_applied_torque_on_the_clipped_joints():
    n = 3
    aw = RealizableReference(n, 1e-3)
    minus_K = -np.hstack((100.0 * np.eye(n), 10.0 * np.eye(n))) - 5.0  # a coupled stiff gain
    x = np.array([0.02, -0.01, -0.03, 0.1, 0.0, -0.1])
    e = aw.deviation(x)
    assert e is x  # s = 0 untouched: the same array
    du_fb = minus_K @ e
    u = np.array([1.0, 1.0, 1.0])
    du = du_fb + 0.1  # a cancellation of 0.1 N m besides the feedback
    cmd = u + du
    limit = np.abs(cmd) * np.array([0.5, 2.0, 0.8])  # joints 1 and 3 clipped
    tau = np.clip(cmd, -limit, limit)
    aw.record(e, minus_K, du_fb, u, du)
    gamma = aw._fractions(tau, np.flatnonzero(tau != cmd))
    aw.update(tau)
    assert aw.active and aw.clipped_steps == 1
    assert gamma[1] == 1.0 and 0.0 < gamma[0] < 1.0 and 0.0 < gamma[2] < 1.0
    s_prime = np.concatenate(((1 - gamma) * e[:n], (1 - gamma) * e[n:]))
    recomputed = cmd - du_fb + minus_K @ (x - s_prime)
    np.testing.assert_allclose(recomputed[[0, 2]], tau[[0, 2]], atol=1e-9)
    np.testing.assert_allclose(aw.offset, np.kron(aw.Phi, np.eye(n)) @ s_prime, atol=1e-15)


def test_the_return_is_the_zoh_of_its_ode():
    """s_q(t) of s'' = -wq wv s - (wq + wv) s' from (1, 0) is (wv e^(-wq t) - wq e^(-wv t)) / (wv - wq)."""
    T, tq, tv = 1e-3, 0.05, 0.005
    Phi = return_matrix(T, tq, tv)
    wq, wv = 1 / tq, 1 / tv
    s = np.array([1.0, 0.0])
    for _ in range(20):
        s = Phi @ s
    t = 20 * T
    assert s[0] == pytest.approx((wv * np.exp(-wq * t) - wq * np.exp(-wv * t)) / (wv - wq), abs=1e-12)


def _run(effects, options, duration, period=1e-3):
    s = SimulationSettings(
        controller="adaptive-residual", payload=2.3, period=period, effects=effects, duration=duration, options=options
    )
    return run_setup(build(s), compare=False)


def test_without_clipping_it_is_the_controller_without_anti_windup_bit_for_bit():
    a = _run(None, {}, 0.3, period=5e-3)
    b = _run(None, {"anti_windup": False}, 0.3, period=5e-3)
    c = _run(None, {"anti_windup": False, "bounded_residual": False, "rank_guard": 0.0}, 0.3, period=5e-3)
    assert not a.saturated.any()
    assert np.array_equal(a.tau, b.tau) and np.array_equal(a.error, b.error)
    assert np.array_equal(a.tau, c.tau) and np.array_equal(a.error, c.error)
    assert "rank_guarded" not in a.diagnostics  # the guard is armed by the first clipped torque only


def test_observed_limits_are_the_applied_torques_of_the_clipped_joints():
    lim = ObservedLimits(3)
    u = np.array([1.0, -2.0, 3.0])
    assert lim.clip(u) is u and not lim.known  # nothing known: the same array
    lim.record(np.array([100.0, -100.0, 0.0]), np.array([20.0, -20.0, 5.0]))
    lim.update(np.array([97.6, -110.0, 5.0]))  # joint 1 clipped from above, joint 2 from below, joint 3 applied
    assert lim.known
    np.testing.assert_array_equal(lim.high, [97.6, np.inf, np.inf])
    np.testing.assert_array_equal(lim.low, [-np.inf, -110.0, -np.inf])
    np.testing.assert_array_equal(lim.clip(np.array([200.0, -200.0, 1e6])), [97.6, -110.0, 1e6])


def test_a_campaign_case_that_diverged_now_ends_below_pd_over_2():
    """Case 50 of examples/campaign_puma.toml (5 ms, no delay, friction x 1.47, 2.4 kg): PD saturates 61 of 200
    periods; before the bounded residual and the rank guard armed by clipping, ours diverged at 0.73 s."""
    from pathlib import Path

    from pinadapt.campaign import draw_case, load, settings_for

    spec = load(Path(__file__).resolve().parents[1] / "examples" / "campaign_puma.toml")
    params = draw_case(spec, 50)
    runs = {}
    for entry in spec.controllers:
        if entry.label in ("pd", "adaptive-residual"):
            s = settings_for(spec, 50, entry, params)
            runs[entry.label] = compute_metrics(run_setup(build(s), compare=False))
    ours, pd = runs["adaptive-residual"], runs["pd"]
    assert not ours.diverged, ours.reason
    assert all(e < p / 2 for e, p in zip(ours.max_error_deg, pd.max_error_deg, strict=True))


def test_it_saturates_fewer_steps_out_of_the_infeasible_window():
    on = compute_metrics(_run("puma560", {}, 0.65))
    off = compute_metrics(_run("puma560", {"anti_windup": False}, 0.65))
    assert not on.diverged and not off.diverged
    assert on.saturated_steps < off.saturated_steps - 14
    assert max(on.max_error_deg) < 0.5  # the infeasible window's lag (~0.4 deg), no overshoot beyond it


@pytest.mark.parametrize(
    "options",
    [{"return_time": 0.0}, {"brake_time": -1.0}, {"anti_windup": True, "prior": "payload-mass"}],
)
def test_bad_options_are_refused(options):
    from pinadapt import load_robot

    with pytest.raises(InvalidParameterError):
        make_controller("adaptive-residual", load_robot("puma3"), **options)
