"""The benchmark machinery, with tiny repetition counts: timing helpers, the synthetic chain, the replays and the
``bench.json`` schema. No timed assertion: only shapes, names, consistency and the replays' exactness."""

from __future__ import annotations

import json
import math
import sys

import numpy as np
import pinocchio as pin
import pytest

from pinadapt import bench
from pinadapt.cli import main
from pinadapt.model import RobotModel

TINY = dict(
    robots=("puma3",),
    controllers=("pd", "adaptive", "no-such-controller"),
    replays=1,
    warmup=0,
    resets=1,
    sims=1,
    floor_reps=5,
    scaling_n=(4,),
    scaling_controllers=("adaptive",),
    paper=False,
    duration=0.01,  # 10 steps of 1 ms
    skip=("processes",),  # timed below with stand-in commands
    peers=False,  # tests/test_bench_peers.py
    campaign=False,  # tests/test_campaign_ceiling.py
)


@pytest.fixture(scope="module")
def report():
    return bench.run_benchmarks(bench.BenchConfig(**TINY))


def test_time_calls_counts_calls():
    calls = []
    t = bench.time_calls(lambda: calls.append(1), repeat=4, warmup=2, number=3)
    assert t.shape == (4,) and np.all(t >= 0.0)
    assert len(calls) == 2 + 4 * 3


def test_summarize_median_p90_in_microseconds():
    t = bench.summarize("x", np.arange(1, 11) * 1e-6)  # 1 .. 10 us
    assert t.samples == 10
    assert t.median_us == pytest.approx(5.5, rel=1e-12)
    assert t.p90_us == pytest.approx(9.1, rel=1e-12)  # linear interpolation between 9 and 10
    f = t.with_floor(2.0)
    assert f.floor_us == 2.0 and f.ratio == pytest.approx(2.75, rel=1e-12)
    assert t.with_floor(None) is t
    assert bench.summarize("y", []).median_us is None


def test_timing_dict_drops_absent_fields():
    d = bench.Timing("a", 1.0, 2.0, 3).to_dict()
    assert d == {"name": "a", "median_us": 1.0, "p90_us": 2.0, "samples": 3}


@pytest.mark.parametrize("n", [1, 5, 12])
def test_chain_urdf_is_an_n_joint_arm(tmp_path, n):
    path = bench.write_chain(n, tmp_path)
    model = pin.buildModelFromUrdf(str(path))
    assert model.nq == model.nv == n
    masses = [model.inertias[j].mass for j in range(1, model.njoints)]
    np.testing.assert_allclose(masses, 2.0 * 0.9 ** np.arange(n), rtol=1e-6)  # URDF keeps 6 decimals
    robot = RobotModel.from_urdf(path)  # passes the inertia checks
    assert robot.payload_frame == "tool"


def test_limit_blas_threads(monkeypatch):
    for name in bench.THREAD_ENV:
        monkeypatch.setenv(name, "4")
    try:
        two = bench.limit_blas_threads(2)
        assert two["libraries"], "no BLAS library found to limit"
        assert all(lib["threads"] == 2 for lib in two["libraries"])
    finally:
        info = bench.limit_blas_threads(1)  # the tests run single-threaded
    assert info["threads"] == 1
    assert all(v == "1" for v in info["env"].values())
    assert all(lib["threads"] == 1 for lib in info["libraries"])
    assert bench.blas_threads() == info["libraries"]


def test_replay_reproduces_the_run():
    """Fed the recorded states and torques, the adaptive controller ends where the simulation left it."""
    setup, result = bench.closed_loop("puma3", "adaptive", payload=2.3, duration=0.02)
    Theta_sim = setup.controller.rls.Theta.copy()
    t = bench.replay_steps(setup, result)
    assert t.shape == (result.steps,)
    np.testing.assert_array_equal(setup.controller.rls.Theta, Theta_sim)
    q_end = setup.plant.q.copy()
    bench.replay_plant(setup, result)
    np.testing.assert_array_equal(setup.plant.q, q_end)


