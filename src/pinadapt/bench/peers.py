"""``peer/<library>/pd/<robot>``: the paper's PD closed loop built in Drake and in the Robotics Toolbox for Python.

The loop is the one :func:`pinadapt.simulate` runs for the PD on the paper's case: the true arm from the URDF
with the payload as a point mass at the payload frame, the nominal model with the same inertia error for the
controller, computed torque ``tau = D(q) (qdd_d + Kv (qd_d - qd) + Kp (q_d - q)) + h(q, qd)`` sampled at t = kT
from the reference samples and held over each period, the gravity of the pinadapt model. Each library's loop is
built as its users would build it:

- **Drake** (``pydrake``): a continuous-time ``MultibodyPlant`` parsed from the URDF, the payload a welded rigid
  body, one ``JointActuator`` per joint (the URDF has no transmissions); the controller an
  ``InverseDynamicsController`` on a second plant whose context carries the scaled inertias; the reference a
  first-order-hold ``TrajectorySource`` (its value at every sample time is the sample); the torque held by a
  ``ZeroOrderHold``; the state logged by a ``VectorLogSink`` at every period; Drake's default ``Simulator``
  (its error-controlled third-order Runge-Kutta).
- **Robotics Toolbox** (``roboticstoolbox``): its ``Robot`` read from the URDF (``URDF_file``), the payload added
  to the last link by the parallel-axis theorem, the inertia error by scaling the links' ``I``; the controller
  ``rne`` of the nominal robot with the commanded acceleration, the plant one fourth-order Runge-Kutta step per
  period of ``accel`` with the torque held (RTB's ``fdyn`` would re-evaluate the torque inside the integrator).

Each loop returns the joint positions at the N + 1 sample times; :func:`bench_peers` checks that their maximum
errors equal pinadapt's and times them in alternation with :func:`pinadapt.simulate`.
"""

from __future__ import annotations

import importlib.util
import time
import warnings
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from ..closed_loop import simulate
from ..controllers.pd import PDComputedTorque
from ..runs import Setup, SimulationSettings, build
from .entries import Log, entry
from .harness import BenchConfig, Timing, missing, summarize

#: The peers: short name -> (import name, PyPI distribution).
PEERS = {"drake": ("pydrake", "drake"), "rtb": ("roboticstoolbox", "roboticstoolbox-python")}
#: The pydrake modules the Drake loop uses.
DRAKE_MODULES = (
    "math", "multibody.parsing", "multibody.plant", "multibody.tree", "systems.analysis", "systems.controllers",
    "systems.framework", "systems.primitives", "trajectories",
)  # fmt: skip
#: Largest difference [deg] between a peer's maximum joint errors and pinadapt's for the two to count as equal.
ERROR_TOLERANCE_DEG = 1e-6


def peer_missing(name: str) -> str | None:
    """None when the peer ``name`` of :data:`PEERS` can be imported, else the one-line reason."""
    module, dist = PEERS[name]
    try:
        found = importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        found = False
    return None if found else f"{module} is not installed (pip install 'pinadapt[peers]' or pip install {dist})"


def pd_setup(robot: str = "puma3", payload: float = 2.3, duration: float | None = None) -> Setup:
    """The PD set-up the peers rebuild: the default motion of ``robot`` with ``payload`` [kg]."""
    return build(SimulationSettings(robot=robot, controller="pd", payload=payload, duration=duration))


