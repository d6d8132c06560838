"""The paper's adaptive controller: RLS-identified perturbation model and one-step optimal gain.

Each sampling period (the paper's Figure 2):

3. nominal torque u_n(k) = RNEA of the nominal model along the reference (precomputed in ``reset``);
4. applied torque u_a(k) = u_n(k) + du(k);
5-6. the plant integrates over one period (outside the controller);
7. perturbation state x(k+1) = D [q(k+1) (-) q_d(k+1); qd(k+1) - qd_d(k+1)], D = I (``si``) or 180/pi I (``deg``);
8. RLS update of A, B (Eqs. 14-15) with phi = [x(k); du(k)] and y = x(k+1), du(k) = torque actually applied
   (after saturation) minus u_n(k) [N m];
9. gain K(k+1) = (R + B' Q B)^-1 B' Q A (Eq. 23) from the updated A, B, and du(k+1) = -K(k+1) x(k+1) (Eq. 22).

In code, steps 7-9 for x(k+1) run at the start of ``compute(k+1)``; the torque of step 4 is returned, and the
applied torque comes back through ``observe``. At k = 0 there is no data yet: the gain uses A(0), B(0) and, the
plant starting on the reference, x(0) = 0 gives du(0) = 0.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .. import validation as val
from ..exceptions import DivergenceError
from ..identification import perturbation_rls
from ..model import RobotModel
from .base import Controller, Diagnostics, state_scale
from .timing import check_delay, check_delay_fits


class PaperAdaptive(Controller):
    """Lee & Chung's adaptive perturbation controller.

    Parameters
    ----------
    model : RobotModel, nominal model (gives only the nominal torques).
    Q : (2n, 2n), (2n,) or float, state weight of Eq. (21) (paper: 0.1 I), in the units of ``units``.
    R : (n, n), (n,) or float, input weight (paper: 1e-6 I) [1/(N m)^2].
    P0 : float, initial RLS covariance scale (paper: 1500 -> 1500 I, 3n x 3n).
    forgetting : float in (0, 1], the paper's r (0.95).
    A0 : float, initial A = A0 I (paper 0.5); B(0) = [0; I].
    units : ``si`` (rad, rad/s; the literal reading) or ``deg`` (the state in degrees, deg/s).
    guard : RLS covariance guard, ``none`` (paper), ``trace`` or ``eig`` (see :mod:`pinadapt.identification`).
    trace_max : bound of the guard (default: see :class:`~pinadapt.identification.RecursiveLeastSquares`).
    aligned : not the paper's: for a loop with a delay of ``delay`` periods, identify with time-aligned data (the
        measurement received at k describes j = k - D: phi = [x(j-1); du(j-1)] with the torque applied then,
        y = x(j), both deviations from the reference of their own instant) and apply the gain of Eq. (23) to the
        state predicted through the committed torques with the identified A, B. Default False: the paper's
        algorithm, whatever the loop's delay. With ``delay`` 0 both are the same.
    delay : D >= 0 [periods], the loop delay the aligned form assumes (default: the plant's in a simulation).

    Diagnostics (per step k, leading axis N; NaN after a divergence)
    -----------------------------------------------------------------
    trace_P : trace of the RLS covariance after the update of step k.
    P_eig_min, P_eig_max : its smallest and largest eigenvalue (their ratio is the condition number whose growth
        to ~1/eps makes the rounding in Eq. (15) destroy positive definiteness).
    cond_W : 2-norm condition number of W = R + B' Q B, the matrix inverted in Eq. (23).
    K_norm : spectral norm of the gain in SI units, |K D| [N m/rad mixed with N m s/rad]: comparable between
        ``si`` and ``deg`` runs.
    A_hat, B_hat : (N, 2n, 2n), (N, 2n, n) the identified model used at step k, in the controller's units.
    prediction_error : |x(k) - A x(k-1) - B du(k-1)| before the update (controller units).
    guard_active : whether the guard changed P at step k.
    """

    name = "adaptive"

    def __init__(
        self,
        model: RobotModel,
        *,
        Q=0.1,
        R=1e-6,
        P0: float = 1500.0,
        forgetting: float = 0.95,
        A0: float = 0.5,
        units: str = "si",
        guard: str = "none",
        trace_max: float | None = None,
        aligned: bool = False,
        delay: int = 0,
    ):
        super().__init__(model)
        self.aligned = bool(aligned)
        self.delay = check_delay(delay)
        n = self.n
        self.Q = val.weight("Q", Q, 2 * n)  # (2n, 2n)
        self.R = val.weight("R", R, n)  # (n, n)
        self.P0 = val.positive("P0", P0)
        self.A0 = val.scalar("A0", A0)
        self.scale = state_scale(n, units)  # (2n,) SI -> controller units (diagonal of D); validates ``units``
        self.units = units
        self.rls = perturbation_rls(n, A0=self.A0, P0=self.P0, forgetting=forgetting, guard=guard, trace_max=trace_max)

    def replan(self, reference) -> None:
        """A new reference, keeping the identified [A B] and the RLS covariance."""
        rls = self.rls
        kept = (rls._Theta.copy(), rls._P.copy(), rls.updates, rls.guard_active, rls.guard_count)
        self.reset(reference)
        rls._Theta[...], rls._P[...] = kept[0], kept[1]
        rls.updates, rls.guard_active, rls.guard_count = kept[2:]

    def reset(self, reference) -> None:
        super().reset(reference)
        self.rls.reset()
        N, n = reference.steps, self.n
        p = 2 * n
        # Eq. (11): the regressor phi = [x(k-1); du(k-1)] (3n,), filled in place by compute and observe.
        self._phi = np.zeros(3 * n)
        self._have_prev = False  # whether phi holds x(k-1) (from the second step on)
        self._x = np.empty(p)  # x(k), controller units, reused every step
        self._si = self.units == "si"  # D = I: no scaling to do
        self._zero_n = np.zeros(n)
        # Eq. (23) with -Q: C = (-Q B)' [A B] = -[B'Q A, B'Q B] in one product, W = R - (B'Q B)' = R + B'Q B, and
        # the solve gives -K = W^-1 (-B'Q A) (LU with partial pivoting is odd in its right-hand side, bit for bit),
        # so du = (-K) x needs no negation. A diagonal Q multiplies B's rows (its off-diagonal zeros add nothing).
        Q = self.Q
        self._q_neg = -np.diag(Q)[:, None] if not np.any(Q - np.diag(np.diag(Q))) else None  # (2n, 1)
        self._Q_neg = -Q
        self._QBn = np.empty((p, n))  # -Q B
        self._C = np.empty((n, 3 * n))  # -(Q B)' [A B]
        self._steps = 0  # number of computed steps (rows of the records below that hold data)
        # Per-step records; the diagnostics derived from them are computed once, in diagnostics(), not in the loop.
        self._M = np.full((N, 3 * n, 5 * n), np.nan)  # the RLS state [Theta | P] after the update of step k
        self._W = np.full((N, n, n), np.nan)  # R + B' Q B
        self._Kn = np.full((N, n, p), np.nan)  # -K, the gain of Eq. (23) negated, controller units
        self._pred_err = np.full(N, np.nan)
        self._guard = np.zeros(N, dtype=bool)
        self._D = self.delay if self.aligned else 0
        if self._D:
            check_delay_fits(self._D, N)
            self._x_hist = np.zeros((N + 1, p))  # x(j) of every measured instant
            self._du_hist = np.zeros((N + 1, n))  # du(i) as applied
            self._last_j = -1
        self._link()

    def _link(self) -> None:
        """Views of the buffers made in reset."""
        n, p = self.n, 2 * self.n
        self._u_prev = self._phi[p:]  # du(k-1) as applied [N m], a view of phi
        self._phi_x = self._phi[:p]  # x(k-1), a view of phi
        self._xq, self._xv = self._x[:n], self._x[n:]
        self._C_A, self._C_B_T = self._C[:, :p], self._C[:, p:].T  # -B'Q A (n, 2n) and -(B'Q B)' (n, n): views
        self._u_n_ro = self.u_n.view()  # u_n(k) is returned as a read-only view of this (no copy per step)
        self._u_n_ro.flags.writeable = False

    _VIEWS = ("_u_prev", "_phi_x", "_xq", "_xv", "_C_A", "_C_B_T", "_u_n_ro")

    def __getstate__(self) -> dict:
        # copies and pickles keep the buffers only: views would come back as independent arrays
        return {k: v for k, v in self.__dict__.items() if k not in self._VIEWS}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if "_phi" in state:  # reset has been called
            self._link()

    def compute(self, k, q, v):
        if self._D:
            return self._compute_aligned(k, q, v)
        rls = self.rls
        x = self._state_error(k, q, v)  # Step 7, Eq. (7): y(k) = x(k)
        phi = self._phi
        if self._have_prev:  # Step 8: identify with x(k-1), du(k-1) -> x(k)
            try:
                err = rls.update_inplace(phi, x)  # Eqs. (14)-(15), phi of Eq. (11); err = Theta' phi - x(k)
            except DivergenceError as exc:
                raise DivergenceError(k, exc.reason) from exc
            self._pred_err[k] = math.sqrt(err.dot(err))  # |err|, computed as np.linalg.norm does
            self._guard[k] = rls.guard_active
        du = self._act(k, x)
        self._phi_x[...] = x  # x(k) becomes x(k-1) of the next update's regressor
        self._have_prev = True
        self._M[k] = rls.state
        self._steps = k + 1
        return self._u_n_ro[k], du  # u_n(k): a read-only view

    def _state_error(self, i: int, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Eq. (7): x = D [q (-) q_d(i); v - v_d(i)], (2n,), written into the preallocated x and returned."""
        ref = self.reference
        assert ref is not None  # compute() runs after reset()
        if self._same_space:
            np.subtract(q, ref.q[i], out=self._xq)
        else:
            self._xq[:] = self.model.difference(ref.q[i], q)
        np.subtract(v, ref.v[i], out=self._xv)
        if not self._si:
            self._x *= self.scale
        return self._x

    def _act(self, k: int, x: np.ndarray) -> np.ndarray:
        """Step 9: the one-step optimal gain, Eq. (23), from [A B] = Theta' and du = -K x, Eq. (22)."""
        rls = self.rls
        AB = rls.Theta.T  # (2n, 3n), a view of the identifier's state
        B = AB[:, 2 * self.n :]
        QBn = self._QBn
        if self._q_neg is not None:
            np.multiply(self._q_neg, B, out=QBn)  # -Q B, Q diagonal
        else:
            np.matmul(self._Q_neg, B, out=QBn)  # -Q B
        np.matmul(QBn.T, AB, out=self._C)  # (n, 3n) = -[B'Q A, B'Q B]
        W = self._W[k]
        np.subtract(self.R, self._C_B_T, out=W)  # (n, n), R + B' Q B
        # (n, 2n), -K of Eq. (23); a singular W raises LinAlgError
        self._Kn[k] = Kn = np.linalg.solve(W, self._C_A)
        du = Kn.dot(x)  # (n,) [N m], Eq. (22): du = -K x
        if not math.isfinite(du.dot(self._zero_n)):  # NaN iff an entry of du is not finite
            state = f"trace(P) = {rls.trace:.3g}, cond(W) = {np.linalg.cond(W):.3g}"
            raise DivergenceError(k, f"non-finite variational torque ({state})")
        return du

    def _compute_aligned(self, k, q, v):
        """The time-aligned form with D >= 1: identify with the period the measurement completes, predict."""
        rls, D = self.rls, self._D
        j = k - D if k >= D else 0  # the instant the measurement describes
        x = self._state_error(j, q, v)
        if j != self._last_j:
            self._x_hist[j] = x
            if j >= 1:  # Eqs. (14)-(15) with phi = [x(j-1); du(j-1)] and y = x(j), du(j-1) as applied then
                self._phi_x[...] = self._x_hist[j - 1]
                self._u_prev[...] = self._du_hist[j - 1]
                try:
                    err = rls.update_inplace(self._phi, x)
                except DivergenceError as exc:
                    raise DivergenceError(k, exc.reason) from exc
                self._pred_err[k] = math.sqrt(err.dot(err))
                self._guard[k] = rls.guard_active
            self._last_j = j
        AB = rls.Theta.T
        p = 2 * self.n
        x_hat = x.copy()
        for i in range(j, k):  # x(i+1) = A x(i) + B du(i): the identified model through the committed torques
            x_hat = AB[:, :p].dot(x_hat) + AB[:, p:].dot(self._du_hist[i])
        du = self._act(k, x_hat)
        self._M[k] = rls.state
        self._steps = k + 1
        return self._u_n_ro[k], du

    def observe(self, k, tau):
        if self._D:
            np.subtract(tau, self.u_n[k], out=self._du_hist[k])
            return
        np.subtract(tau, self.u_n[k], out=self._u_prev)  # du(k) as applied, after saturation [N m]

    def diagnostics(self) -> Diagnostics:
        N, n, m = len(self._W), self.n, self._steps
        M, W, Kn, scale = self._M, self._W, self._Kn, self.scale  # this run's records (a reset makes new ones)
        P = M[:, :, 2 * n :]  # (N, 3n, 3n)
        eig: list[np.ndarray] = []

        def eig_P() -> np.ndarray:  # smallest and largest eigenvalue of P, (N, 2), computed once for both entries
            if not eig:
                out = np.full((N, 2), np.nan)
                if m:  # P is symmetric: eigvalsh, ascending
                    out[:m] = np.linalg.eigvalsh(P[:m])[:, [0, -1]]
                eig.append(out)
            return eig[0]

        def cond_W() -> np.ndarray:
            cond = np.full(N, np.nan)
            if m:
                w_W = np.linalg.eigvalsh(W[:m])  # (m, n), W symmetric
                cond[:m] = w_W[:, -1] / w_W[:, 0]
            return cond

        def K_norm() -> np.ndarray:
            knorm = np.full(N, np.nan)
            if m:
                K_si = Kn[:m] * scale  # (m, n, 2n) -K on the SI state (the sign cancels in K K')
                knorm[:m] = np.sqrt(np.linalg.eigvalsh(K_si @ K_si.transpose(0, 2, 1))[:, -1])  # spectral norm |K D|
            return knorm

        AB = M[:, :, : 2 * n].transpose(0, 2, 1)  # (N, 2n, 3n) = [A B]
        now = {
            "trace_P": np.trace(P, axis1=1, axis2=2),
            "A_hat": AB[:, :, : 2 * n].copy(),
            "B_hat": AB[:, :, 2 * n :].copy(),
            "prediction_error": self._pred_err,
            "guard_active": self._guard,
        }
        # The eigenvalue diagnostics (an eigvalsh per step each) are computed when read (Diagnostics), the keys listed
        # in the order they had when all were computed here
        later = {
            "P_eig_min": lambda: eig_P()[:, 0],
            "P_eig_max": lambda: eig_P()[:, 1],
            "cond_W": cond_W,
            "K_norm": K_norm,
        }
        keys = (
            "trace_P",
            "P_eig_min",
            "P_eig_max",
            "cond_W",
            "K_norm",
            "A_hat",
            "B_hat",
            "prediction_error",
            "guard_active",
        )

        def value(key: str) -> Callable[[], np.ndarray]:
            return lambda: now[key]

        return Diagnostics(lazy={k: later[k] if k in later else value(k) for k in keys})

    def settings(self):
        return {
            **self._weights_settings(),
            "P0": self.P0,
            "forgetting": self.rls.r,
            "A0": self.A0,
            "guard": self.rls.guard,
            "trace_max": self.rls.trace_max,
            **({"aligned": True, "delay": self.delay} if self.aligned else {}),
        }


__all__ = ["PaperAdaptive"]
