"""The sampled-data plant: RK4 order, zero-order hold, sub-steps, saturation, quantization and seeded noise.

The independent oracle is scipy's adaptive Runge-Kutta (DOP853) on the same forward dynamics at tolerance 1e-12.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from pinadapt import InvalidParameterError, Plant

Q0 = np.radians([10.0, 30.0, 60.0])  # [rad]
V0 = np.array([2.0, -3.0, 4.0])  # [rad/s]: fast, so that the integration error is visible


@pytest.fixture(scope="module")
def weightless(puma):
    """The PUMA without gravity: a copy whose model has zero gravity (kinetic energy is then conserved)."""
    r = puma.copy()
    r.model.gravity = pin.Motion.Zero()
    r.data = r.model.createData()
    np.testing.assert_array_equal(r.gravity(Q0), 0.0)
    return r


def exact(robot, q0, v0, torques, period):
    """Oracle: the state after applying each torque of ``torques`` (held) for one period, by DOP853 at 1e-12."""
    n = robot.nv
    x = np.concatenate((q0, v0))
    for tau in torques:
        sol = solve_ivp(
            lambda _t, x, tau=tau: np.concatenate((x[n:], robot.aba(x[:n], x[n:], tau))),
            (0.0, period),
            x,
            method="DOP853",
            rtol=1e-12,
            atol=1e-12,
        )
        x = sol.y[:, -1]
    return x[:n], x[n:]


def energy_drift(robot, h: float, duration: float = 0.4) -> float:
    """max_k |E(k) - E(0)| [J] with zero torque, integrating with step h."""
    p = Plant(robot, h, torque_limit=None)
    p.reset(Q0, V0)
    E0 = p.energy()
    drift = 0.0
    for _ in range(int(round(duration / h))):
        p.step(np.zeros(3))
        drift = max(drift, abs(p.energy() - E0))
    return drift


def test_energy_conserved_to_rk4_order(weightless):
    # RK4's global error is O(h^4): halving h divides the energy drift by ~16 (measured 15.6-15.8 for these h).
    hs = (0.02, 0.01, 0.005)
    drift = [energy_drift(weightless, h) for h in hs]
    E0 = 17.4  # [J], the kinetic energy at (Q0, V0), for scale
    assert drift[-1] < 1e-6 * E0
    ratios = [drift[i] / drift[i + 1] for i in range(len(hs) - 1)]
    for r in ratios:
        assert 12.0 < r < 20.0, ratios
    # the fitted order of log(drift) against log(h)
    order = np.polyfit(np.log(hs), np.log(drift), 1)[0]
    assert 3.7 < order < 4.3


def test_energy_conserved_with_gravity(puma):
    # Gravity is conservative: kinetic + potential energy is conserved too (T = 1 ms: drift < 1e-8 J of ~100 J).
    assert energy_drift(puma, 1e-3, duration=0.3) < 1e-8


def test_zero_order_hold_matches_a_fine_integration(puma):
    rng = np.random.default_rng(0)
    torques = rng.uniform(-40.0, 40.0, (5, 3))  # [N m], below the effort limits
    p = Plant(puma, 1e-3)
    p.reset(Q0, V0)
    for tau in torques:
        applied, sat = p.step(tau)
        np.testing.assert_array_equal(applied, tau)
        assert not sat.any()
    q_ex, v_ex = exact(puma, Q0, V0, torques, 1e-3)
    # one RK4 step of 1 ms per period: error ~ h^5 |x^(5)| ~ 1e-13; tolerance 1e-10
    np.testing.assert_allclose(p.q, q_ex, atol=1e-10)
    np.testing.assert_allclose(p.v, v_ex, atol=1e-10)


def test_torque_is_held_not_interpolated(puma):
    # Over a long period (50 ms, 16 sub-steps) the plant matches the held torque to 1e-7 rad/s, while a torque
    # ramped from tau0 to the next command tau1 over the period differs by ~ |tau1 - tau0| T / (2 M) ~ 1e-1 rad/s.
    T = 0.05
    tau0, tau1 = np.array([30.0, 80.0, 20.0]), np.array([-30.0, 0.0, -20.0])
    p = Plant(puma, T, substeps=16)
    p.reset(Q0, V0)
    p.step(tau0)
    _, v_held = exact(puma, Q0, V0, [tau0], T)
    np.testing.assert_allclose(p.v, v_held, atol=1e-7)
    ramp = solve_ivp(
        lambda t, x: np.concatenate((x[3:], puma.aba(x[:3], x[3:], tau0 + (tau1 - tau0) * t / T))),
        (0.0, T),
        np.concatenate((Q0, V0)),
        method="DOP853",
        rtol=1e-10,
        atol=1e-10,
    )
    assert np.max(np.abs(p.v - ramp.y[3:, -1])) > 1e-2


def test_substeps_converge_at_fourth_order(puma):
    T = 0.05  # one long period, so that one RK4 step has a large error
    tau = np.array([10.0, 60.0, 5.0])
    q_ex, v_ex = exact(puma, Q0, V0, [tau], T)
    err = []
    for s in (1, 2, 4, 8):
        p = Plant(puma, T, substeps=s)
        p.reset(Q0, V0)
        p.step(tau)
        err.append(np.max(np.abs(np.concatenate((p.q - q_ex, p.v - v_ex)))))
    assert err[-1] < 1e-7
    ratios = np.array(err[:-1]) / np.array(err[1:])
    assert np.all((ratios > 10.0) & (ratios < 24.0)), ratios  # ~16 for O(h^4)


def _textbook_rk4(robot, q, v, tau, h):
    """One classical RK4 step on (q, v) as separate arrays, the plain expressions: the stacked step's oracle."""
    f = lambda q, v: robot.aba(q, v, tau).copy()  # noqa: E731
    a1 = f(q, v)
    q2, v2 = q + 0.5 * h * v, v + 0.5 * h * a1
    a2 = f(q2, v2)
    q3, v3 = q + 0.5 * h * v2, v + 0.5 * h * a2
    a3 = f(q3, v3)
    q4, v4 = q + h * v3, v + h * a3
    a4 = f(q4, v4)
    return q + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4), v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)


