"""The result of one closed-loop run: every array it produced, in one object (like python-control's TimeResponseData).

Metrics, figures, reports and the viewer all read a :class:`SimulationResult`; it is saved to ``.npz`` (atomically)
and loaded back unchanged.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .io import _json_default, atomic_write_bytes


@dataclass
class SimulationResult:
    """Arrays of a run of N sampling periods (N + 1 samples of the state).

    Attributes
    ----------
    t : (N+1,) sample times [s]
    q, v : (N+1, nq), (N+1, nv) measured configuration [rad] and velocity [rad/s] (what the controller saw)
    q_true, v_true : (N+1, nq), (N+1, nv) the plant's true state (differs from q, v under sensor noise)
    q_ref, v_ref, a_ref : (N+1, nq), (N+1, nv), (N+1, nv) the reference
    tau : (N, nv) applied torque, after saturation [N m]
    tau_cmd : (N, nv) commanded torque, before saturation [N m]
    tau_ff : (N, nv) nominal (feed-forward) part of the command [N m]
    tau_fb : (N, nv) variational (feedback) part of the command [N m]
    saturated : (N, nv) bool, where the plant clipped the torque
    error : (N+1, nv) tracking error of the true state, q_true (-) q_ref in the tangent space [rad]
    error_measured : (N+1, nv) that of the measured state, q (-) q_ref [rad] (equal to ``error`` without sensor
        noise or encoders; under a delay the controller at step k saw the measurement of step k - D)
    diagnostics : dict of arrays with a leading axis of N (controller-specific: trace_P, cond, K_norm, A_hat, ...)
    settings : dict of every parameter of the run (JSON-able)
    diverged : bool
    reason : str, why the run stopped early ("" when it did not)
    steps : int, number of periods actually simulated (== N unless diverged)
    wall_time_s : float, time of the simulation loop alone [s]
    step_time_s : (N,) compute time of the controller per step [s]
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
        import io

        arrays = {k: getattr(self, k) for k in self._ARRAYS}
        arrays.update({k: getattr(self, k) for k in self._OPTIONAL if getattr(self, k) is not None})
        arrays.update({f"diag__{k}": np.asarray(v) for k, v in self.diagnostics.items()})
        meta = {
            "settings": self.settings,
            "diverged": bool(self.diverged),
            "reason": self.reason,
            "steps": int(self.steps),
            "wall_time_s": float(self.wall_time_s),
        }
        arrays["meta_json"] = np.array(json.dumps(meta, default=_json_default))  # numpy values in settings too
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        path = Path(path)
        atomic_write_bytes(path, buf.getvalue())
        return path

    @classmethod
    def load(cls, path: str | Path) -> SimulationResult:
        """Read a run written by :meth:`save`."""
        import zipfile

        from .exceptions import PinadaptError

        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta_json"]))
                kwargs = {k: z[k] for k in cls._ARRAYS}
                kwargs.update({k: z[k] for k in cls._OPTIONAL if k in z.files})
                diag = {k[len("diag__") :]: z[k] for k in z.files if k.startswith("diag__")}
        except (OSError, EOFError, KeyError, ValueError, zipfile.BadZipFile) as exc:
            # An empty file raises EOFError and a truncated one BadZipFile: neither is an OSError.
            raise PinadaptError(f"{str(path)!r} is not a pinadapt run (.npz): {exc}") from exc
        return cls(**kwargs, diagnostics=diag, **meta)
