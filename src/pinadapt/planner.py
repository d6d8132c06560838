"""A planner process beside the control loop: :class:`Planner` computes a re-plan's arithmetic on another core.

A sliced re-plan (:class:`~pinadapt.controllers.replanning.SlicedReplan`) bounds the work of a control period by
cutting the precompute into slices, but a slice is still dozens of numpy calls and one call cannot be cut: the
terminal weight S of Eq. (20), one scipy ``solve_discrete_are`` of 2-5 ms. A :class:`Planner` is a process of its
own (a fresh interpreter, safe with Pinocchio and OpenBLAS's threads, which a ``fork`` of the loop's process is
not; and not multiprocessing's ``spawn``, which re-runs the caller's main script), on a socket pair, the loop's
messages sent by a thread of its own. It is started and warmed up (scipy imported, one DARE) when made: that cost
is paid there, not in a period. The loop hands it a job with :meth:`submit` and asks :meth:`poll` or
:meth:`parts` each period, which never block; :meth:`result` waits (when the loop needs the answer before it has
come). The re-plan's job is :mod:`~pinadapt.controllers.replan_feed`.

The planner's BLAS is held to the thread limit of the loop's process (:func:`~pinadapt.blas.limit_blas_threads`,
one thread by default), so its answers have the bits the loop's process would compute
(``tests/test_planner.py``). A planner that dies raises :class:`PlannerError` at the next call, never a silent
wait. :meth:`close` (or the ``with`` block, or the interpreter's exit) stops the process.

Example
-------
>>> with Planner() as planner:                                   # doctest: +SKIP
...     ticket = planner.submit("dare", A, B, Q, R)
...     S = planner.result(ticket)
"""

from __future__ import annotations

import atexit
import mmap
import os
import queue
import select
import socket
import subprocess
import sys
import tempfile
import threading
import weakref
from collections.abc import Iterator
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from . import blas
from .exceptions import PinadaptError

#: The jobs a planner runs: name -> what it computes (the functions are looked up in the planner process).
JOBS = {
    "dare": "S of Eq. (20): scipy's solve_discrete_are(A, B, Q, R)",
    "model": "keep a copy of the arm (key, pin.Model) for the re-plans",
    "plan": "a sliced re-plan's arithmetic, in parts, its rows written to shared memory (controllers/replan_feed.py)",
}

#: Socket buffer sizes [bytes] asked for (the kernel may cap them).
BUFFER = 1 << 22

#: Seconds :meth:`Planner.result` and :meth:`Planner.close` wait for the process before calling it dead.
TIMEOUT = 60.0


class PlannerError(PinadaptError):
    """The planner process failed (died, or a job raised there): the message says which and why."""


def _run_job(name: str, args: tuple) -> Any:
    if name == "dare":
        from .controllers.base import solve_dare

        return solve_dare(*args)
    if name == "model":
        from .controllers.replan_feed import keep_model

        return keep_model(*args)
    if name == "plan":
        from .controllers.replan_feed import plan_parts

        return plan_parts(*args)  # a generator: its parts are sent as they come
    raise PlannerError(f"unknown planner job {name!r}; valid: {', '.join(JOBS)}")


def _arena() -> int:
    """A file descriptor of memory shared with the planner process (memfd; an unlinked temporary file where the
    system has no memfd)."""
    create = getattr(os, "memfd_create", None)
    if create is not None:
        return create("pinadapt-planner")
    return os.dup(tempfile.TemporaryFile().fileno())


def _serve(fd: int, threads: int | None, arena: int | None = None) -> None:
    """The planner process: answer (ticket, name, args) messages on the socket ``fd`` with (ticket, ok, value)
    (and (ticket, "part", value) for each part of a job in parts) until None or the end of the connection; a
    ("cancel", ticket) stops that job's parts."""
    if threads is not None:
        blas.limit_blas_threads(threads)
    conn = Connection(fd)
    from .controllers import replan_feed  # the imports of the jobs, before the first

    replan_feed.ARENA[0] = arena
    from .controllers.base import solve_dare

    solve_dare(np.eye(2), np.eye(2), np.eye(2), np.eye(2))  # scipy.linalg imported, on the thread limit
    conn.send("ready")
    queue: list = []
    cancelled: set[int] = set()

    def take(message) -> bool:  # False: stop serving
        if message is None:
            return False
        if message[0] == "cancel":
            cancelled.add(message[1])
        else:
            queue.append(message)
        return True

    while True:
        if not queue:
            try:
                if not take(conn.recv()):
                    return
            except (EOFError, OSError):  # the loop's process is gone
                return
            continue
        ticket, name, args = queue.pop(0)
        if ticket in cancelled:
            continue
        try:
            value = _run_job(name, args)
            if isinstance(value, Iterator):
                for part in value:
                    try:
                        conn.send((ticket, "part", part))
                    except OSError:  # the loop's process is gone
                        return
                    while conn.poll():
                        if not take(conn.recv()):
                            return
                    if ticket in cancelled:
                        break
                value = None
            answer = (ticket, True, value)
        except Exception as exc:  # reported to the loop, which raises it there
            answer = (ticket, False, f"{type(exc).__name__}: {exc}")
        try:
            conn.send(answer)
        except OSError:  # the loop's process is gone
            return


