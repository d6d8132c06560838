"""``pinadapt paper``: every experiment of the paper's Section 3 in one call, and the files it writes.

:func:`run_paper` runs Table 1 and the sensitivity sweeps (:mod:`.runner`), the linearization validity of
Figs. 3-5 and the identified-vs-analytic comparison (:mod:`pinadapt.analysis`), the PD explanation
(:mod:`.explain`), evaluates the claims (:mod:`.claims`), draws the figures (:mod:`pinadapt.plots`) and writes,
into ``out``::

    table1.md  table1_summary.md  table1.csv  table1.json
    sensitivity.md  sensitivity.csv  sensitivity.json
    claims.json  report.md
    figures/*.png

The files are built in a staging folder inside ``out`` and swapped in at the end (:func:`pinadapt.io.staged_folder`,
SIGINT/SIGTERM held back during the swap): an interrupted run leaves ``out`` with the previous complete run, or
nothing, never a mix.
"""

from __future__ import annotations

import functools
import math
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..closed_loop import ERROR_BOUND
from ..io import atomic_write_bytes, atomic_write_json, atomic_write_text, staged_folder
from . import claims as claims_mod
from . import explain, identified, report, sensitivity, table1
from . import paper_values as pv
from .runner import CaseBatch, CaseResult, Progress, WorkerPool, available_specs, default_jobs, limit_blas_threads

#: What :func:`run_paper` writes into its folder (a new run replaces every one of them).
OUTPUTS = (
    "table1.md", "table1_summary.md", "table1.csv", "table1.json", "sensitivity.md", "sensitivity.csv",
    "sensitivity.json", "claims.json", "report.md", "figures",
)  # fmt: skip

#: Keys of :data:`.runner.ALL_SPECS` swept for sensitivity to T and the inertia error (PD and adaptive variants).
SWEPT_CONTROLLERS = ("pd", "adaptive", "adaptive-residual")


@dataclass
class PaperRun:
    """What :func:`run_paper` produced (everything it wrote is also on disk)."""

    out: Path
    quick: bool
    table1: dict
    sensitivity: dict
    validity: dict | None
    identification: dict
    explanation: dict
    claims: list[dict]
    figures: list[tuple[str, str]]  # (path relative to out, caption)
    files: list[Path] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    runtime_s: float = 0.0
    missing: list[str] = field(default_factory=list)


def _settings(setup, specs, results_by_variant, *, quick: bool, jobs: int) -> dict:
    """The ``settings`` block: everything a row depends on, and the controllers' own parameters."""
    import pinocchio

    ref = setup.reference
    s = setup.settings
    ctrl = {}
    sim_fields = set(s.to_dict())
    for sp in specs:
        cr = results_by_variant.get(sp.key)
        own = {k: v for k, v in (cr.settings if cr else {}).items() if k not in sim_fields and k != "table_radii"}
        ctrl[sp.key] = {"controller": sp.controller, "label": sp.label, "origin": sp.origin, "settings": own}
    return {
        "robot": setup.true_robot.name,
        "trajectory": s.trajectory,
        "q_start_deg": np.degrees(ref.q[0]).round(9).tolist(),
        "q_goal_deg": np.degrees(ref.q[-1]).round(9).tolist(),
        "motion_duration_s": float(ref.t[-1]),
        "period_s": ref.period,
        "steps": ref.steps,
        "plant": f"RK4, {s.substeps} step(s) per period, torque held over the period (ZOH)",
        "inertia_scale": np.asarray(setup.nominal.inertia_scale).tolist(),
        "payloads_kg": list(pv.PAYLOADS),
        "payload_frame": setup.true_robot.payload_frame,
        "payload_offset_m": list(s.payload_offset),
        "payload": "point mass, unknown to every controller",
        "effort_limits_nm": setup.plant.torque_limit.tolist(),
        "saturate": bool(s.saturate),
        "table_radii_m": setup.true_robot.table_radii.tolist(),
        "divergence_bound_deg": math.degrees(ERROR_BOUND),
        "controllers": ctrl,
        "quick": quick,
        "jobs": jobs,
        "versions": {
            "pinadapt": __version__,
            "pinocchio": pinocchio.__version__,
            "numpy": np.__version__,
            "python": platform.python_version(),
        },
    }


