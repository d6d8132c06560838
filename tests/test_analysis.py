"""Tests of ``pinadapt.analysis``: analytic vs identified A, B, and the validity of the linearization.

Oracles: Pinocchio's linearization (``RobotModel.linearize_discrete``) at the same points; results whose
identified model is replaced by a known one (errors must then be exactly 0, or equal the nominal model's own
error); the exact structure of the dynamics (ABA is affine in the torque, so a torque perturbation has no
higher-order term; the remainder of a smooth function is quadratic in the step).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import pinadapt
from pinadapt.analysis import (
    compare_identified,
    linearization_validity,
    linearize_along,
    model_torques,
    reference_of,
    relative_error,
    sample_indices,
)
from pinadapt.exceptions import InvalidParameterError

DEG = 180.0 / math.pi


@pytest.fixture(scope="module")
def short_setup():
    """The first 0.2 s of the paper's run with the 2.3 kg payload, adaptive in degrees (200 steps)."""
    s = pinadapt.SimulationSettings(controller="adaptive", payload=2.3, duration=0.2, options={"units": "deg"})
    setup = pinadapt.build(s)
    res = pinadapt.simulate(setup.controller, setup.plant, setup.reference, settings=s.to_dict())
    return setup, res


@pytest.fixture(scope="module")
def paper_deg_run():
    return pinadapt.run(controller="adaptive", payload=2.3, options={"units": "deg"})


# ---------------------------------------------------------------------------------------------- A(k), B(k)
@pytest.mark.parametrize("method", ["zoh", "euler"])
def test_linearize_along_matches_pinocchio_and_scales(short_setup, method):
    """A(k), B(k) at the model's own RNEA torques equal linearize_discrete there (exactly); in degrees
    A_s = S A S^-1 = A (one factor for every entry) and B_s = (180/pi) B (1e-15 relative)."""
    setup, _ = short_setup
    model, ref = setup.true_robot, setup.reference
    A, B = linearize_along(model, ref, method=method, indices=[0, 50, 199])
    A_d, B_d = linearize_along(model, ref, method=method, units="deg", indices=[0, 50, 199])
    for i, k in enumerate((0, 50, 199)):
        tau = model.rnea(ref.q[k], ref.v[k], ref.a[k])
        A_k, B_k = model.linearize_discrete(ref.q[k], ref.v[k], tau, ref.period, method)
        np.testing.assert_array_equal(A[i], A_k)
        np.testing.assert_array_equal(B[i], B_k)
    np.testing.assert_allclose(A_d, A, rtol=1e-15)
    np.testing.assert_allclose(B_d, DEG * B, rtol=1e-15)


def test_reference_of_rebuilds_the_reference(short_setup):
    setup, res = short_setup
    ref = reference_of(res, setup.nominal)
    for key in ("t", "q", "v", "a"):
        np.testing.assert_array_equal(getattr(ref, key), getattr(setup.reference, key))
    assert ref.period == pytest.approx(setup.reference.period, rel=1e-12)


# ---------------------------------------------------------------------------------------------- comparison
def test_compare_identified_errors_are_the_definitions(short_setup):
    """e_A(k) = ||A_hat - A_true||_F / ||A_true||_F etc., against a direct computation at every step (1e-12)."""
    setup, res = short_setup
    cmp = compare_identified(res, setup.true_robot, setup.nominal, setup.reference)
    N = res.steps
    np.testing.assert_array_equal(cmp["k"], np.arange(N))
    A_true, B_true = linearize_along(setup.true_robot, setup.reference, units="deg", indices=np.arange(N))
    u_n = model_torques(setup.nominal, setup.reference)
    A_nom, B_nom = linearize_along(setup.nominal, setup.reference, tau=u_n, units="deg", indices=np.arange(N))
    A_hat, B_hat = res.diagnostics["A_hat"], res.diagnostics["B_hat"]
    fro = lambda X: np.sqrt(np.sum(X**2, axis=(1, 2)))  # noqa: E731
    np.testing.assert_allclose(cmp["A_rel_err_true"], fro(A_hat - A_true) / fro(A_true), rtol=1e-12)
    np.testing.assert_allclose(cmp["B_rel_err_true"], fro(B_hat - B_true) / fro(B_true), rtol=1e-12)
    np.testing.assert_allclose(cmp["A_rel_err_nom"], fro(A_hat - A_nom) / fro(A_nom), rtol=1e-12)
    np.testing.assert_allclose(cmp["B_rel_err_nom"], fro(B_hat - B_nom) / fro(B_nom), rtol=1e-12)
    np.testing.assert_allclose(cmp["A_dyn_rel_err_true"], fro(A_hat - A_true) / fro(A_true - np.eye(6)), rtol=1e-12)
    tau_true = model_torques(setup.true_robot, setup.reference)
    bias = np.einsum("kij,kj->ki", B_true, u_n[:N] - tau_true[:N])
    np.testing.assert_allclose(cmp["bias_true"], bias, rtol=1e-12, atol=1e-15)


