"""Any arm (issue 8): example-robot-data arms and hand-written URDFs run the same loop as the PUMA.

Arms under test: ``ur5`` (6 revolute joints), ``panda`` (7 joints, fingers locked) and ``kinova`` (6 dof, three
of them continuous: nq = 9, nv = 6), loaded once per module. Oracles: central differences of ABA in the tangent
space (``pin.integrate``), the URDF files' own ``<limit effort>`` and ``<mass>`` values, the O(T) convergence of
computed torque on a perfect model, and the Kinova with its continuous joints rewritten as revolute ones (the
closed loop must not see the difference).
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from pinadapt.arms import (
    BEGIN_MARK,
    END_MARK,
    PAPER_LOAD_RATIO,
    Variant,
    arm_mass,
    compare_arms,
    default_variants,
    format_markdown,
    replace_generated,
    run_arm,
    scaled_payload,
)
from pinadapt.cli import main
from pinadapt.closed_loop import simulate
from pinadapt.controllers import CONTROLLERS
from pinadapt.exceptions import InvalidParameterError, ModelError, TrajectoryError, UnknownNameError
from pinadapt.model import ERD_ARMS, RobotModel, load_robot
from pinadapt.plant import Plant
from pinadapt.runs import SimulationSettings, alternating_scale, build
from pinadapt.trajectory import default_motion

ARMS = ("ur5", "panda", "kinova")

#: Every registered controller, and the paper's adaptive controller in both state units.
CASES = [(c, {}) for c in CONTROLLERS if c != "adaptive"] + [
    ("adaptive", {"units": "si"}),
    ("adaptive", {"units": "deg"}),
]

#: Bound of the closed-loop test [deg]: every joint, every step, with the nominal model's 10% inertia error.
TRACKING_BOUND_DEG = 5.0

#: The closed-loop scenario: the default motion in 0.4 s at T = 1 ms, alternating +-10% inertia error.
MOTION_S = 0.4


def _erd_urdf(loader_name: str) -> str:
    """Path of an example-robot-data URDF file (without loading the robot)."""
    from example_robot_data import robots_loader

    cls = getattr(robots_loader, loader_name)
    sub = os.path.join(cls.path, cls.urdf_subpath, cls.urdf_filename)
    return os.path.join(robots_loader.getModelPath(sub), sub)


_URDF_FILES = {"ur3": "UR3Loader", "ur5": "UR5Loader", "panda": "PandaLoader", "kinova": "KinovaLoader"}


@pytest.fixture(scope="module")
def arms() -> dict[str, RobotModel]:
    return {name: load_robot(name) for name in ARMS}


_RUNS: dict = {}


def _run(robot: RobotModel, controller: str, options: dict, *, payload=0.0, scale="alternating", **kw):
    """One closed-loop run on an already loaded robot (cached per module: several tests read the same runs)."""
    key = (id(robot), controller, tuple(sorted(options.items())), payload, scale, tuple(sorted(kw.items())))
    if key not in _RUNS:
        s = SimulationSettings(
            robot=robot.name,
            controller=controller,
            payload=payload,
            payload_frame=robot.payload_frame,
            motion_duration=MOTION_S,
            inertia_scale=alternating_scale(robot.model.njoints - 1) if scale == "alternating" else scale,
            options=dict(options),
            **kw,
        )
        setup = build(s, robot=robot)
        _RUNS[key] = (setup, simulate(setup.controller, setup.plant, setup.reference))
    return _RUNS[key]


# ---------------------------------------------------------------------------------------------------- loading
@pytest.mark.parametrize(
    ("name", "nq", "nv"),
    [("ur5", 6, 6), ("panda", 7, 7), ("kinova", 9, 6)],
)
def test_arm_dimensions_limits_and_payload_frame(arms, name, nq, nv):
    r = arms[name]
    assert (r.nq, r.nv) == (nq, nv)
    assert r.payload_frame == ERD_ARMS[name]["payload_frame"]
    # Torque limits are the URDF's <limit effort>, read here from the file itself (locked joints left out).
    root = ET.parse(_erd_urdf(_URDF_FILES[name])).getroot()
    effort = {
        j.get("name"): float(j.find("limit").get("effort")) for j in root.iter("joint") if j.find("limit") is not None
    }
    expected = np.array([effort[j] for j in r.joint_names])
    np.testing.assert_array_equal(r.effort_limit, expected)
    np.testing.assert_array_equal(Plant(r, 1e-3).torque_limit, expected)


def test_panda_fingers_are_locked(arms):
    names = arms["panda"].joint_names
    assert names == [f"panda_joint{i}" for i in range(1, 8)]


def test_ur3_is_the_ur3_not_the_ur5():
    """example-robot-data 5 maps load('ur3') to the UR5's URDF; pinadapt loads the UR3's file."""
    root = ET.parse(_erd_urdf("UR3Loader")).getroot()
    parent = {j.find("child").get("link"): (j.find("parent").get("link"), j.get("type")) for j in root.iter("joint")
              if j.find("child") is not None}  # fmt: skip

    def moves(link: str) -> bool:  # a moving joint between the link and the root
        while link in parent:
            link, kind = parent[link]
            if kind != "fixed":
                return True
        return False

    moving = [
        float(link.find("inertial/mass").get("value"))
        for link in root.iter("link")
        if moves(link.get("name")) and link.find("inertial") is not None
    ]
    r = load_robot("ur3")
    assert arm_mass(r) == pytest.approx(sum(moving), rel=1e-12)
    assert arm_mass(r) < 10.0  # the UR5's links weigh 17 kg


def test_unknown_payload_frame_of_an_erd_arm_is_refused():
    with pytest.raises(UnknownNameError, match="nope") as exc:
        load_robot("talos_arm", payload_frame="nope")
    assert "gripper_left_base_link" in exc.value.choices


def test_urdf_path_with_package_dir_finds_the_meshes(tmp_path, arms):
    """``--urdf`` with ``--package-dir``: a copy of the UR5 URDF elsewhere loads its meshes from the folder given."""
    src = _erd_urdf("UR5Loader")
    copy = tmp_path / "my_ur5.urdf"
    copy.write_text(open(src).read())
    package_dir = os.path.join(os.path.dirname(src), "..", "..", "..", "..")  # holds example-robot-data/
    alone = RobotModel.from_urdf(copy)
    found = RobotModel.from_urdf(copy, package_dirs=[package_dir])
    assert alone.visual_model is None
    assert found.visual_model is not None and found.visual_model.ngeoms == arms["ur5"].visual_model.ngeoms
    assert found.payload_frame == "tool0"  # the last frame of the chain
    assert main(["simulate", "--urdf", str(copy), "--package-dir", package_dir, "--duration", "0.05"]) == 0


def test_robots_command_lists_dof(monkeypatch, capsys, arms):
    import pinadapt.model as model_mod

    monkeypatch.setattr(model_mod, "available_robots", lambda: {"kinova": "example-robot-data 'kinova'"})
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    assert "kinova" in out and "6 dof (nq 9)" in out


# ---------------------------------------------------------------------------------------------- linearization
@pytest.mark.parametrize("name", ARMS)
def test_linearization_matches_central_differences_of_aba(arms, name):
    """A_c, B_c of Eq. (5) vs central differences of ABA, q perturbed with pin.integrate (tangent space).

    h = 1e-5; the truncation error is O(h^2) and the rounding O(eps / h): measured below 1e-8 relative on all
    three arms, asserted at 1e-6 of the largest entry.
    """
    r = arms[name]
    rng = np.random.default_rng(8)
    n, h = r.nv, 1e-5
    q = r.from_angles(rng.uniform(-1.0, 1.0, n))
    v = rng.uniform(-1.0, 1.0, n)  # [rad/s]
    tau = r.gravity(q) + rng.uniform(-1.0, 1.0, n)  # [N m]
    A_c, B_c = r.linearize(q, v, tau)
    fd_q, fd_v, fd_u = np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
    for i in range(n):
        e = np.zeros(n)
        e[i] = h
        fd_q[:, i] = (r.aba(pin.integrate(r.model, q, e), v, tau) - r.aba(pin.integrate(r.model, q, -e), v, tau)) / (
            2 * h
        )
        fd_v[:, i] = (r.aba(q, v + e, tau) - r.aba(q, v - e, tau)) / (2 * h)
        fd_u[:, i] = (r.aba(q, v, tau + e) - r.aba(q, v, tau - e)) / (2 * h)
    for analytic, fd in ((A_c[n:, :n], fd_q), (A_c[n:, n:], fd_v), (B_c[n:], fd_u)):
        np.testing.assert_allclose(analytic, fd, rtol=0, atol=1e-6 * np.abs(fd).max())
    np.testing.assert_array_equal(A_c[:n, n:], np.eye(n))
    np.testing.assert_array_equal(A_c[:n, :n], 0.0)


# ---------------------------------------------------------------------------------------------- motions
@pytest.mark.parametrize("name", [*ARMS, "talos_arm"])
def test_default_motion_is_inside_the_limits_moves_every_joint_and_is_feasible(arms, name):
    r = arms[name] if name in arms else load_robot(name)
    theta0, thetaf = default_motion(r)
    assert np.all(np.abs(thetaf - theta0) >= 0.2)  # every joint moves (>= 11 deg)
    for th in (theta0, thetaf):
        q = r.from_angles(th)
        for j in range(1, r.model.njoints):
            jm = r.model.joints[j]
            if jm.nq == jm.nv:  # bounded 1-dof joints
                iq = jm.idx_q
                assert r.lower_limit[iq] <= q[iq] <= r.upper_limit[iq]
    # build() runs check_feasible: limits and nominal torques along the whole default motion.
    build(SimulationSettings(robot=r.name, controller="pd"), robot=r)


def test_motion_beyond_a_joint_limit_names_the_joint(arms):
    r = arms["ur5"]
    qf = np.degrees(default_motion(r)[1])
    qf[2] = 200.0  # the elbow is limited to +-180 deg
    with pytest.raises(TrajectoryError, match="elbow_joint.*200.00 deg.*upper limit 180.00") as exc:
        build(SimulationSettings(robot="ur5", controller="pd", qf_deg=tuple(qf)), robot=r)
    assert exc.value.joint == "elbow_joint" and exc.value.value == pytest.approx(math.radians(200.0))


def test_continuous_joints_have_no_limit_but_bounded_ones_do(arms):
    """Kinova: joint 1 is continuous (any angle), joint 2 is limited to [47, 313] deg."""
    r = arms["kinova"]
    theta0, thetaf = (np.degrees(x) for x in default_motion(r))
    far = thetaf.copy()
    far[0] = 400.0  # continuous: more than a turn is fine
    build(SimulationSettings(robot="kinova", controller="pd", q0_deg=tuple(theta0), qf_deg=tuple(far)), robot=r)
    low = theta0.copy()
    low[1] = 20.0
    with pytest.raises(TrajectoryError, match="j2s6s200_joint_2.*below its lower limit") as exc:
        build(SimulationSettings(robot="kinova", controller="pd", q0_deg=tuple(low)), robot=r)
    assert exc.value.joint == "j2s6s200_joint_2"


def test_motion_beyond_the_effort_limits_names_the_joint(arms):
    r = arms["panda"]
    with pytest.raises(TrajectoryError, match="nominal torque of joint 'panda_joint.*effort limit") as exc:
        build(SimulationSettings(robot="panda", controller="pd", motion_duration=0.05), robot=r)
    j = r.joint_names.index(exc.value.joint)
    assert abs(exc.value.value) > r.effort_limit[j]


def test_start_of_the_wrong_length_is_refused(arms):
    with pytest.raises(InvalidParameterError, match="q0.*expected 7 values"):
        build(SimulationSettings(robot="panda", controller="pd", q0_deg=(0.0, 0.0, 0.0)), robot=arms["panda"])


# ---------------------------------------------------------------------------------------------- closed loop
@pytest.mark.parametrize("name", ARMS)
@pytest.mark.parametrize(("controller", "options"), CASES, ids=[f"{c}-{o.get('units', '')}" for c, o in CASES])
def test_every_controller_tracks_on_every_arm(arms, name, controller, options):
    """The whole loop, nominal model with the alternating +-10% inertia error, default motion in 0.4 s:
    no divergence, finite logs, applied torques within the URDF limits, every joint within 5 deg."""
    setup, res = _run(arms[name], controller, options)
    assert not res.diverged, res.reason
    assert res.steps == setup.reference.steps
    assert np.all(np.isfinite(res.error)) and np.all(np.isfinite(res.tau))
    assert np.all(np.abs(res.tau) <= setup.true_robot.effort_limit + 1e-9)
    assert np.degrees(np.abs(res.error).max()) < TRACKING_BOUND_DEG


@pytest.mark.parametrize("name", ARMS)
def test_computed_torque_on_a_perfect_model_converges_at_order_t(arms, name):
    """Perfect model, no payload: PD computed torque only suffers the zero-order hold, so halving T halves the
    error (measured ratio 2.00 on the three arms; asserted within [1.8, 2.2]); at T = 1 ms it is below 0.5 deg
    (measured 0.18 deg on the Panda)."""
    e = []
    for T in (1e-3, 5e-4):
        _, res = _run(arms[name], "pd", {}, scale=None, period=T)
        e.append(np.abs(res.error).max())
    assert 1.8 < e[0] / e[1] < 2.2
    assert math.degrees(e[0]) < 0.5


def test_rls_of_the_paper_is_3n_by_3n_with_6n2_parameters(arms):
    setup, res = _run(arms["panda"], "adaptive", {"units": "si"})
    n = 7
    rls = setup.controller.rls
    assert rls.P.shape == (3 * n, 3 * n)
    assert rls.Theta.size == 6 * n**2  # [A B] is (2n, 3n)
    assert res.diagnostics["A_hat"].shape[1:] == (2 * n, 2 * n)
    assert res.diagnostics["B_hat"].shape[1:] == (2 * n, n)


@pytest.fixture(scope="module")
def kinova_revolute(tmp_path_factory, arms) -> RobotModel:
    """The Kinova with its continuous joints declared revolute (same limits file, nq = nv = 6)."""
    text = open(_erd_urdf("KinovaLoader")).read()
    assert text.count('type="continuous"') == 3
    path = tmp_path_factory.mktemp("kinova") / "kinova_revolute.urdf"
    path.write_text(text.replace('type="continuous"', 'type="revolute"'))
    r = RobotModel.from_urdf(path, payload_frame=arms["kinova"].payload_frame)
    assert (r.nq, r.nv) == (6, 6)
    return r


@pytest.mark.parametrize(("controller", "options"), CASES, ids=[f"{c}-{o.get('units', '')}" for c, o in CASES])
def test_continuous_joints_run_the_same_loop_as_revolute_ones(arms, kinova_revolute, controller, options):
    """nq != nv is only a change of coordinates: the tangent-space errors and the torques of the Kinova
    (continuous joints, q = (cos, sin)) and of its revolute twin agree along the loop.

    Deterministic controllers agree to rounding (measured 1e-15 rad, 1e-11 N m; asserted 1e-9). The paper's RLS,
    started from scratch with forgetting 0.95, amplifies rounding: a 1e-13 relative change of the nominal inertia
    alone moves its torques by 3e-4 N m (si) and 0.09 N m (deg) within 0.15 s, so for it only the errors are
    compared (measured 2e-7 and 4e-6 rad; asserted 2e-5 rad).
    """
    kw = dict(payload=0.2, duration=0.15)
    _, cont = _run(arms["kinova"], controller, options, **kw)
    _, rev = _run(kinova_revolute, controller, options, **kw)
    assert not cont.diverged and not rev.diverged
    assert cont.q.shape[1] == 9 and rev.q.shape[1] == 6
    if controller == "adaptive":
        np.testing.assert_allclose(cont.error, rev.error, rtol=0, atol=2e-5)
    else:
        np.testing.assert_allclose(cont.error, rev.error, rtol=0, atol=1e-9)
        np.testing.assert_allclose(cont.tau, rev.tau, rtol=0, atol=1e-9)


def test_continuous_joint_difference_is_exact(arms):
    """RobotModel.difference on continuous joints is exact to rounding (pin.difference alone: up to 5e-9 rad)."""
    r = arms["kinova"]
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(200):
        theta = rng.uniform(-math.pi, math.pi, r.nv)
        d = rng.normal(size=r.nv) * 10.0 ** rng.uniform(-9, -1)  # [rad]
        worst = max(worst, np.abs(r.difference(r.from_angles(theta), r.from_angles(theta + d)) - d).max())
    assert worst < 1e-14


# ---------------------------------------------------------------------------------------------- URDF refusals
_LINK = '<link name="{name}">{inertial}</link>'
_INERTIAL = (
    '<inertial><origin xyz="0 0 0.1"/><mass value="{m}"/>'
    '<inertia ixx="{i}" ixy="0" ixz="0" iyy="{i}" iyz="0" izz="{i}"/></inertial>'
)
_JOINT = (
    '<joint name="{name}" type="{type}"><parent link="{parent}"/><child link="{child}"/>'
    '<origin xyz="0 0 0.2"/><axis xyz="0 1 0"/>{limit}{mimic}</joint>'
)


def _urdf(tmp_path, links, joints, name="arm") -> str:
    """A URDF file from (name, mass or None, inertia) links and (name, type, parent, child, mimic) joints."""
    parts = ['<?xml version="1.0"?>', f'<robot name="{name}">']
    for lname, m, i in links:
        parts.append(_LINK.format(name=lname, inertial="" if m is None else _INERTIAL.format(m=m, i=i)))
    for jname, jtype, parent, child, mimic in joints:
        limit = '<limit lower="-3" upper="3" effort="50" velocity="5"/>' if jtype != "fixed" else ""
        mim = f'<mimic joint="{mimic}"/>' if mimic else ""
        parts.append(_JOINT.format(name=jname, type=jtype, parent=parent, child=child, limit=limit, mimic=mim))
    parts.append("</robot>")
    path = tmp_path / f"{name}.urdf"
    path.write_text("\n".join(parts))
    return str(path)


def _two_links(link2=(1.0, 0.01), tool=None):
    links = [("base", None, 0), ("link1", 2.0, 0.02), ("link2", *link2)]
    joints = [("j1", "revolute", "base", "link1", None), ("j2", "revolute", "link1", "link2", None)]
    if tool is not None:
        links.append(("tool", *tool))
        joints.append(("tool_joint", "fixed", "link2", "tool", None))
    return links, joints


def test_hand_written_two_link_urdf_runs(tmp_path):
    path = _urdf(tmp_path, *_two_links(tool=(None, 0)))  # a massless tool on a fixed joint is merged: fine
    r = load_robot(path)
    assert (r.nv, r.payload_frame) == (2, "tool")
    res = simulate(*_controller_plant_reference(r))
    assert not res.diverged


def _controller_plant_reference(r):
    setup = build(SimulationSettings(robot=r.name, controller="pd", payload=0.1, duration=0.1), robot=r)
    return setup.controller, setup.plant, setup.reference


@pytest.mark.parametrize(
    ("link2", "problem"),
    [((None, 0), "no usable mass"), ((0.0, 0.01), "no usable mass"), ((1.0, 0.0), "no usable inertia")],
    ids=["no inertial", "zero mass", "zero inertia"],
)
def test_moving_link_without_usable_inertia_is_refused_with_its_name(tmp_path, link2, problem):
    path = _urdf(tmp_path, *_two_links(link2=link2))
    with pytest.raises(ModelError, match=f"link 'link2'.*joint 'j2'.*{problem}") as exc:
        load_robot(path)
    assert exc.value.link == "link2"


def test_mimic_joints_are_locked_with_a_warning(tmp_path):
    """Pinocchio parses a <mimic> joint as an independent joint (and its ABA refuses JointModelMimic): a gripper
    whose second finger mimics the first is locked, both fingers, with a message naming them."""
    links, joints = _two_links()
    links += [("finger_a", 0.05, 1e-5), ("finger_b", 0.05, 1e-5)]
    joints += [("fa", "prismatic", "link2", "finger_a", None), ("fb", "prismatic", "link2", "finger_b", "fa")]
    path = _urdf(tmp_path, links, joints, name="gripper_arm")
    assert pin.buildModelFromUrdf(path).nv == 4  # what Pinocchio alone makes of it
    with pytest.warns(UserWarning, match="joints fa, fb are coupled by <mimic>.*locks them"):
        r = load_robot(path)
    assert r.joint_names == ["j1", "j2"]


# ---------------------------------------------------------------------------------------------- the comparison
def test_payload_rule_gives_the_paper_load_on_the_puma(puma, arms):
    assert scaled_payload(puma) == pytest.approx(2.3, rel=1e-12)  # 2.3 kg / 29.54 kg of the PUMA's three links
    assert scaled_payload(arms["ur5"], 0.5) == pytest.approx(0.5 * PAPER_LOAD_RATIO * arm_mass(arms["ur5"]))
    assert alternating_scale(4) == (1.1, 0.9, 1.1, 0.9)


def test_default_variants_follow_the_registry():
    labels = [v.label for v in default_variants()]
    assert labels[:3] == ["pd", "adaptive-si", "adaptive-deg"] and labels[-1] == "tvlqr-analytic"
    assert ("adaptive-residual" in labels) == ("adaptive-residual" in CONTROLLERS)


def test_run_arm_row_and_markdown(arms):
    r = arms["kinova"]
    rows = [run_arm(r, Variant(c, c), motion_duration=MOTION_S, duration=0.1) for c in ("pd", "tvlqr-analytic")]
    for row in rows:
        assert (row.arm, row.dof, row.nq) == ("kinova", 6, 9)
        assert row.payload_kg == pytest.approx(PAPER_LOAD_RATIO * arm_mass(r))
        assert row.worst_joint in r.joint_names and 0 < row.peak_torque_ratio <= 1.0 and not row.diverged
    md = format_markdown(rows)
    assert md.count("\n| kinova | 6 (9) |") == 2
    best = min(rows, key=lambda x: x.max_error_deg)
    assert f"**{best.max_error_deg:.3g}**" in md


def test_replace_generated_keeps_the_text_around_the_markers():
    doc = f"intro\n{BEGIN_MARK}\nold table\n{END_MARK}\noutro\n"
    new = replace_generated(doc, "new table\n")
    assert new == f"intro\n{BEGIN_MARK}\nnew table\n{END_MARK}\noutro\n"
    with pytest.raises(InvalidParameterError, match="markers"):
        replace_generated("no markers here", "x")


def test_arms_command_updates_a_document(tmp_path, capsys):
    doc = tmp_path / "arms.md"
    doc.write_text(f"# Arms\n{BEGIN_MARK}\n{END_MARK}\n")
    argv = ["arms", "--arms", "talos_arm", "--controllers", "pd", "--duration", "0.05", "--quiet"]
    assert main([*argv, "--update", str(doc)]) == 0
    text = doc.read_text()
    assert "Generated by `pinadapt arms --arms talos_arm --controllers pd --duration 0.05`" in text
    assert "| talos_arm | 6 (6) |" in text and text.startswith("# Arms\n")
    assert "| talos_arm |" in capsys.readouterr().out
    assert main(["arms", "--controllers", "nope"]) == 2


def test_the_papers_controller_runs_on_replicas(arms):
    """``replicas=2``: the paper's controller runs again with the default start moved by (+1, -1, ...) ulp, the
    row keeps both runs, and the table says what its rows are; PD runs once."""
    deg = next(v for v in default_variants() if v.label == "adaptive-deg")
    pd = next(v for v in default_variants() if v.label == "pd")
    rows = compare_arms(["ur5"], [pd, deg], motion_duration=MOTION_S, duration=0.1, replicas=2)
    assert rows[0].replicas == [] and len(rows[1].replicas) == 2
    assert rows[1].replicas[0]["max_error_deg"] == rows[1].max_error_deg  # the first replica is the run itself
    assert "are 2 replicas" in format_markdown(rows)
