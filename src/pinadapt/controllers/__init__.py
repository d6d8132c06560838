"""Controllers: one module each, one interface (:class:`Controller`), one registry."""

from __future__ import annotations

import inspect

from ..exceptions import InvalidParameterError, UnknownNameError
from ..model import RobotModel
from .adaptive import PaperAdaptive
from .analytic import OneStepAnalytic, TVLQRAnalytic
from .base import Controller, one_step_gain, riccati_step
from .dob import DisturbanceObserver
from .pd import PDComputedTorque
from .residual import AdaptiveResidual
from .slotine_li import SlotineLi

#: ``--controller`` names and their classes.
CONTROLLERS: dict[str, type[Controller]] = {
    cls.name: cls
    for cls in (
        PDComputedTorque,
        PaperAdaptive,
        OneStepAnalytic,
        TVLQRAnalytic,
        AdaptiveResidual,
        SlotineLi,
        DisturbanceObserver,
    )
}


def register(cls: type[Controller]) -> type[Controller]:
    """Add a controller class to the registry (usable as a decorator)."""
    CONTROLLERS[cls.name] = cls
    return cls


def make_controller(name: str, model: RobotModel, **options) -> Controller:
    """A controller by name, on its nominal model.

    Parameters
    ----------
    name : str
        A key of :data:`CONTROLLERS` (``pd``, ``adaptive``, ``adaptive-residual``, ...).
    model : RobotModel
        The controller's nominal model (it never sees the plant's).
    **options
        Keyword arguments of the controller's constructor (gains, weights, ``units``, ...); an option the class
        does not take raises ``InvalidParameterError`` naming the ones it does.

    Returns
    -------
    Controller
        A new controller, to be reset on a reference before the run.
    """
    if name not in CONTROLLERS:
        raise UnknownNameError("controller", name, CONTROLLERS)
    cls = CONTROLLERS[name]
    params = inspect.signature(cls.__init__).parameters
    if not any(p.kind is p.VAR_KEYWORD for p in params.values()):
        accepted = sorted(p for p in params if p not in ("self", "model"))
        extra = sorted(set(options) - set(accepted))
        if extra:
            raise InvalidParameterError(
                extra[0], options[extra[0]], f"not an option of controller {name!r}; it takes: {', '.join(accepted)}"
            )
    return cls(model, **options)


def with_plant_delay(name: str, options: dict, delay: int) -> dict:
    """``options`` of controller ``name`` with ``delay`` set to the plant's ``delay`` [periods] when the
    controller takes a ``delay`` option and ``options`` do not name one (a delay-aware controller assumes the
    loop's delay by default); otherwise ``options`` unchanged. A new dict.
    """
    options = dict(options)
    cls = CONTROLLERS.get(name)
    if cls is not None and "delay" not in options and "delay" in inspect.signature(cls.__init__).parameters:
        options["delay"] = delay
    return options


__all__ = [
    "AdaptiveResidual",
    "CONTROLLERS",
    "Controller",
    "DisturbanceObserver",
    "OneStepAnalytic",
    "PDComputedTorque",
    "PaperAdaptive",
    "SlotineLi",
    "TVLQRAnalytic",
    "make_controller",
    "one_step_gain",
    "register",
    "riccati_step",
    "with_plant_delay",
]