def _send_all(conn: Connection, outbox: queue.SimpleQueue, errors: list) -> None:
    """The sender thread: the loop's messages to the planner, in order, until None (sent too: the planner stops).
    A send copies the message into the kernel, which may wait for the planner to read: not on the loop's thread."""
    while True:
        message = outbox.get()
        try:
            conn.send(message)
        except (OSError, ValueError) as exc:
            errors.append(exc)
            return
        if message is None:
            return


def _stop(process: subprocess.Popen, conn: Connection, outbox: queue.SimpleQueue, sender: threading.Thread) -> None:
    """Stop the planner process (idempotent): ask it to return, then terminate it if it does not."""
    if not conn.closed:
        outbox.put(None)
        sender.join(5.0)
        conn.close()
    try:
        process.wait(5.0)
    except subprocess.TimeoutExpired:
        process.terminate()
        process.wait(5.0)


class Planner:
    """A planner process: :meth:`submit` a job, :meth:`poll` for its answer without blocking, :meth:`result` to wait.

    Parameters
    ----------
    threads : int or None
        The BLAS thread limit in the planner process (default: the limit set in this process by
        :func:`~pinadapt.blas.limit_blas_threads`, or 1 when none is set).

    Attributes
    ----------
    submitted, answered : int
        Jobs submitted and answers received.
    """

    def __init__(self, threads: int | None = None):
        limit = threads if threads is not None else (blas._LIMIT or 1)
        mine, theirs = socket.socketpair()
        for end in (mine, theirs):  # room for a re-plan's job and parts: a send that does not wait for the reader
            end.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, BUFFER)
            end.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, BUFFER)
        # A fresh interpreter (not fork: Pinocchio's and OpenBLAS's state; not multiprocessing's spawn, which
        # re-runs the caller's main script), with this process's import path.
        self._arena = _arena()  # the re-plans' rows, written there by the planner (no copies in the messages)
        self._arena_size = 0
        self._regions: dict[int, tuple[int, int]] = {}  # ticket -> (offset, bytes) of the arena in use
        code = (
            f"import sys; sys.path[:0] = {sys.path!r}; "
            f"from pinadapt.planner import _serve; _serve({theirs.fileno()}, {limit!r}, {self._arena})"
        )
        self._process = subprocess.Popen([sys.executable, "-c", code], pass_fds=[theirs.fileno(), self._arena],
                                         stdin=subprocess.DEVNULL)  # fmt: skip
        theirs.close()
        self._conn = Connection(mine.detach())
        self._poller = select.poll() if hasattr(select, "poll") else None  # (conn.poll() builds a selector a call)
        if self._poller is not None:
            self._poller.register(self._conn.fileno(), select.POLLIN)
        self._answers: dict[int, Any] = {}
        self._dropped: set[int] = set()
        self._parts: dict[int, list] = {}
        self._done: set[int] = set()
        self.submitted = self.answered = 0
        self._closed = False
        self._outbox: queue.SimpleQueue = queue.SimpleQueue()
        self._errors: list = []
        self._sender = threading.Thread(target=_send_all, args=(self._conn, self._outbox, self._errors),
                                        name="pinadapt-planner-sender", daemon=True)  # fmt: skip
        self._sender.start()
        self._finalizer = weakref.finalize(self, _stop, self._process, self._conn, self._outbox, self._sender)
        atexit.register(self._finalizer)
        try:  # its start-up paid here, not in a period
            ready = self._conn.poll(TIMEOUT) and self._conn.recv() == "ready"
        except EOFError:
            ready = False
        if not ready:
            self.close()
            raise PlannerError(f"the planner process did not start within {TIMEOUT:g} s")

    # ------------------------------------------------------------------ the loop's side
    def submit(self, name: str, *args: Any) -> int:
        """Hand the planner job ``name`` (one of :data:`JOBS`) on ``args``; returns its ticket."""
        if name not in JOBS:
            raise PlannerError(f"unknown planner job {name!r}; valid: {', '.join(JOBS)}")
        self._check()
        if self._errors or self._process.poll() is not None:
            why = f": {self._errors[0]}" if self._errors else ""
            raise PlannerError(f"the planner process is gone (exit code {self._process.returncode}){why}")
        ticket = self.submitted
        self._outbox.put((ticket, name, args))  # sent by the sender thread
        self.submitted += 1
        return ticket

    def region(self, nbytes: int) -> tuple[int, mmap.mmap]:
        """``nbytes`` of memory shared with the planner for the next job submitted (after those of the jobs not
        discarded): its offset in the arena (for the job) and its mapping here. Each byte has one writer, the
        planner, which writes a job's rows before the message that says so and runs one job at a time."""
        page = mmap.ALLOCATIONGRANULARITY
        offset = max((o + -(-b // page) * page for o, b in self._regions.values()), default=0)
        if offset + nbytes > self._arena_size:
            self._arena_size = offset + nbytes
            os.ftruncate(self._arena, self._arena_size)
        self._regions[self.submitted] = (offset, nbytes)
        return offset, mmap.mmap(self._arena, nbytes, offset=offset)

    def poll(self, ticket: int) -> tuple[bool, Any]:
        """(True, the answer) if job ``ticket`` is answered, else (False, None); never blocks."""
        self._check()
        while ticket not in self._answers and self._ready():
            self._receive()
        if ticket in self._answers:
            return True, self._take(ticket)
        if self._process.poll() is not None:
            raise PlannerError(f"the planner process died (exit code {self._process.returncode}) before answering")
        return False, None

    def result(self, ticket: int, timeout: float = TIMEOUT) -> Any:
        """The answer to job ``ticket``, waiting up to ``timeout`` seconds for it."""
        self._check()
        while ticket not in self._answers:
            if not self._conn.poll(timeout):
                alive = self._process.poll() is None
                raise PlannerError(
                    f"the planner process did not answer within {timeout:g} s"
                    + ("" if alive else f" (it died, exit code {self._process.returncode})")
                )
            self._receive()
        return self._take(ticket)

    def discard(self, ticket: int) -> None:
        """Forget job ``ticket``: the planner stops its parts, its answer is dropped when it comes."""
        self._answers.pop(ticket, None)
        self._parts.pop(ticket, None)
        self._regions.pop(ticket, None)
        if ticket not in self._done:
            self._dropped.add(ticket)
            self._outbox.put(("cancel", ticket))
        self._done.discard(ticket)

    def _ready(self) -> bool:
        """Whether a message has come (never blocks; one system call)."""
        return bool(self._poller.poll(0)) if self._poller is not None else self._conn.poll()

    def parts(self, ticket: int, most: int = 2) -> list:
        """The parts of job ``ticket`` received since the last call, after receiving at most ``most`` messages
        (never blocks); raises if the job failed."""
        self._check()
        got = 0
        while got < most and self._ready():
            self._receive()
            got += 1
        if ticket in self._answers and not self._answers[ticket][0]:
            self._take(ticket)
        if got < most and ticket not in self._done and self._process.poll() is not None:  # (a dead one's EOF)
            raise PlannerError(f"the planner process died (exit code {self._process.returncode})")
        return self._parts.pop(ticket, [])

    def _receive(self) -> None:
        try:
            ticket, ok, value = self._conn.recv()
        except EOFError as exc:
            raise PlannerError(f"the planner process died (exit code {self._process.returncode})") from exc
        if ticket in self._dropped:
            if ok != "part":
                self._dropped.discard(ticket)
            return
        if ok == "part":
            self._parts.setdefault(ticket, []).append(value)
            return
        self.answered += 1
        self._done.add(ticket)
        self._answers[ticket] = (ok, value)

    def _take(self, ticket: int) -> Any:
        ok, value = self._answers.pop(ticket)
        self._done.discard(ticket)
        if not ok:
            raise PlannerError(f"the planner's job {ticket} failed: {value}")
        return value

    def _check(self) -> None:
        if self._closed:
            raise PlannerError("the planner is closed")

    # ------------------------------------------------------------------ life cycle
    @property
    def alive(self) -> bool:
        """Whether the planner process is running."""
        return self._process.poll() is None

    @property
    def pid(self) -> int | None:
        """The planner process's id."""
        return self._process.pid

    def close(self) -> None:
        """Stop the planner process (idempotent)."""
        self._closed = True
        self._finalizer()
        atexit.unregister(self._finalizer)
        if self._arena >= 0:
            os.close(self._arena)
            self._arena = -1

    def __enter__(self) -> Planner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["JOBS", "Planner", "PlannerError"]
