"""Running a campaign: resume from ``results.jsonl``, batches to a local process pool or a Dask cluster, rows
streamed as they come, the final files at the end.

Only this process writes: workers return rows, and a row whose (case, controller) is already recorded is never
written again (a batch Dask retried after losing its worker, a resumed campaign). ``results.jsonl`` gets one line
per finished run, flushed per batch; a campaign killed mid-write leaves at most a truncated last line, which the
next run detects, cuts off and redoes. At the end the rows are rewritten sorted by (case, controller order), so
the final files do not depend on the order the runs finished in, nor on interruptions.

Files in the output folder: ``spec.json`` (the campaign, to refuse resuming with another one), ``results.jsonl``,
``timing.jsonl`` (seconds per run: the only non-deterministic output), ``results.csv``, ``summary.json``,
``summary.md``, ``cdf.png``, ``scatter.png``.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from ..exceptions import InvalidParameterError, PinadaptError
from ..io import JournalFile
from ..progress import Progress
from .cases import run_packed, unpack
from .spec import Spec, load, robots, settings_for

#: Seconds to wait for a Dask scheduler to answer before giving up (``--scheduler-timeout``).
SCHEDULER_TIMEOUT = 10.0
#: Target batches per worker before the last ones shrink (:func:`batch_sizes`, which balances the end): few, since
#: every task costs a Dask cluster 10-15 ms of CPU in its scheduler, worker and client on the 2-core Xeon (half of it
#: fetching the result), against 0.5 s for a 6-case batch of the benchmark (docs/campaigns.md).
BATCHES_PER_WORKER = 4
#: Largest batch [cases]: a lost worker costs at most this many cases.
MAX_BATCH = 8


@dataclass
class CampaignResult:
    """What :func:`run` did: the rows (sorted), the summary, the files written and the timing of this run."""

    spec: Spec
    rows: list[dict]
    summary: dict
    files: dict[str, Path] = field(default_factory=dict)
    resumed: int = 0
    ran: int = 0
    wall_time_s: float = 0.0
    sim_time_s: float = 0.0
    #: every batch run here as timed by its worker: ``worker``, ``start``, ``end`` (``time.time()`` [s]), ``cpu_s``
    #: (the batch's CPU time in its worker), ``cases``; with one worker the batches run in this process. Not
    #: deterministic (the benchmark reads the workers' idle time from it).
    batches: list[dict] = field(default_factory=list)


def default_workers() -> int:
    """One worker per core this process may run on."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:  # not Linux
        return max(os.cpu_count() or 1, 1)


def check(spec: Spec) -> float:
    """Everything that can be refused before any simulation: every robot loads, and case 0 builds with every
    controller and its options (the plant, the nominal model, the reference, the controller).

    Returns a lower bound of the seconds of simulation of one case (:func:`pinadapt.budget.run_estimate` of case
    0's runs; the campaign's estimate is that times the cases to run).
    """
    from .. import build, load_robot, make_controller
    from ..budget import run_estimate
    from ..controllers import with_plant_delay

    for r in robots(spec):
        load_robot(r)
    setup = None
    seconds = 0.0
    for entry in spec.controllers:
        s = settings_for(spec, 0, entry)
        if setup is None:
            setup = build(s)
        else:
            make_controller(entry.name, setup.nominal, **with_plant_delay(entry.name, s.options, s.delay))
        robot = setup.true_robot
        est = run_estimate(setup.reference.steps, robot.nq, robot.nv, substeps=s.substeps, controller=entry.name)
        seconds += est.seconds
    return seconds


def batch_size(todo: int, workers: int) -> int:
    """Cases per task: about :data:`BATCHES_PER_WORKER` tasks per worker, at most :data:`MAX_BATCH` cases."""
    return max(1, min(MAX_BATCH, math.ceil(todo / max(workers * BATCHES_PER_WORKER, 1))))


