"""The perturbation model of the paper's Eqs. (5)-(6): linearized dynamics and their discretization.

:func:`linearize_many` takes Pinocchio's analytic ABA derivatives along a trajectory (the continuous-time A_c, B_c
of Eq. (5), in the tangent space); :func:`discretize` holds the input over a period, by Euler as the paper's
Eq. (6) or by an exact zero-order hold. :meth:`pinadapt.RobotModel.linearize` and
:meth:`pinadapt.RobotModel.linearize_discrete` are the per-robot entry points.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from . import validation as val
from .exceptions import InvalidParameterError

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
    B_c = np.zeros((K, 2 * n, n))
    lower_q, lower_v, Minv = A_c[:, n:, :n], A_c[:, n:, n:], B_c[:, n:, :]
    derivatives = pin.computeABADerivatives
    for i, (q, v, tau) in enumerate(zip(qs, vs, taus, strict=True)):
        # The arrays are views into data: copy them before the next call overwrites them. (The C++ algorithm fills
        # the upper triangle of M^-1; the Python binding mirrors it into the lower one: tests/test_model.py.)
        lower_q[i], lower_v[i], Minv[i] = derivatives(model, data, q, v, tau)
    return A_c, B_c


def discretize(A_c: np.ndarray, B_c: np.ndarray, period: float, method: str = "zoh") -> tuple[np.ndarray, np.ndarray]:
    """Discretize ``d/dt x = A_c x + B_c u`` over a period T with the input held.

    ``euler``: the paper's Eq. (6), ``A = I + T A_c``, ``B = T B_c``.
    ``zoh``: exact, ``[[A, B], [0, I]] = exp(T [[A_c, B_c], [0, 0]])``, by :func:`zoh_series`.

    Parameters
    ----------
    A_c : (..., p, p) ndarray
        Continuous-time state matrix [1/s]; a stack is discretized at once, each matrix to the bits it gets alone.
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
    if method == "euler":
        return np.eye(A_c.shape[-1]) + T * A_c, T * B_c
    return zoh_series(A_c, B_c, T)


#: Unit roundoff of float64, the bound :func:`zoh_series` puts on its truncation error (relative, 1-norm).
UNIT_ROUNDOFF = 2.0**-53
#: Largest 1-norm of T [A_c B_c] summed directly; a larger one is scaled by 2^-s to it and squared back s times.
SERIES_NORM = 1.0
#: Most terms of the series (enough for a 1-norm of SERIES_NORM: 1 / 19! < 2^-53 / 3).
SERIES_TERMS = 18


def series_terms(theta: np.ndarray) -> np.ndarray:
    """The fewest terms m of the exponential's Taylor series whose truncation error is below 2^-53 (relative).

    For ||X|| = theta <= 1 (any submultiplicative norm), the remainder after the term X^m / m! is at most
    theta^(m+1) / (m+1)! / (1 - theta / (m+2)), and ||exp(X)|| >= exp(-theta); m is the smallest with
    theta^(m+1) / (m+1)! / (1 - theta / (m+2)) * exp(theta) <= 2^-53 (SERIES_TERMS when none below it is).
    """
    theta = np.asarray(theta, dtype=float)
    shape = (slice(None),) + (None,) * theta.ndim
    j = _CANDIDATES[shape]  # candidate m = 1..SERIES_TERMS - 1
    power = np.power(theta, j + 1)  # theta^(m+1) for all m at once (pow, as theta ** (m+1) is for m + 1 > 2)
    if SERIES_TERMS > 1:
        power[0] = theta**2  # (numpy squares for the exponent 2)
    bound = power / _FACTORIALS[shape] / (1.0 - theta / (j + 2)) * np.exp(theta)
    ok = bound <= UNIT_ROUNDOFF
    return np.where(ok.any(axis=0), np.argmax(ok, axis=0) + 1, SERIES_TERMS)


#: The candidate numbers of terms of :func:`series_terms` and the factorials (m + 1)! of its bound (exact floats).
_CANDIDATES = np.arange(1, SERIES_TERMS)
_FACTORIALS = np.array([float(math.factorial(k + 1)) for k in range(1, SERIES_TERMS)])


