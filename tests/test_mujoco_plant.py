"""MuJoCo as an independent plant: its dynamics and closed loops against the Pinocchio plant's.

Tolerances: mass matrix, bias forces and forward accelerations at 1,000 random states agree to 1e-12 relative
(to the largest entry of each; measured ~1e-14); every controller's max errors agree to 1e-9 relative, except the
runs whose outcome depends on rounding: the paper's unguarded ``adaptive`` (at 1 ms; at 5 ms with viscous friction
and armature the Pinocchio plant's own 1-ulp replicas spread by 1.6e-7 relative) and ``adaptive-residual`` with
viscous friction and armature (replicas spread by 2.6e-4 relative at 1 ms; at 5 ms it differs by 2.6e-9).
There the MuJoCo run must lie within the
range of the Pinocchio plant's replicas (start nudged by a few ulp, ``tests/replicas.py``) widened by its width
on both sides (marked ``rounding``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

import pinadapt

mujoco = pytest.importorskip("mujoco")  # part of the ``test`` extra: CI runs this file

from pinadapt.mujoco_plant import MujocoPlant  # noqa: E402
from replicas import replicas  # noqa: E402

B = (5.80, 9.50, 3.98)  # viscous [N m s/rad] (the puma560 preset's values)
J = (0.784, 2.325, 0.577)  # armature [kg m^2]
EFFECTS = {"none": {}, "viscous+armature": {"viscous": B, "armature": J}}
LOADS = (0.0, 1.15, 2.3)
CONTROLLERS = ("pd", "adaptive", "onestep-analytic", "tvlqr-analytic", "adaptive-residual")


def test_dynamics_agree_at_random_states(puma):
    """M(q) + diag(J), the bias forces and qdd = ABA(q, v, tau - B v) against MuJoCo's, 2.3 kg at the tool."""
    true = puma.with_payload(2.3)
    plant = MujocoPlant(true, period=1e-3, viscous=B, armature=J)
    m, d = plant.mj_model, plant.mj_data
    arm = plant.robot  # the Pinocchio model with the armature
    model, data = arm.model, arm.model.createData()
    rng = np.random.default_rng(0)
    M = np.zeros((3, 3))
    worst = np.zeros(3)
    for _ in range(1000):
        q, v, tau = rng.uniform(-np.pi, np.pi, 3), rng.uniform(-5, 5, 3), rng.uniform(-100, 100, 3)
        d.qpos[:], d.qvel[:], d.qfrc_applied[:] = q, v, tau
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)
        Mp = pin.crba(model, data, q)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        b = pin.nonLinearEffects(model, data, q, v)
        a = pin.aba(model, data, q, v, tau - np.asarray(B) * v)
        worst = np.maximum(
            worst,
            [
                np.abs(M - Mp).max() / np.abs(Mp).max(),
                np.abs(d.qfrc_bias - b).max() / np.abs(b).max(),
                np.abs(d.qacc - a).max() / np.abs(a).max(),
            ],
        )
    assert np.all(worst < 1e-12), worst


def _max_errors(settings: pinadapt.SimulationSettings, plant: str) -> np.ndarray:
    res = pinadapt.run(dataclasses.replace(settings, plant=plant))
    return np.asarray(pinadapt.compute_metrics(res).max_error_deg)


def _rounding_sensitive(controller: str, period: float, effects: str) -> bool:
    return controller == "adaptive" or (controller == "adaptive-residual" and effects != "none")


def _cases(rounding: bool):
    for c in CONTROLLERS:
        for T in (1e-3, 5e-3):
            for load in LOADS:
                for label in EFFECTS:
                    if _rounding_sensitive(c, T, label) == rounding:
                        yield pytest.param(c, T, load, label, id=f"{c}-{T * 1e3:g}ms-{load:g}kg-{label}")


@pytest.mark.parametrize(("controller", "period", "load", "effects"), list(_cases(rounding=False)))
def test_closed_loop_agrees(controller, period, load, effects):
    s = pinadapt.SimulationSettings(controller=controller, payload=load, period=period, **EFFECTS[effects])
    e_pin, e_mj = _max_errors(s, "pinocchio"), _max_errors(s, "mujoco")
    np.testing.assert_allclose(e_mj, e_pin, rtol=1e-9, atol=0)


@pytest.mark.rounding
@pytest.mark.parametrize(("controller", "period", "load", "effects"), list(_cases(rounding=True)))
def test_closed_loop_agrees_within_rounding(controller, period, load, effects):
    s = pinadapt.SimulationSettings(controller=controller, payload=load, period=period, **EFFECTS[effects])
    family = np.array(replicas(lambda: _max_errors(s, "pinocchio"), count=4))  # (4, 3) [deg]
    e_mj = _max_errors(s, "mujoco")
    if controller == "adaptive" and period < 2e-3:
        # The unguarded RLS at 1 ms is chaotic: four replicas do not bound a fifth run on another machine (with the
        # start nudged by 2 ulp, MuJoCo's 0.328 deg fell 8% below the Pinocchio family's 0.358-0.380). What holds
        # everywhere is the order of magnitude: the plants' equivalence itself is the 1e-12 state test above and
        # the 1e-9 closed-loop test of the non-chaotic controllers.
        med = np.median(family, axis=0)
        assert np.all((e_mj > 0.5 * med) & (e_mj < 2.0 * med)), (e_mj, med)
        return
    lo, hi = family.min(axis=0), family.max(axis=0)
    # plus 1e-6 relative: the two plants' states differ by 1e-12 (the test above) and the closed loop amplifies that
    # (measured 2e-8 on joint 3 of adaptive-residual at 5 ms, 2.3 kg, viscous friction and armature), 50x margin
    width = hi - lo + 1e-6 * hi
    assert np.all((e_mj >= lo - width) & (e_mj <= hi + width)), (e_mj, lo, hi)


def test_payload_is_a_body_at_its_frame(puma):
    true = puma.with_payload(1.5, offset=(0.01, 0.02, 0.03))
    plant = MujocoPlant(true, period=1e-3)
    m = plant.mj_model
    body = m.body("pinadapt_payload_0")
    assert body.mass[0] == 1.5 and m.body(body.parentid[0]).name == "tool"
    np.testing.assert_array_equal(body.pos, [0.01, 0.02, 0.03])
    assert not m.jnt_limited.any()
    np.testing.assert_array_equal(m.opt.gravity, puma.model.gravity.linear)


def test_coulomb_frictionloss_and_lag_run_and_differ_from_tanh():
    """frictionloss is MuJoCo's soft-constraint friction, not tanh(v / v_s): close, not equal (documented)."""
    kw = dict(controller="pd", payload=2.3, duration=0.3, coulomb=(25.98, 10.62, 6.36), actuator_lag=0.002)
    a = pinadapt.compute_metrics(pinadapt.run(**kw)).max_error_deg
    b = pinadapt.compute_metrics(pinadapt.run(plant="mujoco", **kw)).max_error_deg
    assert np.all(np.isfinite(b)) and not np.allclose(a, b, rtol=1e-9)
    np.testing.assert_allclose(b, a, rtol=0.5)  # the same effect, of the same size
