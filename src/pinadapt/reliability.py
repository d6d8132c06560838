"""Reliability studies: long runs, a payload picked up mid-motion, encoder quantization and sensor noise.

Two experiments, each returning plain data (rows of dicts) that ``pinadapt faults`` writes as tables and figures:

- :func:`long_run_study`: the paper's motion forth and back (``cycles`` of forth, rest, back, rest) for
  ``duration`` seconds with each adaptive variant: no NaN, the RLS covariance with and without a guard (the
  literal run's windup, per rest period), the error per cycle and its creep from cycle to cycle.
- :func:`fault_study`: each controller under a pick-up at 0.3 s, quantization, noise, and all of them at once,
  with the torques saturated at the rated limits.

Cycle c of a long run spans [c 2L, (c+1) 2L) with L = t_f + dwell the length of one leg (motion then rest); the
rest periods are [i L + t_f, (i+1) L) for legs i = 0, 1, ...
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from . import puma_params
from .progress import Progress

# The closed loop, the controllers and the metrics are imported where used, so that the CLI can list this module's
# variants and scenarios (``pinadapt faults --help``) without loading Pinocchio.

#: Encoder resolution of the quantization scenario: a 16-bit absolute encoder, 2 pi / 2^16 [rad].
ENCODER_RESOLUTION = 2 * math.pi / 2**16
#: Measurement noise of the noise scenario: (position [rad], velocity [rad/s]) standard deviations.
NOISE_STD = (1e-4, 1e-2)
#: trace(P(0)) of the paper's identifier, 1500 I (9 x 9): the bound of the lead's first trace-guard runs.
TRACE_P0 = 1500.0 * 9


@dataclass(frozen=True)
class Variant:
    """A controller configuration: a short key (``--variants``), a label, the registry name and its options."""

    key: str
    label: str
    controller: str
    options: dict = field(default_factory=dict)

    def available(self) -> bool:
        from .controllers import CONTROLLERS

        return self.controller in CONTROLLERS

    def settings(self, replica: int = 0, **fields):
        """The :class:`~pinadapt.runs.SimulationSettings` of this variant with ``fields``; ``replica`` k != 0
        moves the PUMA's start by (0, k, -k) ulp (:func:`~pinadapt.experiments.replicas.replica_start_deg`)."""
        from .experiments.replicas import replica_start_deg
        from .runs import SimulationSettings

        q0 = replica_start_deg(replica) if replica else None
        return SimulationSettings(controller=self.controller, options=dict(self.options), q0_deg=q0, **fields)


#: The variants of the long-run study: the paper's adaptive controller literal (si) and in degrees, with the
#: trace guard at trace(P0) and at the package's default bound, the eig guard, without forgetting; the analytic
#: one-step controller (same criterion, Eq. 23, on the exact nominal A, B: no identification); adaptive-residual.
LONG_RUN_VARIANTS: tuple[Variant, ...] = (
    Variant("adaptive-si", "adaptive (si, no guard)", "adaptive", {"units": "si", "guard": "none"}),
    Variant("adaptive-deg", "adaptive (deg, no guard)", "adaptive", {"units": "deg", "guard": "none"}),
    Variant(
        "adaptive-deg-trace-p0",
        "adaptive (deg, trace guard = trace(P0))",
        "adaptive",
        {"units": "deg", "guard": "trace", "trace_max": TRACE_P0},
    ),
    Variant(
        "adaptive-deg-trace",
        "adaptive (deg, trace guard, default bound)",
        "adaptive",
        {"units": "deg", "guard": "trace"},
    ),
    Variant("adaptive-deg-eig", "adaptive (deg, eig guard)", "adaptive", {"units": "deg", "guard": "eig"}),
    Variant("adaptive-deg-r1", "adaptive (deg, no forgetting r = 1)", "adaptive", {"units": "deg", "forgetting": 1.0}),
    Variant("onestep-deg", "onestep-analytic (deg)", "onestep-analytic", {"units": "deg"}),
    Variant("adaptive-residual", "adaptive-residual", "adaptive-residual", {}),
)

#: The controllers of the fault study.
FAULT_VARIANTS: tuple[Variant, ...] = (
    Variant("pd", "pd", "pd", {}),
    Variant("adaptive-si", "adaptive (si)", "adaptive", {"units": "si"}),
    Variant("adaptive-deg", "adaptive (deg)", "adaptive", {"units": "deg"}),
    Variant("adaptive-deg-trace", "adaptive (deg, trace guard)", "adaptive", {"units": "deg", "guard": "trace"}),
    Variant("tvlqr", "tvlqr-analytic", "tvlqr-analytic", {}),
    Variant("adaptive-residual", "adaptive-residual", "adaptive-residual", {}),
)


