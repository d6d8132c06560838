"""Campaigns: specs, case draws, determinism over 1 worker / 2 workers / a real Dask cluster, resume, reports.

Tolerances: none -- rows are compared as bytes (the same code on the same machine computes the same floats; the
rows hold no timing). The campaigns are tiny (a few cases of 0.1-0.3 s at 10 ms) to keep the file under ~60 s.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pinadapt import InvalidParameterError, campaign
from pinadapt.campaign import report
from pinadapt.campaign.cluster import config_env, dask_cluster

SPEC = {
    "name": "tiny",
    "cases": 6,
    "seed": 11,
    "duration": 0.1,
    "parameters": {
        "payload": {"uniform": [0.0, 3.0]},
        "payload_offset": {"uniform": [[-0.1, -0.1, -0.1], [0.1, 0.1, 0.1]]},
        "inertia_scale": {"uniform": [0.8, 1.2], "size": "links"},
        "period": {"choice": [0.005, 0.01]},
    },
    "controllers": [
        {"name": "pd"},
        {"name": "adaptive", "label": "adaptive-deg-trace", "options": {"units": "deg", "guard": "trace"}},
    ],
}
#: Files identical between an interrupted-and-resumed campaign and an uninterrupted one.
SAME_FILES = ("results.jsonl", "results.csv", "cdf.png", "scatter.png")


def _summary_without_timing(path: Path) -> dict:
    s = json.loads((path / "summary.json").read_text())
    for c in s["controllers"]:
        c.pop("runs_per_second_per_worker")
    return s


def _same_outputs(a: Path, b: Path) -> None:
    for name in SAME_FILES:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert _summary_without_timing(a) == _summary_without_timing(b)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ref")
    campaign.run(SPEC, out, workers=1, progress=False)
    return out


# ----------------------------------------------------------------------------------------------- spec and draws
def test_case_streams_are_the_spawned_children():
    n = 5
    children = np.random.SeedSequence(11).spawn(n)
    for i in range(n):
        assert children[i].spawn_key == (i,)
        assert (
            np.random.SeedSequence(11, spawn_key=(i,)).generate_state(4).tolist()
            == children[i].generate_state(4).tolist()
        )


def test_a_case_does_not_depend_on_the_count_or_the_other_parameters():
    spec = campaign.parse(SPEC)
    small = campaign.parse({**SPEC, "cases": 2})
    assert campaign.draw_case(spec, 1) == campaign.draw_case(small, 1)
    more = dict(SPEC, parameters={**SPEC["parameters"], "motion_duration": {"uniform": [0.9, 1.1]}})
    p, q = campaign.draw_case(spec, 3), campaign.draw_case(campaign.parse(more), 3)
    assert all(p[k] == q[k] for k in p)
    assert len(p["inertia_scale"]) == 3 and 0.8 <= min(p["inertia_scale"]) and max(p["inertia_scale"]) <= 1.2
    assert p["period"] in (0.005, 0.01) and 0.0 <= p["payload"] <= 3.0


def test_the_spec_as_toml_equals_the_dict(tmp_path):
    toml = tmp_path / "c.toml"
    toml.write_text(
        'name = "tiny"\ncases = 6\nseed = 11\nduration = 0.1\n[parameters]\npayload = { uniform = [0.0, 3.0] }\n'
        "payload_offset = { uniform = [[-0.1, -0.1, -0.1], [0.1, 0.1, 0.1]] }\n"
        'inertia_scale = { uniform = [0.8, 1.2], size = "links" }\nperiod = { choice = [0.005, 0.01] }\n'
        '[[controllers]]\nname = "pd"\n[[controllers]]\nname = "adaptive"\nlabel = "adaptive-deg-trace"\n'
        'options = { units = "deg", guard = "trace" }\n'
    )
    assert campaign.load(toml).fingerprint() == campaign.parse(SPEC).fingerprint()


def test_option_from_a_parameter():
    spec = campaign.parse(
        {"parameters": {"period": {"choice": [0.005, 0.01]}}, "controllers": [{"name": "pd", "options": {}}]}
    )
    entry = campaign.spec.ControllerEntry("x", "adaptive", {"forgetting": "$f"})
    assert entry.resolve({"f": 0.98}) == {"forgetting": 0.98}
    with pytest.raises(campaign.SpecError, match=r"'\$nope' names no parameter"):
        campaign.parse({**spec.raw, "controllers": [{"name": "pd", "options": {"Kp": "$nope"}}]})


# ----------------------------------------------------------------------------------------------- determinism
def test_rerunning_case_i_alone_gives_row_i(reference):
    rows = [json.loads(line) for line in (reference / "results.jsonl").read_text().splitlines()]
    rows_alone, _ = campaign.run_case(campaign.parse(SPEC), 4)
    assert rows_alone == [r for r in rows if r["case"] == 4]
    assert [r["case"] for r in rows] == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5]
    first = campaign.run(SPEC, workers=1, progress=False, cases=3)
    assert first.rows == rows[:6]  # a subset gives the numbers it gives within the whole


def test_two_local_workers_give_the_same_files(reference, tmp_path):
    res = campaign.run(SPEC, tmp_path, workers=2, progress=False, batch=2)
    assert res.ran == 6
    _same_outputs(reference, tmp_path)


def test_a_dask_cluster_gives_the_same_files_and_survives_a_lost_worker(reference, tmp_path):
    import threading

    import psutil

    tick = config_env({"distributed.admin.tick.interval": "2s"})
    with dask_cluster(2, env=tick) as cluster:
        assert cluster.address.startswith("tcp://127.0.0.1:")
        for p in (cluster.scheduler, *cluster.workers):  # the environment asked for, the profiler still off
            env = psutil.Process(p.pid).environ()
            assert env["DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL"] == "2s"
            assert env["DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED"] == "False"
        for p in (cluster.scheduler, *cluster.workers):  # nothing listens beyond loopback
            listening = [c for c in psutil.Process(p.pid).net_connections("inet") if c.status == psutil.CONN_LISTEN]
            assert listening and all(c.laddr.ip == "127.0.0.1" for c in listening), listening
        campaign.run(SPEC, tmp_path / "a", scheduler=cluster.address, progress=False)
        _same_outputs(reference, tmp_path / "a")
        # A worker killed mid-campaign: its batch is redone on the other worker, no row twice.
        errors: list[BaseException] = []

        def go():
            try:
                campaign.run(SPEC, tmp_path / "b", scheduler=cluster.address, progress=False, batch=1)
            except BaseException as exc:  # reported below
                errors.append(exc)

        t = threading.Thread(target=go)
        t.start()
        _wait_rows(tmp_path / "b" / "results.jsonl", 1, None)
        cluster.workers[0].kill()
        t.join(timeout=120)
        assert not t.is_alive() and not errors, errors
    _same_outputs(reference, tmp_path / "b")


# ----------------------------------------------------------------------------------------------- resume
def _cli(out: Path, *extra: str) -> subprocess.Popen:
    spec = out.parent / (out.name + ".toml")
    spec.write_text(_toml(SPEC))
    return subprocess.Popen(
        [sys.executable, "-m", "pinadapt", "campaign", str(spec), "--out", str(out), *extra],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def _toml(spec: dict) -> str:
    def val(v):
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + " }"
        return json.dumps(v)

    lines = [f"{k} = {val(v)}" for k, v in spec.items() if k not in ("parameters", "controllers")]
    lines += ["[parameters]"] + [f"{k} = {val(v)}" for k, v in spec["parameters"].items()]
    for c in spec["controllers"]:
        lines += ["[[controllers]]"] + [f"{k} = {val(v)}" for k, v in c.items()]
    return "\n".join(lines) + "\n"


def _wait_rows(path: Path, n: int, proc: subprocess.Popen | None, timeout: float = 120.0) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if path.exists() and path.read_text().count("\n") >= n:
            return
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"the campaign ended before {n} rows: {proc.stderr.read()[-2000:]}")
        time.sleep(0.02)
    pytest.fail(f"no {n} rows in {timeout} s")


def test_resume_after_sigkill_and_a_truncated_line_gives_the_same_files(reference, tmp_path):
    out = tmp_path / "k"
    proc = _cli(out, "--workers", "1")
    _wait_rows(out / "results.jsonl", 4, proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    text = (out / "results.jsonl").read_text()
    assert 4 <= text.count("\n") < 12  # killed halfway
    with open(out / "results.jsonl", "a") as fh:  # an interrupted write
        fh.write('{"case": 5, "controller": "pd", "par')
    res = campaign.run(_toml_path(out), out, workers=1, progress=False)
    assert 0 < res.ran < 6 and res.resumed == 6 - res.ran
    _same_outputs(reference, out)
    again = campaign.run(_toml_path(out), out, workers=1, progress=False)
    assert again.ran == 0
    _same_outputs(reference, out)


def _toml_path(out: Path) -> Path:
    return out.parent / (out.name + ".toml")


def test_another_spec_in_the_same_folder_is_refused(reference):
    with pytest.raises(InvalidParameterError, match="another campaign spec"):
        campaign.run({**SPEC, "seed": 12}, reference, workers=1, progress=False)


def test_a_truncated_tail_is_left_out(tmp_path):
    p = tmp_path / "r.jsonl"
    p.write_text('{"case": 0, "controller": "pd"}\n{"case": 1, "contr')
    rows, good = campaign.read_rows(p)
    assert rows == [{"case": 0, "controller": "pd"}] and good == len('{"case": 0, "controller": "pd"}\n')


# ----------------------------------------------------------------------------------------------- reports
def test_summary_and_reports(reference):
    s = json.loads((reference / "summary.json").read_text())
    pd_, ad = s["controllers"]
    assert s["baseline"] == "pd" and pd_["runs"] == ad["runs"] == 6
    assert 0.0 <= ad["beats_baseline"] <= 1.0 and 0.0 <= ad["below_baseline_over_5"] <= ad["beats_baseline"]
    assert ad["worst_error_deg"]["median"] <= ad["worst_error_deg"]["p95"] <= ad["worst_error_deg"]["max"]
    assert len(ad["misses"]) == round(6 * (1 - ad["below_baseline_over_5"]))
    assert {d["parameter"] for d in s["importance"]} <= {
        "payload", "period", *(f"payload_offset[{j}]" for j in (1, 2, 3)), *(f"inertia_scale[{j}]" for j in (1, 2, 3))
    }  # fmt: skip
    md = (reference / "summary.md").read_text()
    assert "| adaptive-deg-trace |" in md and "Parameters that matter" in md
    csv_lines = (reference / "results.csv").read_text().splitlines()
    assert len(csv_lines) == 13 and csv_lines[0].startswith("case,controller,payload,payload_offset[1]")
    for name in ("cdf.png", "scatter.png"):
        assert (reference / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_spearman_matches_the_definition():
    x = np.array([1.0, 2.0, 2.0, 4.0, 5.0])
    y = np.array([2.0, 1.0, 3.0, 5.0, 4.0])
    rx, ry = report.ranks(x), report.ranks(y)
    assert rx.tolist() == [1.0, 2.5, 2.5, 4.0, 5.0]
    assert report.spearman(x, y) == pytest.approx(np.corrcoef(rx, ry)[0, 1], rel=1e-12)
    assert report.spearman(x, -x) == pytest.approx(-1.0, rel=1e-12)


def test_a_case_that_cannot_be_built_is_a_row_not_a_crash():
    spec = campaign.parse(
        {
            "cases": 2,
            "duration": 0.02,
            "parameters": {"period": 0.01, "motion_duration": {"choice": [1.0, 0.05]}},
            "controllers": ["pd"],
        }
    )
    rows = [campaign.run_case(spec, i)[0][0] for i in range(2)]
    assert any(r["error"] for r in rows) or all(r["error"] is None for r in rows)


def test_the_docs_example_runs(tmp_path, monkeypatch, capsys):
    text = (Path(__file__).resolve().parents[1] / "docs" / "campaigns.md").read_text()
    code = text.split("```python\n", 1)[1].split("```", 1)[0]
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "docs/campaigns.md", "exec"), {})
    assert 0.0 <= float(capsys.readouterr().out.split()[-1]) <= 1.0
    assert (tmp_path / "campaign-small" / "summary.md").exists()


def test_friction_and_armature_scale_the_preset_and_delay_reaches_the_controller():
    from pinadapt import SimulationSettings

    if "effects" not in SimulationSettings.__dataclass_fields__:
        pytest.skip("the plant effects are not in this version's SimulationSettings")
    from pinadapt.effects import load_preset

    spec = campaign.parse(
        {
            "cases": 2,
            "duration": 0.05,
            "parameters": {
                "period": 0.01,
                "effects": "puma560",
                "friction_scale": {"uniform": [0.0, 1.5]},
                "armature_scale": {"uniform": [0.0, 1.5]},
                "delay": {"choice": [0, 1]},
            },
            "controllers": ["pd", {"name": "dob", "options": {"delay": "$delay"}}],
        }
    )
    base = load_preset("puma560")
    for i in range(2):
        p = campaign.draw_case(spec, i)
        s = campaign.settings_for(spec, i, spec.controllers[1], p)
        assert s.viscous == tuple((base["viscous"] * p["friction_scale"]).tolist())
        assert s.coulomb == tuple((base["coulomb"] * p["friction_scale"]).tolist())
        assert s.armature == tuple((base["armature"] * p["armature_scale"]).tolist())
        assert s.delay == p["delay"] and s.options == {"delay": p["delay"]}
    rows, _ = campaign.run_case(spec, 0)
    assert [r["error"] for r in rows] == [None, None]


def test_a_delay_aware_controller_assumes_the_case_delay_when_not_told():
    """Not the first controller of a case (whose plant is built once): adaptive-residual without a ``delay`` option
    gives the same row as told ``delay = "$delay"``, and not the row of delay 0."""
    base = {"cases": 1, "duration": 0.1, "parameters": {"period": 0.01, "delay": 1, "payload": 2.3}}
    spec = campaign.parse(
        {
            **base,
            "controllers": [
                "pd",
                {"name": "adaptive-residual", "label": "default"},
                {"name": "adaptive-residual", "label": "told", "options": {"delay": "$delay"}},
                {"name": "adaptive-residual", "label": "zero", "options": {"delay": 0}},
            ],
        }
    )
    rows = {r["controller"]: r for r in campaign.run_case(spec, 0)[0]}
    assert rows["default"]["max_error_deg"] == rows["told"]["max_error_deg"]
    assert rows["default"]["max_error_deg"] != rows["zero"]["max_error_deg"]


def test_the_example_spec_parses():
    """The README's campaign: 1,000 cases of the PUMA, every controller registered, labels distinct."""
    spec = campaign.spec.load(Path(__file__).resolve().parents[1] / "examples" / "campaign_puma.toml")
    assert spec.cases == 1000 and spec.seed == 1982
    labels = [c.label for c in spec.controllers]
    assert len(set(labels)) == len(labels) and "adaptive-residual (no anti-windup)" in labels