def test_bare_loop_is_the_pd_run_bit_for_bit():
    """The bench's barest PD loop (the floor's calls and the arithmetic between them) is the closed loop of
    ``pinadapt.simulate``: the same states, bit for bit, over 50 periods."""
    setup, result = bench.closed_loop("puma3", "pd", payload=2.3, duration=0.05)
    X = bench.bare_pd_loop(setup)()
    np.testing.assert_array_equal(X, np.hstack((result.q_true, result.v_true)))


def test_floor_functions_compute_the_same_maths():
    setup, _ = bench.closed_loop("puma3", "pd", duration=0.01)
    f = bench.floor_functions(setup)
    assert set(f) >= {"rnea", "aba", "pd", "rk4", "rls", "gain", "adaptive", "linearize", "feedback", "residual"}
    ref = setup.reference
    k = len(ref.t) // 2
    np.testing.assert_allclose(f["rnea"](), setup.nominal.rnea(ref.q[k], ref.v[k], ref.a[k]), rtol=1e-12)
    Theta, P = f["rls"]()
    assert Theta.shape == (9, 6) and P.shape == (9, 9)
    assert f["gain"]().shape == (3,)
    assert f["residual"]().shape == (3,)
    assert np.all(np.isfinite(f["residual"]()))


def test_metrics_entry_is_a_ratio_to_the_pd_run(report):
    r = bench.result_map(report)["metrics/puma3"]
    assert r["median_us"] > 0 and r["floor_us"] > 0
    assert r["ratio"] == pytest.approx(r["median_us"] / r["floor_us"])


def test_processes_are_timed_against_the_baseline(monkeypatch):
    fake = {name: ["-c", "pass"] for name in bench.PROCESSES}
    monkeypatch.setattr(bench.processes, "PROCESSES", fake)
    out = {t.name: t for t in bench.time_processes(1)}
    assert set(out) == set(fake)
    base = out[bench.processes.BASELINE]
    assert base.ratio is None and base.median_us > 0
    for name, t in out.items():
        if name != bench.processes.BASELINE:
            assert t.ratio == pytest.approx(t.median_us / base.median_us)
    assert out["process/help"].note.endswith(bench.processes.bytecode_note())  # cached bytecode or compiled
    monkeypatch.setattr(bench.processes, "PROCESSES", {**fake, "process/help": ["-c", "import sys; sys.exit(3)"]})
    (bad,) = bench.time_processes(1)
    assert bad.median_us is None and "exit status 3" in bad.note


def test_report_schema(report):
    json.dumps(report, allow_nan=False)  # strict JSON
    m = report["machine"]
    for key in ("description", "cpu", "cores", "python", "numpy", "pinocchio", "blas"):
        assert key in m
    assert m["blas"]["threads"] == 1
    res = bench.result_map(report)
    for name in (
        "floor/rnea/puma3",
        "floor/rk4/puma3",
        "floor/adaptive/puma3",
        "step/pd/puma3",
        "step/adaptive/puma3",
        "reset/adaptive/puma3",
        "plant-step/puma3",
        "sim/adaptive/puma3",
        "step/adaptive/chain4",
        "plant-step/chain4",
    ):
        r = res[name]
        assert r["median_us"] > 0 and r["p90_us"] >= r["median_us"], name
    for r in report["results"]:
        assert set(r) <= {"name", "median_us", "p90_us", "samples", "floor_us", "ratio", "n", "note"}
        if "ratio" in r:
            assert r["ratio"] == pytest.approx(r["median_us"] / r["floor_us"], rel=1e-12)
    assert res["step/adaptive/puma3"]["samples"] == 10
    assert res["step/adaptive/puma3"]["floor_us"] == res["floor/adaptive/puma3"]["median_us"]
    assert res["plant-step/puma3"]["floor_us"] == res["floor/rk4/puma3"]["median_us"]
    N = 10
    f = res["floor/adaptive/puma3"]["median_us"] + res["floor/rk4/puma3"]["median_us"]
    expected = (N + 1) * res["floor/rnea/puma3"]["median_us"] + N * f
    assert res["sim/adaptive/puma3"]["floor_us"] == pytest.approx(expected, rel=1e-12)
    missing = res["step/no-such-controller/puma3"]
    assert missing["median_us"] is None and "not registered" in missing["note"]


