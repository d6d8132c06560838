"""Tests of ``pinadapt.controllers.analytic`` and of the Riccati step of ``controllers.base`` (Eqs. 16-20).

Oracles: scipy.linalg.solve_discrete_are for the stationary LQ; Pinocchio's linearization at the reference for
the gains; the equivalence of a criterion in degrees with the SI criterion of weight S Q S.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

import pinadapt
from pinadapt.controllers.analytic import common_suffix, reference_linearization, scale_model, stationary_gain
from pinadapt.controllers.base import Diagnostics, backward_riccati, one_step_gain, riccati_step
from pinadapt.exceptions import InvalidParameterError, UnknownNameError
from pinadapt.trajectory import make_trajectory, sample_reference

DEG = 180.0 / np.pi


@pytest.fixture(scope="module")
def nominal():
    return pinadapt.load_robot("puma3").with_inertia_scale((1.1, 0.9, 1.1))


@pytest.fixture(scope="module")
def reference():
    """The paper's motion, then a 0.3 s hold at the goal, sampled at T = 4 ms (326 samples: the algebra checked
    here does not depend on T, and the test stays fast)."""
    st = pinadapt.build(pinadapt.SimulationSettings(duration=1.3, period=4e-3))
    return st.reference


def _random_system(rng, n=3):
    A = np.eye(2 * n) + 0.05 * rng.standard_normal((2 * n, 2 * n))
    B = 0.1 * rng.standard_normal((2 * n, n))
    return A, B


# ---------------------------------------------------------------------------------------------- Riccati
@pytest.mark.parametrize("seed", [0, 1])
def test_tvlqr_converges_to_the_dare_gain_on_a_time_invariant_system(seed):
    """Eqs. (18)-(19) iterated backward from P(N) = S = 0 over 3000 steps on a constant (A, B) give at k = 0 the
    stationary gain of scipy's DARE (1e-8 relative), and P(0) its solution."""
    rng = np.random.default_rng(seed)
    A, B = _random_system(rng)
    Q, R = 0.1 * np.eye(6), np.diag([1e-2, 2e-2, 5e-3])
    P = np.zeros((6, 6))
    for _ in range(3000):
        K, P = riccati_step(A, B, Q, R, P)
    P_dare = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K_dare = np.linalg.solve(R + B.T @ P_dare @ B, B.T @ P_dare @ A)
    np.testing.assert_allclose(K, K_dare, rtol=1e-8, atol=1e-8 * np.abs(K_dare).max())
    np.testing.assert_allclose(P, P_dare, rtol=1e-8, atol=1e-8 * np.abs(P_dare).max())
    K_s, P_s = stationary_gain(A, B, Q, R)
    np.testing.assert_allclose(K_s, K_dare, rtol=1e-12)


def test_riccati_step_is_the_dare_fixed_point():
    """At the DARE solution one step of Eq. (19) returns it (1e-9 relative): the A' P B K form is right."""
    rng = np.random.default_rng(2)
    A, B = _random_system(rng)
    Q, R = np.eye(6), np.eye(3)
    P_dare = scipy.linalg.solve_discrete_are(A, B, Q, R)
    _, P = riccati_step(A, B, Q, R, P_dare)
    np.testing.assert_allclose(P, P_dare, rtol=1e-9, atol=1e-9 * np.abs(P_dare).max())


def test_one_step_gain_is_the_first_riccati_step_from_Q():
    """Eq. (23) is Eq. (18) with P(k+1) = Q: the one-step criterion is a one-stage LQ with terminal weight Q."""
    A, B = _random_system(np.random.default_rng(3))
    Q, R = 0.1 * np.eye(6), 1e-3 * np.eye(3)
    K, _ = riccati_step(A, B, Q, R, Q)
    np.testing.assert_allclose(one_step_gain(A, B, Q, R), K, rtol=1e-12)