def batch_sizes(todo: int, workers: int) -> list[int]:
    """Cases per task, in submission order: :func:`batch_size` each, and with several workers shrinking over the
    last tasks to one case (each at most the cases left / (2 workers)), so that the workers run out of work
    together: with equal batches, one worker waited for the other's last batch, on average half a batch, which
    lengthened the campaign by a quarter of a batch (the benchmark's 96 cases on 2 workers: 0.2 s idle, about 0.1 s
    of a 3.4 s campaign)."""
    first = batch_size(todo, workers)
    if workers <= 1:
        return [first] * math.ceil(todo / first) if todo else []
    sizes, left = [], todo
    while left > 0:
        sizes.append(max(1, min(first, math.ceil(left / (2 * workers)))))
        left -= sizes[-1]
    return sizes


def read_rows(path: Path) -> tuple[list[dict], int]:
    """The complete rows of ``results.jsonl`` and the byte length they span (a truncated or unreadable tail,
    the mark of an interrupted write, is left out)."""
    if not path.exists():
        return [], 0
    data = path.read_bytes()
    rows, good = [], 0
    pos = 0
    while pos < len(data):
        end = data.find(b"\n", pos)
        if end < 0:
            break  # no newline: a truncated last line
        try:
            row = json.loads(data[pos:end])
        except ValueError:
            break
        if not isinstance(row, dict) or "case" not in row or "controller" not in row:
            break
        rows.append(row)
        pos = good = end + 1
    return rows, good


def _dumps(row: dict) -> str:
    return json.dumps(row, allow_nan=False, separators=(",", ":"))


def _prepare(spec: Spec, out: Path) -> tuple[list[dict], set, int]:
    """Make ``out``, refuse one that holds another campaign, read what is done: (rows, done pairs, the byte
    length of the complete rows; a truncated tail beyond it is cut off when the journal opens)."""
    from ..io import atomic_write_json

    if out.exists() and not out.is_dir():
        raise InvalidParameterError("--out", str(out), "is a file, expected a folder")
    out.mkdir(parents=True, exist_ok=True)
    spec_file = out / "spec.json"
    body = {k: v for k, v in spec.raw.items() if k != "cases"}
    if spec_file.exists():
        try:
            old = json.loads(spec_file.read_text())
        except ValueError:
            old = None
        if not isinstance(old, dict) or old.get("fingerprint") != spec.fingerprint():
            raise InvalidParameterError(
                "--out", str(out), "holds the results of another campaign spec; give a new folder"
            )
    atomic_write_json(spec_file, {"fingerprint": spec.fingerprint(), "cases": spec.cases, "spec": body})
    rows, good = read_rows(out / "results.jsonl")
    done = {(r["case"], r["controller"]) for r in rows}
    return rows, done, good


def _todo(spec: Spec, done: set) -> list[tuple[int, list[str]]]:
    labels = spec.labels()
    todo = []
    for i in range(spec.cases):
        missing = [c for c in labels if (i, c) not in done]
        if missing:
            todo.append((i, missing))
    return todo


def _batches(todo: list, sizes: list[int]) -> list[list]:
    out, i = [], 0
    for n in sizes:
        out.append(todo[i : i + n])
        i += n
    return out


