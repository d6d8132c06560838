"""Disturbances beyond the paper's set-up: a payload picked up in the middle of the motion.

The paper's arm "does not know the weight of the loads when it picks them up", but carries them from the start.
:class:`PayloadPickupPlant` is the harder case: the true dynamics change abruptly at ``pickup_time``, the way a
gripper closing on an object changes them.
"""

from __future__ import annotations

from . import validation as val
from .effects import with_armature
from .exceptions import InvalidParameterError
from .model import RobotModel
from .plant import Plant


class PayloadPickupPlant(Plant):
    """A plant whose true robot changes from ``robot`` to ``loaded`` at ``pickup_time``.

    Parameters
    ----------
    robot : RobotModel, the arm before the pick-up (no payload).
    loaded : RobotModel, the same arm carrying the payload (``robot.with_payload(...)``); same nq, nv.
    pickup_time : float, [s] from the start of the run, >= 0.
    **kwargs : the :class:`Plant` options (period, substeps, torque_limit, quantization, noise_std, seed, the
        real-arm effects).
    """

    def __init__(self, robot: RobotModel, loaded: RobotModel, pickup_time: float, **kwargs):
        if loaded.nq != robot.nq or loaded.nv != robot.nv:
            raise InvalidParameterError("loaded", loaded.name, "must be the same arm as robot (same nq, nv)")
        self.loaded = loaded
        self.pickup_time = val.scalar("pickup time", pickup_time, low=0.0)
        super().__init__(robot, **kwargs)
        self.loaded = with_armature(loaded, self.effects.armature)  # the rotor inertia stays after the pick-up

    def reset(self, q0, v0) -> None:
        super().reset(q0, v0)
        self.k = 0
        self.picked = False
        self._model = self.robot.model
        self._data = self._model.createData()

    def step(self, tau_cmd):
        # The payload is attached at the first sampling instant at or after pickup_time (it then stays).
        if not self.picked and self.k * self.period >= self.pickup_time - 1e-12:
            self.picked = True
            self._model = self.loaded.model
            self._data = self._model.createData()
        self.k += 1
        return super().step(tau_cmd)