def test_compare_identified_is_zero_for_the_true_model(short_setup):
    """A result whose 'identified' model is the true one has zero errors against the true model, and against the
    nominal exactly the nominal model's own error."""
    setup, res = short_setup
    N = res.steps
    A_true, B_true = linearize_along(setup.true_robot, setup.reference, units="deg", indices=np.arange(N))
    fake = pinadapt.SimulationResult(**{**res.__dict__, "diagnostics": {"A_hat": A_true, "B_hat": B_true}})
    cmp = compare_identified(fake, setup.true_robot, setup.nominal, setup.reference)
    assert np.all(cmp["A_rel_err_true"] == 0.0) and np.all(cmp["B_rel_err_true"] == 0.0)
    np.testing.assert_allclose(cmp["A_rel_err_nom"] * np.linalg.norm(cmp["A_nom"], axis=(1, 2)),
                               cmp["A_rel_err_nom_vs_true"] * np.linalg.norm(cmp["A_true"], axis=(1, 2)),
                               rtol=1e-12)  # fmt: skip
    assert np.all(cmp["B_rel_err_nom_vs_true"] > 0.1)  # 10% inertia error + 2.3 kg: the nominal B is far off


def test_perfect_nominal_has_no_bias():
    """Without payload and with a perfect nominal model the true and nominal linearizations coincide and the
    affine term of the true perturbation dynamics about u_n vanishes."""
    s = pinadapt.SimulationSettings(controller="adaptive", duration=0.05, inertia_scale=None)
    setup = pinadapt.build(s)
    res = pinadapt.simulate(setup.controller, setup.plant, setup.reference, settings=s.to_dict())
    cmp = compare_identified(res, setup.true_robot, setup.nominal)
    np.testing.assert_allclose(cmp["A_nom"], cmp["A_true"], rtol=1e-12, atol=1e-15)
    assert np.all(cmp["A_rel_err_nom_vs_true"] < 1e-12)
    assert np.max(np.abs(cmp["bias_true"])) < 1e-12


def test_decimation(short_setup):
    setup, res = short_setup
    cmp = compare_identified(res, setup.true_robot, setup.nominal, max_samples=30)
    assert len(cmp["k"]) <= 30 and cmp["k"][0] == 0 and np.all(np.diff(cmp["k"]) == 7)  # ceil(200 / 30)
    assert cmp["A_true"].shape == (len(cmp["k"]), 6, 6)
    np.testing.assert_array_equal(sample_indices(10, 20), np.arange(10))
    np.testing.assert_array_equal(sample_indices(10, None), np.arange(10))
    np.testing.assert_array_equal(sample_indices(10, 3), [0, 4, 8])


def test_refuses_a_result_without_identified_model():
    res = pinadapt.run(controller="pd", duration=0.01)
    setup = pinadapt.build(pinadapt.SimulationSettings(duration=0.01))
    with pytest.raises(InvalidParameterError) as exc:
        compare_identified(res, setup.true_robot, setup.nominal)
    assert exc.value.name == "result"


def test_relative_error_nan_where_unknown():
    X = np.stack([np.eye(2), 2 * np.eye(2)])
    X_hat = X.copy()
    X_hat[1] = np.nan
    e = relative_error(X_hat, X)
    assert e[0] == 0.0 and np.isnan(e[1])


