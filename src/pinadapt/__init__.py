"""pinadapt: model-based and adaptive control of robot manipulators on Pinocchio.

Lee & Chung's 1982 adaptive perturbation controller (RLS-identified A, B and the one-step optimal gain), its
baselines, and a controller of our own that identifies only what the nominal model gets wrong.

>>> import pinadapt
>>> result = pinadapt.run(controller="pd", payload=2.3)          # doctest: +SKIP
>>> pinadapt.compute_metrics(result).max_error_deg               # doctest: +SKIP
"""

from typing import TYPE_CHECKING

# The names below are imported on first use (PEP 562), so that ``import pinadapt`` and ``pinadapt --help`` do not
# load Pinocchio, scipy or matplotlib before they are needed; static tools read the imports in the block below.
if TYPE_CHECKING:
    from .analysis import identified_vs_analytic
    from .blas import limit_blas_threads
    from .closed_loop import simulate
    from .controllers import CONTROLLERS, Controller, make_controller
    from .exceptions import (
        BudgetError,
        DivergenceError,
        InvalidParameterError,
        ModelError,
        OutputError,
        PinadaptError,
        TrajectoryError,
        UnknownNameError,
    )
    from .linearization import discretize
    from .loading import available_robots, load_robot
    from .metrics import Metrics, compute_metrics
    from .model import RobotModel
    from .plant import Plant
    from .result import SimulationResult
    from .runs import SimulationSettings, build, run, run_setup
    from .tracker import Tracker
    from .trajectory import TRAJECTORIES, Reference, make_trajectory, paper_trajectory, sample_reference
    from .waypoints import Samples, Waypoints, read_samples, read_waypoints

#: Where each public name lives.
_LAZY = {
    "limit_blas_threads": "blas",
    "SimulationSettings": "runs",
    "build": "runs",
    "run": "runs",
    "run_setup": "runs",
    "simulate": "closed_loop",
    "CONTROLLERS": "controllers",
    "Controller": "controllers",
    "make_controller": "controllers",
    "BudgetError": "exceptions",
    "DivergenceError": "exceptions",
    "InvalidParameterError": "exceptions",
    "ModelError": "exceptions",
    "OutputError": "exceptions",
    "PinadaptError": "exceptions",
    "TrajectoryError": "exceptions",
    "UnknownNameError": "exceptions",
    "Metrics": "metrics",
    "compute_metrics": "metrics",
    "RobotModel": "model",
    "available_robots": "loading",
    "discretize": "linearization",
    "load_robot": "loading",
    "Plant": "plant",
    "SimulationResult": "result",
    "TRAJECTORIES": "trajectory",
    "Reference": "trajectory",
    "make_trajectory": "trajectory",
    "paper_trajectory": "trajectory",
    "sample_reference": "trajectory",
    "identified_vs_analytic": "analysis",
    "Tracker": "tracker",
    "Samples": "waypoints",
    "Waypoints": "waypoints",
    "read_samples": "waypoints",
    "read_waypoints": "waypoints",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value  # later look-ups skip this function
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__version__ = "0.1.0"

__all__ = [
    "BudgetError",
    "CONTROLLERS",
    "Controller",
    "DivergenceError",
    "InvalidParameterError",
    "Metrics",
    "ModelError",
    "OutputError",
    "PinadaptError",
    "Plant",
    "Reference",
    "RobotModel",
    "SimulationResult",
    "SimulationSettings",
    "Samples",
    "TRAJECTORIES",
    "Tracker",
    "TrajectoryError",
    "UnknownNameError",
    "Waypoints",
    "available_robots",
    "build",
    "compute_metrics",
    "discretize",
    "identified_vs_analytic",
    "limit_blas_threads",
    "load_robot",
    "make_controller",
    "make_trajectory",
    "paper_trajectory",
    "read_samples",
    "read_waypoints",
    "run",
    "run_setup",
    "sample_reference",
    "simulate",
]
