"""Where the CPU of ``pinadapt paper`` goes, and the floor its outputs set on this machine's cores.

Runs :func:`pinadapt.experiments.run_paper` once (into a scratch folder, ``--jobs`` workers) and prints its
timings: the CPU of every process (this one and the workers), the CPU of the distinct closed-loop runs summed over
the workers, the figures' CPU, and what is left (set-up, the analyses, pickling, writing). Every run feeds an output
(Table 1, its figures, the replica spreads, the sensitivity tables and the claims), so the runs' CPU divided by the
cores is a floor of the command's wall time with this simulation code, and (runs + figures) / cores the floor of
the whole; per experiment, the runs' CPU and count.

    python scripts/paper_floor.py [--jobs 2] [--cores 2]
"""

from __future__ import annotations

import argparse
import collections
import os
import tempfile
import time

from pinadapt.experiments import reproduce, runner


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=None, help="worker processes (default one per core)")
    ap.add_argument("--cores", type=int, default=None, help="cores of the floor (default this machine's)")
    args = ap.parse_args(argv)
    cores = args.cores or runner.default_jobs()
    per: dict[str, list[float]] = collections.defaultdict(list)
    seen = set()
    original = reproduce.CaseBatch.results

    def results(self, first=None):  # what the batch ran, per experiment (each distinct run once)
        out = original(self, first)
        for i, cr in self.runs.items():
            if i not in seen:
                seen.add(i)
                per[cr.case.experiment].append(cr.cpu_s)
        return out

    reproduce.CaseBatch.results = results
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="pinadapt-paper-floor-") as tmp:
        t0 = time.perf_counter()
        pr = reproduce.run_paper(tmp, jobs=args.jobs, progress=False)
        wall = time.perf_counter() - t0
    t = pr.timings
    runs, figs, every = (
        t["runs CPU (sum over the workers)"],
        t["figures CPU (sum over the workers)"],
        t["cpu of every process"],
    )
    print(
        f"pinadapt paper, jobs {args.jobs or runner.default_jobs()}: wall {wall:.1f} s, "
        f"load {load0:.1f} -> {os.getloadavg()[0]:.1f}"
    )
    print(
        f"CPU of every process {every:.1f} s: runs {runs:.1f} s ({sum(len(v) for v in per.values())} distinct), "
        f"figures {figs:.1f} s ({len(pr.figures)}), the rest {every - runs - figs:.1f} s"
    )
    for name, v in per.items():
        print(f"  {name}: {len(v)} runs, {sum(v):.1f} s CPU")
    print(
        f"floor on {cores} cores: the runs {runs / cores:.1f} s, runs + figures {(runs + figs) / cores:.1f} s, "
        f"everything {every / cores:.1f} s"
    )


if __name__ == "__main__":
    main()
