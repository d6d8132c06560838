"""The real-loop study: controllers on a delayed loop with friction and rotor inertia, and the peers' gain tuning.

A :class:`LoopCase` is the paper's case (2.3 kg, nominal inertia scales (1.1, 0.9, 1.1), rated torque limits) on a
real loop: a sampling period T, a delay of D whole periods between measurement and torque, the plant's effects
(``None`` or ``"puma560"``: the PUMA 560's friction and armature) and the plant (``pinocchio`` or ``mujoco``).
:func:`run_case` runs one controller on it and reports the errors of the *true* state.

:func:`tune` scores every point of a gain grid by the worst joint's maximum error over a set of cases (a diverged
run scores infinity) and returns the points sorted, best first: the peers' defaults
(:data:`pinadapt.controllers.slotine_li.DEFAULT_GAINS`, :data:`pinadapt.controllers.dob.DEFAULT_GAINS`) are the
best points of :data:`TUNING_GRIDS` per period, found by ``scripts/tune_peers.py``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from ..metrics import compute_metrics
from ..runs import SimulationSettings, build, run_setup
from ..tables import markdown_table, nums
from .replicas import replica_note, row_cell

#: The periods [s], delays [periods], effects and plants of the study.
PERIODS = (1e-3, 5e-3)
DELAYS = (0, 1, 2)
EFFECTS = (None, "puma560")
PLANTS = ("pinocchio", "mujoco")

#: The controllers compared: key -> (registry name, options). Delay-aware ones get the plant's delay by default.
STUDY_CONTROLLERS: dict[str, tuple[str, dict]] = {
    "pd": ("pd", {}),
    "adaptive": ("adaptive", {}),
    "adaptive-deg": ("adaptive", {"units": "deg"}),
    "adaptive-deg-aligned": ("adaptive", {"units": "deg", "aligned": True}),
    "tvlqr-analytic": ("tvlqr-analytic", {}),
    "adaptive-residual": ("adaptive-residual", {}),
    "slotine-li": ("slotine-li", {}),
    "slotine-li-aligned": ("slotine-li", {"aligned": True}),
    "slotine-li-all": ("slotine-li", {"bodies": "all"}),
    "slotine-li-all-aligned": ("slotine-li", {"bodies": "all", "aligned": True}),
    "dob": ("dob", {}),
    "dob-aligned": ("dob", {"aligned": True}),
}

#: The tuning grids of the peers' gains (each point is scored over the cases of one period).
TUNING_GRIDS: dict[str, dict[str, tuple[float, ...]]] = {
    "slotine-li": {
        "Lambda": (10.0, 20.0, 40.0, 80.0, 160.0),
        "Kd": (5.0, 10.0, 20.0, 40.0, 80.0),
        "gamma": (1.0, 3.0, 10.0, 30.0, 100.0),
    },
    "dob": {
        "Kp": (50.0, 100.0, 200.0, 400.0, 800.0),
        "Kv": (20.0, 40.0, 80.0, 160.0),
        "cutoff": (50.0, 100.0, 200.0, 400.0, 1000.0),
    },
}


@dataclass(frozen=True)
class LoopCase:
    """One real-loop case: period T [s], delay D [periods], plant effects and plant."""

    period: float
    delay: int = 0
    effects: str | None = None
    plant: str = "pinocchio"
    payload: float = 2.3

    @property
    def label(self) -> str:
        return f"T={self.period * 1e3:g}ms D={self.delay} {self.effects or 'none'} {self.plant}"


def study_cases(
    periods: Iterable[float] = PERIODS,
    delays: Iterable[int] = DELAYS,
    effects: Iterable[str | None] = EFFECTS,
    plants: Iterable[str] = ("pinocchio",),
) -> list[LoopCase]:
    """Every combination, in the order plant, period, effects, delay."""
    return [
        LoopCase(T, D, E, P)
        for P, T, E, D in itertools.product(tuple(plants), tuple(periods), tuple(effects), tuple(delays))
    ]


@dataclass
class CaseOutcome:
    """What one controller does on one case (errors of the true state)."""

    case: LoopCase
    controller: str
    options: dict
    max_error_deg: list[float]
    peak_torque_nm: list[float]
    saturated_steps: int
    diverged: bool
    reason: str
    #: For a rounding-sensitive controller run on replicas (:func:`run_study`): every replica's numbers
    #: (``max_error_deg``, ``peak_torque_nm``, ``saturated_steps``, ``diverged``, ``reason``), the first this run.
    replicas: list = field(default_factory=list)

    @property
    def worst_deg(self) -> float:
        """The worst joint's maximum error [deg]; infinity for a diverged run."""
        return math.inf if self.diverged else max(self.max_error_deg)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["case"] = asdict(self.case)
        return d


