"""Faults beyond the paper: a payload picked up mid-motion, encoder quantization, sensor noise, saturation.

Oracles: the plain :class:`Plant` of the unloaded and of the loaded arm (the pick-up plant must be one, then the
other, bit for bit); the noise generator's seed (same seed, same run; another seed, another run); the encoder
resolution (measured angles are whole counts). The recovery bound of ``adaptive-residual`` is stated, not
measured: after the pick-up its error at the end of the run must be below one count of the 16-bit encoder of the
quantization scenario (360 / 2^16 = 0.0055 deg); with encoders and noise as well, the *true* error (q_true -
q_ref) must be within 5 standard deviations of the position noise (5 x 1e-4 rad = 0.029 deg).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pinadapt import Plant, run
from pinadapt.cli import main
from pinadapt.controllers import CONTROLLERS
from pinadapt.exceptions import InvalidParameterError
from pinadapt.faults import PayloadPickupPlant
from pinadapt.model import RobotModel
from pinadapt.reliability import (
    ENCODER_RESOLUTION,
    FAULT_SCENARIOS,
    FAULT_VARIANTS,
    NOISE_STD,
    SCENARIOS,
    fault_study,
    select,
)

T = 1e-3  # [s]
PAYLOAD = 2.3  # [kg]
ENCODER_COUNT_DEG = math.degrees(ENCODER_RESOLUTION)  # 0.0055 deg
NOISE_BOUND_DEG = 5 * math.degrees(NOISE_STD[0])  # 0.029 deg

needs_residual = pytest.mark.skipif(
    "adaptive-residual" not in CONTROLLERS, reason="controller 'adaptive-residual' is not registered yet"
)


# --------------------------------------------------------------------------------------------- the pick-up plant
def _torques(robot, q, steps: int) -> np.ndarray:
    """Gravity of the unloaded arm plus a ramp: a torque sequence that moves the arm a little, (steps, n) [N m]."""
    g = robot.gravity(q)
    return np.array([g + 0.5 * k * np.array([1.0, -1.0, 0.5]) for k in range(steps)])


def test_pickup_plant_is_the_unloaded_then_the_loaded_plant(puma):
    loaded = puma.with_payload(PAYLOAD)
    q0, v0 = np.radians([0.0, 45.0, 45.0]), np.zeros(3)
    k_pick = 11  # first sample at or after 0.0105 s
    pick = PayloadPickupPlant(puma, loaded, 0.0105, period=T)
    before, after = Plant(puma, T), Plant(loaded, T)
    pick.reset(q0, v0)
    before.reset(q0, v0)
    tau = _torques(puma, q0, 20)
    for k in range(k_pick):
        pick.step(tau[k])
        before.step(tau[k])
        assert not pick.picked
    np.testing.assert_array_equal(pick.q, before.q)  # same arithmetic: bit for bit
    np.testing.assert_array_equal(pick.v, before.v)
    after.reset(pick.q, pick.v)
    for k in range(k_pick, 20):
        pick.step(tau[k])
        after.step(tau[k])
        assert pick.picked
    np.testing.assert_array_equal(pick.q, after.q)
    np.testing.assert_array_equal(pick.v, after.v)
    assert pick.energy() == pytest.approx(after.energy(), rel=1e-12)
    before.reset(pick.q, pick.v)
    assert abs(before.energy() - pick.energy()) > 1e-3  # the unloaded arm's energy at the same state differs [J]


def test_pickup_at_zero_is_the_loaded_plant_and_reset_drops_the_payload(puma):
    loaded = puma.with_payload(PAYLOAD)
    q0 = np.radians([10.0, 30.0, 60.0])
    pick, ref = PayloadPickupPlant(puma, loaded, 0.0, period=T), Plant(loaded, T)
    pick.reset(q0, np.zeros(3))
    ref.reset(q0, np.zeros(3))
    tau = _torques(puma, q0, 5)
    for k in range(5):
        pick.step(tau[k])
        ref.step(tau[k])
    np.testing.assert_array_equal(pick.q, ref.q)
    pick.reset(q0, np.zeros(3))
    assert not pick.picked and pick.k == 0
    assert pick._model is puma.model  # back to the unloaded arm


def test_pickup_plant_refuses_another_arm(puma, tmp_path):
    p = tmp_path / "one.urdf"
    p.write_text(
        '<robot name="one"><link name="base"/><joint name="j1" type="revolute"><parent link="base"/>'
        '<child link="l1"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="100" velocity="10"/></joint>'
        '<link name="l1"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0"'
        ' iyz="0"/></inertial></link></robot>'
    )
    with pytest.raises(InvalidParameterError, match="same arm"):
        PayloadPickupPlant(puma, RobotModel.from_urdf(p), 0.3, period=T)


def test_run_with_a_pickup_matches_the_loaded_run_until_it_differs():
    # Before 0.3 s the pick-up run is the unloaded run; at the end it is neither (it carried the load for 1.2 s).
    kw = dict(controller="pd", payload=PAYLOAD, duration=0.5)
    picked = run(**kw, payload_pickup_time=0.3)
    empty = run(**{**kw, "payload": 0.0})
    k = int(round(0.3 / T))
    np.testing.assert_array_equal(picked.q_true[: k + 1], empty.q_true[: k + 1])
    assert np.max(np.abs(picked.q_true[-1] - empty.q_true[-1])) > 1e-6
    assert picked.settings["payload_pickup_time"] == 0.3


# --------------------------------------------------------------------------------------------- noise, encoders
def test_noise_is_seeded_reproducible_and_of_the_stated_size():
    kw = dict(controller="pd", duration=0.3, noise_std=NOISE_STD)
    a, b, c = run(**kw, seed=7), run(**kw, seed=7), run(**kw, seed=8)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.tau, b.tau)
    assert np.max(np.abs(a.q - c.q)) > 0
    # measured - true: zero-mean Gaussian of the given std; 301 x 3 samples, the std estimate within 15%
    dq, dv = (a.q - a.q_true).ravel(), (a.v - a.v_true).ravel()
    assert np.std(dq) == pytest.approx(NOISE_STD[0], rel=0.15)
    assert np.std(dv) == pytest.approx(NOISE_STD[1], rel=0.15)
    assert abs(np.mean(dq)) < 4 * NOISE_STD[0] / math.sqrt(dq.size)


def test_encoders_measure_whole_counts():
    res = run(controller="pd", duration=0.2, quantization=ENCODER_RESOLUTION, noise_std=NOISE_STD, seed=1)
    counts = res.q / ENCODER_RESOLUTION
    np.testing.assert_allclose(counts, np.round(counts), rtol=0, atol=1e-6)
    quantized_only = run(controller="pd", duration=0.2, quantization=ENCODER_RESOLUTION)
    assert np.max(np.abs(quantized_only.q - quantized_only.q_true)) <= ENCODER_RESOLUTION / 2 * (1 + 1e-9)


# --------------------------------------------------------------------------------------------- the fault study
@pytest.fixture(scope="module")
def cli_out(tmp_path_factory):
    """``pinadapt faults`` on the pick-up scenario with pd and (when registered) adaptive-residual."""
    out = tmp_path_factory.mktemp("faults")
    variants = ["pd"] + (["adaptive-residual"] if "adaptive-residual" in CONTROLLERS else [])
    rc = main(["faults", "--out", str(out), "--no-long", "--scenarios", "pickup", "--quiet", "--variants", *variants])
    assert rc == 0
    return out


def test_faults_command_writes_a_table_a_figure_and_json(cli_out):
    names = sorted(p.name for p in cli_out.iterdir())
    assert names == ["faults.json", "faults.md", "faults_pickup.png"]  # and no temporary file
    data = json.loads((cli_out / "faults.json").read_text())
    rows = data["rows"]
    assert {r["scenario_key"] for r in rows} == {"pickup"}
    md = (cli_out / "faults.md").read_text()
    assert "pinadapt faults --out" in md  # the command that made it
    for r in rows:
        assert f"| picked up at 0.3 s | {r['variant']} |" in md
        assert not r["diverged"]
    assert (cli_out / "faults_pickup.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    pd = next(r for r in rows if r["key"] == "pd")
    # pd has no integral action: it does not recover from the pick-up (the study tells the two apart)
    assert max(pd["settle_error_deg"]) > 10 * ENCODER_COUNT_DEG


@needs_residual
def test_residual_recovers_after_the_pickup(cli_out):
    rows = json.loads((cli_out / "faults.json").read_text())["rows"]
    r = next(r for r in rows if r["key"] == "adaptive-residual")
    assert max(r["settle_error_deg"]) < ENCODER_COUNT_DEG, r["settle_error_deg"]
    assert max(r["settle_error_deg"]) < 0.1 * max(r["max_error_deg"])  # the error shrank after the pick-up


@needs_residual
def test_residual_recovers_with_pickup_encoders_noise_and_saturation():
    res = run(
        controller="adaptive-residual", payload=PAYLOAD, duration=1.5, seed=3, **SCENARIOS["pick-up + encoders + noise"]
    )
    assert not res.diverged
    e_true = np.degrees(np.abs(res.q_true - res.q_ref))  # (N+1, n) [deg], the physical error
    assert np.max(e_true[-1]) < NOISE_BOUND_DEG, e_true[-1]
    assert np.max(e_true[-1]) < np.max(e_true[res.t >= 0.3])
    # saturation is on: the applied torque never exceeds the rated limits, and clipping is flagged
    from pinadapt import load_robot

    limit = load_robot("puma3").effort_limit
    assert np.all(np.abs(res.tau) <= limit + 1e-12)
    over = np.abs(res.tau_cmd) > limit
    np.testing.assert_array_equal(res.saturated, over)


def test_fault_study_rows_and_selection():
    (pd,) = select(FAULT_VARIANTS, ["pd"], "fault variant")
    scen = select(FAULT_SCENARIOS, ["encoders", "noise"], "fault scenario")
    assert [s.key for s in scen] == ["encoders", "noise"]
    rows, pickup = fault_study(variants=[pd], scenarios=scen, seed=0)
    assert [r["scenario"] for r in rows] == ["16-bit encoders", "sensor noise"]
    assert pickup == {}  # only the pick-up-only scenario is kept for the figure
    for r in rows:
        assert len(r["max_error_deg"]) == 3 and all(np.isfinite(r["max_error_deg"]))
        assert np.all(np.asarray(r["peak_torque_nm"]) <= np.array([97.6, 186.4, 89.4]) + 1e-9)
    again, _ = fault_study(variants=[pd], scenarios=scen[1:], seed=0)
    assert again[0]["max_error_deg"] == rows[1]["max_error_deg"]  # seeded: the same numbers
