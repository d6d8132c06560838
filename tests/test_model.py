"""Tests of ``pinadapt.model``: the PUMA against the paper's closed-form L-E model, the URDF, bad input.

The oracle (``tests/puma_lagrange_euler.py``) is the paper's Section 3 coefficients, corrected, computed from the
pseudo-inertias J_i without Pinocchio; the README lists the corrections.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from pinadapt import puma_params as P  # noqa: E402, N812
from pinadapt.exceptions import InvalidParameterError, ModelError, UnknownNameError  # noqa: E402
from pinadapt.linearization import discretize  # noqa: E402
from pinadapt.model import RobotModel, load_robot  # noqa: E402
from puma_lagrange_euler import PumaLE  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
URDF = ROOT / "robots" / "puma3.urdf"

#: Oracle vs Pinocchio: max |oracle - pinocchio| <= RTOL * max |pinocchio|, per state and per quantity.
RTOL = 1e-10
#: Number of random states per model variant.
N_STATES = 200

SCALE = (1.1, 0.9, 1.1)
LOAD = P.MAX_LOAD  # 2.3 kg at the tool, (0, 0, 0.5) m in DH frame 3: on the forearm's z axis


@pytest.fixture(scope="module")
def puma() -> RobotModel:
    return load_robot("puma3")


def _variants(puma: RobotModel) -> dict[str, tuple[PumaLE, RobotModel]]:
    return {
        "nominal": (PumaLE.from_params(), puma),
        "inertia scale": (PumaLE.from_params(inertia_scale=SCALE), puma.with_inertia_scale(SCALE)),
        "payload": (PumaLE.from_params(payload=LOAD), puma.with_payload(LOAD, frame="tool")),
        "scale then payload": (
            PumaLE.from_params(inertia_scale=SCALE, payload=LOAD),
            puma.with_inertia_scale(SCALE).with_payload(LOAD),
        ),
        "payload then scale": (
            PumaLE.from_params(inertia_scale=SCALE, payload=LOAD),
            puma.with_payload(LOAD).with_inertia_scale(SCALE),
        ),
    }


def _rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def _states(seed: int, n: int = N_STATES):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield rng.uniform(-math.pi, math.pi, 3), rng.uniform(-4.0, 4.0, 3), rng.uniform(-5.0, 5.0, 3)


def _h_tensor_from_pinocchio(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """H_ijk from Pinocchio: the velocity terms are a quadratic form in v, so unit and pair velocities give it."""
    g = robot.gravity(q)
    h = lambda v: robot.nonlinear_effects(q, v) - g  # noqa: E731
    E = np.eye(3)
    H = np.zeros((3, 3, 3))
    for j in range(3):
        H[:, j, j] = h(E[j])
    for j in range(3):
        for k in range(j + 1, 3):
            H[:, j, k] = H[:, k, j] = (h(E[j] + E[k]) - H[:, j, j] - H[:, k, k]) / 2
    return H


# ---------------------------------------------------------------------- the paper's L-E model vs Pinocchio
@pytest.mark.parametrize("variant", ["nominal", "inertia scale", "payload", "scale then payload", "payload then scale"])
def test_lagrange_euler_oracle_matches_pinocchio(puma, variant):
    """D, the velocity vector H(q, qd) and G of the corrected Section 3 formulas = Pinocchio, rtol 1e-10."""
    le, robot = _variants(puma)[variant]
    worst = {"D": 0.0, "H": 0.0, "G": 0.0, "tau": 0.0, "qdd": 0.0}
    for q, qd, qdd in _states(seed=1982):
        G = robot.gravity(q)
        worst["D"] = max(worst["D"], _rel_err(le.mass_matrix(q), robot.mass_matrix(q)))
        worst["H"] = max(worst["H"], _rel_err(le.velocity_terms(q, qd), robot.nonlinear_effects(q, qd) - G))
        worst["G"] = max(worst["G"], _rel_err(le.gravity(q), G))
        tau = robot.rnea(q, qd, qdd)
        worst["tau"] = max(worst["tau"], _rel_err(le.torque(q, qd, qdd), tau))
        worst["qdd"] = max(worst["qdd"], _rel_err(le.acceleration(q, qd, tau), robot.aba(q, qd, tau)))
    assert max(worst.values()) <= RTOL, worst


def test_every_named_h_coefficient_matches_pinocchio(puma):
    """Each H_ijk of the paper (incl. its symmetries H112 = -H211, H123 = H133, ...) against Pinocchio's."""
    le = PumaLE.from_params()
    for q, _, _ in _states(seed=7, n=50):
        Hp = _h_tensor_from_pinocchio(puma, q)
        scale = np.max(np.abs(Hp))
        c = le.coefficients(q)
        for i in range(3):
            for j in range(3):
                for k in range(3):
                    name = f"H{i + 1}{j + 1}{k + 1}"
                    assert abs(c[name] - Hp[i, j, k]) <= RTOL * scale, (name, q)