def zoh_series(A_c: np.ndarray, B_c: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """The exact ZOH discretization ``[A B] = [I 0] exp(T [[A_c, B_c], [0, 0]])`` of stacks, by the Taylor series.

    With X = T [A_c B_c] (the top rows of the block, whose bottom rows are zero), the top rows W = [A B] of
    exp(X) = sum_j X^j / j! are summed by Horner's rule on those rows alone,
    W <- [I 0] + (X_A W + [0 X_B]) / j for j = m, ..., 1 from W = [I 0], where X_A, X_B are the blocks of X.
    Each matrix gets its own number of terms m (:func:`series_terms`, truncation error <= 2^-53 relative in the
    1-norm) and, when ||X||_1 > 1, its own scaling X / 2^s with s squarings [A B] <- [A^2, A B + B] after;
    matrices are grouped by (m, s), so each comes out with the bits it would have alone.
    Checked against ``scipy.linalg.expm`` to 1e-12 relative (``tests/test_model.py``); the rounding of the sum
    itself is of the order of m 2^-53.

    Parameters
    ----------
    A_c : (..., p, p), B_c : (..., p, n); T : the period [s].

    Returns
    -------
    A : (..., p, p), B : (..., p, n).
    """
    p, n = B_c.shape[-2:]
    lead = A_c.shape[:-2]
    X = np.concatenate((A_c, B_c), axis=-1).reshape((-1, p, p + n)) * T  # (K, p, p + n)
    norm = _norm_1(X)  # ||X||_1 of [[X], [0]]
    if not np.isfinite(norm).all():
        raise InvalidParameterError("A_c, B_c", "non-finite", "the matrices to discretize must be finite")
    if len(X) and norm.max() > SERIES_NORM:
        with np.errstate(divide="ignore"):
            s = np.maximum(0, np.ceil(np.log2(np.maximum(norm, 1e-300) / SERIES_NORM))).astype(int)
        m = series_terms(norm / 2.0**s)
        keys = np.unique(m * 4096 + s)
    else:  # no scaling (s = 0 and norm / 2^0 is norm): the common case, a few calls fewer
        s, m = None, series_terms(norm)
        keys = np.unique(m)
    XB0 = X.copy()  # [0 X_B]: added whole, a contiguous sum (0 + w is w; the zeros' signs are reset by + [I 0])
    XB0[:, :, :p] = 0.0
    if len(keys) == 1:  # one group: every matrix in place, no gathering
        mj, sj = divmod(int(keys[0]), 4096) if s is not None else (int(keys[0]), 0)
        return _split(_series_group(X, XB0, mj, sj, p), lead, p)
    W = np.empty_like(X)
    for key in keys:
        mj, sj = divmod(int(key), 4096) if s is not None else (int(key), 0)
        idx = np.flatnonzero((m * 4096 + s if s is not None else m) == key)
        W[idx] = _series_group(X[idx], XB0[idx], mj, sj, p)
    return _split(W, lead, p)


def _norm_1(X: np.ndarray) -> np.ndarray:
    """(K,) the largest column sum of |X| of each (p, w) matrix of the stack X (K, p, w).

    The rows are added in order, as numpy's reduction over that axis adds them (the same bits); a long stack adds
    them row by row, one call per row instead of one inner loop per column of each matrix."""
    if not len(X):
        return np.zeros(0)
    a = np.abs(X)
    if len(X) <= 16:
        return a.sum(axis=1).max(axis=1)
    col = a[:, 0].copy()
    for i in range(1, X.shape[1]):
        col += a[:, i]
    return col.max(axis=1)


def _series_group(X: np.ndarray, XB0: np.ndarray, m: int, s: int, p: int) -> np.ndarray:
    """The top rows [A B] of exp of the (K, p, p + n) stack X, each with m terms and s squarings (Horner's rule on
    X / 2^s; XB0 is X with its first p columns zeroed). Every matrix gets the bits it gets alone."""
    if s:
        X, XB0 = X / 2.0**s, XB0 / 2.0**s  # (exact: a power of two; 0 / 2^s is 0)
    XA = X[:, :, :p]
    eye = _eye(p, X.shape[2])
    W = X / m
    W += eye  # j = m: [I 0] + X / m
    spare = np.empty_like(W)  # the products alternate between two buffers: no new array per term
    for j in range(m - 1, 0, -1):
        W, spare = np.matmul(XA, W, out=spare), W
        W += XB0
        W /= j
        W += eye
    for _ in range(s):  # exp(X) = exp(X / 2^s)^(2^s): [A B]^2 = [A^2, A B + B]
        sq = np.matmul(W[:, :, :p], W)
        sq[:, :, p:] += W[:, :, p:]
        W = sq
    return W


def _eye(p: int, w: int, _cache: dict = {}) -> np.ndarray:  # noqa: B006 - a cache of read-only constants
    """[I 0], (p, w), read-only."""
    eye = _cache.get((p, w))
    if eye is None:
        eye = np.eye(p, w)
        eye.flags.writeable = False
        _cache[(p, w)] = eye
    return eye


def _split(W: np.ndarray, lead: tuple, p: int) -> tuple[np.ndarray, np.ndarray]:
    W = W.reshape(lead + W.shape[1:])
    return W[..., :p].copy(), W[..., p:].copy()


__all__ = [
    "DISCRETIZATIONS",
    "SERIES_TERMS",
    "UNIT_ROUNDOFF",
    "discretize",
    "linearize_many",
    "series_terms",
    "zoh_series",
]
