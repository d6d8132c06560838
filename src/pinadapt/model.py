"""The robot model: a URDF or an example-robot-data arm in Pinocchio, its dynamics and their linearization.

Everything dynamic in pinadapt goes through :class:`RobotModel`: RNEA for the nominal torques, ABA for the
simulated plant, ``computeABADerivatives`` for the analytic perturbation model of the paper's Eq. (5) and its
discretization (:mod:`pinadapt.linearization`: Euler as the paper's Eq. (6) or an exact zero-order hold).

States live in the tangent space: a state deviation is ``dx = [pin.difference(q_ref, q); v - v_ref]`` of size
2 nv, so arms with continuous joints (nq != nv) work the same way as the PUMA.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from . import puma_params
from . import validation as val
from .exceptions import InvalidParameterError, ModelError, UnknownNameError
from .payload import Payload, frame_index, payload_inertia


class RobotModel:
    """A fixed-base arm: a ``pin.Model`` with its data, limits and the operations pinadapt needs.

    Build one with :func:`load_robot`, :meth:`from_urdf` or :meth:`from_example_robot_data`. Derived models
    (:meth:`with_payload`, :meth:`with_inertia_scale`) are new objects; the original is never changed.

    Parameters
    ----------
    model : pin.Model
        The kinematic tree with its inertias (SI: kg, m, kg m^2); kept, not copied.
    name : str
        The robot's label in settings and tables.
    visual_model : pin.GeometryModel, optional
        The meshes, for viewers.
    urdf_path : Path, optional
        The URDF the model was read from.
    package_dirs : sequence of str
        Folders where that URDF's ``package://`` meshes were resolved.
    payload_frame : str, optional
        Where an unknown payload goes by default (default: the chain's last frame); it must exist.
    table_radii : sequence of float, optional
        Per-joint lengths [m] turning joint errors [rad] into distances [mm] (default 1 m each).
    check : bool
        Refuse (``ModelError``) a model whose moving links have no positive mass or no positive definite
        inertia tensor.

    Attributes
    ----------
    model, name, visual_model, urdf_path, payload_frame
        As given (``payload_frame`` resolved: ``tool`` for the PUMA, the chain's end otherwise).
    data : pin.Data
        Pinocchio's work space for ``model`` (overwritten by every dynamics call).
    table_radii : (nv,) ndarray
        Lengths [m] of the error-to-distance conversion (the paper's Table 1 radii for the PUMA).
    payloads : tuple of Payload
        The payloads carried (empty for a nominal model).
    inertia_scale : (njoints - 1,) ndarray
        The factors applied to each link's rotational inertia (ones for the URDF's own).
    """

    def __init__(
        self,
        model: pin.Model,
        *,
        name: str,
        visual_model: pin.GeometryModel | None = None,
        urdf_path: Path | None = None,
        package_dirs: Sequence[str] = (),
        payload_frame: str | None = None,
        table_radii: Sequence[float] | None = None,
        check: bool = True,
    ):
        self.model = model
        self.data = model.createData()
        self.name = name
        self.visual_model = visual_model
        self.urdf_path = urdf_path
        self.package_dirs = tuple(str(p) for p in package_dirs)
        self.payload_frame = payload_frame if payload_frame is not None else self._last_frame()
        if not self.model.existFrame(self.payload_frame):
            raise UnknownNameError("frame", self.payload_frame, self.frame_names)
        self.table_radii = np.asarray(table_radii if table_radii is not None else np.ones(model.nv), dtype=float)
        self.payloads: tuple[Payload, ...] = ()
        self.inertia_scale = np.ones(model.njoints - 1)
        if check:
            self._check_inertias()

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_urdf(
        cls,
        path: str | Path,
        *,
        package_dirs: Sequence[str | Path] | None = None,
        name: str | None = None,
        payload_frame: str | None = None,
        gravity: float | None = None,
        lock_joints: Sequence[str] = (),
    ) -> RobotModel:
        """Load a URDF file.

        Parameters
        ----------
        path : str or Path
            The ``.urdf`` file.
        package_dirs : sequence of str or Path, optional
            Folders where ``package://`` mesh paths are resolved (default: the URDF's folder).
        name : str, optional
            The robot's label (default: the file's stem).
        payload_frame : str, optional
            Default frame of an unknown payload (default: the last frame of the chain).
        gravity : float, optional
            Magnitude [m/s^2] of gravity along -z (default Pinocchio's 9.81).
        lock_joints : sequence of str
            Joints fixed at their neutral value (fingers, grippers).

        Returns
        -------
        RobotModel
        """
        from .loading import urdf_model

        path = Path(path)
        model, visual, dirs, _ = urdf_model(path, package_dirs=package_dirs, gravity=gravity, lock_joints=lock_joints)
        return cls(
            model,
            name=name or path.stem,
            visual_model=visual,
            urdf_path=path,
            package_dirs=dirs,
            payload_frame=payload_frame,
        )

    @classmethod
    def from_example_robot_data(cls, name: str, *, payload_frame: str | None = None) -> RobotModel:
        """Load one of example-robot-data's arms (see :data:`ERD_ARMS`), fingers and grippers locked."""
        from .loading import example_robot_data_model

        model, visual, default_frame = example_robot_data_model(name)
        frame = payload_frame  # a frame the user names must exist (RobotModel raises with the valid ones)
        if frame is None:
            frame = default_frame if model.existFrame(default_frame) else None
        return cls(model, name=name, visual_model=visual, payload_frame=frame)

    @classmethod
    def puma3(cls) -> RobotModel:
        """The paper's 3-joint PUMA from ``robots/puma3.urdf`` with the paper's g = 9.8062 m/s^2."""
        from .loading import puma3_urdf_path

        m = cls.from_urdf(puma3_urdf_path(), name="puma3", payload_frame="tool", gravity=puma_params.GRAVITY)
        m.table_radii = np.array(puma_params.TABLE1_RADII)
        return m

    def copy(self) -> RobotModel:
        """A deep copy (own ``pin.Model`` and ``pin.Data``)."""
        new = RobotModel.__new__(RobotModel)
        new.__dict__.update(self.__dict__)
        for key in ("_frame_ids", "_frame_kinematics"):  # looked up in this model, not necessarily the copy's
            new.__dict__.pop(key, None)
        new.model = pin.Model(self.model)
        new.data = new.model.createData()
        new.table_radii = self.table_radii.copy()
        new.inertia_scale = self.inertia_scale.copy()
        return new

    # ------------------------------------------------------------------ derived models
    def with_payload(
        self,
        mass: float,
        frame: str | None = None,
        offset: Sequence[float] = (0.0, 0.0, 0.0),
        inertia: np.ndarray | None = None,
    ) -> RobotModel:
        """A new model carrying a rigid payload.

        Parameters
        ----------
        mass : float
            Its mass [kg], >= 0 (0 returns a plain copy that records the payload).
        frame : str, optional
            The frame it is attached to (default :attr:`payload_frame`); a frame on a moving link.
        offset : sequence of 3 floats
            Its centre of mass in that frame [m].
        inertia : (3, 3) ndarray, optional
            Its rotational inertia about its centre of mass in the frame's axes [kg m^2] (default: a point mass).

        Returns
        -------
        RobotModel
            A new model; this one is unchanged.
        """
        mass = val.scalar("payload mass", mass, low=0.0)
        frame = frame or self.payload_frame
        if not self.model.existFrame(frame):
            raise UnknownNameError("payload frame", frame, self.frame_names)
        if self.model.frames[frame_index(self.model, frame)].parentJoint == 0:
            # its inertia would be added to the universe's, which no dynamics read: the payload would vanish
            raise InvalidParameterError(
                "payload frame", frame, "is fixed to the base (no moving joint carries it): name a moving link's frame"
            )
        x, y, z = val.vector("payload offset", offset, 3)
        I_c = np.zeros((3, 3)) if inertia is None else val.matrix("payload inertia", inertia, (3, 3))
        problem = val.inertia_problem(I_c)
        if problem:
            raise InvalidParameterError("payload inertia", inertia, problem)
        new = self.copy()
        new.payloads = self.payloads + (Payload(mass, frame, (x, y, z), I_c),)
        if mass == 0.0:
            return new
        joint, body = payload_inertia(new.model, new.payloads[-1])
        new.model.inertias[joint] = new.model.inertias[joint] + body
        new.data = new.model.createData()
        return new

    def with_inertia_scale(self, scales: Sequence[float] | float) -> RobotModel:
        """A new model with each link's rotational inertia about its centre of mass scaled.

        This is the paper's "10% error in the inertia tensor": masses and centres of mass stay exact, the
        inertia tensor of link i about its centre of mass becomes ``scales[i] * I_i``.

        Parameters
        ----------
        scales : sequence of float or float
            One factor per moving joint's body (``njoints - 1`` values), each > 0, or one for all.

        Returns
        -------
        RobotModel
            A new model (payloads kept as they are); this one is unchanged.
        """
        nb = self.model.njoints - 1
        s = val.vector("inertia scale", np.full(nb, scales, dtype=float) if np.ndim(scales) == 0 else scales)
        if s.shape[0] != nb:
            raise InvalidParameterError(
                "inertia scale", scales, f"expected {nb} values (one per link of {self.name}), got {s.shape[0]}"
            )
        if np.any(s <= 0):
            raise InvalidParameterError("inertia scale", scales, "every factor must be > 0")
        new = self.copy()
        # Payloads are merged into their joint's body: take them out, scale the link alone, put them back.
        loads: dict[int, pin.Inertia] = {}
        for p in self.payloads:
            joint, body = payload_inertia(self.model, p)
            loads[joint] = loads[joint] + body if joint in loads else body
        for j in range(1, self.model.njoints):
            Y = self.model.inertias[j] - loads[j] if j in loads else self.model.inertias[j]
            Y = pin.Inertia(Y.mass, Y.lever, s[j - 1] * Y.inertia)
            new.model.inertias[j] = Y + loads[j] if j in loads else Y
        new.inertia_scale = self.inertia_scale * s
        new.data = new.model.createData()
        return new

    # ------------------------------------------------------------------ description
    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def n(self) -> int:
        """Number of degrees of freedom (the paper's n = nv)."""
        return self.model.nv

    @property
    def joint_names(self) -> list[str]:
        return [self.model.names[j] for j in range(1, self.model.njoints)]

    @property
    def frame_names(self) -> list[str]:
        return [f.name for f in self.model.frames]

    @property
    def dof_units(self) -> list[str]:
        """Unit of each velocity coordinate's position: ``"rad"`` (revolute, continuous) or ``"m"`` (prismatic)."""
        out: list[str] = []
        for jm in self.model.joints[1:]:
            short = jm.shortname()
            prismatic = short.startswith("JointModelPrismatic") or short in (
                "JointModelPX",
                "JointModelPY",
                "JointModelPZ",
            )
            out += ["m" if prismatic else "rad"] * jm.nv
        return out

    @property
    def effort_limit(self) -> np.ndarray:
        """(nv,) [N m]; joints without a positive limit in the URDF get inf."""
        e = np.array(self.model.effortLimit, dtype=float)
        e[~(e > 0)] = np.inf
        return e

    @property
    def lower_limit(self) -> np.ndarray:
        return np.array(self.model.lowerPositionLimit, dtype=float)

    @property
    def upper_limit(self) -> np.ndarray:
        return np.array(self.model.upperPositionLimit, dtype=float)

    def neutral(self) -> np.ndarray:
        return pin.neutral(self.model)

    def __repr__(self) -> str:
        return f"RobotModel({self.name!r}, nq={self.nq}, nv={self.nv}, payload_frame={self.payload_frame!r})"

    # ------------------------------------------------------------------ configuration space
    def integrate(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """q (+) dq on the configuration manifold."""
        return pin.integrate(self.model, q, dq)

    def difference(self, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        """q1 (-) q0 in the tangent space (nv,).

        Continuous joints, q = (cos, sin): ``atan2(c0 s1 - s0 c1, c0 c1 + s0 s1)``, exact to rounding; Pinocchio
        4.1's ``pin.difference`` is off by up to 5e-9 rad there for small angles, which high-gain controllers
        amplify.
        """
        d = pin.difference(self.model, q0, q1)
        for iq, iv in self._continuous:
            c0, s0, c1, s1 = q0[iq], q0[iq + 1], q1[iq], q1[iq + 1]
            d[iv] = math.atan2(c0 * s1 - s0 * c1, c0 * c1 + s0 * s1)
        return d

    @property
    def _continuous(self) -> list[tuple[int, int]]:
        """(idx_q, idx_v) of the continuous joints (nq = 2, nv = 1), cached."""
        if getattr(self, "_continuous_idx", None) is None:
            self._continuous_idx = [(jm.idx_q, jm.idx_v) for jm in self.model.joints[1:] if (jm.nq, jm.nv) == (2, 1)]
        return self._continuous_idx

    def from_angles(self, theta: np.ndarray) -> np.ndarray:
        """A configuration q (nq,) from joint angles theta (nv,) (the identity for revolute-only arms)."""
        return pin.integrate(self.model, self.neutral(), np.asarray(theta, dtype=float))

    def to_angles(self, q: np.ndarray) -> np.ndarray:
        """Joint angles (nv,) of a configuration q (nq,) (continuous joints exactly, see :meth:`difference`)."""
        return self.difference(self.neutral(), q)

    # ------------------------------------------------------------------ dynamics
    def rnea(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Inverse dynamics tau = M(q) a + h(q, v) [N m] (Newton-Euler), a copy."""
        return pin.rnea(self.model, self.data, q, v, a).copy()

    def rnea_many(self, qs: np.ndarray, vs: np.ndarray, accs: np.ndarray) -> np.ndarray:
        """:meth:`rnea` at K points at once: (K, nv) [N m] from qs (K, nq), vs (K, nv), accs (K, nv).

        One call of Pinocchio's ``rneaInParallel`` on one thread (its C++ loop calls the same ``rnea`` per
        point, so each row has the bits of :meth:`rnea` there; ``tests/test_model.py`` checks it), on a
        ``ModelPool`` copied from the model at each call (so that it follows any change of the model). Pinocchio's
        call sets the calling thread's OpenMP thread count (``omp_set_num_threads``) to 1; nothing else in pinadapt
        runs on OpenMP (its BLAS libraries use their own threads).
        """
        qs, vs, accs = (np.asarray(x, dtype=float) for x in (qs, vs, accs))
        K, nv = len(qs), self.model.nv
        if qs.shape != (K, self.model.nq) or vs.shape != (K, nv) or accs.shape != (K, nv):
            raise ValueError(f"qs, vs, accs must be (K, {self.model.nq}), (K, {nv}), (K, {nv})")
        out = np.empty((K, nv))
        if K:  # the transposes are the column-major (n, K) blocks Pinocchio reads and writes, no copies
            pin.rneaInParallel(1, pin.ModelPool(self.model, 1), qs.T, vs.T, accs.T, out.T)
        return out

    def aba(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Forward dynamics a = M(q)^-1 (tau - h(q, v)) [rad/s^2] (articulated body algorithm), a copy."""
        return pin.aba(self.model, self.data, q, v, tau).copy()

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """The paper's D(q): joint-space inertia matrix (nv, nv), symmetric, a new array.

        Pinocchio's C++ CRBA fills the upper triangle; its Python ``crba`` returns a copy with the lower triangle
        mirrored from the upper one (``tests/test_model.py`` checks it).
        """
        return pin.crba(self.model, self.data, q)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """The paper's G(q) [N m]."""
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def nonlinear_effects(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """h(q, v) = H(q, v) + G(q): Coriolis, centrifugal and gravity torques [N m]."""
        return pin.nonLinearEffects(self.model, self.data, q, v).copy()

    def frame_position(self, q: np.ndarray, frame: str | None = None) -> np.ndarray:
        """World position (3,) [m] of a frame (default: the payload frame)."""
        return self.frame_positions(np.asarray(q)[None], frame)[0]

    def frame_positions(self, qs: np.ndarray, frame: str | None = None) -> np.ndarray:
        """World positions (K, 3) [m] of a frame (default: the payload frame) at the K configurations ``qs``.

        All K at once for a chain of revolute, continuous and prismatic joints (:mod:`pinadapt.kinematics`; equal to
        Pinocchio's ``forwardKinematics`` and ``updateFramePlacement`` to rounding), Pinocchio per sample otherwise.
        """
        from .kinematics import FrameKinematics

        fid = self._frame_id(frame or self.payload_frame)
        chains = self.__dict__.setdefault("_frame_kinematics", {})  # the model's joints and frames never change
        if fid not in chains:
            chains[fid] = FrameKinematics(self.model, fid)
        return chains[fid].positions(qs, self.data)

    # ------------------------------------------------------------------ linearization
    def linearize(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Continuous-time perturbation model about (q, v, tau): the paper's Eq. (5).

        ``d/dt dx = A_c dx + B_c du`` with ``dx = [dq; dv]`` in the tangent space and

        ``A_c = [[0, I], [d(aba)/dq, d(aba)/dv]]``, ``B_c = [[0], [M(q)^-1]]``.

        Returns
        -------
        A_c : (2 nv, 2 nv)
        B_c : (2 nv, nv)
        """
        A_c, B_c = self.linearize_many(np.asarray(q)[None], np.asarray(v)[None], np.asarray(tau)[None])
        return A_c[0], B_c[0]

    def linearize_many(self, qs: np.ndarray, vs: np.ndarray, taus: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`linearize` at K points at once: A_c (K, 2 nv, 2 nv), B_c (K, 2 nv, nv)."""
        from .linearization import linearize_many  # imported by the runs that linearize (not a PD run)

        return linearize_many(self.model, self.data, qs, vs, taus)

    def linearize_discrete(
        self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, period: float, method: str = "zoh"
    ) -> tuple[np.ndarray, np.ndarray]:
        """Discrete-time perturbation model ``dx(k+1) = A dx(k) + B du(k)`` over one period T [s]."""
        from .linearization import discretize

        return discretize(*self.linearize(q, v, tau), period, method)

    # ------------------------------------------------------------------ helpers
    def _frame_id(self, frame: str) -> int:
        ids = self.__dict__.setdefault("_frame_ids", {})  # the model's frames never change: look each up once
        if frame not in ids:
            if not self.model.existFrame(frame):
                raise UnknownNameError("frame", frame, self.frame_names)
            ids[frame] = frame_index(self.model, frame)
        return ids[frame]

    def _last_frame(self) -> str:
        last = self.model.njoints - 1
        names = [f.name for f in self.model.frames if f.parentJoint == last]
        return names[-1] if names else self.model.names[last]

    def body_name(self, joint_id: int) -> str:
        """Name of the link carried by joint ``joint_id``."""
        for f in self.model.frames:
            if f.parentJoint == joint_id and f.type == pin.FrameType.BODY:
                return f.name
        return self.model.names[joint_id]

    def _check_inertias(self) -> None:
        """Refuse a model whose moving links have no usable inertia (the dynamics would be meaningless)."""
        for j in range(1, self.model.njoints):
            Y = self.model.inertias[j]
            I_c = np.asarray(Y.inertia)
            eig = np.linalg.eigvalsh(0.5 * (I_c + I_c.T))
            if not (Y.mass > 0.0 and math.isfinite(Y.mass)):
                raise ModelError(
                    f"link {self.body_name(j)!r} (moved by joint {self.model.names[j]!r}) has no usable mass "
                    f"({Y.mass:g} kg): give it an <inertial> with mass > 0",
                    link=self.body_name(j),
                )
            if eig.min() < -1e-12 * max(1.0, eig.max()) or eig.max() <= 0.0 or not np.all(np.isfinite(eig)):
                raise ModelError(
                    f"link {self.body_name(j)!r} (moved by joint {self.model.names[j]!r}) has no usable "
                    f"inertia tensor (eigenvalues {np.round(eig, 12).tolist()} kg m^2)",
                    link=self.body_name(j),
                )


# Loading lives in .loading, the perturbation model in .linearization, payloads in .payload; their names below
# stay importable from here.
from .loading import ERD_ARMS, available_robots, load_robot, puma3_urdf_path  # noqa: E402


def __getattr__(name: str):
    # DISCRETIZATIONS and discretize from .linearization, imported on first use (a PD run never needs them)
    if name in ("DISCRETIZATIONS", "discretize"):
        from . import linearization

        return getattr(linearization, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "ERD_ARMS",
    "Payload",
    "RobotModel",
    "available_robots",
    "frame_index",
    "load_robot",
    "puma3_urdf_path",
]
