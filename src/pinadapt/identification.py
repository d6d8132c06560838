"""Recursive least squares with a forgetting factor: the paper's Eqs. (9)-(15), vectorized.

The perturbation model x(k+1) = A x(k) + B u(k) (Eq. 6) has p = 2n output rows, each
``y_l(k+1) = phi_k' theta_l`` (Eq. 13) with the *same* regressor ``phi_k = [x(k); u(k)]`` (Eq. 11). Because the
regressor is shared, all rows share one covariance P (3n x 3n) and the 6n^2 parameters update together: the
parameter matrix ``Theta = [theta_1 ... theta_p] = [A B]'`` (3n x 2n) takes one rank-one correction per step.

Eq. (14): theta_l <- theta_l - P phi (phi' P phi + r)^-1 (phi' theta_l - y_l)
Eq. (15): P <- (P - P phi (phi' P phi + r)^-1 phi' P) / r

With r < 1 and poor excitation P grows without bound (covariance windup: by 1/r per step in every direction that
the regressor does not visit, so by 0.95^-1000 = 1.6e22 in a 1 s motion at T = 1 ms if nothing were excited):
``guard`` keeps it in check.

Guards
------
``none``
    the paper's algorithm as printed.
``trace``
    after Eq. (15), if trace(P) > trace_max, scale P by trace_max / trace(P). The scaling keeps P's shape (the
    ratio of its excited and unexcited directions) and so the direction of every later correction; it only caps
    the size of the steps. Default bound :data:`DEFAULT_TRACE_MAX` (see docs/adaptive.md for the study behind it).
``eig``
    clip P's eigenvalues at trace_max / m (m = dim P). Kept for comparison; it changes P's shape, see the docs.
"""

from __future__ import annotations

import math

import numpy as np

from . import validation as val
from .exceptions import DivergenceError, InvalidParameterError

#: Covariance guards, see the module docstring.
GUARDS = ("none", "trace", "eig")

#: Default bound of the ``trace`` guard: trace(P) <= DEFAULT_TRACE_MAX (the paper's P(0) = 1500 I, 9 x 9, has
#: trace 1.35e4). Chosen from the study in docs/adaptive.md (scripts/adaptive_table.py --guards).
DEFAULT_TRACE_MAX = 1.0e5
#: Largest entry of P(0): phi' P phi over a regressor of ~1e100 (already absurd) must stay below the 1.8e308 of a
#: double, and trace(P) over a few hundred entries too.
MAX_P0 = 1.0e100
#: Largest entry of the initial A(0), B(0): the one-step gain multiplies three of them (B' Q A), 1e300^(1/3) ~ 1e100;
#: 1e50 leaves room for Q and the state scale.
MAX_THETA0 = 1.0e50


