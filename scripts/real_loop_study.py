"""The real-loop study: every controller on the 12 cases (T 1/5 ms x delay 0/1/2 x effects none/puma560) and at
10 ms, on both plants; the targets of the delay-aware ``adaptive-residual`` checked; figures of the hardest case.

    PYTHONPATH=src python scripts/real_loop_study.py --update docs/real_loop_controllers.md \\
        --figures docs/figures --json real_loop.json
    PYTHONPATH=src python scripts/real_loop_study.py --mismatch --update docs/real_loop_controllers.md

``--update`` replaces the block between ``<!-- real-loop:start -->`` and ``<!-- real-loop:end -->`` of that file
with the generated tables; without it they are printed. ``--mismatch`` makes only the mismatch matrix instead
(``adaptive-residual`` assuming one period more and less than the loop's delay, with a fixed and with a
self-correcting assumption, ``estimate_delay``), in the block between ``<!-- mismatch:start -->`` and
``<!-- mismatch:end -->``. Every run is the paper's case (2.3 kg, nominal inertia
scales (1.1, 0.9, 1.1), rated torque limits); errors are those of the true state.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from pinadapt.experiments import real_loop as rl

START, END = "<!-- real-loop:start -->", "<!-- real-loop:end -->"
MISMATCH = "<!-- mismatch:start -->", "<!-- mismatch:end -->"
PEERS = ("slotine-li", "slotine-li-aligned", "slotine-li-all", "slotine-li-all-aligned", "dob", "dob-aligned")


def fmt(errs) -> str:
    return " ".join(f"{x:.3g}" for x in errs)


def targets_table(outcomes: list[rl.CaseOutcome], cases: list[rl.LoopCase]) -> str:
    """Per case: adaptive-residual against PD / 5, the saturation allowance and the best peer."""
    by = {(o.case, o.controller): o for o in outcomes}
    lines = [
        "| case | PD / 5 [deg] | adaptive-residual [deg] | below PD/5 | sat. (PD allowance) | best peer (worst joint) "
        "| <= every peer |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in cases:
        pd, ar = by[(c, "pd")], by[(c, "adaptive-residual")]
        peers = [by[(c, p)] for p in PEERS if (c, p) in by]
        best = min(peers, key=lambda o: o.worst_deg)
        below = not ar.diverged and all(a < p / 5 for a, p in zip(ar.max_error_deg, pd.max_error_deg, strict=True))
        allow = 1.1 * pd.saturated_steps + 2
        lines.append(
            f"| {c.label} | {fmt(x / 5 for x in pd.max_error_deg)} | "
            f"{'diverged' if ar.diverged else fmt(ar.max_error_deg)} | {'yes' if below else '**no**'} | "
            f"{ar.saturated_steps} ({allow:.0f}) {'' if ar.saturated_steps <= allow else '**over**'} | "
            f"{best.controller} {best.worst_deg:.3g} | {'yes' if ar.worst_deg <= best.worst_deg else '**no**'} |"
        )
    return "\n".join(lines)


def below_pd(o: rl.CaseOutcome, pd: rl.CaseOutcome) -> bool:
    """Below PD on every joint, and not diverged."""
    return not o.diverged and all(a < p for a, p in zip(o.max_error_deg, pd.max_error_deg, strict=True))


def wrong_delay_runs(cases: list[rl.LoopCase]):
    """Per case, PD once and adaptive-residual assuming the delay one period off (both directions, >= 0):
    (case, PD's outcome, the assumed delay, the fixed assumption's outcome)."""
    for c in cases:
        pd = rl.run_case(c, "pd")
        for assumed in (c.delay - 1, c.delay + 1):
            if assumed >= 0:
                label = f"adaptive-residual (D={assumed})"
                opts = {"delay": assumed, "estimate_delay": False}  # the assumption fixed (the default corrects it)
                yield c, pd, assumed, rl.run_case(c, "adaptive-residual", opts, label=label)


def off_by_one(cases: list[rl.LoopCase], progress) -> tuple[str, list[rl.CaseOutcome]]:
    """adaptive-residual with the assumed delay one period off the actual one (both directions)."""
    lines = [
        "| case | assumed delay | adaptive-residual [deg] | PD [deg] | below PD | saturated steps |",
        "|---|---|---|---|---|---|",
    ]
    out = []
    for c, pd, assumed, o in wrong_delay_runs(cases):
        out.append(o)
        progress(o)
        below = below_pd(o, pd)
        lines.append(
            f"| {c.label} | {assumed} | {'diverged' if o.diverged else fmt(o.max_error_deg)} | "
            f"{fmt(pd.max_error_deg)} | {'yes' if below else '**no**'} | {o.saturated_steps} |"
        )
    return "\n".join(lines), out


def estimated_run(case: rl.LoopCase, assumed: int, replicas: int = 3):
    """adaptive-residual assuming ``assumed`` with the online delay estimate, on ``replicas`` starts (joints 2 and 3
    moved by 0, +1, -1 ulp, as another machine's rounding would): (the worst replica's outcome, per joint the
    largest error over them; the steps at which the delay was adopted, over the replicas)."""
    import numpy as np

    from pinadapt.experiments.replicas import replica_start_deg, ulp_offsets
    from pinadapt.metrics import compute_metrics
    from pinadapt.runs import SimulationSettings, build, run_setup

    errors, sats, diverged, reasons, steps = [], [], False, "", set()
    for k in ulp_offsets(replicas):
        s = SimulationSettings(
            controller="adaptive-residual", payload=case.payload, period=case.period, delay=case.delay,
            effects=case.effects, plant=case.plant, options={"delay": assumed, "estimate_delay": True},
            q0_deg=replica_start_deg(k),
        )  # fmt: skip
        res = run_setup(build(s), compare=False)
        m = compute_metrics(res)
        errors.append(m.max_error_deg)
        sats.append(int(m.saturated_steps))
        diverged, reasons = diverged or bool(res.diverged), reasons or res.reason
        d = np.asarray(res.diagnostics["delay"])
        steps.add(tuple((int(i), int(d[i])) for i in np.flatnonzero(np.diff(d)) + 1))
    out = rl.CaseOutcome(case, "adaptive-residual (estimated)", {"delay": assumed, "estimate_delay": True},
                         list(np.max(errors, axis=0)), [], max(sats), diverged, reasons)  # fmt: skip
    return out, sorted(steps)


def mismatch_matrix(cases: list[rl.LoopCase], progress) -> tuple[str, list[rl.CaseOutcome], dict]:
    """Per case and assumed delay D -+ 1: the fixed assumption and the self-correcting one, against PD."""
    lines = [
        "| case | assumed | fixed: max error [deg] | below PD | sat. | self-correcting, worst of 3 replicas: max error "
        "[deg] | below PD | sat. | delay adopted at step | PD [deg] | PD sat. |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    out: list[rl.CaseOutcome] = []
    met = {"fixed": 0, "estimated": 0, "runs": 0}
    for c, pd, assumed, fixed in wrong_delay_runs(cases):
        est, changes = estimated_run(c, assumed)
        out += [fixed, est]
        progress(est)
        cells = []
        for key, o in (("fixed", fixed), ("estimated", est)):
            below = below_pd(o, pd)
            met[key] += below
            cells.append(f"{'diverged' if o.diverged else fmt(o.max_error_deg)} | {'yes' if below else '**no**'} "
                         f"| {o.saturated_steps}")  # fmt: skip
        met["runs"] += 1
        adopted = "; ".join(", ".join(f"{k} (D={d})" for k, d in ch) or "never" for ch in changes)
        lines.append(f"| {c.label} | {assumed} | {cells[0]} | {cells[1]} | {adopted} | {fmt(pd.max_error_deg)} "
                     f"| {pd.saturated_steps} |")  # fmt: skip
    return "\n".join(lines), out, met


def known_delay_check(cases: list[rl.LoopCase], progress, confirms=(1, 2, 3)) -> str:
    """With the delay known, does the estimate ever move it? Per persistence ``confirm``: the cases whose delay
    changed; for the default, whether every run is the one without the estimate bit for bit."""
    import numpy as np

    from pinadapt.controllers import residual_delay
    from pinadapt.runs import SimulationSettings, build, run_setup

    default = residual_delay.CONFIRM
    moved: dict[int, list[str]] = {c: [] for c in confirms}
    same, evidence = 0, []
    try:
        for case in cases:
            s = SimulationSettings(
                controller="adaptive-residual", payload=case.payload, period=case.period, delay=case.delay,
                effects=case.effects, plant=case.plant, options={"estimate_delay": False},
            )  # fmt: skip
            plain = run_setup(build(s), compare=False)
            for c in confirms:
                residual_delay.CONFIRM = c
                s.options = {"estimate_delay": True}
                res = run_setup(build(s), compare=False)
                if np.any(np.asarray(res.diagnostics["delay"]) != case.delay):
                    moved[c].append(case.label)
                if c == default:
                    same += bool(np.array_equal(res.tau, plain.tau) and np.array_equal(res.q_true, plain.q_true))
                    opened = np.asarray(res.diagnostics["delay_evidence_open"])
                    closed = np.flatnonzero(~opened)
                    reopened = (np.flatnonzero(np.diff(opened.astype(int)) > 0) + 1) / len(opened)
                    evidence.append((int(opened.sum()) / len(opened), int(closed[0]) if len(closed) else None,
                                     list(reopened), case.period))  # fmt: skip
            progress(rl.CaseOutcome(case, "adaptive-residual (known delay, estimated)", {}, [], [], 0, False, ""))
    finally:
        residual_delay.CONFIRM = default
    lines = ["| persistence (steps) | known-delay cases whose delay the estimate changed |", "|---|---|"]
    for c in confirms:
        mark = " (default)" if c == default else ""
        lines.append(f"| {c}{mark} | {len(moved[c])} of {len(cases)}: {', '.join(moved[c]) or 'none'} |")
    first = [e[1] for e in evidence if e[1] is not None]
    never = sum(e[1] is None for e in evidence)
    per = []
    for T in sorted({e[3] for e in evidence}):
        ev = [e for e in evidence if e[3] == T]
        shares, at = [e[0] for e in ev], sorted(x for e in ev for x in e[2])
        when = f" at {', '.join(f'{x:.0%}' for x in at)} of the run" if at else ""
        per.append(f"T = {T * 1e3:g} ms: open at {min(shares):.1%}-{max(shares):.1%} of the steps, "
                   f"{len(at)} reopenings{when}")  # fmt: skip
    return "\n".join(lines) + (
        f"\n\nWith the default, {same} of {len(cases)} runs are those without the estimate bit for bit (torques and "
        f"true states). The evidence (the neighbours identified) first closed at step {min(first, default=0)}-"
        f"{max(first, default=0)} ({never} runs never closed it); " + "; ".join(per) + "."
    )


def stiff_lq_table(cases: list[rl.LoopCase]) -> str:
    """What assuming no delay on a delayed loop does: the fixed TV-LQ of adaptive-residual's weights, the delay not
    known to it; adaptive-residual assuming 0 with the cancellation off (identifying, not using it), with it on but
    the rank guard off, and as it is."""
    from pinadapt.controllers.residual import DEFAULT_Q

    lines = [
        "| case | TV-LQ alone (same Q) [deg] | sat. | identifying, cancellation off [deg] | sat. "
        "| cancelling, rank guard off [deg] | sat. | adaptive-residual [deg] | sat. | PD [deg] | PD sat. |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    Q = [DEFAULT_Q[0]] * 3 + [DEFAULT_Q[1]] * 3
    for c in cases:
        if c.delay == 0:
            continue
        runs = [rl.run_case(c, "tvlqr-analytic", {"Q": Q}),
                rl.run_case(c, "adaptive-residual", {"delay": 0, "cancel": False}),
                rl.run_case(c, "adaptive-residual", {"delay": 0, "rank_guard": 0.0}),
                rl.run_case(c, "adaptive-residual", {"delay": 0}), rl.run_case(c, "pd")]  # fmt: skip
        cells = [f"{'diverged' if o.diverged else fmt(o.max_error_deg)} | {o.saturated_steps}" for o in runs]
        lines.append(f"| {c.label} | {' | '.join(cells)} |")
    return "\n".join(lines)


def hardest(outcomes: list[rl.CaseOutcome]) -> rl.LoopCase:
    """The case whose best controller's worst-joint error is the largest (the hardest for everyone)."""
    cases = {o.case for o in outcomes}
    return max(cases, key=lambda c: min(o.worst_deg for o in outcomes if o.case == c))