@pytest.mark.parametrize("substeps", [1, 3])
def test_stacked_rk4_is_the_textbook_step_bit_for_bit(puma, substeps):
    """The plant's RK4 on the stacked state [q; v] in preallocated rows performs the textbook step's operations in
    the same order: equal (not close) states after 50 periods of random torques, with sub-steps."""
    rng = np.random.default_rng(3)
    p = Plant(puma, 2e-3, substeps=substeps, torque_limit=None)
    p.reset(Q0, V0)
    q, v = Q0.copy(), V0.copy()
    for tau in rng.uniform(-50.0, 50.0, (50, 3)):
        p.step(tau)
        for _ in range(substeps):
            q, v = _textbook_rk4(puma, q, v, tau, 2e-3 / substeps)
        np.testing.assert_array_equal(p.q, q)
        np.testing.assert_array_equal(p.v, v)


def test_state_handed_out_is_not_overwritten_and_can_be_set(puma):
    p = Plant(puma, 1e-3)
    p.reset(Q0, V0)
    p.step(np.zeros(3))
    q1, v1 = p.q, p.v
    q1_copy, v1_copy = q1.copy(), v1.copy()
    p.step(np.zeros(3))
    np.testing.assert_array_equal(q1, q1_copy)  # a new array every period, as a caller may keep one
    np.testing.assert_array_equal(v1, v1_copy)
    # assigning the state from outside is what the next period starts from
    p.q, p.v = Q0.copy(), V0.copy()
    p.step(np.zeros(3))
    ref = Plant(puma, 1e-3)
    ref.reset(Q0, V0)
    ref.step(np.zeros(3))
    np.testing.assert_array_equal(p.q, ref.q)
    np.testing.assert_array_equal(p.v, ref.v)


