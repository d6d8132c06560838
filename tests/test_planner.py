"""Tests of planner.py: the planner process's answers have the loop's bits; it stops when closed; a death is named."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

import pinadapt
from pinadapt.controllers.base import solve_dare
from pinadapt.planner import Planner, PlannerError


@pytest.fixture(scope="module")
def plan():
    """A, B, Q, R of the last sample of a TV-LQ's plan (PUMA, 1 ms)."""
    setup = pinadapt.build(pinadapt.SimulationSettings(controller="tvlqr-analytic", duration=0.05))
    c = setup.controller
    c.reset(setup.reference)
    return c.A[-1], c.B[-1], c.Q, c.R


def test_the_planners_dare_has_the_bits_of_this_process_and_close_stops_it(plan):
    """S of Eq. (20) from the planner process equals bit for bit scipy's call in this process (both BLAS held to
    one thread); a second job's answer comes by poll(); close() ends the process, and a closed planner is named."""
    with Planner() as planner:
        first = planner.submit("dare", *plan)
        np.testing.assert_array_equal(planner.result(first), solve_dare(*plan))
        second = planner.submit("dare", *plan)
        ready, S = False, None
        while not ready:
            ready, S = planner.poll(second)
        np.testing.assert_array_equal(S, solve_dare(*plan))
        assert planner.alive
    assert not planner.alive and planner._process.returncode is not None
    with pytest.raises(PlannerError, match="closed"):
        planner.submit("dare", *plan)


def test_a_planner_that_dies_or_fails_is_named(plan):
    """A failing job raises its error in the loop's process; a killed planner a PlannerError naming its death."""
    planner = Planner()
    try:
        bad = planner.submit("dare", plan[0], plan[1], plan[2], -plan[3])  # R < 0: scipy refuses
        with pytest.raises(PlannerError, match="failed"):
            planner.result(bad)
        os.kill(planner.pid, signal.SIGKILL)
        planner._process.wait(10)
        with pytest.raises(PlannerError, match="died|gone"):
            planner.result(planner.submit("dare", *plan))
    finally:
        planner.close()
    assert not planner.alive


def test_shared_regions_do_not_overlap_while_their_jobs_live_and_are_reused_after():
    """Planner.region: the memory of the next job, page-aligned after the regions of jobs not discarded (never
    overlapping them), from the start again once they are discarded; what is written here is what the mapping of
    the same offset reads."""
    with Planner() as planner:
        first, buf = planner.region(10_000)
        assert first == 0 and len(buf) == 10_000
        a = planner.submit("dare", np.eye(2), np.eye(2), np.eye(2), np.eye(2))
        second, buf2 = planner.region(5_000)
        assert second >= 10_000 and second % 4096 == 0
        planner.submit("dare", np.eye(2), np.eye(2), np.eye(2), np.eye(2))
        np.frombuffer(buf, np.float64)[:4] = [1.0, 2.0, 3.0, 4.0]
        import mmap

        again = mmap.mmap(planner._arena, 10_000, offset=0)
        np.testing.assert_array_equal(np.frombuffer(again, np.float64)[:4], [1.0, 2.0, 3.0, 4.0])
        planner.discard(a)
        planner.discard(a + 1)
        assert planner.region(100)[0] == 0
    assert planner._arena == -1