def test_printed_d33_makes_d_indefinite(puma):
    """The printed D33 = "J_331 + J_333" (J_331 = J_313 = 0 here) is not positive definite near q3 = 90 deg.

    It fails right at the paper's fully stretched pose (45, 0, 90) deg, which its trajectory crosses at 0.5 s;
    the corrected D33 = J_311 + J_333 and Pinocchio's D are positive definite everywhere.
    """
    le = PumaLE.from_params()
    stretched = np.radians([45.0, 0.0, 90.0])
    assert np.linalg.eigvalsh(le.printed_mass_matrix(stretched)).min() < -0.03
    assert np.linalg.eigvalsh(le.mass_matrix(stretched)).min() > 0.1
    indefinite = 0
    for q, _, _ in _states(seed=3, n=N_STATES):
        indefinite += np.linalg.eigvalsh(le.printed_mass_matrix(q)).min() < 0.0
        assert np.linalg.eigvalsh(puma.mass_matrix(q)).min() > 0.0
        assert np.linalg.eigvalsh(le.mass_matrix(q)).min() > 0.0
    assert indefinite > 0.1 * N_STATES  # about a quarter of random configurations (q3 in ~(50, 130) deg)


def test_printed_h211_cube_is_wrong(puma):
    """The printed "C_3^3" in H211 (and H311) disagrees with Pinocchio; C_3^2 agrees."""
    le = PumaLE.from_params()
    q = np.array([0.3, 0.7, 1.1])
    Hp = _h_tensor_from_pinocchio(puma, q)
    assert abs(le.coefficients(q)["H211"] - Hp[1, 0, 0]) <= RTOL * np.abs(Hp).max()
    assert abs(le.printed_h211(q) - Hp[1, 0, 0]) > 1e-3


def test_oracle_refuses_terms_the_paper_drops():
    J = PumaLE.from_params().J.copy()
    J[2, 0, 3] = J[2, 3, 0] = 0.1  # m_3 x_3 != 0: the printed coefficients have no J_314 terms
    with pytest.raises(ValueError, match="J_314"):
        PumaLE(J, d2=P.DH[1][0], a2=P.DH[1][1], g=P.GRAVITY)


