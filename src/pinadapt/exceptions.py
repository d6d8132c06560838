"""pinadapt's exceptions: one base class, a few specific ones that carry their data."""

from __future__ import annotations

from collections.abc import Iterable


class PinadaptError(Exception):
    """Base class of every error pinadapt raises on purpose."""


class UnknownNameError(PinadaptError, KeyError):
    """A name (robot, controller, trajectory, frame, ...) that is not one of the valid choices.

    Attributes
    ----------
    kind : str
        What was named ("robot", "controller", ...).
    name : str
        The name given.
    choices : list of str
        The valid names.
    """

    def __init__(self, kind: str, name: str, choices: Iterable[str]):
        self.kind = kind
        self.name = name
        self.choices = sorted(str(c) for c in choices)
        super().__init__(f"unknown {kind} {name!r}; valid choices: {', '.join(self.choices)}")

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class InvalidParameterError(PinadaptError, ValueError):
    """A parameter with the wrong shape, a non-finite value or a value out of range.

    Attributes
    ----------
    name : str
        The argument's name.
    value : object
        The value given.
    problem : str
        What is wrong with it, with the valid range or choices.
    """

    def __init__(self, name: str, value: object, problem: str):
        self.name = name
        self.value = value
        self.problem = problem
        super().__init__(f"{name}: {problem}")


class ModelError(PinadaptError):
    """A robot description that cannot be used: missing or malformed URDF, a link without usable inertia.

    Attributes
    ----------
    path : str or None
        The URDF file, where one is at fault.
    link : str or None
        The link at fault, where one is.
    """

    def __init__(self, message: str, path: str | None = None, link: str | None = None):
        self.path = path
        self.link = link
        super().__init__(message)


class TrajectoryError(PinadaptError, ValueError):
    """A reference motion that cannot be followed: outside the joint limits, or beyond the effort limits.

    Attributes
    ----------
    joint : str or None
        The offending joint.
    value : float or None
        The offending value, in SI (rad or m, rad/s or m/s, N m or N).
    """

    def __init__(self, message: str, joint: str | None = None, value: float | None = None):
        self.joint = joint
        self.value = value
        super().__init__(message)


class OutputError(PinadaptError):
    """An output that cannot be written: a device or a link in its place, a full disk, a read-only folder.

    Attributes
    ----------
    path : str
        The output path.
    problem : str
        Why it cannot be written.
    """

    def __init__(self, path: str, problem: str):
        self.path = path
        self.problem = problem
        super().__init__(f"cannot write {path!r}: {problem}")


class BudgetError(PinadaptError):
    """A request whose estimated memory or time is above the budget (see :mod:`pinadapt.budget`).

    Attributes
    ----------
    kind : str
        ``"memory"`` [bytes] or ``"time"`` [s].
    estimate, budget : float
        The estimate and the budget, in the kind's unit.
    """

    def __init__(self, kind: str, estimate: float, budget: float, message: str):
        self.kind = kind
        self.estimate = estimate
        self.budget = budget
        super().__init__(message)


class DivergenceError(PinadaptError):
    """A closed-loop run that left the region where it means anything (non-finite state or a huge error).

    Attributes
    ----------
    step : int
        The sampling period k at which the run stopped.
    reason : str
        What went wrong.
    """

    def __init__(self, step: int, reason: str):
        self.step = step
        self.reason = reason
        super().__init__(f"diverged at step {step}: {reason}")


class MissingDependencyError(PinadaptError, ImportError):
    """An optional dependency that a feature needs is not installed; the message names the extra to install.

    Attributes
    ----------
    module : str
        The module that could not be imported.
    extra : str
        The ``pinadapt[...]`` extra that provides it.
    """

    def __init__(self, module: str, extra: str, feature: str):
        self.module = module
        self.extra = extra
        super().__init__(f"{feature} needs {module}, which is not installed: pip install 'pinadapt[{extra}]'")
        self.name = module
