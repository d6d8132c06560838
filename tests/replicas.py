"""Replicas for rounding-sensitive tests: the same simulation with its initial state nudged by a few ulp.

Another machine's BLAS rounds the small products of a step differently by 1-3 ulp; the unguarded RLS of the
paper's ``adaptive`` controller amplifies that into a different outcome. A test of such a run asserts a property
that holds over a family of replicas (see :func:`replicas`) and is marked ``@pytest.mark.rounding``; CI runs the
``rounding`` tests again with every simulation's initial state nudged by 1 and by 2 ulp (``--nudge-ulp N``, see
``conftest.py``), which stands in for other machines.

How: :class:`pinadapt.Plant`'s ``reset`` (where every simulation puts the plant at the reference's first sample,
also :class:`PayloadPickupPlant`'s) is wrapped with monkeypatch so that the start configuration q0 comes out moved by
a whole number of ulp per entry (:func:`pinadapt.experiments.replicas.nudge_ulp`); the production code has no hook.
The velocity (zero at every start) is not nudged, nor entries of q0 that are zero (their ulp is subnormal and would
be absorbed). Offsets of a replica add to the base nudge of ``--nudge-ulp``.

>>> runs = replicas(lambda: pinadapt.run(controller="adaptive", options={"units": "deg"}), count=5)  # doctest: +SKIP
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TypeVar

import numpy as np
import pytest

from pinadapt.experiments.replicas import nudge_ulp, spread
from pinadapt.plant import Plant

__all__ = ["base_nudge", "nudged_start", "offsets", "replicas", "set_base_nudge", "spread", "start_nudge"]

T = TypeVar("T")

#: Replicas per rounding-sensitive assertion unless a test says otherwise (the unnudged run and 10 nudged ones).
COUNT = 11

_ORIGINAL_RESET = Plant.reset
_state = {"base": 0, "offsets": ()}


def base_nudge() -> int:
    """The ulp of ``--nudge-ulp`` in force (0 without it)."""
    return _state["base"]


def offsets(count: int = COUNT, entries: int = 2) -> list[tuple[int, ...]]:
    """The replica family: ``count`` distinct offset patterns [ulp] over ``entries`` nonzero entries of q0.

    The first is all zeros (the run itself); then every pattern with entries in {-1, 0, 1}, then {-2, ..., 2}, ...,
    smallest first, so that a family is the same on every machine and grows by adding patterns.
    """
    out: list[tuple[int, ...]] = [(0,) * entries]
    k = 1
    while len(out) < count:
        ring = [p for p in itertools.product(range(-k, k + 1), repeat=entries) if max(map(abs, p)) == k]
        ring.sort(key=lambda p: (sum(map(abs, p)), [-x for x in p]))
        out.extend(ring)
        k += 1
    return out[:count]


def start_nudge(q0: np.ndarray, extra: tuple[int, ...] = ()) -> np.ndarray:
    """The ulp offsets (per entry of q0) in force: the base (+N, -N, +N, ... by index) plus ``extra`` on the
    nonzero entries in order."""
    q0 = np.asarray(q0, dtype=float)
    steps = np.zeros(q0.shape, dtype=int)
    nonzero = np.flatnonzero(q0 != 0)
    base = _state["base"]
    if base:
        steps[nonzero] = np.where(nonzero % 2 == 0, base, -base)
    for i, k in zip(nonzero, extra, strict=False):  # patterns may cover fewer entries
        steps[i] += k
    return steps


def _nudged_reset(self, q0, v0):
    try:
        q = np.asarray(q0, dtype=float)
    except (TypeError, ValueError):
        return _ORIGINAL_RESET(self, q0, v0)  # let the plant's own validation speak
    if q.ndim == 1 and np.all(np.isfinite(q)):
        q0 = nudge_ulp(q, start_nudge(q, _state["offsets"]))
    return _ORIGINAL_RESET(self, q0, v0)


def set_base_nudge(monkeypatch: pytest.MonkeyPatch, ulp: int) -> None:
    """Nudge every simulation's start by ``ulp`` for the rest of the test (``--nudge-ulp``; 0 does nothing)."""
    if ulp:
        monkeypatch.setitem(_state, "base", int(ulp))
        monkeypatch.setattr(Plant, "reset", _nudged_reset)


@contextmanager
def nudged_start(extra: tuple[int, ...]) -> Iterator[None]:
    """Within the block, every simulation starts with q0's nonzero entries moved by ``extra`` ulp (plus the base)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(_state, "offsets", tuple(extra))
        mp.setattr(Plant, "reset", _nudged_reset)
        yield


def replicas(make: Callable[[], T], count: int = COUNT, entries: int = 2) -> list[T]:
    """``make()`` called once per member of the replica family (:func:`offsets`): its results, in order.

    ``make`` builds and simulates from scratch (e.g. ``lambda: pinadapt.run(...)``): a plant reset inside it starts
    from the nudged state. ``entries``: how many nonzero entries of q0 the patterns cover (2 for the PUMA's motion,
    whose joint 1 starts at 0).
    """
    out = []
    for extra in offsets(count, entries):
        with nudged_start(extra):
            out.append(make())
    return out
