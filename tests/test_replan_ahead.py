"""Tests of controllers/replan_ahead.py: a re-plan announced ahead of its switch (``Tracker.replan(..., lead=H)``)."""

from __future__ import annotations

import numpy as np
import pytest

import pinadapt
from doc_blocks import run_block
from pinadapt import Tracker


def drive(tracker, plant, steps, *, t0=0.0):
    """Our own loop on ``plant``: measure, ask the tracker, apply, report what was applied."""
    T = plant.period
    out = []
    for k in range(steps):
        applied, _ = plant.step(tracker.torque(t0 + k * T, plant.q, plant.v))
        tracker.applied(applied)
        out.append(applied)
    return np.array(out)


def _new_motion(setup, at, duration):
    """A new motion from the reference's state at sample ``at`` to another goal (nothing shared with it)."""
    ref = setup.reference
    goal = ref.theta[at] + np.sign(ref.v[at]) * np.array([0.5, 0.3, 0.7])
    wp = pinadapt.Waypoints([0.0, duration], [ref.theta[at], goal], v=[ref.v[at], np.zeros(3)])
    return pinadapt.sample_reference(wp, ref.period, robot=setup.nominal)


def _run(name, *, lead, budget, planner="loop", announce=True):
    """200 periods of a 0.2 s motion, re-planned onto a new 0.1 s motion switching at sample 100: announced
    ``lead`` periods ahead, or (``announce=False``) re-planned at once at the switch; the torques until the new
    motion's end."""
    setup = pinadapt.build(pinadapt.SimulationSettings(controller=name, payload=1.0, duration=0.2))
    ref, plant = setup.reference, setup.plant
    T, switch = ref.period, 100
    new = _new_motion(setup, switch, 0.1)
    with Tracker(setup.controller, ref, budget=budget, planner=planner) as tr:
        plant.reset(ref.q[0], ref.v[0])
        call = switch - lead if announce else switch
        out = [drive(tr, plant, call)]
        if announce:
            tr.replan(new, lead=lead)
            assert tr.replanning and tr.k == call - 1  # nothing changed for the running reference
            out.append(drive(tr, plant, lead, t0=call * T))
        else:
            tr.replan(new)
        out.append(drive(tr, plant, new.steps, t0=switch * T))
        job_left = tr.announced
    return np.concatenate(out), tr, job_left


@pytest.mark.parametrize("name", ["onestep-analytic", "tvlqr-analytic", "adaptive-residual"])
def test_an_announced_replan_gives_the_torques_of_an_immediate_one_at_its_switch(name):
    """Announced 60 periods ahead (more than the slices need, 14-38) or 5 (fewer: the switch's period computes the
    rest), sliced in the loop or taken from the planner process: every torque, before the switch (the running
    reference, untouched) and after it until the new motion's end, equals bit for bit the run re-planned at once
    (``budget=None``) at the switch sample."""
    reference, _, _ = _run(name, lead=0, budget=None, announce=False)
    for lead, budget, planner in ((60, 4, "loop"), (5, 4, "loop"), (60, 4, "process"), (60, None, "loop")):
        taus, tr, _ = _run(name, lead=lead, budget=budget, planner=planner)
        np.testing.assert_array_equal(taus, reference, err_msg=f"lead {lead}, budget {budget}, {planner}")
        assert tr.announced is None and tr.replans == 1


def test_the_lead_needed_covers_the_slices_and_the_switch_then_computes_nothing():
    """With the lead :meth:`Tracker.lead_needed` gives, the slices are done before the switch (none on demand)
    and the old plan's records are released after it."""
    setup = pinadapt.build(pinadapt.SimulationSettings(controller="adaptive-residual", payload=1.0, duration=0.2))
    ref, plant = setup.reference, setup.plant
    new = _new_motion(setup, 100, 0.1)
    tr = Tracker(setup.controller, ref)
    lead = tr.lead_needed(new)
    assert 0 < lead < 100
    plant.reset(ref.q[0], ref.v[0])
    drive(tr, plant, 100 - lead)
    tr.replan(new, lead=lead)
    job = tr.announced
    drive(tr, plant, lead + 1, t0=(100 - lead) * ref.period)
    assert job.installed and job.on_demand == 0
    drive(tr, plant, new.steps - 1, t0=101 * ref.period)
    assert job.done and not tr.replanning
    assert Tracker(pinadapt.build(pinadapt.SimulationSettings(controller="pd")).controller, ref).lead_needed(new) == 0


