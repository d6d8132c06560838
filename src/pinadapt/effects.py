"""Effects of a real arm that the paper's plant leaves out: joint friction, rotor inertia, actuator lag.

Every effect belongs to the *true* plant only; the controllers' nominal models never see them. Per joint j,
the torque reaching the joint from the commanded (and clipped) torque u is

    tau_joint = tau_a - B_j v_j - F_j tanh(v_j / v_s)          (viscous and smooth Coulomb friction)
    T_a dtau_a/dt = u - tau_a                                   (first-order actuator lag; tau_a = u without it)

(the lag integrated exactly over each held step, see :class:`pinadapt.Plant`)

and the rotor inertia J_j reflected through the gearbox is added to the diagonal of the mass matrix,
M(q) + diag(J), through Pinocchio's ``model.armature`` (honoured by its ABA, CRBA and RNEA: checked in
``tests/test_effects.py``). ``tanh(v / v_s)`` is a smooth stand-in for sign(v): within 1% of it beyond
|v| = 2.65 v_s, and 0 at rest, so that the forward dynamics stay smooth for RK4 (it has no stiction).

Named presets are data files in ``pinadapt/data/effects/`` (``<name>.json``), with their sources; a preset gives
motor-side values that are reflected to the joint (viscous B G^2, Coulomb mean(|Tc+|, |Tc-|) G, armature Jm G^2).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import validation as val
from .exceptions import InvalidParameterError
from .model import RobotModel

#: The folder of the named effect presets.
PRESETS_DIR = Path(__file__).resolve().parent / "data" / "effects"

#: Default velocity scale v_s of the smooth Coulomb model [rad/s].
COULOMB_VELOCITY = 0.01


def presets() -> list[str]:
    """Names of the effect presets shipped with the package."""
    return sorted(p.stem for p in PRESETS_DIR.glob("*.json"))


def load_preset(name: str) -> dict[str, np.ndarray]:
    """The joint-side values of preset ``name``: ``viscous`` [N m s/rad], ``coulomb`` [N m], ``armature`` [kg m^2].

    Motor-side values (inertia Jm, gear ratio G, viscous B, Coulomb Tc+ and Tc-) are reflected to the joint:
    viscous B G^2, Coulomb (|Tc+| + |Tc-|) / 2 x G, armature Jm G^2.
    """
    import json  # (only for a preset: a run without one does not load it)

    val.choice("effects preset", name, presets())
    spec = json.loads((PRESETS_DIR / f"{name}.json").read_text())
    m = spec["motor"]
    G = np.asarray(m["G"], dtype=float)
    return {
        "viscous": np.asarray(m["B_Nms_per_rad"], dtype=float) * G**2,
        "coulomb": 0.5 * (np.abs(m["Tc_plus_Nm"]) + np.abs(m["Tc_minus_Nm"])) * G,
        "armature": np.asarray(m["Jm_kgm2"], dtype=float) * G**2,
    }


def _per_joint(name: str, value, n: int) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    arr = np.full(n, float(arr)) if arr.ndim == 0 else val.vector(name, arr, n)
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise InvalidParameterError(name, value, "every value must be finite and >= 0")
    return arr


@dataclass(frozen=True)
class PlantEffects:
    """The effects of one plant, validated (None or 0 where an effect is off).

    Attributes
    ----------
    viscous : (n,) B [N m s/rad] or None
    coulomb : (n,) F [N m] or None
    coulomb_velocity : v_s [rad/s] of tanh(v / v_s)
    armature : (n,) J [kg m^2] or None
    actuator_lag : T_a [s] (0: none)
    """

    viscous: np.ndarray | None = None
    coulomb: np.ndarray | None = None
    coulomb_velocity: float = COULOMB_VELOCITY
    armature: np.ndarray | None = None
    actuator_lag: float = 0.0

    @classmethod
    def make(
        cls,
        n: int,
        *,
        viscous=None,
        coulomb=None,
        coulomb_velocity: float = COULOMB_VELOCITY,
        armature=None,
        actuator_lag: float = 0.0,
        effects: str | None = None,
    ) -> PlantEffects:
        """Validate the effects of an ``n``-joint plant; explicit values override those of the preset ``effects``."""
        if effects is not None:
            preset = load_preset(effects)
            if preset["viscous"].shape[0] != n:
                raise InvalidParameterError(
                    "effects", effects, f"the preset is for {preset['viscous'].shape[0]} joints, the robot has {n}"
                )
            viscous = preset["viscous"] if viscous is None else viscous
            coulomb = preset["coulomb"] if coulomb is None else coulomb
            armature = preset["armature"] if armature is None else armature
        vs = val.scalar("coulomb_velocity", coulomb_velocity, low=0.0, low_open=True)
        lag = val.scalar("actuator_lag", actuator_lag, low=0.0)
        return cls(
            viscous=_nonzero(_per_joint("viscous", viscous, n)),
            coulomb=_nonzero(_per_joint("coulomb", coulomb, n)),
            coulomb_velocity=vs,
            armature=_nonzero(_per_joint("armature", armature, n)),
            actuator_lag=lag,
        )

    @property
    def friction(self) -> bool:
        """Whether any friction acts."""
        return self.viscous is not None or self.coulomb is not None

    @property
    def active(self) -> bool:
        """Whether any effect is on."""
        return self.friction or self.armature is not None or self.actuator_lag > 0.0

    def friction_torque(self, v: np.ndarray) -> np.ndarray:
        """The friction torque on the joints at velocity ``v`` [rad/s]: -B v - F tanh(v / v_s) [N m]."""
        f = np.zeros_like(v, dtype=float)
        if self.viscous is not None:
            f -= self.viscous * v
        if self.coulomb is not None:
            f -= self.coulomb * np.tanh(v / self.coulomb_velocity)
        return f

    def describe(self) -> dict:
        """JSON-able values (lists, None where off)."""
        return {
            "viscous": None if self.viscous is None else self.viscous.tolist(),
            "coulomb": None if self.coulomb is None else self.coulomb.tolist(),
            "coulomb_velocity": self.coulomb_velocity,
            "armature": None if self.armature is None else self.armature.tolist(),
            "actuator_lag": self.actuator_lag,
        }


def _nonzero(arr: np.ndarray | None) -> np.ndarray | None:
    return None if arr is None or not np.any(arr) else arr


def with_armature(robot: RobotModel, armature: np.ndarray | None) -> RobotModel:
    """A copy of ``robot`` whose mass matrix is M(q) + diag(armature) (Pinocchio's ``model.armature``)."""
    if armature is None:
        return robot
    new = robot.copy()
    new.model.armature = np.asarray(armature, dtype=float).copy()
    new.data = new.model.createData()
    return new


def resolve(settings, n: int) -> PlantEffects:
    """The :class:`PlantEffects` of run settings (their ``viscous``, ``coulomb``, ..., ``effects`` fields)."""
    return PlantEffects.make(
        n,
        viscous=settings.viscous,
        coulomb=settings.coulomb,
        coulomb_velocity=settings.coulomb_velocity,
        armature=settings.armature,
        actuator_lag=settings.actuator_lag,
        effects=settings.effects,
    )
