"""The result of one closed-loop run: every array it produced, in one object (like python-control's TimeResponseData).

Metrics, figures, reports and the viewer all read a :class:`SimulationResult`; it is saved to ``.npz`` (atomically)
and loaded back unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class SimulationResult:
    """Arrays of a run of N sampling periods (N + 1 samples of the state).

    Attributes
    ----------
    t : (N+1,) ndarray
        Sample times [s].
    q, v : (N+1, nq), (N+1, nv) ndarray
        Measured configuration [rad] and velocity [rad/s] (what the controller saw).
    q_true, v_true : (N+1, nq), (N+1, nv) ndarray
        The plant's true state (differs from q, v under sensor noise).
    q_ref, v_ref, a_ref : (N+1, nq), (N+1, nv), (N+1, nv) ndarray
        The reference [rad, rad/s, rad/s^2].
    tau : (N, nv) ndarray
        Applied torque, after saturation [N m].
    tau_cmd : (N, nv) ndarray
        Commanded torque, before saturation [N m].
    tau_ff : (N, nv) ndarray
        Nominal (feed-forward) part of the command [N m].
    tau_fb : (N, nv) ndarray
        Variational (feedback) part of the command [N m].
    saturated : (N, nv) bool ndarray
        Where the plant clipped the torque.
    error : (N+1, nv) ndarray
        Tracking error of the true state, q_true (-) q_ref in the tangent space [rad].
    error_measured : (N+1, nv) ndarray or None
        That of the measured state, q (-) q_ref [rad] (equal to ``error`` without sensor noise or encoders;
        under a delay the controller at step k saw the measurement of step k - D).
    diagnostics : dict of str to ndarray
        Arrays with a leading axis of N (controller-specific: trace_P, cond, K_norm, A_hat, ...).
    settings : dict
        Every parameter of the run (JSON-able).
    diverged : bool
        Whether the run stopped early.
    reason : str
        Why the run stopped early ("" when it did not).
    steps : int
        Number of periods actually simulated (== N unless diverged).
    wall_time_s : float
        Time of the simulation loop alone [s].
    step_time_s : (N,) ndarray
        Compute time of the controller per step [s].
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    q_true: np.ndarray
    v_true: np.ndarray
    q_ref: np.ndarray
    v_ref: np.ndarray
    a_ref: np.ndarray
    tau: np.ndarray
    tau_cmd: np.ndarray
    tau_ff: np.ndarray
    tau_fb: np.ndarray
    saturated: np.ndarray
    error: np.ndarray
    error_measured: np.ndarray | None = None
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    diverged: bool = False
    reason: str = ""
    steps: int = 0
    wall_time_s: float = 0.0
    step_time_s: np.ndarray = field(default_factory=lambda: np.zeros(0))

    _ARRAYS = (
        "t", "q", "v", "q_true", "v_true", "q_ref", "v_ref", "a_ref", "tau", "tau_cmd", "tau_ff", "tau_fb",
        "saturated", "error", "step_time_s",
    )  # fmt: skip
    _OPTIONAL = ("error_measured",)  # arrays of newer runs: absent from older files

    @property
    def period(self) -> float:
        """Sampling period T [s]."""
        return float(self.t[1] - self.t[0]) if len(self.t) > 1 else float(self.settings.get("period", 0.0))

    @property
    def controller(self) -> str:
        return str(self.settings.get("controller", ""))

    @property
    def robot(self) -> str:
        return str(self.settings.get("robot", ""))

    def save(self, path: str | Path) -> Path:
        """Write the run to ``path`` (``.npz``), atomically (temporary file, then rename)."""
        from .result_file import save  # the file format, imported by the runs that save

        return save(self, path)

    @classmethod
    def load(cls, path: str | Path) -> SimulationResult:
        """Read a run written by :meth:`save`, trusting nothing in the file.

        Before any array is decompressed, every member's declared size is held against the memory budget
        (:mod:`pinadapt.budget`; a zip bomb is refused) and its ``.npy`` header (shape, dtype) against the run's
        layout: N + 1 samples of ``t``, (N + 1, nq) and (N + 1, nv) states, (N, nv) torques, diagnostics with a
        leading axis of N. The metadata must be the JSON object :meth:`save` writes (these keys, ``settings`` a
        dict). ``t`` must be finite and increasing, and the recorded samples (``steps + 1``) of the state finite.

        Raises
        ------
        PinadaptError
            ``'<path>' is not a pinadapt run (.npz): <the first problem found>``.
        """
        from .result_file import load

        return load(cls, path)