# ---------------------------------------------------------------------------------------------- wiring
def test_run_adds_the_comparison_for_identifying_controllers(paper_deg_run):
    """pinadapt.run puts the analytic A, B and the errors into the diagnostics of an adaptive run, every step."""
    d = paper_deg_run.diagnostics
    N = paper_deg_run.steps
    for key in ("A_nom", "B_nom", "A_true", "B_true"):
        assert d[key].shape[0] == N
    for key in ("A_rel_err_true", "B_rel_err_true", "A_rel_err_nom", "B_rel_err_nom", "A_dyn_rel_err_true"):
        assert d[key].shape == (N,) and np.all(np.isfinite(d[key])), key
    np.testing.assert_array_equal(d["compare_k"], np.arange(N))
    assert "A_true" not in pinadapt.run(controller="pd", duration=0.01).diagnostics


def test_compare_can_be_switched_off():
    res = pinadapt.run(controller="adaptive", duration=0.01, compare=False)
    assert "A_hat" in res.diagnostics and "A_true" not in res.diagnostics


@pytest.mark.rounding
def test_the_surprise_B_found_A_not(paper_deg_run):
    """Along the paper's motion (2.3 kg, degrees), after the first 0.1 s: B is identified within tens of percent
    (median error < 1), better than the nominal model knows it, while A is off by more than an order of
    magnitude more (median e_A > 10 median e_B) and its dynamics part by orders of magnitude (median
    e_A,dyn > 100): the data do not excite A, and A absorbs the affine term the linear model lacks."""
    d = paper_deg_run.diagnostics
    sel = d["compare_k"] >= 100
    eB, eA, eAd = (np.median(d[k][sel]) for k in ("B_rel_err_true", "A_rel_err_true", "A_dyn_rel_err_true"))
    assert eB < 1.0
    assert eB < np.median(d["B_rel_err_nom_vs_true"][sel])
    assert eA > 10 * eB
    assert eAd > 100


# ---------------------------------------------------------------------------------------------- Figs. 3-5
@pytest.fixture(scope="module")
def loaded_model_and_reference():
    setup = pinadapt.build(pinadapt.SimulationSettings(payload=2.3))
    return setup.true_robot, setup.reference


def test_torque_perturbation_has_no_higher_order_term(loaded_model_and_reference):
    """ABA is affine in the torque (qdd = M^-1 (tau - h)): the remainder of a torque-only perturbation is
    rounding (< 1e-9 of the first-order term)."""
    model, ref = loaded_model_and_reference
    lv = linearization_validity(model, ref, stride=50)
    assert np.max(np.abs(lv["higher_order_tau"])) < 1e-9 * np.max(np.abs(lv["first_order_tau"]))


def test_remainder_is_second_order(loaded_model_and_reference):
    """Halving the perturbation halves the first-order term (1e-12) and quarters the remainder (0.25 +- 0.03)."""
    model, ref = loaded_model_and_reference
    a = linearization_validity(model, ref, dq_deg=1.0, dtau=0.0, stride=100)
    b = linearization_validity(model, ref, dq_deg=0.5, dtau=0.0, stride=100)
    np.testing.assert_allclose(b["first_order"], 0.5 * a["first_order"], rtol=1e-12, atol=1e-15)
    big = np.abs(a["higher_order"]) > 1e-3 * np.abs(a["higher_order"]).max()
    ratio = b["higher_order"][big] / a["higher_order"][big]
    assert np.all(np.abs(ratio - 0.25) < 0.03)


def test_papers_one_degree_perturbation_is_in_the_linear_range(loaded_model_and_reference):
    """The paper's Figs. 3-5 claim: for a 1 deg (and 1 deg/s, 1 N m) perturbation along the motion with the
    maximum load, the higher-order terms are negligible: below 10% of the first-order term, per joint."""
    model, ref = loaded_model_and_reference
    lv = linearization_validity(model, ref, stride=10)
    assert lv["first_order"].shape == (len(lv["t"]), 3)
    assert np.all(lv["ratio"] < 0.1), lv["ratio"]


def test_validity_bad_arguments(loaded_model_and_reference):
    model, ref = loaded_model_and_reference
    with pytest.raises(InvalidParameterError) as exc:
        linearization_validity(model, ref, dq_deg=[1.0, 2.0])
    assert exc.value.name == "dq_deg"
    with pytest.raises(InvalidParameterError) as exc:
        linearization_validity(model, ref, stride=0)
    assert exc.value.name == "stride"