class RecursiveLeastSquares:
    """Multi-output RLS with a shared regressor (Eqs. 14-15 for all p outputs at once).

    Parameters
    ----------
    Theta0 : (m, p) initial parameters; predictions are ``Theta' phi`` with phi of length m.
    P0 : float, (m,) or (m, m), initial covariance (symmetric positive definite).
    forgetting : float in (0, 1], the paper's r (1: no forgetting, ordinary RLS).
    guard : one of :data:`GUARDS`.
    trace_max : float, bound of the guard: for ``trace`` the bound on trace(P) (default
        :data:`DEFAULT_TRACE_MAX`), for ``eig`` the eigenvalue cap is trace_max / m (default trace_max =
        trace(P0), i.e. the cap is P0's mean eigenvalue). Ignored by ``none``.

    Attributes
    ----------
    Theta : (m, p) current estimate; P : (m, m) current covariance; updates : number of updates so far;
    guard_active : whether the guard changed P in the last update; guard_count : how often it did in total.

    Raises
    ------
    InvalidParameterError
        For a forgetting factor outside (0, 1], a P0 that is not positive definite, a trace_max <= 0, a
        Theta0 that is not a finite matrix.
    UnknownNameError
        For an unknown guard.
    """

    def __init__(self, Theta0, P0, forgetting: float = 0.95, guard: str = "none", trace_max: float | None = None):
        Theta0 = np.asarray(Theta0, dtype=float)
        if Theta0.ndim != 2:
            raise InvalidParameterError("Theta0", Theta0, f"expected a matrix, got shape {Theta0.shape}")
        m, p = Theta0.shape
        self.Theta0 = val.matrix("Theta0", Theta0, Theta0.shape).copy()
        self.P0 = val.weight("P0", P0, m)
        if not np.abs(self.P0).max() <= MAX_P0:
            raise InvalidParameterError(
                "P0", P0, f"must be at most {MAX_P0:g} (phi' P phi and trace(P) would overflow a double)"
            )
        self.r = val.scalar("forgetting", forgetting, low=0.0, high=1.0, low_open=True)
        self.guard = val.choice("guard", guard, GUARDS)
        if trace_max is None:
            trace_max = DEFAULT_TRACE_MAX if self.guard == "trace" else float(np.trace(self.P0))
        self.trace_max = val.positive("trace_max", trace_max)
        # The state [Theta | P] (m, p + m) in one C-ordered block, so that Eqs. (14) and (15) take their rank-one
        # corrections in one product and one subtraction: row i holds theta's row i and P's row i, both
        # corrected by g_i [e' | (P phi)']. Theta and P are views of it (C-ordered rows with a leading dimension
        # of p + m: the same BLAS kernels, and so the same sums, as for separate arrays).
        self._M = np.empty((m, p + m))  # [Theta | P]
        self._link()
        self.reset()

    def _link(self) -> None:
        """The views of the state block and the work buffers of the update."""
        m, p = self.Theta0.shape
        self._Theta = self._M[:, :p]  # (m, p)
        self._P = self._M[:, p:]  # (m, m)
        self._flat = self._M.reshape(-1)  # (m (p + m),) a view, for the finiteness test
        self._v = np.empty(p + m)  # [e; P phi]: the a-priori error and P phi, side by side
        self._err, self._Pphi = self._v[:p], self._v[p:]
        self._g = np.empty(m)  # gain vector
        self._gcol = self._g[:, None]  # (m, 1) view
        self._D = np.empty((m, p + m))  # g [e' | (P phi)'], the rank-one correction
        self._T = np.empty((m, m))  # (P - g phi' P) / r before its symmetrization
        views = (self._M, self._Theta, self._P, self._v[None, :], self._err, self._Pphi, self._g, self._gcol)
        self._bufs = views + (self._D, self._T, self._T.T, self._flat)

    _VIEWS = ("_Theta", "_P", "_flat", "_v", "_err", "_Pphi", "_g", "_gcol", "_D", "_T", "_bufs")

    def __getstate__(self) -> dict:
        # copies and pickles keep the state block only: views would come back as independent arrays
        return {k: v for k, v in self.__dict__.items() if k not in self._VIEWS}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._link()

    # Theta and P are views of the state block; assigning to them writes into it (in place).
    @property
    def Theta(self) -> np.ndarray:
        """(m, p) current estimate (a view of the state: it changes with every update)."""
        return self._Theta

    @Theta.setter
    def Theta(self, value) -> None:
        self._Theta[...] = value

    @property
    def P(self) -> np.ndarray:
        """(m, m) current covariance (a view of the state: it changes with every update)."""
        return self._P

    @P.setter
    def P(self, value) -> None:
        self._P[...] = value

    @property
    def trace(self) -> float:
        """trace(P)."""
        return float(self._P.trace())

    @property
    def forgetting(self) -> float:
        """The forgetting factor r."""
        return self.r

    def reset(self) -> None:
        """Back to Theta0, P0."""
        self._Theta[...] = self.Theta0
        self._P[...] = self.P0
        self.updates = 0
        self.guard_active = False
        self.guard_count = 0

    def predict(self, phi: np.ndarray) -> np.ndarray:
        """Theta' phi: the model's output for regressor phi, (p,)."""
        return self._Theta.T @ phi

    def update(self, phi: np.ndarray, y: np.ndarray) -> np.ndarray:
        """One step of Eqs. (14)-(15) for all outputs at once.

        Parameters
        ----------
        phi : (m,) regressor phi_k; y : (p,) measured outputs y_{k+1}.

        Returns
        -------
        (p,) the a-priori prediction error y - Theta' phi (before the update), a new array.

        Raises
        ------
        DivergenceError
            (step = the number of this update) when P's trace or Theta is no longer finite, or P has lost
            positive definiteness (phi' P phi + r <= 0).
        InvalidParameterError
            For a phi that is not (m,) or a y that is not (p,).
        """
        phi, y = np.asarray(phi, dtype=float), np.asarray(y, dtype=float)
        m, p = self.Theta0.shape
        for name, arr, size in (("phi", phi, m), ("y", y, p)):  # a scalar or (1,) y would broadcast
            if arr.shape != (size,):
                raise InvalidParameterError(name, arr, f"expected shape ({size},), got {arr.shape}")
        if not np.isfinite(y).all():  # refused before it reaches the state, which stays as it was
            raise DivergenceError(
                self.updates + 1, f"RLS a-priori error is not finite (a non-finite y), guard {self.guard!r}"
            )
        return -self.update_inplace(phi, y)

    @property
    def state(self) -> np.ndarray:
        """(m, p + m) the block [Theta | P] that every update corrects in place (a view: copy it to keep it)."""
        return self._M

    def update_inplace(self, phi: np.ndarray, y: np.ndarray) -> np.ndarray:
        """:meth:`update` without its input checks, for a control loop; returns Theta' phi - y in a buffer.

        ``phi`` (m,) and ``y`` (p,) must be float arrays of the right shapes (not checked). The returned (p,) array
        is the a-priori error with the opposite sign of :meth:`update`'s, Theta' phi - y, in an internal buffer
        that the next update overwrites. Raises :class:`~pinadapt.exceptions.DivergenceError` as :meth:`update`
        does; a non-finite y is caught only after it has reached the state (as an overflow).

        The operations, and their order, are those of the textbook expressions
        ``Theta -= g[:, None] * (Theta.T @ phi - y)``, ``P = (P - g[:, None] * (P @ phi)) / r``,
        ``P = 0.5 * (P + P.T)``, each written into a preallocated buffer: the same numbers bit for bit (the
        symmetrization: see below).
        """
        M, Theta, P, v_row, err, Pphi, g, gcol, D, T, T_t, flat = self._bufs
        r = self.r
        np.dot(P, phi, out=Pphi)  # (m,) P phi
        denom = float(phi.dot(Pphi)) + r  # phi' P phi + r, a scalar (shared by every row: one division)
        self.denominator = denom  # the a-priori error's variance factor (read by a delay estimate)
        if not (denom > 0.0 and math.isfinite(denom)):  # also catches NaN
            self.updates += 1
            what = "lost positive definiteness" if math.isfinite(denom) else "overflowed"
            if not np.isfinite(phi).all():  # a NaN or inf measurement, not the covariance
                raise DivergenceError(
                    self.updates, f"RLS regressor phi is not finite ({phi}): NaN or inf in the state or the torque"
                )
            raise DivergenceError(
                self.updates,
                f"RLS covariance {what} (phi' P phi + r = {denom:.3g}, trace(P) = {np.trace(P):.3g}, "
                f"forgetting {r:g}, guard {self.guard!r})",
            )
        np.divide(Pphi, denom, out=g)  # (m,) gain vector P phi (phi' P phi + r)^-1
        np.dot(phi, Theta, out=err)  # (p,) phi' theta_l for every l
        np.subtract(err, y, out=err)  # phi' theta_l - y_l
        # g [e' | (P phi)'] (m, p + m) as the (m, 1) (1, p + m) matrix product: each entry the one product g_i v_j,
        # as in a broadcast multiply, at half its cost (only an exact zero can come out as +0 where the broadcast
        # gives -0, which subtracted from the state changes nothing unless that entry is itself -0).
        np.dot(gcol, v_row, out=D)
        np.subtract(M, D, out=M)  # Eq. (14) on Theta, the numerator of Eq. (15) on P
        # Eq. (15) and the symmetrization P <- 0.5 (P + P') that keeps it exactly symmetric against rounding, as
        # P <- X + X' with X = (P - g phi' P) / (2 r): halving is exact, so fl(fl(a / r) / 2) = fl(a / (2 r)) and
        # fl(a / 2 + b / 2) = fl(a + b) / 2, the same numbers bit for bit (outside the subnormal range, |P_ij| <
        # 2^-1022, and overflow, where halving before or after the rounding can differ).
        np.divide(P, 2.0 * r, out=T)  # (2 r exact)
        np.add(T, T_t, out=P)
        guard, active = self.guard, False
        if guard == "trace":
            tr = P.trace()
            if tr > self.trace_max:
                P *= self.trace_max / tr
                active = True
        elif guard == "eig":
            w, V = np.linalg.eigh(P)
            cap = self.trace_max / P.shape[0]
            if w.max() > cap:
                P[...] = (V * np.minimum(w, cap)) @ V.T
                active = True
        self.guard_active = active
        if active:
            self.guard_count += 1
        self.updates += 1
        # Divergence: trace(P) or an entry of Theta not finite. The sum of squares of every entry of [Theta | P]
        # decides it at once when it is below 1e300 (every entry then finite and below 1e150, so the trace
        # cannot overflow); otherwise (NaN, inf or huge entries) the two conditions are evaluated as stated.
        if not flat.dot(flat) < 1e300:
            tr = P.trace()
            if not (math.isfinite(tr) and np.isfinite(Theta).all()):
                raise DivergenceError(
                    self.updates,
                    f"RLS covariance overflowed (trace(P) = {tr:.3g}, forgetting {r:g}, guard {self.guard!r})",
                )
        return err


