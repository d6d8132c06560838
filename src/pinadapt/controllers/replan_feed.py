"""A sliced re-plan's arithmetic done ahead by the planner process: :func:`plan_parts` there, :class:`Feed` here.

With ``Tracker(..., planner="process")`` the :class:`~pinadapt.controllers.replanning.SlicedReplan` hands the
planner process (:class:`~pinadapt.planner.Planner`) its whole job in the re-plan call: the new reference, the
stand-in's starting cost-to-go P~ and what the controller's units and weights are. There :func:`plan_parts`
computes, with the same functions on the same numbers, what the slices would compute, in chunks of
:data:`CHUNK` samples sent as they are done: u_n(k), the point and motion bits, A(k), B(k) (forward); the stand-in
K~(k), P~ chain (``iterate``); then the exact backward pass K(k), P(k+1), P(0), from S of Eq. (20), which is
solved first (its A(N), B(N) alone have the bits they get in the stack; checked when it is used). In the loop each
slice keeps its schedule (the same phases, the same samples, the same period of installation) and takes the rows
it would compute from the :class:`Feed` when they have come, computing them itself when not: each number has the
bits it has either way (each point linearized, each matrix discretized, each Riccati step taken alone, the
planner's BLAS on the loop's thread limit), so a run is the same, bit for bit, whoever computed what
(``tests/test_tracker.py``), and only the loop's cost per period differs.
"""

from __future__ import annotations

import mmap
from collections.abc import Iterator
from typing import Any

import numpy as np
import pinocchio as pin

from ..linearization import discretize, linearize_many
from .analytic import motion_bits, point_bits, scale_model
from .base import one_step_gain, riccati_pass, solve_dare
from .residual_plan import plan_rows

#: Samples per message of the planner (the first: fewer, to come sooner).
CHUNK, FIRST = 32, 8

_MODELS: dict[int, tuple[pin.Model, pin.Data]] = {}

#: In the planner process: the file descriptor of the memory shared with the loop (set by the planner).
ARENA: list = [None]


def layout(N1: int, n: int, w: int, riccati: bool, records: bool = False) -> list[tuple[str, tuple, Any]]:
    """The arrays of a re-plan's rows in shared memory, in order: (name, shape, dtype); with ``records``,
    ``adaptive-residual``'s per-sample arrays too (:func:`~pinadapt.controllers.residual_plan.plan_rows`)."""
    p, f8, u8 = 2 * n, np.float64, np.uint64
    rows = [("u_n", (N1, n), f8), ("A", (N1, p, p), f8), ("B", (N1, p, n), f8), ("points", (N1, w), u8),
            ("motion", (N1, w), u8), ("K_s", (N1, n, p), f8), ("K", (N1, n, p), f8),
            ("P_next", (N1, p, p), f8)]  # fmt: skip
    rows += [("P_s", (N1, p, p), f8)] if riccati else []
    if records:
        rows += [("PB", (N1, p, n), f8), ("G", (N1, n, p), f8), ("K_si", (N1, n, p), f8), ("minus_K", (N1, n, p), f8),
                 ("minus_G", (N1, n, p), f8), ("B0", (N1, p, n + 1), f8), ("IAB", (N1, p, 2 * p + n), f8),
                 ("x_ref", (N1, p), f8), ("det_n", (N1,), f8)]  # fmt: skip
    return rows


def nbytes(shape: tuple) -> int:
    """The bytes of :func:`layout` (N1, n, w, riccati[, records])."""
    return sum(int(np.prod(s)) * 8 for _, s, _ in layout(*shape))


def views(buffer, shape: tuple) -> dict[str, np.ndarray]:
    """The arrays of :func:`layout` on ``buffer`` (a mapping of :func:`nbytes`)."""
    out, at = {}, 0
    for name, s, dtype in layout(*shape):
        count = int(np.prod(s))
        out[name] = np.frombuffer(buffer, dtype, count, at).reshape(s)
        at += count * 8
    return out


