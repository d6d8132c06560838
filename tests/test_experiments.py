"""Tests of ``pinadapt.experiments``: the printed values, the cases, the claim rules, the PD explanation, the runner.

The whole command is tested in ``test_cli_paper.py``; here each piece is tested alone, on hand-made rows where the
answer is known, or against an independent computation (the closed loop for the PD prediction, Eq. (23) for the
gains, ``pinadapt.run`` for the cached runner).
"""

from __future__ import annotations

import io
import itertools
import math

import numpy as np
import pytest

from pinadapt import run as run_sim
from pinadapt.controllers.base import one_step_gain
from pinadapt.exceptions import UnknownNameError
from pinadapt.experiments import claims, explain, paper_values, sensitivity, table1
from pinadapt.experiments.runner import (
    ALL_SPECS,
    Case,
    CaseBatch,
    Progress,
    available_specs,
    limit_blas_threads,
    run_case,
    run_cases,
    spec,
)
from pinadapt.metrics import compute_metrics
from pinadapt.runs import SimulationSettings, build

limit_blas_threads(1)  # threaded BLAS on 9x9 matrices only contends (see runner.limit_blas_threads)

#: Table 1 of Lee & Chung (1982), typed again from the scan (independently of paper_values.TABLE1).
PRINTED = {
    ("pd", 0.0): ((0.1858, 0.3234, 0.5214), (3.24, 5.64, 4.55), (1.59, 0.45, 0.49)),
    ("pd", 1.15): ((0.2286, 0.4351, 0.7774), (3.99, 7.59, 6.78), (2.17, 0.24, 1.75)),
    ("pd", 2.3): ((0.2719, 0.5042, 0.9008), (4.75, 8.80, 7.86), (2.49, 1.02, 2.69)),
    ("adaptive", 0.0): (None, (2.51, 1.41, 0.67), None),
    ("adaptive", 1.15): ((0.0460, 0.2818, 0.1076), (0.80, 4.92, 0.94), (0.12, 4.64, 0.31)),
    ("adaptive", 2.3): ((0.0771, 0.3988, 0.0663), (1.35, 6.96, 0.58), (0.75, 6.32, 0.07)),
}

#: mm = deg x pi/180 x (1, 1, 0.5) m x 1000 holds for the printed values to their last printed digit (0.005 mm +
#: the rounding of the degrees, 0.00005 deg x 17.5 mm/deg < 0.001 mm).
MM_TOL = 0.0051


# ---------------------------------------------------------------------------------------------------- printed values
def test_paper_values_are_the_printed_table():
    assert set(paper_values.TABLE1) == set(PRINTED)
    for key, (deg, mm, final) in PRINTED.items():
        got = paper_values.TABLE1[key]
        assert got["max_error_deg"] == deg and got["max_error_mm"] == mm and got["final_error_mm"] == final, key


def test_printed_mm_follow_from_the_degrees_with_radii_1_1_half():
    r = np.array([1.0, 1.0, 0.5])
    for key, (deg, mm, _) in PRINTED.items():
        if deg is None:
            continue
        np.testing.assert_allclose(np.radians(deg) * r * 1e3, mm, atol=MM_TOL, err_msg=str(key))


def test_paper_rows_shape():
    rows = paper_values.paper_rows()
    assert len(rows) == 6
    for r in rows:
        assert tuple(r) == table1.ROW_KEYS
        for k in ("max_error_deg", "max_error_mm", "final_error_mm"):
            assert r[k] is None or len(r[k]) == 3
    noload = next(r for r in rows if r["controller"] == "adaptive" and r["payload_kg"] == 0.0)
    assert noload["max_error_deg"] is None and noload["final_error_mm"] is None
    assert noload["max_error_mm"] == [2.51, 1.41, 0.67]


def test_paper_value_maps_both_readings_to_the_paper_adaptive_row():
    assert paper_values.paper_value("adaptive-si", 2.3, "max_error_deg") == [0.0771, 0.3988, 0.0663]
    assert paper_values.paper_value("adaptive-deg", 1.15, "final_error_mm") == [0.12, 4.64, 0.31]
    assert paper_values.paper_value("adaptive-residual", 2.3, "max_error_deg") is None
    assert paper_values.paper_value("tvlqr-analytic", 2.3, "max_error_deg") is None


