"""The peers' PD loops (Drake, Robotics Toolbox) against pinadapt's: the same maximum errors. Skipped, each with
one line, when the peer is not installed (``pinadapt[peers]`` is not part of the ``test`` extra)."""

from __future__ import annotations

import numpy as np
import pytest

from pinadapt import bench, simulate
from pinadapt.bench import peers


@pytest.mark.parametrize(("peer", "duration"), [("drake", 0.2), ("rtb", 0.01)])  # RTB: ~0.1 s per step
def test_peer_loop_has_pinadapts_errors(peer, duration):
    why = peers.peer_missing(peer)
    if why:
        pytest.skip(why)
    setup = peers.pd_setup(duration=duration)
    ours = peers.max_errors_deg(simulate(setup.controller, setup.plant, setup.reference).q, setup.reference.q)
    q = peers.LOOPS[peer](setup)()
    assert q.shape == (setup.reference.steps + 1, 3)
    # Drake's error-controlled RK3 against our RK4 at T = 1 ms: 2e-9 deg after 0.2 s; RTB's RK4 is ours
    np.testing.assert_allclose(peers.max_errors_deg(q, setup.reference.q), ours, rtol=0, atol=1e-6)


def test_missing_peer_is_one_line(monkeypatch):
    monkeypatch.setitem(peers.PEERS, "drake", ("no_such_module_pinadapt", "drake"))
    monkeypatch.setitem(peers.PEERS, "rtb", ("no_such_module_pinadapt", "roboticstoolbox-python"))
    lines = []
    out = bench.bench_peers(bench.BenchConfig(sims=1, duration=0.01), log=lines.append)
    assert [t.name for t in out] == ["peer/drake/pd/puma3", "peer/rtb/pd/puma3"]
    assert all(t.median_us is None and "pip install" in t.note for t in out)
    assert all("skipped" in line and "\n" not in line for line in lines[-2:])