def test_backward_riccati_is_the_textbook_recursion():
    """The pass (one product G' P G + diag(Q, R) per step, Eqs. 18-19 from its blocks) against the textbook
    expressions K = (R + B' P B)^-1 B' P A, P = A' P A + Q - A' P B K, (P + P') / 2 from the same P(k+1), on 200
    random steps: 1e-12 relative (a reordering of the same sums); every P(k+1) exactly symmetric."""
    rng = np.random.default_rng(6)
    A = np.stack([_random_system(rng)[0] for _ in range(200)])
    B = 0.1 * rng.standard_normal((200, 6, 3))
    Q, R = np.diag([1e4, 1e4, 1e4, 0.1, 0.1, 0.1]), 1e-6 * np.eye(3)
    K, P_next = backward_riccati(A, B, Q, R)
    np.testing.assert_array_equal(P_next[-1], scipy.linalg.solve_discrete_are(A[-1], B[-1], Q, R))
    for k in range(199, 0, -1):  # each step from the pass's own P(k+1)
        P = P_next[k]
        PB = P @ B[k]
        K_k = np.linalg.solve(R + B[k].T @ PB, PB.T @ A[k])
        np.testing.assert_allclose(K[k], K_k, rtol=0, atol=1e-12 * np.abs(K_k).max())
        P = A[k].T @ P @ A[k] + Q - A[k].T @ PB @ K_k
        P = 0.5 * (P + P.T)
        np.testing.assert_allclose(P_next[k - 1], P, rtol=0, atol=1e-12 * np.abs(P).max())
        np.testing.assert_array_equal(P_next[k - 1], P_next[k - 1].T)
    K1, P1 = riccati_step(A[5], B[5], Q, R, P_next[5])  # the single step is the pass's step
    np.testing.assert_array_equal(K1, K[5])
    np.testing.assert_array_equal(P1, P_next[4])


@pytest.mark.parametrize("seed", [9, 10])
def test_riccati_pass_is_as_accurate_as_the_standard_form(seed):
    """K and P(k+1) of the Cholesky pass against the standard form (M = G' P G + diag(Q, R), K = M_22^-1 M_21,
    P = M_11 - M_12 K) run in long double, on 300 random steps of a 6-state, 3-input system (per sample, relative
    to its largest entry): within 3 times the standard form's own error in double and below 5e-12 (near-deadbeat
    weights, cond(R + B' P B) up to 3e4: the standard form in double is 1.0e-12 off, the pass 1.4e-12)."""
    from pinadapt.controllers.base import riccati_pass, riccati_reference

    rng = np.random.default_rng(seed)
    A = np.stack([_random_system(rng)[0] for _ in range(300)])
    B = 0.1 * rng.standard_normal((300, 6, 3))
    Q, R = np.diag([1e4, 1e4, 1e4, 0.1, 0.1, 0.1]), 1e-6 * np.eye(3)
    S = scipy.linalg.solve_discrete_are(A[-1], B[-1], Q, R)
    K, P_next, P0 = riccati_pass(A, B, Q, R, S)
    K_ref, P_ref = riccati_reference(A, B, Q, R, S)
    K_std, P_std = riccati_reference(A, B, Q, R, S, dtype=np.float64)

    def off(x, ref):
        return float((np.abs(x - ref).max(axis=(1, 2)) / np.abs(ref).max(axis=(1, 2))).max())

    assert off(K, K_ref) < min(5e-12, 3 * max(off(K_std, K_ref), 1e-15))
    assert off(P_next, P_ref[1:]) < min(5e-12, 3 * max(off(P_std[1:], P_ref[1:]), 1e-15))
    np.testing.assert_array_equal(P_next[-1], S)
    np.testing.assert_array_equal(P_next, np.swapaxes(P_next, 1, 2))
    np.testing.assert_array_equal(P0, P0.T)


def test_riccati_pass_in_chunks_is_the_pass_bit_for_bit():
    """A pass started from the P(0) of the pass after it continues that pass: the gains and P(k+1) of two chunks
    are the bits of one pass (what a sliced re-plan relies on)."""
    from pinadapt.controllers.base import riccati_pass

    rng = np.random.default_rng(11)
    A = np.stack([_random_system(rng)[0] for _ in range(60)])
    B = 0.1 * rng.standard_normal((60, 6, 3))
    Q, R = np.diag([1e4, 1e4, 1e4, 0.1, 0.1, 0.1]), 1e-6 * np.eye(3)
    S = scipy.linalg.solve_discrete_are(A[-1], B[-1], Q, R)
    K, P_next, P0 = riccati_pass(A, B, Q, R, S)
    K2, P2, P_mid = riccati_pass(A[25:], B[25:], Q, R, S)
    K1, P1, P0_1 = riccati_pass(A[:25], B[:25], Q, R, P_mid)
    np.testing.assert_array_equal(np.concatenate((K1, K2)), K)
    np.testing.assert_array_equal(np.concatenate((P1, P2)), P_next)
    np.testing.assert_array_equal(P0_1, P0)