# ---------------------------------------------------------------------------------------------------- specs and cases
def test_specs_are_unique_and_registered_ones_are_available():
    keys = [s.key for s in ALL_SPECS]
    assert len(keys) == len(set(keys))
    from pinadapt.controllers import CONTROLLERS

    assert [s.key for s in available_specs()] == [s.key for s in ALL_SPECS if s.controller in CONTROLLERS]
    assert spec("adaptive-deg").units == "deg" and spec("pd").units is None
    assert spec("adaptive-residual").origin == "ours" and spec("adaptive-si").origin == "paper"
    with pytest.raises(UnknownNameError, match="valid choices"):
        available_specs(["pd", "nope"])


def test_table1_cases_cover_every_controller_and_load():
    specs = available_specs(["pd", "adaptive-si"])
    cs = table1.cases(specs)
    assert [(c.spec.key, c.payload) for c in cs] == list(itertools.product(["pd", "adaptive-si"], (0.0, 1.15, 2.3)))
    assert all(c.keep and c.inertia_scale == "default" and c.period == 1e-3 for c in cs)


def test_sign_patterns_are_the_eight_distinct_ones():
    assert len(set(sensitivity.SIGN_PATTERNS)) == 8
    for sc in sensitivity.SIGN_PATTERNS:
        assert all(math.isclose(abs(s - 1.0), 0.1) for s in sc)
    assert {sensitivity.sign_label(sc) for sc in sensitivity.SIGN_PATTERNS} == {
        "".join(p) for p in itertools.product("+-", repeat=3)
    }


def test_sensitivity_cases_full_and_quick():
    swept = available_specs(["pd", "adaptive-si", "adaptive-deg"])
    paper = [s for s in swept if s.controller == "adaptive"]
    full = sensitivity.cases(swept, paper)
    count = {e: sum(c.experiment == e for c in full) for e in {c.experiment for c in full}}
    assert count["period_sign"] == 3 * 4 * 8
    assert count["payload_place"] == 3 * len(sensitivity.PAYLOAD_PLACES)
    assert count["pd_sign_noload"] == 8
    assert count["roundoff"] == 2 * 3 * sensitivity.ROUNDOFF_REPLICAS
    # Q, R, P0 one at a time share the paper's point once, plus (10 Q, 10 R): 5 + 5 + 5 - 2 + 1 per reading.
    assert count["tuning"] == 2 * 14
    assert all(c.payload == 2.3 for c in full if c.experiment != "pd_sign_noload" and c.experiment != "roundoff")
    quick = sensitivity.cases(swept, paper, quick=True)
    assert len(quick) < len(full) / 4


# ---------------------------------------------------------------------------------------------------- claims
def _row(variant, payload, deg, *, controller=None, diverged=False, vel=None, torque=(10.0, 10.0, 10.0)):
    deg = list(deg)
    mm = (np.radians(deg) * np.array([1.0, 1.0, 0.5]) * 1e3).tolist()
    return {
        "variant": variant,
        "controller": controller or ("adaptive" if variant.startswith("adaptive-") else variant),
        "payload_kg": payload,
        "max_error_deg": deg,
        "max_error_mm": mm,
        "final_error_mm": mm,
        "max_velocity_error_deg_s": list(vel or [0.5, 0.5, 0.5]),
        "worst_case_mm": math.sqrt(mm[0] ** 2 + (mm[1] + mm[2]) ** 2),
        "peak_torque_nm": list(torque),
        "diverged": diverged,
        "reason": "",
    }


def test_combine_rule():
    R, P, N = claims.REPRODUCED, claims.PARTLY, claims.NOT_REPRODUCED
    assert claims.combine([R, R]) == R
    assert claims.combine([N, N]) == N
    assert claims.combine([R, N]) == P and claims.combine([P, P]) == P


