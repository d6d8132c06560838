"""The plant's real-arm effects against their definitions, and the loop's measurement delay.

Tolerances: definitions that are the same floating-point operations are asserted exactly or to 1e-12 relative;
the lag's step response against 1 - exp(-t / T_a) to 1e-14 (the plant uses the exact solution over a held
step); the PD numbers of an independent computation to 0.5% (the issue's tolerance).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

import pinadapt
from pinadapt.controllers import Controller
from pinadapt.effects import PlantEffects, load_preset, presets, with_armature
from pinadapt.plant import Plant

J = np.array([0.784, 2.325, 0.577])  # [kg m^2]
B = np.array([5.80, 9.50, 3.98])  # [N m s/rad]
F = np.array([25.98, 10.62, 6.36])  # [N m]


def test_preset_puma560_reflects_motor_values_to_the_joint():
    """Corke's mdl_puma560 motor values reflected: B G^2, mean(|Tc+|, |Tc-|) G, Jm G^2 (the issue's digits)."""
    assert "puma560" in presets()
    p = load_preset("puma560")
    np.testing.assert_allclose(p["viscous"], B, atol=0.006)
    np.testing.assert_allclose(p["coulomb"], F, atol=0.006)
    np.testing.assert_allclose(p["armature"], J, atol=6e-4)
    eff = PlantEffects.make(3, effects="puma560", viscous=[1.0, 2.0, 3.0])  # explicit values override the preset
    np.testing.assert_array_equal(eff.viscous, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(eff.armature, p["armature"])


def test_armature_adds_to_the_mass_matrix_diagonal_and_aba_honours_it(puma):
    """Pinocchio's model.armature: CRBA gives M + diag(J), ABA solves with it, RNEA is its inverse."""
    arm = with_armature(puma, J)
    rng = np.random.default_rng(0)
    for _ in range(20):
        q, v, tau = rng.uniform(-3, 3, 3), rng.uniform(-2, 2, 3), rng.uniform(-50, 50, 3)
        M0, M1 = puma.mass_matrix(q), arm.mass_matrix(q)
        np.testing.assert_allclose(M1, M0 + np.diag(J), rtol=1e-12, atol=1e-12)
        a = arm.aba(q, v, tau)
        expected = np.linalg.solve(M0 + np.diag(J), tau - puma.nonlinear_effects(q, v))
        np.testing.assert_allclose(a, expected, rtol=1e-10, atol=1e-10)
    assert not np.any(puma.model.armature)  # the original model is untouched


def test_friction_torque_definition():
    eff = PlantEffects.make(3, viscous=B, coulomb=F, coulomb_velocity=0.01)
    for v in ([0.0, 0.0, 0.0], [0.01, -0.02, 1.0], [-3.0, 0.005, -1e-4]):
        v = np.array(v)
        np.testing.assert_allclose(eff.friction_torque(v), -B * v - F * np.tanh(v / 0.01), rtol=1e-15, atol=0)
    assert not PlantEffects.make(3, viscous=[0, 0, 0], armature=0.0).active  # zeros are off


def _rk4_reference(robot, q, v, u, h, torque):
    """One RK4 step of qdd = ABA(q, v, torque(v)) with the torque held (the definition)."""

    def f(q, v):
        return v, pin.aba(robot.model, robot.data, q, v, torque(v, u)).copy()

    k1 = f(q, v)
    k2 = f(q + h / 2 * k1[0], v + h / 2 * k1[1])
    k3 = f(q + h / 2 * k2[0], v + h / 2 * k2[1])
    k4 = f(q + h * k3[0], v + h * k3[1])
    return (
        q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
        v + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]),
    )


