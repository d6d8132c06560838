"""Forward kinematics of one frame at many configurations at once: the world position of a frame of a serial arm.

The placement of joint i in the world is ``oMi = oM(parent) * jointPlacements[i] * M_i(q_i)`` (Pinocchio's
``forwardKinematics``) and a frame's is ``oMf = oM(parentJoint) * frame.placement`` (``updateFramePlacement``). For
the joints of the frame's supporting chain whose motion ``M_i(q_i)`` is a rotation about a fixed axis or a
translation along one, this module composes the chain for all K configurations together, in stacked 3 x 3 algebra:

- revolute about x, y, z or any unit axis ``a`` (``JointModelRX/RY/RZ``, ``JointModelRevoluteUnaligned``):
  ``R(theta) = cos(theta) I + sin(theta) [a]x + (1 - cos(theta)) a a'`` (Rodrigues), no translation;
- continuous (revolute unbounded, ``JointModelRUBX/RUBY/RUBZ``, ``JointModelRevoluteUnboundedUnaligned``): the
  same rotation with ``(cos, sin)`` read from the configuration's two entries as they are, as Pinocchio does;
- prismatic along x, y, z or any unit axis (``JointModelPX/PY/PZ``, ``JointModelPrismaticUnaligned``): the
  translation ``d a``, no rotation;
- fixed joints: Pinocchio folds them into the next joint's placement and into the frame's (``FIXED_JOINT``
  frames), so they are constant placements here too.

A chain with any other joint (spherical, free-flyer, planar, helical, mimic, composite, ...) is computed by the
per-sample loop of ``forwardKinematics`` and ``updateFramePlacement``. Both give the same positions to rounding:
``tests/test_kinematics.py`` checks them against Pinocchio within 1e-12 m on the PUMA, the UR5, the Panda and
random chains. With K = 1001 samples the stacked form is a few dozen numpy calls instead of 2 K Pinocchio calls.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

#: The axis-aligned joints by the last letter of their Pinocchio name: the unit axis and the rows (i, j) its
#: rotation mixes, i' = c v_i - s v_j and j' = s v_i + c v_j (about z: x, y; about x: y, z; about y: z, x).
_AXES = {"X": ((1.0, 0.0, 0.0), (1, 2)), "Y": ((0.0, 1.0, 0.0), (2, 0)), "Z": ((0.0, 0.0, 1.0), (0, 1))}

_REVOLUTE, _CONTINUOUS, _PRISMATIC = "revolute", "continuous", "prismatic"

#: Pinocchio's joints with one axis: (kind, name prefix of the aligned ones, name of the unaligned one, nq).
_KINDS = (
    (_CONTINUOUS, "JointModelRUB", "JointModelRevoluteUnboundedUnaligned", 2),
    (_REVOLUTE, "JointModelR", "JointModelRevoluteUnaligned", 1),
    (_PRISMATIC, "JointModelP", "JointModelPrismaticUnaligned", 1),
)


class _Joint:
    """One joint of a chain: its motion about or along ``axis`` and its placement in its parent joint's frame.

    (A plain class: a dataclass would compile its generated methods in every process that loads this module.)
    """

    __slots__ = ("axis", "iq", "kind", "rot", "rows", "trans")

    def __init__(self, kind: str, iq: int, axis: np.ndarray, rows: tuple[int, int] | None, rot, trans):
        self.kind = kind
        self.iq = iq  # its first entry in q
        self.axis = axis  # unit axis (3,)
        self.rows = rows  # the rows an axis-aligned rotation mixes (None: an unaligned axis)
        self.rot = rot  # jointPlacement's rotation (3, 3)
        self.trans = trans  # and translation (3, 1)


def _joint(model: pin.Model, j: int) -> _Joint | None:
    """Joint ``j`` of ``model`` if its motion is about or along one fixed axis; None for any other joint."""
    joint, placement = model.joints[j], model.jointPlacements[j]
    name = joint.shortname()
    for kind, prefix, unaligned, nq in _KINDS:
        if (joint.nq, joint.nv) != (nq, 1):
            continue
        if name.startswith(prefix) and name[len(prefix) :] in _AXES:
            axis, rows = _AXES[name[len(prefix) :]]
            a = np.array(axis)
        elif name == unaligned:  # the axis from the motion subspace S = [v; w] (not every binding exposes `axis`)
            jd = joint.createData()
            joint.calc(jd, pin.neutral(model))
            S = np.array(jd.S).ravel()
            a, rows = (S[:3] if kind == _PRISMATIC else S[3:]).copy(), None
            a = a / np.linalg.norm(a)
        else:
            continue
        trans = np.array(placement.translation)[:, None]
        return _Joint(kind, joint.idx_q, a, rows, np.array(placement.rotation), trans)
    return None


class FrameKinematics:
    """The world position of one frame of ``model`` at K configurations, in one stacked pass over its chain.

    Parameters
    ----------
    model : pin.Model
        The kinematic tree; its joint placements and the frame's placement are read once, here.
    frame_id : int
        The frame's index in ``model.frames``.

    Attributes
    ----------
    stacked : bool
        Whether every joint of the frame's supporting chain has a motion about or along one fixed axis (the
        stacked form); otherwise :meth:`positions` runs Pinocchio per configuration.
    """

    def __init__(self, model: pin.Model, frame_id: int):
        self.model = model
        self.frame_id = int(frame_id)
        frame = model.frames[self.frame_id]
        chain = [_joint(model, j) for j in list(model.supports[frame.parentJoint])[1:]]  # root first (0: the world)
        self.stacked = all(j is not None for j in chain)
        self._chain: list[_Joint] = [j for j in chain if j is not None] if self.stacked else []
        self._tip = np.array(frame.placement.translation)

    def positions(self, qs: np.ndarray, data: pin.Data | None = None) -> np.ndarray:
        """World positions (K, 3) [m] of the frame at the configurations ``qs`` (K, nq).

        ``data``: Pinocchio's work space for the per-sample loop (overwritten; default: a new one).
        """
        qs = np.asarray(qs, dtype=float)
        if not self.stacked:
            return placements_loop(self.model, data if data is not None else self.model.createData(), self.frame_id, qs)
        # oMf t_f = M_1 J_1(q_1) M_2 ... M_n J_n(q_n) t_f, applied to the frame's origin t_f from the tip inwards: only
        # the points move, as the columns of a (3, K) array (numpy's fast layout for these products and sums), and
        # every product with a constant matrix is one (3, 3) x (3, K) product
        v = np.repeat(self._tip[:, None], qs.shape[0], axis=1)
        for j in reversed(self._chain):
            if j.kind == _PRISMATIC:  # J = (I, d a)
                v += j.axis[:, None] * qs[:, j.iq]
            else:
                if j.kind == _REVOLUTE:
                    c, s = np.cos(qs[:, j.iq]), np.sin(qs[:, j.iq])
                else:  # continuous: q = (cos, sin), as they are
                    c, s = qs[:, j.iq], qs[:, j.iq + 1]
                if j.rows is not None:  # about a coordinate axis: two rows mix
                    vi, vj = v[j.rows[0]], v[j.rows[1]]
                    vi, vj = c * vi - s * vj, s * vi + c * vj
                    v[j.rows[0]], v[j.rows[1]] = vi, vj
                else:  # J = (R(theta), 0): R v = c v + s (a x v) + (1 - c) (a . v) a (Rodrigues)
                    a = j.axis
                    v = c * v + s * np.cross(a, v, axis=0) + a[:, None] * ((1.0 - c) * (a @ v))
            v = j.rot @ v  # M = (rot, trans): rot v + trans
            v += j.trans
        return v.T.copy()


def placements_loop(model: pin.Model, data: pin.Data, frame_id: int, qs: np.ndarray) -> np.ndarray:
    """World positions (K, 3) [m] of frame ``frame_id`` by one ``forwardKinematics`` and ``updateFramePlacement``
    per configuration (``data`` is overwritten), read through a view of ``data`` where the binding gives one."""
    fk, place = pin.forwardKinematics, pin.updateFramePlacement
    out = np.empty((len(qs), 3))
    live = data.oMf[frame_id].translation  # a view of the frame's placement in data, which each `place` updates
    if live.flags.owndata:  # a binding that returns copies: read each placement
        for i, q in enumerate(qs):
            fk(model, data, q)
            out[i] = place(model, data, frame_id).translation
        return out
    for i, q in enumerate(qs):
        fk(model, data, q)
        place(model, data, frame_id)
        out[i] = live
    return out


__all__ = ["FrameKinematics", "placements_loop"]
