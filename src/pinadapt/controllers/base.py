"""The controller interface shared by every controller, and the pieces several of them use.

A controller sees only its own *nominal* model and the reference, never the plant. Each sampling period the loop
calls ``compute(k, q, v)`` with the measured state, applies the torque through the plant (which may clip it) and
hands the applied torque back with ``observe(k, tau)``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from functools import partial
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
    #: The LQ weights and the state units, for the controllers that have them (set by their constructors).
    Q: np.ndarray
    R: np.ndarray
    units: str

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
        (the paper's Figure 2, step 3), shape (N+1, n) [N m], all samples in one call
        (:meth:`RobotModel.rnea_many`).
        """
        self.reference = reference
        self.period = reference.period
        self._same_space = self.model.nq == self.model.nv
        self.u_n = self.model.rnea_many(reference.q, reference.v, reference.a)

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

    def compute_into(self, k: int, x: np.ndarray, ff_out: np.ndarray, fb_out: np.ndarray) -> None:
        """:meth:`compute` from the stacked measured state x = [q; v] (nq + nv,), its two parts written into
        ``ff_out`` and ``fb_out`` (n,) (the closed loop's records). The default calls :meth:`compute` on views of x;
        a controller whose torques it can write straight into the outputs overrides both (see
        :func:`fills_into`): the same numbers, fewer calls.
        """
        nq = x.shape[0] - self.n
        ff_out[...], fb_out[...] = self.compute(k, x[:nq], x[nq:])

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
        if ref is None:
            raise RuntimeError(f"{self.name}: reset(reference) before compute()")
        if self._same_space:
            dq = q - ref.q[k]
        else:
            dq = self.model.difference(ref.q[k], q)
        return np.concatenate((dq, v - ref.v[k]))


def fills_into(controller: Controller) -> bool:
    """Whether ``controller.compute_into`` is its own form of ``compute``: the class in its MRO that defines
    ``compute`` defines ``compute_into`` too (so a subclass that overrides only ``compute`` is not bypassed)."""
    for cls in type(controller).__mro__:
        if "compute" in vars(cls):
            return "compute_into" in vars(cls)
    return False


def filler(controller: Controller) -> Callable[[int, np.ndarray, np.ndarray, np.ndarray], None]:
    """What a loop calls each step to have the two torques written into its rows: ``controller.compute_into`` where
    it is the controller's own form of ``compute`` (:func:`fills_into`), else the base class's, which calls
    ``compute``."""
    if fills_into(controller):
        return controller.compute_into
    return partial(Controller.compute_into, controller)


class Diagnostics(dict):
    """A controller's per-step diagnostics, of which some are computed only when first read.

    ``Diagnostics(values, lazy={"name": fn})``: the entries of ``lazy`` (those that need, e.g., an SVD per step)
    are listed among the keys from the start and computed by ``fn()`` on first access (``d[name]``, ``get``,
    ``items``, ``values``, copies, comparison, pickling); a run that never reads them never pays for them.
    """

    def __init__(self, values: dict | None = None, lazy: dict[str, Callable[[], np.ndarray]] | None = None):
        super().__init__(values or {})
        self._lazy = dict(lazy or {})
        for key in self._lazy:
            super().__setitem__(key, None)

    def _fill(self, key=None) -> None:
        for k in [key] if key is not None else list(self._lazy):
            fn = self._lazy.pop(k, None)
            if fn is not None:
                super().__setitem__(k, fn())

    def __getitem__(self, key):
        self._fill(key)
        return super().__getitem__(key)

    def __setitem__(self, key, value) -> None:
        self._lazy.pop(key, None)
        super().__setitem__(key, value)

    def __iter__(self):  # (also makes dict(d), {**d} and update(d) read through __getitem__)
        return iter(list(super().keys()))

    def get(self, key, default=None):
        return self[key] if key in self else default

    def items(self):  # type: ignore[override]
        self._fill()
        return super().items()

    def values(self):  # type: ignore[override]
        self._fill()
        return super().values()

    def pop(self, key, *default):
        self._fill(key)
        return super().pop(key, *default)

    def copy(self) -> dict:  # type: ignore[override]
        self._fill()
        return dict(super().items())

    def __eq__(self, other) -> bool:
        self._fill()
        return super().__eq__(other)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        self._fill()
        return super().__repr__()

    def __reduce__(self):
        return (dict, (self.copy(),))


