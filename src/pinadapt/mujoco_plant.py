"""MuJoCo as an independent plant: the same URDF, MuJoCo's own forward dynamics, RK4 with the same period.

The Pinocchio plant and every controller share one engine; this plant does not. The URDF is read by MuJoCo's
compiler with ``<mujoco><compiler discardvisual="true" fusestatic="false" balanceinertia="false"/></mujoco>``
(visual and collision elements removed, so no mesh is needed; every link stays a body; inertias as written),
joints that the Pinocchio model locked become fixed, joint limits are switched off (the Pinocchio plant has none),
gravity is the robot's, and each payload is a body welded at its frame. The torque is applied as
``qfrc_applied`` and held over the period, integrated by MuJoCo's RK4 in ``substeps`` steps of T / substeps;
contacts are off and so is the auto-reset (a diverging run must show as such).

Effects map to MuJoCo's joint parameters: viscous friction to ``damping`` (-B v, the same model), the rotor inertia
to ``armature`` (added to the mass matrix's diagonal, the same model), Coulomb friction to ``frictionloss``. The
last is not the tanh model: MuJoCo solves it as a soft constraint (a friction force bounded by F, regularised by
the solver's impedance), which holds a joint at rest up to F (stiction) where tanh(v / v_s) gives no torque at
v = 0. The actuator lag is a ``filter`` actuator per joint (T_a dtau/dt = u - tau), started at the first command
as on the Pinocchio plant; MuJoCo's RK4 integrates its state (accurate for T_a >> T, where the Pinocchio plant
uses the exact solution; MuJoCo's ``filterexact`` under RK4 does not follow the exact solution: 0.309 after a
1-ms unit step from rest, where 1 - exp(-0.5) = 0.393). Delay, torque limits and measurement effects are the
loop's, shared by both plants.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from .exceptions import InvalidParameterError, PinadaptError
from .model import RobotModel
from .plant import Plant

#: The one line that says how to get MuJoCo.
INSTALL_HINT = "the mujoco plant needs the mujoco package: pip install 'pinadapt[mujoco]'"


def require_mujoco():
    """The ``mujoco`` module, or a :class:`PinadaptError` saying how to install it."""
    try:
        import mujoco
    except ImportError as exc:
        raise PinadaptError(INSTALL_HINT) from exc
    return mujoco


def mujoco_xml(robot: RobotModel) -> str:
    """The URDF of ``robot`` prepared for MuJoCo's compiler (see the module's docstring)."""
    if robot.urdf_path is None:
        raise InvalidParameterError("plant", "mujoco", f"robot {robot.name!r} has no URDF file to load into MuJoCo")
    root = ET.fromstring(robot.urdf_path.read_text())
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for e in link.findall(tag):
                link.remove(e)
    for j in root.iter("joint"):
        if j.get("type") != "fixed" and not robot.model.existJointName(j.get("name")):
            j.set("type", "fixed")  # locked by the Pinocchio model (fingers, mimic joints), at its neutral value 0
            for tag in ("limit", "mimic", "axis"):
                for e in j.findall(tag):
                    j.remove(e)
    for e in root.findall("mujoco"):
        root.remove(e)
    mj = ET.SubElement(root, "mujoco")
    ET.SubElement(mj, "compiler", discardvisual="true", fusestatic="false", balanceinertia="false")
    return ET.tostring(root, encoding="unicode")


def _payload_body(robot: RobotModel, frame: str, urdf_root: ET.Element) -> tuple[str, np.ndarray]:
    """The MuJoCo body holding Pinocchio frame ``frame`` and the frame's placement (4, 4) in that body."""
    import pinocchio as pin

    links = {e.get("name") for e in urdf_root.iter("link")}
    fid = robot.model.getFrameId(frame)
    f = robot.model.frames[fid]
    if frame in links:
        return frame, np.eye(4)
    # a frame of a fixed joint or an operational frame: place it relative to its parent link's frame
    parent = f.parentFrame
    while robot.model.frames[parent].name not in links:
        parent = robot.model.frames[parent].parentFrame
    pf = robot.model.frames[parent]
    rel = pf.placement.inverse() * f.placement if pf.parentJoint == f.parentJoint else pin.SE3.Identity()
    return pf.name, rel.homogeneous