def max_errors_deg(q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """max_k |q_j(k) - q_d,j(k)| per joint [deg] over the samples of both."""
    m = min(len(q), len(q_ref))
    return np.degrees(np.abs(q[:m] - q_ref[:m]).max(axis=0))


def _urdf(setup: Setup) -> str:
    path = setup.true_robot.urdf_path
    if path is None:
        raise ValueError(f"{setup.true_robot.name} has no URDF file for the peers to read")
    return str(path)


def _pd(setup: Setup) -> PDComputedTorque:
    if not isinstance(setup.controller, PDComputedTorque):
        raise ValueError(f"the peers rebuild the PD loop, not {setup.controller.name!r}")
    return setup.controller


def _joint_names(setup: Setup) -> list[str]:
    model = setup.nominal.model
    return [model.names[j] for j in range(1, model.njoints)]


def drake_pd_loop(setup: Setup) -> Callable[[], np.ndarray]:
    """The PD loop of ``setup`` as a Drake diagram; returns ``run() -> q (N + 1, n)`` [rad], one simulation each."""
    # pydrake's stubs vary between releases (and CI has none): its names are looked up untyped
    drake = {m: importlib.import_module(f"pydrake.{m}") for m in DRAKE_MODULES}
    RigidTransform = drake["math"].RigidTransform
    Parser = drake["multibody.parsing"].Parser
    MultibodyPlant = drake["multibody.plant"].MultibodyPlant
    tree = drake["multibody.tree"]
    RotationalInertia, SpatialInertia = tree.RotationalInertia, tree.SpatialInertia
    Simulator = drake["systems.analysis"].Simulator
    InverseDynamicsController = drake["systems.controllers"].InverseDynamicsController
    DiagramBuilder = drake["systems.framework"].DiagramBuilder
    primitives = drake["systems.primitives"]
    TrajectorySource, VectorLogSink, ZeroOrderHold = (
        primitives.TrajectorySource,
        primitives.VectorLogSink,
        primitives.ZeroOrderHold,
    )
    PiecewisePolynomial = drake["trajectories"].PiecewisePolynomial

    urdf, joints = _urdf(setup), _joint_names(setup)
    ref, ctrl = setup.reference, _pd(setup)
    true, nominal = setup.true_robot, setup.nominal
    n, T = len(joints), ref.period
    base = true.model.frames[1].name  # the URDF's root link

    def arm(payloads):
        plant = MultibodyPlant(0.0)  # continuous time
        (instance,) = Parser(plant).AddModels(urdf)
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(base))
        for i, p in enumerate(payloads):  # point masses welded at their frames
            point = SpatialInertia.MakeFromCentralInertia(p.mass, np.zeros(3), RotationalInertia(0.0, 0.0, 0.0))
            body = plant.AddRigidBody(f"payload{i}", instance, point)
            frame = plant.GetFrameByName(p.frame or true.payload_frame)
            plant.WeldFrames(frame, body.body_frame(), RigidTransform(np.asarray(p.offset, dtype=float)))
        for j in joints:
            plant.AddJointActuator(j, plant.GetJointByName(j))
        plant.mutable_gravity_field().set_gravity_vector(true.model.gravity.linear)
        plant.Finalize()
        return plant

    builder = DiagramBuilder()
    plant = builder.AddSystem(arm(true.payloads))
    model = arm(())
    model_context = model.CreateDefaultContext()
    for j, s in zip(
        joints, nominal.inertia_scale, strict=True
    ):  # the nominal inertia error: I_c -> s I_c, mass and CoM exact
        body = model.GetJointByName(j).child_body()
        M = body.CalcSpatialInertiaInBodyFrame(model_context)
        c = M.get_com()
        Ic = M.Shift(c).CalcRotationalInertia().CopyToFullMatrix3() * s
        I = RotationalInertia(Ic[0, 0], Ic[1, 1], Ic[2, 2], Ic[0, 1], Ic[0, 2], Ic[1, 2])
        body.SetSpatialInertiaInBodyFrame(model_context, SpatialInertia.MakeFromCentralInertia(M.get_mass(), c, I))
    pid = builder.AddSystem(
        InverseDynamicsController(model, ctrl.Kp, np.zeros(n), ctrl.Kv, True, model_context)  # ki = 0: a PD
    )
    hold = builder.AddSystem(ZeroOrderHold(T, n))
    x_d = PiecewisePolynomial.FirstOrderHold(ref.t, np.hstack((ref.q, ref.v)).T)
    desired = builder.AddSystem(TrajectorySource(x_d))
    accel = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold(ref.t, ref.a.T)))
    log = builder.AddSystem(VectorLogSink(2 * n, T))
    builder.Connect(plant.get_state_output_port(), pid.get_input_port_estimated_state())
    builder.Connect(desired.get_output_port(), pid.get_input_port_desired_state())
    builder.Connect(accel.get_output_port(), pid.get_input_port_desired_acceleration())
    builder.Connect(pid.get_output_port_control(), hold.get_input_port())
    builder.Connect(hold.get_output_port(), plant.get_actuation_input_port())
    builder.Connect(plant.get_state_output_port(), log.get_input_port())
    diagram = builder.Build()
    q0, v0, t_end = ref.q[0].copy(), ref.v[0].copy(), float(ref.t[-1])

    def run() -> np.ndarray:
        simulator = Simulator(diagram)  # the default integrator and accuracy
        context = simulator.get_mutable_context()
        plant_context = plant.GetMyMutableContextFromRoot(context)
        plant.SetPositions(plant_context, q0)
        plant.SetVelocities(plant_context, v0)
        simulator.Initialize()
        simulator.AdvanceTo(t_end)
        return log.FindLog(context).data().T[:, :n].copy()

    return run


