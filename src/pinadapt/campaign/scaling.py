"""Throughput of the campaign machinery: 1 worker, 2 local workers, a 2-worker Dask cluster, and the per-case
overhead of drawing, scheduling and recording against the simulation time (``pinadapt bench`` reports them).

The overhead of a run with one worker (in this process) is its wall time minus the seconds of the runs themselves
(set-up, simulation and metrics, timed inside :func:`pinadapt.campaign.run_case`), per case, relative to those
seconds: what drawing the cases, batching them, writing ``results.jsonl`` and the reports (figures off) cost.

:func:`measure` alternates the set-ups over rounds, each round beginning with the machine's own ceiling
(:func:`pinadapt.campaign.ceiling.machine_ceiling`: the same work in 1 and 2 plain processes), and accounts for
the CPU time of every process involved (this one, the pool's workers, the Dask scheduler and workers), so that a
speed-up can be read against what the machine gave two processes in the same minute and against where the CPU
went.
"""

from __future__ import annotations

import resource
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence

#: The benchmark's campaign: the PUMA, 1 s runs at 5 ms, PD and the paper's adaptive controller (deg, trace).
#: 96 cases (about 7 s with one worker on a 2-core Xeon): long enough that the start of the worker processes
#: (each imports pinadapt and Pinocchio, about 0.5 s) weighs little in the throughput.
BENCH_SPEC = {
    "name": "bench",
    "cases": 96,
    "seed": 5,
    "parameters": {
        "payload": {"uniform": [0.0, 3.0]},
        "inertia_scale": {"uniform": [0.8, 1.2], "size": "links"},
        "period": 0.005,
    },
    "controllers": [
        {"name": "pd"},
        {"name": "adaptive", "label": "adaptive (deg, trace)", "options": {"units": "deg", "guard": "trace"}},
    ],
}

#: The set-ups :func:`measure` times, in the order of a round.
SETUPS = ("1-worker", "2-workers", "dask-2-workers")


