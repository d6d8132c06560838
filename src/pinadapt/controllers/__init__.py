"""Controllers: one module each, one interface (:class:`Controller`), one registry."""

from __future__ import annotations

from ..exceptions import UnknownNameError
from ..model import RobotModel
from .adaptive import PaperAdaptive
from .analytic import OneStepAnalytic, TVLQRAnalytic
from .base import Controller, one_step_gain, riccati_step
from .pd import PDComputedTorque

#: ``--controller`` names and their classes.
CONTROLLERS: dict[str, type[Controller]] = {
    cls.name: cls for cls in (PDComputedTorque, PaperAdaptive, OneStepAnalytic, TVLQRAnalytic)
}


def register(cls: type[Controller]) -> type[Controller]:
    """Add a controller class to the registry (usable as a decorator)."""
    CONTROLLERS[cls.name] = cls
    return cls


def make_controller(name: str, model: RobotModel, **options) -> Controller:
    """A controller by name, on its nominal model; ``options`` go to its constructor."""
    if name not in CONTROLLERS:
        raise UnknownNameError("controller", name, CONTROLLERS)
    return CONTROLLERS[name](model, **options)


__all__ = [
    "CONTROLLERS",
    "Controller",
    "OneStepAnalytic",
    "PDComputedTorque",
    "PaperAdaptive",
    "TVLQRAnalytic",
    "make_controller",
    "one_step_gain",
    "register",
    "riccati_step",
]
