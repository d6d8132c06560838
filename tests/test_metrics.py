"""Metrics on hand-made run logs whose answers are worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pinadapt import InvalidParameterError, compute_metrics

MM_PER_DEG = math.pi / 180.0 * 1e3  # one degree at a radius of 1 m [mm]

# A log of N = 4 periods of T = 0.1 s on 3 joints: errors [deg] at k = 0..4 and applied torques [N m] at k = 0..3.
ERROR_DEG = [
    [0.0, 0.0, 0.0],
    [1.0, -2.0, 0.5],
    [-3.0, 1.0, 1.0],
    [2.0, 0.5, -4.0],
    [0.5, -1.0, 2.0],
]
TAU = [
    [1.0, -5.0, 0.0],
    [2.0, 3.0, -7.0],
    [-6.0, 1.0, 2.0],
    [0.0, 0.0, 1.0],
]
SATURATED = [
    [False, False, False],
    [True, False, True],
    [False, False, False],
    [False, True, False],
]
RADII = (1.0, 1.0, 0.5)  # the paper's Table 1 [m]


@pytest.fixture
def log(make_result):
    return make_result(ERROR_DEG, TAU, SATURATED, period=0.1, settings={"table_radii": list(RADII)})


def test_error_measures(log):
    m = compute_metrics(log)
    np.testing.assert_allclose(m.max_error_deg, [3.0, 2.0, 4.0], rtol=1e-12)
    # deg x radius: 3 deg at 1 m, 2 deg at 1 m, 4 deg at 0.5 m
    np.testing.assert_allclose(m.max_error_mm, np.array([3.0, 2.0, 2.0]) * MM_PER_DEG, rtol=1e-12)
    np.testing.assert_allclose(m.final_error_mm, np.array([0.5, 1.0, 1.0]) * MM_PER_DEG, rtol=1e-12)
    # RMS over the 5 samples: (0 + 1 + 9 + 4 + 0.25) / 5, (0 + 4 + 1 + 0.25 + 1) / 5, (0 + 0.25 + 1 + 16 + 4) / 5
    np.testing.assert_allclose(m.rms_error_deg, np.sqrt([2.85, 1.25, 4.25]), rtol=1e-12)
    # the paper's worst case sqrt(e1^2 + (e2 + e3)^2) of the max errors in mm: sqrt(3^2 + (2 + 2)^2) = 5 deg-at-1m
    assert m.worst_case_mm == pytest.approx(5.0 * MM_PER_DEG, rel=1e-12)


def test_effort_measures(log):
    m = compute_metrics(log)
    np.testing.assert_allclose(m.peak_torque_nm, [6.0, 5.0, 7.0])
    np.testing.assert_allclose(m.peak_torque_time_s, [0.2, 0.0, 0.1], atol=1e-15)  # |tau| peaks at k = 2, 0, 1
    assert m.saturated_steps == 2  # steps 1 and 3 (step 1 clipped two joints: counted once)
    # sum_k |tau(k)|^2 T = (26 + 62 + 41 + 1) x 0.1
    assert m.tau2_integral == pytest.approx(13.0, rel=1e-12)
    assert m.step_time_us == pytest.approx(10.0)
    assert m.diverged is False and m.reason == ""


def test_radii(make_result, log):
    # explicit radii override the run's; an array in the settings works too; without any, 1 m for every joint
    m = compute_metrics(log, radii=2.0)
    np.testing.assert_allclose(m.max_error_mm, np.array([3.0, 2.0, 4.0]) * 2.0 * MM_PER_DEG, rtol=1e-12)
    arr = make_result(ERROR_DEG, TAU, settings={"table_radii": np.array(RADII)})
    np.testing.assert_allclose(compute_metrics(arr).max_error_mm, compute_metrics(log).max_error_mm)
    bare = make_result(ERROR_DEG, TAU)
    np.testing.assert_allclose(compute_metrics(bare).max_error_mm, np.array([3.0, 2.0, 4.0]) * MM_PER_DEG)
    for bad in ([1.0, 1.0], [1.0, -1.0, 1.0], [1.0, np.nan, 1.0]):
        with pytest.raises(InvalidParameterError, match="radii"):
            compute_metrics(log, radii=bad)


def test_diverged_log_uses_the_samples_before_the_stop(make_result):
    # The run stopped at k = 2: errors and torques after it are NaN and must be ignored, not propagated.
    e = np.array(ERROR_DEG)
    e[3:] = np.nan
    tau = np.array(TAU)
    tau[2:] = np.nan
    res = make_result(e, tau, settings={"table_radii": list(RADII)}, diverged=True, reason="step 2: test", steps=2)
    m = compute_metrics(res)
    np.testing.assert_allclose(m.max_error_deg, [3.0, 2.0, 1.0], rtol=1e-12)
    np.testing.assert_allclose(m.final_error_mm, np.array([3.0, 1.0, 0.5]) * MM_PER_DEG, rtol=1e-12)  # k = 2
    np.testing.assert_allclose(m.rms_error_deg, np.sqrt([10 / 3, 5 / 3, 1.25 / 3]), rtol=1e-12)
    np.testing.assert_allclose(m.peak_torque_nm, [2.0, 5.0, 7.0])
    assert m.tau2_integral == pytest.approx((26 + 62) * 0.1, rel=1e-12)
    assert m.diverged is True and m.reason == "step 2: test"


def test_end_effector_error_by_forward_kinematics(puma, make_result):
    # An error in joint 1 alone turns the tool about the vertical base axis: the tool moves on a circle of radius
    # rho (its horizontal distance to the axis), a chord of 2 rho sin(|e1| / 2).
    q_ref = np.radians([20.0, 30.0, 100.0])
    e1 = np.radians([0.0, 1.0, -2.5, 0.5])  # [rad]
    err = np.zeros((4, 3))
    err[:, 0] = e1
    res = make_result(
        np.degrees(err), np.zeros((3, 3)), q=q_ref + err, q_ref=np.tile(q_ref, (4, 1)), q_true=q_ref + err
    )
    rho = np.linalg.norm(puma.frame_position(q_ref, "tool")[:2])
    m = compute_metrics(res, robot=puma)
    assert m.ee_max_error_mm == pytest.approx(2 * rho * math.sin(np.radians(2.5) / 2) * 1e3, rel=1e-9)
    assert math.isnan(compute_metrics(res).ee_max_error_mm)  # not computed without a robot


def test_metrics_to_dict_is_json_ready(log):
    import json

    d = compute_metrics(log).to_dict()
    assert isinstance(d["max_error_deg"], list) and len(d["max_error_deg"]) == 3
    json.dumps(d)


def test_end_effector_error_is_the_row_by_row_maximum_bit_for_bit(puma, make_result):
    # the vectorized maximum picks its candidates by a summed square and measures them as np.linalg.norm does
    rng = np.random.default_rng(3)
    q_ref = np.radians([20.0, 30.0, 100.0]) + rng.normal(0.0, 0.3, (200, 3))
    q = q_ref + rng.normal(0.0, 0.02, (200, 3))
    res = make_result(np.degrees(q - q_ref), np.zeros((199, 3)), q=q, q_ref=q_ref, q_true=q)
    d = puma.frame_positions(q) - puma.frame_positions(q_ref)
    assert compute_metrics(res, robot=puma).ee_max_error_mm == max(float(np.linalg.norm(e)) for e in d) * 1e3
