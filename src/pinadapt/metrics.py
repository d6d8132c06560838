"""Error and effort measures of a run: the paper's Table 1 columns and the rest.

Paper's measures (Section 3): the maximum absolute tracking error per joint in degrees and in millimetres, the
latter "assuming that link 2 and link 3 are each 0.5 meter long"; the printed mm equal deg x (1.0, 1.0, 0.5) m,
so joint errors are turned into distances with radii (1.0, 1.0, 0.5) m; the final position error; and the
worst case ``sqrt(e1^2 + (e2 + e3)^2)``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from . import validation as val
from .exceptions import InvalidParameterError
from .result import SimulationResult


@dataclass
class Metrics:
    """Measures of one run (lists per joint, scalars otherwise).

    Attributes
    ----------
    max_error_deg : list of float
        max_k |e_j(k)| per joint [deg].
    max_error_mm : list of float
        max_error (rad) x radius_j [mm].
    final_error_mm : list of float
        |e_j(N)| x radius_j [mm].
    rms_error_deg : list of float
        RMS of e_j over the run [deg].
    worst_case_mm : float
        The paper's sqrt(e1^2 + (e2 + e3)^2) of the max errors [mm] (3-joint arms; NaN otherwise).
    ee_max_error_mm : float
        max |p(q) - p(q_d)| of the payload frame by forward kinematics [mm] (NaN when not computed).
    peak_torque_nm : list of float
        max_k |tau_j(k)| applied [N m].
    peak_torque_time_s : list of float
        When each joint's peak torque was applied [s].
    saturated_steps : int
        Periods in which any joint was clipped.
    tau2_integral : float
        sum_k |tau(k)|^2 T [N^2 m^2 s].
    diverged : bool
        Whether the run stopped early.
    reason : str
        Why it stopped ("" when it did not).
    wall_time_s : float
        The simulation loop's wall time [s].
    step_time_us : float
        Median controller compute time per step [us].
    """

    max_error_deg: list[float]
    max_error_mm: list[float]
    final_error_mm: list[float]
    rms_error_deg: list[float]
    worst_case_mm: float
    ee_max_error_mm: float
    peak_torque_nm: list[float]
    peak_torque_time_s: list[float]
    saturated_steps: int
    tau2_integral: float
    diverged: bool
    reason: str
    wall_time_s: float
    step_time_us: float

    def to_dict(self) -> dict:
        return asdict(self)


def _radii(result: SimulationResult, radii) -> np.ndarray:
    n = result.error.shape[1]
    if radii is None:
        radii = result.settings.get("table_radii")  # a list, or an array in a hand-made result
        if radii is None:
            radii = np.ones(n)
    r = np.asarray(radii, dtype=float)
    if r.ndim == 0:
        r = np.full(n, float(r))
    r = val.vector("radii", r, n)
    if np.any(r <= 0):
        raise InvalidParameterError("radii", radii, "every radius must be > 0 [m]")
    return r


def compute_metrics(result: SimulationResult, radii=None, robot=None) -> Metrics:
    """Measures of ``result``: the paper's error measures and the rest.

    Parameters
    ----------
    result : SimulationResult
        A finished (or diverged) run.
    radii : array_like, shape (n,), optional
        Lengths [m] turning joint errors [rad] into distances [mm] (default: the run's ``table_radii``, else 1 m).
    robot : RobotModel, optional
        With it the end-effector error [mm] is computed by forward kinematics.

    Returns
    -------
    Metrics
        Per joint: max error [deg] and [mm], final error [mm], RMS error [deg], peak torque [N m]; the paper's
        worst case [mm], saturated steps, divergence and its reason.
    """
    r = _radii(result, radii)
    e = result.error  # (N+1, n) [rad]
    good = np.all(np.isfinite(e), axis=1)
    eg = np.abs(e[good]) if good.any() else np.full((1, e.shape[1]), np.nan)
    max_rad = eg.max(axis=0)
    last = np.flatnonzero(good)
    final_rad = np.abs(e[last[-1]]) if last.size else np.full(e.shape[1], np.nan)
    rms = np.sqrt(np.mean(eg**2, axis=0))
    max_mm = max_rad * r * 1e3
    worst = math.nan
    if e.shape[1] == 3:
        m = max_mm
        worst = float(math.sqrt(m[0] ** 2 + (m[1] + m[2]) ** 2))
    tau = result.tau
    tgood = np.all(np.isfinite(tau), axis=1)
    if tgood.any():
        at = np.abs(np.where(tgood[:, None], tau, 0.0))
        peak = at.max(axis=0)
        peak_t = result.t[:-1][np.argmax(at, axis=0)]
        tau2 = float(np.sum(tau[tgood] ** 2) * result.period)
    else:
        peak = np.full(tau.shape[1], np.nan)
        peak_t = np.full(tau.shape[1], np.nan)
        tau2 = math.nan
    ee = math.nan
    if robot is not None:
        idx = np.flatnonzero(good)
        if idx.size:
            d = robot.frame_positions(result.q[idx]) - robot.frame_positions(result.q_ref[idx])
            ee = _max_norm(d) * 1e3
    st = result.step_time_s[np.isfinite(result.step_time_s)] if result.step_time_s.size else np.zeros(0)
    return Metrics(
        max_error_deg=np.degrees(max_rad).tolist(),
        max_error_mm=max_mm.tolist(),
        final_error_mm=(final_rad * r * 1e3).tolist(),
        rms_error_deg=np.degrees(rms).tolist(),
        worst_case_mm=worst,
        ee_max_error_mm=ee,
        peak_torque_nm=peak.tolist(),
        peak_torque_time_s=peak_t.tolist(),
        saturated_steps=int(np.any(result.saturated, axis=1).sum()),
        tau2_integral=tau2,
        diverged=bool(result.diverged),
        reason=result.reason,
        wall_time_s=float(result.wall_time_s),
        step_time_us=_median(st) * 1e6 if st.size else math.nan,
    )


def _max_norm(d: np.ndarray) -> float:
    """max_k |d_k| of the rows of ``d`` (K, 3), each norm as ``np.linalg.norm`` computes it (``sqrt(d_k . d_k)``).

    The squared norms of all rows are summed at once, which may round differently from ``dot`` in the last bits;
    the rows within 1e-9 relative of that maximum are then measured one by one, so that the value is the one the
    row-by-row maximum gives, bit for bit.
    """
    sq = np.einsum("ij,ij->i", d, d)
    top = sq.max()
    rows = d[sq >= top * (1.0 - 1e-9)] if math.isfinite(top) else d
    return max(math.sqrt(e.dot(e)) for e in rows)


def _median(x: np.ndarray) -> float:
    """``np.median`` of a non-empty 1-D array of finite numbers (the same value), without its NaN check, whose first
    call imports ``numpy.ma`` (70 ms of a ``pinadapt simulate`` process on a loaded machine)."""
    s = np.sort(x)
    m = s.size // 2
    return float(s[m]) if s.size % 2 else float((s[m - 1] + s[m]) / 2.0)
