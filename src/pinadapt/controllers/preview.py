"""Saturation preview of ``adaptive-residual``: the torque the reference will need, forecast online, and the
deviation from the reference planned over the window where it exceeds the torque limits.

When the reference needs more torque than the actuator has for a while (the PUMA 560's friction at 1 ms: 104.8 N m
on joint 1 for 153 steps against a limit of 97.6), a controller that tracks the reference enters that window on
it and leaves it behind by all the lag the window builds (0.42 deg). Seen in advance, the same lag can be spread
on both sides of the window: ahead of the reference before it, behind after it. Every ``block`` [s] once a torque
limit is known (docs/real_loop_controllers.md, design 7., has the equations):

1. **Forecast of the required torque** u_req(i) = u_n(i) + d_hat(i). The identified residual c + dB tau / tau_s is
   a local fit with forgetting; evaluated at the torques of the coming periods it extrapolates dB far beyond its
   data. What the residual torque depends on over a motion is mostly the velocity (friction), so the torque the
   loop needed beyond u_n and the plan, d(k) = tau(k) - u_n(k) - w(k) (applied torques; a joint's samples left
   out while it was clipped within the last ``memory``), is fitted per joint by d_j ~ a_j + b_j v_d,j over the
   last ``memory`` [s] (:func:`fit_offset`) and carried along the reference's velocity:
   d_hat_j(i) = a_j + b_j v_d,j(i).
2. **Detection** against the limits the applied torques revealed
   (:class:`~pinadapt.controllers.anti_windup.ObservedLimits`; an unobserved side mirrored, :func:`box`), shrunk
   by the margin mu: when no period of the horizon needs more, nothing happens (the controller is the one without
   the preview, bit for bit). A new plan starts only where it can be one for the arm
   (:meth:`SaturationPreview._may_start`): ahead of the window (the torque forecast for the current period within
   the limits), through an identified input matrix whose velocity block is positive definite, and not after a
   plan of the same window was rejected (``max_deviation``); otherwise the window is left to the anti-windup.
3. **The plan** (:func:`plan_deviation`): the constrained form of the controller's LQ problem over the horizon, on
   the identified linearisation, in the deviation x from the reference and the torque w = tau - u_req beyond the
   required one,

       min_w  sum_i [x(i)' Q x(i) + w(i)' R w(i)] + x(k+H)' P(k+H) x(k+H)
       s.t.   x(i+1) = A(i) x(i) + B_e w(i),  B_e = B(i) + dB / tau_s,  x(k) = x_plan(k),
              (1 - mu) low - u_req(i) <= w(i) <= (1 - mu) high - u_req(i),

   w held over blocks (move blocking), Q, R, P the TV-LQ's weights and cost-to-go (R with a delay: the dead
   time's, :func:`~pinadapt.controllers.residual_delay.delay_input_weight`; where no bound is active the
   plan is the LQ's own motion); a box-constrained least-squares problem (``scipy.optimize.lsq_linear``, bvls).
   The fit and dB of the plan's start are kept while the plan is followed (refitted on the data the plan shapes,
   the forecast feeds the plan back into itself); with the same limits the plan is re-solved once half its
   horizon has passed (re-solving from the planned state returns the same plan).

The controller then tracks the plan: its LQ acts on the deviation from the planned one and the planned torque is
added past the cancellation, tau_cmd = u_n + du_c - K (x_hat - s - x_plan) + w_plan. The plan ends when it is
back at the reference and no clipping is forecast.
"""

from __future__ import annotations

import math

import numpy as np

from ..exceptions import InvalidParameterError

#: Defaults: horizon [s] (the window plus the lead before it and the return after it), block [s] of the plan's
#: piecewise-constant torque, memory [s] of the residual torque's fit on the velocity.
HORIZON, BLOCK, MEMORY = 0.4, 0.01, 0.1

#: The fraction of each torque limit the plan leaves to the feedback (and to the forecast's error).
MARGIN = 0.02

#: The largest planned position deviation accepted [rad] (a plan beyond it is not followed).
MAX_DEVIATION = np.radians(2.0)

#: The plan ends when its state is back within this of the reference (Q-weighted squared norm).
SETTLED = 1e-10


def _sqrt_psd(M: np.ndarray) -> np.ndarray:
    """S with S' S = M for a symmetric positive semi-definite M (the symmetric square root)."""
    lam, V = np.linalg.eigh(M)
    return (V * np.sqrt(np.clip(lam, 0.0, None))) @ V.T


