"""Tests of tracker.py: pinadapt's controllers in one's own loop (time lookup, end, applied torque, replan, holds)."""

from __future__ import annotations

import time

import numpy as np
import pytest

import pinadapt
from pinadapt import InvalidParameterError, Tracker
from pinadapt.tracker import hold_reference


def drive(tracker, plant, steps, *, t0=0.0, report=True):
    """Our own loop on ``plant``: measure, ask the tracker, apply, report what was applied."""
    T = plant.period
    taus = []
    for k in range(steps):
        tau = tracker.torque(t0 + k * T, plant.q, plant.v)
        applied, _ = plant.step(tau)
        if report:
            tracker.applied(applied)
        taus.append(applied)
    return np.array(taus)


@pytest.fixture(scope="module")
def paper_case():
    s = pinadapt.SimulationSettings(controller="adaptive-residual", payload=2.3)
    return s, pinadapt.run(s)


def test_tracker_on_pinadapts_plant_is_bit_for_bit_run(paper_case):
    s, res = paper_case
    setup = pinadapt.build(s)
    tr = Tracker(setup.controller, setup.reference)
    setup.plant.reset(setup.reference.q[0], setup.reference.v[0])
    taus = drive(tr, setup.plant, setup.reference.steps)
    np.testing.assert_array_equal(taus, res.tau)
    np.testing.assert_array_equal(setup.plant.q, res.q_true[-1])
    assert tr.unreported == 0


def test_replan_mid_motion_keeps_the_error_of_an_uninterrupted_run(paper_case):
    """Re-planned at 0.5 s to the rest of the same motion (starting where the robot is), the error stays at the
    level of the uninterrupted run: measured 0.001679 deg (0.001677 deg re-planned at once) against 0.001675 deg
    (both peak just after 0.5 s, where the paper's acceleration changes sign); asserted within 10%. The residual
    estimate is kept bit for bit."""
    s, res = paper_case
    full = np.abs(res.error).max()
    setup = pinadapt.build(s)
    ref = setup.reference
    half = ref.steps // 2
    tail = pinadapt.Reference(ref.t[half:] - ref.t[half], ref.q[half:], ref.v[half:], ref.a[half:])
    tr = Tracker(setup.controller, ref)
    plant = setup.plant
    plant.reset(ref.q[0], ref.v[0])
    drive(tr, plant, half)
    kept = setup.controller.rls.Theta.copy()
    tr.replan(tail)
    np.testing.assert_array_equal(setup.controller.rls.Theta, kept)  # the residual estimate survives the replan
    errs = []
    T = ref.period
    for k in range(tail.steps):
        tau = tr.torque(half * T + k * T, plant.q, plant.v)
        tr.applied(plant.step(tau)[0])
        errs.append(np.abs(plant.q - tail.q[k + 1]).max())
    assert max(errs) < 1.1 * full, (max(errs), full)
    assert tr.replans == 1 and not tr.holding


def test_after_the_end_the_tracker_holds_the_last_sample():
    setup = pinadapt.build(pinadapt.SimulationSettings(controller="pd", duration=0.02))
    ref = setup.reference
    tr = Tracker(setup.controller, ref, hold=0.01)
    setup.plant.reset(ref.q[0], ref.v[0])
    drive(tr, setup.plant, ref.steps + 25)  # 2.5 hold segments past the end
    assert tr.holding and tr.replans == 3
    np.testing.assert_array_equal(tr.reference.q[0], ref.q[-1])
    assert not tr.reference.v.any() and not tr.reference.a.any()


def test_unreported_torques_count_and_default_to_the_command():
    setup = pinadapt.build(pinadapt.SimulationSettings(controller="adaptive-residual", duration=0.01))
    tr = Tracker(setup.controller, setup.reference)
    setup.plant.reset(setup.reference.q[0], setup.reference.v[0])
    drive(tr, setup.plant, 10, report=False)
    assert tr.unreported == 9  # the 10th is still pending


