"""Reference profiles: consistency of q, qd, qdd by finite differences, boundary values, the paper's motion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pinadapt import InvalidParameterError, TrajectoryError, UnknownNameError
from pinadapt.trajectory import (
    TRAJECTORIES,
    BackAndForth,
    ConstantAcceleration,
    Quintic,
    Trapezoidal,
    check_feasible,
    make_trajectory,
    paper_trajectory,
    sample_reference,
)

Q0 = np.radians([0.0, 45.0, 45.0])  # the paper's start [rad]
QF = np.radians([90.0, -45.0, 135.0])  # the paper's goal [rad]


def profiles(duration=1.0):
    return [
        ConstantAcceleration(Q0, QF, duration),
        Quintic(Q0, QF, duration),
        Trapezoidal(Q0, QF, duration, blend=0.25),
        Trapezoidal(Q0, QF, duration, blend=0.1),
    ]


def kinks(traj) -> list[float]:
    """Times [s] where the profile's acceleration jumps (finite differences of qd are invalid there)."""
    tf = traj.duration
    if isinstance(traj, ConstantAcceleration):
        return [0.0, 0.5 * tf, tf]
    if isinstance(traj, Trapezoidal):
        return [0.0, traj.blend * tf, (1 - traj.blend) * tf, tf]
    return [0.0, tf]


@pytest.mark.parametrize("traj", profiles(duration=1.3), ids=lambda t: f"{t.name}")
def test_velocity_and_acceleration_are_the_derivatives(traj):
    # Central differences with h = 1e-6 s: truncation O(h^2 q''') and rounding ~1e-16/h; tolerance 1e-6 (relative
    # to the peak), at 200 random times at least 2h away from the acceleration jumps.
    rng = np.random.default_rng(3)
    h = 1e-6
    t = rng.uniform(0.0, traj.duration, 200)
    t = t[np.min(np.abs(t[:, None] - np.array(kinks(traj))[None, :]), axis=1) > 2 * h]
    q_p, v_p, _ = traj.sample(t + h)
    q_m, v_m, _ = traj.sample(t - h)
    q, v, a = traj.sample(t)
    vscale, ascale = np.abs(v).max(), np.abs(a).max()
    np.testing.assert_allclose((q_p - q_m) / (2 * h), v, atol=1e-6 * vscale)
    np.testing.assert_allclose((v_p - v_m) / (2 * h), a, atol=1e-6 * ascale)


@pytest.mark.parametrize("traj", profiles(), ids=lambda t: t.name)
def test_velocity_is_continuous_and_integrates_to_the_motion(traj):
    # Trapezoidal integration of qd on a 1e-5 s grid recovers q to 1e-8 rad (error O(dt^2) at the kinks).
    t = np.linspace(0.0, traj.duration, 100_001)
    q, v, _ = traj.sample(t)
    q_int = Q0 + np.concatenate(([np.zeros(3)], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t)[:, None], axis=0)))
    np.testing.assert_allclose(q_int, q, atol=1e-8)
    assert np.max(np.abs(np.diff(v, axis=0))) < 1e-3  # no velocity jump: steps <= max|qdd| dt < 2e-4


@pytest.mark.parametrize("traj", profiles(duration=0.8), ids=lambda t: t.name)
def test_boundary_values_and_rest_outside_the_motion(traj):
    tf = traj.duration
    q, v, a = traj.sample(np.array([-0.5, 0.0, tf, tf + 0.5]))
    np.testing.assert_allclose(q[0], Q0, atol=1e-15)
    np.testing.assert_allclose(q[1], Q0, atol=1e-15)
    np.testing.assert_allclose(q[2], QF, atol=1e-15)
    np.testing.assert_allclose(q[3], QF, atol=1e-15)
    np.testing.assert_allclose(v, 0.0, atol=1e-15)  # rest-to-rest
    np.testing.assert_allclose(a[[0, 3]], 0.0, atol=0.0)  # held at rest before and after
    if isinstance(traj, Quintic):
        np.testing.assert_allclose(a, 0.0, atol=1e-12)  # minimum jerk: zero acceleration at both ends too


