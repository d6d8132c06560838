"""Tests of controllers/replanning.py beyond the tracker's (tests/test_tracker.py): the shared end's comparison."""

from __future__ import annotations

import pinadapt
from pinadapt.controllers.analytic import common_suffix, motion_bits
from pinadapt.controllers.replanning import suffix_on
from pinadapt.tracker import hold_reference


def test_the_blockwise_suffix_is_the_common_suffix():
    """The shared end found from the end in blocks of 1, 2, 4, ... rows is common_suffix of the whole motion bits:
    for a new motion (nothing shared), the rest of the same motion, a hold, a longer and a shorter reference."""
    setup = pinadapt.build(pinadapt.SimulationSettings(controller="pd", duration=0.2))
    ref = setup.reference
    old = motion_bits(ref)
    half = ref.steps // 2
    rest = pinadapt.Reference(ref.t[half:] - ref.t[half], ref.q[half:], ref.v[half:], ref.a[half:], period=ref.period)
    changed = pinadapt.Reference(ref.t, ref.q + 1e-3, ref.v, ref.a, period=ref.period)
    hold = hold_reference(ref, 37)
    a = ref.a.copy()
    a[-5] += 1e-9  # differs 5 rows before the end
    late = pinadapt.Reference(ref.t, ref.q, ref.v, a, period=ref.period)
    for new in (ref, rest, changed, hold, late):
        assert suffix_on(old, new) == common_suffix(old, motion_bits(new))
        assert suffix_on(motion_bits(new), ref) == common_suffix(motion_bits(new), old)
    assert suffix_on(old, late) == 4 and suffix_on(old, rest) == len(rest.t)
