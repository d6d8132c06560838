"""Loading a robot: a name or a URDF file, checked, then built into Pinocchio's model.

A URDF is read once and parsed once (:func:`pinadapt.urdf_safety.parse_urdf`: no DTD or entity, no xacro, meshes
only in the allowed folders), its tree, names and numbers checked (:func:`~pinadapt.urdf_safety.check_structure`)
and its size held against the memory budget (:func:`pinadapt.budget.check_model`), all before Pinocchio reads the
file. What urdfdom still prints on file descriptor 2 while Pinocchio parses is captured: a parse that fails
ends in one :class:`~pinadapt.exceptions.ModelError` quoting urdfdom's first line, never in its lines on the
terminal. :class:`~pinadapt.model.RobotModel` is built from what this module returns.
"""

from __future__ import annotations

import contextlib
import os
import sys
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from . import budget
from . import validation as val
from .exceptions import ModelError, UnknownNameError
from .urdf_safety import UrdfStructure, check_structure, parse_urdf

#: The repository's robots folder (the PUMA URDF); also shipped inside the package for installed use.
_ROBOTS_DIRS = (
    Path(__file__).resolve().parent / "robots",
    Path(__file__).resolve().parents[2] / "robots",
)

#: example-robot-data arms pinadapt knows, with the joints it locks (fingers, grippers) and a default payload frame.
ERD_ARMS: dict[str, dict] = {
    # example-robot-data 5.0 maps load("ur3") to the UR5's URDF: pinadapt uses its UR3 loader class directly.
    "ur3": {"lock": [], "payload_frame": "tool0", "loader": "UR3Loader"},
    "ur5": {"lock": [], "payload_frame": "tool0"},
    "ur10": {"lock": [], "payload_frame": "tool0"},
    "panda": {"lock": ["panda_finger_joint1", "panda_finger_joint2"], "payload_frame": "panda_hand_tcp"},
    "z1": {"lock": ["jointGripper"], "payload_frame": "gripperStator"},
    "kinova": {"lock": [], "payload_frame": "j2s6s200_end_effector"},
    "xarm7": {"lock": [], "payload_frame": "link_eef"},
    "talos_arm": {"lock": ["gripper_left_joint"], "payload_frame": "gripper_left_base_link"},
}


def puma3_urdf_path() -> Path:
    """Path of ``puma3.urdf`` (the repository's ``robots/`` or the copy installed with the package)."""
    for d in _ROBOTS_DIRS:
        p = d / "puma3.urdf"
        if p.is_file():
            return p
    raise ModelError("puma3.urdf not found in " + ", ".join(str(d) for d in _ROBOTS_DIRS))


def available_robots() -> dict[str, str]:
    """The robot names :func:`load_robot` accepts.

    Returns
    -------
    dict of str to str
        Each name (``puma3`` and the example-robot-data arms of :data:`ERD_ARMS`) with a one-line description
        (which joints are locked at their neutral position).
    """
    out = {"puma3": "the 3-joint PUMA of Lee & Chung (1982) (robots/puma3.urdf)"}
    for name, spec in ERD_ARMS.items():
        locked = f", locks {', '.join(spec['lock'])}" if spec["lock"] else ""
        out[name] = f"example-robot-data '{name}'{locked}"
    return out


@contextlib.contextmanager
def captured_fd2() -> Iterator[list[str]]:
    """Send what is written to file descriptor 2 (C++ libraries' stderr) to a temporary file for the block.

    Yields a list that holds the captured text once the block ends. ``capsys`` cannot see fd 2; this can.
    """
    box: list[str] = []
    try:
        sys.stderr.flush()
    except (AttributeError, ValueError):
        pass
    saved = os.dup(2)
    with _scratch_file() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield box
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            box.append(tmp.read().decode("utf-8", "replace"))