def test_stacked_cholesky_solve_and_its_determinant():
    """cholesky_solve on stacks of SPD matrices (n = 1, 3, 7; condition numbers up to 2e4) against np.linalg.solve
    and np.linalg.det: per matrix within cond(S) * 1e-15 relative (observed up to 4.6e-13); an indefinite matrix
    raises."""
    from pinadapt.controllers.base import cholesky_solve

    rng = np.random.default_rng(12)
    for n in (1, 3, 7):
        X = rng.standard_normal((50, n, n))
        S = X @ np.swapaxes(X, 1, 2) + 1e-3 * np.eye(n)
        Y = rng.standard_normal((50, n, 2 * n))
        sol, det = cholesky_solve(S, Y)
        ref = np.linalg.solve(S, Y)
        tol = 1e-15 * np.linalg.cond(S)
        assert np.all(np.abs(sol - ref).max(axis=(1, 2)) <= tol * np.abs(ref).max(axis=(1, 2)))
        assert np.all(np.abs(det - np.linalg.det(S)) <= tol * np.abs(np.linalg.det(S)))
    with pytest.raises(np.linalg.LinAlgError):
        cholesky_solve(-np.eye(3)[None], np.ones((1, 3, 1)))


def test_stacked_one_step_gain_has_each_gains_bits():
    """Eq. (23) on stacks of A, B gives every gain the bits of the call on that sample alone."""
    rng = np.random.default_rng(7)
    A = np.stack([_random_system(rng)[0] for _ in range(20)])
    B = 0.1 * rng.standard_normal((20, 6, 3))
    Q, R = 0.1 * np.eye(6), 1e-6 * np.eye(3)
    K = one_step_gain(A, B, Q, R)
    for k in range(20):
        np.testing.assert_array_equal(K[k], one_step_gain(A[k], B[k], Q, R))


def test_lazy_diagnostics_are_computed_once_when_read():
    """A lazy entry is listed among the keys but computed only when read, once; copies, ``{**d}``, items and
    pickling read it; setting a key replaces a pending one."""
    import pickle

    calls = []

    def costly():
        calls.append(1)
        return np.arange(3.0)

    d = Diagnostics({"a": np.zeros(2)}, lazy={"b": costly, "c": costly})
    assert list(d) == ["a", "b", "c"] and len(d) == 3 and "b" in d and not calls
    np.testing.assert_array_equal(d["b"], np.arange(3.0))
    d["b"]  # noqa: B018 - read again: not recomputed
    assert len(calls) == 1
    d["c"] = np.ones(1)
    assert len(calls) == 1
    assert set({**Diagnostics(lazy={"x": costly})}) == {"x"} and len(calls) == 2
    assert isinstance(dict(Diagnostics(lazy={"x": costly}))["x"], np.ndarray) and len(calls) == 3
    e = pickle.loads(pickle.dumps(Diagnostics({"a": 1}, lazy={"x": costly})))
    assert type(e) is dict and isinstance(e["x"], np.ndarray)
    assert all(v is not None for v in Diagnostics(lazy={"x": costly}).values())


# ---------------------------------------------------------------------------------------------- controllers
@pytest.mark.parametrize("units", ["si", "deg"])
def test_onestep_gains_are_eq_23_on_pinocchios_linearization(nominal, reference, units):
    """K(k) of onestep-analytic = Eq. (23) on the ZOH discretization of computeABADerivatives at
    (q_d(k), qd_d(k), u_n(k)), scaled to the controller's units; checked at 5 samples (1e-12 relative)."""
    ctrl = pinadapt.make_controller("onestep-analytic", nominal, units=units)
    ctrl.reset(reference)
    S = np.full(6, 1.0 if units == "si" else DEG)
    for k in (0, 60, 125, 249, 325):
        tau = nominal.rnea(reference.q[k], reference.v[k], reference.a[k])
        A, B = nominal.linearize_discrete(reference.q[k], reference.v[k], tau, reference.period, "zoh")
        A_s, B_s = scale_model(A, B, S)
        np.testing.assert_allclose(ctrl.K[k], one_step_gain(A_s, B_s, ctrl.Q, ctrl.R), rtol=1e-12)
        np.testing.assert_allclose(ctrl.K_si[k], ctrl.K[k] * S, rtol=1e-15)


