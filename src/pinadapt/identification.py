"""Recursive least squares with a forgetting factor: the paper's Eqs. (9)-(15), vectorized.

The perturbation model x(k+1) = A x(k) + B u(k) (Eq. 6) has p = 2n output rows, each
``y_l(k+1) = phi_k' theta_l`` (Eq. 13) with the *same* regressor ``phi_k = [x(k); u(k)]`` (Eq. 11). Because the
regressor is shared, all rows share one covariance P (3n x 3n) and the 6n^2 parameters update together: the
parameter matrix ``Theta = [theta_1 ... theta_p] = [A B]'`` (3n x 2n) takes one rank-one correction per step.

Eq. (14): theta_l <- theta_l - P phi (phi' P phi + r)^-1 (phi' theta_l - y_l)
Eq. (15): P <- (P - P phi (phi' P phi + r)^-1 phi' P) / r

With r < 1 and poor excitation P grows without bound (covariance windup): ``guard`` keeps it in check.
"""

from __future__ import annotations

import numpy as np

from . import validation as val
from .exceptions import DivergenceError, InvalidParameterError

#: Covariance guards: ``none`` (the paper), ``trace`` (scale P so that trace(P) <= trace_max), ``eig``
#: (clip P's eigenvalues at trace_max / dim; kept for comparison: fragile, see the README).
GUARDS = ("none", "trace", "eig")


class RecursiveLeastSquares:
    """Multi-output RLS with a shared regressor.

    Parameters
    ----------
    Theta0 : (m, p) initial parameters; predictions are ``Theta' phi`` with phi of length m.
    P0 : float, (m,) or (m, m), initial covariance (positive definite).
    forgetting : float in (0, 1], the paper's r.
    guard : one of :data:`GUARDS`.
    trace_max : float, bound of the guard (default trace(P0)).
    """

    def __init__(self, Theta0, P0, forgetting: float = 0.95, guard: str = "none", trace_max: float | None = None):
        Theta0 = np.asarray(Theta0, dtype=float)
        if Theta0.ndim != 2:
            raise InvalidParameterError("Theta0", Theta0, f"expected a matrix, got shape {Theta0.shape}")
        m, _ = Theta0.shape
        self.Theta0 = val.matrix("Theta0", Theta0, Theta0.shape).copy()
        self.P0 = val.weight("P0", P0, m)
        self.r = val.scalar("forgetting factor", forgetting, low=0.0, high=1.0, low_open=True)
        self.guard = val.choice("covariance guard", guard, GUARDS)
        self.trace_max = float(np.trace(self.P0)) if trace_max is None else val.positive("trace_max", trace_max)
        self.reset()

    def reset(self) -> None:
        self.Theta = self.Theta0.copy()
        self.P = self.P0.copy()
        self.updates = 0

    def predict(self, phi: np.ndarray) -> np.ndarray:
        """Theta' phi: the model's output for regressor phi."""
        return self.Theta.T @ phi

    def update(self, phi: np.ndarray, y: np.ndarray) -> np.ndarray:
        """One step of Eqs. (14)-(15) for all outputs at once; returns the prediction error (before the update)."""
        P, r = self.P, self.r
        Pphi = P @ phi  # (m,)
        denom = phi @ Pphi + r  # phi' P phi + r
        g = Pphi / denom  # gain vector
        err = self.Theta.T @ phi - y  # phi' theta_l - y_l, for every l
        self.Theta -= np.outer(g, err)  # Eq. (14)
        P = (P - np.outer(g, Pphi)) / r  # Eq. (15)
        P = 0.5 * (P + P.T)
        if self.guard == "trace":
            tr = np.trace(P)
            if tr > self.trace_max:
                P *= self.trace_max / tr
        elif self.guard == "eig":
            w, V = np.linalg.eigh(P)
            cap = self.trace_max / P.shape[0]
            if w.max() > cap:
                P = (V * np.minimum(w, cap)) @ V.T
        self.P = P
        self.updates += 1
        if not np.isfinite(denom) or not np.isfinite(P[0, 0]):
            raise DivergenceError(
                self.updates, f"RLS covariance overflowed (trace(P) = {np.trace(P):.3g}, forgetting {r:g})"
            )
        return -err


def perturbation_rls(
    n: int,
    *,
    A0: float | np.ndarray = 0.5,
    B0: np.ndarray | None = None,
    P0: float = 1500.0,
    forgetting: float = 0.95,
    guard: str = "none",
    trace_max: float | None = None,
) -> RecursiveLeastSquares:
    """The paper's identifier of x(k+1) = A x(k) + B u(k) for an n-joint arm.

    Defaults are the paper's: A(0) = 0.5 I (2n x 2n), B(0) = [0; I], P(0) = 1500 I (3n x 3n), r = 0.95.
    """
    p = 2 * n
    A0 = np.eye(p) * float(A0) if np.ndim(A0) == 0 else val.matrix("A0", A0, (p, p))
    if B0 is None:
        B0 = np.vstack((np.zeros((n, n)), np.eye(n)))
    B0 = val.matrix("B0", B0, (p, n))
    Theta0 = np.vstack((A0.T, B0.T))  # (3n, 2n): column l holds row l of [A B]
    return RecursiveLeastSquares(Theta0, P0, forgetting, guard, trace_max)


def split_AB(Theta: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A (2n, 2n) and B (2n, n) from the stacked parameters Theta = [A B]' (3n, 2n)."""
    AB = Theta.T
    return AB[:, : 2 * n], AB[:, 2 * n :]