class ResidualRLS(RecursiveLeastSquares):
    """RLS of the residual of a nominal linear model, ``y(k) = c + dB phi_u(k)``, with forgetting and trace guard.

    :class:`RecursiveLeastSquares` with zero initial parameters ``Theta = [c'; dB']`` (1 + m, p), the regressor
    ``phi = [1; phi_u]`` and ``guard="trace"``; this class only names the pieces.

    Parameters
    ----------
    outputs : int, p, the length of y (2n for the perturbation state).
    inputs : int, m, the length of phi_u (0: bias only).
    P0 : float or (bias, B) pair, initial covariance of the bias entry and of the m correction entries
        (dimensionless when phi_u is normalized); P(0) = diag(P0_bias, P0_B, ..., P0_B).
    forgetting : float in (0, 1], r; the memory is about 1 / (1 - r) samples.
    trace_max : float > 0, the trace guard's bound on trace(P) (default 10 trace(P0)).

    Raises
    ------
    InvalidParameterError
        For a forgetting factor outside (0, 1], a non-positive P0 or trace_max, negative sizes.
    """

    def __init__(self, outputs: int, inputs: int = 0, *, P0=1.0, forgetting: float = 0.99, trace_max=None):
        self.p = p = val.integer("outputs", outputs, low=1)
        self.m = m = val.integer("inputs", inputs, low=0)
        P0 = np.asarray(P0, dtype=float)
        if P0.ndim == 0:
            P0 = np.array([float(P0), float(P0)])
        P0 = val.vector("P0", P0, 2)
        if np.any(P0 <= 0):
            raise InvalidParameterError("P0", P0.tolist(), "initial covariances must be > 0")
        self.P0_bias, self.P0_B = float(P0[0]), float(P0[1])
        diag = np.concatenate(([self.P0_bias], np.full(m, self.P0_B)))
        if trace_max is None:
            trace_max = 10.0 * float(diag.sum())
        self._phi = np.zeros(1 + m)
        super().__init__(np.zeros((1 + m, p)), diag, forgetting, "trace", trace_max)

    def regressor(self, phi_u=None) -> np.ndarray:
        """phi = [1; phi_u], (1 + m,) (a buffer reused between calls: copy it to keep it)."""
        self._phi[0] = 1.0
        if self.m:
            self._phi[1:] = phi_u
        return self._phi

    @property
    def bias(self) -> np.ndarray:
        """c, (p,) (a view of the state)."""
        return self._Theta[0]

    @property
    def correction(self) -> np.ndarray:
        """dB, (p, m) per unit of phi_u (a view of the state; empty for a bias-only model)."""
        return self._Theta[1:].T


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
    Parameters are stacked as ``Theta = [A B]'`` (3n, 2n), see :func:`split_AB`.
    """
    n = val.integer("n", n, low=1)
    p = 2 * n
    A0 = np.eye(p) * val.scalar("A0", A0) if np.ndim(A0) == 0 else val.matrix("A0", A0, (p, p))
    if B0 is None:
        B0 = np.vstack((np.zeros((n, n)), np.eye(n)))
    B0 = val.matrix("B0", B0, (p, n))
    for name, M in (("A0", A0), ("B0", B0)):
        if not np.abs(M).max() <= MAX_THETA0:
            raise InvalidParameterError(
                name,
                M,
                f"entries must be at most {MAX_THETA0:g} in magnitude (the gain's products B' Q B, "
                "B' Q A would overflow a double)",
            )
    Theta0 = np.vstack((A0.T, B0.T))  # (3n, 2n): column l holds row l of [A B], Eq. (10)
    return RecursiveLeastSquares(Theta0, P0, forgetting, guard, trace_max)


def split_AB(Theta: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A (2n, 2n) and B (2n, n) from the stacked parameters Theta = [A B]' (3n, 2n) (views, not copies)."""
    AB = Theta.T
    return AB[:, : 2 * n], AB[:, 2 * n :]
