"""Runs from settings: :func:`pinadapt.build` keeps the payload and the true inertias from the controller,
:func:`pinadapt.run` records every parameter, :class:`pinadapt.SimulationSettings` round-trips to a dict.

Tolerances: masses to pytest.approx's default (1e-6 relative), inertias to 1e-12 relative (one multiplication).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pinadapt import InvalidParameterError, SimulationSettings, build, run

KP = 100.0  # the paper's PD gains
KV = 20.0


def test_build_keeps_the_payload_and_the_true_inertias_away_from_the_controller(puma):
    setup = build(SimulationSettings(payload=2.3))
    total = sum(setup.plant.robot.model.inertias[j].mass for j in range(1, 4))
    nominal = sum(setup.controller.model.model.inertias[j].mass for j in range(1, 4))
    assert total - nominal == pytest.approx(2.3)
    assert setup.controller.model.payloads == ()
    np.testing.assert_allclose(setup.controller.model.inertia_scale, [1.1, 0.9, 1.1])
    I_nom = setup.controller.model.model.inertias[2].inertia
    np.testing.assert_allclose(I_nom, 0.9 * puma.model.inertias[2].inertia, rtol=1e-12)
    perfect = build(SimulationSettings(inertia_scale=None))
    for j in range(1, 4):
        np.testing.assert_array_equal(
            perfect.controller.model.model.inertias[j].inertia, puma.model.inertias[j].inertia
        )


def test_run_settings_echo_every_parameter():
    res = run(controller="pd", payload=1.15, period=2e-3)
    for name in SimulationSettings.__dataclass_fields__:
        assert name in res.settings, name
    assert res.settings["payload"] == 1.15 and res.settings["period"] == 2e-3
    assert res.settings["payload_frame"] == "tool"  # resolved from None
    assert res.settings["Kp"] == [KP] * 3 and res.settings["Kv"] == [KV] * 3
    assert res.steps == 500 and not res.diverged and res.reason == ""
    assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.tau))
    assert res.wall_time_s > 0.0
    with pytest.raises(InvalidParameterError, match="unknown fields"):
        run(controller="pd", gain=3.0)


def test_settings_dataclass_round_trip():
    s = SimulationSettings(payload=1.0, inertia_scale=(1.0, 1.0, 1.0), options={"Kp": np.array([1.0, 2.0, 3.0])})
    d = s.to_dict()
    assert d["options"]["Kp"] == [1.0, 2.0, 3.0]
    assert {f.name for f in dataclasses.fields(SimulationSettings)} == set(d)


def test_a_recorded_run_from_a_file_is_rebuilt_and_refused_when_the_file_changed(tmp_path):
    """SimulationSettings.from_record(result.settings) runs the same case again (the same torques, bit for bit);
    once the waypoint file has changed, build refuses it with an InvalidParameterError naming both sha256."""
    csv = tmp_path / "w.csv"
    csv.write_text("t,q1,q2,q3\n0,0,45,45\n0.3,5,40,50\n")
    res = run(SimulationSettings(waypoints=str(csv), controller="pd"), compare=False)
    recorded = res.settings["trajectory_source"]["sha256"]
    again = SimulationSettings.from_record(res.settings)
    assert again.trajectory_sha256 == recorded and again.waypoints == str(csv)
    np.testing.assert_array_equal(run(again, compare=False).tau, res.tau)
    csv.write_text("t,q1,q2,q3\n0,0,45,45\n0.3,6,40,50\n")
    with pytest.raises(InvalidParameterError) as err:
        build(again)
    msg = str(err.value)
    assert "changed" in msg and recorded in msg and "\n" not in msg
    with pytest.raises(InvalidParameterError, match="object or arrays"):
        SimulationSettings.from_record({**res.settings, "waypoints": None, "trajectory": "waypoints"})
