"""The machine a benchmark ran on: CPU, cores, load, library versions, and the BLAS thread cap."""

from __future__ import annotations

import os
import platform
import time

import numpy as np
import pinocchio as pin

from .. import validation as val
from ..blas import blas_threads
from ..blas import limit_blas_threads as _limit_blas_threads

#: Environment variables that cap the BLAS/OpenMP thread pools.
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")


def limit_blas_threads(threads: int = 1) -> dict:
    """Cap the BLAS thread pools of this process (and of its subprocesses) at ``threads``, and report them.

    Threaded OpenBLAS gains nothing on the tiny matrices of a control step, and when another process keeps a core
    busy its threads wait for each other: on this 2-core machine, with one CPU-bound process beside it, the reset
    of ``onestep-analytic`` on the PUMA took 1.56 s with two threads against 0.17 s with one (0.053 s either way
    on an idle machine). The cap is :func:`pinadapt.blas.limit_blas_threads` (threadpoolctl, which every
    ``pinadapt`` command applies); the environment variables are set too, for subprocesses.

    Returns
    -------
    dict : ``threads``, ``env``, ``method`` and the libraries with their thread counts after the call.
    """
    threads = val.integer("threads", threads, low=1)
    for name in THREAD_ENV:
        os.environ[name] = str(threads)
    _limit_blas_threads(threads)
    return {
        "threads": threads,
        "env": {k: os.environ[k] for k in THREAD_ENV},
        "method": "threadpoolctl",
        "libraries": blas_threads(),
    }


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info(blas: dict | None = None) -> dict:
    """A description of the machine and the software: CPU, cores, load, Python, numpy, scipy, Pinocchio, BLAS."""
    import scipy

    from .. import __version__

    try:
        affinity = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        affinity = None
    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    return {
        "description": f"{_cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"numpy {np.__version__}, Pinocchio {pin.__version__}",
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "cores_available": affinity,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "pinocchio": pin.__version__,
        "pinadapt": __version__,
        "blas": blas if blas is not None else {"threads": None, "env": {k: os.environ.get(k) for k in THREAD_ENV}},
        "load_average": load,
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


__all__ = ["THREAD_ENV", "blas_threads", "limit_blas_threads", "machine_info"]