def keep_model(key: int, model: pin.Model) -> None:
    """The planner's copy of the arm (sent once, when the tracker is made)."""
    _MODELS[key] = (model, model.createData())


def plan_parts(key: int, job: dict) -> Iterator[tuple]:
    """In the planner process: the parts of a re-plan (``job``: q, v, a, period, own, discretization, scale, Q, R,
    riccati, standin, P_tilde, P_start), chunk by chunk: ("S", A(N), B(N), S) first (the DARE), then
    ("forward", lo, hi, u_n, points, motion, A, B), ("standin", lo, hi, K, P, P_tilde after),
    ("backward", lo, hi, K, P_next, P(lo)), ("P0", P0)."""
    model, data = _MODELS[key]
    offset, size = job["region"]
    shm = views(mmap.mmap(ARENA[0], size, offset=offset), job["layout"])  # the rows, written in place
    q, v, a, own = job["q"], job["v"], job["a"], job["own"]
    Q, R, scale = job["Q"], job["R"], job["scale"]
    n = model.nv
    A_all, B_all = np.empty((own, 2 * n, 2 * n)), np.empty((own, 2 * n, n))
    P_tilde, S = job["P_tilde"], job["P_start"]
    if job["riccati"] and S is None:  # S of Eq. (20) first, from the last sample alone (the bits it gets in a stack)
        u = pin.rnea(model, data, q[-1], v[-1], a[-1])
        A_c, B_c = linearize_many(model, data, q[-1:], v[-1:], u[None])
        A, B = scale_model(*discretize(A_c, B_c, job["period"], job["discretization"]), scale)
        S = solve_dare(A[0], B[0], Q, R)
        yield ("S", A[0], B[0], S)
    bounds = [0, *range(FIRST, own, CHUNK), own] if own > FIRST else [0, own]
    samples = _Rows(q, v, a)
    for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
        u_n = np.array([pin.rnea(model, data, q[k], v[k], a[k]) for k in range(lo, hi)])
        points, motion = point_bits(samples, u_n, slice(lo, hi)), motion_bits(samples, slice(lo, hi))
        A_c, B_c = linearize_many(model, data, q[lo:hi], v[lo:hi], u_n)
        A, B = scale_model(*discretize(A_c, B_c, job["period"], job["discretization"]), scale)
        A_all[lo:hi], B_all[lo:hi] = A, B
        rows = slice(lo, hi)
        shm["u_n"][rows], shm["points"][rows], shm["motion"][rows], shm["A"][rows], shm["B"][rows] = (
            u_n, points, motion, A, B)  # fmt: skip
        yield ("forward", lo, hi)
        if job["riccati"] and job["standin"] == "iterate":
            K_r, P_r, P_tilde = riccati_pass(A[::-1], B[::-1], Q, R, P_tilde)
            shm["K_s"][rows], shm["P_s"][rows] = K_r[::-1], P_r[::-1]
            yield ("standin", lo, hi, P_tilde)
        elif not job["riccati"]:
            shm["K_s"][rows] = one_step_gain(A, B, Q, R)
            yield ("standin", lo, hi, None)
    if not job["riccati"]:
        return
    P = S
    for hi in range(own, 0, -CHUNK):
        lo = max(0, hi - CHUNK)
        shm["K"][lo:hi], shm["P_next"][lo:hi], P = riccati_pass(A_all[lo:hi], B_all[lo:hi], Q, R, P)
        yield ("backward", lo, hi, P)
        if job.get("records"):  # adaptive-residual's arrays of these rows (the loop makes the records of them)
            r = slice(lo, hi)
            plan = plan_rows(_Rows(q, v, a), shm["u_n"][r], A_all[r], B_all[r], shm["K"][r], shm["P_next"][r],
                             scale, same_space=job["same_space"], lo=lo, dets=job["dets"])  # fmt: skip
            shm["PB"][r], shm["G"][r], shm["K_si"][r] = plan.PB, plan.G, plan.K_si
            shm["minus_K"][r], shm["minus_G"][r] = -shm["K"][r], -plan.G
            shm["B0"][r] = [s.B0 for s in plan.samples]
            shm["IAB"][r] = [s.IAB for s in plan.samples]
            if job["same_space"]:
                shm["x_ref"][r] = [s.x_ref for s in plan.samples]
            if job["dets"]:
                shm["det_n"][r] = plan.det_n
            yield ("records", lo, hi)
    yield ("P0", P)


