"""The progress line: counts, rate and time left; one line per step off a terminal, in place on one."""

from __future__ import annotations

import io
import math

from pinadapt.progress import Progress, format_duration


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_lines_off_a_terminal_carry_count_rate_and_time_left():
    buf = io.StringIO()
    bar = Progress(4, stream=buf, unit="cases")
    bar.step("a")
    bar.step("b", n=2)
    lines = buf.getvalue().splitlines()
    assert len(lines) == 2
    assert lines[0].startswith("[   1/4]") and lines[0].endswith("a")
    assert lines[1].startswith("[   3/4]") and "cases/s" in lines[1] and "left" in lines[1]


def test_resumed_items_count_as_done_but_not_in_the_rate():
    bar = Progress(10, stream=io.StringIO(), done=6)
    assert math.isnan(bar.rate) and math.isnan(bar.remaining)
    bar.step()
    assert bar.done == 7 and bar.rate > 0 and bar.remaining >= 0


def test_terminal_redraws_in_place_and_ends_the_line():
    buf = _Tty()
    bar = Progress(2, stream=buf)
    bar.step("x")
    bar.message("note")
    bar.step("y")
    out = buf.getvalue()
    assert out.count("\r") == 2 and out.endswith("\n") and "\nnote\n" in out


def test_disabled_writes_nothing():
    buf = io.StringIO()
    Progress(1, enabled=False, stream=buf).step("x")
    assert buf.getvalue() == ""


def test_format_duration():
    assert format_duration(3.14) == "3.1 s"
    assert format_duration(125) == "2 min 05 s"
    assert format_duration(7380) == "2 h 03 min"
    assert format_duration(math.nan) == "?"
