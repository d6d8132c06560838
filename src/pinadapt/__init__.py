"""pinadapt: model-based and adaptive control of robot manipulators on Pinocchio.

Lee & Chung's 1982 adaptive perturbation controller (RLS-identified A, B and the one-step optimal gain), its
baselines, and a controller of our own that identifies only what the nominal model gets wrong.

>>> import pinadapt
>>> result = pinadapt.run(controller="pd", payload=2.3)          # doctest: +SKIP
>>> pinadapt.compute_metrics(result).max_error_deg               # doctest: +SKIP
"""

from .analysis import identified_vs_analytic
from .blas import limit_blas_threads
from .closed_loop import SimulationSettings, build, run, run_setup, simulate
from .controllers import CONTROLLERS, Controller, make_controller
from .exceptions import (
    DivergenceError,
    InvalidParameterError,
    ModelError,
    PinadaptError,
    TrajectoryError,
    UnknownNameError,
)
from .metrics import Metrics, compute_metrics
from .model import RobotModel, available_robots, discretize, load_robot
from .plant import Plant
from .result import SimulationResult
from .tracker import Tracker
from .trajectory import TRAJECTORIES, Reference, make_trajectory, paper_trajectory, sample_reference
from .waypoints import Samples, Waypoints, read_samples, read_waypoints

__version__ = "0.1.0"

__all__ = [
    "CONTROLLERS",
    "Controller",
    "DivergenceError",
    "InvalidParameterError",
    "Metrics",
    "ModelError",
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
