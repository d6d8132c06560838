"""Repeated, alternated measurements of the campaign benchmark's throughput (``pinadapt.campaign.scaling``), with
the machine's ceiling and A/B comparisons of the machinery's choices in the same rounds.

The numbers of docs/campaigns.md's scaling tables beyond the bench run. Per round, in this order: the machine's
ceiling (the same work in 1 and 2 plain processes, ``pinadapt.campaign.ceiling``; unpinned, and pinned to one CPU
each), one worker in this process, and then each variant:

- ``2 local``: two local workers, the batches shrinking to one case at the end (the default); ``2 local, equal
  batches``: the former equal batches (``batch = batch_size``);
- ``dask``: a 2-worker Dask cluster on 127.0.0.1 as ``dask_cluster`` starts it (profiler off, timers slowed);
  ``dask, default timers``: the same with Dask's default periodic timers; ``dask, profiler on``;
  ``dask, equal batches`` (and, with ``--batches``, other task sizes).

Speed-up = one worker's wall time / the variant's, in the same round; "inside" = the variant's seconds inside the
runs / one worker's (above 1 where the runs are slower side by side); CPU by process from getrusage / psutil; the
share of the cores other processes took meanwhile (``/proc/stat``).

    python scripts/campaign_scaling.py --rounds 3 [--no-dask] [--batches 6 2]
    python scripts/campaign_scaling.py --idle-cpu 10     # the idle clusters' CPU, default timers against slowed
    python scripts/campaign_scaling.py --task-cpu 3      # a Dask task's CPU against the same work in this process
    python scripts/campaign_scaling.py --task-overhead 100   # the CPU a Dask task costs beyond its work, by process
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics

from pinadapt.campaign import batch_size, ceiling, scaling
from pinadapt.campaign.cluster import QUIET_CONFIG, config_env, dask_cluster

PROFILE = "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED"
SPEC = scaling.BENCH_SPEC


def _cluster(stack: contextlib.ExitStack, env: dict[str, str]):
    """A 2-worker cluster with ``env`` in its processes' environment (what it does not name, ``dask_cluster``
    sets itself)."""
    return stack.enter_context(dask_cluster(2, env=env))


def dask_default_timers() -> dict[str, str]:
    """The environment that gives the cluster Dask's own values of the timers that ``dask_cluster`` slows (read
    from the installed distributed's configuration in this process, which sets none of them)."""
    import dask.config
    import distributed  # noqa: F401  (registers distributed's configuration)

    return config_env({k: str(dask.config.get(k)) for k in QUIET_CONFIG})


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--no-dask", action="store_true", help="local pool only")
    ap.add_argument("--batches", type=int, nargs="*", default=[], help="extra Dask task sizes [cases], profiler off")
    ap.add_argument("--idle-cpu", type=float, default=None, metavar="S", help="only the idle clusters' CPU over S s")
    ap.add_argument("--task-cpu", type=int, default=None, metavar="N", help="only N rounds of a task's CPU")
    ap.add_argument("--task-overhead", type=int, default=None, metavar="N", help="only N tasks' CPU beyond their work")
    args = ap.parse_args(argv)
    if args.task_overhead is not None:
        return task_overhead(args.task_overhead)
    if args.idle_cpu is not None:
        return idle_cpu(args.idle_cpu)
    if args.task_cpu is not None:
        return task_cpu(args.task_cpu)
    equal = batch_size(SPEC["cases"], 2)
    speed: dict[str, list[float]] = {}
    with contextlib.ExitStack() as stack:
        plain = stack.enter_context(ceiling.Workers(2))
        pinned = stack.enter_context(ceiling.Workers(2, pin=True))
        clusters = {}
        if not args.no_dask:
            clusters["dask"] = _cluster(stack, {})
            clusters["dask, default timers"] = _cluster(stack, dask_default_timers())
            clusters["dask, profiler on"] = _cluster(stack, {PROFILE: "True"})
        scaling.throughput(SPEC, workers=1, cases=2)  # warm-up: imports, caches
        for c in clusters.values():
            scaling.throughput(SPEC, scheduler=c.address, cases=4)
        for r in range(args.rounds):
            for name, w in (("ceiling", plain), ("ceiling, pinned", pinned)):
                got = ceiling.machine_ceiling(1, workers=w, first_round=r)
                for kind, c in got.items():
                    x = c["rounds"][0]
                    print(f"round {r}: {name}, {kind}: {x['ratio']:.2f}x (CPU side by side x{x['cpu_slowdown']:.3f}, "
                          f"other processes {x['other_cpu_share']:.0%})", flush=True)  # fmt: skip
                    speed.setdefault(f"{name}, {kind}", []).append(x["ratio"])
            one = scaling.throughput(SPEC, workers=1)
            runs = {
                "2 local": lambda: scaling.throughput(SPEC, workers=2),
                "2 local, equal batches": lambda: scaling.throughput(SPEC, workers=2, batch=equal),
            }
            for name, c in clusters.items():
                pids = {"scheduler": [c.scheduler.pid], "workers": [w.pid for w in c.workers]}
                runs[name] = lambda c=c, pids=pids: scaling.throughput(SPEC, scheduler=c.address, processes=pids)
            if "dask" in clusters:
                c = clusters["dask"]
                pids = {"scheduler": [c.scheduler.pid], "workers": [w.pid for w in c.workers]}
                runs["dask, equal batches"] = lambda c=c, pids=pids: scaling.throughput(
                    SPEC, scheduler=c.address, processes=pids, batch=equal
                )
                for b in args.batches:
                    runs[f"dask, {b} cases a task"] = lambda c=c, pids=pids, b=b: scaling.throughput(
                        SPEC, scheduler=c.address, processes=pids, batch=b
                    )
            for name, fn in runs.items():
                t = fn()
                cpu = ", ".join(f"{k} {v:.2f}" for k, v in t["cpu_s"].items())
                if pool := t["pool_workers"]:
                    cpu += f" (system {pool['system_s']:.2f}, {pool['minor_faults']} page faults)"
                print(f"round {r}: {name}: speed-up {one['wall_s'] / t['wall_s']:.2f}x, inside "
                      f"{t['sim_s'] / one['sim_s']:.2f}, workers busy {t['utilization']:.0%}, CPU [s] {cpu} "
                      f"(1 worker {one['cpu_s']['this process']:.2f}), other processes {t['other_cpu_share']:.0%}",
                      flush=True)  # fmt: skip
                speed.setdefault(name, []).append(one["wall_s"] / t["wall_s"])
    print("\nmedian (range) over the rounds:")
    for name, v in speed.items():
        print(f"  {name}: {statistics.median(v):.2f}x ({min(v):.2f}-{max(v):.2f})")