def run(
    spec,
    out: str | Path | None = None,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    cases: int | None = None,
    progress: bool = True,
    stream=None,
    scheduler_timeout: float = SCHEDULER_TIMEOUT,
    figures: bool = True,
    batch: int | None = None,
) -> CampaignResult:
    """Run every case x controller of ``spec`` once, resuming what ``out`` already holds.

    Parameters
    ----------
    spec : a TOML path, a dict or a :class:`Spec`.
    out : output folder (None: nothing written, the rows are returned).
    workers : local worker processes (default one per core; 1 runs in this process); with
        ``scheduler="local"`` the LocalCluster's workers.
    scheduler : None (local pool), ``"local"`` (a ``distributed.LocalCluster`` on 127.0.0.1) or the
        ``tcp://HOST:PORT`` address of a running Dask scheduler.
    cases : run the first ``cases`` cases instead of the spec's count.
    progress : a progress line on ``stream`` (default stderr).
    scheduler_timeout : seconds to wait for the scheduler [s].
    figures : draw ``cdf.png`` and ``scatter.png``.
    batch : cases per task (default :func:`batch_sizes`).

    Examples
    --------
    >>> from pinadapt import campaign
    >>> spec = {"cases": 2, "seed": 1, "duration": 0.05, "controllers": ["pd"],
    ...         "parameters": {"payload": {"uniform": [0.0, 3.0]}, "period": 0.01}}
    >>> res = campaign.run(spec, workers=1, progress=False)
    >>> [r["case"] for r in res.rows]
    [0, 1]
    """
    from .report import summarize, write_reports

    t_start = time.perf_counter()
    spec = load(spec)
    if cases is not None:
        spec = spec.with_cases(cases)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise InvalidParameterError("--workers", workers, "expected an integer >= 1")
    if not (isinstance(scheduler_timeout, (int, float)) and math.isfinite(scheduler_timeout) and scheduler_timeout > 0):
        raise InvalidParameterError("--scheduler-timeout", scheduler_timeout, "must be > 0 [s]")
    if batch is not None and (isinstance(batch, bool) or not isinstance(batch, int) or batch < 1):
        raise InvalidParameterError("batch", batch, "expected an integer >= 1")
    n_workers = workers or default_workers()
    outp = Path(out) if out is not None else None
    if outp is not None:
        from ..io import check_writable

        check_writable(outp / "results.jsonl", "--out")
    if outp is not None and figures:
        from ..extras import require

        require("matplotlib", "the campaign's figures (figures=False to go without)")
    per_case = check(spec)
    pool = _Executor(scheduler, n_workers, scheduler_timeout)  # connects (or refuses) before any simulation
    try:
        rows, done, good = _prepare(spec, outp) if outp is not None else ([], set(), 0)
        todo = _todo(spec, done)
        resumed = spec.cases - len(todo)
        bar = Progress(
            spec.cases,
            enabled=progress,
            stream=stream,
            done=resumed,
            unit="cases",
        )
        sizes = [batch] * math.ceil(len(todo) / batch) if batch else batch_sizes(len(todo), pool.workers)
        bar.message(
            f"campaign {spec.name}: {len(todo)} of {spec.cases} cases to run x {len(spec.controllers)} controllers, "
            f"at least {per_case * len(todo):.3g} s of simulation (case 0's estimate), {pool.describe()}, "
            f"batches of {_describe_sizes(sizes)}"
        )
        journals = (
            (JournalFile(outp / "results.jsonl", keep=good), JournalFile(outp / "timing.jsonl", sync=False))
            if outp is not None
            else None
        )
        sim = 0.0
        timings: list[dict] = []
        try:
            for batch_rows, timing in pool.map(spec.raw, _batches(todo, sizes)):
                timings.append(timing)
                new = [(r, s) for r, s in batch_rows if (r["case"], r["controller"]) not in done]
                for r, s in new:
                    done.add((r["case"], r["controller"]))
                    rows.append(r)
                    sim += s
                if journals is not None:
                    res_fh, tim_fh = journals
                    res_fh.append([_dumps(r) for r, _ in new])
                    tim_fh.append([_dumps({"case": r["case"], "controller": r["controller"], "seconds": s})
                                   for r, s in new])  # fmt: skip
                finished = sorted({r["case"] for r, _ in new if all((r["case"], c) in done for c in spec.labels())})
                bar.step(f"case {finished[-1]}" if finished else "", n=len(finished))
        finally:
            for fh in journals or ():
                fh.close()
    finally:
        pool.close()
    order = {c: k for k, c in enumerate(spec.labels())}
    rows = sorted((r for r in rows if r["controller"] in order), key=lambda r: (r["case"], order[r["controller"]]))
    rows_n = [r for r in rows if r["case"] < spec.cases]
    timing = _read_timing(outp) if outp is not None else {}
    summary = summarize(spec, rows_n, timing)
    result = CampaignResult(spec, rows_n, summary, resumed=resumed, ran=len(todo), sim_time_s=sim, batches=timings)
    if outp is not None:
        from ..io import atomic_write_text

        result.files["results.jsonl"] = atomic_write_text(
            outp / "results.jsonl", "".join(_dumps(r) + "\n" for r in rows)
        )
        result.files.update(write_reports(spec, rows_n, summary, outp, figures=figures))
    result.wall_time_s = time.perf_counter() - t_start
    return result