def plan_deviation(A, B, P_end, Q, R, x0, low, high, block: int = 1):
    """The deviation from the reference that minimises the LQ cost over a horizon under a torque box.

    Solves  min_w sum_{i<H} [x(i)' Q x(i) + w(i)' R w(i)] + x(H)' P_end x(H)
    s.t. x(i+1) = A(i) x(i) + B(i) w(i), x(0) = x0, low(i) <= w(i) <= high(i), w constant over blocks of
    ``block`` steps (a block's bounds: the tightest of its steps').

    Parameters
    ----------
    A : (H, p, p); B : (H, p, n); P_end : (p, p) terminal weight; Q : (p, p); R : (n, n) (controller units);
    x0 : (p,); low, high : (H, n) bounds of w (may be -inf / inf); block : steps per block >= 1.

    Returns
    -------
    X : (H+1, p) the planned deviation; W : (H, n) the planned torque beyond the required one;
    active : whether a bound is active (a block's w within 1e-9 of one).
    """
    from scipy.optimize import lsq_linear

    H, p, n = B.shape
    nb = -(-H // block)
    m = nb * n
    xf = np.empty((H + 1, p))  # the free motion from x0
    G = np.zeros((H + 1, p, m))  # x(i) = xf(i) + G(i) w
    xf[0] = x0
    for i in range(H):
        xf[i + 1] = A[i] @ xf[i]
        G[i + 1] = A[i] @ G[i]
        b = i // block
        G[i + 1][:, b * n : (b + 1) * n] += B[i]
    Sq, Sp = _sqrt_psd(Q), _sqrt_psd(P_end)
    rows = np.concatenate((np.einsum("ab,ibm->iam", Sq, G[1:H]).reshape(-1, m), Sp @ G[H]))
    rhs = np.concatenate(((xf[1:H] @ Sq.T).ravel(), Sp @ xf[H]))
    counts = np.bincount(np.arange(H) // block, minlength=nb).astype(float)
    hess = rows.T @ rows + np.kron(np.diag(counts), R)
    grad = rows.T @ rhs
    lo = np.array([low[b * block : (b + 1) * block].max(axis=0) for b in range(nb)]).ravel()
    hi = np.array([high[b * block : (b + 1) * block].min(axis=0) for b in range(nb)]).ravel()
    if not np.all(lo < hi):
        empty = np.flatnonzero(~(lo < hi)).tolist()
        raise InvalidParameterError("low, high", (lo, hi), f"an empty torque box in blocks {empty}: need low < high")
    L = np.linalg.cholesky(hess)
    # 1/2 w' H w + g' w = 1/2 |L' w + L^-1 g|^2 + const
    target = -np.linalg.solve(L, grad)
    sol = lsq_linear(L.T, target, bounds=(lo, hi), method="bvls", tol=1e-12)
    w = np.clip(sol.x, lo, hi)
    X = xf + G @ w
    W = np.repeat(w.reshape(nb, n), block, axis=0)[:H]
    scale = 1e-9 * np.maximum(1.0, np.abs(w))
    active = bool(np.any((w - lo < scale) | (hi - w < scale)))
    return X, W, active


def box(low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The torque limits the plan assumes (high, low) (n,) [N m]: the observed ones, a side not yet observed taken
    as the mirror of the other (actuators' rated torques are symmetric), unbounded while neither is."""
    return np.where(np.isfinite(high), high, -low), np.where(np.isfinite(low), low, -high)


def _line(d, v, w, ridge):
    cnt = np.maximum(w.sum(axis=0), 1.0)
    vm, dm = (w * v).sum(axis=0) / cnt, (w * d).sum(axis=0) / cnt
    dv, dd = v - vm, d - dm
    b = (w * dv * dd).sum(axis=0) / ((w * dv * dv).sum(axis=0) + cnt * ridge**2)
    return dm - b * vm, b


def column_median(r: np.ndarray, used: np.ndarray) -> np.ndarray:
    """Per column of r (M, n) (>= 0, e.g. absolute residuals: no -0 to tie with +0), the median of its entries
    ``used`` (M, n) and not NaN: the numbers of
    ``np.nanmedian(np.where(used, r, np.nan), axis=0)`` (the mean (lo + hi) / 2 of the two middle sorted values, lo = hi
    for an odd count, as numpy's masked median) at a tenth of its cost; a column without such entries: nanmedian's."""
    valid = used & ~np.isnan(r)
    counts = valid.sum(axis=0)
    if not counts.all():
        return np.nanmedian(np.where(used, r, np.nan), axis=0)
    s = np.sort(np.where(valid, r, np.inf), axis=0)  # (the entries left out sort last, beyond the counts)
    hi = counts // 2
    lo = np.where(counts % 2 == 1, hi, hi - 1)
    cols = np.arange(r.shape[1])
    return (s[lo, cols] + s[hi, cols]) / 2.0


def fit_offset(d, v, used, ridge) -> tuple[np.ndarray, np.ndarray] | None:
    """(a, b) (n,): per joint, d ~ a + b v by least squares over the samples ``used`` (M, n) of the history d, v
    (M, n), refitted once without the samples whose residual exceeds 3 x the median absolute one (the
    identification's start, a transient of the feedback); ``ridge`` (n,) [rad/s] regularises the slope (a floor
    of the velocity's spread per sample). None when a joint has fewer than half the samples usable."""
    w = used.astype(float)
    if np.any(w.sum(axis=0) < 0.5 * len(d)):
        return None
    a, b = _line(d, v, w, ridge)
    r = np.abs(d - a - b * v)
    mad = column_median(r, used)
    w = w * (r <= 3.0 * mad + 1e-12)
    return _line(d, v, w, ridge)


class SaturationPreview:
    """The forecast, the detection and the plan of one run (see the module's docstring).

    Parameters
    ----------
    period : T [s]; A, B : (N+1, 2n, 2n), (N+1, 2n, n) the nominal model along the reference; P_next : (N+1, 2n, 2n)
    P(k+1); Q, R : the LQ weights (controller units); u_n : (N+1, n) [N m]; v_ref : (N+1, n) reference velocity
    [rad/s]; horizon, block, memory [s] (defaults :data:`HORIZON`, :data:`BLOCK`, :data:`MEMORY`).
    """

    def __init__(self, period, A, B, P_next, Q, R, u_n, v_ref, *, horizon=HORIZON, block=BLOCK, memory=MEMORY,
                 margin=None, max_deviation=np.inf, gated=True):  # fmt: skip
        self.margin = MARGIN if margin is None else margin
        self.A, self.B, self.P_next, self.Q, self.R = A, B, P_next, Q, R
        self.u_n, self.v_ref = u_n, v_ref
        self.steps = len(u_n) - 1
        self.H = max(2, int(round(horizon / period)))
        self.block = max(1, int(round(block / period)))
        self.memory = max(2, int(round(memory / period)))
        self.ridge = 0.01 * np.maximum(np.abs(v_ref).max(axis=0), 1e-6)
        self.X: np.ndarray | None = None  # the plan: X[i - start], W[i - start]
        self.W: np.ndarray | None = None
        self.start = 0
        self.d = np.zeros_like(u_n)  # d(k): the applied torque beyond u_n(k) and the plan's
        self.used = np.zeros(u_n.shape, dtype=bool)  # whether d(k) enters the fit (the joint was not clipped)
        self.last_clip = np.full(u_n.shape[1], -(10**9))  # the last step each joint was clipped
        self.fit: tuple[np.ndarray, np.ndarray] | None = None
        self.next_check = 0
        self.solves = 0
        self.rejected = 0
        self._seen: tuple | None = None  # the limits of the last plan
        self.n = u_n.shape[1]
        self.max_deviation = max_deviation
        self.planned_steps = 0
        self.gated = bool(gated)  # the gates of a new plan (:meth:`_may_start`)
        self.latched = False  # a plan of this window was rejected
        self.skipped = 0  # checks where a needed plan was not started (a gate closed)
        #: (k, what, max |planned position deviation| [controller units] or nan): the plans made or rejected and the
        #: gates closed
        self.events: list[tuple[int, str, float]] = []

    def observe(self, k: int, tau: np.ndarray, limits) -> None:
        """The torque applied at step k (after ``limits`` has seen it): d(k) = tau(k) - u_n(k) - w_plan(k), the
        torque the loop needed beyond the nominal and the plan; a clipped joint's sample is left out of the fit."""
        self.d[k] = tau - self.u_n[k]
        W = self.W
        if W is not None and 0 <= k - self.start < len(W):
            self.d[k] -= W[k - self.start]
        clipped = (tau == limits.high) | (tau == limits.low)
        self.last_clip[clipped] = k
        self.used[k] = k - self.last_clip > self.memory  # (a clip, and the recovery from it, reveal no need)

    def forecast(self, k: int) -> np.ndarray | None:
        """u_req (H_k, n) [N m] over the horizon from step k: u_n plus the fit of d on v_d over the last ``memory``
        steps (the fit of the plan's start while a plan is followed)."""
        if self.fit is None:
            lo = k - self.memory
            self.fit = fit_offset(self.d[lo:k], self.v_ref[lo:k], self.used[lo:k], self.ridge)
            if self.fit is None:
                return None
        a, b = self.fit
        hi = min(k + self.H, self.steps)
        return self.u_n[k:hi] + a + b * self.v_ref[k:hi]

    def shape(self, k: int, e: np.ndarray, limits, Theta: np.ndarray, tau_s: np.ndarray):
        """(e', w): the deviation the LQ acts on and the torque added at step k; (e, None) without a plan.

        ``Theta`` (1 + n, 2n): the identified [c dB]' of step k, ``tau_s`` (n,) its torque scales [N m]."""
        if k >= self.next_check and k >= 2 * self.memory and k < self.steps - 1:
            self.next_check = k + self.block
            self._update(k, limits, Theta, tau_s)
        X, W = self.X, self.W
        if X is None or W is None:
            return e, None
        i = k - self.start
        if i >= len(W):
            self.X = self.W = self.fit = None
            return e, None
        self.planned_steps += 1
        return e - X[i], W[i]

    def _may_start(self, k: int, low: np.ndarray, high: np.ndarray) -> bool:
        """Whether a new plan may start at step k (the gates; all pass with ``gated=False``); ``low``, ``high``
        (n,) the bounds of the torque beyond the required one at step k [N m].

        - **ahead of the window**: the forecast's torque at step k itself is within the limits. The plan starts
          from x(k) = 0 and counts the whole box as its own: inside a window (or at its start, as when the limits
          become known only by the window's first clipped torque) the arm already lags by what the plan does not
          know, and no lead can be built any more;
        - **a physical input matrix**: the symmetric part of the identified B_e's velocity block (T M^-1 for an
          arm, symmetric positive definite) is positive definite. An identified gain drifted through zero (closed-
          loop data) says some torque decelerates the arm: a plan through it is not a plan for the arm;
        - **not latched**: no plan of this window was rejected (:data:`MAX_DEVIATION`); a window deeper than a
          plan may go is left to the anti-windup until a forecast shows no clipping.
        """
        if not self.gated:
            return True
        n = self.n
        dB = np.asarray(self.dB)  # (2n, n), or 0 for a bias-only residual
        Bv = self.B[k][n:] + (dB[n:] if dB.ndim else 0.0)  # the identified input matrix's velocity block
        why = "latched" if self.latched else "inside the window" if np.any(high < 0.0) or np.any(low > 0.0) else ""
        if not why:
            try:
                np.linalg.cholesky(0.5 * (Bv + Bv.T))
            except np.linalg.LinAlgError:
                why = "input matrix not positive definite"
        if why:
            self.skipped += 1
            self.events.append((k, why, math.nan))
        return not why

    def _update(self, k: int, limits, Theta, tau_s) -> None:
        if self.X is None:
            self.fit = None  # (a new fit: no plan is followed)
        if self.fit is None:
            self.dB = Theta[1:].T / tau_s if len(Theta) > 1 else 0.0  # dB / tau_s (2n, n), kept with the fit
        u_req = self.forecast(k)
        if u_req is None:  # (too few unclipped samples to forecast from: the plan, if any, goes on)
            return
        high_lim, low_lim = box(limits.low, limits.high)
        high_lim, low_lim = high_lim * (1 - self.margin), low_lim * (1 - self.margin)
        high, low = high_lim[None, :] - u_req, low_lim[None, :] - u_req
        needed = bool(np.any(high < 0.0) or np.any(low > 0.0))
        x0 = np.zeros(self.A.shape[1])
        if self.X is not None:
            i = k - self.start
            x0 = self.X[min(i, len(self.X) - 1)]
            if not needed and x0 @ self.Q @ x0 < SETTLED:
                self.X = self.W = self.fit = None
                return
            seen = (limits.low.tolist(), limits.high.tolist())
            if seen == self._seen and i < self.H // 2:
                return  # (the same forecast and limits: the plan made is still the optimum, Bellman's principle)
        elif not needed:
            self.latched = False  # (a forecast without clipping: the next window may be planned again)
            return
        elif not self._may_start(k, low[0], high[0]):
            return
        self._seen = (limits.low.tolist(), limits.high.tolist())
        H = len(u_req)
        B_e = self.B[k : k + H] + self.dB  # the identified input matrix
        try:
            X, W, _ = plan_deviation(self.A[k : k + H], B_e, self.P_next[k + H - 1], self.Q, self.R,
                                     x0, low, high, self.block)  # fmt: skip
        except InvalidParameterError:  # (no torque of a block within the box: applied torques that no limits
            self.X = self.W = self.fit = None  # explain, or a block's need spanning more than the box: no plan)
            self.events.append((k, "no torque box", math.nan))
            return
        self.solves += 1
        if not np.all(np.abs(X[:, : self.n]) <= self.max_deviation):  # (not a plan to follow: none)
            self.X = self.W = self.fit = None
            self.rejected += 1
            self.latched = self.gated  # (a window deeper than a plan may go: none until the forecast is clear)
            self.events.append((k, "rejected", float(np.abs(X[:, : self.n]).max())))
            return
        self.events.append((k, "planned", float(np.abs(X[:, : self.n]).max())))
        self.X, self.W, self.start = X, W, k


__all__ = ["BLOCK", "HORIZON", "MEMORY", "SaturationPreview", "box", "column_median", "fit_offset", "plan_deviation"]
