"""Why and how ``adaptive-residual``'s LQ bandwidth follows the loop's dead time with a delay: the identified input
gain's drift, and the sensitivity of the 5 and 10 ms delayed cases to tau_0 (``dead_time``).

    PYTHONPATH=src python scripts/dead_time_study.py [--drift-only]

Prints two markdown tables. The drift: with ``puma560`` at 5 ms on the Pinocchio plant, the LQ's input weight as
given (``dead_time=None``), the identified input gain of each joint over the true one (the diagonal of
B_e = B + dB / tau_s in the velocity rows against T M_true(q)^-1 of the plant's model, armature included, at the
reference's q), smallest over the motion's second half, and the nominal model's over the true one (mean). The
sensitivity: per delayed case (5 and 10 ms, D = 1, 2, both effects, both plants) PD's saturation allowance
(1.1 x PD's saturated steps + 2), then per tau_0 the saturated steps (a case over the allowance marked) and the
max error per joint [deg] (a joint at or above PD / 5 marked).
Every run is without the saturation preview (``preview=False``; on by default with a delay, studied by
``scripts/preview_study.py``): this study is the bandwidth rule's alone.
"""

from __future__ import annotations

import argparse

import numpy as np

from pinadapt.experiments import real_loop as rl
from pinadapt.tables import markdown_table, nums

#: tau_0 [s] compared (None: R as given, the controller before the rule; 2.5e-3 the default).
DEAD_TIMES = (None, 5e-3, 2.5e-3, 1.25e-3)


def label(tau0) -> str:
    return "R as given" if tau0 is None else f"tau_0 {tau0 * 1e3:g} ms" + (" (default)" if tau0 == 2.5e-3 else "")


def drift_table(period: float = 5e-3, delays=(0, 1, 2)) -> str:
    import pinocchio as pin

    from pinadapt.runs import SimulationSettings, build, run_setup

    header = ["delay", "identified / true input gain, smallest over the second half (joints 1 2 3)",
              "nominal / true, mean"]  # fmt: skip
    rows = []
    for D in delays:
        setup = build(SimulationSettings(controller="adaptive-residual", payload=2.3, period=period, delay=D,
                                         effects="puma560", options={"dead_time": None, "preview": False}))  # fmt: skip
        run_setup(setup, compare=False)
        c, n = setup.controller, setup.controller.n
        state = c._state_log  # [Theta | P] after each step's update: Theta = [c'; dB']
        dB = state[:, 1:, : 2 * n].transpose(0, 2, 1) / c.tau_s  # (N, 2n, n) per N m
        model = setup.plant.robot.model
        data = model.createData()
        ratios, nominal = [], []
        for k in range(len(state) // 2, len(state)):
            M = pin.crba(model, data, setup.reference.q[k])
            M = np.triu(M) + np.triu(M, 1).T
            true = period * np.diag(np.linalg.inv(M))
            ratios.append(np.diag((c.B[k] + dB[k])[n:]) / true)
            nominal.append(np.diag(c.B[k][n:]) / true)
        rows.append([D, nums(np.min(ratios, axis=0)), nums(np.mean(nominal, axis=0))])
    return markdown_table(header, rows)


def sensitivity_table(periods=(5e-3, 1e-2)) -> str:
    header = ["case", "PD allowance", *(label(t) for t in DEAD_TIMES)]
    rows = []
    for c in rl.study_cases(periods=periods, delays=(1, 2), plants=rl.PLANTS):
        pd = rl.run_case(c, "pd")
        allow = 1.1 * pd.saturated_steps + 2
        cells = []
        for tau0 in DEAD_TIMES:
            o = rl.run_case(c, "adaptive-residual", {"dead_time": tau0, "preview": False})
            over = " **over**" if o.saturated_steps > allow else ""
            if o.diverged:
                cells.append(f"{o.saturated_steps}{over}; diverged")
                continue
            errs = " ".join(f"{e:.3g}" + ("**!**" if e >= p / 5 else "")
                            for e, p in zip(o.max_error_deg, pd.max_error_deg, strict=True))  # fmt: skip
            cells.append(f"{o.saturated_steps}{over}; {errs}")
        rows.append([c.label, f"{allow:.1f}", *cells])
    return markdown_table(header, rows)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drift-only", action="store_true", help="only the identified input gain's drift")
    a = ap.parse_args(argv)
    print(drift_table(), "\n", flush=True)
    if not a.drift_only:
        print(sensitivity_table())


if __name__ == "__main__":
    main()
