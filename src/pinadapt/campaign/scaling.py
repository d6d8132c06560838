"""Throughput of the campaign machinery: 1 worker, 2 local workers, a 2-worker Dask cluster, and the per-case
overhead of drawing, scheduling and recording against the simulation time (``pinadapt bench`` reports them).

The overhead of a run with one worker (in this process) is its wall time minus the seconds of the runs themselves
(set-up, simulation and metrics, timed inside :func:`pinadapt.campaign.run_case`), per case, relative to those
seconds: what drawing the cases, batching them, writing ``results.jsonl`` and the reports (figures off) cost.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable

#: The benchmark's campaign: the PUMA, 1 s runs at 5 ms, PD and the paper's adaptive controller (deg, trace).
#: 96 cases (about 10 s with one worker on a 2-core Xeon): long enough that the start of the worker processes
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


def throughput(spec: dict, *, workers: int = 1, scheduler: str | None = None, cases: int | None = None) -> dict:
    """Run ``spec`` once into a scratch folder (no figures): wall time, seconds inside the runs, cases/s."""
    from .execute import run

    with tempfile.TemporaryDirectory(prefix="pinadapt-bench-campaign-") as tmp:
        t0 = time.perf_counter()
        res = run(spec, tmp, workers=workers, scheduler=scheduler, cases=cases, progress=False, figures=False)
        wall = time.perf_counter() - t0
    n = res.spec.cases
    return {
        "cases": n,
        "workers": workers,
        "scheduler": scheduler,
        "wall_s": wall,
        "sim_s": res.sim_time_s,
        "cases_per_s": n / wall,
        "overhead_per_case_s": (wall - res.sim_time_s) / n,
        "overhead_fraction": (wall - res.sim_time_s) / res.sim_time_s if res.sim_time_s > 0 else float("nan"),
    }


def measure(
    spec: dict | None = None, *, dask: bool = True, log: Callable[[str], None] = lambda s: None
) -> dict[str, dict]:
    """Throughput with 1 worker, 2 local workers and (``dask``) a 2-worker Dask cluster on 127.0.0.1.

    A first short campaign warms each set-up (imports, caches; for Dask the workers' imports); the cluster's
    start-up is not timed. Returns the :func:`throughput` dicts by ``1-worker``, ``2-workers``, ``dask-2-workers``.
    """
    spec = spec or BENCH_SPEC
    out: dict[str, dict] = {}
    throughput(spec, workers=1, cases=2)
    log("campaign: 1 worker")
    out["1-worker"] = throughput(spec, workers=1)
    log("campaign: 2 local workers")
    out["2-workers"] = throughput(spec, workers=2)
    if dask:
        from .cluster import dask_cluster

        log("campaign: Dask cluster of 2 workers on 127.0.0.1")
        with dask_cluster(2) as cluster:
            throughput(spec, scheduler=cluster.address, cases=4)
            out["dask-2-workers"] = throughput(spec, scheduler=cluster.address)
    return out


__all__ = ["BENCH_SPEC", "measure", "throughput"]