def rtb_pd_loop(setup: Setup) -> Callable[[], np.ndarray]:
    """The PD loop of ``setup`` on Robotics Toolbox robots; returns ``run() -> q (N + 1, n)`` [rad]."""
    import roboticstoolbox as rtb
    from roboticstoolbox.models.URDF.URDFRobot import URDF_file

    urdf = _urdf(setup)
    ref, ctrl, true = setup.reference, _pd(setup), setup.true_robot

    def arm():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            links, name, _ = URDF_file(urdf)
            robot = rtb.Robot(links, name=name)
        robot.gravity = true.model.gravity.linear.copy()
        return robot, [link for link in robot.links if link.isjoint]

    plant, plant_links = arm()
    model, model_links = arm()
    for link, s in zip(model_links, setup.nominal.inertia_scale, strict=True):  # I about the CoM, in the link frame
        link.I = s * np.asarray(link.I)
    last = plant_links[-1]
    zero = np.zeros(plant.n)
    for p in true.payloads:  # a point mass at the payload frame, merged into the last link (parallel axes)
        frame = p.frame or true.payload_frame
        at = (plant.fkine(zero, end=last.name).inv() * plant.fkine(zero, end=frame)).t + np.asarray(p.offset, float)
        m0, r0, I0 = last.m, np.asarray(last.r, dtype=float), np.asarray(last.I, dtype=float)
        m = m0 + p.mass
        c = (m0 * r0 + p.mass * at) / m
        d0, d1 = r0 - c, at - c
        last.m, last.r = m, c
        last.I = I0 + m0 * (d0 @ d0 * np.eye(3) - np.outer(d0, d0)) + p.mass * (d1 @ d1 * np.eye(3) - np.outer(d1, d1))
    Kp, Kv, lim = ctrl.Kp, ctrl.Kv, setup.plant.torque_limit
    h = ref.period
    h2, h6 = h / 2.0, h / 6.0

    def run() -> np.ndarray:
        q, v = ref.q[0].copy(), ref.v[0].copy()
        out = np.empty((ref.steps + 1, len(q)))
        out[0] = q
        for k in range(ref.steps):
            tau = model.rne(q, v, ref.a[k] + Kv * (ref.v[k] - v) + Kp * (ref.q[k] - q))  # computed torque
            tau = np.clip(tau, -lim, lim)
            # RK4 over the period with tau held
            a1 = plant.accel(q, v, tau)
            v2 = v + h2 * a1
            a2 = plant.accel(q + h2 * v, v2, tau)
            v3 = v + h2 * a2
            a3 = plant.accel(q + h2 * v2, v3, tau)
            v4 = v + h * a3
            a4 = plant.accel(q + h * v3, v4, tau)
            q = q + h6 * (v + 2.0 * v2 + 2.0 * v3 + v4)
            v = v + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            out[k + 1] = q
        return out

    return run


#: The loop builders by peer name.
LOOPS: dict[str, Callable[[Setup], Callable[[], np.ndarray]]] = {"drake": drake_pd_loop, "rtb": rtb_pd_loop}


def bench_peers(
    cfg: BenchConfig, robot: str = "puma3", payload: float = 2.3, *, log: Log = lambda s: None
) -> list[Timing]:
    """``peer/<peer>/pd/<robot>`` for every installed peer; ratio = pinadapt's time / the peer's.

    The peer and :func:`pinadapt.simulate` are timed in alternation, ``cfg.sims`` times each after a warm-up
    (once, without a warm-up, for the Robotics Toolbox, whose 1-s run takes tens of seconds); every run of the
    peer is checked: the note gives the largest difference between its maximum joint errors and pinadapt's, and
    says DIFFER above :data:`ERROR_TOLERANCE_DEG`.
    """
    setup = pd_setup(robot, payload, cfg.duration)
    ref = setup.reference
    ours = max_errors_deg(simulate(setup.controller, setup.plant, setup.reference).q, ref.q)
    out: list[Timing] = []
    for peer, make in LOOPS.items():
        name = f"peer/{peer}/pd/{robot}"
        why = peer_missing(peer)
        if why:
            log(f"  {name}: skipped, {why}")
            out.append(missing(name, why))
            continue
        log(f"  {name}")
        run = make(setup)
        reps = 1 if peer == "rtb" else max(1, cfg.sims)
        if reps > 1:
            run()  # warm-up
        theirs: list[float] = []
        mine: list[float] = []
        diff = 0.0
        for _ in range(reps):  # every timed run is also checked
            t0 = time.perf_counter()
            q = run()
            theirs.append(time.perf_counter() - t0)
            diff = max(diff, float(np.max(np.abs(max_errors_deg(q, ref.q) - ours))))
            t0 = time.perf_counter()
            simulate(setup.controller, setup.plant, setup.reference)
            mine.append(time.perf_counter() - t0)
        ours_us = float(np.median(mine)) * 1e6
        note = (
            f"pinadapt.simulate {ours_us / 1e3:.1f} ms / peer; max errors "
            + ("equal" if diff <= ERROR_TOLERANCE_DEG else "DIFFER")
            + f" (largest difference {diff:.1e} deg)"
        )
        t = summarize(name, theirs, n=setup.nominal.nv, note=note)
        out.append(replace(t, ratio=ours_us / t.median_us) if t.median_us else t)
    return out


@entry("peers")
def bench_peers_entry(cfg: BenchConfig, log: Log) -> list[Timing]:
    """:func:`bench_peers` on the PUMA with 2.3 kg, when ``cfg.peers``."""
    if not cfg.peers:
        return []
    log("peers: drake, roboticstoolbox")
    return bench_peers(cfg, log=log)


__all__ = [
    "ERROR_TOLERANCE_DEG",
    "LOOPS",
    "PEERS",
    "bench_peers",
    "drake_pd_loop",
    "max_errors_deg",
    "pd_setup",
    "peer_missing",
    "rtb_pd_loop",
]