def figures(case: rl.LoopCase, folder: Path) -> list[Path]:
    from pinadapt.plots import plot_errors, plot_torques, save_figure
    from pinadapt.runs import SimulationSettings, run

    keys = ("pd", "slotine-li-aligned", "dob-aligned", "adaptive-residual")
    results = []
    for key in keys:
        name, options = rl.STUDY_CONTROLLERS[key]
        results.append(
            run(
                SimulationSettings(
                    controller=name, payload=case.payload, period=case.period, delay=case.delay,
                    effects=case.effects, plant=case.plant, options=dict(options),
                )
            )
        )  # fmt: skip
    tag = f"real_loop_T{case.period * 1e3:g}ms_D{case.delay}_{case.effects or 'none'}_{case.plant}"
    paths = [
        save_figure(plot_errors(results, titles=list(keys)), folder / f"{tag}_errors.png"),
        save_figure(plot_torques(results, labels=list(keys)), folder / f"{tag}_torques.png"),
    ]
    return paths


def write(args, text: str, start: str, end: str) -> None:
    """The tables into the ``--update`` file's block, the ``--markdown`` file, or stdout."""
    if args.update is not None:
        doc = args.update.read_text()
        i, j = doc.index(start) + len(start), doc.index(end)
        args.update.write_text(doc[:i] + "\n" + text + doc[j:])
    elif args.markdown is not None:
        args.markdown.write_text(text)
    else:
        print(text)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--plants", nargs="+", default=list(rl.PLANTS), choices=rl.PLANTS)
    p.add_argument("--periods", nargs="+", type=float, default=list(rl.PERIODS), help="sampling periods [s]")
    p.add_argument("--markdown", type=Path, default=None, help="write the tables to this file")
    p.add_argument("--controllers", nargs="+", default=list(rl.STUDY_CONTROLLERS), choices=list(rl.STUDY_CONTROLLERS))
    p.add_argument("--no-stretch", action="store_true", help="skip the 10 ms cases")
    p.add_argument("--no-off-by-one", action="store_true", help="skip the wrong assumed delays")
    p.add_argument("--update", type=Path, default=None, help="markdown file whose real-loop block is replaced")
    p.add_argument("--figures", type=Path, default=None, help="folder for the figures of the hardest case")
    p.add_argument("--figures-only", default=None, metavar="T,D,EFFECTS,PLANT", help="only the figures of this case")
    p.add_argument("--json", type=Path, default=None, help="write every outcome to this JSON file")
    p.add_argument("--replicas", type=int, default=3, help="runs of the paper's controller per case (default 3)")
    p.add_argument("--mismatch", action="store_true", help="only the mismatch matrix (assumed delay one period off)")
    args = p.parse_args(argv)
    start, end = MISMATCH if args.mismatch else (START, END)
    if args.update is not None and start not in args.update.read_text():
        p.error(f"--update: {args.update} has no {start} marker")
    if args.figures_only is not None:
        T, D, E, P = args.figures_only.split(",")
        case = rl.LoopCase(float(T), int(D), None if E == "none" else E, P)
        print("\n".join(str(p) for p in figures(case, args.figures or Path("."))))
        return 0
    t0 = time.perf_counter()
    count = [0]

    def progress(o):
        count[0] += 1
        print(f"\r{count[0]} runs, {time.perf_counter() - t0:.0f} s: {o.case.label} {o.controller}   ",
              end="", file=sys.stderr, flush=True)  # fmt: skip

    cases = rl.study_cases(periods=args.periods, plants=args.plants)
    if args.mismatch:
        table, rows, met = mismatch_matrix(cases, progress)
        print(file=sys.stderr)
        known = rl.study_cases(periods=[*args.periods, 1e-2], plants=args.plants)
        text = "\n\n".join([
            table,
            f"Below PD on every joint, no divergence: {met['fixed']} of {met['runs']} runs with the assumption "
            f"fixed, {met['estimated']} of {met['runs']} self-correcting.",
            "The delay known (the 12 cases and the 10 ms ones), with the estimate on:",
            known_delay_check(known, progress),
            "What assuming no delay does (Pinocchio plant): the same LQ without identification, the delay not known "
            "to it; adaptive-residual assuming 0 identifying but not cancelling, cancelling without the rank guard, "
            "and as it is:",
            stiff_lq_table(rl.study_cases(periods=args.periods, plants=("pinocchio",))),
        ]) + "\n"  # fmt: skip
        write(args, text, start, end)
        return 0
    outcomes = rl.run_study(cases, args.controllers, progress, replicas=args.replicas)
    blocks = ["### Every controller on the cases", rl.outcome_table(outcomes)]
    if "adaptive-residual" in args.controllers and "pd" in args.controllers:
        blocks += ["### Targets of the delay-aware `adaptive-residual`", targets_table(outcomes, cases)]
    extra: list[rl.CaseOutcome] = []
    if not args.no_off_by_one:
        table, extra = off_by_one(cases, progress)
        blocks += ["### Assumed delay one period off", table]
    if not args.no_stretch:
        stretch = rl.study_cases(periods=(1e-2,), plants=args.plants)
        s_out = rl.run_study(stretch, args.controllers, progress, replicas=args.replicas)
        blocks += ["### 10 ms (stretch)", rl.outcome_table(s_out)]
        if "adaptive-residual" in args.controllers and "pd" in args.controllers:
            blocks += [targets_table(s_out, stretch)]
        extra += s_out
    print(file=sys.stderr)
    if args.figures is not None:
        case = hardest(outcomes)
        paths = figures(case, args.figures)
        images = "\n\n".join(f"![{p.stem}](figures/{p.name})" for p in paths)
        blocks += [f"### Figures of the hardest case: {case.label}", images]
    text = "\n\n".join(blocks) + "\n"
    write(args, text, START, END)
    if args.json is not None:
        rows = [o.to_dict() for o in outcomes + extra]
        for r in rows:
            r["max_error_deg"] = [x if math.isfinite(x) else None for x in r["max_error_deg"]]
            r["peak_torque_nm"] = [x if math.isfinite(x) else None for x in r["peak_torque_nm"]]
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
