"""The perturbation model of the paper's Eqs. (5)-(6): linearized dynamics and their discretization.

:func:`linearize_many` takes Pinocchio's analytic ABA derivatives along a trajectory (the continuous-time A_c, B_c
of Eq. (5), in the tangent space); :func:`discretize` holds the input over a period, by Euler as the paper's
Eq. (6) or by an exact zero-order hold. :meth:`pinadapt.RobotModel.linearize` and
:meth:`pinadapt.RobotModel.linearize_discrete` are the per-robot entry points.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from . import validation as val
from .blas import scipy_linalg

#: Methods of :func:`discretize`.
DISCRETIZATIONS = ("euler", "zoh")


def linearize_many(
    model: pin.Model, data: pin.Data, qs: np.ndarray, vs: np.ndarray, taus: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The continuous-time perturbation model (Eq. (5)) at K points (q_i, v_i, tau_i).

    ``d/dt dx = A_c dx + B_c du`` with ``dx = [dq; dv]`` in the tangent space,
    ``A_c = [[0, I], [d(aba)/dq, d(aba)/dv]]`` and ``B_c = [[0], [M(q)^-1]]``.

    Parameters
    ----------
    model : pin.Model
        The arm.
    data : pin.Data
        Its work space (overwritten).
    qs : (K, nq) ndarray
        Configurations [rad, m].
    vs : (K, nv) ndarray
        Velocities [rad/s, m/s].
    taus : (K, nv) ndarray
        Joint torques [N m, N].

    Returns
    -------
    A_c : (K, 2 nv, 2 nv) ndarray
        State matrices [1/s].
    B_c : (K, 2 nv, nv) ndarray
        Input matrices (inverse mass matrices in the lower block).
    """
    n, K = model.nv, len(qs)
    A_c = np.zeros((K, 2 * n, 2 * n))
    A_c[:, :n, n:] = np.eye(n)
    Minv = np.empty((K, n, n))
    for i in range(K):
        pin.computeABADerivatives(model, data, qs[i], vs[i], taus[i])
        # The arrays are views into data: copy them before the next call overwrites them.
        A_c[i, n:, :n] = data.ddq_dq
        A_c[i, n:, n:] = data.ddq_dv
        Minv[i] = data.Minv
    B_c = np.zeros((K, 2 * n, n))
    B_c[:, n:, :] = np.triu(Minv) + np.swapaxes(np.triu(Minv, 1), 1, 2)  # only the upper triangle is guaranteed
    return A_c, B_c


def discretize(A_c: np.ndarray, B_c: np.ndarray, period: float, method: str = "zoh") -> tuple[np.ndarray, np.ndarray]:
    """Discretize ``d/dt x = A_c x + B_c u`` over a period T with the input held.

    ``euler``: the paper's Eq. (6), ``A = I + T A_c``, ``B = T B_c``.
    ``zoh``: exact, ``[[A, B], [0, I]] = expm(T [[A_c, B_c], [0, 0]])``.

    Parameters
    ----------
    A_c : (..., p, p) ndarray
        Continuous-time state matrix [1/s]; a stack is discretized at once (one stacked ``scipy.linalg.expm``,
        which gives every matrix bit for bit what it gives it alone).
    B_c : (..., p, m) ndarray
        Continuous-time input matrix (state units per input unit and second).
    period : float
        Sampling period T [s], > 0.
    method : str
        ``zoh`` (exact for a held input) or ``euler`` (the paper's first-order form).

    Returns
    -------
    A : (..., p, p) ndarray
        Discrete state matrix (dimensionless).
    B : (..., p, m) ndarray
        Discrete input matrix (state units per input unit).
    """
    T = val.positive("period", period)
    val.choice("discretization", method, DISCRETIZATIONS)
    p, m = B_c.shape[-2:]
    if method == "euler":
        return np.eye(p) + T * A_c, T * B_c
    blk = np.zeros(A_c.shape[:-2] + (p + m, p + m))
    blk[..., :p, :p] = A_c
    blk[..., :p, p:] = B_c
    E = scipy_linalg().expm(T * blk)
    return E[..., :p, :p].copy(), E[..., :p, p:].copy()


__all__ = ["DISCRETIZATIONS", "discretize", "linearize_many"]
