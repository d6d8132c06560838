"""The ulp nudge (``pinadapt.experiments.replicas``) and the test-side replica family (``tests/replicas.py``).

Exact: every nudged number is compared with the chain of ``np.nextafter`` it must equal, bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

import pinadapt
from pinadapt.experiments.replicas import format_spread, is_sensitive, nudge_ulp, spread, ulp_offsets
from replicas import base_nudge, nudged_start, offsets, replicas


def test_nudge_ulp_is_a_chain_of_nextafter():
    x = np.array([1.0, -0.785, 0.0, 3e5])
    up2 = np.nextafter(np.nextafter(x, np.inf), np.inf)
    np.testing.assert_array_equal(nudge_ulp(x, 2), up2)
    np.testing.assert_array_equal(nudge_ulp(x, [1, -1, 0, 3])[:3], [np.nextafter(1.0, 2), np.nextafter(-0.785, -1), 0])
    assert nudge_ulp(x, [0, 0, 0, 3])[3] - 3e5 == pytest.approx(3 * np.spacing(3e5), rel=1e-12)
    np.testing.assert_array_equal(nudge_ulp(x, 0), x)
    assert nudge_ulp(0.5, -1).shape == ()


def test_spread_and_scalar_offsets():
    s = spread([3.0, 1.0, np.nan, 2.0])
    assert s == {"median": 2.0, "min": 1.0, "max": 3.0, "count": 4}
    assert np.isnan(spread([np.nan])["median"])
    assert ulp_offsets(6) == [0, 1, -1, 2, -2, 3]


def test_sensitivity_is_a_relative_spread_of_one_percent_or_a_change_of_outcome():
    assert not is_sensitive([2.0, 2.0199, 2.01])  # 0.995% apart
    assert is_sensitive([2.0, 2.021])
    assert is_sensitive([1.0, np.nan])  # one replica diverged, another did not
    assert not is_sensitive([np.nan, np.nan])  # every replica diverged: the same outcome
    assert not is_sensitive([0.0, 0.0]) and is_sensitive([0.0, 1e-300])
    assert format_spread([2.0, 2.01]) == "2"
    assert format_spread([2.0, 3.0, 1.0]) == "2 (1-3)"
    assert format_spread([-2.0, -3.0, 1.0]) == "-2 (-3 to 1)"
    assert format_spread([np.nan, 0.5, np.nan]) == "0.5, 2 of 3 NaN"
    assert format_spread([2.0, np.nan, 1.0], fmt=lambda x: f"{x:.1f}") == "1.5 (1.0-2.0), 1 of 3 NaN"


def test_the_family_is_distinct_and_starts_with_the_run_itself():
    fam = offsets(30, 2)
    assert fam[0] == (0, 0) and len(set(fam)) == 30
    assert max(max(map(abs, p)) for p in fam[:9]) == 1  # the 8 one-ulp patterns come first
    assert offsets(11, 2) == fam[:11]  # a family grows by adding patterns


@pytest.mark.rounding
def test_each_replica_starts_where_its_pattern_says():
    """The plant starts at the reference's first sample moved by the replica's offsets plus ``--nudge-ulp``
    (+N on even, -N on odd joints; joint 0 starts at 0 and is left alone): the mechanism CI relies on."""
    runs = replicas(lambda: pinadapt.run(controller="pd", duration=0.002), count=4)
    N = base_nudge()
    for extra, res in zip(offsets(4, 2), runs, strict=True):
        q0 = res.q_ref[0]
        want = nudge_ulp(q0, [0, -N + extra[0], N + extra[1]])
        np.testing.assert_array_equal(res.q_true[0], want)
    with nudged_start((5, -5)):
        res = pinadapt.run(controller="pd", duration=0.002)
    assert res.q_true[0][1] != res.q_ref[0][1]