def test_better_than_pd_per_reading():
    rows = []
    for p in (0.0, 1.15, 2.3):
        rows += [
            _row("pd", p, [0.2, 0.3, 0.5]),
            _row("adaptive-si", p, [0.1, 0.1, 0.1] if p < 2.0 else [1.0, 1.0, 1.0]),  # worse at the max load
            _row("adaptive-deg", p, [0.01, 0.01, 0.01]),
        ]
    c = claims.claim_better_than_pd(rows)
    assert c["per_reading"] == {"adaptive-si": claims.PARTLY, "adaptive-deg": claims.REPRODUCED}
    assert c["verdict"] == claims.PARTLY
    # better worst case but one joint worse: partly
    rows2 = [_row("pd", p, [0.2, 0.3, 0.5]) for p in (0.0, 2.3)] + [
        _row("adaptive-si", p, [0.3, 0.01, 0.01]) for p in (0.0, 2.3)
    ]
    assert claims.claim_better_than_pd(rows2)["per_reading"]["adaptive-si"] == claims.PARTLY


def test_under_one_degree_uses_position_and_velocity():
    rows = [
        _row("adaptive-si", 2.3, [0.5, 0.5, 0.5], vel=[0.5, 0.5, 0.5]),
        _row("adaptive-deg", 2.3, [0.5, 0.5, 0.5], vel=[5.0, 0.5, 0.5]),
    ]
    c = claims.claim_under_one_degree(rows)
    assert c["per_reading"] == {"adaptive-si": claims.REPRODUCED, "adaptive-deg": claims.PARTLY}
    rows[0]["diverged"] = True
    assert claims.claim_under_one_degree(rows)["per_reading"]["adaptive-si"] == claims.NOT_REPRODUCED


def test_replicas_make_the_claims_use_the_worst_run():
    rows = [_row("adaptive-deg", 2.3, [0.5, 0.5, 0.5])]
    reps = [_row("adaptive-deg", 2.3, [0.1, 2.0, 0.1]), _row("adaptive-deg", 2.3, [0.7, 0.1, 0.1])]
    worst = claims.with_replicas(rows, reps)[0]
    assert worst["max_error_deg"] == [0.7, 2.0, 0.5]
    assert worst["replicas"] == 3
    assert worst["worst_case_mm"] == max(r["worst_case_mm"] for r in rows + reps)
    assert claims.claim_under_one_degree([worst])["per_reading"]["adaptive-deg"] == claims.PARTLY


def test_linearization_claim_threshold():
    ok = {"ratio": [0.01, 0.02, 0.05]}
    assert claims.claim_linearization(ok)["verdict"] == claims.REPRODUCED
    assert claims.claim_linearization({"ratio": [0.01, 0.5, 0.05]})["verdict"] == claims.PARTLY
    assert claims.claim_linearization({"ratio": [1.0, 0.5, 0.2]})["verdict"] == claims.NOT_REPRODUCED
    assert claims.claim_linearization(None)["verdict"] == claims.NOT_REPRODUCED


def test_joint_two_claim():
    rows = [
        _row("pd", 0.0, [0.1, 0.1, 0.1], torque=(10, 10, 10)),
        _row("pd", 2.3, [0.1, 0.5, 0.1], torque=(11, 30, 12)),  # joint 2: most torque increase and largest error
    ]
    assert claims.claim_joint_two(rows)["verdict"] == claims.REPRODUCED
    rows[1]["max_error_mm"] = [9.0, 1.0, 1.0]
    assert claims.claim_joint_two(rows)["verdict"] == claims.PARTLY


def test_magnitudes_claim_factor_two():
    rows = [_row("pd", p, np.array(PRINTED[("pd", p)][0]) * 1.5) for p in (0.0, 1.15, 2.3)]
    for r, p in zip(rows, (0.0, 1.15, 2.3), strict=True):
        r["final_error_mm"] = (np.array(PRINTED[("pd", p)][2]) * 0.6).tolist()
    assert claims.claim_magnitudes(rows)["verdict"] == claims.REPRODUCED
    rows[0]["max_error_deg"] = [10.0, 10.0, 10.0]
    assert claims.claim_magnitudes(rows)["verdict"] == claims.PARTLY