def _children_cpu() -> tuple[float, float, int]:
    """User and system CPU seconds and minor page faults of this process's finished children."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime, r.ru_stime, r.ru_minflt


def _cpu_of(pids: Sequence[int]) -> list[float]:
    """User + system CPU seconds of the processes ``pids`` (psutil, which Dask installs)."""
    import psutil

    out = []
    for pid in pids:
        try:
            t = psutil.Process(pid).cpu_times()
            out.append(t.user + t.system)
        except psutil.Error:
            out.append(float("nan"))
    return out


def timeline(batches: Sequence[Mapping], start: float, end: float) -> dict:
    """Where the workers' wall time went, from the batches' own timing (:attr:`CampaignResult.batches`).

    Parameters
    ----------
    batches : ``worker``, ``start``, ``end`` (``time.time()`` [s]), ``cpu_s`` of every batch.
    start, end : ``time.time()`` at the campaign's call and return [s].

    Returns
    -------
    dict : ``workers`` (count), ``batches``, ``tasks_cpu_s`` (CPU time inside the batches, all workers),
        ``first_start_s`` (from the call to the first batch's start: the spec's checks, the pool's or the client's
        start), ``between_s`` (summed over the workers: time between a worker's first start and last end outside
        batches: fetching the next task), ``finish_spread_s`` (the last end minus the first worker's last end: the
        time one worker idled at the end), ``after_s`` (from the last end to the return: the final files, the pool's
        or the client's close), ``by_worker`` (batches, cases, first start and last end from ``start``, busy time).
    """
    by: dict[str, list[Mapping]] = {}
    for b in batches:
        by.setdefault(str(b["worker"]), []).append(b)
    if not by:
        return {"workers": 0, "batches": 0}
    per = {}
    for w, bs in by.items():
        bs = sorted(bs, key=lambda b: b["start"])
        busy = sum(b["end"] - b["start"] for b in bs)
        per[w] = {
            "batches": len(bs),
            "cases": sum(int(b.get("cases", 0)) for b in bs),
            "first_start_s": bs[0]["start"] - start,
            "last_end_s": bs[-1]["end"] - start,
            "busy_s": busy,
            "between_s": bs[-1]["end"] - bs[0]["start"] - busy,
            "cpu_s": sum(b["cpu_s"] for b in bs),
        }
    ends = [p["last_end_s"] for p in per.values()]
    return {
        "workers": len(per),
        "batches": len(batches),
        "tasks_cpu_s": sum(p["cpu_s"] for p in per.values()),
        "first_start_s": min(p["first_start_s"] for p in per.values()),
        "between_s": sum(p["between_s"] for p in per.values()),
        "finish_spread_s": max(ends) - min(ends),
        "after_s": end - start - max(ends),
        "by_worker": per,
    }


def throughput(
    spec: dict,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    cases: int | None = None,
    batch: int | None = None,
    processes: Mapping[str, Sequence[int]] | None = None,
) -> dict:
    """Run ``spec`` once into a scratch folder (no figures): wall time, seconds inside the runs, cases/s, and CPU.

    Parameters
    ----------
    processes : other processes whose CPU time to account, by role (e.g. the Dask ``scheduler`` and ``workers``).

    Returns
    -------
    dict : ``cases``, ``wall_s``, ``sim_s`` (inside the runs, summed over the workers), ``cases_per_s``,
        ``overhead_per_case_s``, ``overhead_fraction``, ``utilization`` (``sim_s`` / (workers x wall): the share
        of the workers' time spent in runs), ``cpu_s`` by role (``this process``, ``pool workers`` when local,
        and the roles of ``processes``), ``timeline`` (:func:`timeline`, with ``other_cpu_s``: the workers'
        CPU time outside their batches, e.g. a Dask worker's event loop), ``pool_workers`` (local pool only: their
        user and system CPU seconds and minor page faults, the marks of copy-on-write and allocation costs) and
        ``other_cpu_share`` (of the machine's cores, other processes').
    """
    from .ceiling import busy_seconds, other_share
    from .execute import run

    processes = processes or {}
    with tempfile.TemporaryDirectory(prefix="pinadapt-bench-campaign-") as tmp:
        before = {role: _cpu_of(p) for role, p in processes.items()}
        c0, ch0, busy0 = time.process_time(), _children_cpu(), busy_seconds()
        t0, e0 = time.perf_counter(), time.time()
        res = run(
            spec, tmp, workers=workers, scheduler=scheduler, cases=cases, progress=False, figures=False, batch=batch
        )
        wall, e1 = time.perf_counter() - t0, time.time()
        cpu = {"this process": time.process_time() - c0}
        busy1 = busy_seconds()
        pool = None
        if scheduler is None and workers > 1:  # the pool's processes are reaped when it shuts down
            user, system, faults = (b - a for a, b in zip(ch0, _children_cpu(), strict=True))
            cpu["pool workers"] = user + system
            pool = {"user_s": user, "system_s": system, "minor_faults": int(faults)}
        for role, p in processes.items():
            cpu[role] = sum(a - b for a, b in zip(_cpu_of(p), before[role], strict=True))
    n = res.spec.cases
    line = timeline(res.batches, e0, e1)
    if "pool workers" in cpu:
        line["other_cpu_s"] = cpu["pool workers"] - line["tasks_cpu_s"]
    elif "workers" in cpu:
        line["other_cpu_s"] = cpu["workers"] - line["tasks_cpu_s"]
    n_workers = workers if scheduler is None else max(len(processes.get("workers", ())), 1)
    other = other_share(busy0, busy1, sum(cpu.values()), wall)
    return {
        "cases": n,
        "workers": n_workers,
        "scheduler": scheduler,
        "wall_s": wall,
        "sim_s": res.sim_time_s,
        "cases_per_s": n / wall,
        "overhead_per_case_s": (wall - res.sim_time_s) / n,
        "overhead_fraction": (wall - res.sim_time_s) / res.sim_time_s if res.sim_time_s > 0 else float("nan"),
        "utilization": res.sim_time_s / (n_workers * wall),
        "cpu_s": cpu,
        "pool_workers": pool,
        "other_cpu_share": other,
        "timeline": line,
    }


def median_round(rounds: list[dict], key: str = "wall_s") -> dict:
    """A copy of the round whose ``key`` is the median (the lower one of an even count)."""
    order = sorted(range(len(rounds)), key=lambda i: rounds[i][key])
    return dict(rounds[order[(len(order) - 1) // 2]])


def measure(
    spec: dict | None = None,
    *,
    dask: bool = True,
    rounds: int = 1,
    ceiling: bool = True,
    ceiling_amount: dict[str, int] | None = None,
    log: Callable[[str], None] = lambda s: None,
) -> dict[str, dict]:
    """Throughput with 1 worker, 2 local workers and (``dask``) a 2-worker Dask cluster on 127.0.0.1, alternated
    over ``rounds``, each round after the machine's ceiling (``ceiling``).

    A first short campaign warms each set-up (imports, caches; for Dask the workers' imports); the cluster's
    start-up is not timed. ``ceiling_amount``: the ceiling's work per process (default
    :data:`pinadapt.campaign.ceiling.AMOUNT`).

    Returns
    -------
    dict : by set-up (``1-worker``, ``2-workers``, ``dask-2-workers``) the :func:`throughput` dict of the median
        round plus ``rounds`` (every round's) and, but for one worker, ``speedup`` (one worker's wall time over
        this one's in the same round, a :func:`pinadapt.campaign.ceiling.spread` over the rounds); with
        ``ceiling``, ``machine-ceiling``: :func:`pinadapt.campaign.ceiling.machine_ceiling`'s dict by kind over
        the same rounds, and for the set-ups but one worker ``of_ceiling``: each round's speed-up over that
        round's ``case`` ceiling (1.0: the campaign as fast as two plain processes on the same cases).
    """
    import contextlib

    from .ceiling import KINDS, Workers, machine_ceiling, spread, summary

    spec = spec or BENCH_SPEC
    per: dict[str, list[dict]] = {k: [] for k in SETUPS if dask or not k.startswith("dask")}
    ceil_rounds: dict[str, list[dict]] = {k: [] for k in KINDS}
    with contextlib.ExitStack() as stack:
        plain = stack.enter_context(Workers(2)) if ceiling else None  # forked before any Dask thread
        cluster = None
        if dask:
            from .cluster import dask_cluster

            log("campaign: starting a Dask cluster of 2 workers on 127.0.0.1")
            cluster = stack.enter_context(dask_cluster(2))
        throughput(spec, workers=1, cases=2)
        if cluster is not None:
            throughput(spec, scheduler=cluster.address, cases=4)
        for r in range(rounds):
            if plain is not None:
                got = machine_ceiling(1, workers=plain, first_round=r, amount=ceiling_amount, log=log)
                for k in KINDS:
                    ceil_rounds[k] += got[k]["rounds"]
            log(f"campaign, round {r}: 1 worker")
            per["1-worker"].append(throughput(spec, workers=1))
            log(f"campaign, round {r}: 2 local workers")
            per["2-workers"].append(throughput(spec, workers=2))
            if cluster is not None:
                log(f"campaign, round {r}: Dask cluster of 2 workers")
                pids = {"scheduler": [cluster.scheduler.pid], "workers": [w.pid for w in cluster.workers]}
                per["dask-2-workers"].append(throughput(spec, scheduler=cluster.address, processes=pids))
    out: dict[str, dict] = {}
    for key, rs in per.items():
        out[key] = median_round(rs) | {"rounds": rs}
        if key != "1-worker":
            sp = [one["wall_s"] / x["wall_s"] for one, x in zip(per["1-worker"], rs, strict=True)]
            out[key]["speedup"] = spread(sp)
            if ceiling:  # each round's speed-up over the ceiling of the same cases in the same round
                out[key]["of_ceiling"] = spread([a / c["ratio"] for a, c in zip(sp, ceil_rounds["case"], strict=True)])
    if ceiling:
        out["machine-ceiling"] = {k: summary(rs) for k, rs in ceil_rounds.items()}
    return out


__all__ = ["BENCH_SPEC", "SETUPS", "measure", "throughput", "timeline"]