@pytest.mark.parametrize(
    "call, fragment",
    [
        (lambda tr: tr.torque(0.0, [0.0, 0.0], np.zeros(3)), "q: expected 3 values, got 2"),
        (lambda tr: tr.torque(0.0, [0.0, np.nan, 0.0], np.zeros(3)), "q: must be finite"),
        (lambda tr: tr.torque(0.0, np.zeros(3), np.zeros(4)), "v: expected 3 values"),
        (lambda tr: tr.torque(0.0004, np.zeros(3), np.zeros(3)), "0.400 periods from the nearest sample"),
        (lambda tr: tr.torque(0.002, np.zeros(3), np.zeros(3)), "skips samples 0..1"),
        (lambda tr: tr.torque(-0.001, np.zeros(3), np.zeros(3)), "before the reference starts"),
        (lambda tr: tr.applied(np.zeros(3)), "once after each torque"),
        (lambda tr: (tr.torque(0.0, np.zeros(3), np.zeros(3)), tr.applied([np.inf, 0, 0])), "tau: must be finite"),
        (lambda tr: (tr.torque(0.0, np.zeros(3), np.zeros(3)), tr.torque(0.0, np.zeros(3), np.zeros(3))), "again"),
        (lambda tr: tr.replan("paper"), "expected a pinadapt Reference"),
    ],
)
def test_bad_input_is_named(call, fragment):
    setup = pinadapt.build(pinadapt.SimulationSettings(controller="pd", duration=0.01))
    tr = Tracker(setup.controller, setup.reference)
    with pytest.raises(InvalidParameterError, match=fragment.replace("(", r"\(").replace("|", r"\|")):
        call(tr)


def test_a_replan_at_another_period_is_refused_with_both():
    setup = pinadapt.build(pinadapt.SimulationSettings(controller="pd", duration=0.01))
    tr = Tracker(setup.controller, setup.reference)
    other = pinadapt.sample_reference(pinadapt.paper_trajectory(), 5e-3)
    with pytest.raises(InvalidParameterError, match="every 1 ms, the new reference every 5 ms"):
        tr.replan(other)


@pytest.mark.parametrize("report", ["zero", "unreported"])
def test_a_held_arm_for_10s_keeps_the_identification_finite_and_positive_definite(report):
    """The arm does not move for 10 s while the reference runs the paper's motion and then holds: the drives are
    off (applied torque 0) or the loop never reports (the command, which grows with the error, taken as
    applied). The residual RLS's estimate stays finite and its covariance positive definite throughout."""
    setup = pinadapt.build(pinadapt.SimulationSettings(controller="adaptive-residual", payload=1.0, duration=10.0))
    ref = setup.reference
    tr = Tracker(setup.controller, ref)
    rls = setup.controller.rls
    q, v = ref.q[0].copy(), np.zeros(3)
    worst = np.inf
    for k in range(ref.steps):
        tau = tr.torque(k * ref.period, q, v)
        if report == "zero":
            tr.applied(np.zeros(3))
        if k % 500 == 499:
            assert np.all(np.isfinite(rls.Theta)) and np.all(np.isfinite(tau))
            worst = min(worst, np.linalg.eigvalsh(rls.P).min())
    assert worst > 0.0 and np.all(np.isfinite(rls.P))


def test_hold_reference_rests_at_the_last_sample(puma):
    ref = pinadapt.sample_reference(pinadapt.paper_trajectory(), 1e-3, robot=puma)
    h = hold_reference(ref, 5)
    assert h.steps == 5 and h.period == ref.period
    np.testing.assert_array_equal(h.q, np.repeat(ref.q[-1:], 6, axis=0))


def _new_motion(setup, half, duration=0.6):
    """A new motion from the reference's state at sample ``half`` (position and velocity; the paper's acceleration
    changes sign there) to another goal, at rest after ``duration`` s: nothing of it equals the old reference."""
    ref = setup.reference
    goal = ref.theta[half] + np.sign(ref.v[half]) * np.array([0.5, 0.3, 0.7])
    wp = pinadapt.Waypoints([0.0, duration], [ref.theta[half], goal], v=[ref.v[half], np.zeros(3)])
    return pinadapt.sample_reference(wp, ref.period, robot=setup.nominal)


def _plan(c):
    """The reference-only arrays of a model-based controller's plan."""
    names = ["u_n", "A", "B", "K", "K_si"] + (["P_next"] if hasattr(c, "P_next") else [])
    out = [getattr(c, a) for a in names] + [x for x in c.precomputed if x is not None]
    if hasattr(c, "samples"):
        out += [c.PB, c.G] + [f for s in c.samples for f in s if f is not None]
    return out


