"""Trajectories of one's own (waypoints.py): the monotone C2 quintic spline, samples, files, checks on entry, and
closed-loop runs on them (ur5 with 1 kg along three waypoints; the same numbers from the CLI's CSV)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import pinadapt
from pinadapt import InvalidParameterError, Reference, Samples, Waypoints
from pinadapt.cli import main
from pinadapt.trajectory import Trajectory
from pinadapt.waypoints import SLOPE_LIMIT, read_samples, read_waypoints

#: Three waypoints of our own for the UR5 [deg] at t = 0, 0.6, 1.2 s (not a built-in motion).
UR5_T = (0.0, 0.6, 1.2)
UR5_DEG = ((0.0, -90.0, 90.0, -90.0, -90.0, 0.0), (30.0, -70.0, 70.0, -70.0, -60.0, 20.0),
           (-10.0, -100.0, 100.0, -80.0, -100.0, -20.0))  # fmt: skip


def test_quintic_segment_with_limited_slopes_is_monotone():
    """The bound behind SLOPE_LIMIT: a zero-acceleration quintic Hermite segment from 0 to 1 in unit time with end
    slopes a, b in [0, 2] is monotone (p' >= 0 on a grid of 20001 points for a 41 x 41 grid of (a, b))."""
    s = np.linspace(0.0, 1.0, 20001)
    worst = np.inf
    for a in np.linspace(0.0, SLOPE_LIMIT, 41):
        for b in np.linspace(0.0, SLOPE_LIMIT, 41):
            dp = 30 * s**2 * (1 - s) ** 2 + a * (1 - s) ** 2 * (1 + 5 * s) * (1 - 3 * s)
            dp += b * s**2 * (6 - 5 * s) * (3 * s - 2)
            worst = min(worst, dp.min())
    assert worst >= -1e-12


def test_waypoints_never_overshoot_and_are_c2():
    rng = np.random.default_rng(1)
    for _ in range(50):
        K = int(rng.integers(3, 8))
        t = np.concatenate(([0.0], np.cumsum(rng.uniform(0.05, 2.0, K - 1))))
        q = rng.normal(size=(K, 3))
        wp = Waypoints(t, q)
        tt = np.linspace(0.0, t[-1], 5001)
        Q, V, A = wp.sample(tt)
        i = np.clip(np.searchsorted(t, tt, side="right") - 1, 0, K - 2)
        lo, hi = np.minimum(q[i], q[i + 1]), np.maximum(q[i], q[i + 1])
        assert np.all(Q <= hi + 1e-12) and np.all(Q >= lo - 1e-12)  # within each interval's waypoints
        for tk in t[1:-1]:  # continuity of q, v, a at the inner knots: jumps of O(eps x the next derivative)
            left, right = wp.sample(tk - 1e-10), wp.sample(tk + 1e-10)
            for x, y, size in zip(left, right, (Q, V, A), strict=True):
                assert np.abs(x - y).max() < 1e-6 * (1.0 + np.abs(size).max())
        q0, v0, a0 = wp.sample(0.0)
        np.testing.assert_allclose(q0, q[0])
        assert not v0.any() and not a0.any()  # starts at rest
        np.testing.assert_allclose(wp.sample(t[-1] + 1.0)[0], q[-1])  # rests at the last waypoint after the end


def test_waypoints_given_velocities_are_used():
    wp = Waypoints([0.0, 1.0, 2.0], [[0.0], [1.0], [0.0]], v=[[0.0], [0.5], [0.0]])
    np.testing.assert_allclose(wp.sample(1.0)[1], [0.5], atol=1e-12)
    assert "given" in wp.record()["method"]


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        (dict(t=[0.0, 1.0, 1.0], q=[[0], [1], [2]]), "strictly increase"),
        (dict(t=[0.0], q=[[0]]), "at least 2"),
        (dict(t=[0.0, 1.0], q=[[0], [1], [2]]), "2 rows"),
        (dict(t=[0.0, 1.0], q=[[0], [np.nan]]), "finite"),
        (dict(t=[0.0, 1.0], q=[[0], [1]], v=[[0, 0], [0, 0]]), "1 columns"),
    ],
)
def test_bad_waypoints_are_refused_naming_the_input(kwargs, fragment):
    with pytest.raises(InvalidParameterError, match=fragment):
        Waypoints(**kwargs)


