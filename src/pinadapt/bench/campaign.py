"""``campaign/<how>``: the wall time per case of a small campaign with 1 worker, 2 local workers and 2 Dask workers.

:mod:`pinadapt.campaign.scaling` runs its benchmark spec with each; ``floor_us`` is the seconds inside the runs per
case and worker, the notes give the speed-ups over 1 worker and the machinery's overhead (drawing, scheduling,
recording).
"""

from __future__ import annotations

from .entries import Log, entry
from .harness import BenchConfig, Timing


def bench_campaign(*, dask: bool = True, log: Log = lambda s: None) -> list[Timing]:
    """``campaign/<how>``: wall time per case of :data:`pinadapt.campaign.scaling.BENCH_SPEC` with 1 worker,
    2 local workers and a 2-worker Dask cluster, against the seconds inside the runs (``floor_us``); the notes give
    the speed-ups over 1 worker and the machinery's overhead per case."""
    from ..campaign.scaling import measure

    got = measure(dask=dask, log=log)
    one = got["1-worker"]
    out = []
    for key, r in got.items():
        per_case = r["wall_s"] / r["cases"] * 1e6
        note = f"{r['cases']} cases, {r['cases_per_s']:.2f} cases/s"
        if key == "1-worker":
            note += f"; machinery overhead {r['overhead_fraction']:.1%} of the simulation time (target < 5%)"
        else:
            target = 1.8 if key == "2-workers" else 1.7
            note += f"; speed-up {one['wall_s'] / r['wall_s']:.2f}x over 1 worker (target >= {target:g}x)"
        out.append(
            Timing(f"campaign/{key}", per_case, per_case, 1, note=note).with_floor(
                r["sim_s"] / r["cases"] * 1e6 / (1 if key == "1-worker" else 2)
            )
        )
    return out


@entry("campaign")
def bench_campaign_entry(cfg: BenchConfig, log: Log) -> list[Timing]:
    """:func:`bench_campaign` when ``cfg.campaign`` (with Dask when ``cfg.campaign_dask``)."""
    if not cfg.campaign:
        return []
    return bench_campaign(dask=cfg.campaign_dask, log=log)


__all__ = ["bench_campaign"]
