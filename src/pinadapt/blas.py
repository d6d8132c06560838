"""Threads of the BLAS libraries: pinadapt's matrices are 3x3 to 24x24, where threads only contend.

On a busy 2-core machine a threaded ``scipy.linalg.expm`` made a 0.1 s run take 2-5 s. The environment variables
(``OPENBLAS_NUM_THREADS``) act only before numpy is imported, so the limit is set through threadpoolctl, which
calls each loaded library's own setter. scipy is imported lazily, and its BLAS with it: :func:`scipy_linalg`
imports it and applies the limit set here to it.
"""

from __future__ import annotations

import os
import types

#: The limit set by :func:`limit_blas_threads` (None: none set), applied to libraries loaded later.
_LIMIT: int | None = None
_SCIPY_LIMITED = False


def limit_blas_threads(n: int = 1) -> list[str]:
    """Limit the BLAS libraries loaded in this process to ``n`` threads.

    Libraries loaded later (scipy's, on its first import through :func:`scipy_linalg`) get the same limit.

    Parameters
    ----------
    n : int
        Threads per BLAS library (1: fastest on the small matrices of a control step).

    Returns
    -------
    list of str
        The file names of the libraries limited.
    """
    global _LIMIT, _SCIPY_LIMITED
    from threadpoolctl import threadpool_limits

    _LIMIT, _SCIPY_LIMITED = int(n), False
    threadpool_limits(limits=_LIMIT, user_api="blas")
    return [lib["library"] for lib in blas_threads()]


#: The variables a BLAS library reads its thread count from when it loads, in its order; ``OMP_NUM_THREADS`` after.
THREAD_VARIABLES = (("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS"), ("MKL_NUM_THREADS",), ("BLIS_NUM_THREADS",))


def environment_limits(n: int) -> bool:
    """Whether the environment starts every BLAS library at ``n`` threads: for OpenBLAS, MKL and BLIS alike, the
    first of its variables in :data:`THREAD_VARIABLES` that is set, else ``OMP_NUM_THREADS``, is ``n``.

    A library loaded after this holds (numpy's, when numpy is not imported yet) starts with ``n`` threads, and
    :func:`limit_blas_threads` would change nothing (``pinadapt bench --threads`` sets all four for its
    subprocesses)."""
    for names in THREAD_VARIABLES:
        value = next((os.environ[k] for k in (*names, "OMP_NUM_THREADS") if os.environ.get(k, "").strip()), None)
        try:
            if value is None or int(value) != n:
                return False
        except ValueError:
            return False
    return True


def limited_by_environment(n: int) -> None:
    """Record the limit ``n`` that :func:`environment_limits` found in the environment, without threadpoolctl
    (whose import and library scan cost a ``pinadapt`` process some 20 ms of CPU): the libraries loaded since
    started with it, scipy's gets it through :func:`scipy_linalg` as after :func:`limit_blas_threads`."""
    global _LIMIT, _SCIPY_LIMITED
    _LIMIT, _SCIPY_LIMITED = int(n), False


def blas_threads() -> list[dict]:
    """The BLAS libraries loaded in this process: ``library`` (file name), ``api`` and ``threads``."""
    from threadpoolctl import threadpool_info

    return [
        {"library": os.path.basename(i["filepath"]), "api": i["internal_api"], "threads": int(i["num_threads"])}
        for i in threadpool_info()
        if i["user_api"] == "blas"
    ]


def scipy_linalg() -> types.ModuleType:
    """``scipy.linalg``, imported on first use, its BLAS held to the limit of :func:`limit_blas_threads`."""
    global _SCIPY_LIMITED
    import scipy.linalg

    if _LIMIT is not None and not _SCIPY_LIMITED:
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=_LIMIT, user_api="blas")
        _SCIPY_LIMITED = True
    return scipy.linalg