def test_sensitivity_summary_and_claim_on_hand_made_rows():
    def tune(variant, Q, R, P0, wc, tag=""):
        return {
            "experiment": "tuning", "variant": variant, "controller": "adaptive", "payload_kg": 2.3,
            "Q": Q, "R": R, "P0": P0, "tag": tag, "worst_case_mm": wc, "diverged": False,
            "max_error_deg": [wc, wc, wc],
        }  # fmt: skip

    q, r, p = paper_values.Q_DIAG, paper_values.R_DIAG, paper_values.P0_DIAG
    table = [
        tune("adaptive-si", q, r, p, 1.0, "Q: base"),
        tune("adaptive-si", 10 * q, r, p, 5.0, "Q"),
        tune("adaptive-si", q, 10 * r, p, 1.5, "R"),
        tune("adaptive-si", q, r, 10 * p, 1.1, "P0"),
        tune("adaptive-si", 10 * q, 10 * r, p, 1.0, "QR_x10: ..."),
    ]
    summary = sensitivity.tuning_summary(table)
    by = {s["parameter"]: s for s in summary}
    assert by["Q"]["ratio_max_min"] == pytest.approx(5.0) and by["Q"]["sensitive"]
    assert by["R"]["ratio_max_min"] == pytest.approx(1.5) and not by["R"]["sensitive"]
    assert by["QR_x10"]["relative_difference"] == 0.0
    assert "same run" in sensitivity.qr_sentence(by["QR_x10"])
    c = claims.claim_sensitive(summary, sensitivity.SENSITIVE_RATIO)
    assert c["verdict"] == claims.PARTLY
    # round-off replicas that spread by 10x make a 5x sweep ratio not count
    table += [
        {**tune("adaptive-si", q, r, p, wc), "experiment": "roundoff", "saturated_steps": 0} for wc in (1.0, 10.0)
    ]
    by = {s["parameter"]: s for s in sensitivity.tuning_summary(table)}
    assert by["Q"]["noise_ratio"] == pytest.approx(10.0) and not by["Q"]["sensitive"]


# ---------------------------------------------------------------------------------------------------- explain
#: The PD prediction is a linearization of the closed loop: within this fraction of the closed loop's max error.
PD_PREDICTION_RTOL = 0.25


@pytest.fixture(scope="module")
def full_load_setup():
    return build(SimulationSettings(payload=2.3))


def test_pd_prediction_is_zero_for_a_perfect_model(full_load_setup):
    s = full_load_setup
    e, d = explain.pd_error_prediction(s.true_robot, s.true_robot, s.reference)
    assert e.shape == (s.reference.steps + 1, 3)
    assert np.max(np.abs(d)) < 1e-9 and np.max(np.abs(e)) < 1e-12


def test_pd_prediction_matches_the_closed_loop(full_load_setup):
    s = full_load_setup
    e, _ = explain.pd_error_prediction(s.true_robot, s.nominal, s.reference, paper_values.KP, paper_values.KV)
    measured = np.radians(compute_metrics(run_sim(controller="pd", payload=2.3)).max_error_deg)
    np.testing.assert_allclose(np.abs(e).max(axis=0), measured, rtol=PD_PREDICTION_RTOL)