def test_scalar_time_gives_vectors():
    q, v, a = paper_trajectory().sample(0.25)
    assert q.shape == v.shape == a.shape == (3,)


def test_paper_motion_fully_stretched_at_half_time_with_the_acceleration_jump():
    traj = paper_trajectory()
    assert traj.duration == 1.0
    delta = QF - Q0  # (90, -90, 90) deg
    q, v, _ = traj.sample(0.5)
    np.testing.assert_allclose(np.degrees(q), [45.0, 0.0, 90.0], atol=1e-12)  # the stretched arm
    np.testing.assert_allclose(v, 2.0 * delta, rtol=1e-12)  # peak velocity: twice the mean
    eps = 1e-9
    _, _, a_before = traj.sample(0.5 - eps)
    _, _, a_after = traj.sample(0.5 + eps)
    np.testing.assert_allclose(a_before, 4.0 * delta, rtol=1e-12)  # +4 delta / tf^2
    np.testing.assert_allclose(a_after, -4.0 * delta, rtol=1e-12)
    # the acceleration is constant on each half
    _, _, a = traj.sample(np.linspace(0.01, 0.49, 7))
    np.testing.assert_allclose(a, np.tile(4.0 * delta, (7, 1)), rtol=1e-12)
    # the speed peaks at half time
    _, v_all, _ = traj.sample(np.linspace(0.0, 1.0, 1001))
    assert int(np.argmax(np.abs(v_all[:, 0]))) == 500


def test_trapezoidal_with_half_blend_is_the_paper_profile():
    t = np.linspace(0.0, 1.0, 1000)  # avoids t = 0.5 exactly, where the two pick different sides of the jump
    for x, y in zip(
        Trapezoidal(Q0, QF, 1.0, blend=0.5).sample(t), ConstantAcceleration(Q0, QF, 1.0).sample(t), strict=True
    ):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)


def test_trapezoidal_cruises_at_constant_velocity():
    traj = Trapezoidal(Q0, QF, 2.0, blend=0.25)
    _, v, a = traj.sample(np.linspace(0.55, 1.45, 10))
    np.testing.assert_allclose(a, 0.0, atol=0.0)
    np.testing.assert_allclose(v, np.tile((QF - Q0) / (2.0 * 0.75), (10, 1)), rtol=1e-12)  # delta / (tf (1 - b))


@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
def test_start_equal_to_goal_is_rest(name):
    traj = make_trajectory(name, Q0, Q0, 1.0)
    q, v, a = traj.sample(np.linspace(-0.1, 1.1, 50))
    np.testing.assert_array_equal(q, np.tile(Q0, (50, 1)))
    np.testing.assert_array_equal(v, 0.0)
    np.testing.assert_array_equal(a, 0.0)


@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
@pytest.mark.parametrize("duration", [0.0, -1.0, math.nan, math.inf])
def test_zero_negative_or_non_finite_duration_is_refused(name, duration):
    with pytest.raises(InvalidParameterError, match="duration"):
        make_trajectory(name, Q0, QF, duration)


def test_bad_arguments_are_refused():
    with pytest.raises(InvalidParameterError, match="qf"):
        Quintic(Q0, QF[:2], 1.0)
    with pytest.raises(InvalidParameterError, match="q0"):
        Quintic([0.0, math.nan, 0.0], QF, 1.0)
    for blend in (0.0, -0.1, 0.6):
        with pytest.raises(InvalidParameterError, match="blend"):
            Trapezoidal(Q0, QF, 1.0, blend=blend)
    with pytest.raises(UnknownNameError) as info:
        make_trajectory("cubic", Q0, QF, 1.0)
    assert "paper" in info.value.choices