@pytest.mark.parametrize("name", ["onestep-analytic", "tvlqr-analytic"])
def test_degrees_equal_si_with_the_weight_scaled(nominal, reference, name):
    """x_deg = S x: the criterion x_deg' Q x_deg = x' (S Q S) x, so units='deg' with Q equals units='si' with
    Q S^2 (same R): the SI gains K S agree (1e-8 relative). This is the whole of the units question."""
    a = pinadapt.make_controller(name, nominal, units="deg", Q=0.1)
    b = pinadapt.make_controller(name, nominal, units="si", Q=0.1 * DEG**2)
    a.reset(reference)
    b.reset(reference)
    np.testing.assert_allclose(a.K_si, b.K_si, rtol=1e-8, atol=1e-8 * np.abs(b.K_si).max())


def test_tvlqr_ends_on_the_stationary_gain_of_the_final_pose(nominal, reference):
    """The terminal weight is the DARE at the final pose: the last gain is the stationary one (1e-9), and
    through the hold the gains have converged to it (1e-6), so a hold does not drift on a stale gain."""
    ctrl = pinadapt.make_controller("tvlqr-analytic", nominal, units="deg")
    ctrl.reset(reference)
    K_stat, _ = stationary_gain(ctrl.A[-1], ctrl.B[-1], ctrl.Q, ctrl.R)
    np.testing.assert_allclose(ctrl.K[-1], K_stat, rtol=1e-9, atol=1e-9 * np.abs(K_stat).max())
    hold = reference.t >= 1.0 + 1e-9
    np.testing.assert_allclose(
        ctrl.K[hold], np.broadcast_to(K_stat, ctrl.K[hold].shape), rtol=1e-6, atol=1e-6 * np.abs(K_stat).max()
    )
    assert not np.allclose(ctrl.K[125], K_stat, rtol=1e-2)  # during the motion it is not stationary


def test_tvlqr_hold_settles_and_onestep_drifts():
    """A 1 s motion and a 4 s hold with the 2.3 kg payload, in degrees. TV-LQR (stationary gain in the hold)
    settles: its error moves over the last second by less than 10% of what it moved in the first second of the
    hold (measured 4.9% on one machine: a bound of 5% would sit 1.4% above one machine's number, which rounding
    elsewhere may cross; settling is any ratio far below the one-step's ~1, and 10% is twice the measured). The
    one-step gain has almost no position action: under the load it drifts at a steady rate (the last second moves
    more than half as much as the first)."""
    moves = {}
    for name in ("tvlqr-analytic", "onestep-analytic"):
        res = pinadapt.run(controller=name, payload=2.3, duration=5.0, options={"units": "deg"})
        assert not res.diverged
        e = np.degrees(res.error[:, 2])  # joint 3 carries the payload's moment
        moves[name] = (abs(e[2000] - e[1000]), abs(e[5000] - e[4000]))
    first, last = moves["tvlqr-analytic"]
    assert last < 0.1 * first
    first, last = moves["onestep-analytic"]
    assert last > 0.5 * first and last > 0.5  # [deg/s]


def test_reference_linearization_caches_only_equal_points(nominal):
    """A hold repeats the same point: its linearization is computed once and equals a fresh one (exactly)."""
    traj = make_trajectory("paper", np.radians([0, 45, 45]), np.radians([90, -45, 135]), 0.2)
    ref = sample_reference(traj, 1e-3, 0.4)
    u_n = np.array([nominal.rnea(ref.q[k], ref.v[k], ref.a[k]) for k in range(len(ref.t))])
    A, B = reference_linearization(nominal, ref, u_n, "euler")
    for k in (0, 100, 300, 400):
        A_k, B_k = nominal.linearize_discrete(ref.q[k], ref.v[k], u_n[k], 1e-3, "euler")
        np.testing.assert_array_equal(A[k], A_k)
        np.testing.assert_array_equal(B[k], B_k)
    A2, B2 = reference_linearization(nominal, ref, u_n, "euler", indices=[5, 300])
    np.testing.assert_array_equal(A2, A[[5, 300]])
    np.testing.assert_array_equal(B2, B[[5, 300]])