def run_case(
    case: LoopCase, controller: str, options: dict | None = None, *, label: str | None = None, **settings
) -> CaseOutcome:
    """Run ``controller`` with ``options`` on ``case``; ``label`` names it in tables (default: its name);
    ``settings`` override further run settings (e.g. ``duration``)."""
    s = SimulationSettings(
        controller=controller,
        payload=case.payload,
        period=case.period,
        delay=case.delay,
        effects=case.effects,
        plant=case.plant,
        options=dict(options or {}),
        **settings,
    )
    res = run_setup(build(s), compare=False)  # no identified-vs-analytic comparison: only the errors are read
    m = compute_metrics(res)
    return CaseOutcome(
        case,
        label or controller,
        dict(options or {}),
        list(m.max_error_deg),
        list(m.peak_torque_nm),
        int(m.saturated_steps),
        bool(res.diverged),
        res.reason,
    )


def run_study(
    cases: Sequence[LoopCase], keys: Sequence[str] | None = None, progress=None, *, replicas: int = 1, **settings
) -> list[CaseOutcome]:
    """Every controller of :data:`STUDY_CONTROLLERS` (or ``keys`` of it) on every case, case by case.

    ``replicas``: the rounding-sensitive controllers (the paper's) run that many times, the start of joints 2 and 3
    moved by 0, +1, -1, ... ulp; their outcome keeps every replica's numbers in ``replicas``."""
    from .replicas import replica_offsets, replica_start_deg

    keys = list(STUDY_CONTROLLERS) if keys is None else list(keys)
    out = []
    for case in cases:
        for key in keys:
            name, options = STUDY_CONTROLLERS[key]
            o = run_case(case, name, options, label=key, **settings)
            offsets = replica_offsets(name, replicas)
            if len(offsets) > 1:
                others = [
                    run_case(case, name, options, label=key, q0_deg=replica_start_deg(k), **settings)
                    for k in offsets[1:]
                ]
                o.replicas = [_numbers(x) for x in (o, *others)]
            out.append(o)
            if progress is not None:
                progress(out[-1])
    return out


def _numbers(o: CaseOutcome) -> dict:
    nan = [math.nan] * len(o.max_error_deg)
    return {
        "max_error_deg": nan if o.diverged else list(o.max_error_deg),
        "peak_torque_nm": list(o.peak_torque_nm),
        "saturated_steps": o.saturated_steps,
        "diverged": o.diverged,
        "reason": o.reason,
    }


def score(outcomes: Sequence[CaseOutcome]) -> float:
    """The tuning score: the worst joint's maximum error [deg] over the cases (infinity if any diverged)."""
    return max(o.worst_deg for o in outcomes)


def grid_points(grid: Mapping[str, Sequence[float]]) -> list[dict[str, float]]:
    """Every combination of a grid {name: values}."""
    names = list(grid)
    return [dict(zip(names, vals, strict=True)) for vals in itertools.product(*(grid[k] for k in names))]


def tune(
    controller: str,
    cases: Sequence[LoopCase],
    grid: Mapping[str, Sequence[float]] | None = None,
    options: dict | None = None,
    progress=None,
) -> list[tuple[float, dict[str, float]]]:
    """Score each grid point over ``cases``; (score, gains) pairs sorted best first.

    A point stops being run at the first case where it already scores worse than the best complete point (its
    score can only grow), so the ranking of the best points is exact and the rest are lower bounds.
    """
    best = math.inf
    out: list[tuple[float, dict[str, float]]] = []
    for gains in grid_points(TUNING_GRIDS[controller] if grid is None else grid):
        worst = 0.0
        for case in cases:
            worst = max(worst, run_case(case, controller, {**(options or {}), **gains}).worst_deg)
            if worst > best:
                break
        best = min(best, worst)
        out.append((worst, gains))
        if progress is not None:
            progress(gains, worst)
    out.sort(key=lambda t: (t[0], tuple(t[1].values())))
    return out


def outcome_table(outcomes: Sequence[CaseOutcome]) -> str:
    """A markdown table: one row per (case, controller): max error per joint, peak torque, saturation, divergence."""
    head = ["case", "controller", "max error [deg]", "peak torque [N m]", "saturated steps", "diverged"]
    rows = []
    for o in outcomes:
        if o.replicas:
            d = {"replicas": o.replicas}
            err = (
                "diverged"
                if all(r["diverged"] for r in o.replicas)
                else row_cell(d, lambda r: r["max_error_deg"], lambda x: nums([x]))
            )
            tq = row_cell(d, lambda r: r["peak_torque_nm"], lambda x: nums([x], ".0f"))
            sat = row_cell(d, lambda r: r["saturated_steps"], lambda x: f"{x:g}")
            stops = sorted({r["reason"].split(":")[0] for r in o.replicas if r["diverged"]})
            broke = sum(r["diverged"] for r in o.replicas)
            div = "no" if not broke else ", ".join(stops)
            if 0 < broke < len(o.replicas) or len(stops) > 1:
                div = f"{broke} of {len(o.replicas)} replicas: " + ", ".join(stops)
        else:
            err = "diverged" if o.diverged else nums(o.max_error_deg)
            tq = nums((x for x in o.peak_torque_nm if np.isfinite(x)), ".0f")
            sat = str(o.saturated_steps)
            div = o.reason.split(":")[0] if o.diverged else "no"
        rows.append([o.case.label, o.controller, err, tq, sat, div])
    return markdown_table(head, rows) + replica_note([{"replicas": o.replicas} for o in outcomes if o.replicas])
