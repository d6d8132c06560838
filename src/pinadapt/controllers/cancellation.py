"""The cancelling input of ``adaptive-residual``'s step 4, for one sample: the input that cancels a bias in the
cost-to-go metric P (the controller itself uses a stacked form of the same least-squares problem)."""

from __future__ import annotations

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


__all__ = ["cancellation_gain", "cancelling_input"]