def test_back_and_forth_returns_to_the_start():
    base = Quintic(Q0, QF, 1.0)
    traj = BackAndForth(base, cycles=2, dwell=0.25)
    assert traj.duration == pytest.approx(2 * 2 * 1.25)
    q, v, _ = traj.sample(np.array([0.0, 1.0, 1.2, 2.25, 2.5, 5.0, 6.0]))
    np.testing.assert_allclose(q[[0, 3, 4, 5, 6]], np.tile(Q0, (5, 1)), atol=1e-12)
    np.testing.assert_allclose(q[[1, 2]], np.tile(QF, (2, 1)), atol=1e-12)  # at the goal, resting
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    # the way back mirrors the way out
    q_out, v_out, a_out = base.sample(0.3)
    q_back, v_back, a_back = traj.sample(1.25 + 0.3)
    np.testing.assert_allclose(q_back, Q0 + QF - q_out, atol=1e-12)
    np.testing.assert_allclose(v_back, -v_out, atol=1e-12)
    np.testing.assert_allclose(a_back, -a_out, atol=1e-12)


def test_sample_reference_grid(puma):
    ref = sample_reference(paper_trajectory(), 1e-3, robot=puma)
    assert ref.steps == 1000 and ref.period == 1e-3
    np.testing.assert_allclose(ref.t, np.arange(1001) * 1e-3, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(ref.q, ref.theta)  # revolute arm: q == theta
    q, v, a = paper_trajectory().sample(ref.t)
    np.testing.assert_array_equal(ref.v, v)
    np.testing.assert_array_equal(ref.a, a)
    # a longer run holds the goal at rest
    ref2 = sample_reference(paper_trajectory(), 1e-2, duration=1.5)
    assert ref2.steps == 150
    np.testing.assert_allclose(ref2.q[-50:], np.tile(QF, (50, 1)), atol=1e-15)
    with pytest.raises(InvalidParameterError, match="period"):
        sample_reference(paper_trajectory(), 2.0)
    with pytest.raises(InvalidParameterError, match="period"):
        sample_reference(paper_trajectory(), 0.0)


def test_check_feasible(puma):
    check_feasible(puma, sample_reference(paper_trajectory(), 1e-2, robot=puma))  # the paper's motion is fine
    beyond = make_trajectory("quintic", Q0, np.radians([90.0, -45.0, 240.0]), 1.0)  # joint 3 limit: 225 deg
    with pytest.raises(TrajectoryError, match="joint3") as info:
        check_feasible(puma, sample_reference(beyond, 1e-2, robot=puma))
    assert info.value.joint == "joint3"
    fast = make_trajectory("paper", Q0, QF, 0.2)  # 5x the paper's velocity: 15.7 rad/s on joint 1, limit 8 rad/s
    with pytest.raises(TrajectoryError, match="velocity of joint 'joint1' reaches 15.708"):
        check_feasible(puma, sample_reference(fast, 1e-3, robot=puma))
    free = puma.copy()
    free.model.velocityLimit[:] = 0.0  # no velocity limits (0: not given): the effort limits are checked next
    with pytest.raises(TrajectoryError, match="effort limit"):  # 25x the paper's accelerations
        check_feasible(free, sample_reference(fast, 1e-3, robot=free))


def test_a_period_that_does_not_divide_the_duration_still_reaches_the_goal():
    # round(1 / 0.003) = 333 periods would end the 1 s motion at 0.999 s, before the goal: the run covers it.
    from pinadapt.trajectory import paper_trajectory, sample_reference

    ref = sample_reference(paper_trajectory(), 0.003)
    assert ref.steps == 334 and ref.t[-1] >= 1.0
    np.testing.assert_allclose(np.degrees(ref.q[-1]), (90.0, -45.0, 135.0), atol=1e-12)
    assert sample_reference(paper_trajectory(), 0.001).steps == 1000  # a divisor: exactly D / T, no extra period
