"""Benchmarks: control-step latency, plant and simulation speed, growth with n, against the Pinocchio floor.

Run on demand (``pinadapt bench --json bench.json``), never as a timed unit test. Every figure is a median (and a
90th percentile) over repetitions after a warm-up, in microseconds, with the garbage collector off while timing:

``step/<controller>/<robot>``
    one control step as the loop makes it, ``compute_into(k, x, ff, fb)`` (the controller's form of
    ``compute(k, q, v)``) then ``observe(k, tau)``, replayed along a recorded closed-loop run (the same inputs the
    controller saw in the simulation, so the RLS evolves exactly as it did there).
``reset/<controller>/<robot>``
    ``reset(reference)``: everything precomputed from the reference (nominal torques, linearization, the backward
    Riccati pass of Eqs. (18)-(19)).
``plant-step/<robot>``
    one RK4 period of the true plant as the loop makes it (``Plant.step_into``), replaying the recorded torques.
``sim/<controller>/<robot>``
    the wall time of :func:`pinadapt.simulate` over the whole run (1 s at 1 kHz), reset included.
``bare/pd/<robot>``
    the barest Python form of the PD run (:func:`~pinadapt.bench.floors.bare_pd_loop`: the floor's calls and the
    arithmetic between them, no records, checks or clipping), against the floor of ``sim/pd``: what no Python loop
    can do without.
``replan/<controller>/<robot>``, ``replan-rest/...``, ``replan-hold/...``, ``replan-period/``, ``-terminal/``
    the ``Tracker.replan`` call mid-motion onto a new motion, the rest of the same motion, the same hold, and the
    worst period of the new motion's sliced precompute (:mod:`~pinadapt.bench.replan`), against the normal period;
    ``replan-ahead-period/...``: the same motion announced ahead (``Tracker.replan(new, lead=H)``).
``paper``
    the wall time of the ``pinadapt paper`` command, in a subprocess.
``campaign/<how>``
    the wall time per case of a small campaign (:mod:`pinadapt.campaign.scaling`) with 1 worker, 2 local workers
    and a 2-worker Dask cluster on 127.0.0.1; ``floor_us`` is the seconds inside the runs per case and worker, the
    notes give the speed-ups over 1 worker and the machinery's overhead (drawing, scheduling, recording).
``delay-step/adaptive-residual/D<d>/<robot>``
    the ``adaptive-residual`` step on a loop of D = 0, 1, 2 periods of delay (told to the controller), replayed
    alternately; the delayed ones carry the D = 0 step as their floor (:mod:`~pinadapt.bench.delay`).
``peer/<peer>/pd/<robot>``
    the paper's PD closed loop built in Drake (``drake``) and in the Robotics Toolbox for Python (``rtb``) as their
    users would, when installed (``pinadapt[peers]``); max errors checked equal to pinadapt's; ratio = the time of
    :func:`pinadapt.simulate` / the peer's (:mod:`~pinadapt.bench.peers`).
``floor/<what>/<robot>``
    the bare calls a step cannot avoid, timed in the same run: one RNEA, one ABA, RNEA and CRBA (the PD step's two
    torques), the four ABA of an RK4 period,
    the RLS update (Eqs. 14-15) and the gain (Eq. 23) each written as the obvious numpy expressions, one
    linearization (RNEA + ``computeABADerivatives``). A result with a floor carries ``floor_us`` and
    ``ratio = median_us / floor_us``.

The floor of a simulation is ``floor(reset) + N (floor(step) + floor(rk4))``; that of a reset is ``N + 1`` times
the per-sample floor (one RNEA, or one linearization for the analytic controllers).


The package: :mod:`~pinadapt.bench.harness` (figures, timing, the configuration), :mod:`~pinadapt.bench.machine`
(machine description, BLAS threads), :mod:`~pinadapt.bench.floors`, :mod:`~pinadapt.bench.entries` (the registry
:data:`~pinadapt.bench.entries.ENTRIES` of benchmark entries and :func:`run_benchmarks`) and
:mod:`~pinadapt.bench.report`.
"""

from __future__ import annotations

from .campaign import bench_campaign
from .delay import bench_delay
from .entries import (
    ENTRIES,
    bench_paper,
    bench_robot,
    chain_urdf,
    closed_loop,
    entries_to_run,
    entry,
    paper_command,
    replay_plant,
    replay_steps,
    run_benchmarks,
    write_chain,
)
from .floors import RESET_FLOOR, STEP_FLOOR, bare_pd_loop, floor_functions
from .harness import (
    CONTROLLER_NAMES,
    ROBOTS,
    SCALING_CONTROLLERS,
    SCALING_N,
    BenchConfig,
    Timing,
    missing,
    summarize,
    time_calls,
)
from .machine import THREAD_ENV, blas_threads, limit_blas_threads, machine_info
from .peers import PEERS, bench_peers, drake_pd_loop, peer_missing, rtb_pd_loop
from .plants import bench_plants
from .processes import PROCESSES, time_processes
from .replan import REPLAN_CONTROLLERS, bench_replan, replan_references
from .report import format_table, growth_exponent, plot_scaling, result_map, scaling_points

__all__ = [
    "CONTROLLER_NAMES",
    "ENTRIES",
    "bench_delay",
    "bench_plants",
    "RESET_FLOOR",
    "ROBOTS",
    "SCALING_CONTROLLERS",
    "SCALING_N",
    "STEP_FLOOR",
    "THREAD_ENV",
    "BenchConfig",
    "Timing",
    "bench_campaign",
    "bench_paper",
    "bench_robot",
    "blas_threads",
    "chain_urdf",
    "closed_loop",
    "entries_to_run",
    "entry",
    "bare_pd_loop",
    "floor_functions",
    "format_table",
    "growth_exponent",
    "limit_blas_threads",
    "machine_info",
    "missing",
    "PEERS",
    "PROCESSES",
    "REPLAN_CONTROLLERS",
    "bench_replan",
    "replan_references",
    "bench_peers",
    "drake_pd_loop",
    "peer_missing",
    "rtb_pd_loop",
    "time_processes",
    "paper_command",
    "plot_scaling",
    "replay_plant",
    "replay_steps",
    "result_map",
    "run_benchmarks",
    "scaling_points",
    "summarize",
    "time_calls",
    "write_chain",
]