def test_plant_step_with_friction_is_rk4_of_the_friction_dynamics(puma):
    plant = Plant(puma, 1e-3, torque_limit=None, viscous=B, coulomb=F, coulomb_velocity=0.02)
    q0, v0, u = np.array([0.1, -0.4, 0.3]), np.array([0.5, -0.01, 0.0]), np.array([10.0, -60.0, 5.0])
    plant.reset(q0, v0)
    plant.step(u)
    q, v = _rk4_reference(puma, q0, v0, u, 1e-3, lambda v, u: u - B * v - F * np.tanh(v / 0.02))
    np.testing.assert_allclose(plant.q, q, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(plant.v, v, rtol=1e-13, atol=1e-15)


def test_effects_off_is_the_plant_of_today_bit_for_bit(puma):
    a = Plant(puma, 1e-3, substeps=2)
    b = Plant(puma, 1e-3, substeps=2, viscous=[0, 0, 0], coulomb=None, armature=[0, 0, 0], actuator_lag=0.0)
    assert not b.effects.active and b.robot is puma
    for p in (a, b):
        p.reset(np.array([0.1, 0.2, 0.3]), np.zeros(3))
        for _ in range(5):
            p.step(np.array([1.0, 50.0, -3.0]))
    np.testing.assert_array_equal(a.state, b.state)


def test_actuator_lag_step_response(puma):
    """T_a dtau/dt = u - tau: after the first command (0: steady state at 0), a unit step gives 1 - exp(-t/T_a),
    also for a stiff lag (T = 2.5 T_a, where RK4 on the lag would be off by 0.57)."""
    for lag, T in ((0.01, 1e-3), (0.002, 5e-3)):
        plant = Plant(puma, T, torque_limit=None, actuator_lag=lag)
        plant.reset(puma.neutral(), np.zeros(3))
        plant.step(np.zeros(3))
        np.testing.assert_array_equal(plant.tau_actuator, np.zeros(3))  # started in steady state with the command
        for k in range(1, 31):
            plant.step(np.ones(3))
            np.testing.assert_allclose(plant.tau_actuator, 1.0 - math.exp(-k * T / lag), rtol=0, atol=1e-14)


class _Recorder(Controller):
    """Zero torque; records the state each compute(k) received and each observed torque."""

    name = "recorder"

    def __init__(self, model):
        super().__init__(model)
        self.seen, self.observed = [], []

    def reset(self, reference):
        super().reset(reference)
        self.seen, self.observed = [], []

    def compute(self, k, q, v):
        self.seen.append((k, q.copy(), v.copy()))
        return self.u_n[k].copy(), np.zeros(self.model.nv)

    def observe(self, k, tau):
        self.observed.append((k, tau.copy()))


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_delay_indexing(puma, delay):
    """compute(k) gets the state measured at k - D (the initial state for k < D); observe(k) the applied torque."""
    setup = pinadapt.runs.build(pinadapt.SimulationSettings(payload=2.3, duration=0.02, check_feasible=False))
    ctrl = _Recorder(setup.nominal)
    res = pinadapt.simulate(ctrl, setup.plant, setup.reference, delay=delay)
    assert len(ctrl.seen) == res.steps == 20
    for k, q, v in ctrl.seen:
        j = max(k - delay, 0)
        np.testing.assert_array_equal(q, res.q_true[j])
        np.testing.assert_array_equal(v, res.v_true[j])
    for k in (0, 1, delay):
        assert ctrl.seen[k][0] == k
        np.testing.assert_array_equal(ctrl.seen[k][1], res.q_true[0] if k <= delay else res.q_true[k - delay])
    for k, tau in ctrl.observed:
        np.testing.assert_array_equal(tau, res.tau[k])
    np.testing.assert_array_equal(res.error, res.q_true - res.q_ref)  # the true state's error
    np.testing.assert_array_equal(res.error_measured, res.error)  # no sensor effects


def test_delay_with_noise_records_true_and_measured_errors():
    res = pinadapt.run(payload=2.3, duration=0.05, delay=2, noise_std=(1e-4, 1e-2), seed=3)
    np.testing.assert_array_equal(res.error, res.q_true - res.q_ref)
    np.testing.assert_array_equal(res.error_measured, res.q - res.q_ref)
    assert not np.array_equal(res.error, res.error_measured)


# The paper's case, PD, 2.3 kg, T = 1 ms: max errors of the true state from an independent computation [deg].
INDEPENDENT_PD = [
    ({"delay": 1}, [1.921, 1.573, 24.72]),
    ({"viscous": tuple(B)}, [4.206, 8.410, 13.88]),
    ({"armature": tuple(J)}, [3.509, 4.541, 25.98]),
]


@pytest.mark.parametrize(("effect", "expected"), INDEPENDENT_PD, ids=["delay1", "viscous", "armature"])
def test_pd_matches_an_independent_computation(effect, expected):
    m = pinadapt.compute_metrics(pinadapt.run(controller="pd", payload=2.3, **effect))
    np.testing.assert_allclose(m.max_error_deg, expected, rtol=0.005)


def test_settings_echo_the_effects_used():
    res = pinadapt.run(payload=2.3, duration=0.01, effects="puma560", actuator_lag=0.002)
    eff = res.settings["plant_effects"]
    assert eff["actuator_lag"] == 0.002 and len(eff["armature"]) == 3 and res.settings["effects"] == "puma560"
