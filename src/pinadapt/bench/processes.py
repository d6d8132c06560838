"""Whole processes and the cost of the metrics: what a user waits for beside the loop itself.

``process/python-pinocchio``
    ``python -c "import pinocchio, numpy"``: the baseline every pinadapt process pays.
``process/help``, ``process/simulate-pd``
    ``pinadapt --help`` and ``pinadapt simulate --controller pd`` as subprocesses; ratio = time / baseline.
``metrics/<robot>``
    :func:`pinadapt.compute_metrics` of a PD run (with the arm, for the end-effector error); ratio = time /
    ``sim/pd`` of the same run, timed in alternation with it.

The processes are timed in alternation (baseline, help, simulate, baseline, ...), so that a burst of load from
other processes falls on all of them alike; each ratio is of medians. The pinadapt entries say whether the
processes load pinadapt's modules from cached bytecode or compile them from source (:func:`bytecode_note`): the
baseline's numpy and Pinocchio always come compiled from site-packages, while an editable install with
``PYTHONDONTWRITEBYTECODE`` set compiles in every process the modules of pinadapt a PD run loads (38 of them took
0.14-0.18 s of CPU for `compile` alone at load 12 on the 2-core machine of docs/bench.md; 26 since the start-up
changes described there). The processes inherit the BLAS thread variables that the bench's
:func:`~pinadapt.bench.machine.limit_blas_threads` sets, so the baseline's OpenBLAS starts with one thread, as
the pinadapt processes' do.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from functools import partial

import numpy as np

from ..closed_loop import simulate
from ..metrics import compute_metrics
from .entries import Log, closed_loop, entry
from .harness import BenchConfig, Timing, missing, summarize, time_calls

#: The processes timed, by name: the command after the Python interpreter.
PROCESSES = {
    "process/python-pinocchio": ["-c", "import pinocchio, numpy"],
    "process/help": ["-m", "pinadapt", "--help"],
    "process/simulate-pd": ["-m", "pinadapt", "simulate", "--controller", "pd"],
}
BASELINE = "process/python-pinocchio"


def bytecode_note() -> str:
    """How the timed processes get pinadapt's modules: from cached bytecode, or compiled from source in each."""
    import importlib.util

    from .. import cli

    cached = os.path.exists(importlib.util.cache_from_source(cli.__file__))
    if cached:
        return "pinadapt's bytecode cached"
    if sys.flags.dont_write_bytecode:
        return "pinadapt compiled from source in every process (PYTHONDONTWRITEBYTECODE set, no cached bytecode)"
    return "pinadapt's bytecode written by the warm-up round"


def time_processes(repeat: int, timeout: float = 300.0) -> list[Timing]:
    """Wall times of :data:`PROCESSES`: ``repeat`` rounds in alternation after a warm-up round, in a scratch folder."""
    times: dict[str, list[float]] = {name: [] for name in PROCESSES}
    with tempfile.TemporaryDirectory(prefix="pinadapt-bench-process-") as tmp:
        for i in range(repeat + 1):
            for name, args in PROCESSES.items():
                t0 = time.perf_counter()
                try:
                    proc = subprocess.run(
                        [sys.executable, *args], cwd=tmp, capture_output=True, text=True, timeout=timeout
                    )
                except subprocess.TimeoutExpired:
                    return [missing(name, f"timed out after {timeout:g} s")]
                dt = time.perf_counter() - t0
                if proc.returncode != 0:
                    tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or [""]
                    return [missing(name, f"exit status {proc.returncode}: {tail[0]}")]
                if i:  # round 0 warms the file cache
                    times[name].append(dt)
    code = bytecode_note()
    out = {
        name: summarize(
            name, t, note=" ".join(["python", *PROCESSES[name]]) + ("" if name == BASELINE else f"; {code}")
        )
        for name, t in times.items()
    }
    base = out[BASELINE].median_us
    return [out[BASELINE]] + [t.with_floor(base) for name, t in out.items() if name != BASELINE]


@entry("processes")
def bench_processes(cfg: BenchConfig, log: Log) -> list[Timing]:
    """:func:`time_processes` with ``cfg.sims`` rounds."""
    log("processes")
    return time_processes(cfg.sims)


@entry("metrics")
def bench_metrics(cfg: BenchConfig, log: Log) -> list[Timing]:
    """``metrics/<robot>``: compute_metrics of a PD run against the run itself, for every robot of ``cfg``."""
    out: list[Timing] = []
    for robot in cfg.robots:
        log(f"metrics on {robot}")
        setup, result = closed_loop(robot, "pd", payload=cfg.payload.get(robot, 0.0), duration=cfg.duration)
        sims, mets = [], []
        for _ in range(cfg.sims):
            sims.append(time_calls(partial(simulate, setup.controller, setup.plant, setup.reference), 1, warmup=0))
            mets.append(time_calls(partial(compute_metrics, result, robot=setup.true_robot), 1, warmup=0))
        sim = summarize(f"sim/pd/{robot}", np.concatenate(sims))
        out.append(
            summarize(f"metrics/{robot}", np.concatenate(mets), note="ratio to sim/pd").with_floor(sim.median_us)
        )
    return out


__all__ = ["BASELINE", "PROCESSES", "bench_metrics", "bench_processes", "bytecode_note", "time_processes"]