def test_copies_continue_as_the_original(puma):
    import copy
    import pickle

    rng = np.random.default_rng(4)
    torques = rng.uniform(-50.0, 50.0, (20, 3))
    p = Plant(puma, 1e-3)
    p.reset(Q0, V0)
    for tau in torques[:10]:
        p.step(tau)
    copies = [copy.deepcopy(p), pickle.loads(pickle.dumps(p))]
    for plant in [p, *copies]:
        for tau in torques[10:]:
            plant.step(tau)
    for c in copies:
        np.testing.assert_array_equal(c.q, p.q)
        np.testing.assert_array_equal(c.v, p.v)


def test_saturation_clips_and_counts(puma):
    lim = np.array([97.6, 186.4, 89.4])  # the URDF's effort limits [N m]
    p = Plant(puma, 1e-3)
    np.testing.assert_allclose(p.torque_limit, lim)
    p.reset(Q0, V0)
    applied, sat = p.step(np.array([200.0, -300.0, 50.0]))
    np.testing.assert_allclose(applied, [97.6, -186.4, 50.0])
    np.testing.assert_array_equal(sat, [True, True, False])
    assert p.saturated_steps == 1  # one step, however many joints
    p.step(np.array([10.0, 10.0, 10.0]))
    assert p.saturated_steps == 1
    p.step(np.array([0.0, 0.0, -100.0]))
    assert p.saturated_steps == 2
    # the clipped torque is what was applied: a plant given it directly ends in the same state
    ref = Plant(puma, 1e-3)
    ref.reset(Q0, V0)
    for u in ([97.6, -186.4, 50.0], [10.0, 10.0, 10.0], [0.0, 0.0, -89.4]):
        ref.step(np.array(u))
    np.testing.assert_array_equal(p.q, ref.q)
    np.testing.assert_array_equal(p.v, ref.v)
    p.reset(Q0, V0)
    assert p.saturated_steps == 0  # reset clears the count


def test_torque_limit_options(puma):
    free = Plant(puma, 1e-3, torque_limit=None)
    applied, sat = free.step(np.array([1e4, -1e4, 1e4]))
    np.testing.assert_array_equal(applied, [1e4, -1e4, 1e4])
    assert not sat.any() and free.saturated_steps == 0
    np.testing.assert_array_equal(Plant(puma, 1e-3, torque_limit=5.0).torque_limit, [5.0, 5.0, 5.0])
    for bad in ("max", [1.0, 2.0], [1.0, -1.0, 1.0], [1.0, np.nan, 1.0]):
        with pytest.raises(InvalidParameterError, match="torque_limit"):
            Plant(puma, 1e-3, torque_limit=bad)


def test_bad_parameters_are_refused(puma):
    with pytest.raises(InvalidParameterError, match="period"):
        Plant(puma, 0.0)
    with pytest.raises(InvalidParameterError, match="substeps"):
        Plant(puma, 1e-3, substeps=0)
    with pytest.raises(InvalidParameterError, match="quantization"):
        Plant(puma, 1e-3, quantization=-1e-3)
    with pytest.raises(InvalidParameterError, match="noise_std"):
        Plant(puma, 1e-3, noise_std=(-1.0, 0.0))
    p = Plant(puma, 1e-3)
    with pytest.raises(InvalidParameterError, match="q0"):
        p.reset(np.zeros(2), np.zeros(3))


def test_quantization_rounds_measured_positions(puma):
    quantum = np.array([1e-3, 2e-3, 5e-4])  # [rad]
    p = Plant(puma, 1e-3, quantization=quantum)
    p.reset(Q0, V0)
    for _ in range(20):
        p.step(np.zeros(3))
        q, v = p.measure()
        np.testing.assert_allclose(q / quantum, np.round(q / quantum), atol=1e-9)  # on the encoder grid
        assert np.all(np.abs(q - p.q) <= 0.5 * quantum + 1e-15)  # the nearest grid point
        np.testing.assert_array_equal(v, p.v)  # velocities are not quantized
    p2 = Plant(puma, 1e-3, quantization=1e-3)
    np.testing.assert_array_equal(p2.quantization, [1e-3] * 3)