def build_model(robot: RobotModel, effects, period: float, substeps: int):
    """The compiled ``mujoco.MjModel`` of ``robot`` (with its payloads) and the Pinocchio-to-MuJoCo dof order."""
    mujoco = require_mujoco()
    xml = mujoco_xml(robot)
    spec = mujoco.MjSpec.from_string(xml)
    root = ET.fromstring(xml)
    for i, p in enumerate(robot.payloads):
        if p.mass == 0.0:
            continue
        name, X = _payload_body(robot, p.frame or robot.payload_frame, root)
        pos = X[:3, :3] @ np.asarray(p.offset, dtype=float) + X[:3, 3]
        I_c = X[:3, :3] @ np.asarray(p.inertia, dtype=float) @ X[:3, :3].T
        body = spec.body(name).add_body(name=f"pinadapt_payload_{i}", pos=pos)
        body.explicitinertial = True
        body.mass = p.mass
        if np.any(I_c):
            body.fullinertia = [I_c[0, 0], I_c[1, 1], I_c[2, 2], I_c[0, 1], I_c[0, 2], I_c[1, 2]]
        else:  # a point mass (fullinertia must be positive definite; diagonal principal inertia may be 0)
            body.inertia = [0.0, 0.0, 0.0]
    spec.option.timestep = period / substeps
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    spec.option.gravity = np.asarray(robot.model.gravity.linear, dtype=float)
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT) | int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
    names = [robot.model.names[j] for j in range(1, robot.model.njoints)]
    for j, name in enumerate(names):
        sj = spec.joint(name)
        sj.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        sj.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
        if effects.viscous is not None:
            d = np.zeros(np.size(sj.damping))  # a scalar, or (newer MuJoCo) polynomial coefficients: linear first
            d[0] = effects.viscous[j]
            sj.damping = d if d.size > 1 else float(d[0])
        if effects.armature is not None:
            sj.armature = float(effects.armature[j])
        if effects.coulomb is not None:
            sj.frictionloss = float(effects.coulomb[j])
        if effects.actuator_lag > 0.0:
            act = spec.add_actuator(name=f"pinadapt_motor_{name}", target=name)
            act.trntype = mujoco.mjtTrn.mjTRN_JOINT
            act.dyntype = mujoco.mjtDyn.mjDYN_FILTER
            act.dynprm[0] = effects.actuator_lag
            act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
            act.gainprm[0] = 1.0
            act.biastype = mujoco.mjtBias.mjBIAS_NONE
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
            act.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE
    m = spec.compile()
    dof = np.array([m.jnt_dofadr[m.joint(name).id] for name in names])
    qadr = np.array([m.jnt_qposadr[m.joint(name).id] for name in names])
    if m.nv != robot.nv or any(robot.model.joints[j + 1].nv != 1 for j in range(len(names))):
        raise InvalidParameterError("plant", "mujoco", "only arms of one-dof joints (revolute, prismatic) are mapped")
    return m, dof, qadr


class MujocoPlant(Plant):
    """The sampled-data plant on MuJoCo (the same interface and loop-side effects as :class:`Plant`).

    Parameters
    ----------
    robot : RobotModel
        The true arm with its payloads (``with_payload``): MuJoCo loads its URDF and adds each payload as a body.
    **kwargs : the :class:`Plant` options (period, substeps, torque_limit, quantization, noise_std, seed, viscous,
        coulomb, coulomb_velocity, armature, actuator_lag, effects).
    """

    def __init__(self, robot: RobotModel, **kwargs):
        mujoco = require_mujoco()
        super().__init__(robot, **kwargs)
        self._dynamic = False
        self.mj_model, self._dof, self._qadr = build_model(robot, self.effects, self.period, self.substeps)
        self.mj_data = mujoco.MjData(self.mj_model)
        self._mj_step = mujoco.mj_step
        self._mj_forward = mujoco.mj_forward
        self._continuous = robot.nq != robot.nv
        self.reset(self.q, self.v)

    def reset(self, q0: np.ndarray, v0: np.ndarray) -> None:
        super().reset(q0, v0)
        d = getattr(self, "mj_data", None)
        if d is None:
            return
        import mujoco

        mujoco.mj_resetData(self.mj_model, d)
        theta = self.robot.to_angles(self.q) if self._continuous else self.q
        d.qpos[self._qadr] = theta
        d.qvel[self._dof] = self.v
        self._started = False

    def step(self, tau_cmd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance one period with ``tau_cmd`` held (after saturation), by MuJoCo's RK4."""
        tau, sat = self.saturate(tau_cmd)
        if np.count_nonzero(sat):
            self.saturated_steps += 1
        m, d = self.mj_model, self.mj_data
        if m.nu:
            d.ctrl[:] = tau
            if not self._started:
                d.act[:] = tau  # the actuator starts in steady state with the first command
        else:
            d.qfrc_applied[self._dof] = tau
        self._started = True
        step = self._mj_step
        for _ in range(self.substeps):
            step(m, d)
        theta = d.qpos[self._qadr]
        self.q = self.robot.from_angles(theta) if self._continuous else theta.copy()
        self.v = d.qvel[self._dof].copy()
        if m.nu:
            self.tau_actuator = d.act.copy()
        return tau, sat
