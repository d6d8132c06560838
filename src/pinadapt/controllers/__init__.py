"""Controllers: one module each, one interface (:class:`Controller`), one registry.

The registry :data:`CONTROLLERS` knows the built-in controllers by name and imports a controller's module the first
time its class is looked up, so that a PD run does not import the adaptive controllers (their modules, their
identification code); the classes named in ``__all__`` are imported on first use too (PEP 562).
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Iterator, MutableMapping
from typing import TYPE_CHECKING

from ..exceptions import InvalidParameterError, UnknownNameError
from ..model import RobotModel
from .base import Controller, one_step_gain, riccati_step

if TYPE_CHECKING:
    from .adaptive import PaperAdaptive
    from .analytic import OneStepAnalytic, TVLQRAnalytic
    from .dob import DisturbanceObserver
    from .pd import PDComputedTorque
    from .residual import AdaptiveResidual
    from .slotine_li import SlotineLi

#: The built-in controllers: registry name -> (module of this package, class); each class's ``name`` is its key.
BUILTIN: dict[str, tuple[str, str]] = {
    "pd": ("pd", "PDComputedTorque"),
    "adaptive": ("adaptive", "PaperAdaptive"),
    "onestep-analytic": ("analytic", "OneStepAnalytic"),
    "tvlqr-analytic": ("analytic", "TVLQRAnalytic"),
    "adaptive-residual": ("residual", "AdaptiveResidual"),
    "slotine-li": ("slotine_li", "SlotineLi"),
    "dob": ("dob", "DisturbanceObserver"),
}


def _import_class(module: str, cls: str) -> type[Controller]:
    return getattr(importlib.import_module(f"{__name__}.{module}"), cls)


class ControllerRegistry(MutableMapping[str, "type[Controller]"]):
    """Controller classes by name, in registration order; a built-in class is imported when first looked up.

    Membership, iteration and ``len`` import nothing; ``registry[name]`` (and ``get``, ``items``, ``values``) import
    the module of the controllers looked up.
    """

    def __init__(self, builtin: dict[str, tuple[str, str]]):
        self._entries: dict[str, type[Controller] | tuple[str, str]] = dict(builtin)

    def __getitem__(self, name: str) -> type[Controller]:
        entry = self._entries[name]
        if isinstance(entry, tuple):
            entry = self._entries[name] = _import_class(*entry)
        return entry

    def __setitem__(self, name: str, cls: type[Controller]) -> None:
        self._entries[name] = cls

    def __delitem__(self, name: str) -> None:
        del self._entries[name]

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"ControllerRegistry({list(self._entries)})"


#: ``--controller`` names and their classes.
CONTROLLERS: ControllerRegistry = ControllerRegistry(BUILTIN)

_CLASSES = {cls: module for module, cls in BUILTIN.values()}


def __getattr__(attr: str):
    """The controller classes of ``__all__``, imported on first use."""
    if attr in _CLASSES:
        value = _import_class(_CLASSES[attr], attr)
        globals()[attr] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {attr!r}")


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