def one_step_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The paper's Eq. (23): K = (R + B' Q B)^-1 B' Q A, the minimizer of J_2 (Eq. 21) for u = -K x.

    Setting dJ_2/du = B' Q (A x + B u) + R u = 0 gives u = -(R + B' Q B)^-1 B' Q A x; the Hessian R + B' Q B is
    positive definite for Q >= 0, R > 0, so this is the unique minimizer.

    Shapes: A (2n, 2n), B (2n, n), Q (2n, 2n), R (n, n); K (n, 2n); or stacks A (..., 2n, 2n), B (..., 2n, n),
    K (..., n, 2n), each gain the same bits as alone.
    """
    QB = Q @ B
    QBt = np.swapaxes(QB, -1, -2)
    return np.linalg.solve(R + np.swapaxes(B, -1, -2) @ QB, QBt @ A)


def one_step_cost(A, B, Q, R, x: np.ndarray, u: np.ndarray) -> float:
    """The one-step criterion J_2 = 1/2 [x(k+1)' Q x(k+1) + u' R u] with x(k+1) = A x + B u (Eq. 21)."""
    x1 = A @ x + B @ u
    return 0.5 * float(x1 @ Q @ x1 + u @ R @ u)


def riccati_step(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, P_next: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """One backward step of the finite-horizon LQ, the paper's Eqs. (18)-(19).

    K(k) = (R + B' P(k+1) B)^-1 B' P(k+1) A  (Eq. 18) and P(k) = A' P(k+1) A + Q - A' P(k+1) B K(k)  (Eq. 19).
    (The printed Eq. (19) reads ``B' P(k+1) A K(k)``, whose shapes do not multiply; ``A' P(k+1) B K(k)`` is
    the standard form.) Iterated from P(N) = S (Eq. 20) down to k = 0.

    Both come from one product: with G = [A B] and M = G' P(k+1) G + diag(Q, R), whose blocks are
    M_11 = A' P A + Q, M_12 = A' P B, M_21 = B' P A and M_22 = R + B' P B, K = M_22^-1 M_21 and
    P(k) = M_11 - M_12 K (the Schur complement of M_22), re-symmetrized as (P + P') / 2. The step of
    :func:`backward_riccati`, the same arithmetic.

    Returns K(k) (n, 2n) and P(k) (2n, 2n).
    """
    K, _, P = riccati_pass(A[None], B[None], Q, R, np.asarray(P_next, dtype=float))
    return K[0], P


def riccati_pass(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, P_end: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eqs. (18)-(19) backward from P(N+1) = ``P_end`` over A (N+1, p, p), B (N+1, p, n): K, P(k+1) and P(0).

    A step is seven calls on work arrays allocated once, [A(k) B(k)] and its transpose stacked for all k before
    the loop, and LAPACK's ``dgesv`` for the n x n solve (numpy's ``linalg.solve`` wrapper costs more than the
    solve at this size). The halving of the re-symmetrization is moved out of the loop without changing a bit:
    the loop carries 2 P(k) = D + D' and multiplies by G'/2 instead of G' (scaling by 2 or 1/2 is exact, so
    (G'/2) ((2 P) G) has the bits of G' (P G)), and the stack of 2 P(k+1) is halved once at the end.
    """
    from ..blas import scipy_linalg

    gesv = scipy_linalg().lapack.dgesv
    N1, p, n = B.shape
    G = np.concatenate((A, B), axis=2)  # (N+1, p, p + n)
    Gt_half = np.swapaxes(G, 1, 2) * 0.5  # G'/2, contiguous (exact)
    QR = np.zeros((p + n, p + n))
    QR[:p, :p], QR[p:, p:] = Q, R
    PG, M, MK, D = np.empty((p, p + n)), np.empty((p + n, p + n)), np.empty((p, p)), np.empty((p, p))
    M11, M12, M21, M22 = M[:p, :p], M[:p, p:], M[p:, :p], M[p:, p:]
    Dt = D.T
    P2 = np.empty((N1 + 1, p, p))  # 2 P(0), 2 P(1), ..., 2 P(N+1)
    P2[-1] = P_end
    P2[-1] *= 2.0
    K: list[np.ndarray] = []
    dot, subtract, add = np.dot, np.subtract, np.add
    for G_k, Gt_k, P1, P in zip(G[::-1], Gt_half[::-1], P2[:0:-1], P2[-2::-1], strict=True):
        dot(P1, G_k, out=PG)  # 2 P(k+1) G
        dot(Gt_k, PG, out=M)  # G' P(k+1) G, the bits of G' (P(k+1) G)
        M += QR  # M = G' P(k+1) G + diag(Q, R)
        _, _, x, info = gesv(M22, M21)  # Eq. (18): K = (R + B' P B)^-1 B' P A
        if info:
            raise np.linalg.LinAlgError(f"R + B' P(k+1) B is singular (LAPACK dgesv info {info})")
        K.append(x)
        dot(M12, x, out=MK)
        subtract(M11, MK, out=D)  # Eq. (19): P(k) = A' P A + Q - A' P B K
        add(D, Dt, out=P)  # re-symmetrized: 2 P(k) = P + P'
    P2 *= 0.5
    return np.array(K[::-1]), P2[1:], P2[0]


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
    K, P_next, _ = riccati_pass(A, B, Q, R, solve_dare(A[-1], B[-1], Q, R))  # S of Eq. (20)
    return K, P_next


def solve_dare(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The stationary cost-to-go P of the discrete LQ on a constant (A, B) (scipy's DARE solver), (2n, 2n)."""
    from ..blas import scipy_linalg

    return scipy_linalg().solve_discrete_are(A, B, Q, R)