@pytest.mark.parametrize("name", ["onestep-analytic", "tvlqr-analytic", "adaptive-residual"])
@pytest.mark.parametrize("kind", ["new", "rest", "hold"])
def test_a_sliced_replan_ends_on_the_bits_of_an_immediate_one(name, kind):
    """Re-planned mid-motion with the precompute sliced (budget 4 samples per period), then, once the slices are
    complete, every array of the plan (u_n, A, B, K, P(k+1), the records) equals bit for bit the one an immediate
    ``Controller.replan`` computes; the replan call itself computes nothing along the new reference."""
    s = pinadapt.SimulationSettings(controller=name, payload=1.0, duration=0.2)
    setups = [pinadapt.build(s) for _ in range(2)]
    ref = setups[0].reference
    half = ref.steps // 2
    new = {
        "new": _new_motion(setups[0], half, 0.1),
        "rest": pinadapt.Reference(ref.t[half:] - ref.t[half], ref.q[half:], ref.v[half:], ref.a[half:]),
        "hold": hold_reference(ref, 60),
    }[kind]
    trackers = [Tracker(setups[0].controller, ref, budget=None), Tracker(setups[1].controller, ref, budget=4)]
    for setup, tr in zip(setups, trackers, strict=True):
        setup.plant.reset(ref.q[0], ref.v[0])
        drive(tr, setup.plant, half)
        tr.replan(new)
    sliced = trackers[1]
    assert sliced.replanning and sliced._replanning.front == 0  # nothing done in the call
    T, k = ref.period, half
    while sliced.replanning:
        sliced.applied(setups[1].plant.step(sliced.torque(k * T, setups[1].plant.q, setups[1].plant.v))[0])
        k += 1
    assert 0 < sliced.transition <= new.steps
    for a, b in zip(_plan(setups[0].controller), _plan(setups[1].controller), strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_sliced_replan_onto_a_new_motion_keeps_the_error(paper_case):
    """At 0.5 s onto a new 0.6 s motion from where the robot is (PUMA, 2.3 kg, ``adaptive-residual``): with the
    precompute sliced (4 samples per period, a transition of 532 periods) the max error after the switch is
    0.000966 deg against 0.000965 deg for an immediate re-plan, both below the uninterrupted run's 0.001675 deg
    over the old motion; asserted within 5% of the immediate re-plan's and below the uninterrupted run's. The
    residual estimate is kept through the switch, bit for bit."""
    s, res = paper_case
    worst = []
    for budget in (None, 4):
        setup = pinadapt.build(s)
        ref, plant = setup.reference, setup.plant
        half, T = ref.steps // 2, ref.period
        new = _new_motion(setup, half)
        tr = Tracker(setup.controller, ref, budget=budget)
        plant.reset(ref.q[0], ref.v[0])
        drive(tr, plant, half)
        kept = setup.controller.rls.Theta.copy()
        tr.replan(new)
        np.testing.assert_array_equal(setup.controller.rls.Theta, kept)
        errs = []
        for k in range(new.steps):
            tr.applied(plant.step(tr.torque((half + k) * T, plant.q, plant.v))[0])
            errs.append(np.abs(plant.q - new.q[k + 1]).max())
        worst.append(max(errs))
        assert not tr.replanning
    immediate, sliced = worst
    assert abs(sliced - immediate) < 0.05 * immediate, (sliced, immediate)
    assert sliced < np.abs(res.error).max()


def test_a_replan_during_a_transition_and_the_holds_after_it_complete():
    """A second re-plan while the first is still sliced, then past the end the holds (themselves sliced re-plans):
    the tracker finishes every transition and keeps holding, 1.1e-3 rad from the last sample at the end (after
    5 periods on a much faster motion: asserted below 1e-2 rad)."""
    setup = pinadapt.build(pinadapt.SimulationSettings(controller="adaptive-residual", payload=1.0, duration=0.1))
    ref, plant = setup.reference, setup.plant
    tr = Tracker(setup.controller, ref, hold=0.02, budget=2)
    plant.reset(ref.q[0], ref.v[0])
    drive(tr, plant, 50)
    tr.replan(_new_motion(setup, 50, 0.05))
    drive(tr, plant, 5, t0=50 * ref.period)
    assert tr.replanning
    tr.replan(pinadapt.Reference(ref.t[55:] - ref.t[55], ref.q[55:], ref.v[55:], ref.a[55:]))
    drive(tr, plant, 150, t0=55 * ref.period)
    assert tr.holding and tr.replans >= 4
    assert np.abs(plant.q - ref.q[-1]).max() < 1e-2


@pytest.mark.parametrize(
    "option, value, fragment",
    [
        ("budget", 0, "budget: must be >= 1, got 0"),
        ("budget", -3, "budget: must be >= 1, got -3"),
        ("budget", 2.5, "budget: expected an integer"),
        ("standin", "old", "iterate"),
        ("planner", "thread", "process"),
    ],
)
def test_bad_replan_options_are_named(option, value, fragment):
    setup = pinadapt.build(pinadapt.SimulationSettings(controller="pd", duration=0.01))
    with pytest.raises((InvalidParameterError, pinadapt.UnknownNameError), match=fragment):
        Tracker(setup.controller, setup.reference, **{option: value})


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"lead": -1}, "lead: must be >= 0, got -1"),
        ({"lead": 1.5}, "lead: expected an integer"),
        ({"lead": 3, "t": 0.01}, "give the switch as t or as lead, not both"),
        ({"lead": 50}, "lead: switches at t = 0.055 s, after the running reference's end \\(t = 0.02 s, 15 periods"),
        ({"t": 0.0154}, "t: is 0.400 periods from the nearest sample"),
        ({"t": 0.05}, "t: switches at t = 0.05 s, after the running reference's end"),
    ],
)
def test_bad_announcements_are_named(kwargs, fragment):
    setup = pinadapt.build(pinadapt.SimulationSettings(controller="tvlqr-analytic", duration=0.02))
    ref = setup.reference
    tr = Tracker(setup.controller, ref)
    setup.plant.reset(ref.q[0], ref.v[0])
    drive(tr, setup.plant, 5)
    with pytest.raises(InvalidParameterError, match=fragment):
        tr.replan(hold_reference(ref, 10), **kwargs)
    assert tr.announced is None and tr.replans == 0