def _scratch_file():
    """An anonymous read-write binary file: in memory where the system has ``memfd_create`` (Linux), else a
    temporary file (``tempfile``, whose import costs a run's start-up some 10 ms of CPU, is loaded only then)."""
    if hasattr(os, "memfd_create"):
        try:
            return open(os.memfd_create("pinadapt-fd2"), "w+b")
        except OSError:  # a sandbox that forbids it
            pass
    import tempfile

    return tempfile.TemporaryFile()


def _first_line(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return lines[0] if lines else ""


def read_urdf(path: Path) -> str:
    """The text of a URDF file, or a :class:`ModelError` naming why it cannot be read."""
    if not path.is_file():
        raise ModelError(f"URDF file {str(path)!r} does not exist or is not a file", path=str(path))
    try:
        return path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelError(f"URDF file {str(path)!r} cannot be read: {exc}", path=str(path)) from exc


def urdf_model(
    path: Path,
    *,
    package_dirs: Sequence[str | Path] | None = None,
    gravity: float | None = None,
    lock_joints: Sequence[str] = (),
) -> tuple[pin.Model, pin.GeometryModel | None, list[str], UrdfStructure]:
    """Check a URDF file and build its Pinocchio model: (model, visual model or None, package folders, structure).

    Joints coupled by ``<mimic>`` are locked at their neutral value, with a warning (Pinocchio's ABA cannot
    simulate them); a URDF left without a moving joint is refused.
    """
    text = read_urdf(path)
    root, _ = parse_urdf(text, path, package_dirs)  # no DTD/entities, no xacro, meshes only in the allowed folders
    structure = check_structure(root, path)
    if not structure.movable:
        raise ModelError(f"URDF file {str(path)!r} has no moving joint", path=str(path))
    budget.check_model(structure.dofs, f"URDF file {str(path)!r}")
    with captured_fd2() as said:
        try:
            model = pin.buildModelFromUrdf(str(path))
            error = None
        except Exception as exc:  # Pinocchio raises ValueError/RuntimeError with the parser's message
            error = exc
    if error is not None:
        detail = _first_line(said[0]) or str(error)
        raise ModelError(f"URDF file {str(path)!r} is malformed: {detail}", path=str(path)) from error
    if said[0].strip():
        warnings.warn(f"URDF file {str(path)!r}: urdfdom says: {_first_line(said[0])}", stacklevel=3)
    dirs = [str(p) for p in package_dirs] if package_dirs else [str(path.parent)]
    visual = None
    with captured_fd2():  # meshes not found: dynamics still work, the viewers fall back to frames
        try:
            visual = pin.buildGeomFromUrdf(model, str(path), pin.GeometryType.VISUAL, package_dirs=dirs)
        except Exception:
            visual = None
    lock = list(lock_joints)
    coupled = [j for j in structure.mimic if j not in lock and model.existJointName(j)]
    if coupled:
        # Pinocchio parses a <mimic> joint as an independent actuated joint (mimic=False) and its ABA refuses
        # JointModelMimic (mimic=True): lock the coupled joints and the joints they follow (a gripper).
        if set(coupled) | set(lock) >= set(structure.movable):
            raise ModelError(
                f"URDF file {str(path)!r}: every moving joint ({', '.join(structure.movable)}) is coupled by "
                "<mimic> or locked; pinadapt cannot simulate coupled joints and nothing would be left to control",
                path=str(path),
            )
        warnings.warn(
            f"URDF file {str(path)!r}: joints {', '.join(coupled)} are coupled by <mimic>; pinadapt cannot "
            "simulate coupled joints and locks them at their neutral value",
            stacklevel=3,
        )
        lock += coupled
    if lock:
        model, visual = lock_joints_at_neutral(model, visual, lock)
    if gravity is not None:
        model.gravity.linear = np.array([0.0, 0.0, -val.positive("gravity", gravity)])
    return model, visual, dirs, structure


def example_robot_data_model(name: str) -> tuple[pin.Model, pin.GeometryModel | None, str]:
    """One of example-robot-data's arms (see :data:`ERD_ARMS`), fingers and grippers locked: (model, visual,
    its default payload frame)."""
    if name not in ERD_ARMS:
        raise UnknownNameError("robot", name, available_robots())
    import example_robot_data

    spec = ERD_ARMS[name]
    if "loader" in spec:
        from example_robot_data import robots_loader

        robot = getattr(robots_loader, spec["loader"])(verbose=False).robot
    else:
        robot = example_robot_data.load(name)
    model, visual = robot.model, robot.visual_model
    budget.check_model(model.nv, f"robot {name!r}")
    if spec["lock"]:
        model, visual = lock_joints_at_neutral(model, visual, spec["lock"])
    return model, visual, spec["payload_frame"]


def lock_joints_at_neutral(model: pin.Model, visual: pin.GeometryModel | None, joints: Sequence[str]):
    """Reduce a model by fixing ``joints`` at their neutral configuration: (model, visual model or None)."""
    ids = []
    for name in joints:
        if not model.existJointName(name):
            raise UnknownNameError("joint to lock", name, [model.names[j] for j in range(1, model.njoints)])
        ids.append(model.getJointId(name))
    q0 = pin.neutral(model)
    if visual is not None:
        reduced, (vis,) = pin.buildReducedModel(model, [visual], ids, q0)
        return reduced, vis
    return pin.buildReducedModel(model, ids, q0), None


def check_robot_source(robot: str, where: str) -> str:
    """``robot`` if it may be loaded when a file (a saved run) names it: a robot name or a ``.urdf`` path.

    A saved run's settings come from anywhere; a path that is not a URDF (``/etc/passwd``) is never read.

    Raises
    ------
    ModelError
    """
    if not isinstance(robot, str) or (("/" in robot or Path(robot).suffix) and not robot.endswith(".urdf")):
        raise ModelError(
            f"{where}: its settings name the robot {robot!r}, neither a known robot nor a .urdf file; pinadapt does "
            "not read it"
        )
    return robot


def load_robot(
    robot: str | Path,
    *,
    package_dirs: Sequence[str | Path] | None = None,
    payload_frame: str | None = None,
):
    """Load a robot by name (``puma3`` or an example-robot-data arm) or from a URDF path.

    Parameters
    ----------
    robot : str or Path
        A name of :func:`available_robots` or the path of a ``.urdf`` file.
    package_dirs : sequence of str or Path, optional
        Folders where the URDF's ``package://`` meshes are looked up (URDF files only).
    payload_frame : str, optional
        The frame an unknown payload is attached to by default (default: ``tool`` for the PUMA, the chain's
        last frame otherwise); it must exist in the model.

    Returns
    -------
    RobotModel
        The model with its data, joint limits [rad, m] and effort limits [N m].

    Raises
    ------
    UnknownNameError
        For a name that is neither a known robot nor an existing ``.urdf`` file; lists the valid names.
    ModelError
        For a missing or malformed URDF, or one without usable inertias.
    BudgetError
        For a model whose Pinocchio data would not fit the memory budget.
    """
    from .model import RobotModel

    name = str(robot)
    if name == "puma3":
        m = RobotModel.puma3()
        if payload_frame:
            m._frame_id(payload_frame)  # raises with the valid frames
            m.payload_frame = payload_frame
        return m
    if name in ERD_ARMS:
        return RobotModel.from_example_robot_data(name, payload_frame=payload_frame)
    if name.endswith(".urdf") or Path(name).suffix or "/" in name:
        return RobotModel.from_urdf(name, package_dirs=package_dirs, payload_frame=payload_frame)
    raise UnknownNameError("robot", name, available_robots())


__all__ = [
    "ERD_ARMS",
    "available_robots",
    "captured_fd2",
    "check_robot_source",
    "example_robot_data_model",
    "load_robot",
    "lock_joints_at_neutral",
    "puma3_urdf_path",
    "read_urdf",
    "urdf_model",
]