def test_bench_paper_missing_failing_and_timed(monkeypatch):
    monkeypatch.setattr(bench.entries, "paper_command", lambda: None)
    assert "does not exist" in bench.bench_paper(10).note
    monkeypatch.setattr(bench.entries, "paper_command", lambda: [sys.executable, "-c", "import sys; sys.exit(3)"])
    t = bench.bench_paper(10)
    assert t.median_us is None and "exit status 3" in t.note
    monkeypatch.setattr(bench.entries, "paper_command", lambda: [sys.executable, "-c", "pass"])
    t = bench.bench_paper(10, repeat=2)
    assert t.samples == 2 and t.median_us > 0


def test_growth_exponent_and_figure(tmp_path):
    ns = [3, 6, 12]
    rep = {"results": [{"name": f"step/adaptive/chain{n}", "median_us": 5.0 * n**2, "p90_us": 1.0} for n in ns]}
    rep["results"].append({"name": "step/adaptive/puma3", "median_us": 40.0, "p90_us": 50.0, "n": 3})
    assert bench.growth_exponent(rep, "step/adaptive") == pytest.approx(2.0, abs=1e-9)
    assert bench.growth_exponent(rep, "step/pd") is None
    out = bench.plot_scaling(rep, tmp_path / "fig" / "s.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_format_table(report):
    text = bench.format_table(report)
    assert "step/adaptive/puma3" in text
    md = bench.format_table(report, markdown=True).splitlines()
    assert md[0].startswith("| name") and len(md) == len(report["results"]) + 2


def test_cli_writes_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    argv = ["bench", "--quick", "--robots", "puma3", "--controllers", "pd", "--scaling", "--no-paper"]
    assert main([*argv, "--duration", "0.005", "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    names = {r["name"] for r in rep["results"]}
    assert {"step/pd/puma3", "plant-step/puma3", "sim/pd/puma3"} <= names
    assert not any("chain" in n for n in names)
    assert "step/pd/puma3" in capsys.readouterr().out
    assert math.isfinite(rep["machine"]["bench_wall_s"])


def test_plant_entry_compares_mujoco_with_pinocchio(report):
    """The MuJoCo plant's replay carries the Pinocchio plant's median as its floor (the ratio is the cost)."""
    res = bench.result_map(report)
    pin_t, mj_t = res["plant-run/pinocchio/puma3"], res["plant-run/mujoco/puma3"]
    assert mj_t["floor_us"] == pin_t["median_us"] and mj_t["ratio"] > 0


def test_replan_entry_times_the_calls_and_the_transition_against_a_normal_period():
    """replan/, replan-rest/, replan-hold/ (the calls), replan-period/ (the transition's worst period) and
    replan-terminal/ (the DARE's slice) of a model-based controller, each against the normal control period; the
    first three also with the planner process (``-process``)."""
    cfg = bench.BenchConfig(**{**TINY, "controllers": ("tvlqr-analytic", "pd"), "duration": 0.02})
    out = {t.name: t for t in bench.bench_replan(cfg, lambda s: None)}
    kinds = ("replan", "replan-period", "replan-terminal", "replan-rest", "replan-hold")
    kinds += ("replan-process", "replan-period-process", "replan-terminal-process")  # with the planner process
    kinds += ("replan-ahead-period", "replan-ahead-period-process")  # announced ahead
    assert set(out) == {f"{k}/tvlqr-analytic/puma3" for k in kinds}
    for t in out.values():
        assert t.median_us > 0 and t.floor_us > 0 and t.ratio == pytest.approx(t.median_us / t.floor_us)
    assert "transition" in out["replan-period/tvlqr-analytic/puma3"].note


def test_delay_entry_is_a_ratio_to_the_plain_step(report):
    res = bench.result_map(report)
    plain = res["delay-step/adaptive-residual/D0/puma3"]
    assert plain["median_us"] > 0 and "ratio" not in plain
    for key in ("D1", "D2", "D1-estimate"):
        r = res[f"delay-step/adaptive-residual/{key}/puma3"]
        assert r["samples"] == 10 and r["floor_us"] == plain["median_us"]
        assert r["ratio"] == pytest.approx(r["median_us"] / r["floor_us"], rel=1e-12)
