"""Memory and time of a request, estimated before anything is allocated, and the budgets they must fit.

Every closed-loop run (:func:`pinadapt.build`, so ``run``, ``simulate``, ``view``, ``bench``, the studies) and
every URDF load calls this module first; a request above a budget is refused with
:class:`~pinadapt.exceptions.BudgetError`, one line giving the estimate, the budget and how to raise it:

- **memory** [bytes], default :data:`DEFAULT_MEMORY` (4 GiB), set with the environment variable
  ``PINADAPT_MAX_MEMORY`` (bytes, or with a suffix ``K``, ``M``, ``G``, ``T``: ``PINADAPT_MAX_MEMORY=16G``);
- **time** [s] of simulation, default :data:`DEFAULT_SECONDS` (5 minutes), set with ``PINADAPT_MAX_SECONDS``.

The estimates are lower bounds of what a fast core needs (the constants below, each with its source): a request
refused here would have taken at least that long or that much memory; a request accepted may still take longer
on a slow or busy machine.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass

from .exceptions import BudgetError, InvalidParameterError

#: Environment variables of the budgets.
ENV_MEMORY = "PINADAPT_MAX_MEMORY"
ENV_SECONDS = "PINADAPT_MAX_SECONDS"
#: Default budgets: 4 GiB of arrays and five minutes of simulation per request (an estimate that is a lower bound).
DEFAULT_MEMORY = 4 * 2**30
DEFAULT_SECONDS = 300.0

#: Bytes of one ``pin.Data`` per nv^3: Pinocchio 4.1's data grows with the cube of the degrees of freedom
#: (``createData`` on chains of 50, 100 and 200 revolute joints grew the resident memory by 8, 67 and 512 MB:
#: 64, 67 and 64 bytes x nv^3; measured with :func:`pinadapt.bench.write_chain`).
DATA_BYTES_PER_NV3 = 64
#: ``pin.Data`` objects alive in one run: the loaded robot, the true robot with its payload, the nominal model,
#: the controller's copy.
DATA_COPIES = 4
#: Seconds of one RK4 substep of the plant (four ABA calls and the Python around them) for nv joints, at least
#: 20 us + 1 us x nv, and of the rest of a period (the loop, the controller) at least 30 us: lower bounds below
#: what was measured (the PD loop on the PUMA, 2 s at 1 ms: 260-480 us per period on a core shared by six
#: processes; 20 substeps: 250 us per substep).
SUBSTEP_SECONDS = 20e-6
SUBSTEP_SECONDS_PER_DOF = 1e-6
STEP_SECONDS = 30e-6
#: Floats the loop stores per period, per joint: the state, measurement, reference, torques and error of
#: :class:`pinadapt.SimulationResult` and the loop's own copies, 7 nq + 10 nv + 2 (measured with tracemalloc,
#: PUMA, PD, 5 s: 45 floats in the loop + 9 of the reference, 54; the formula gives 53).
#: The controllers' own per-period matrices, c x nv^2 floats (the same measurement: adaptive 510, adaptive-residual
#: 560, tvlqr-analytic 130 floats more than PD, nv = 3); a controller not listed counts as the largest.
CONTROLLER_FLOATS_PER_NV2 = {"pd": 0, "onestep-analytic": 16, "tvlqr-analytic": 16}
CONTROLLER_FLOATS_DEFAULT = 64

_SUFFIX = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}


@dataclass(frozen=True)
class Estimate:
    """What a request needs: ``memory`` [bytes], ``seconds`` [s], and a description of where it comes from."""

    memory: float
    seconds: float
    what: str


def gib(nbytes: float) -> str:
    """``nbytes`` in a human unit: ``3.2 GiB``, ``512 MiB``."""
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if nbytes >= size:
            return f"{nbytes / size:.3g} {unit}"
    return f"{nbytes:.0f} bytes"


def memory_budget() -> float:
    """The memory budget [bytes]: ``PINADAPT_MAX_MEMORY`` or :data:`DEFAULT_MEMORY`."""
    raw = os.environ.get(ENV_MEMORY)
    if raw is None or not raw.strip():
        return float(DEFAULT_MEMORY)
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([KMGT]?)(?:i?B)?\s*", raw, re.IGNORECASE)
    if not m or not float(m.group(1)) > 0:
        raise InvalidParameterError(ENV_MEMORY, raw, "expected a size in bytes > 0, e.g. 8G or 8589934592")
    return float(m.group(1)) * _SUFFIX[m.group(2).upper()]


def time_budget() -> float:
    """The time budget [s]: ``PINADAPT_MAX_SECONDS`` or :data:`DEFAULT_SECONDS`."""
    raw = os.environ.get(ENV_SECONDS)
    if raw is None or not raw.strip():
        return DEFAULT_SECONDS
    try:
        x = float(raw)
    except ValueError:
        x = math.nan
    if not (x > 0 and math.isfinite(x)):
        raise InvalidParameterError(ENV_SECONDS, raw, "expected a number of seconds > 0, e.g. 7200")
    return x


def data_bytes(nv: int) -> float:
    """Memory of one Pinocchio ``Data`` of a model with ``nv`` degrees of freedom [bytes] (a lower estimate)."""
    return DATA_BYTES_PER_NV3 * float(nv) ** 3 + 1e5


def model_estimate(nv: int, source: str = "the model") -> Estimate:
    """What loading a model of ``nv`` degrees of freedom and running it needs (its ``pin.Data`` copies)."""
    mem = DATA_COPIES * data_bytes(nv)
    what = f"{source} has {nv} degrees of freedom: {DATA_COPIES} x pin.Data of {gib(data_bytes(nv))}"
    return Estimate(mem, 0.0, what)


def _floats_per_step(nq: int, nv: int, controller: str) -> int:
    """Floats a run stores per period: state, measurement, reference, torques, error, and the controller's
    per-step matrices (none for ``pd``)."""
    loop = 7 * nq + 10 * nv + 2
    return loop + CONTROLLER_FLOATS_PER_NV2.get(controller, CONTROLLER_FLOATS_DEFAULT) * nv * nv


def run_estimate(
    steps: float, nq: int, nv: int, *, substeps: int = 1, controller: str = "pd", period: float | None = None
) -> Estimate:
    """What a closed-loop run of ``steps`` periods needs.

    Parameters
    ----------
    steps : number of sampling periods (duration / period).
    nq, nv : sizes of the configuration and of the velocity.
    substeps : RK4 substeps of the plant per period.
    controller : its name (controllers other than ``pd`` store their matrices at every step).
    period : the sampling period [s], for the description only.
    """
    steps = float(steps)
    mem = 8.0 * steps * _floats_per_step(nq, nv, controller) + DATA_COPIES * data_bytes(nv)
    per_sub = SUBSTEP_SECONDS + SUBSTEP_SECONDS_PER_DOF * nv
    seconds = steps * (STEP_SECONDS + substeps * per_sub)
    per = f" of {period:g} s" if period else ""
    what = f"{steps:.4g} periods{per} x {substeps} RK4 substep{'s' if substeps != 1 else ''}, {nv} joints, {controller}"
    return Estimate(mem, seconds, what)


def result_bytes(steps: float, nq: int, nv: int, controller: str = "pd") -> int:
    """Size of a run's saved result (``SimulationResult.save``, uncompressed) [bytes]: its per-step arrays."""
    return int(8.0 * (float(steps) + 1) * _floats_per_step(nq, nv, controller)) + 16384


