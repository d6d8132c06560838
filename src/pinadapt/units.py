"""Per-joint units: degrees for revolute (and continuous) joints, metres or millimetres for prismatic ones.

Python works in SI throughout (rad, m). Files a user writes (waypoint and trajectory CSVs) give revolute joints in
degrees and prismatic joints in metres; printed tables give angle errors in degrees and prismatic errors in mm.
"""

from __future__ import annotations

import math

import numpy as np

#: Pinocchio joint short names of prismatic joints.
_PRISMATIC = ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")


def prismatic(robot) -> np.ndarray:
    """(nv,) bool: which degrees of freedom are prismatic (translations [m])."""
    mask = np.zeros(robot.nv, dtype=bool)
    model = robot.model
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.shortname() in _PRISMATIC:
            mask[jm.idx_v : jm.idx_v + jm.nv] = True
    return mask


def file_to_si(robot) -> np.ndarray:
    """(nv,) factors from file units (deg; m for prismatic) to SI (rad; m)."""
    return np.where(prismatic(robot), 1.0, math.pi / 180.0)


def error_columns(robot) -> tuple[np.ndarray, list[str]]:
    """(nv,) factors from SI errors to display units, and the unit names (``deg``; ``mm`` for prismatic)."""
    p = prismatic(robot)
    return np.where(p, 1e3, 180.0 / math.pi), ["mm" if x else "deg" for x in p]