def run_paper(
    out: str | Path,
    *,
    quick: bool = False,
    jobs: int | None = None,
    progress: bool = True,
    controllers: list[str] | None = None,
    stream=None,
) -> PaperRun:
    """Run every experiment of Section 3 and write the tables, figures and report into ``out``.

    Parameters
    ----------
    out : output folder (created).
    quick : fewer sensitivity cases (for tests); Table 1 and the figures are complete.
    jobs : worker processes for the closed-loop runs and the figures (default :func:`.runner.default_jobs`, one
        per core; 1 runs everything in this process). The results are the same for any number.
    progress : a progress line on ``stream`` (default stderr).
    controllers : keys of :data:`.runner.ALL_SPECS` to compare (default all registered; ``adaptive-residual``
        joins when its controller is registered).
    """
    final = Path(out)
    jobs = default_jobs() if jobs is None else jobs
    with staged_folder(final, OUTPUTS) as stage:
        pr = _run_paper(stage, final, quick=quick, jobs=jobs, progress=progress, controllers=controllers, stream=stream)
    pr.files = [final / f.relative_to(stage) for f in pr.files]
    return pr


def _run_paper(out: Path, final: Path, *, quick, jobs, progress, controllers, stream) -> PaperRun:
    """:func:`run_paper` writing into ``out`` (the staging folder); the report names ``final``."""
    from .. import analysis, plots

    t_start = time.perf_counter()
    cpu_start = time.process_time()
    children_start = _children_cpu()
    limit_blas_threads(1)
    out = Path(out)
    timings: dict[str, float] = {}
    specs = available_specs(controllers)
    from ..controllers import CONTROLLERS
    from .runner import ALL_SPECS

    requested = controllers if controllers is not None else [s.key for s in ALL_SPECS]
    missing = [s.key for s in ALL_SPECS if s.key in requested and s.controller not in CONTROLLERS]
    swept = [s for s in specs if s.controller in SWEPT_CONTROLLERS]
    paper_specs = [s for s in specs if s.controller == "adaptive"]

    t1_cases = table1.cases(specs)
    s_cases = sensitivity.cases(swept, paper_specs, quick=quick)
    n_fig = 3 + 6 + (len(specs) - 2) + 1 + 3 + len(paper_specs) + 1 + 2  # Figs. 3-14, other errors, A/B, ...
    bar = Progress(len(t1_cases) + len(s_cases) + 4 + n_fig, enabled=progress, stream=stream)
    if missing:
        bar.message(f"pinadapt paper: {', '.join(missing)} is not registered yet: its rows are left out")

    # ---- Table 1 and the sweeps: one batch (a sweep's case equal to a Table 1 case reuses its run), the long runs
    # first; the figures are drawn and rendered by the same workers, queued behind the runs
    with WorkerPool(jobs) as pool:
        batch = CaseBatch(pool, t1_cases + s_cases, bar)
        t1_res = batch.results(len(t1_cases))
        timings["table1 runs"] = time.perf_counter() - t_start
        t1, settings, load_setups = _table1(t1_res, specs, quick=quick, jobs=jobs)
        full = load_setups[pv.PAYLOADS[-1]]

        # ---- Figs. 3-5: linearization validity on the true arm with the maximum load
        validity = analysis.linearization_validity(full.true_robot, full.reference, dq_deg=1.0)
        bar.step("linearization validity (Figs. 3-5)")

        # ---- identified vs analytic A, B of the adaptive runs at the maximum load
        ident: dict = {}
        comparisons: dict = {}
        for cr in t1_res:
            if cr.result is not None and cr.case.payload == pv.PAYLOADS[-1] and "A_hat" in cr.result.diagnostics:
                cmp = identified.comparison(cr.result, load_setups[cr.case.payload])
                if cmp is None:
                    continue
                comparisons[cr.case.spec.key] = cmp
                ident[cr.case.spec.key] = identified.summary(cmp)
        bar.step("identified vs analytic A, B")

        # ---- why the PD's errors are what they are
        pd_rows = {r["payload_kg"]: r["max_error_deg"] for r in t1["rows"] if r["variant"] == "pd"}
        expl = explain.pd_explanation(
            load_setups, pd_rows, {p: pv.paper_value("pd", p, "max_error_deg") for p in pv.PAYLOADS}
        ) if pd_rows else {}  # fmt: skip
        if expl:
            mid = full.reference.q[full.reference.steps // 2]  # the stretched pose (45, 0, 90) deg at 0.5 s
            expl["one_step_gains"] = explain.one_step_gains(full.true_robot, mid, full.reference.period)
        bar.step("PD error explanation")
        timings["analyses"] = time.perf_counter() - t_start

        figures = _table1_figures(t1_res, validity, comparisons, settings, plots)
        # submitted heaviest first (written in report order below): the workers' last tasks are one-panel figures,
        # not a ten-panel one that one worker draws while the other has nothing left
        order = sorted(range(len(figures)), key=lambda i: -_figure_weight(figures[i][2]))
        rendered = {i: pool.submit(_render, figures[i][2]) for i in order}
        pending = [(name, caption, rendered[i]) for i, (name, caption, _) in enumerate(figures)]

        s_res = batch.results()[len(t1_cases) :]
        timings["sweep runs"] = time.perf_counter() - t_start
        sens = sensitivity.sensitivity_json(s_res, {**settings, "sensitive_ratio": sensitivity.SENSITIVE_RATIO})
        table1.add_replica_spreads(t1, [r for r in sens["rows"] if r["experiment"] == "roundoff"])

        # ---- claims
        claims = claims_mod.evaluate(t1["rows"], sens, validity, sensitivity.SENSITIVE_RATIO)
        bar.step("claims")

        # ---- figures, written from this process in report order
        # The sweep's figures are drawn here, while the workers render Table 1's (queued behind the runs, they are
        # the workers' last tasks now): queued after those, the heaviest figure (the tuning sweep's three log axes)
        # came last, and one worker waited for the other to draw it.
        figures = _sensitivity_figures(sens, plots)
        pending += [(name, caption, functools.partial(_value, _render(draw))) for name, caption, draw in figures]
        figs = []
        figures_cpu = 0.0
        for name, caption, render in pending:
            png, cpu = render()
            atomic_write_bytes(out / "figures" / name, png)
            figures_cpu += cpu
            figs.append((f"figures/{name}", caption))
            bar.step(f"figure {name}")
        bar.total = bar.done  # the figure count was an estimate
    timings["figures"] = time.perf_counter() - t_start
    timings["runs (sum over the workers)"] = sum(cr.seconds for cr in batch.runs.values())
    timings["runs CPU (sum over the workers)"] = sum(cr.cpu_s for cr in batch.runs.values())
    timings["figures CPU (sum over the workers)"] = figures_cpu

    # ---- files
    files = [
        atomic_write_text(out / "table1.md", table1.markdown(t1)),
        atomic_write_text(out / "table1_summary.md", table1.summary_markdown(t1)),
        atomic_write_text(out / "table1.csv", table1.csv_text(t1)),
        atomic_write_json(out / "table1.json", t1),
        atomic_write_text(out / "sensitivity.md", sensitivity.markdown(sens)),
        atomic_write_text(out / "sensitivity.csv", sensitivity.csv_text(sens)),
        atomic_write_json(out / "sensitivity.json", sens),
        atomic_write_json(out / "claims.json", {"claims": claims, "settings": settings}),
    ]
    runtime = time.perf_counter() - t_start
    timings["cpu of this process"] = time.process_time() - cpu_start
    timings["cpu of every process"] = timings["cpu of this process"] + _children_cpu() - children_start
    pr = PaperRun(final, quick, t1, sens, _jsonable(validity), ident, expl, claims, figs, files, timings, runtime,
                  missing)  # fmt: skip
    files.append(atomic_write_text(out / "report.md", report.render(pr)))
    pr.runtime_s = time.perf_counter() - t_start
    return pr


def _children_cpu() -> float:
    """CPU seconds of this process's finished child processes (the worker pool's, once it has shut down; 0 where
    the platform does not count them)."""
    try:
        import resource
    except ImportError:  # not POSIX
        return 0.0
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _value(v):
    return v


def _figure_weight(draw) -> int:
    """About how long ``draw`` takes, in one-panel figures: its panels (a run or a controller each), a log axis as
    three (its minor ticks and math labels)."""
    from .. import plots

    fn, args = getattr(draw, "func", None), getattr(draw, "args", ())
    if fn in (plots.plot_errors, plots.plot_torque_joint) and args:
        return len(args[0])
    weights: dict[object, int] = {plots.plot_identified: 10, plots.plot_trace_P: 3}
    return weights.get(fn, 1)


def _render(draw) -> tuple[bytes, float]:
    """:func:`pinadapt.plots.render_png` of ``draw`` in a worker: the PNG bytes and the CPU seconds it took."""
    from .. import plots

    c0 = time.process_time()
    png = plots.render_png(draw)
    return png, time.process_time() - c0


def _jsonable(validity: dict | None) -> dict | None:
    if validity is None:
        return None
    return {k: np.asarray(v).tolist() for k, v in validity.items() if k in ("ratio",)} | {
        "max_first_order": np.max(np.abs(validity["first_order"]), axis=0).tolist(),
        "max_higher_order": np.max(np.abs(validity["higher_order"]), axis=0).tolist(),
        **{
            f"ratio_{p}": (
                np.max(np.abs(validity[f"higher_order_{p}"]), axis=0)
                / np.maximum(np.max(np.abs(validity[f"first_order_{p}"]), axis=0), 1e-300)
            ).tolist()
            for p in ("q", "v", "tau")
            if f"higher_order_{p}" in validity
        },
    }


def _table1(t1_res: list[CaseResult], specs, *, quick: bool, jobs: int) -> tuple[dict, dict, dict]:
    """Table 1 (without the replica spreads, which need the sweep), the settings block and the set-ups per load."""
    from .runner import _setup_for

    by_variant: dict[str, CaseResult] = {}
    for cr in t1_res:
        by_variant.setdefault(cr.case.spec.key, cr)
    load_setups = {cr.case.payload: _setup_for(cr.case) for cr in t1_res if cr.case.spec.key == specs[0].key}
    settings = _settings(load_setups[pv.PAYLOADS[0]], specs, by_variant, quick=quick, jobs=jobs)
    return table1.table1_json(t1_res, settings), settings, load_setups


def _table1_figures(t1_res, validity, comparisons, settings, plots) -> list[tuple[str, str, Any]]:
    """The figures of Table 1's runs and of the analyses, in report order: (file name, caption, ``draw``), where
    ``draw()`` (a picklable partial of a plot function) returns the figure."""
    P = functools.partial
    figs: list[tuple[str, str, Any]] = []

    def save(draw, name: str, caption: str) -> None:
        figs.append((name, caption, draw))

    # Figs. 3-5
    if validity is not None:
        for j in range(np.asarray(validity["first_order"]).shape[1]):
            draw = P(plots.plot_linearization,
                validity["t"], validity["first_order"], validity["higher_order"], joints=[j],
                suptitle=f"Fig. {3 + j}: first-order term vs higher-order terms, joint {j + 1} "
                "(1 deg, 1 deg/s, 1 N m perturbation; 2.3 kg)",
            )  # fmt: skip
            save(draw, f"fig{3 + j:02d}_linearization_joint{j + 1}.png",
                 f"Paper's Fig. {3 + j}: linearization validity along the motion, joint {j + 1}")  # fmt: skip
    grid: dict[str, dict[float, Any]] = {}  # CaseResults whose result is set
    for cr in t1_res:
        if cr.result is not None:
            grid.setdefault(cr.case.spec.key, {})[cr.case.payload] = cr
    # Figs. 6-11: PD and the paper's adaptive (literal), one figure per load case
    for variant, first in (("pd", 6), ("adaptive-si", 9)):
        if variant not in grid:
            continue
        for i, p in enumerate(sorted(grid[variant])):
            cr = grid[variant][p]
            letter = table1.CASE_LETTERS.get(p, "?")
            title = f"Fig. {first + i}: {cr.case.spec.label}, case ({letter}) {p:g} kg"
            save(P(plots.plot_errors, [cr.result], [title]), f"fig{first + i:02d}_errors_{variant}_{letter}.png",
                 f"Paper's Fig. {first + i}: tracking errors, {cr.case.spec.label}, case ({letter})")  # fmt: skip
    # every other controller: its three loads in one figure
    for variant, by_load in grid.items():
        if variant in ("pd", "adaptive-si"):
            continue
        crs = [by_load[p] for p in sorted(by_load)]
        titles = [f"({table1.CASE_LETTERS.get(c.case.payload, '?')}) {c.case.payload:g} kg" for c in crs]
        draw = P(
            plots.plot_errors, [c.result for c in crs], titles, suptitle=f"tracking errors: {crs[0].case.spec.label}"
        )
        save(draw, f"errors_{variant}.png", f"Tracking errors, {crs[0].case.spec.label} (as Figs. 6-11)")
    # every controller at the maximum load, one panel each (the README's figure)
    top = [grid[v][pv.PAYLOADS[-1]] for v in grid if pv.PAYLOADS[-1] in grid[v]]
    if top:
        draw = P(plots.plot_errors, [c.result for c in top], [c.case.spec.label for c in top],
                                suptitle=f"tracking errors with {pv.PAYLOADS[-1]:g} kg, every controller")  # fmt: skip
        save(draw, "errors_max_load.png", f"Tracking errors with {pv.PAYLOADS[-1]:g} kg, every controller")
    # Figs. 12-14: applied torque per joint, one panel per controller, one line per load
    limits = settings["effort_limits_nm"]
    groups = [(grid[v][next(iter(grid[v]))].case.spec.label, [grid[v][p].result for p in sorted(grid[v])])
              for v in grid]  # fmt: skip
    for j in range(len(limits)):
        draw = P(
            plots.plot_torque_joint,
            groups,
            j,
            limit=limits[j],
            suptitle=f"Fig. {12 + j}: applied torque, joint {j + 1} (dashed: saturation)",
        )
        save(draw, f"fig{12 + j:02d}_torque_joint{j + 1}.png", f"Paper's Fig. {12 + j}: applied torque, joint {j + 1}")
    # identified vs analytic, trace(P)
    for variant, cmp in comparisons.items():
        cr = grid[variant][pv.PAYLOADS[-1]]
        draw = P(plots.plot_identified,
            cmp["t"], cmp["A_hat"], cmp["B_hat"], cmp["A_ref"], cmp["B_ref"],
            trace_P=cr.result.diagnostics.get("trace_P")[np.asarray(cmp.get("k", np.arange(len(cmp["t"]))))],
            suptitle=f"identified (RLS) vs analytic (true arm, ZOH) A(k), B(k): {cr.case.spec.label}, 2.3 kg",
            ref_label="analytic (true)",
        )  # fmt: skip
        save(
            draw, f"identified_{variant}.png", f"Identified vs analytic A, B and trace(P): {cr.case.spec.label}, 2.3 kg"
        )
    adaptive = [(v, p) for v in grid for p in sorted(grid[v]) if "trace_P" in grid[v][p].result.diagnostics]
    if adaptive:
        draw = P(plots.plot_trace_P, [grid[v][p].result for v, p in adaptive], [f"{v}, {p:g} kg" for v, p in adaptive])
        save(draw, "trace_P.png", "trace(P(k)) of the RLS covariance, every adaptive run")
    return figs


def _sensitivity_figures(sens: dict, plots) -> list[tuple[str, str, Any]]:
    """The sweep's figures, as :func:`_table1_figures`."""
    P = functools.partial
    figs: list[tuple[str, str, Any]] = []

    def save(draw, name: str, caption: str) -> None:
        figs.append((name, caption, draw))

    if sens["period_sign_summary"]:
        save(P(plots.plot_period_sweep, sens["period_sign_summary"]), "sensitivity_period.png",
             "Worst-case error vs T; band over the 8 inertia sign patterns (2.3 kg)")  # fmt: skip
    if any(s["parameter"] != "QR_x10" for s in sens["tuning_summary"]):
        save(P(plots.plot_tuning, sens["tuning_summary"], {"Q": pv.Q_DIAG, "R": pv.R_DIAG, "P0": pv.P0_DIAG}),
             "sensitivity_tuning.png", "The paper's controller: worst-case error vs Q, R, P(0) (2.3 kg)")  # fmt: skip
    return figs
