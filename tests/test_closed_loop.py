"""The closed loop (the paper's Figure 2): PD computed torque against the sampled-data plant, divergence handling.

The paper's Table 1 (PD, no load, 10% inertia error) gives max errors of (0.1858, 0.3234, 0.5214) deg; we check
the order of magnitude only (a factor of 5 either way): the paper does not give its sampling period, its payload
model or the sign pattern of its inertia error. The numbers we get are in the README (PD computed torque section).
"""

from __future__ import annotations

import numpy as np
import pytest

from pinadapt import (
    Controller,
    InvalidParameterError,
    Plant,
    SimulationSettings,
    build,
    compute_metrics,
    paper_trajectory,
    run,
    sample_reference,
    simulate,
)
from pinadapt.controllers import make_controller

#: The paper's Table 1, PD controller, case (a) no load and 10% inertia error: max tracking error [deg].
PAPER_PD_NO_LOAD_DEG = np.array([0.1858, 0.3234, 0.5214])
KP = 100.0  # the paper's position gain Kp


def sampling_error_bound(robot, period: float) -> np.ndarray:
    """An upper bound [deg] per joint of the PD tracking error with a perfect model, due to sampling alone.

    With a perfect model, the computed torque would make e'' + Kv e' + Kp e = 0 if it were updated continuously.
    Held over a period, it leaves an acceleration error delta(t) that grows from 0 to at most T |J| over each
    period, where J = d/dt of the forward dynamics at frozen torque, ``(d aba/dq) qd + (d aba/dqd) qdd``, along
    the reference. With Kv^2 = 4 Kp the error dynamics are critically damped: their impulse response
    t exp(-Kv t / 2) is >= 0 and integrates to 1/Kp, so |e_j| <= sup |delta_j| / Kp <= T max_t |J_j(t)| / Kp.
    """
    ref = sample_reference(paper_trajectory(), 1e-2, robot=robot)
    n = robot.nv
    J = np.zeros(n)
    for q, v, a in zip(ref.q, ref.v, ref.a, strict=True):
        A_c, _ = robot.linearize(q, v, robot.rnea(q, v, a))
        J = np.maximum(J, np.abs(A_c[n:, :n] @ v + A_c[n:, n:] @ a))
    return np.degrees(period * J / KP)


def test_perfect_model_tracks_to_the_sampling_error(puma):
    # No payload, inertia_scale None (the controller's model is the plant's): the only error is the sampling.
    periods = (2e-3, 1e-3, 5e-4)
    err = np.array([compute_metrics(run(controller="pd", inertia_scale=None, period=T)).max_error_deg for T in periods])
    for T, e in zip(periods, err, strict=True):
        assert np.all(e <= sampling_error_bound(puma, T)), (T, e)  # measured: ~0.2 of the bound
    # first order in T: halving T halves the error (measured ratios 1.99-2.00)
    ratios = err[:-1] / err[1:]
    assert np.all((ratios > 1.8) & (ratios < 2.2)), ratios
    # and it is far below the error of the nominal model's 10% inertia error at the same T (1 ms)
    nominal = compute_metrics(run(controller="pd", period=1e-3)).max_error_deg
    assert np.all(err[1] < 0.3 * np.array(nominal))


def test_pd_at_the_paper_defaults_is_of_the_order_of_the_paper():
    res = run(controller="pd")  # no load, inertia scales (1.1, 0.9, 1.1), T = 1 ms, the paper's motion
    assert res.settings["inertia_scale"] == [1.1, 0.9, 1.1] and res.settings["period"] == 1e-3
    m = compute_metrics(res)
    ratio = np.array(m.max_error_deg) / PAPER_PD_NO_LOAD_DEG
    assert np.all((ratio > 0.2) & (ratio < 5.0)), m.max_error_deg  # measured: 0.37-0.51
    assert not m.diverged and m.saturated_steps == 0


def test_payload_place_matters_for_joint_3():
    # The unknown payload at the tool (0.5 m along link 3) loads joint 3 with its weight; at the elbow (dh3)
    # it does not, so the joint-3 error is smaller there (the README (PD computed torque section) has the numbers).
    e0 = compute_metrics(run(controller="pd")).max_error_deg
    e_tool = compute_metrics(run(controller="pd", payload=2.3)).max_error_deg
    e_dh3 = compute_metrics(run(controller="pd", payload=2.3, payload_frame="dh3")).max_error_deg
    assert e_tool[2] > 2 * e_dh3[2] > 2 * e0[2]
    assert all(e > e0[j] for j, e in enumerate(e_tool))


