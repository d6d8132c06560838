"""Why the PD's errors are what they are: the model mismatch filtered by the PD's error dynamics.

With the computed torque tau = D^(q)(qdd_d + Kv de + Kp e) + h^(q, qd) on the nominal model (D^, h^) and the true
arm D(q) qdd + h(q, qd) = tau, the error e = q_d - q obeys

    e'' + Kv e' + Kp e = D^(q)^-1 [(D - D^) qdd + (h - h^)]  ~=  D^(q_d)^-1 dtau(k),

    dtau(k) = RNEA_true(q_d, qd_d, qdd_d) - RNEA_nominal(q_d, qd_d, qdd_d)   (the torque the nominal model misses)

when the error is small (q ~ q_d, qdd ~ qdd_d). Integrating this linear second-order system along the reference
predicts the PD's error from the model alone; comparing it with the closed-loop run checks the explanation, and
since the prediction is linear in dtau it tells how much mismatch torque the paper's printed PD errors imply.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import scipy.linalg

from ..model import RobotModel
from ..trajectory import Reference


def mismatch_torque(true_robot: RobotModel, nominal: RobotModel, reference: Reference) -> np.ndarray:
    """dtau(k) = RNEA_true - RNEA_nominal along the reference, (N+1, n) [N m]."""
    return np.array(
        [
            true_robot.rnea(reference.q[k], reference.v[k], reference.a[k])
            - nominal.rnea(reference.q[k], reference.v[k], reference.a[k])
            for k in range(len(reference.t))
        ]
    )


def pd_error_prediction(
    true_robot: RobotModel,
    nominal: RobotModel,
    reference: Reference,
    Kp: float = 100.0,
    Kv: float = 20.0,
    dtau: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Predicted PD tracking error q - q_d along the reference, (N+1, n) [rad], and the disturbance d (N+1, n).

    The error system e'' + Kv e' + Kp e = d with d(k) = D^(q_d(k))^-1 dtau(k) held over each period (ZOH, exact
    discretization of the 2x2 system per joint), from e(0) = e'(0) = 0 (the plant starts on the reference).
    ``dtau``: :func:`mismatch_torque` of the same models and reference when already computed, (N+1, n) [N m].
    """
    if dtau is None:
        dtau = mismatch_torque(true_robot, nominal, reference)
    d = np.array([np.linalg.solve(nominal.mass_matrix(reference.q[k]), dtau[k]) for k in range(len(reference.t))])
    T = reference.period
    Ac = np.array([[0.0, 1.0], [-Kp, -Kv]])  # z = [e, e']
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2] = Ac, (0.0, 1.0)
    E = scipy.linalg.expm(M * T)
    Ad, Bd = E[:2, :2], E[:2, 2]  # z(k+1) = Ad z(k) + Bd d(k)
    n = d.shape[1]
    z = np.zeros((2, n))
    e = np.zeros_like(d)
    for k in range(len(reference.t) - 1):
        z = Ad @ z + np.outer(Bd, d[k])
        e[k + 1] = z[0]
    return -e, d  # q - q_d = -(q_d - q)


def pd_explanation(
    setups: Mapping[float, Any], measured_deg: dict[float, list[float]], paper_deg: dict[float, list[float] | None]
) -> dict:
    """Predicted vs measured PD max errors per load, and what the paper's printed errors imply.

    Parameters
    ----------
    setups : payload [kg] -> :class:`pinadapt.runs.Setup` (true robot, nominal, reference) of the PD run.
    measured_deg : payload -> our closed-loop PD max error per joint [deg].
    paper_deg : payload -> the paper's PD max error per joint [deg] (None where not printed).

    Returns
    -------
    dict with, per load, ``predicted_deg``, ``measured_deg``, ``peak_mismatch_nm``; and, from no load to the
    maximum load, the error growth of ours and the paper's and the payload mass at our payload place that would
    give the paper's growth (the prediction is linear in the payload's torque), per joint.
    """
    out: dict = {"loads": []}
    pred: dict[float, np.ndarray] = {}
    for p, s in sorted(setups.items()):
        dtau = mismatch_torque(s.true_robot, s.nominal, s.reference)
        e, _ = pd_error_prediction(s.true_robot, s.nominal, s.reference, dtau=dtau)
        pred[p] = np.degrees(np.abs(e).max(axis=0))
        out["loads"].append(
            {
                "payload_kg": p,
                "predicted_deg": pred[p].tolist(),
                "measured_deg": list(measured_deg.get(p, [])),
                "paper_deg": paper_deg.get(p),
                "peak_mismatch_nm": np.abs(dtau).max(axis=0).tolist(),
            }
        )
    loads = sorted(setups)
    if len(loads) >= 2 and loads[0] == 0.0:
        lo, hi = loads[0], loads[-1]
        ours = np.asarray(measured_deg[hi]) - np.asarray(measured_deg[lo])
        out["growth"] = {"from_kg": lo, "to_kg": hi, "ours_deg": ours.tolist()}
        if paper_deg.get(lo) is not None and paper_deg.get(hi) is not None:
            paper = np.asarray(paper_deg[hi]) - np.asarray(paper_deg[lo])
            with np.errstate(divide="ignore", invalid="ignore"):
                m_eq = hi * paper / ours
            out["growth"]["paper_deg"] = paper.tolist()
            out["growth"]["equivalent_payload_kg"] = m_eq.tolist()
    return out


def one_step_gains(
    model: RobotModel, q, period: float, *, Q: float = 0.1, R: float = 1e-6, units=("si", "deg")
) -> dict[str, dict]:
    """The paper's one-step gain (Eq. 23) at rest at ``q`` on ``model``'s exact discrete A, B, per unit reading.

    In units x_s = S x (S = 1 or 180/pi): A_s = A, B_s = S B, K_s = (R + B_s' Q B_s)^-1 B_s' Q A_s, and in SI
    du = -K_s S dx, i.e. K_SI = (R / S^2 + B' Q B)^-1 B' Q A: the units only rescale R against B'QB.

    Returns
    -------
    units -> {"position_gain": diag of K_SI's position block [N m/rad], "velocity_gain": diag of its velocity block
    [N m s/rad], "BQB": diag of B_s' Q B_s, "R": R}.
    """
    from ..controllers.base import one_step_gain, state_scale

    n = model.nv
    q = np.asarray(q, dtype=float)
    v = np.zeros(n)
    A, B = model.linearize_discrete(q, v, model.rnea(q, v, v), period, "zoh")
    out = {}
    for u in units:
        S = state_scale(n, u)
        Bs = B * S[:, None]  # B_s = S B; A_s = S A S^-1 = A for one factor
        K = one_step_gain(A, Bs, Q * np.eye(2 * n), R * np.eye(n)) * S[None, :]  # K_SI = K_s S
        out[u] = {
            "position_gain": np.diag(K[:, :n]).tolist(),
            "velocity_gain": np.diag(K[:, n:]).tolist(),
            "BQB": np.diag(Bs.T @ (Q * Bs)).tolist(),
            "R": R,
        }
    return out
