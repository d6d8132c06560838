"""Tests of ``pinadapt paper`` (a ``--quick`` run, made once) and ``pinadapt plot run.npz``.

The quick run has every Table 1 case and every figure, and fewer sensitivity cases. The checks: the files and
their schema, the printed values in the ``paper`` block, valid PNGs, the report's links, and verdicts that follow
from the numbers written (recomputed here from the JSON files).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import re

import numpy as np
import pytest
from PIL import Image

from pinadapt.cli import main
from pinadapt.experiments import claims, sensitivity, table1
from pinadapt.experiments.runner import available_specs

#: The paper's Table 1 as printed (Lee & Chung 1982): (controller, payload) -> (deg, mm, final mm).
PRINTED = {
    ("pd", 0.0): ([0.1858, 0.3234, 0.5214], [3.24, 5.64, 4.55], [1.59, 0.45, 0.49]),
    ("pd", 1.15): ([0.2286, 0.4351, 0.7774], [3.99, 7.59, 6.78], [2.17, 0.24, 1.75]),
    ("pd", 2.3): ([0.2719, 0.5042, 0.9008], [4.75, 8.80, 7.86], [2.49, 1.02, 2.69]),
    ("adaptive", 0.0): (None, [2.51, 1.41, 0.67], None),
    ("adaptive", 1.15): ([0.0460, 0.2818, 0.1076], [0.80, 4.92, 0.94], [0.12, 4.64, 0.31]),
    ("adaptive", 2.3): ([0.0771, 0.3988, 0.0663], [1.35, 6.96, 0.58], [0.75, 6.32, 0.07]),
}
PER_JOINT = ("max_error_deg", "max_error_mm", "final_error_mm", "peak_torque_nm")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def paper_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    err, std = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
        code = main(["paper", "--out", str(out), "--quick"])
    return out, code, err.getvalue(), std.getvalue()


def _json(path):
    return json.loads(path.read_text())


def test_exit_status_files_and_progress(paper_out):
    out, code, err, std = paper_out
    assert code == 0
    for name in ("table1.md", "table1_summary.md", "table1.csv", "table1.json", "sensitivity.md",
                 "sensitivity.csv", "sensitivity.json", "claims.json", "report.md"):  # fmt: skip
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    names = {p.name for p in (out / "figures").glob("*.png")}
    for n in ("fig03_linearization_joint1.png", "fig05_linearization_joint3.png", "fig06_errors_pd_a.png",
              "fig11_errors_adaptive-si_c.png", "fig12_torque_joint1.png", "fig14_torque_joint3.png",
              "identified_adaptive-si.png", "trace_P.png"):  # fmt: skip
        assert n in names, n
    progress = [ln for ln in err.splitlines() if re.match(r"\[\s*\d+/\d+\]", ln)]
    assert len(progress) > 20 and "table1" in progress[0]
    assert "wrote" in std and "reproduced" in std
    assert not list(out.rglob(".*.tmp"))  # atomic writes leave no temporaries


def test_summary_table_has_every_controller_and_the_paper(paper_out):
    md = (paper_out[0] / "table1_summary.md").read_text()
    t1 = _json(paper_out[0] / "table1.json")
    assert "| **paper, PD** | 0.1858 0.3234 0.5214 | 0.2286 0.4351 0.7774 | 0.2719 0.5042 0.9008 |" in md
    for r in t1["rows"]:
        assert f"| {r['variant']}" in md
        assert " ".join(f"{x:.4f}" for x in r["max_error_deg"]) in md


def test_table1_json_schema(paper_out):
    t1 = _json(paper_out[0] / "table1.json")
    assert set(t1) >= {"rows", "paper", "settings"}
    specs = available_specs()
    assert len(t1["rows"]) == 3 * len(specs)
    assert {(r["variant"], r["payload_kg"]) for r in t1["rows"]} == {(s.key, p) for s in specs for p in (0, 1.15, 2.3)}
    for r in t1["rows"]:
        for k in table1.ROW_KEYS:
            assert k in r, k
        for k in PER_JOINT:
            assert len(r[k]) == 3 and all(isinstance(x, float) for x in r[k])
            assert r["diverged"] or all(math.isfinite(x) for x in r[k])
        assert r["period_s"] == 1e-3 and isinstance(r["saturated_steps"], int) and isinstance(r["diverged"], bool)
        if r["controller"] == "adaptive":
            assert r["units"] in ("si", "deg")
        if r["controller"] == "pd":
            assert r["units"] is None
    s = t1["settings"]
    assert s["inertia_scale"] == pytest.approx([1.1, 0.9, 1.1]) and s["payloads_kg"] == [0.0, 1.15, 2.3]
    assert s["effort_limits_nm"] == pytest.approx([97.6, 186.4, 89.4]) and s["quick"] is True
    assert set(s["controllers"]) == {sp.key for sp in specs}


def test_paper_block_is_the_printed_table(paper_out):
    t1 = _json(paper_out[0] / "table1.json")
    assert len(t1["paper"]) == len(PRINTED)
    for r in t1["paper"]:
        assert list(r) == list(table1.ROW_KEYS)
        deg, mm, final = PRINTED[(r["controller"], r["payload_kg"])]
        assert (r["max_error_deg"], r["max_error_mm"], r["final_error_mm"]) == (deg, mm, final)
        assert r["peak_torque_nm"] is None and r["period_s"] is None
    assert "Lee" in t1["paper_source"]["citation"]


def test_table1_csv_and_md(paper_out):
    out = paper_out[0]
    t1 = _json(out / "table1.json")
    rows = list(csv.DictReader((out / "table1.csv").open()))
    assert len(rows) == 3 * len(t1["rows"])
    pd_full = [r for r in rows if r["variant"] == "pd" and r["payload_kg"] == "2.3"]
    assert [float(r["paper_max_error_deg"]) for r in pd_full] == PRINTED[("pd", 2.3)][0]
    j2 = next(r for r in t1["rows"] if r["variant"] == "pd" and r["payload_kg"] == 2.3)["max_error_deg"][1]
    assert float(pd_full[1]["max_error_deg"]) == pytest.approx(j2, rel=1e-5)
    md = (out / "table1.md").read_text()
    assert "0.9008" in md and "2.51" in md and "Notes on the printed table" in md


def test_verdicts_follow_from_the_numbers_written(paper_out):
    out = paper_out[0]
    t1, sens, cl = _json(out / "table1.json"), _json(out / "sensitivity.json"), _json(out / "claims.json")
    lin = next(c for c in cl["claims"] if c["id"] == "linearization_valid")
    again = claims.evaluate(t1["rows"], sens, {"ratio": lin["ratio"]}, sensitivity.SENSITIVE_RATIO)
    assert [c["verdict"] for c in again] == [c["verdict"] for c in cl["claims"]]
    assert all(c["verdict"] in claims.VERDICTS and c["evidence"] for c in cl["claims"])
    ids = {c["id"] for c in cl["claims"]}
    assert {"better_than_pd", "under_one_degree", "linearization_valid", "sensitive_QRP0"} <= ids


def test_sensitivity_json(paper_out):
    sens = _json(paper_out[0] / "sensitivity.json")
    exps = {r["experiment"] for r in sens["rows"]}
    assert exps == {"period_sign", "payload_place", "pd_sign_noload", "roundoff", "tuning"}
    assert {r["period_s"] for r in sens["rows"] if r["experiment"] == "period_sign"} == set(sensitivity.QUICK_PERIODS_S)
    tuned = {(s["variant"], s["parameter"]) for s in sens["tuning_summary"]}
    assert ("adaptive-si", "Q") in tuned and ("adaptive-deg", "P0") in tuned


def test_report_links_every_figure_and_every_claim(paper_out):
    out = paper_out[0]
    text = (out / "report.md").read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(links) >= 15
    for link in links:
        data = (out / link).read_bytes()
        assert data[:8] == PNG_MAGIC, link
    with Image.open(out / links[0]) as im:
        im.verify()
    for c in _json(out / "claims.json")["claims"]:
        assert c["claim"] in text
    for heading in ("## Verdicts", "## Settings and the choices the paper leaves open", "## Table 1",
                    "## Why our magnitudes differ", "## Sensitivity", "## Figures"):  # fmt: skip
        assert heading in text
    # the CPU accounting of the runs and the figures (what scripts/paper_floor.py reads), no figure asserted
    times = dict(re.findall(r"(runs CPU \(sum over the workers\)|figures CPU \(sum over the workers\)|cpu of every "
                            r"process) (\d+\.\d)", text))  # fmt: skip
    assert len(times) == 3 and all(float(v) >= 0 for v in times.values())


def test_paper_refuses_bad_arguments(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["paper", "--out", str(f / "sub"), "--quick"]) == 2
    assert main(["paper", "--out", str(tmp_path / "o"), "--jobs", "0"]) == 2
    assert "error" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


# ---------------------------------------------------------------------------------------------------- pinadapt plot
def test_plot_a_saved_adaptive_run(tmp_path, capsys):
    npz = tmp_path / "run.npz"
    args = ["--controller", "adaptive", "--units", "deg", "--payload", "2.3", "--motion-duration", "0.2"]
    assert main(["simulate", *args, "--qf", "10", "35", "55", "--save", str(npz)]) == 0
    capsys.readouterr()
    assert main(["plot", str(npz), "--out", str(tmp_path / "figs")]) == 0
    printed = capsys.readouterr().out.split()
    names = sorted(p.rsplit("/", 1)[-1] for p in printed)
    assert names == ["run_errors.png", "run_identified.png", "run_torques.png", "run_trace_P.png"]
    for p in printed:
        with open(p, "rb") as fh:
            assert fh.read(8) == PNG_MAGIC


def test_plot_a_pd_run_has_no_adaptive_figures(tmp_path, capsys):
    npz = tmp_path / "pd.npz"
    assert main(["simulate", "--motion-duration", "0.2", "--qf", "10", "35", "55", "--save", str(npz)]) == 0
    capsys.readouterr()
    assert main(["plot", str(npz), "--prefix", "p"]) == 0
    assert sorted(p.name for p in tmp_path.glob("*.png")) == ["p_errors.png", "p_torques.png"]


def test_plot_refuses_what_is_not_a_run(tmp_path, capsys):
    assert main(["plot", str(tmp_path / "missing.npz")]) == 2
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    assert main(["plot", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("error") == 2 and "Traceback" not in err
    assert not list(tmp_path.glob("*.png"))


def test_limits_are_drawn_from_the_rebuilt_run(tmp_path, capsys):
    """The torque figure's dashed lines are the plant's limits, rebuilt from the saved settings."""
    from pinadapt.experiments import identified
    from pinadapt.result import SimulationResult
    from pinadapt.runs import build

    npz = tmp_path / "r.npz"
    assert main(["simulate", "--motion-duration", "0.2", "--qf", "10", "35", "55", "--save", str(npz)]) == 0
    setup = build(identified.settings_of(SimulationResult.load(npz)))
    np.testing.assert_allclose(setup.plant.torque_limit, [97.6, 186.4, 89.4])
    assert setup.reference.steps == 200


def test_a_subset_of_controllers_leaves_the_other_claims_not_evaluated(tmp_path, capsys):
    out = tmp_path / "pd"
    # --jobs 1: the runs and figures in this process (the module's quick run uses one worker per core)
    assert main(["paper", "--out", str(out), "--quick", "--no-progress", "--controllers", "pd", "--jobs", "1"]) == 0
    captured = capsys.readouterr()
    assert "not registered" not in captured.err
    t1 = _json(out / "table1.json")
    assert [(r["variant"], r["payload_kg"]) for r in t1["rows"]] == [("pd", 0.0), ("pd", 1.15), ("pd", 2.3)]
    verdicts = {c["id"]: c["verdict"] for c in _json(out / "claims.json")["claims"]}
    assert verdicts["better_than_pd"] == claims.NOT_EVALUATED and verdicts["stable"] == claims.NOT_EVALUATED
    assert verdicts["linearization_valid"] in claims.VERDICTS
    assert main(["paper", "--out", str(out), "--controllers", "nope"]) == 2
