"""Threads of the BLAS library: pinadapt's matrices are 3x3 to 24x24, where threads only contend."""

from __future__ import annotations

import ctypes
import os


def limit_blas_threads(n: int = 1) -> list[str]:
    """Limit the OpenBLAS libraries numpy and scipy loaded to ``n`` threads; returns the libraries limited.

    The controllers multiply and factorize 3x3 to 9x9 matrices: BLAS threads only contend there, and on a busy
    2-core machine a threaded ``scipy.linalg.expm`` made a 0.1 s run take 2-5 s. The environment variables
    (``OPENBLAS_NUM_THREADS``) act only before numpy is imported, so this calls the libraries' own setters.
    """
    done: list[str] = []
    try:
        with open("/proc/self/maps") as fh:
            paths = {line.split()[-1] for line in fh if "openblas" in line.lower() and "/" in line}
    except OSError:  # not Linux: nothing to do
        return done
    names = ("openblas_set_num_threads", "scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads")
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in names:
            fn = getattr(lib, name, None)
            if fn is not None:
                fn(int(n))
                done.append(os.path.basename(path))
                break
    return done
