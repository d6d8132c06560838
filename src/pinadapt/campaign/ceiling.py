"""What the machine gives two processes at all: the same fixed CPU-bound work in 1 process and in 2 at once.

A campaign's speed-up with 2 workers can be no better than what the machine gives two processes doing the same
work side by side. :func:`machine_ceiling` measures that, without any campaign machinery: worker processes started
once (forked, BLAS held to one thread) wait on a pipe; a measurement sends one of them, then both at once, the same
work, and reads the wall time from the parent (from the send to the last answer) and each worker's own wall and CPU
time. Two kinds of work:

``python``
    a pure-Python loop of integer arithmetic (no numpy, no allocation beyond small ints): the interpreter alone.
``case``
    the first cases of the campaign benchmark's spec (:data:`pinadapt.campaign.scaling.BENCH_SPEC`), each with
    every controller, through :func:`pinadapt.campaign.run_case`: numpy and Pinocchio exactly as a campaign's
    worker runs them, without the pool, the batching or the rows' writing.

The throughput ratio is ``2 t_1 / t_2`` (2.0: two processes run as fast as one). Beside it: each process's wall and
CPU time side by side relative to alone (a CPU-time ratio above 1 is a core that runs slower when the other is
busy: shared caches, memory, or the hypervisor), and the share of the two cores that other processes took during
the measurement (from ``/proc/stat``: the machine's busy time minus this measurement's own CPU time; its clock
ticks are 10 ms, so the share means something for measurements of a second or more), which says whether the
measurement was disturbed.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

#: The kinds of work :func:`machine_ceiling` measures.
KINDS = ("python", "case")
#: Default amount of work per process: loop iterations (``python``), cases (``case``); about 0.5 s each on a
#: 2.0 GHz Xeon.
AMOUNT = {"python": 3_000_000, "case": 8}


def python_work(n: int) -> int:
    """``n`` iterations of integer arithmetic in the interpreter (no numpy)."""
    s = 0
    for i in range(n):
        s += i * i % 7
    return s


def case_work(n: int) -> int:
    """The first ``n`` cases of the campaign benchmark (every controller), as a campaign worker runs them."""
    from .cases import _spec, run_case
    from .scaling import BENCH_SPEC

    spec = _spec(BENCH_SPEC)
    return sum(len(run_case(spec, i)[0]) for i in range(n))


_WORK: dict[str, Callable[[int], int]] = {"python": python_work, "case": case_work}


def _serve(conn, cpu: int | None) -> None:
    """A worker: pinned to ``cpu`` when given; runs (kind, amount) from ``conn``, answers (wall, cpu) [s]."""
    from .cases import limit_threads_once

    limit_threads_once()
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    while True:
        msg = conn.recv()
        if msg is None:
            return
        kind, amount = msg
        t0, c0 = time.perf_counter(), time.process_time()
        _WORK[kind](amount)
        conn.send((time.perf_counter() - t0, time.process_time() - c0))


def busy_seconds() -> float | None:
    """Seconds of CPU the whole machine has spent busy (all cores; user, nice, system, irq, softirq, steal) since
    boot, from ``/proc/stat`` (None where there is none)."""
    try:
        with open("/proc/stat") as fh:
            f = [int(x) for x in fh.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    busy = f[0] + f[1] + f[2] + f[5] + f[6] + (f[7] if len(f) > 7 else 0)
    return busy / os.sysconf("SC_CLK_TCK")


@dataclass
class Measurement:
    """One measurement of ``processes`` processes doing the same work at once [s]."""

    kind: str
    processes: int
    wall_s: float  # from the parent: the send to the last answer
    each_wall_s: list[float]
    each_cpu_s: list[float]
    other_cpu_share: float | None  # of the machine's cores, taken by other processes meanwhile


class Workers:
    """Two (``count``) worker processes started once, waiting for work; a context manager.

    Parameters
    ----------
    count : processes.
    pin : pin worker i to CPU i (``os.sched_setaffinity``) when the machine has that many.
    """

    def __init__(self, count: int = 2, *, pin: bool = False):
        import multiprocessing

        methods = multiprocessing.get_all_start_methods()
        ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
        cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
        self.conns, self.procs = [], []
        for i in range(count):
            a, b = ctx.Pipe()
            cpu = cpus[i] if pin and len(cpus) >= count else None
            p = ctx.Process(target=_serve, args=(b, cpu), daemon=True)  # type: ignore[attr-defined]
            p.start()
            self.conns.append(a)
            self.procs.append(p)

    def measure(self, kind: str, amount: int, processes: int) -> Measurement:
        """The same work in the first ``processes`` workers at once."""
        conns = self.conns[:processes]
        busy0, t0 = busy_seconds(), time.perf_counter()
        for c in conns:
            c.send((kind, amount))
        got = [c.recv() for c in conns]
        wall = time.perf_counter() - t0
        busy1 = busy_seconds()
        own = sum(cpu for _, cpu in got)
        other = other_share(busy0, busy1, own, wall)
        return Measurement(kind, processes, wall, [w for w, _ in got], [c for _, c in got], other)

    def close(self) -> None:
        for c in self.conns:
            try:
                c.send(None)
            except OSError:
                pass
        for p in self.procs:
            p.join(10)
            if p.is_alive():
                p.kill()

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def other_share(busy0: float | None, busy1: float | None, own_cpu: float, wall: float) -> float | None:
    """The share of the cores [0, 1] that processes other than the measured ones took over ``wall`` [s]: the busy
    CPU seconds of the machine between :func:`busy_seconds` readings ``busy0`` and ``busy1`` beyond the measured
    processes' ``own_cpu`` [s] (None where the machine's count is not available; /proc/stat counts 10 ms ticks)."""
    if busy0 is None or busy1 is None:
        return None
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return min(max(busy1 - busy0 - own_cpu, 0.0) / (cores * wall), 1.0)


def ratio(one: Measurement, two: Measurement) -> dict:
    """Throughput of 2 processes over 1 (``2 t_1 / t_2``), and the side-by-side slow-downs in wall and CPU time."""
    return {
        "ratio": 2 * one.wall_s / two.wall_s,
        "one_s": one.wall_s,
        "two_s": two.wall_s,
        "wall_slowdown": statistics.fmean(two.each_wall_s) / one.each_wall_s[0],
        "cpu_slowdown": statistics.fmean(two.each_cpu_s) / one.each_cpu_s[0],
        "other_cpu_share": None
        if one.other_cpu_share is None or two.other_cpu_share is None
        else max(one.other_cpu_share, two.other_cpu_share),
    }


def spread(values: list[float]) -> dict:
    """Median (of an even count the lower middle value: one of the values), least and largest of ``values``."""
    return {"median": statistics.median_low(values), "min": min(values), "max": max(values), "n": len(values)}


def summary(rounds: list[dict]) -> dict:
    """The :func:`ratio` dicts of several rounds: ``rounds`` and a :func:`spread` of each figure over them."""
    out: dict = {"rounds": rounds}
    for key in ("ratio", "cpu_slowdown", "wall_slowdown"):
        out[key] = spread([x[key] for x in rounds])
    shares = [x["other_cpu_share"] for x in rounds if x["other_cpu_share"] is not None]
    out["other_cpu_share"] = spread(shares) if shares else None
    return out


def machine_ceiling(
    rounds: int = 3,
    *,
    kinds: tuple[str, ...] = KINDS,
    amount: dict[str, int] | None = None,
    pin: bool = False,
    workers: Workers | None = None,
    first_round: int = 0,
    log: Callable[[str], None] = lambda s: None,
) -> dict[str, dict]:
    """The throughput of 2 processes over 1 on the same fixed work, alternated over ``rounds``.

    Each round measures every kind once with 1 process and once with 2 (which comes first alternates from round
    to round, so that a drift of the machine weighs on both alike; ``first_round`` numbers the first, for a caller
    that alternates this with other work round by round). A short warm-up (imports, the case's caches) is not
    counted. ``workers``: processes already started (default: two started and stopped here, ``pin``: pinned).

    Returns
    -------
    dict by kind: :func:`summary` of the rounds, with ``amount`` and ``pinned``.

    Examples
    --------
    >>> from pinadapt.campaign.ceiling import machine_ceiling
    >>> got = machine_ceiling(1, kinds=("python",), amount={"python": 10_000})
    >>> 0 < got["python"]["ratio"]["median"] < 3
    True
    """
    from .. import validation as val

    rounds = val.integer("rounds", rounds, low=1)
    for k in kinds:
        if k not in _WORK:
            from ..exceptions import UnknownNameError

            raise UnknownNameError("work kind", k, _WORK)
    amount = {**AMOUNT, **(amount or {})}
    own = workers is None
    w = workers or Workers(2, pin=pin)
    try:
        for k in kinds:  # warm-up: imports, the robot and the case's caches in both workers
            w.measure(k, max(1, amount[k] // 8), 2)
        per: dict[str, list[dict]] = {k: [] for k in kinds}
        for r in range(rounds):
            for k in kinds:
                order = (1, 2) if (first_round + r) % 2 == 0 else (2, 1)
                got = {n: w.measure(k, amount[k], n) for n in order}
                per[k].append(ratio(got[1], got[2]))
                log(f"machine ceiling, {k}, round {r}: {per[k][-1]['ratio']:.2f}x")
    finally:
        if own:
            w.close()
    return {k: summary(rs) | {"amount": amount[k], "pinned": pin} for k, rs in per.items()}


__all__ = [
    "AMOUNT",
    "KINDS",
    "Measurement",
    "Workers",
    "busy_seconds",
    "case_work",
    "machine_ceiling",
    "python_work",
    "ratio",
    "spread",
    "summary",
]
