"""The anti-windup's sensitivity to its two time constants: ``adaptive-residual`` at 1 ms, D = 0, ``puma560``
(the paper's case, Pinocchio plant), saturated steps and max error per joint of the true state.

    PYTHONPATH=src python scripts/anti_windup_sensitivity.py
"""

from __future__ import annotations

from pinadapt.experiments import real_loop as rl

#: (label, options) rows of the table.
ROWS = (
    ("off", {"anti_windup": False}),
    ("τ_v = τ_q = 10 ms", {"brake_time": 0.01, "return_time": 0.01}),
    ("τ_v = τ_q = 50 ms", {"brake_time": 0.05, "return_time": 0.05}),
    ("τ_v = 2 ms, τ_q = 50 ms", {"brake_time": 0.002, "return_time": 0.05}),
    ("**τ_v = 5 ms, τ_q = 50 ms (default)**", {}),
    ("τ_v = 5 ms, τ_q = 100 ms", {"brake_time": 0.005, "return_time": 0.1}),
)


def main() -> None:
    case = rl.LoopCase(1e-3, 0, "puma560")
    print("| anti-windup | saturated steps | max error [deg] |\n|---|---|---|")
    for label, options in ROWS:
        o = rl.run_case(case, "adaptive-residual", options)
        err = "diverged" if o.diverged else " ".join(f"{x:.3f}" for x in o.max_error_deg)
        print(f"| {label} | {o.saturated_steps} | {err} |")


if __name__ == "__main__":
    main()
