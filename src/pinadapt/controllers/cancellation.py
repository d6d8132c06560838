"""The cancelling input of ``adaptive-residual``'s step 4: for one sample, the input that cancels a bias in the
cost-to-go metric P, and the stacked form the controller uses, with its guard where the identified input matrix
loses rank."""

from __future__ import annotations

import math

import numpy as np


def cancellation_gain(B: np.ndarray, P: np.ndarray) -> np.ndarray:
    """G = (B' P B)^-1 B' P, (n, 2n): du_c = -G c minimizes (B du + c)' P (B du + c).

    The residual B du_c + c is then P-orthogonal to range(B): B' P (B du_c + c) = 0.
    """
    PB = P @ B
    return np.linalg.solve(B.T @ PB, PB.T)


def cancelling_input(B: np.ndarray, P: np.ndarray, c: np.ndarray) -> np.ndarray:
    """du_c = -(B' P B)^-1 B' P c, the input that cancels the bias c in the cost-to-go metric P, (n,)."""
    return -cancellation_gain(B, P) @ c


#: The rank guard's verdict det(M) < floor is taken from the determinant's closed form (n <= 3) where
#: |det - floor| exceeds this fraction of max|M_ij|^n + |det|: more than 1e3 times the rounding of either
#: determinant (the closed form's a few 1e-16 max|M_ij|^n; LAPACK's LU with partial pivoting, whose growth factor is at
#: most 2^(n-1), ~1e-13 max|M_ij|^n, and its sign exp(sum log|u_ii|) a few 1e-16 |log det| |det|), so that it is
#: the verdict of ``np.linalg.det``; closer to the floor (or non-finite, or out of scale) ``np.linalg.det`` decides.
DET_MARGIN = 1e-9


def det_below(M: np.ndarray, n: int, floor: float) -> bool:
    """Whether det(M[:n, :n]) < ``floor``, the verdict of ``np.linalg.det(M[:n, :n]) < floor`` (see
    :data:`DET_MARGIN`; for n <= 3 mostly without the LU factorisation, a tenth of its cost)."""
    if n <= 3:
        rows = M.tolist()
        if n == 3:
            (a, b, c), (d, e, f), (g, h, i) = rows[0][:3], rows[1][:3], rows[2][:3]
            det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
            big = max(map(abs, (a, b, c, d, e, f, g, h, i))) ** 3
        elif n == 2:
            (a, b), (c, d) = rows[0][:2], rows[1][:2]
            det, big = a * d - b * c, max(abs(a), abs(b), abs(c), abs(d)) ** 2
        else:
            det = rows[0][0]
            big = abs(det)
        if 1e-300 < big < 1e300 and abs(det - floor) > DET_MARGIN * (big + abs(det)):  # (False for NaN)
            return det < floor
    return bool(np.linalg.det(M[:n, :n]) < floor)


def stacked_cancellation(
    E: np.ndarray, P_next: np.ndarray, minus_G: np.ndarray, det_floor: float | None = None
) -> tuple[np.ndarray, str]:
    """du_c = -(B_e' P B_e)^-1 B_e' P c_e from E = [B_e -c_e] (2n, n+1) and P = P(k+1): (du_c (n,), how).

    ``E' P E`` holds both B_e' P B_e and B_e' P c_e (one product pair and one n x n solve); ``how`` is
    ``"solved"``. With ``det_floor`` (rho det(B' P B) of the nominal B) the rank guard: where
    det(B_e' P B_e) < det_floor, B_e has (nearly) lost rank in the metric P, and c_e is cancelled through the
    nominal B instead, du_c = -G c_e with ``minus_G`` = -G (n, 2n) (``"guarded"``). Where B_e' P B_e is singular
    (an identified input gain of ~0: the arm does not respond to its torque, as when it is held) and c_e is finite,
    the same fallback (``"singular"``).
    """
    n = E.shape[1] - 1
    M = E.T.dot(P_next.dot(E))  # [B_e -c_e]' P(k+1) [B_e -c_e], (n+1, n+1)
    if det_floor is not None and det_below(M, n, det_floor):
        return minus_G.dot(-E[:, n]), "guarded"
    try:
        du_c = np.linalg.solve(M[:n, :n], M[:n, n])
    except np.linalg.LinAlgError:
        du_c = np.full(n, np.nan)
    if not math.isfinite(sum(du_c.tolist())) and math.isfinite(sum(E[:, n].tolist())):
        return minus_G.dot(-E[:, n]), "singular"
    return du_c, "solved"


__all__ = ["DET_MARGIN", "cancellation_gain", "cancelling_input", "det_below", "stacked_cancellation"]