def test_scale_model_round_trip():
    rng = np.random.default_rng(4)
    A, B = _random_system(rng)
    S = rng.uniform(0.5, 60.0, 6)
    A_s, B_s = scale_model(A, B, S)
    np.testing.assert_allclose(A_s, np.diag(S) @ A @ np.diag(1 / S), rtol=1e-14)
    np.testing.assert_allclose(B_s, np.diag(S) @ B, rtol=1e-14)


@pytest.mark.parametrize("name", ["onestep-analytic", "tvlqr-analytic"])
def test_diagnostics(nominal, reference, name):
    """K_norm (the SI gain's spectral norm) and cond_W for every step, finite and >= 1 for cond_W."""
    ctrl = pinadapt.make_controller(name, nominal, units="deg")
    ctrl.reset(reference)
    d = ctrl.diagnostics()
    N = reference.steps
    assert d["K_norm"].shape == (N,) and d["cond_W"].shape == (N,)
    assert np.all(np.isfinite(d["K_norm"])) and np.all(d["cond_W"] >= 1.0)
    np.testing.assert_allclose(d["K_norm"][7], np.linalg.norm(ctrl.K_si[7], 2), rtol=1e-12)


@pytest.mark.parametrize("name", ["onestep-analytic", "tvlqr-analytic"])
def test_bad_parameters(nominal, name):
    with pytest.raises(UnknownNameError) as exc:
        pinadapt.make_controller(name, nominal, discretization="tustin")
    assert exc.value.kind == "discretization"
    with pytest.raises(UnknownNameError) as exc:
        pinadapt.make_controller(name, nominal, units="grad")
    assert exc.value.kind == "units"
    for key, value in (("Q", -1.0), ("R", np.zeros(3)), ("R", [[1, 2, 0], [2, 1, 0], [0, 0, 1]])):
        with pytest.raises(InvalidParameterError) as exc:
            pinadapt.make_controller(name, nominal, **{key: value})
        assert exc.value.name == key


@pytest.mark.parametrize("name", ["onestep-analytic", "tvlqr-analytic", "adaptive-residual"])
def test_replan_reuses_the_shared_end_and_gives_the_bits_of_a_reset(nominal, reference, name):
    """replan() onto the rest of the motion, onto the same hold twice, onto a new motion and onto one that ends with the
    reference's last 50 samples (a part shared): A, B, K and P(k+1) are those of a fresh controller reset on the
    new reference, bit for bit (what the end shares with the last reference is taken from it, the rest computed
    the same way)."""
    from pinadapt.tracker import hold_reference

    half = reference.steps // 2
    tail = pinadapt.Reference(
        reference.t[half:] - reference.t[half], reference.q[half:], reference.v[half:], reference.a[half:]
    )
    hold = hold_reference(reference, 40)
    back = sample_reference(make_trajectory("quintic", reference.q[half], reference.q[0], 0.2), 4e-3, 0.3)
    mixed = pinadapt.Reference(  # a new start, then the reference's last 50 samples: the end shared in part
        *(np.arange(110) * 4e-3, *(np.concatenate((x[:60], y[-50:])) for x, y in ((back.q, reference.q),
          (back.v, reference.v), (back.a, reference.a))))
    )  # fmt: skip
    ctrl = pinadapt.make_controller(name, nominal)
    ctrl.reset(reference)
    for new in (tail, hold, hold, back, tail, mixed, reference, mixed):
        before = ctrl.precomputed.points
        ctrl.replan(new)
        fresh = pinadapt.make_controller(name, nominal)
        fresh.reset(new)
        assert 0 < common_suffix(before, ctrl.precomputed.points) < 110 or new is not mixed
        for attr in ("A", "B", "K", "P_next"):
            if hasattr(fresh, attr):
                np.testing.assert_array_equal(getattr(ctrl, attr), getattr(fresh, attr), err_msg=attr)