def test_one_step_gains_only_rescale_R(full_load_setup):
    s = full_load_setup
    q = s.reference.q[s.reference.steps // 2]
    g = explain.one_step_gains(s.true_robot, q, 1e-3)
    A, B = s.true_robot.linearize_discrete(q, np.zeros(3), s.true_robot.rnea(q, np.zeros(3), np.zeros(3)), 1e-3)
    S2 = (180 / math.pi) ** 2
    for units, Rk in (("si", 1e-6), ("deg", 1e-6 / S2)):  # K_SI = (R / S^2 + B'QB)^-1 B'QA
        K = one_step_gain(A, B, 0.1 * np.eye(6), Rk * np.eye(3))
        np.testing.assert_allclose(g[units]["position_gain"], np.diag(K[:, :3]), rtol=1e-8)
        np.testing.assert_allclose(g[units]["velocity_gain"], np.diag(K[:, 3:]), rtol=1e-8)


def test_pd_explanation_equivalent_payload_is_linear():
    s0, s1 = build(SimulationSettings(payload=0.0)), build(SimulationSettings(payload=2.3))
    ex = explain.pd_explanation({0.0: s0, 2.3: s1}, {0.0: [1.0, 1.0, 1.0], 2.3: [3.0, 5.0, 1.5]},
                                {0.0: [0.5, 0.5, 0.5], 2.3: [1.5, 0.9, 1.0]})  # fmt: skip
    g = ex["growth"]
    assert g["ours_deg"] == [2.0, 4.0, 0.5]
    np.testing.assert_allclose(g["equivalent_payload_kg"], [2.3 * 1.0 / 2.0, 2.3 * 0.4 / 4.0, 2.3 * 0.5 / 0.5])


# ---------------------------------------------------------------------------------------------------- runner
def test_cached_runner_gives_the_same_run_as_pinadapt_run():
    """Sharing a plant between cases must not change a run: bitwise the same metrics as a fresh ``run``."""
    cases = [Case(spec("pd"), 2.3), Case(spec("adaptive-deg"), 2.3), Case(spec("pd"), 2.3)]
    out = run_cases(cases)
    for cr, c in zip(out, cases, strict=True):
        fresh = compute_metrics(run_sim(c.settings()))
        assert cr.metrics["max_error_deg"] == fresh.max_error_deg
        assert cr.metrics["peak_torque_nm"] == fresh.peak_torque_nm
        assert cr.result is None  # keep=False
    for key in ("max_error_deg", "final_error_mm", "rms_error_deg", "peak_torque_nm", "saturated_steps"):
        assert out[0].metrics[key] == out[2].metrics[key]  # the second PD run on the reused plant


def test_run_case_keeps_the_result_and_settings():
    cr = run_case(Case(spec("adaptive-si"), 0.0, extra=(("P0", 150.0),), keep=True))
    assert cr.result is not None and cr.settings["P0"] == 150.0 and cr.settings["units"] == "si"
    assert cr.settings["inertia_scale"] == pytest.approx([1.1, 0.9, 1.1])
    assert len(cr.metrics["max_velocity_error_deg_s"]) == 3


def test_run_cases_in_two_processes_gives_the_same_metrics():
    cases = [Case(spec("pd"), 0.0, period=10e-3), Case(spec("pd"), 2.3, period=10e-3)]
    a, b = run_cases(cases, jobs=1), run_cases(cases, jobs=2)
    assert [x.metrics["max_error_deg"] for x in a] == [x.metrics["max_error_deg"] for x in b]


def test_progress_lines_without_a_terminal():
    buf = io.StringIO()
    p = Progress(2, stream=buf)
    p.step("one")
    p.step("two")
    lines = buf.getvalue().splitlines()
    assert len(lines) == 2 and lines[0].startswith("[   1/2]") and lines[1].endswith("two")
    quiet = io.StringIO()
    Progress(1, enabled=False, stream=quiet).step("x")
    assert quiet.getvalue() == ""


def test_limit_blas_threads_finds_openblas():
    import scipy.linalg  # noqa: F401 - loads scipy's OpenBLAS

    libs = limit_blas_threads(1)
    assert isinstance(libs, list)
    with open("/proc/self/maps") as fh:
        if "openblas" in fh.read().lower():
            assert libs


def test_claims_without_their_runs_are_not_evaluated():
    assert claims._fraction_verdict(0, 0) == claims.NOT_EVALUATED
    only_pd = [_row("pd", p, [0.1, 0.1, 0.1]) for p in (0.0, 1.15, 2.3)]
    assert claims.claim_better_than_pd(only_pd)["verdict"] == claims.NOT_EVALUATED
    assert claims.claim_under_one_degree(only_pd)["verdict"] == claims.NOT_EVALUATED
    assert claims.claim_sensitive([], 2.0)["verdict"] == claims.NOT_EVALUATED
    assert claims.claim_stable([])["verdict"] == claims.NOT_EVALUATED
    assert claims.claim_grows_with_load([_row("tvlqr-analytic", 0.0, [1, 1, 1])])["verdict"] == claims.NOT_EVALUATED


def test_table1_rows_take_the_spread_of_their_round_off_replicas():
    """A row whose replicas move a joint's max error by more than 1% is rounding-sensitive and is written with the
    range; one whose replicas agree (here to 0.5%) stays one number; rows without replicas get nothing."""

    def rep(variant, e, diverged=False):
        return {"variant": variant, "payload_kg": 2.3, "period_s": 1e-3, "max_error_deg": e,
                "max_error_mm": [x * 17.45 for x in e], "final_error_mm": [0.1, 0.2, 0.3],
                "worst_case_mm": sum(e), "diverged": diverged}  # fmt: skip

    rows = [
        {**rep("adaptive-deg", [0.0084, 0.0213, 0.03]), "saturated_steps": 1},
        {**rep("adaptive-si", [10.0, 40.0, 13.0]), "saturated_steps": 0},
        {**rep("pd", [2.0, 1.4, 24.0]), "saturated_steps": 0},
    ]
    reps = [rep("adaptive-deg", e) for e in ([0.0084, 0.0213, 0.03], [0.0166, 0.0445, 0.0315], [0.0077, 0.03, 0.03])]
    reps += [rep("adaptive-si", e) for e in ([10.0, 40.0, 13.0], [10.05, 40.1, 13.0])]
    table1.add_replica_spreads({"rows": rows}, reps)
    deg, si, pd = rows
    assert deg["replica_spread"]["sensitive"] and deg["replica_spread"]["count"] == 3
    assert deg["replica_spread"]["max_error_deg_min"] == [0.0077, 0.0213, 0.03]
    assert deg["replica_spread"]["max_error_deg_max"] == [0.0166, 0.0445, 0.0315]
    assert table1.spread_text(deg, 1) == " (0.0213-0.0445 over 3 replicas)"
    assert not si["replica_spread"]["sensitive"] and table1.spread_text(si) == ""
    assert "replica_spread" not in pd and table1.spread_text(pd) == ""
    reps.append(rep("adaptive-si", [10.0, 40.0, 13.0], diverged=True))  # a replica that diverges: sensitive
    table1.add_replica_spreads({"rows": rows}, reps)
    assert si["replica_spread"]["sensitive"] and ", 1 diverged" in table1.spread_text(si)


def test_equal_cases_run_once_and_get_what_their_own_run_gives():
    """A case equal to an earlier one (the controller's defaults named, 'default' inertia factors spelled out) is not
    simulated again; its metrics and recorded settings are those of its own run, bit for bit (timings aside)."""
    from pinadapt.experiments.runner import WorkerPool, run_key

    base = Case(spec("adaptive-si"), 2.3, period=10e-3)
    same = Case(spec("adaptive-si"), 2.3, period=10e-3, inertia_scale=(1.1, 0.9, 1.1), extra=(("P0", 1500.0),),
                experiment="roundoff", tag="P0 +0 ulp")  # fmt: skip
    other = Case(spec("adaptive-si"), 2.3, period=10e-3, extra=(("P0", 1500.0000000000002),))
    assert run_key(base) == run_key(same) != run_key(other)
    bar = Progress(3, stream=io.StringIO())
    with WorkerPool(1) as pool:
        batch = CaseBatch(pool, [base, same, other], bar)
        first = batch.results(1)
        assert len(batch.runs) == 1 and bar.done == 2  # the equal case counted with its run
        out = batch.results()
    assert len(batch.runs) == 2 and out[0] is first[0] and out[1].case is same and out[1].result is None

    def untimed(m):
        return {k: v for k, v in m.items() if k not in ("wall_time_s", "step_time_us")}

    alone = run_case(same)
    assert repr(untimed(out[1].metrics)) == repr(untimed(alone.metrics))
    assert out[1].settings == alone.settings and out[0].settings != alone.settings  # its own options recorded


def test_figure_weights_put_the_many_panel_figures_first():
    """The paper's figures are submitted heaviest first: the ten-panel identified A, B before a run's six panels,
    those before one panel (the weights are panel counts, a log axis as three)."""
    import functools

    from pinadapt import plots
    from pinadapt.experiments.reproduce import _figure_weight

    P = functools.partial
    weights = [
        _figure_weight(P(plots.plot_identified, None)),
        _figure_weight(P(plots.plot_torque_joint, [None] * 6, 0)),
        _figure_weight(P(plots.plot_errors, [None] * 3)),
        _figure_weight(P(plots.plot_linearization, None, None, None)),
    ]
    assert weights == [10, 6, 3, 1]
