"""The progress line of every long command: items done, rate, time left; redrawn in place on a terminal.

One mechanism for the whole package, without dependencies. On a terminal the line is redrawn in place
(``\\r``); in a log or a pipe each step writes one line (so logs stay readable and ``grep``-able); disabled, it
writes nothing. The rate and the time left are measured over the steps of this run only (items already done
before it, e.g. those of a resumed campaign, are counted as done but not in the rate).

Examples
--------
>>> import io
>>> from pinadapt.progress import Progress
>>> buf = io.StringIO()
>>> bar = Progress(2, stream=buf)
>>> bar.step("first")
>>> bar.step("second")
>>> buf.getvalue().splitlines()[1].startswith("[   2/2]")
True
"""

from __future__ import annotations

import math
import sys
import time


def format_duration(seconds: float) -> str:
    """``seconds`` as ``12.3 s``, ``4 min 05 s`` or ``2 h 03 min``; ``?`` when unknown."""
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    if seconds < 60:
        return f"{seconds:.1f} s"
    if seconds < 3600:
        m, s = divmod(int(round(seconds)), 60)
        return f"{m} min {s:02d} s"
    h, m = divmod(int(round(seconds / 60)), 60)
    return f"{h} h {m:02d} min"


class Progress:
    """A progress line on ``stream`` (default stderr).

    Parameters
    ----------
    total : number of items.
    enabled : False writes nothing.
    stream : where to write (default ``sys.stderr``).
    width : characters of the bar on a terminal.
    done : items already done before this run (a resumed job): shown, not counted in the rate.
    unit : name of an item in the rate (``cases/s``).
    """

    def __init__(
        self, total: int, *, enabled: bool = True, stream=None, width: int = 30, done: int = 0, unit: str = "items"
    ):
        self.total = max(int(total), 1)
        self.done = int(done)
        self.start_done = int(done)
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.unit = unit
        self.t0 = time.perf_counter()
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def add(self, extra: int) -> None:
        """Add ``extra`` items to the total."""
        self.total += int(extra)

    @property
    def elapsed(self) -> float:
        """Seconds since the bar was made."""
        return time.perf_counter() - self.t0

    @property
    def rate(self) -> float:
        """Items per second in this run (NaN before the first)."""
        n = self.done - self.start_done
        el = self.elapsed
        return n / el if n > 0 and el > 0 else math.nan

    @property
    def remaining(self) -> float:
        """Estimated seconds left at the current rate (NaN before the first item)."""
        r = self.rate
        return max(self.total - self.done, 0) / r if r > 0 else math.nan

    def status(self) -> str:
        """``[  12/100]    3.1 s  3.9 cases/s  left 22.6 s``: counts, elapsed time, rate and time left."""
        r = self.rate
        rate = f"{r:.3g} {self.unit}/s" if math.isfinite(r) else f"- {self.unit}/s"
        left = format_duration(self.remaining)
        return f"[{self.done:>4}/{self.total}] {self.elapsed:6.1f} s  {rate}  left {left}"

    def step(self, label: str = "", n: int = 1) -> None:
        """Count ``n`` more items done and redraw (``label``: what was just done)."""
        self.done += int(n)
        if not self.enabled:
            return
        if self.tty:
            frac = min(self.done / self.total, 1.0)
            bar = "#" * int(round(frac * self.width))
            self.stream.write(f"\r[{bar:<{self.width}}] {self.status()}  {label[:40]:<40}")
            if self.done >= self.total:
                self.stream.write("\n")
        else:
            self.stream.write(f"{self.status()}  {label}".rstrip() + "\n")
        self.stream.flush()

    def message(self, text: str) -> None:
        """A line of text that does not break the bar."""
        if self.enabled:
            self.stream.write(("\n" if self.tty and 0 < self.done < self.total else "") + text + "\n")
            self.stream.flush()


__all__ = ["Progress", "format_duration"]