def check(estimate: Estimate, hint: str = "") -> Estimate:
    """Raise :class:`~pinadapt.exceptions.BudgetError` if ``estimate`` is above the memory or the time budget.

    ``hint``: what the user can change instead (``"shorten --duration or lengthen --period"``).
    """
    mem_budget, time_budget_s = memory_budget(), time_budget()
    tail = f"; or {hint}" if hint else ""
    if not estimate.memory <= mem_budget:
        need = _round_up(estimate.memory / 2**30)
        raise BudgetError(
            "memory",
            estimate.memory,
            mem_budget,
            f"{estimate.what} needs about {gib(estimate.memory)} of memory, above the budget of {gib(mem_budget)} "
            f"(raise it with {ENV_MEMORY}={need}G{tail})",
        )
    if not estimate.seconds <= time_budget_s:
        raise BudgetError(
            "time",
            estimate.seconds,
            time_budget_s,
            f"{estimate.what} takes at least {estimate.seconds:.3g} s, above the time budget of {time_budget_s:g} s "
            f"(raise it with {ENV_SECONDS}={_round_up(estimate.seconds)}{tail})",
        )
    return estimate


def check_run(
    steps: float, nq: int, nv: int, *, substeps: int = 1, controller: str = "pd", period: float | None = None, hint=""
) -> Estimate:
    """:func:`run_estimate` then :func:`check`."""
    return check(run_estimate(steps, nq, nv, substeps=substeps, controller=controller, period=period), hint)


def check_model(nv: int, source: str = "the model") -> Estimate:
    """:func:`model_estimate` then :func:`check`."""
    return check(model_estimate(nv, source), "use a model with fewer joints")


def _round_up(x: float) -> str:
    """A round number above ``x`` for the message (``3.2e5`` -> ``4e+05``)."""
    if not math.isfinite(x):
        return "inf"
    if x < 1:
        return "1"
    e = 10 ** math.floor(math.log10(x))
    return f"{math.ceil(x / e) * e:g}"


__all__ = [
    "DEFAULT_MEMORY",
    "DEFAULT_SECONDS",
    "ENV_MEMORY",
    "ENV_SECONDS",
    "Estimate",
    "check",
    "check_model",
    "check_run",
    "data_bytes",
    "memory_budget",
    "model_estimate",
    "run_estimate",
    "time_budget",
]
