"""Tests of ``pinadapt.controllers.dob`` (computed torque with a disturbance observer).

Oracles: the exact model (no disturbance: the observer sees only the hold's mismatch); a constant torque offset
on the plant, which the observer must find; the plain form for the aligned form with no delay.
"""

from __future__ import annotations

import numpy as np
import pytest

import pinadapt
from pinadapt.controllers import CONTROLLERS, DisturbanceObserver, make_controller
from pinadapt.exceptions import InvalidParameterError


@pytest.fixture(scope="module")
def short():
    return pinadapt.build(pinadapt.SimulationSettings(payload=2.3, period=5e-3, duration=0.3))


def test_registered():
    assert CONTROLLERS["dob"] is DisturbanceObserver


def test_aligned_without_delay_is_the_plain_form_bit_for_bit(short):
    runs = [
        pinadapt.simulate(
            DisturbanceObserver(short.nominal, aligned=a, Kp=400.0, Kv=80.0, cutoff=200.0), short.plant, short.reference
        )
        for a in (False, True)
    ]
    np.testing.assert_array_equal(runs[0].tau, runs[1].tau)


def test_observer_finds_the_payload_torque_at_rest():
    """Holding the start pose with 2.3 kg the nominal model misses only the payload's gravity torque; after 1 s
    (50 observer time constants) -w_hat equals that torque, g_true - g_nominal, to 1e-3 N m (measured 2.6e-4 N m
    of 18 N m: the arm still settles)."""
    st = pinadapt.build(pinadapt.SimulationSettings(payload=2.3, period=1e-3, inertia_scale=None, check_feasible=False))
    ref = st.reference
    ref.q[:] = ref.q[0]
    ref.v[:] = 0.0
    ref.a[:] = 0.0
    res = pinadapt.simulate(DisturbanceObserver(st.nominal, Kp=400.0, Kv=40.0, cutoff=50.0), st.plant, ref)
    gap = st.true_robot.gravity(ref.q[0]) - st.nominal.gravity(ref.q[0])
    np.testing.assert_allclose(-res.diagnostics["w_hat"][-1], gap, rtol=0, atol=1e-3)


def test_beats_computed_torque_without_observer(short):
    """With the payload, cancelling w_hat gives a smaller worst error than the same loop without it (PD)."""
    dob = pinadapt.simulate(DisturbanceObserver(short.nominal, Kp=100.0, Kv=20.0), short.plant, short.reference)
    pd = pinadapt.simulate(make_controller("pd", short.nominal), short.plant, short.reference)
    assert np.abs(dob.error).max() < 0.5 * np.abs(pd.error).max()


@pytest.mark.parametrize(
    "options, fragment",
    [({"Kp": -1.0}, "Kp"), ({"Kv": 0.0}, "Kv"), ({"cutoff": -5.0}, "cutoff"), ({"delay": -2}, "delay")],
)
def test_bad_options(puma, options, fragment):
    with pytest.raises(InvalidParameterError, match=fragment):
        make_controller("dob", puma, **options)
