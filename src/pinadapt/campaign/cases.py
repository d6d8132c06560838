"""One case of a campaign: every controller on one drawn plant; and batches of cases, the unit of scheduling.

These functions run in the worker processes (a local pool or Dask workers): they take the spec as a plain dict
(picklable, a few kB) and return rows as plain dicts, so a worker needs nothing but pinadapt installed.
"""

from __future__ import annotations

import math
import os
import pickle
import platform
import time

from ..exceptions import PinadaptError
from .spec import Spec, draw_case, parse, settings_for

_SPECS: dict[str, Spec] = {}
_BLAS_LIMITED = False


def _spec(raw: dict) -> Spec:
    """The parsed spec of ``raw``, parsed once per process."""
    import json

    key = json.dumps(raw, sort_keys=True)
    if key not in _SPECS:
        _SPECS.clear()
        _SPECS[key] = parse(raw)
    return _SPECS[key]


def limit_threads_once() -> None:
    """One BLAS thread in this process (the first call only): a worker's matrices are 3x3 to 24x24."""
    global _BLAS_LIMITED
    if not _BLAS_LIMITED:
        from ..blas import limit_blas_threads

        limit_blas_threads(1)
        _BLAS_LIMITED = True


def row_from_result(case: int, label: str, params: dict, result) -> dict:
    """The row of ``results.jsonl`` of one run: the case, the controller, its parameters and the metrics."""
    from ..io import jsonable
    from ..metrics import compute_metrics

    m = compute_metrics(result)
    errs = m.max_error_deg
    finite = [e for e in errs if math.isfinite(e)]
    worst = max(finite) if finite else math.nan
    return jsonable(
        {
            "case": case,
            "controller": label,
            "params": params,
            "max_error_deg": errs,
            "worst_joint": (errs.index(worst) + 1) if finite else None,
            "worst_error_deg": worst,
            "rms_error_deg": m.rms_error_deg,
            "final_error_mm": m.final_error_mm,
            "peak_torque_nm": m.peak_torque_nm,
            "saturated_steps": m.saturated_steps,
            "steps": int(result.steps),
            "diverged": m.diverged,
            "reason": m.reason,
            "error": None,
        }
    )


def failed_row(case: int, label: str, params: dict, error: str) -> dict:
    """The row of a run that could not be set up (e.g. a drawn plant the reference cannot follow)."""
    from ..io import jsonable

    return jsonable(
        {
            "case": case,
            "controller": label,
            "params": params,
            "max_error_deg": None,
            "worst_joint": None,
            "worst_error_deg": None,
            "rms_error_deg": None,
            "final_error_mm": None,
            "peak_torque_nm": None,
            "saturated_steps": None,
            "steps": 0,
            "diverged": False,
            "reason": "",
            "error": error,
        }
    )


def run_case(spec: Spec, case: int, labels: list[str] | None = None) -> tuple[list[dict], list[float]]:
    """Simulate case ``case`` with the controllers ``labels`` (default all): (rows, seconds per run).

    The true plant, the nominal model and the reference are built once per case and shared by its controllers
    (the plant is reset, and its noise restarted, at the start of every run).
    """
    from .. import build, make_controller, run_setup
    from ..controllers import with_plant_delay

    params = draw_case(spec, case)
    rows, secs = [], []
    setup = None
    for entry in spec.controllers:
        if labels is not None and entry.label not in labels:
            continue
        t0 = time.perf_counter()
        s = settings_for(spec, case, entry, params)
        try:
            if setup is None:
                setup = build(s)
                ctrl = setup.controller
            else:
                ctrl = make_controller(entry.name, setup.nominal, **with_plant_delay(entry.name, s.options, s.delay))
            res = run_setup(setup, ctrl, settings=s, compare=False)
            rows.append(row_from_result(case, entry.label, params, res))
        except PinadaptError as exc:
            rows.append(failed_row(case, entry.label, params, f"{type(exc).__name__}: {exc}"))
        secs.append(time.perf_counter() - t0)
    return rows, secs


def run_batch(raw: dict, batch: list[tuple[int, list[str]]]) -> list[tuple[dict, float]]:
    """Run a batch of (case, controller labels) of the spec ``raw``: [(row, seconds)], in batch order."""
    limit_threads_once()
    spec = _spec(raw)
    out: list[tuple[dict, float]] = []
    for case, labels in batch:
        rows, secs = run_case(spec, case, labels)
        out.extend(zip(rows, secs, strict=True))
    return out


def run_packed(raw: dict, batch: list[tuple[int, list[str]]]) -> bytes:
    """What a worker process returns for a batch: :func:`run_batch`'s list and the batch's timing in this process,
    pickled, ``(rows and seconds, timing)``; :func:`unpack` reads it.

    The timing: ``worker`` (host and process id), ``start`` and ``end`` (``time.time()`` [s]), ``cpu_s`` (this
    thread's CPU time) and ``cases`` (their number) of the batch. Bytes, because Dask sizes a task's result by
    walking it (``dask.sizeof``), three times per task in the worker's event loop and its task thread: 0.7-1.6 ms
    for a 6-case batch's rows on the 2-core Xeon, CPU taken from the runs; a bytes object it sizes by its length.
    Pickling gives back equal rows, bit for bit (floats included).
    """
    t0, c0 = time.time(), time.thread_time()
    out = run_batch(raw, batch)
    timing = {"worker": f"{platform.node()}:{os.getpid()}", "start": t0, "end": time.time(),
              "cpu_s": time.thread_time() - c0, "cases": len(batch)}  # fmt: skip
    return pickle.dumps((out, timing), protocol=pickle.HIGHEST_PROTOCOL)


def unpack(packed: bytes) -> tuple[list[tuple[dict, float]], dict]:
    """The rows and seconds, and the timing, of :func:`run_packed`'s bytes (from pinadapt's own workers)."""
    out, timing = pickle.loads(packed)
    return out, timing


__all__ = ["failed_row", "limit_threads_once", "row_from_result", "run_batch", "run_case", "run_packed", "unpack"]
