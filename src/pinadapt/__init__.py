"""pinadapt: model-based and adaptive control of robot manipulators on Pinocchio.

Lee & Chung's 1982 adaptive perturbation controller (RLS-identified A, B and the one-step optimal gain), its
baselines, and a controller of our own that identifies only what the nominal model gets wrong.

>>> import pinadapt
>>> result = pinadapt.run(controller="pd", payload=2.3)          # doctest: +SKIP
>>> pinadapt.compute_metrics(result).max_error_deg               # doctest: +SKIP
"""

from .blas import limit_blas_threads
from .closed_loop import SimulationSettings, build, run, run_setup, simulate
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
from .loading import available_robots, load_robot
from .metrics import Metrics, compute_metrics
from .model import RobotModel, discretize
from .plant import Plant
from .result import SimulationResult
from .trajectory import TRAJECTORIES, Reference, make_trajectory, paper_trajectory, sample_reference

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
    "TRAJECTORIES",
    "TrajectoryError",
    "UnknownNameError",
    "available_robots",
    "build",
    "compute_metrics",
    "discretize",
    "limit_blas_threads",
    "load_robot",
    "make_controller",
    "make_trajectory",
    "paper_trajectory",
    "run",
    "run_setup",
    "sample_reference",
    "simulate",
]