def test_substeps_do_not_change_the_loop():
    # The plant's integration error is negligible at T = 1 ms: two RK4 sub-steps change the errors by < 1e-6 deg.
    a = compute_metrics(run(controller="pd", payload=1.15)).max_error_deg
    b = compute_metrics(run(controller="pd", payload=1.15, substeps=2)).max_error_deg
    np.testing.assert_allclose(a, b, atol=1e-6)


class Recorder(Controller):
    """Returns a constant command and records what the loop hands it."""

    name = "recorder"

    def __init__(self, model, command):
        super().__init__(model)
        self.command = np.asarray(command, dtype=float)
        self.seen, self.applied = [], []

    def compute(self, k, q, v):
        self.seen.append((k, q.copy(), v.copy()))
        return self.u_n[k], self.command

    def observe(self, k, tau):
        self.applied.append((k, tau.copy()))


def test_loop_protocol(puma):
    ref = sample_reference(paper_trajectory(), 1e-3, duration=0.05, robot=puma)
    plant = Plant(puma, 1e-3, torque_limit=[200.0, 200.0, 15.0])
    ctl = Recorder(puma, [0.0, 0.0, 40.0])  # joint 3: u_n ~ -13 N m (gravity), so the command is ~ 27 > 15 N m
    res = simulate(ctl, plant, ref)
    N = ref.steps
    assert [k for k, _, _ in ctl.seen] == list(range(N)) == [k for k, _ in ctl.applied]
    for k, q, v in ctl.seen:
        np.testing.assert_array_equal(q, res.q[k])  # the controller saw the measured state
        np.testing.assert_array_equal(v, res.v[k])
    np.testing.assert_array_equal(res.tau_cmd, res.tau_ff + res.tau_fb)
    np.testing.assert_array_equal(np.array([t for _, t in ctl.applied]), res.tau)  # told the applied torque
    np.testing.assert_array_equal(res.tau[:, 2], np.clip(res.tau_cmd[:, 2], -15.0, 15.0))
    np.testing.assert_array_equal(res.tau[:, :2], res.tau_cmd[:, :2])
    np.testing.assert_array_equal(res.saturated, np.abs(res.tau_cmd) > [200.0, 200.0, 15.0])
    assert res.saturated[:, 2].all()
    assert compute_metrics(res).saturated_steps == int(res.saturated.any(axis=1).sum()) > 0
    np.testing.assert_array_equal(res.error, res.q - ref.q)
    np.testing.assert_array_equal(res.q_true[0], ref.q[0])  # starts on the reference


class Constant(Controller):
    """A controller that returns a fixed (possibly absurd) torque, or raises at a given step."""

    name = "constant"

    def __init__(self, model, tau, raise_at=None):
        super().__init__(model)
        self.tau, self.raise_at = np.asarray(tau, dtype=float), raise_at

    def compute(self, k, q, v):
        if self.raise_at is not None and k == self.raise_at:
            raise np.linalg.LinAlgError("Singular matrix")
        return np.zeros(self.n), self.tau.copy()


def assert_clean_stop(res, match: str, *, finite_effort: bool = True) -> None:
    """Diverged with a reason, and no NaN anywhere before the stop."""
    assert res.diverged and match in res.reason, res.reason
    k = res.steps
    assert 0 < k < len(res.t) - 1
    for name in ("q", "v", "q_true", "v_true", "error"):
        assert np.all(np.isfinite(getattr(res, name)[:k])), name
    for name in ("tau", "tau_cmd", "tau_ff", "tau_fb"):
        assert np.all(np.isfinite(getattr(res, name)[:k])), name
    m = compute_metrics(res)
    assert m.diverged and np.all(np.isfinite(m.max_error_deg))
    if finite_effort:  # (a torque of 1e306 N m has an infinite square)
        assert np.isfinite(m.tau2_integral)


