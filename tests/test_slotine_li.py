"""Tests of ``pinadapt.controllers.slotine_li`` (Slotine & Li 1987 on Pinocchio's joint-torque regressor).

Oracles: ``computeCoriolisMatrix``, ``crba`` and ``computeGeneralizedGravity`` for the regressor term; the exact
model for the closed loop (its error is then the zero-order hold's alone); the plain form for the aligned form
with no delay.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import pinadapt
from pinadapt.controllers import CONTROLLERS, SlotineLi, make_controller
from pinadapt.controllers.slotine_li import body_parameters, default_gains
from pinadapt.exceptions import InvalidParameterError, UnknownNameError


@pytest.fixture(scope="module")
def short():
    """The paper's case at T = 5 ms over the first 0.3 s (built once)."""
    return pinadapt.build(pinadapt.SimulationSettings(payload=2.3, period=5e-3, duration=0.3))


def test_registered():
    assert CONTROLLERS["slotine-li"] is SlotineLi


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_regressor_term_equals_the_coriolis_matrix_form(puma, seed):
    """Y(q, v, v_r, a_r) theta = M(q) a_r + C(q, v) v_r + g(q), C from computeCoriolisMatrix, to 1e-12 of the
    largest term (measured 7e-15 N m on torques of ~100 N m), at random states of the loaded PUMA."""
    robot = puma.with_payload(2.3)
    ctrl = SlotineLi(robot, bodies="all")
    ctrl.reset(pinadapt.build(pinadapt.SimulationSettings(duration=0.02)).reference)
    m, d = robot.model, robot.model.createData()
    rng = np.random.default_rng(seed)
    q, v, v_r, a_r = (rng.normal(scale=2.0, size=3) for _ in range(4))
    lhs = ctrl.regressor(q, v, v_r, a_r) @ body_parameters(m)
    C = pin.computeCoriolisMatrix(m, d, q, v).copy()
    M = robot.mass_matrix(q)
    g = pin.computeGeneralizedGravity(m, d, q).copy()
    rhs = M @ a_r + C @ v_r + g
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-12 * np.abs(rhs).max())


def test_exact_parameters_leave_only_the_hold_error():
    """On the exact (loaded) model with the estimate frozen, the tracking error is the zero-order hold's: measured
    7.0e-4 deg at 1 ms and 8.8e-3 deg at 5 ms (order T^1.6); asserted below 2e-3 and 2e-2 deg, and at least 5x
    smaller at 1 ms than at 5 ms (an O(T^p), p > 1, discretisation error, not a modelling one)."""
    worst = {}
    for T in (1e-3, 5e-3):
        st = pinadapt.build(pinadapt.SimulationSettings(payload=2.3, period=T, inertia_scale=None))
        res = pinadapt.simulate(SlotineLi(st.true_robot, bodies="all", gamma=0.0), st.plant, st.reference)
        assert not res.diverged
        worst[T] = np.degrees(np.abs(res.error).max())
    assert worst[1e-3] < 2e-3 and worst[5e-3] < 2e-2
    assert worst[5e-3] > 5 * worst[1e-3]


#: Gains for the comparisons of the two forms (their tuned defaults differ).
GAINS = {"Lambda": 80.0, "Kd": 20.0, "gamma": 3.0}


@pytest.mark.parametrize("bodies", ["payload", "all"])
def test_aligned_without_delay_is_the_plain_form_bit_for_bit(short, bodies):
    runs = [
        pinadapt.simulate(SlotineLi(short.nominal, bodies=bodies, aligned=a, **GAINS), short.plant, short.reference)
        for a in (False, True)
    ]
    np.testing.assert_array_equal(runs[0].tau, runs[1].tau)
    np.testing.assert_array_equal(runs[0].diagnostics["theta_hat"], runs[1].diagnostics["theta_hat"])


def test_adaptation_moves_the_payload_mass_towards_the_truth(short):
    """The payload body's mass estimate starts at the nominal 11.36 kg and rises towards 11.36 + 2.3 within 0.3 s
    (the estimate is not asked to converge: Slotine-Li needs persistent excitation for that)."""
    ctrl = SlotineLi(short.nominal)
    res = pinadapt.simulate(ctrl, short.plant, short.reference)
    m0 = body_parameters(short.nominal.model)[ctrl.idx][0]
    m_hat = res.diagnostics["theta_hat"][:, 0]
    assert m_hat[-1] > m0 + 0.1


def test_defaults_follow_the_period():
    table = {1e-3: {"plain": {"a": 1}, "aligned": {"a": 3}}, 1e-2: {"plain": {"a": 2}, "aligned": {"a": 4}}}
    assert default_gains(1e-3, table) == {"a": 1}
    assert default_gains(8e-3, table) == {"a": 2}
    assert default_gains(2e-3, table, aligned=True) == {"a": 3}


@pytest.mark.parametrize(
    "options, exc, fragment",
    [
        ({"bodies": "nope"}, UnknownNameError, "payload"),
        ({"Lambda": -1.0}, InvalidParameterError, "Lambda"),
        ({"Kd": 0.0}, InvalidParameterError, "Kd"),
        ({"gamma": -1.0}, InvalidParameterError, "gamma"),
        ({"gamma": [1.0, 2.0]}, InvalidParameterError, "gamma"),
        ({"delay": -1}, InvalidParameterError, "delay"),
        ({"delay": 1.5}, InvalidParameterError, "delay"),
    ],
)
def test_bad_options(puma, options, exc, fragment):
    with pytest.raises(exc, match=fragment):
        make_controller("slotine-li", puma, **options)


def test_delay_longer_than_the_run(short):
    ctrl = SlotineLi(short.nominal, aligned=True, delay=short.reference.steps)
    with pytest.raises(InvalidParameterError, match="longer than the run"):
        ctrl.reset(short.reference)
