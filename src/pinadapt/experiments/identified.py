"""Identified vs analytic perturbation model of an adaptive run, from the run alone (for figures and the report).

A run made by :func:`pinadapt.runs.run` may already hold the comparison in its diagnostics (``A_true``,
``compare_k``, ...; :func:`pinadapt.analysis.add_comparison`); otherwise the true and nominal models are rebuilt
from the run's settings and :func:`pinadapt.analysis.compare_identified` computes it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..result import SimulationResult
from ..runs import SimulationSettings, build


def settings_of(result: SimulationResult) -> SimulationSettings:
    """The :class:`SimulationSettings` a run was made with, from its JSON settings
    (:meth:`SimulationSettings.from_record`: unknown keys ignored, a trajectory file checked against its recorded
    sha256 when built), with the cheapest controller: only the models and the reference are needed."""
    s = SimulationSettings.from_record(result.settings)
    return dataclasses.replace(s, controller="pd", options={}, check_feasible=False)


def comparison(result: SimulationResult, setup=None) -> dict[str, np.ndarray] | None:
    """Identified (``A_hat``, ``B_hat``) and analytic (``A_ref``, ``B_ref``: the true model's, and ``A_nom``,
    ``B_nom``: the nominal's) A(k), B(k) at the compared steps, with ``t``, the relative errors of
    :func:`pinadapt.analysis.compare_identified`; None for a run that identifies nothing.

    Parameters
    ----------
    setup : the :class:`pinadapt.runs.Setup` of the run (default: rebuilt from its settings).
    """
    from .. import analysis

    d = result.diagnostics
    if "A_hat" not in d or "B_hat" not in d:
        return None
    if "A_true" in d and "compare_k" in d:
        k = np.asarray(d["compare_k"], dtype=int)
        cmp = {key: np.asarray(v) for key, v in d.items() if key not in ("A_hat", "B_hat")}
        cmp["t"], cmp["A_hat"], cmp["B_hat"] = np.asarray(d["compare_t"]), d["A_hat"][k], d["B_hat"][k]
    else:
        if setup is None:
            setup = build(settings_of(result))
        cmp = analysis.compare_identified(result, setup.true_robot, setup.nominal, setup.reference)
    cmp["A_ref"], cmp["B_ref"] = cmp["A_true"], cmp["B_true"]
    return cmp


def summary(cmp: dict[str, np.ndarray]) -> dict[str, float]:
    """Medians over the run of the relative errors (identified vs true, and the nominal model's own error)."""
    out: dict[str, float] = {}
    for key in ("A_dyn_rel_err_true", "A_rel_err_true", "B_rel_err_true", "B_rel_err_nom_vs_true",
                "A_rel_err_nom_vs_true"):  # fmt: skip
        if key in cmp:
            x = np.asarray(cmp[key], float)
            x = x[np.isfinite(x)]
            out[key] = float(np.median(x)) if x.size else float("nan")
    return out