@pytest.mark.parametrize("name", ["onestep-analytic", "tvlqr-analytic", "adaptive-residual"])
def test_the_planner_process_changes_no_bit_of_the_run(name):
    """``planner="process"``: the slices take what the planner process computed ahead (the same schedule): every
    torque of a sliced re-plan onto a new motion and its transition equals bit for bit the run with the slices
    computing it all (``planner="loop"``), the installed plan equals an immediate re-plan's, and ``close()`` (the
    ``with`` block) stops the process. Here the loop waits for the planner before it drives on."""
    s = pinadapt.SimulationSettings(controller=name, payload=1.0, duration=0.2)
    setups = [pinadapt.build(s) for _ in range(3)]
    ref = setups[0].reference
    half, T = ref.steps // 2, ref.period
    new = _new_motion(setups[0], half, 0.1)
    with Tracker(setups[2].controller, ref, planner="process") as process:
        trackers = [Tracker(setups[0].controller, ref, budget=None), Tracker(setups[1].controller, ref), process]
        taus = []
        for setup, tr in zip(setups, trackers, strict=True):
            setup.plant.reset(ref.q[0], ref.v[0])
            drive(tr, setup.plant, half)
            tr.replan(new)
            if tr is process:  # all of it computed ahead (the slices computing some themselves: the test below)
                feed = tr._replanning.feed
                while not feed.complete:
                    feed.pull(100)
                    time.sleep(0.001)
            taus.append(drive(tr, setup.plant, new.steps, t0=half * T))
            assert not tr.replanning
        assert process.planner.alive and feed.received > 0
    assert not process.planner.alive
    np.testing.assert_array_equal(taus[1], taus[2])
    for a, b in zip(_plan(setups[0].controller), _plan(setups[2].controller), strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_replan_during_a_transition_with_the_planner_process_is_the_loops_run():
    """A second re-plan while the first is sliced (its planner job cancelled), then the holds: with the planner
    process every torque equals bit for bit the run whose slices compute it all."""
    setup = [pinadapt.build(pinadapt.SimulationSettings(controller="tvlqr-analytic", duration=0.1)) for _ in "ab"]
    ref = setup[0].reference
    taus = []
    for st, planner in zip(setup, ("loop", "process"), strict=True):
        with Tracker(st.controller, ref, hold=0.02, budget=2, planner=planner) as tr:
            st.plant.reset(ref.q[0], ref.v[0])
            out = [drive(tr, st.plant, 50)]
            tr.replan(_new_motion(st, 50, 0.05))
            out.append(drive(tr, st.plant, 5, t0=50 * ref.period))
            tr.replan(pinadapt.Reference(ref.t[55:] - ref.t[55], ref.q[55:], ref.v[55:], ref.a[55:]))
            out.append(drive(tr, st.plant, 150, t0=55 * ref.period))
            taus.append(np.concatenate(out))
    np.testing.assert_array_equal(taus[0], taus[1])
