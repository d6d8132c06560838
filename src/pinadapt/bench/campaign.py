"""``campaign/<how>``: the wall time per case of a small campaign with 1 worker, 2 local workers and 2 Dask workers,
and ``campaign/machine-ceiling/<kind>``: what the machine gives two plain processes doing the same work at once.

:mod:`pinadapt.campaign.scaling` runs its benchmark spec with each, alternated over rounds that each begin with
the machine's ceiling (:mod:`pinadapt.campaign.ceiling`); ``floor_us`` is the seconds inside the runs per case and
worker, the notes give the speed-ups over 1 worker (median and range over the rounds), the ceiling of the same
rounds beside them, and the machinery's overhead (drawing, scheduling, recording).
"""

from __future__ import annotations

from .entries import Log, entry
from .harness import BenchConfig, Timing

#: The targets of the speed-ups over 1 worker.
TARGETS = {"2-workers": 1.8, "dask-2-workers": 1.7}


def _range(s: dict, fmt: str = ".2f", unit: str = "x") -> str:
    """``1.80x`` or ``1.80x (median; 1.70-1.90x over 3 rounds)``."""
    if s["n"] == 1:
        return f"{s['median']:{fmt}}{unit}"
    return f"{s['median']:{fmt}}{unit} (median; {s['min']:{fmt}}-{s['max']:{fmt}}{unit} over {s['n']} rounds)"


def _cpu_note(r: dict) -> str:
    parts = [f"{role} {sec:.2f} s" for role, sec in r["cpu_s"].items()]
    if pool := r.get("pool_workers"):
        parts[-1] += f" (system {pool['system_s']:.2f} s, {pool['minor_faults']} page faults)"
    line = r.get("timeline") or {}
    if "other_cpu_s" in line:
        parts.append(
            f"the workers' CPU in their batches {line['tasks_cpu_s']:.2f} s and outside {line['other_cpu_s']:.2f} s"
        )
    share = r.get("other_cpu_share")
    other = f"; other processes {share:.0%} of the cores" if share is not None else ""
    idle = ""
    if line.get("batches"):
        idle = (
            f"; wall [s]: first batch at {line['first_start_s']:.3f}, between batches {line['between_s']:.3f} (all "
            f"workers), one worker idle at the end {line['finish_spread_s']:.3f}, after the last batch "
            f"{line['after_s']:.3f} ({line['batches']} batches)"
        )
    return f"CPU: {', '.join(parts)}; workers busy in runs {r['utilization']:.0%} of the wall time{other}{idle}"


def bench_campaign(
    *,
    dask: bool = True,
    rounds: int = 3,
    spec: dict | None = None,
    ceiling_amount: dict | None = None,
    log: Log = lambda s: None,
) -> list[Timing]:
    """``campaign/<how>``: wall time per case of :data:`pinadapt.campaign.scaling.BENCH_SPEC` with 1 worker,
    2 local workers and a 2-worker Dask cluster, against the seconds inside the runs (``floor_us``), the median
    round of ``rounds``; the notes give the speed-ups over 1 worker, the machinery's overhead per case and the CPU
    time of each process. ``campaign/machine-ceiling/<kind>``: the ceiling's work of two processes done by one
    process after the other (``median_us``: 2 t1) against both at once (``floor_us``: t2), so that ``ratio`` is the
    throughput of 2 processes over 1 (:mod:`pinadapt.campaign.ceiling`), the median round's. ``spec`` and
    ``ceiling_amount``: other work than the benchmark's (for tests)."""
    from ..campaign.scaling import measure, median_round

    got = measure(spec, dask=dask, rounds=rounds, ceiling_amount=ceiling_amount, log=log)
    ceiling = got.pop("machine-ceiling", {})
    out = []
    for key, r in got.items():
        per_case = r["wall_s"] / r["cases"] * 1e6
        note = f"{r['cases']} cases, {r['cases_per_s']:.2f} cases/s"
        if key == "1-worker":
            note += f"; machinery overhead {r['overhead_fraction']:.1%} of the simulation time (target < 5%)"
        else:
            note += f"; speed-up {_range(r['speedup'])} over 1 worker (target >= {TARGETS[key]:g}x)"
            if "case" in ceiling:
                note += f"; machine ceiling on the same cases {_range(ceiling['case']['ratio'])}"
                note += f", the speed-up over it {_range(r['of_ceiling'], unit='')}"
        note += f"; {_cpu_note(r)}"
        out.append(
            Timing(f"campaign/{key}", per_case, per_case, len(r["rounds"]), note=note).with_floor(
                r["sim_s"] / r["cases"] * 1e6 / (1 if key == "1-worker" else 2)
            )
        )
    for kind, c in ceiling.items():
        mid = median_round(c["rounds"], "ratio")
        note = (
            f"throughput of 2 processes over 1 on the same work (2 t1 / t2): {_range(c['ratio'])}; side by side "
            f"each process's CPU time {_range(c['cpu_slowdown'], '.3f')} and wall time {_range(c['wall_slowdown'])}"
            " that of alone"
        )
        if c["other_cpu_share"] is not None:
            note += f"; other processes {_range(c['other_cpu_share'], '.0%', '')} of the cores"
        serial = 2 * mid["one_s"] * 1e6
        out.append(
            Timing(f"campaign/machine-ceiling/{kind}", serial, serial, len(c["rounds"]), note=note).with_floor(
                mid["two_s"] * 1e6
            )
        )
    return out


@entry("campaign")
def bench_campaign_entry(cfg: BenchConfig, log: Log) -> list[Timing]:
    """:func:`bench_campaign` when ``cfg.campaign`` (with Dask when ``cfg.campaign_dask``)."""
    if not cfg.campaign:
        return []
    return bench_campaign(dask=cfg.campaign_dask, rounds=cfg.campaign_rounds, log=log)


__all__ = ["TARGETS", "bench_campaign"]