def test_reference_is_checked_on_entry():
    t = np.arange(4) * 1e-3
    z = np.zeros((4, 3))
    ref = Reference(t, z, z, z)  # theta optional when nq == nv, the period from t
    assert ref.period == pytest.approx(1e-3) and ref.theta.shape == (4, 3)
    with pytest.raises(InvalidParameterError, match="reference v.*4 rows"):
        Reference(t, z, np.zeros((5, 3)), z)
    with pytest.raises(InvalidParameterError, match="reference q.*finite"):
        Reference(t, np.full((4, 3), np.nan), z, z)
    with pytest.raises(InvalidParameterError, match="every period"):
        Reference(np.array([0.0, 1e-3, 3e-3, 4e-3]), z, z, z)
    with pytest.raises(InvalidParameterError, match="theta"):
        Reference(t, np.zeros((4, 4)), z, z)


def test_a_5ms_reference_on_a_1ms_plant_is_refused_with_both_periods(puma):
    ref = pinadapt.sample_reference(pinadapt.paper_trajectory(), 5e-3, robot=puma)
    ctl = pinadapt.make_controller("pd", puma)
    with pytest.raises(InvalidParameterError, match="every 5 ms but the plant's period is 1 ms"):
        pinadapt.simulate(ctl, pinadapt.Plant(puma, 1e-3), ref)
    with pytest.raises(InvalidParameterError, match="every 5 ms but the plant's period is 1 ms"):
        pinadapt.run(trajectory=ref, period=1e-3)
    wrong = pinadapt.make_controller("pd", pinadapt.load_robot("ur5"))
    with pytest.raises(InvalidParameterError, match="nq = 6"):
        pinadapt.simulate(wrong, pinadapt.Plant(puma, 5e-3), ref)


def test_samples_on_the_grid_are_used_as_given_and_derivatives_are_consistent(puma):
    ref = pinadapt.sample_reference(pinadapt.make_trajectory("quintic", [0, 0, 0], [1, -1, 0.5], 1.0), 1e-3)
    s = Samples(ref.t, ref.q)  # positions only: v, a from the cubic spline through them
    got = pinadapt.waypoints.samples_reference(s, 1e-3, puma)
    np.testing.assert_array_equal(got.q, ref.q)
    np.testing.assert_allclose(got.v, ref.v, atol=1e-6)  # the spline's derivative of a smooth motion
    np.testing.assert_allclose(got.a, ref.a, atol=2e-2 * np.abs(ref.a).max())
    full = pinadapt.waypoints.samples_reference(Samples(ref.t, ref.q, ref.v, ref.a), 1e-3, puma)
    np.testing.assert_array_equal(full.v, ref.v)
    np.testing.assert_array_equal(full.a, ref.a)


def test_samples_on_another_grid_are_refused_unless_resampled(puma):
    ref5 = pinadapt.sample_reference(pinadapt.make_trajectory("quintic", [0, 0, 0], [1, -1, 0.5], 1.0), 5e-3)
    with pytest.raises(InvalidParameterError, match="every 5 ms but the plant's period is 1 ms"):
        pinadapt.run(trajectory=Samples(ref5.t, ref5.q), period=1e-3, duration=0.01)
    res = pinadapt.build(pinadapt.SimulationSettings(trajectory=Samples(ref5.t, ref5.q, resample=True)))
    fine = pinadapt.sample_reference(pinadapt.make_trajectory("quintic", [0, 0, 0], [1, -1, 0.5], 1.0), 1e-3)
    np.testing.assert_allclose(res.reference.q, fine.q, atol=1e-8)
    np.testing.assert_allclose(res.reference.v, fine.v, atol=1e-5)