def _describe_sizes(sizes: list[int]) -> str:
    if not sizes:
        return "0"
    return f"{sizes[0]}" if min(sizes) == sizes[0] else f"{sizes[0]} down to {sizes[-1]}"


def _read_timing(out: Path) -> dict:
    """Seconds per (case, controller) recorded in ``timing.jsonl`` (the last record of each)."""
    path = out / "timing.jsonl"
    t: dict = {}
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                d = json.loads(line)
                t[(d["case"], d["controller"])] = float(d["seconds"])
            except (ValueError, KeyError, TypeError):
                continue
    return t


class _Executor:
    """Batches to this process (1 worker), a local process pool, or a Dask cluster; results as they finish."""

    def __init__(self, scheduler: str | None, workers: int, timeout: float):
        self.scheduler = scheduler
        self.workers = workers
        self.client = None
        self.cluster = None
        if scheduler is None:
            return
        from ..extras import require

        require("distributed", "pinadapt campaign --scheduler")
        from distributed import Client, LocalCluster

        if scheduler == "local":
            import dask

            from .cluster import QUIET_CONFIG

            with dask.config.set(QUIET_CONFIG):  # the workers get the configuration they start with
                self.cluster = LocalCluster(
                    n_workers=workers,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address="127.0.0.1:0",
                    silence_logs=40,
                )
            self.client = Client(self.cluster, timeout=timeout)
        elif scheduler.startswith(("tcp://", "tls://")):
            try:
                self.client = Client(scheduler, timeout=timeout)
            except (OSError, TimeoutError) as exc:
                raise PinadaptError(
                    f"--scheduler {scheduler}: no Dask scheduler answered within {timeout:g} s ({type(exc).__name__})"
                ) from None
            n = len(self.client.scheduler_info().get("workers", {}))
            self.workers = max(n, 1)
        else:
            raise InvalidParameterError("--scheduler", scheduler, "expected 'local' or tcp://HOST:PORT")

    def describe(self) -> str:
        if self.cluster is not None:
            return f"a Dask LocalCluster of {self.workers} workers (dashboard {self.dashboard})"
        if self.client is not None:
            return f"the Dask cluster at {self.scheduler} ({self.workers} workers)"
        return f"{self.workers} local worker{'s' if self.workers != 1 else ''}"

    @property
    def dashboard(self) -> str | None:
        return getattr(self.client, "dashboard_link", None) if self.client is not None else None

    def map(self, raw: dict, batches: list) -> Iterable[tuple[list, dict]]:
        """(rows and seconds, the batch's timing with its case count) of every batch, as they finish."""
        if not batches:
            return iter(())
        if self.client is not None:
            got = self._dask(self.client, raw, batches)
        elif self.workers <= 1:
            got = (run_packed(raw, b) for b in batches)
        else:
            got = self._pool(raw, batches)
        return (unpack(p) for p in got)

    def _pool(self, raw: dict, batches: list):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        from .cases import limit_threads_once

        methods = multiprocessing.get_all_start_methods()
        ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
        ex = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx, initializer=limit_threads_once)
        try:
            futures = [ex.submit(run_packed, raw, b) for b in batches]
            for f in as_completed(futures):
                yield f.result()
        finally:
            ex.shutdown(wait=True, cancel_futures=True)

    def _dask(self, client, raw: dict, batches: list):
        from distributed import as_completed

        # retries: a batch whose task raised is run again; a batch on a worker that died is rescheduled by the
        # scheduler itself (up to distributed.scheduler.allowed-failures times). pure=False: no result caching.
        # The results are bytes (run_packed), which Dask sizes by their length instead of walking the rows.
        futures = client.map(run_packed, [raw] * len(batches), batches, retries=2, pure=False)
        try:
            for f in as_completed(futures):
                yield f.result()
        finally:
            client.cancel(futures)

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()


__all__ = ["CampaignResult", "batch_size", "batch_sizes", "check", "default_workers", "read_rows", "run"]
