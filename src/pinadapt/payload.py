"""A rigid payload on a robot's frame, and the frame lookup it needs.

:meth:`pinadapt.RobotModel.with_payload` merges a :class:`Payload`'s spatial inertia (:func:`payload_inertia`)
into the body of the joint that carries its frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .exceptions import UnknownNameError


@dataclass(frozen=True)
class Payload:
    """A rigid payload attached to a frame.

    Parameters
    ----------
    mass : float
        [kg], >= 0.
    frame : str
        Name of the frame it is attached to.
    offset : (3,) array
        Position of its centre of mass in that frame [m].
    inertia : (3, 3) array or None
        Rotational inertia about its centre of mass, in the frame's axes [kg m^2]; None for a point mass.
    """

    mass: float
    frame: str
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: np.ndarray | None = field(default=None, compare=False)


def frame_index(model: pin.Model, name: str) -> int:
    """Index of frame ``name``, the link's (BODY) frame when a link and a fixed joint share the name (z1's
    ``gripperStator``), where ``Model.getFrameId`` raises; the two sit at the same place."""
    ids = [i for i, f in enumerate(model.frames) if f.name == name]
    if not ids:
        raise UnknownNameError("frame", name, sorted({f.name for f in model.frames}))
    bodies = [i for i in ids if model.frames[i].type == pin.FrameType.BODY]
    return (bodies or ids)[0]


def payload_inertia(model: pin.Model, payload: Payload) -> tuple[int, pin.Inertia]:
    """The joint carrying ``payload`` and the payload's spatial inertia in that joint's frame."""
    f = model.frames[frame_index(model, payload.frame)]
    I_c = np.zeros((3, 3)) if payload.inertia is None else payload.inertia
    return f.parentJoint, f.placement.act(pin.Inertia(payload.mass, np.asarray(payload.offset), I_c))


__all__ = ["Payload", "frame_index", "payload_inertia"]