def test_settings_record_the_source_and_hash(tmp_path):
    wp = Waypoints([0.0, 0.5], np.radians([[0.0, 45.0, 45.0], [10.0, 40.0, 50.0]]))
    res = pinadapt.run(trajectory=wp)
    src = res.settings["trajectory_source"]
    assert res.settings["trajectory"] == "waypoints" and src["source"] == "array" and len(src["sha256"]) == 64
    json.dumps(res.settings)  # JSON-able
    csv = tmp_path / "w.csv"
    csv.write_text("t,q1,q2,q3\n0,0,45,45\n0.5,10,40,50\n")
    res_file = pinadapt.run(waypoints=str(csv))
    assert res_file.settings["trajectory_source"]["source"] == str(csv)
    np.testing.assert_array_equal(res_file.q_ref, res.q_ref)  # deg in the file, rad in Python: the same motion
    with pytest.raises(InvalidParameterError, match="cannot be rebuilt"):
        pinadapt.build(pinadapt.SimulationSettings(trajectory="waypoints"))


def test_files_are_read_in_their_units(tmp_path, puma):
    (tmp_path / "s.csv").write_text("t,q1,q2,q3,v1,v2,v3\n0,0,45,45,0,0,0\n0.001,0.1,45,45,100,0,0\n")
    s = read_samples(tmp_path / "s.csv", puma)
    np.testing.assert_allclose(s.q[1], np.radians([0.1, 45, 45]))
    np.testing.assert_allclose(s.v[1], np.radians([100, 0, 0]))
    np.savez(tmp_path / "s.npz", t=s.t, q=s.q)
    np.testing.assert_array_equal(read_samples(tmp_path / "s.npz", puma).q, s.q)  # .npz: SI
    (tmp_path / "bad.csv").write_text("t,a,b,c\n0,0,0,0\n1,1,1,1\n")
    with pytest.raises(InvalidParameterError, match="header must start with t,q1,q2,q3"):
        read_waypoints(tmp_path / "bad.csv", puma)
    assert isinstance(read_waypoints(tmp_path / "s.csv", puma), Trajectory)


@pytest.fixture(scope="module")
def ur5_runs():
    wp = Waypoints(UR5_T, np.radians(UR5_DEG))
    return {c: pinadapt.run(robot="ur5", controller=c, payload=1.0, trajectory=wp) for c in ("pd", "adaptive-residual")}


def test_ur5_with_1kg_along_three_waypoints(ur5_runs):
    """adaptive-residual tracks our three waypoints within 0.01 deg; PD is off by several degrees."""
    ar = pinadapt.compute_metrics(ur5_runs["adaptive-residual"])
    pd = pinadapt.compute_metrics(ur5_runs["pd"])
    assert not ar.diverged and not pd.diverged
    assert max(ar.max_error_deg) < 0.01, ar.max_error_deg
    assert max(pd.max_error_deg) > 2.0, pd.max_error_deg


def test_cli_csv_gives_the_numbers_of_python_arrays(ur5_runs, tmp_path, capsys):
    csv = tmp_path / "ur5.csv"
    rows = ["t," + ",".join(f"q{j + 1}" for j in range(6))]
    rows += [f"{t!r}," + ",".join(repr(x) for x in q) for t, q in zip(UR5_T, UR5_DEG, strict=True)]
    csv.write_text("\n".join(rows) + "\n")
    out = tmp_path / "m.json"
    argv = ["simulate", "--robot", "ur5", "--controller", "adaptive-residual", "--payload", "1", "--waypoints"]
    assert main([*argv, str(csv), "--json", str(out)]) == 0
    cli = json.loads(out.read_text())
    py = pinadapt.compute_metrics(ur5_runs["adaptive-residual"])
    assert cli["max_error_deg"] == py.max_error_deg  # the same numbers, bit for bit
    assert (
        cli["ee_max_error_mm"]
        == pinadapt.compute_metrics(ur5_runs["adaptive-residual"], robot=pinadapt.load_robot("ur5")).ee_max_error_mm
    )  # the end-effector error by forward kinematics, the same
