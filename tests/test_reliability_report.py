"""The tables of the reliability studies (``pinadapt.reliability_report``): a number over replicas is one number
where the replicas agree to 1% and ``median (min-max)`` where they do not; the outcome names which replicas stopped.

Exact string comparisons on hand-made rows (no simulation).
"""

from __future__ import annotations

from pinadapt.reliability_report import fault_markdown


def _row(err, sat, reason="", stop=1.5):
    return {
        "scenario": "s",
        "variant": "v",
        "max_error_deg": err,
        "settle_error_deg": [0.0, 0.0, 0.0],
        "peak_torque_nm": [1.0, 2.0, 3.0],
        "saturated_steps": sat,
        "reason": reason,
        "stop_s": stop,
    }


def test_a_row_without_replicas_is_its_numbers():
    line = fault_markdown([_row([0.1, 0.2, 0.3], 4)]).splitlines()[2]
    assert line == "| s | v | 0.1000 0.2000 0.3000 | 0.0000 0.0000 0.0000 | 1.0 2.0 3.0 | 4 | no |"


def test_replicas_give_spreads_only_where_they_move():
    reps = [
        _row([0.1, 0.2, 0.3], 4),
        _row([0.1, 0.3, 0.3], 4),
        _row([0.1001, 0.25, 0.3], 5, "step 9 (t = 0.0090 s): boom (x = 1)", 0.009),
    ]
    row = {**reps[0], "replicas": reps, "replica_offsets": [0, 1, -1]}
    text = fault_markdown([row])
    line = text.splitlines()[2]
    # joint 1 moves by 0.1% (one number), joint 2 by 50% (median (min-max)); saturated steps 4, 4, 5
    assert "| 0.1000 0.2500 (0.2000-0.3000) 0.3000 |" in line
    assert "| 4 (4-5) |" in line
    assert line.endswith("| 1 of 3 replicas stop, at t = 0.01 s: boom |")
    assert "are 3 replicas" in text
