"""The real-loop controllers study (``pinadapt.experiments.real_loop``): its runs, replicas and table.

Runs at T = 5 ms without effects (the paper's controller does not move with rounding there: docs/rounding.md).
"""

from __future__ import annotations

import numpy as np

from pinadapt.experiments import real_loop as rl


def test_the_papers_controller_runs_on_replicas_the_others_once():
    case = rl.LoopCase(5e-3)
    pd, deg = rl.run_study([case], ["pd", "adaptive-deg"], replicas=2)
    assert pd.replicas == [] and [r["diverged"] for r in deg.replicas] == [False, False]
    assert deg.replicas[0]["max_error_deg"] == deg.max_error_deg  # the first replica is the run itself
    np.testing.assert_allclose(deg.replicas[1]["max_error_deg"], deg.max_error_deg, rtol=1e-3)
    table = rl.outcome_table([pd, deg])
    assert "| T=5ms D=0 none pinocchio | pd |" in table and "are 2 replicas" in table
    (line,) = [x for x in table.splitlines() if "| adaptive-deg |" in x]
    assert "(" not in line.split("|")[3], line  # at 5 ms: one number per joint
