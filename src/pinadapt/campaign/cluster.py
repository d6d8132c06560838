"""A real Dask cluster on this machine: a ``dask scheduler`` and ``dask worker`` processes on 127.0.0.1.

What a user runs on a cluster by hand (see ``docs/campaigns.md``), started as subprocesses for the tests and the
benchmark. Every process binds to the loopback address only: the scheduler on a free port written to a scheduler
file; no dashboards, and their HTTP servers (which serve health routes even then) on loopback too. The workers
have one thread each, no nanny (a killed worker stays dead, as a lost machine would), Dask's profiler off and its
periodic timers slowed (:data:`QUIET_CONFIG`). :func:`dask_cluster`
stops every process it started, also on errors.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from ..exceptions import PinadaptError


@dataclass
class DaskCluster:
    """A running cluster: the scheduler's ``address`` (tcp://127.0.0.1:PORT) and the processes."""

    address: str
    scheduler: subprocess.Popen
    workers: list[subprocess.Popen] = field(default_factory=list)


#: Dask's periodic timers, slowed for campaigns of CPU-bound tasks (seconds, not milliseconds): the event loop's
#: tick (default 20 ms, which only times the loop for its "unresponsive" warning), the worker's memory monitor
#: (100 ms; a campaign's tasks hold a few MB) and the system monitor (500 ms, for the dashboard). An idle 2-worker
#: cluster on the 2-core machine took 8.8% of a core with the defaults and 1.7% with these (scheduler and each
#: worker 2.9-3.0% -> 0.5-0.7%; psutil CPU times over 10 s, docs/campaigns.md); every process of the cluster
#: competes with the workers for the same cores.
QUIET_CONFIG = {
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
}


def config_env(config: dict[str, str]) -> dict[str, str]:
    """Dask configuration keys as the environment variables that set them in a new process
    (``distributed.admin.tick.interval`` -> ``DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL``)."""
    return {"DASK_" + "__".join(k.split(".")).replace("-", "_").upper(): v for k, v in config.items()}


def _dask() -> list[str]:
    return [sys.executable, "-m", "dask"]


def _stop(procs: list[subprocess.Popen], timeout: float = 10.0) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    t_end = time.monotonic() + timeout
    for p in procs:
        try:
            p.wait(max(t_end - time.monotonic(), 0.1))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@contextmanager
def dask_cluster(
    workers: int = 2, *, timeout: float = 120.0, env: Mapping[str, str] | None = None
) -> Iterator[DaskCluster]:
    """Start ``dask scheduler`` and ``workers`` ``dask worker`` processes on 127.0.0.1; stop them on exit.

    Parameters
    ----------
    workers : worker processes (one thread each).
    timeout : seconds to wait for the scheduler and every worker to be up [s].
    env : variables set in the processes' environment over this process's (e.g. :func:`config_env` of Dask
        settings); the profiler and the timers below are set only where neither names them.
    """
    tmp = Path(tempfile.mkdtemp(prefix="pinadapt-dask-"))
    sched_file = tmp / "scheduler.json"
    out = subprocess.DEVNULL
    env = {**os.environ, **(env or {})}
    # Dask's statistical profiler samples a worker's task thread every 10 ms: on the campaign benchmark it cost up
    # to a quarter of 2 workers' throughput on a 2-core machine (docs/campaigns.md). Off unless the environment says.
    env.setdefault("DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED", "False")
    for k, v in config_env(QUIET_CONFIG).items():  # and the timers (above)
        env.setdefault(k, v)
    procs: list[subprocess.Popen] = []
    try:
        sched = subprocess.Popen(
            [*_dask(), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--dashboard-address", "127.0.0.1:0",
             "--scheduler-file", str(sched_file)],
            stdout=out, stderr=out, env=env, cwd=tmp,
        )  # fmt: skip
        procs.append(sched)
        t_end = time.monotonic() + timeout
        address = None
        while address is None:
            if sched.poll() is not None:
                raise PinadaptError(f"dask scheduler exited with status {sched.returncode}")
            if time.monotonic() > t_end:
                raise PinadaptError(f"dask scheduler did not start within {timeout:g} s")
            try:
                address = json.loads(sched_file.read_text())["address"]
            except (OSError, ValueError, KeyError):
                time.sleep(0.1)
        cluster = DaskCluster(address, sched)
        for _ in range(workers):
            w = subprocess.Popen(
                [*_dask(), "worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-nanny",
                 "--no-dashboard", "--dashboard-address", "127.0.0.1:0", "--death-timeout", "60"],
                stdout=out, stderr=out, env=env, cwd=tmp,
            )  # fmt: skip
            procs.append(w)
            cluster.workers.append(w)
        from distributed import Client

        with Client(address, timeout=timeout) as client:
            client.wait_for_workers(workers, timeout=max(t_end - time.monotonic(), 1.0))
        yield cluster
    finally:
        _stop(procs)
        shutil.rmtree(tmp, ignore_errors=True)


__all__ = ["QUIET_CONFIG", "DaskCluster", "config_env", "dask_cluster"]