class _Rows:
    def __init__(self, q, v, a):
        self.q, self.v, self.a = q, v, a


class Feed:
    """What the planner has sent of a re-plan, for the slices to take (the loop's side).

    ``take(kind, lo, hi)`` returns the rows lo..hi-1 of a part (``forward``, ``standin``: a prefix that grows;
    ``backward``: a suffix that grows down) if they have all come, else None; :meth:`pull` receives what has come,
    at most ``most`` messages (never blocks)."""

    def __init__(self, planner, ticket: int, shm: dict[str, np.ndarray], riccati: bool, own: int):
        self.planner, self.ticket, self.own, self.riccati = planner, ticket, own, riccati
        self.u_n, self.A, self.B, self.points, self.motion = (shm[a] for a in ("u_n", "A", "B", "points", "motion"))
        self.K_s, self.K, self.P_next = shm["K_s"], shm["K"], shm["P_next"]  # (shared memory: the planner's rows)
        self.P_s = shm.get("P_s")
        self.P_after: dict[int, np.ndarray] = {}  # P~ after the stand-in rows up to hi
        self.P0: np.ndarray | None = None
        self.S: tuple | None = None  # (A(N), B(N), S of Eq. (20)) as the planner solved it
        self.P_at: dict[int, np.ndarray] = {}  # P(lo) at the planner's chunk starts
        self.forward = self.standin = 0
        self.backward: int | None = None
        self.records: int | None = None  # adaptive-residual's arrays of rows records.. (a suffix that grows down)
        self.shm = shm
        self.received = 0
        #: Messages :meth:`has` receives first (an announced re-plan sets 0 and receives one a period itself).
        self.pulls = 2

    def P_before(self, lo: int) -> np.ndarray:
        """P(lo), the cost-to-go at sample lo (rows lo.. of the backward pass have come)."""
        if lo == 0:
            assert self.P0 is not None
            return self.P0
        assert self.backward is not None
        return self.P_next[lo - 1] if self.backward <= lo - 1 else self.P_at[lo]

    def P_tilde_after(self, hi: int) -> np.ndarray:
        """The stand-in's P~ after the rows before hi (those have come)."""
        assert self.P_s is not None
        return self.P_s[hi] if hi < self.standin else self.P_after[hi]

    def pull(self, most: int = 2) -> None:
        for part in self.planner.parts(self.ticket, most):
            self._put(part)

    def _put(self, part: tuple[Any, ...]) -> None:
        self.received += 1
        kind = part[0]
        if kind == "P0":
            self.P0 = part[1]
            return
        if kind == "S":
            self.S = part[1:]
            return
        lo, hi = part[1], part[2]  # (rows lo..hi-1 written to the shared memory)
        if kind == "forward":
            self.forward = hi
        elif kind == "standin":
            if part[3] is not None:
                self.P_after[hi] = part[3]
            self.standin = hi
        elif kind == "backward":
            self.P_at[lo] = part[3]
            self.backward = lo
        elif kind == "records":
            self.records = lo

    @property
    def complete(self) -> bool:
        """Whether every part has come."""
        return self.P0 is not None if self.riccati else self.standin >= self.own

    def has(self, kind: str, lo: int, hi: int) -> bool:
        """Whether rows lo..hi-1 of ``kind`` have come (receiving up to ``pulls`` messages first)."""
        if self.pulls:
            self.pull(self.pulls)
        if kind == "backward":
            return self.backward is not None and self.backward <= lo and (lo > 0 or self.P0 is not None)
        if kind == "records":
            return self.records is not None and self.records <= lo
        return getattr(self, kind) >= hi