@pytest.fixture(scope="module")
def ref_1s(puma):
    return sample_reference(paper_trajectory(), 1e-3, robot=puma)


def test_huge_torque_diverges_cleanly(puma, ref_1s):
    res = simulate(Constant(puma, [1e6, -1e6, 1e6]), Plant(puma, 1e-3, torque_limit=None), ref_1s)
    assert_clean_stop(res, "exceeds the bound")


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning")
def test_non_finite_state_diverges_cleanly(puma, ref_1s):
    res = simulate(Constant(puma, [1e306, 0.0, 0.0]), Plant(puma, 1e-3, torque_limit=None), ref_1s)
    assert_clean_stop(res, "not finite", finite_effort=False)


def test_non_finite_torque_diverges_cleanly(puma, ref_1s):
    res = simulate(Constant(puma, [0.0, np.nan, 0.0]), Plant(puma, 1e-3), ref_1s)
    assert res.diverged and "non-finite torque" in res.reason and res.steps == 0
    assert np.all(np.isnan(res.tau))  # nothing was applied


def test_linear_algebra_failure_stops_the_run(puma, ref_1s):
    res = simulate(Constant(puma, [0.0, 0.0, 0.0], raise_at=7), Plant(puma, 1e-3), ref_1s)
    assert_clean_stop(res, "linear algebra failed")
    assert res.steps == 7


def test_pd_with_absurd_gains_and_no_saturation_diverges(puma, ref_1s):
    # Kp T^2 = 100 >> 1: the sampled loop is unstable whatever the model.
    ctl = make_controller("pd", puma, Kp=1e8, Kv=1e4)
    res = simulate(ctl, Plant(puma, 1e-3, torque_limit=None), ref_1s)
    assert_clean_stop(res, "exceeds the bound")
    # the same through run() with the settings (nominal model, so a different step)
    res2 = run(controller="pd", saturate=False, options={"Kp": 1e8, "Kv": 1e4})
    assert_clean_stop(res2, "exceeds the bound")
    assert res2.reason.startswith(f"step {res2.steps} ")


def test_error_bound_decides_at_the_first_step_beyond_it(puma, ref_1s):
    """The loop's quick test (e . e against bound^2) never lets an error beyond the bound through: with the bound
    just below (1e-12 relative) the run's largest error max_j |e_j(k)|, the run stops exactly at the first step k
    where that error exceeds the bound, and with the bound equal to it the run completes."""
    ctl = make_controller("pd", puma)
    res = simulate(ctl, Plant(puma, 1e-3), ref_1s)
    worst = np.abs(res.error).max(axis=1)  # (N + 1,) max_j |e_j(k)| [rad]
    bound = worst.max() * (1 - 1e-12)
    stop = int(np.argmax(worst > bound))
    res2 = simulate(ctl, Plant(puma, 1e-3), ref_1s, error_bound=bound)
    assert res2.diverged and res2.steps == stop and "exceeds the bound" in res2.reason
    assert not simulate(ctl, Plant(puma, 1e-3), ref_1s, error_bound=worst.max()).diverged


def test_controller_sees_read_only_measurements_without_noise(puma, ref_1s):
    class Mutator(Constant):
        def compute(self, k, q, v):
            q += 1.0  # a controller must not write into the measurement
            return super().compute(k, q, v)

    with pytest.raises(ValueError, match="read-only"):
        simulate(Mutator(puma, [0.0, 0.0, 0.0]), Plant(puma, 1e-3), ref_1s)
    # with noise (here of zero size) the measurement is a copy of its own, recorded before the controller sees it
    res = simulate(Mutator(puma, [0.0, 0.0, 0.0]), Plant(puma, 1e-3, noise_std=(0.0, 0.0)), ref_1s)
    np.testing.assert_array_equal(res.q, res.q_true)


@pytest.mark.parametrize("bound", [0.0, -1.0, float("nan")])
def test_a_non_positive_or_nan_error_bound_is_refused(bound):
    # NaN would silently switch the divergence check off; <= 0 would stop every run at once.
    from pinadapt import simulate

    setup = build(SimulationSettings(controller="pd"))
    with pytest.raises(InvalidParameterError, match="error_bound"):
        simulate(setup.controller, setup.plant, setup.reference, error_bound=bound)