@dataclass(frozen=True)
class Scenario:
    """A fault scenario: a short key (``--scenarios``), a label and the :class:`SimulationSettings` overrides."""

    key: str
    label: str
    overrides: dict = field(default_factory=dict)


#: Fault scenarios (payload 2.3 kg and saturation at the rated torques in all of them).
FAULT_SCENARIOS: tuple[Scenario, ...] = (
    Scenario("carried", "carried from start", {}),
    Scenario("pickup", "picked up at 0.3 s", {"payload_pickup_time": 0.3}),
    Scenario("encoders", "16-bit encoders", {"quantization": ENCODER_RESOLUTION}),
    Scenario("noise", "sensor noise", {"noise_std": NOISE_STD}),
    Scenario(
        "all",
        "pick-up + encoders + noise",
        {"payload_pickup_time": 0.3, "quantization": ENCODER_RESOLUTION, "noise_std": NOISE_STD},
    ),
)

#: Fault scenarios by label: label -> SimulationSettings overrides.
SCENARIOS: dict[str, dict] = {s.label: dict(s.overrides) for s in FAULT_SCENARIOS}

#: Length of each fault run [s]: the 1 s motion and a 0.5 s hold at the goal.
FAULT_RUN_DURATION = 1.5


def _runnable(variants: Sequence[Variant], replicas: int):
    """(variant, the ulp offsets of its replicas) for each variant whose controller is registered."""
    from .experiments.replicas import replica_offsets

    for var in variants:
        if var.available():
            yield var, replica_offsets(var.controller, replicas)


def select(items: Sequence, keys: Sequence[str] | None, kind: str) -> list:
    """The items (Variant or Scenario) whose ``key`` is in ``keys`` (all if None), in the order given by ``keys``."""
    from . import validation as val

    if keys is None:
        return list(items)
    by_key = {it.key: it for it in items}
    return [by_key[val.choice(kind, k, by_key)] for k in keys]


# ------------------------------------------------------------------------------------------------- long runs
def cycle_errors(result, leg_time: float) -> np.ndarray:
    """Max |error| [deg] per joint in each forth-and-back cycle (two legs of ``leg_time`` seconds): (cycles, n)."""
    e = np.abs(np.degrees(result.error))
    t = result.t
    cycles = int(math.floor((t[-1] + 1e-9) / (2 * leg_time)))
    out = np.full((cycles, e.shape[1]), np.nan)
    for c in range(cycles):
        sel = (t >= c * 2 * leg_time - 1e-9) & (t < (c + 1) * 2 * leg_time - 1e-9)
        block = e[sel]
        block = block[np.all(np.isfinite(block), axis=1)]
        if block.size:
            out[c] = block.max(axis=0)
    return out


def rest_errors(result, leg_time: float, motion_time: float) -> np.ndarray:
    """|error| [deg] per joint at the last sample of each rest period (end of each leg): (legs, n), NaN if lost."""
    e = np.abs(np.degrees(result.error))
    T = result.period
    legs = int(math.floor((result.t[-1] + 1e-9) / leg_time))
    out = np.full((legs, e.shape[1]), np.nan)
    for i in range(legs):
        k = int(round((i + 1) * leg_time / T)) - 1
        if leg_time - motion_time > 1e-12 and k < len(e):
            out[i] = e[k]
    return out


def dwell_windup(trace: np.ndarray, period: float, leg_time: float, motion_time: float) -> np.ndarray:
    """trace(P) at the end of each rest period over its value at the start: the growth while nothing moves."""
    out = []
    i = 0
    while True:
        k0 = int(round((i * leg_time + motion_time) / period))
        k1 = int(round((i + 1) * leg_time / period)) - 1
        if k1 >= len(trace) or k1 <= k0:
            break
        if np.isfinite(trace[k0]) and np.isfinite(trace[k1]) and trace[k0] > 0:
            out.append(trace[k1] / trace[k0])
        i += 1
    return np.asarray(out, dtype=float)


def trace_of(res) -> np.ndarray | None:
    for key in ("trace_P", "residual_trace_P"):
        tr = res.diagnostics.get(key)
        if tr is not None:
            return np.asarray(tr, dtype=float)
    return None


def creep_slope(per_cycle: np.ndarray) -> float:
    """Least-squares slope [deg per cycle] of the per-cycle max error, first cycle (the transient) left out."""
    y = np.asarray(per_cycle, dtype=float)[1:]
    y = y[np.isfinite(y)]
    if len(y) < 2:
        return math.nan
    return float(np.polyfit(np.arange(len(y)), y, 1)[0])