def idle_cpu(seconds: float) -> None:
    """CPU share of one core taken by each process of an idle 2-worker cluster, Dask's timers against slowed."""
    import time

    import psutil

    def cpu(procs):
        return [sum(p.cpu_times()[:2]) for p in procs]

    with contextlib.ExitStack() as stack:
        clusters = {"default timers": _cluster(stack, dask_default_timers()), "slowed": _cluster(stack, {})}
        procs = {k: [psutil.Process(p.pid) for p in (c.scheduler, *c.workers)] for k, c in clusters.items()}
        time.sleep(2)
        before = {k: cpu(v) for k, v in procs.items()}
        time.sleep(seconds)
        for k, v in procs.items():
            shares = [(b - a) / seconds for a, b in zip(before[k], cpu(v), strict=True)]
            print(f"{k}: idle CPU of scheduler, worker, worker: {', '.join(f'{x:.1%}' for x in shares)} of a core "
                  f"(total {sum(shares):.1%})")  # fmt: skip


def _timed_cases(n: int) -> tuple[float, float, float]:
    """The ceiling's ``case`` work of ``n`` cases: (wall, process CPU, this thread's CPU) [s]."""
    import time

    from pinadapt.campaign.cases import limit_threads_once

    limit_threads_once()
    t0, c0, th0 = time.perf_counter(), time.process_time(), time.thread_time()
    ceiling.case_work(n)
    return time.perf_counter() - t0, time.process_time() - c0, time.thread_time() - th0


