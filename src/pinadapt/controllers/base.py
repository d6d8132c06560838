"""The controller interface shared by every controller, and the pieces several of them use.

A controller sees only its own *nominal* model and the reference, never the plant. Each sampling period the loop
calls ``compute(k, q, v)`` with the measured state, applies the torque through the plant (which may clip it) and
hands the applied torque back with ``observe(k, tau)``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np

from .. import validation as val
from ..model import RobotModel
from ..trajectory import Reference

#: Units of the perturbation state x = [dq; dv] seen by the identification and the LQ criteria.
UNITS = ("si", "deg")


def state_scale(n: int, units: str) -> np.ndarray:
    """(2n,) factors from SI (rad, rad/s) to the controller's units (``si``: 1; ``deg``: 180/pi)."""
    val.choice("units", units, UNITS)
    return np.full(2 * n, 1.0 if units == "si" else 180.0 / math.pi)


class Controller(ABC):
    """Base class: the nominal model, the reference and the nominal torques along it.

    Parameters
    ----------
    model : RobotModel
        The controller's nominal model (inertia errors, no payload).
    """

    #: Registry name (``--controller``).
    name: ClassVar[str] = ""

    def __init__(self, model: RobotModel):
        if not isinstance(model, RobotModel):
            raise TypeError(f"model must be a RobotModel, got {type(model).__name__}")
        self.model = model
        self.n = model.nv
        self.reference: Reference | None = None

    # ------------------------------------------------------------------ interface
    def reset(self, reference: Reference) -> None:
        """Prepare a run along ``reference``: precompute what depends only on it.

        The base class stores the nominal torques u_n(k) = RNEA(q_d(k), qd_d(k), qdd_d(k)) of the nominal model
        (the paper's Figure 2, step 3), shape (N+1, n) [N m].
        """
        self.reference = reference
        self.period = reference.period
        self._same_space = self.model.nq == self.model.nv
        self.u_n = np.array(
            [self.model.rnea(reference.q[k], reference.v[k], reference.a[k]) for k in range(len(reference.t))]
        )

    def replan(self, reference: Reference) -> None:
        """Switch to a new reference mid-run, keeping what has been learned (default: a :meth:`reset`).

        Identifying controllers override it to keep their estimate and its covariance; the first step on the new
        reference then makes no identification update (its previous sample belongs to the old reference).
        """
        self.reset(reference)

    @abstractmethod
    def compute(self, k: int, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Torque at step k from the measured state.

        Returns
        -------
        tau_ff : (n,) nominal (feed-forward) part [N m]
        tau_fb : (n,) variational (feedback) part [N m]; the command is their sum.
        """

    def observe(self, k: int, tau: np.ndarray) -> None:  # noqa: B027 - optional hook
        """The torque actually applied at step k (after saturation). Default: ignored."""

    def diagnostics(self) -> dict[str, np.ndarray]:
        """Per-step arrays of the last run (leading axis N)."""
        return {}

    def settings(self) -> dict:
        """The controller's parameters, JSON-able."""
        return {"controller": self.name}

    def _weights_settings(self) -> dict:
        """The name, the state units and the diagonals of the LQ weights Q, R (controllers that have them)."""
        return {
            "controller": self.name,
            "units": self.units,
            "Q": np.diag(self.Q).tolist(),
            "R": np.diag(self.R).tolist(),
        }

    # ------------------------------------------------------------------ helpers
    def deviation(self, k: int, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The paper's perturbation state dx(k) = x(k) - x_n(k) = [q (-) q_d; v - v_d], (2n,) in SI."""
        ref = self.reference
        if self._same_space:
            dq = q - ref.q[k]
        else:
            dq = self.model.difference(ref.q[k], q)
        return np.concatenate((dq, v - ref.v[k]))


def one_step_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The paper's Eq. (23): K = (R + B' Q B)^-1 B' Q A, the minimizer of J_2 (Eq. 21) for u = -K x.

    Setting dJ_2/du = B' Q (A x + B u) + R u = 0 gives u = -(R + B' Q B)^-1 B' Q A x; the Hessian R + B' Q B is
    positive definite for Q >= 0, R > 0, so this is the unique minimizer.

    Shapes: A (2n, 2n), B (2n, n), Q (2n, 2n), R (n, n); K (n, 2n).
    """
    QB = Q @ B
    return np.linalg.solve(R + B.T @ QB, QB.T @ A)


def one_step_cost(A, B, Q, R, x: np.ndarray, u: np.ndarray) -> float:
    """The one-step criterion J_2 = 1/2 [x(k+1)' Q x(k+1) + u' R u] with x(k+1) = A x + B u (Eq. 21)."""
    x1 = A @ x + B @ u
    return 0.5 * float(x1 @ Q @ x1 + u @ R @ u)


def riccati_step(A, B, Q, R, P_next) -> tuple[np.ndarray, np.ndarray]:
    """One backward step of the finite-horizon LQ, the paper's Eqs. (18)-(19).

    K(k) = (R + B' P(k+1) B)^-1 B' P(k+1) A  (Eq. 18) and P(k) = A' P(k+1) A + Q - A' P(k+1) B K(k)  (Eq. 19).
    (The printed Eq. (19) reads ``B' P(k+1) A K(k)``, whose shapes do not multiply; ``A' P(k+1) B K(k)`` is
    the standard form.) Iterated from P(N) = S (Eq. 20) down to k = 0.

    Returns K(k) (n, 2n) and P(k) (2n, 2n), symmetrized.
    """
    PB = P_next @ B
    K = np.linalg.solve(R + B.T @ PB, PB.T @ A)  # Eq. (18)
    P = A.T @ P_next @ A + Q - A.T @ PB @ K  # Eq. (19)
    return K, 0.5 * (P + P.T)


def backward_riccati(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The finite-horizon time-varying LQ (Eqs. 16-20) along a sequence A(k), B(k), k = 0..N.

    The terminal weight S of Eq. (20) is the stationary (DARE) solution for (A(N), B(N)), so the gain at the end is
    the stationary gain of the final sample; then :func:`riccati_step` backward from k = N to 0.

    Parameters
    ----------
    A : (N+1, 2n, 2n), B : (N+1, 2n, n), Q : (2n, 2n), R : (n, n), in consistent units.

    Returns
    -------
    K : (N+1, n, 2n), the gains of Eq. (18); P_next : (N+1, 2n, 2n), P(k+1), the cost-to-go after step k
    (P_next[N] = S).
    """
    import scipy.linalg

    N1, p, n = B.shape
    P = scipy.linalg.solve_discrete_are(A[-1], B[-1], Q, R)  # S of Eq. (20)
    K = np.empty((N1, n, p))
    P_next = np.empty((N1, p, p))
    for k in range(N1 - 1, -1, -1):  # Eqs. (18)-(19), backward
        P_next[k] = P
        K[k], P = riccati_step(A[k], B[k], Q, R, P)
    return K, P_next


def cancellation_gain(B: np.ndarray, P: np.ndarray) -> np.ndarray:
    """G = (B' P B)^-1 B' P, (n, 2n): du_c = -G c minimizes (B du + c)' P (B du + c).

    The residual B du_c + c is then P-orthogonal to range(B): B' P (B du_c + c) = 0.
    """
    PB = P @ B
    return np.linalg.solve(B.T @ PB, PB.T)


def cancelling_input(B: np.ndarray, P: np.ndarray, c: np.ndarray) -> np.ndarray:
    """du_c = -(B' P B)^-1 B' P c, the input that cancels the bias c in the cost-to-go metric P, (n,)."""
    return -cancellation_gain(B, P) @ c