def _nanmax(a: np.ndarray, axis: int) -> np.ndarray:
    """np.nanmax along ``axis``, NaN (without a warning) where a slice is all NaN (after a divergence)."""
    a = np.asarray(a, dtype=float)
    if a.size == 0:
        return np.full(a.shape[:axis] + a.shape[axis + 1 :], np.nan)
    filled = np.where(np.isnan(a), -np.inf, a).max(axis=axis)
    return np.where(np.isneginf(filled), np.nan, filled)


def long_run_row(var: Variant, res, cycles: int, leg: float, motion: float) -> dict:
    """The row of :func:`long_run_study` for one finished run."""
    from .metrics import compute_metrics

    m = compute_metrics(res)
    ce = cycle_errors(res, leg)
    worst = _nanmax(ce, axis=1)  # (cycles,) max over joints
    good = ce[np.all(np.isfinite(ce), axis=1)]
    nan_j = np.full(ce.shape[1], np.nan)
    second = good[1] if len(good) > 1 else (good[0] if len(good) else nan_j)
    last = good[-1] if len(good) else nan_j
    rest = rest_errors(res, leg, motion)
    traced = trace_of(res)
    tr = traced if traced is not None else np.full(0, np.nan)  # empty: no finite trace
    finite_tr = bool(np.isfinite(tr).any())
    wind = dwell_windup(tr, res.period, leg, motion) if finite_tr else np.full(0, np.nan)
    guard = res.diagnostics.get("guard_active")
    return {
        "key": var.key,
        "variant": var.label,
        "controller": var.controller,
        "options": var.options,
        "duration_s": float(res.t[res.steps]),
        "cycles": cycles,
        "max_error_deg": m.max_error_deg,
        "cycle_max_error_deg": [float(x) for x in worst],
        "second_cycle_max_error_deg": np.asarray(second).tolist(),
        "last_cycle_max_error_deg": np.asarray(last).tolist(),
        "growth_last_over_second": float(np.max(np.asarray(last) / np.maximum(second, 1e-12))),
        "creep_deg_per_cycle": creep_slope(worst),
        "rest_error_deg": [float(x) for x in _nanmax(rest, axis=1)],
        "trace_P_max": float(np.nanmax(tr)) if finite_tr else math.nan,
        "trace_P_final": float(tr[np.isfinite(tr)][-1]) if finite_tr else math.nan,
        "trace_P_dwell_growth_median": float(np.exp(np.median(np.log(wind)))) if len(wind) else math.nan,
        "trace_P_dwell_growth_max": float(np.max(wind)) if len(wind) else math.nan,
        "guard_active_fraction": float(np.mean(guard[: res.steps])) if guard is not None and res.steps else math.nan,
        "nan_in_state": bool(np.isnan(res.q[: res.steps + 1]).any()),
        "diverged": res.diverged,
        "reason": res.reason,
        "saturated_steps": m.saturated_steps,
    }


def check_budgets(
    duration: float | None = 60.0,
    *,
    period: float = 1e-3,
    dwell: float = 0.5,
    long_variants: Sequence[Variant] = (),
    fault_variants: Sequence[Variant] = (),
) -> None:
    """Refuse, before the first run, a study whose runs are above the memory or time budget (:mod:`.budget`).

    ``duration``: of the long runs (None: no long runs). The PUMA (3 joints) is the arm of both studies.
    """
    from . import budget
    from . import validation as val

    period = val.positive("period", period)
    runs = [(puma_params.MOTION_DURATION, v.controller) for v in fault_variants]
    if duration is not None and long_variants:
        leg = puma_params.MOTION_DURATION + val.scalar("dwell", dwell, low=0.0)
        cycles = max(1, int(round(val.positive("duration", duration) / (2 * leg))))
        runs += [(cycles * 2 * leg, v.controller) for v in long_variants]
    for length, controller in runs:
        budget.check_run(
            math.ceil(length / period - 1e-9), 3, 3, controller=controller, period=period,
            hint="shorten --duration or --dwell, or lengthen --period",
        )  # fmt: skip