def test_announced_during_a_transition_superseded_and_holds_are_the_loops_run_with_the_planner():
    """An announcement while an immediate re-plan is still sliced, superseded by a second one, then the holds after
    the end: with the planner process every torque equals bit for bit the run whose slices compute it all."""
    taus = []
    for planner in ("loop", "process"):
        setup = pinadapt.build(pinadapt.SimulationSettings(controller="tvlqr-analytic", duration=0.1))
        ref, plant = setup.reference, setup.plant
        T = ref.period
        with Tracker(setup.controller, ref, hold=0.02, budget=2, planner=planner) as tr:
            plant.reset(ref.q[0], ref.v[0])
            out = [drive(tr, plant, 40)]
            tr.replan(_new_motion(setup, 40, 0.05))  # immediate: sliced over the next periods
            out.append(drive(tr, plant, 3, t0=40 * T))
            tr.replan(_new_motion(setup, 60, 0.04), lead=20)  # announced during that transition
            out.append(drive(tr, plant, 5, t0=43 * T))
            tr.replan(_new_motion(setup, 55, 0.04), t=55 * T)  # superseding it, at a time 7 periods ahead
            out.append(drive(tr, plant, 7 + 40 + 60, t0=48 * T))
            assert tr.holding and tr.replans >= 4
            taus.append(np.concatenate(out))
    np.testing.assert_array_equal(taus[0], taus[1])


def test_the_docs_example_switches_with_nothing_left():
    """docs/own_loop.md's announced re-plan: the switch found every slice done (0 on demand), installed, and the
    arm ends 1.2e-5 deg from the reference's last sample (asserted below 1e-3 deg)."""
    ns = run_block("own_loop.md", "lead_needed(new)")
    assert ns["job"].installed and ns["job"].on_demand == 0
    assert np.degrees(np.abs(ns["plant"].q - ns["ref"].q[-1]).max()) < 1e-3


def test_announced_mid_motion_keeps_the_error_of_an_uninterrupted_run():
    """PUMA, 2.3 kg, ``adaptive-residual``, announced 100 periods ahead onto the rest of the same motion from
    0.5 s: the max error after the switch is the immediate re-plan's, 0.001677 deg, to the bit, against the
    uninterrupted run's 0.001675 deg (asserted within 10%); the lead costs nothing in tracking (the running
    reference is followed until the switch)."""
    s = pinadapt.SimulationSettings(controller="adaptive-residual", payload=2.3)
    full = np.abs(pinadapt.run(s).error).max()
    worst = []
    for announce in (False, True):
        setup = pinadapt.build(s)
        ref, plant = setup.reference, setup.plant
        half, T = ref.steps // 2, ref.period
        tail = pinadapt.Reference(ref.t[half:] - ref.t[half], ref.q[half:], ref.v[half:], ref.a[half:])
        tr = Tracker(setup.controller, ref, budget=4 if announce else None)
        plant.reset(ref.q[0], ref.v[0])
        drive(tr, plant, half - 100)
        if announce:
            tr.replan(tail, lead=100)
        drive(tr, plant, 100, t0=(half - 100) * T)
        if not announce:
            tr.replan(tail)
        errs = []
        for k in range(tail.steps):
            tr.applied(plant.step(tr.torque((half + k) * T, plant.q, plant.v))[0])
            errs.append(np.abs(plant.q - tail.q[k + 1]).max())
        worst.append(max(errs))
    assert worst[1] == worst[0] and worst[1] < 1.1 * full, (worst, full)