def test_measurement_is_a_copy(puma):
    p = Plant(puma, 1e-3)
    p.reset(Q0, V0)
    q, v = p.measure()
    q[:] = 0.0
    v[:] = 0.0
    np.testing.assert_array_equal(p.q, Q0)
    np.testing.assert_array_equal(p.v, V0)


def _measurements(plant, k=5):
    plant.reset(Q0, V0)
    out = []
    for _ in range(k):
        out.append(np.concatenate(plant.measure()))
        plant.step(np.zeros(3))
    return np.array(out)


def test_noise_is_seeded_and_reproducible(puma):
    std = (1e-3, 1e-2)
    a = _measurements(Plant(puma, 1e-3, noise_std=std, seed=7))
    b = _measurements(Plant(puma, 1e-3, noise_std=std, seed=7))
    c = _measurements(Plant(puma, 1e-3, noise_std=std, seed=8))
    np.testing.assert_array_equal(a, b)
    assert np.all(a != c)
    p = Plant(puma, 1e-3, noise_std=std, seed=7)
    np.testing.assert_array_equal(_measurements(p), _measurements(p))  # reset restarts the generator
    clean = _measurements(Plant(puma, 1e-3))
    assert np.all(a != clean)
    # the noise is on the measurement only: the true state is the noiseless one
    noisy = Plant(puma, 1e-3, noise_std=std, seed=7)
    _measurements(noisy)
    quiet = Plant(puma, 1e-3)
    _measurements(quiet)
    np.testing.assert_array_equal(noisy.q, quiet.q)


def test_noise_statistics(puma):
    # 4000 samples: the sample std has a relative standard error of 1/sqrt(2 * 4000) = 1.1%; tolerance 5%.
    std = np.array([1e-3, 1e-2])
    p = Plant(puma, 1e-3, noise_std=std, seed=11)
    p.reset(Q0, V0)
    m = np.array([np.concatenate(p.measure()) for _ in range(4000)])
    dq, dv = m[:, :3] - Q0, m[:, 3:] - V0
    np.testing.assert_allclose(dq.std(axis=0), std[0], rtol=0.05)
    np.testing.assert_allclose(dv.std(axis=0), std[1], rtol=0.05)
    assert np.all(np.abs(dq.mean(axis=0)) < 4 * std[0] / np.sqrt(4000))


@pytest.mark.parametrize("kind", ["clipped", "friction"])
def test_step_into_is_step_bit_for_bit(puma, kind):
    """``step_into`` (the closed loop's form: clipped torque, clipped-joint mask and new state written into given
    rows) gives the bits of ``step`` over 60 periods of random torques, some beyond the effort limits, with the
    stacked RK4 and with friction (the other RK4): the returned applied torque is the command itself where
    nothing is clipped and its row of the torques otherwise, the mask is written into its zeroed row only when a
    joint is clipped; the saturation count is the same, and q, v are views of the state row written last."""
    rng = np.random.default_rng(8)
    options = {"clipped": {"substeps": 2}, "friction": {"viscous": [1.0, 2.0, 0.5], "coulomb": [2.0, 1.0, 1.0]}}[kind]
    a, b = Plant(puma, 1e-3, **options), Plant(puma, 1e-3, **options)
    a.reset(Q0, V0)
    b.reset(Q0, V0)
    taus = rng.uniform(-150.0, 150.0, (60, 3))
    rows_tau, rows_sat, rows_x = np.full((60, 3), np.nan), np.zeros((60, 3), dtype=bool), np.empty((61, 6))
    for k, tau in enumerate(taus):
        applied, sat = a.step(tau)
        out = b.step_into(tau, rows_x[k + 1], rows_tau, rows_sat, k)
        assert np.shares_memory(out, rows_tau[k]) if sat.any() else out is tau
        np.testing.assert_array_equal(out, applied)
        assert np.isnan(rows_tau[k]).all() != sat.any()
        np.testing.assert_array_equal(rows_sat[k], sat)
        np.testing.assert_array_equal(rows_x[k + 1], np.concatenate((a.q, a.v)))
    assert a.saturated_steps == b.saturated_steps > 0
    assert np.shares_memory(b.q, rows_x[-1]) and np.shares_memory(b.state, rows_x[-1])