def long_run_study(
    duration: float = 60.0,
    *,
    payload: float = 2.3,
    period: float = 1e-3,
    dwell: float = 0.5,
    variants: Sequence[Variant] = LONG_RUN_VARIANTS,
    progress: Progress | None = None,
    plant_settings: dict | None = None,
    replicas: int = 1,
) -> tuple[list[dict], dict]:
    """The paper's motion forth and back for ``duration`` seconds with each variant (``plant_settings``: the
    plant fields of :class:`SimulationSettings`, plant, delay, viscous, ..., effects).

    The number of cycles is ``round(duration / (2 (t_f + dwell)))``, at least one: 60 s with the paper's 1 s
    motion and a 0.5 s rest is 20 cycles. ``replicas``: the rounding-sensitive variants run that many times, the
    start of joints 2 and 3 moved by 0, +1, -1, ... ulp (:func:`pinadapt.experiments.replicas.replica_start_deg`).

    Returns
    -------
    rows : one dict per variant (see :func:`long_run_row`): max error per joint [deg], max error per cycle, the
        second and last cycles and their ratio, the creep (slope of the per-cycle max error [deg/cycle]), the
        error at the end of each rest, max and final trace(P), the growth of trace(P) over each rest, NaN seen,
        diverged and reason.
    results : label -> SimulationResult (for figures).
    """
    from . import validation as val
    from .experiments.replicas import merged_row
    from .runs import build, run_setup

    val.positive("duration", duration)
    motion = puma_params.MOTION_DURATION
    leg = motion + val.scalar("dwell", dwell, low=0.0)
    cycles = max(1, int(round(duration / (2 * leg))))
    rows, results = [], {}
    for var, offsets in _runnable(variants, replicas):
        runs = []
        for k in offsets:
            s = var.settings(k, payload=payload, period=period, cycles=cycles, dwell=dwell, **(plant_settings or {}))
            res = run_setup(build(s), compare=False)  # no identified-vs-analytic comparison over 60 s
            runs.append(long_run_row(var, res, cycles, leg, motion))
            if k == 0:
                results[var.label] = res
            if progress is not None:
                progress.step(f"long run ({cycles} cycles): {var.label}" + (f", replica {k:+d}" if k else ""))
        rows.append(merged_row(runs, offsets))
    return rows, results


# ------------------------------------------------------------------------------------------------- faults
def _fault_row(sc: Scenario, var: Variant, res) -> dict:
    """The row of :func:`fault_study` for one finished run."""
    from .metrics import compute_metrics

    m = compute_metrics(res)
    e = np.abs(np.degrees(res.error[: res.steps + 1]))
    e_end = e[-1] if len(e) and np.all(np.isfinite(e[-1])) else np.full(len(m.max_error_deg), np.nan)
    return {
        "scenario": sc.label,
        "scenario_key": sc.key,
        "variant": var.label,
        "key": var.key,
        "controller": var.controller,
        "max_error_deg": m.max_error_deg,
        "settle_error_deg": np.asarray(e_end).tolist(),
        "peak_torque_nm": m.peak_torque_nm,
        "saturated_steps": m.saturated_steps,
        "diverged": m.diverged,
        "reason": m.reason,
        "stop_s": float(res.t[res.steps]),
    }


def fault_study(
    *,
    payload: float = 2.3,
    period: float = 1e-3,
    seed: int = 0,
    variants: Sequence[Variant] = FAULT_VARIANTS,
    scenarios: Sequence[Scenario] | dict[str, dict] | None = None,
    progress: Progress | None = None,
    plant_settings: dict | None = None,
    replicas: int = 1,
) -> tuple[list[dict], dict]:
    """Each controller under each fault scenario (default :data:`FAULT_SCENARIOS`), saturation on, on the plant
    of ``plant_settings`` (the plant fields of :class:`SimulationSettings`; default the Pinocchio plant as is).

    Returns rows (one per controller and scenario: max error per joint [deg], error at the end of the run, peak
    torques, saturated steps, diverged) and the results of the pick-up-only scenario per controller (a figure).
    ``replicas``: as in :func:`long_run_study` (the noise is the same on every replica).
    """
    from .experiments.replicas import merged_row
    from .runs import run

    if scenarios is None:
        scenarios = FAULT_SCENARIOS
    elif isinstance(scenarios, dict):
        scenarios = [Scenario(label, label, dict(over)) for label, over in scenarios.items()]
    rows, pickup = [], {}
    for sc in scenarios:
        over = sc.overrides
        for var, offsets in _runnable(variants, replicas):
            runs = []
            for k in offsets:
                fields = {**(plant_settings or {}), **over}
                res = run(
                    var.settings(k, payload=payload, period=period, seed=seed, duration=FAULT_RUN_DURATION, **fields)
                )
                runs.append(_fault_row(sc, var, res))
                if k == 0 and "payload_pickup_time" in over and len(over) == 1:
                    pickup[var.label] = res
                if progress is not None:
                    progress.step(f"faults: {sc.label} / {var.label}" + (f", replica {k:+d}" if k else ""))
            rows.append(merged_row(runs, offsets))
    return rows, pickup