def task_cpu(rounds: int, n: int = 8) -> None:
    """The same cases in this process and as a task of a 1-worker Dask cluster, alternated: the task thread's CPU,
    its worker process's CPU meanwhile (the event loop and the other threads) and this process's."""
    import psutil
    from distributed import Client

    with dask_cluster(1) as c, Client(c.address) as client:
        worker = psutil.Process(c.workers[0].pid)
        client.submit(_timed_cases, 1, pure=False).result()  # warm-up: imports, caches
        _timed_cases(1)
        for r in range(rounds):
            here = _timed_cases(n)[1]
            a = sum(worker.cpu_times()[:2])
            wall, _, thread = client.submit(_timed_cases, n, pure=False).result()
            total = sum(worker.cpu_times()[:2]) - a
            extra = total / thread - 1
            print(f"round {r}: {n} cases in this process {here:.3f} s CPU; as a Dask task: its thread {thread:.3f} s, "
                  f"the worker process {total:.3f} s ({extra:+.1%} beyond the task), wall {wall:.3f} s")  # fmt: skip


def _empty_batch(raw: dict, batch: list, work_s: float = 0.1) -> bytes:
    """A task of ``work_s`` seconds of CPU in a plain loop (so that the tasks end apart, as a campaign's do),
    returning what a batch of 6 cases returns (its rows, pickled: about 3 kB)."""
    import pickle
    import time

    t0 = time.thread_time()
    while time.thread_time() - t0 < work_s:
        pass
    return pickle.dumps(([({"case": 0, "controller": "pd", "params": dict(raw)}, 0.0)] * 12, {}))


def task_overhead(n: int, rounds: int = 2) -> None:
    """CPU per task of ``n`` tasks of 0.1 s of CPU each on a 2-worker cluster beyond that work, by process
    (scheduler, workers, this one), submitted
    and awaited, with the result fetched through the scheduler (``f.result()`` of every finished future), by
    ``as_completed(futures, with_results=True)`` (what a campaign does), from the worker directly
    (``client.gather(f, direct=True)``) and not fetched (only awaited)."""
    import pickle
    import time

    import psutil
    from distributed import Client, as_completed
    from distributed.sizeof import safe_sizeof

    from pinadapt.campaign.cases import run_batch, run_packed

    batch = [(i, [c["label"] if "label" in c else c["name"] for c in SPEC["controllers"]]) for i in range(6)]
    for what, obj in (("rows", run_batch(SPEC, batch)), ("pickled", run_packed(SPEC, batch))):
        t0 = time.thread_time()
        for _ in range(100):
            safe_sizeof(obj)
        print(f"dask.sizeof of a 6-case batch's result, {what}: {(time.thread_time() - t0) * 10:.3f} ms CPU")
    with dask_cluster(2) as c, Client(c.address) as client:
        procs = {"scheduler": [c.scheduler.pid], "workers": [w.pid for w in c.workers], "this process": [os.getpid()]}
        ps = {k: [psutil.Process(p) for p in v] for k, v in procs.items()}

        def cpu() -> dict[str, float]:
            return {k: sum(sum(p.cpu_times()[:2]) for p in v) for k, v in ps.items()}

        client.gather(client.map(_empty_batch, [SPEC] * 4, [[(i, [])] for i in range(4)], pure=False))  # warm-up
        for r in range(rounds):
            modes = ("fetched", "fetched by as_completed", "fetched directly", "awaited only")
            for mode in modes if r % 2 == 0 else modes[::-1]:
                a, t0 = cpu(), time.perf_counter()
                futures = client.map(_empty_batch, [SPEC] * n, [[(i, [])] for i in range(n)], retries=2, pure=False)
                if mode == "fetched by as_completed":  # what a campaign does
                    for _, packed in as_completed(futures, with_results=True):
                        pickle.loads(packed)
                for f in () if mode == "fetched by as_completed" else as_completed(futures):
                    if mode == "fetched":
                        pickle.loads(f.result())
                    elif mode == "fetched directly":
                        pickle.loads(client.gather(f, direct=True))
                wall, b = time.perf_counter() - t0, cpu()
                del futures
                b["workers"] -= 0.1 * n  # the tasks' own work
                per = {k: (b[k] - a[k]) / n * 1e3 for k in a}
                print(f"round {r}: {n} tasks of 0.1 s, result {mode}: CPU per task "
                      + ", ".join(f"{k} {v:.1f} ms" for k, v in per.items())
                      + f" (total {sum(per.values()):.1f} ms); wall {wall:.2f} s, load {os.getloadavg()[0]:.1f}",
                      flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
