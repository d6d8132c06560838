"""Stacked forward kinematics (pinadapt.kinematics) against Pinocchio's per-sample forwardKinematics +
updateFramePlacement: equal within 1e-12 m (the two round differently: about 1e-15 m on these arms)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from pinadapt import load_robot
from pinadapt.kinematics import FrameKinematics, placements_loop

TOL = 1e-12  # [m]


def pinocchio_positions(model: pin.Model, frame_id: int, qs: np.ndarray) -> np.ndarray:
    data = model.createData()
    out = np.empty((len(qs), 3))
    for i, q in enumerate(qs):
        pin.forwardKinematics(model, data, q)
        out[i] = pin.updateFramePlacement(model, data, frame_id).translation
    return out


def configurations(model: pin.Model, k: int, seed: int) -> np.ndarray:
    # uniform within the limits and +-pi, through pin.randomConfiguration's own generator
    pin.seed(seed)
    lo = np.maximum(np.nan_to_num(model.lowerPositionLimit, neginf=-np.pi), -np.pi)
    hi = np.minimum(np.nan_to_num(model.upperPositionLimit, posinf=np.pi), np.pi)
    return np.array([pin.randomConfiguration(model, lo, hi) for _ in range(k)])


def check_every_frame(model: pin.Model, qs: np.ndarray, stacked: bool = True) -> None:
    for fid in range(model.nframes):
        fk = FrameKinematics(model, fid)
        assert fk.stacked is stacked
        got = fk.positions(qs)
        assert got.shape == (len(qs), 3) and np.isfinite(got).all()
        np.testing.assert_allclose(got, pinocchio_positions(model, fid, qs), rtol=0, atol=TOL)


@pytest.mark.parametrize("name", ["puma3", "ur5", "panda"])
def test_the_arms_every_frame(name):
    robot = load_robot(name)
    check_every_frame(robot.model, configurations(robot.model, 40, 1))


def test_the_payload_frame_over_a_whole_run(puma):
    # the metrics' use: the payload frame at 1001 samples; the far positions differ from Pinocchio's by ~1e-16 m
    qs = np.radians([20.0, 30.0, 100.0]) + np.linspace(-2.0, 2.0, 1001)[:, None] * np.array([0.7, -0.4, 0.9])
    fid = puma.model.getFrameId("tool")
    np.testing.assert_allclose(puma.frame_positions(qs), pinocchio_positions(puma.model, fid, qs), rtol=0, atol=TOL)
    assert puma.frame_positions(qs[:0]).shape == (0, 3)


def random_chain(
    rng: np.random.Generator, n: int, kinds=("revolute", "continuous", "prismatic", "fixed"), unaligned=0.4
):
    """URDF of an n-joint chain with random origins, joint types and axes (aligned, negative, and with probability
    ``unaligned`` unaligned)."""
    parts = ['<robot name="r">', '<link name="l0"/>']
    axes = ["1 0 0", "0 1 0", "0 0 1", "0 0 -1", "-1 0 0"]
    for i in range(1, n + 1):
        kind = rng.choice(list(kinds))
        axis = " ".join(f"{x:.6f}" for x in rng.normal(size=3)) if rng.random() < unaligned else rng.choice(axes)
        xyz = " ".join(f"{x:.6f}" for x in rng.uniform(-0.4, 0.4, 3))
        rpy = " ".join(f"{x:.6f}" for x in rng.uniform(-np.pi, np.pi, 3))
        limit = '<limit lower="-2" upper="2" effort="10" velocity="1"/>' if kind in ("revolute", "prismatic") else ""
        parts += [
            f'<joint name="j{i}" type="{kind}"><parent link="l{i - 1}"/><child link="l{i}"/>',
            f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>{limit}</joint>',
            f'<link name="l{i}"><inertial><mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0"'
            ' iyz="0"/></inertial></link>',
        ]
    parts += [f'<joint name="tip" type="fixed"><parent link="l{n}"/><child link="tool"/>']
    parts += ['<origin xyz="0.1 -0.2 0.3" rpy="0.3 0.2 0.1"/></joint><link name="tool"/></robot>']
    return "\n".join(parts)


@pytest.mark.parametrize("seed", range(6))
def test_random_urdf_chains(seed):
    rng = np.random.default_rng(seed)
    model = pin.buildModelFromXML(random_chain(rng, int(rng.integers(3, 9))))
    check_every_frame(model, configurations(model, 25, seed))


def test_every_one_axis_joint_kind():
    # Pinocchio's RX/RY/RZ, unaligned, RUBX/RUBY/RUBZ (q = (cos, sin), read as they are), unbounded unaligned,
    # PX/PY/PZ and prismatic unaligned, each placed by a random SE3
    pin.seed(7)  # pin.SE3.Random's generator
    rng = np.random.default_rng(7)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    kinds = [
        pin.JointModelRX(), pin.JointModelRY(), pin.JointModelRZ(), pin.JointModelRevoluteUnaligned(axis),
        pin.JointModelRUBX(), pin.JointModelRUBY(), pin.JointModelRUBZ(),
        pin.JointModelPX(), pin.JointModelPY(), pin.JointModelPZ(), pin.JointModelPrismaticUnaligned(axis),
    ]  # fmt: skip
    model = pin.Model()
    parent = 0
    for i, joint in enumerate(kinds):
        parent = model.addJoint(parent, joint, pin.SE3.Random(), f"j{i}")
        model.addJointFrame(parent)
    model.addFrame(pin.Frame("tip", parent, pin.SE3.Random(), pin.FrameType.OP_FRAME))
    qs = configurations(model, 30, 3)
    qs[:, 4:6] *= 1.3  # a continuous joint's (cos, sin) off the unit circle: used as they are, as Pinocchio does
    check_every_frame(model, qs)
    # an unbounded unaligned joint (its Python binding takes no axis: built from a URDF's continuous joint)
    model = pin.buildModelFromXML(random_chain(np.random.default_rng(0), 3, kinds=["continuous"], unaligned=1.0))
    assert {j.shortname() for j in model.joints[1:]} == {"JointModelRevoluteUnboundedUnaligned"}
    check_every_frame(model, configurations(model, 20, 9))


def test_other_joints_fall_back_to_pinocchio_per_sample():
    pin.seed(8)
    model = pin.Model()
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Random(), "j1")
    j2 = model.addJoint(j1, pin.JointModelSpherical(), pin.SE3.Random(), "ball")
    model.addFrame(pin.Frame("before", j1, pin.SE3.Random(), pin.FrameType.OP_FRAME))
    model.addFrame(pin.Frame("after", j2, pin.SE3.Random(), pin.FrameType.OP_FRAME))
    qs = configurations(model, 10, 4)
    assert FrameKinematics(model, model.getFrameId("before")).stacked
    fk = FrameKinematics(model, model.getFrameId("after"))
    assert not fk.stacked
    np.testing.assert_array_equal(fk.positions(qs), pinocchio_positions(model, fk.frame_id, qs))


def test_the_loop_reads_the_placements_bit_for_bit(puma):
    # through a view of the frame's placement in data: the same bits as reading each returned placement
    qs = configurations(puma.model, 20, 5)
    fid = puma.model.getFrameId("tool")
    np.testing.assert_array_equal(
        placements_loop(puma.model, puma.data, fid, qs), pinocchio_positions(puma.model, fid, qs)
    )
