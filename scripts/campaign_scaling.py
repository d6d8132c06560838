"""Repeated, alternated measurements of the campaign benchmark's throughput (``pinadapt.campaign.scaling``).

The numbers of docs/campaigns.md's scaling table beyond the bench run: per round, one worker in this process, two
local workers, and a 2-worker Dask cluster on 127.0.0.1 with its workers' statistical profiler on and off (and,
with ``--batches``, off with other task sizes). Speed-up = one worker's wall time / the run's; "inside" = the run's
seconds inside the simulations / one worker's (above 1 where the runs themselves are slower side by side).

    python scripts/campaign_scaling.py --rounds 3 [--batches 6 2]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import tempfile
import time

from pinadapt.campaign import scaling
from pinadapt.campaign.cluster import dask_cluster
from pinadapt.campaign.execute import run

PROFILE = "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED"


def timed(**kw) -> tuple[float, float]:
    """Wall time and seconds inside the runs of the benchmark spec run once with ``kw`` [s]."""
    with tempfile.TemporaryDirectory(prefix="pinadapt-scaling-") as tmp:
        t0 = time.perf_counter()
        res = run(scaling.BENCH_SPEC, tmp, progress=False, figures=False, **kw)
        return time.perf_counter() - t0, res.sim_time_s


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--batches", type=int, nargs="*", default=[], help="extra Dask task sizes [cases], profiler off")
    args = ap.parse_args(argv)
    timed(workers=1, cases=2)  # warm-up: imports, caches
    with contextlib.ExitStack() as stack:
        addr = {}
        for profile in ("True", "False"):
            os.environ[PROFILE] = profile  # read when the cluster starts; dask_cluster keeps what it says
            addr[profile] = stack.enter_context(dask_cluster(2)).address
        os.environ.pop(PROFILE)
        for a in addr.values():
            timed(scheduler=a, cases=4)  # warm-up of the workers
        for r in range(args.rounds):
            one, one_in = timed(workers=1)
            runs = {"2 local workers": timed(workers=2)}
            runs["dask, profiler on"] = timed(scheduler=addr["True"])
            runs["dask, profiler off"] = timed(scheduler=addr["False"])
            for b in args.batches:
                runs[f"dask, profiler off, {b} cases a task"] = timed(scheduler=addr["False"], batch=b)
            load = os.getloadavg()[0]
            for name, (wall, inside) in runs.items():
                print(f"round {r} (load {load:.1f}): {name}: speed-up {one / wall:.2f}x, inside {inside / one_in:.2f}")


if __name__ == "__main__":
    main()
