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

    A step is four BLAS/LAPACK calls (scipy's f2py wrappers, on Fortran-ordered work arrays allocated once, so
    nothing is copied but one block): with the input first, H = [B A] and
    M = H' P(k+1) H + diag(R, Q) = [[R + B'PB, B'PA], [A'PB, A'PA + Q]] (``dsymm`` for H' P, which reads the upper
    triangle of P; ``dgemm`` adding (H' P) H onto diag(R, Q) in place), then one Cholesky factorization of M in place
    (``dpotrf``), M = U'U with U = [[U1, U12], [0, U2]]: U1'U1 = R + B'PB and U1'U12 = B'PA, so
    K = U1^-1 U12 (Eq. 18), and U2'U2 = A'PA + Q - A'PB (R + B'PB)^-1 B'PA = P(k) (Eq. 19, the Schur complement),
    formed by ``dsyrk`` (the upper triangle, so P(k) is symmetric by construction). The gains are one back
    substitution over the whole stack after the loop. M is positive definite for Q, R > 0, so a failed
    factorization means a non-finite or numerically indefinite M, and raises.

    Against the standard form run in 80-bit long double, the gains are off by 1e-15 to 7e-13 relative on the
    three arms (``scripts/reset_comparison.py accuracy``), as those of the standard form (3 calls fewer than its
    seven). A pass started from its own P(0) continues it bit for bit (a chunked pass is the pass).
    """
    from ..blas import scipy_linalg

    linalg = scipy_linalg()
    symm, gemm, syrk, potrf = linalg.blas.dsymm, linalg.blas.dgemm, linalg.blas.dsyrk, linalg.lapack.dpotrf
    N1, p, n = B.shape
    w = n + p
    H = np.concatenate((B, A), axis=2)  # (N+1, p, w): H(k) = [B A], so H(k).T is H(k)' in Fortran order
    RQ = np.zeros((w, w))
    RQ[:n, :n], RQ[n:, n:] = R, Q  # diag(R, Q) (symmetric, so its own Fortran order)
    Mt = np.empty((N1, w, w))  # Mt[k] = M(k)' in C order: M(k) in Fortran order, diag(R, Q) until the step
    Mt[...] = RQ
    Pt = np.zeros((N1 + 1, p, p))  # P(k) in Fortran order, its upper triangle (lower zeros)
    Pt[N1] = P_end
    Ht, M, P_out = np.swapaxes(H, 1, 2), np.swapaxes(Mt, 1, 2), np.swapaxes(Pt, 1, 2)
    P = P_out[N1]
    for Ht_k, M_k, U2_k, P_k in zip(Ht[::-1], M[::-1], M[::-1, n:, n:], P_out[-2::-1], strict=True):
        # (positional flags: f2py parses keywords more slowly)
        HP = symm(1.0, P, Ht_k, 0.0, None, 1)  # H' P(k+1) (side: right)
        gemm(1.0, HP, Ht_k, 1.0, M_k, 0, 1, 1)  # M = (H' P) H + diag(R, Q) in place (trans_b, overwrite_c)
        _, info = potrf(M_k, 0, 1, 1)  # M = U'U in place, the strict lower triangle zeroed (upper, clean)
        if info:
            what = "R + B' P(k+1) B" if info <= n else "P(k)"
            raise np.linalg.LinAlgError(f"{what} is not positive definite (LAPACK dpotrf info {info})")
        P = syrk(1.0, U2_k, 0.0, P_k, 1, 0, 1)  # P(k) = U2' U2 (Eq. 19), its upper triangle, in place
    # The first n rows of every factor, [U1 U12], gathered once with the samples innermost: (n, w, N+1)
    rows = np.ascontiguousarray(Mt[:, :, :n].transpose(2, 1, 0))
    K = _back_substitution(rows[:, :n], np.ascontiguousarray(rows[:, n:]))  # Eq. (18): K = U1^-1 U12
    P_sym = P_out + Pt  # upper + its transpose (zeros below), the diagonal doubled (exactly) ...
    diagonal = np.einsum("kii->ki", P_sym)
    diagonal[...] = np.einsum("kii->ki", P_out)  # ... and set back
    P_sym[N1] = P_end
    return K, P_sym[1:], P_sym[0]


def _back_substitution(U_rows: np.ndarray, X: np.ndarray) -> np.ndarray:
    """U^-1 X with U_rows[i, j] the (N,) entries (i, j) of the upper-triangular U and X (n, m, N), solved in place
    from the last row up; returned as (N, n, m)."""
    n = U_rows.shape[0]
    term = np.empty_like(X[0])
    for i in range(n - 1, -1, -1):
        row = X[i]
        for j in range(i + 1, n):
            np.subtract(row, np.multiply(U_rows[i, j], X[j], out=term), out=row)
        np.divide(row, U_rows[i, i], out=row)
    return np.ascontiguousarray(X.transpose(2, 0, 1))


def cholesky_solve(S: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """X = S^-1 Y for a stack of symmetric positive definite S (N, n, n) and Y (N, n, m), and det(S) (N,): S = L L'
    (Cholesky, from the lower triangle of S), L z = Y, L' X = z, each operation on all N matrices at once (the stack
    innermost; a few n^2 numpy calls instead of one LAPACK call per matrix); det(S) = (prod_j L_jj)^2. A
    non-positive pivot raises."""
    n = S.shape[1]
    S_rows = np.ascontiguousarray(S.transpose(1, 2, 0))  # [i, j]: the (N,) entries (i, j)
    L = np.zeros_like(S_rows)  # [i, j]: the (N,) entries (i, j) of L
    for j in range(n):
        d = S_rows[j, j] - np.square(L[j, :j]).sum(axis=0) if j else S_rows[j, j].copy()
        if not np.all(d > 0.0):
            raise np.linalg.LinAlgError("a matrix of the stack is not positive definite")
        L[j, j] = np.sqrt(d)
        if j + 1 < n:
            col = S_rows[j + 1 :, j] - (L[j + 1 :, :j] * L[j, :j]).sum(axis=1) if j else S_rows[j + 1 :, j].copy()
            L[j + 1 :, j] = col / L[j, j]
    Z = np.ascontiguousarray(Y.transpose(1, 2, 0))  # (n, m, N): z, forward substitution in place
    term = np.empty_like(Z[0])
    for i in range(n):
        row = Z[i]
        for j in range(i):
            np.subtract(row, np.multiply(L[i, j], Z[j], out=term), out=row)
        np.divide(row, L[i, i], out=row)
    root_det = L[0, 0].copy()
    for j in range(1, n):
        root_det *= L[j, j]
    X = _back_substitution(np.ascontiguousarray(L.transpose(1, 0, 2)), Z)  # L' X = z (L'[i, j] = L[j, i])
    return X, np.square(root_det)


def riccati_reference(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, P_end: np.ndarray, dtype=np.longdouble
) -> tuple[np.ndarray, np.ndarray]:
    """The standard form of Eqs. (18)-(19) in ``dtype`` (default numpy's long double, 80-bit on x86): a reference
    for the accuracy of :func:`riccati_pass`, slow (numpy's own loops and a Gaussian elimination with partial
    pivoting per sample).

    M = G' P(k+1) G + diag(Q, R) with G = [A B], K = M_22^-1 M_21, P(k) = M_11 - M_12 K, re-symmetrized.
    Returns K (N+1, n, p) and P (N+2, p, p): P(0), ..., P(N+1), in ``dtype``.
    """
    N1, p, n = B.shape
    G = np.concatenate((A, B), axis=2).astype(dtype)
    QR = np.zeros((p + n, p + n), dtype)
    QR[:p, :p], QR[p:, p:] = Q, R
    P = np.asarray(P_end).astype(dtype)
    Ks, Ps = [], [P]
    for k in range(N1 - 1, -1, -1):
        M = G[k].T @ (P @ G[k]) + QR
        a, x = M[p:, p:].copy(), M[p:, :p].copy()
        for i in range(n):  # Gaussian elimination with partial pivoting
            j = i + int(np.argmax(np.abs(a[i:, i])))
            a[[i, j]], x[[i, j]] = a[[j, i]], x[[j, i]]
            f = a[i + 1 :, i] / a[i, i]
            a[i + 1 :, i:] -= f[:, None] * a[i, i:]
            x[i + 1 :] -= f[:, None] * x[i]
        for i in range(n - 1, -1, -1):
            x[i] = (x[i] - a[i, i + 1 :] @ x[i + 1 :]) / a[i, i]
        P = M[:p, :p] - M[:p, p:] @ x
        P = (P + P.T) / 2
        Ks.append(x)
        Ps.append(P)
    return np.array(Ks[::-1]).reshape(N1, n, p), np.array(Ps[::-1])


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