# ---------------------------------------------------------------------- the URDF
def test_committed_urdf_is_up_to_date(tmp_path):
    script = ROOT / "scripts" / "make_puma3_urdf.py"
    ok = subprocess.run([sys.executable, str(script), "--check"], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    stale = tmp_path / "puma3.urdf"
    stale.write_text(URDF.read_text().replace('value="2.27"', 'value="2.28"'))
    bad = subprocess.run([sys.executable, str(script), "--check", "--out", str(stale)], capture_output=True)
    assert bad.returncode == 1


def test_yourdfpy_loads_the_urdf_and_agrees_on_the_stretched_pose(puma):
    """(45, 0, 90) deg: the arm fully stretched, the tool at the shoulder height 0.664 m, its z axis horizontal."""
    import yourdfpy

    urdf = yourdfpy.URDF.load(str(URDF), load_meshes=False, load_collision_meshes=False)
    assert urdf.actuated_joint_names == ["joint1", "joint2", "joint3"]
    q = np.radians([45.0, 0.0, 90.0])
    urdf.update_cfg(q)
    T_tool = urdf.get_transform("tool", "base_link")
    p = puma.frame_position(q, "tool")
    np.testing.assert_allclose(T_tool[:3, 3], p, atol=1e-12)
    assert p[2] == pytest.approx(P.DH[0][0], abs=1e-12)  # 0.664 m
    # horizontal reach: a_2 + 0.5 m along the arm, d_2 sideways
    assert math.hypot(p[0], p[1]) == pytest.approx(math.hypot(P.DH[1][1] + P.LINK3_LENGTH, P.DH[1][0]), abs=1e-12)
    z_tool = T_tool[:3, 2]
    assert abs(z_tool[2]) < 1e-12
    np.testing.assert_allclose(z_tool, [math.cos(q[0]), math.sin(q[0]), 0.0], atol=1e-12)  # along x_1: stretched


# ---------------------------------------------------------------------- derived models do not mutate
def _snapshot(robot: RobotModel):
    q = np.array([0.2, -0.3, 1.0])
    inertias = [(Y.mass, Y.lever.copy(), Y.inertia.copy()) for Y in robot.model.inertias]
    return inertias, robot.payloads, robot.inertia_scale.copy(), robot.mass_matrix(q), robot.gravity(q)


def _assert_same(a, b):
    for (m1, c1, I1), (m2, c2, I2) in zip(a[0], b[0], strict=True):
        assert m1 == m2
        np.testing.assert_array_equal(c1, c2)
        np.testing.assert_array_equal(I1, I2)
    assert a[1] == b[1]
    for x, y in zip(a[2:], b[2:], strict=True):
        np.testing.assert_array_equal(x, y)


def test_derived_models_leave_the_original_alone(puma):
    before = _snapshot(puma)
    loaded = puma.with_payload(LOAD)
    scaled = puma.with_inertia_scale(SCALE)
    both = loaded.with_inertia_scale(SCALE)
    loaded_before = _snapshot(loaded)
    both.with_payload(1.0, offset=(0.0, 0.0, 0.1))
    _assert_same(_snapshot(puma), before)
    _assert_same(_snapshot(loaded), loaded_before)
    assert loaded.model is not puma.model and scaled.model is not puma.model
    assert puma.payloads == () and np.all(puma.inertia_scale == 1.0)
    q = np.array([0.2, -0.3, 1.0])
    assert not np.allclose(loaded.mass_matrix(q), puma.mass_matrix(q))
    assert not np.allclose(scaled.mass_matrix(q), puma.mass_matrix(q))
    np.testing.assert_array_equal(scaled.gravity(q), puma.gravity(q))  # masses and COMs exact
    np.testing.assert_array_equal(scaled.inertia_scale, SCALE)


# ---------------------------------------------------------------------- bad input
def test_unknown_robot_lists_available_names():
    with pytest.raises(UnknownNameError) as err:
        load_robot("puma4")
    assert "puma4" in str(err.value)
    assert "puma3" in str(err.value) and "ur5" in str(err.value)


def test_missing_urdf_names_the_file(tmp_path):
    path = tmp_path / "nowhere.urdf"
    with pytest.raises(ModelError) as err:
        load_robot(path)
    assert str(path) in str(err.value)


_ONE_JOINT = (
    '<?xml version="1.0"?>\n<robot name="r"><link name="base"/>{child}'
    '<joint name="j1" type="revolute"><parent link="base"/><child link="{name}"/><axis xyz="0 0 1"/>'
    '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>\n'
)


@pytest.mark.parametrize(
    "text",
    [
        '<?xml version="1.0"?>\n<robot name="r"><link name="base"',  # not well-formed XML
        '<?xml version="1.0"?>\n<html><body/></html>\n',  # XML, not a robot
        _ONE_JOINT.format(child="", name="missing_link"),  # a robot whose joint names an undefined link
    ],
    ids=["broken-xml", "not-a-robot", "undefined-link"],
)
def test_malformed_urdf_names_the_file(tmp_path, text):
    path = tmp_path / "broken.urdf"
    path.write_text(text)
    with pytest.raises(ModelError) as err:
        load_robot(path)
    assert str(path) in str(err.value)


def test_massless_moving_link_is_named(tmp_path):
    path = tmp_path / "massless.urdf"
    inertial = '<inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>'
    path.write_text(_ONE_JOINT.format(child=f'<link name="forearm">{inertial}</link>', name="forearm"))
    with pytest.raises(ModelError) as err:
        load_robot(path)
    assert "forearm" in str(err.value) and err.value.link == "forearm"


@pytest.mark.parametrize(
    "call, argument",
    [
        (lambda r: r.with_payload(1.0, offset=(0.0, 0.0)), "payload offset"),
        (lambda r: r.with_payload(1.0, offset=np.zeros((3, 1))), "payload offset"),
        (lambda r: r.with_payload(1.0, offset=(0.0, math.nan, 0.0)), "payload offset"),
        (lambda r: r.with_payload(-2.3), "payload mass"),
        (lambda r: r.with_payload(math.nan), "payload mass"),
        (lambda r: r.with_payload(1.0, inertia=np.eye(2)), "payload inertia"),
        (lambda r: r.with_inertia_scale((1.1, 0.9)), "inertia scale"),
        (lambda r: r.with_inertia_scale((1.1, -0.9, 1.1)), "inertia scale"),
        (lambda r: r.with_inertia_scale((1.1, math.nan, 1.1)), "inertia scale"),
        (lambda r: discretize(np.zeros((6, 6)), np.zeros((6, 3)), 0.0), "period"),
        (lambda r: discretize(np.zeros((6, 6)), np.zeros((6, 3)), -0.01), "period"),
        (lambda r: discretize(np.zeros((6, 6)), np.zeros((6, 3)), math.nan), "period"),
        (lambda r: r.linearize_discrete(np.zeros(3), np.zeros(3), np.zeros(3), 0.0), "period"),
    ],
)
def test_invalid_parameters_name_the_argument(puma, call, argument):
    with pytest.raises(InvalidParameterError) as err:
        call(puma)
    assert err.value.name == argument
    assert str(err.value).startswith(argument)


def test_unknown_payload_frame_and_discretization_list_the_choices(puma):
    with pytest.raises(UnknownNameError, match="tool"):
        puma.with_payload(1.0, frame="gripper")
    with pytest.raises(UnknownNameError, match="euler, zoh"):
        discretize(np.zeros((6, 6)), np.zeros((6, 3)), 0.01, "rk4")


def test_payload_on_a_frame_fixed_to_the_base_is_refused(puma):
    """A frame of the base (parent joint 0) would put the payload on the universe, whose inertia no dynamics read:
    the 'loaded' model had exactly the unloaded torques. It is refused by name; a moving link's frame still loads."""
    q = np.array([0.1, 0.2, 0.3])
    for frame in ("base_link", "dh0"):
        with pytest.raises(InvalidParameterError) as exc:
            puma.with_payload(5.0, frame)
        assert exc.value.name == "payload frame" and "base" in str(exc.value)
    assert np.abs(puma.with_payload(5.0, "tool").gravity(q) - puma.gravity(q)).max() > 1.0  # [N m]


@pytest.mark.parametrize("name", ["puma3", "ur5"])
def test_pinocchios_crba_returns_the_whole_symmetric_matrix(name):
    """``pin.crba`` (the Python binding) returns a new array whose lower triangle is the upper one mirrored, even
    when data.M held other values before: what RobotModel.mass_matrix and the PD controller rely on. Exactly
    symmetric and equal to the upper triangle mirrored by hand, at 20 random configurations; likewise the M^-1 of
    ``computeABADerivatives`` that linearize_many copies."""
    robot = load_robot(name)
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(5)
    for _ in range(20):
        q = pin.randomConfiguration(model)
        data.M[:] = rng.normal(size=data.M.shape)  # poisoned: the call must not read it
        M = pin.crba(model, data, q)
        np.testing.assert_array_equal(M, M.T)
        np.testing.assert_array_equal(M, np.triu(M) + np.triu(M, 1).T)
        M[0, 0] = -1.0  # a copy: data.M is not changed through it
        assert data.M[0, 0] != -1.0
        M = pin.crba(model, data, q)
        np.testing.assert_array_equal(robot.mass_matrix(q), np.triu(M) + np.triu(M, 1).T)  # the former expression
        data.Minv[:] = rng.normal(size=data.Minv.shape)  # the same of computeABADerivatives' M^-1
        v, tau = rng.normal(size=model.nv), rng.normal(size=model.nv)
        Minv = pin.computeABADerivatives(model, data, q, v, tau)[2]
        np.testing.assert_array_equal(Minv, Minv.T)


def test_frame_positions_are_the_per_sample_placements(puma):
    # all samples at once (pinadapt.kinematics, tests/test_kinematics.py): Pinocchio's placements within 1e-12 m
    qs = np.radians([20.0, 30.0, 100.0]) + np.linspace(-1.0, 1.0, 50)[:, None] * np.array([0.7, -0.4, 0.9])
    want = np.empty((len(qs), 3))
    for i, q in enumerate(qs):
        pin.forwardKinematics(puma.model, puma.data, q)
        want[i] = pin.updateFramePlacement(puma.model, puma.data, puma.model.getFrameId("tool")).translation
    np.testing.assert_allclose(puma.frame_positions(qs, "tool"), want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(puma.frame_position(qs[7], "tool"), want[7], rtol=0, atol=1e-12)
    assert puma.frame_positions(qs[:0], "tool").shape == (0, 3)


@pytest.mark.parametrize("name", ["puma3", "panda", "kinova"])
def test_rnea_many_is_rnea_per_point_bit_for_bit(name):
    """RobotModel.rnea_many (one rneaInParallel call on one thread) gives each row the bits of RobotModel.rnea at
    that point, on the PUMA, the Panda (fingers locked) and the Kinova (continuous joints, nq = 9 != nv = 6); it
    follows a change of the model made after an earlier call (its pool is copied at each call)."""
    robot = load_robot(name).with_payload(0.5)
    rng = np.random.default_rng(7)
    qs = np.array([pin.randomConfiguration(robot.model) for _ in range(40)])
    vs, accs = rng.normal(size=(2, 40, robot.nv))
    want = np.array([robot.rnea(q, v, a) for q, v, a in zip(qs, vs, accs, strict=True)])
    np.testing.assert_array_equal(robot.rnea_many(qs, vs, accs), want)
    assert robot.rnea_many(qs[:0], vs[:0], accs[:0]).shape == (0, robot.nv)
    Y = robot.model.inertias[2]
    robot.model.inertias[2] = pin.Inertia(2.0 * Y.mass, Y.lever, Y.inertia)
    np.testing.assert_array_equal(robot.rnea_many(qs[:3], vs[:3], accs[:3])[2], robot.rnea(qs[2], vs[2], accs[2]))
    assert not np.array_equal(robot.rnea_many(qs[:1], vs[:1], accs[:1])[0], want[0])
    with pytest.raises(ValueError, match="must be"):
        robot.rnea_many(qs[:, :2], vs, accs)
