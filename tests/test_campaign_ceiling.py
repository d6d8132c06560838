"""The machine's ceiling (:mod:`pinadapt.campaign.ceiling`) and the campaign throughput rounds
(:mod:`pinadapt.campaign.scaling`): the machinery only (tiny amounts of work; no figure is asserted, speed is
measured in ``pinadapt bench``)."""

from __future__ import annotations

import math

import pytest

from pinadapt import InvalidParameterError, campaign
from pinadapt.campaign import ceiling, scaling
from pinadapt.exceptions import UnknownNameError

TINY = {"python": 20_000, "case": 1}


def test_ceiling_reports_the_ratio_and_the_slowdowns_per_kind():
    got = ceiling.machine_ceiling(2, amount=TINY)
    assert set(got) == set(ceiling.KINDS)
    for kind, c in got.items():
        assert len(c["rounds"]) == 2 and c["amount"] == TINY[kind]
        for r in c["rounds"]:
            # the definitions: throughput ratio 2 t1 / t2, slow-downs of the side-by-side processes
            assert r["ratio"] == pytest.approx(2 * r["one_s"] / r["two_s"], rel=1e-12)
            assert r["cpu_slowdown"] > 0 and r["wall_slowdown"] > 0
        s = c["ratio"]
        assert s["min"] <= s["median"] <= s["max"] and s["n"] == 2
        if c["other_cpu_share"] is not None:
            assert 0.0 <= c["other_cpu_share"]["median"] <= 1.0


def test_workers_run_the_same_work_alone_and_side_by_side():
    with ceiling.Workers(2, pin=True) as w:
        one, two = w.measure("python", 1000, 1), w.measure("python", 1000, 2)
    assert len(one.each_cpu_s) == 1 and len(two.each_cpu_s) == 2
    assert two.wall_s >= max(two.each_wall_s)  # the parent's clock spans both
    assert ceiling.python_work(10) == sum(i * i % 7 for i in range(10))


def test_ceiling_refuses_an_unknown_kind_and_zero_rounds():
    with pytest.raises(UnknownNameError, match="nope"):
        ceiling.machine_ceiling(1, kinds=("nope",))
    with pytest.raises(InvalidParameterError, match="rounds"):
        ceiling.machine_ceiling(0)


def test_batch_sizes_shrink_to_one_case_and_cover_every_case():
    for todo, workers in [(96, 2), (1000, 4), (7, 2), (1, 2), (0, 2), (96, 1)]:
        sizes = campaign.batch_sizes(todo, workers)
        assert sum(sizes) == todo
        assert all(1 <= n <= campaign.execute.MAX_BATCH for n in sizes)
        assert sizes == sorted(sizes, reverse=True)
        if todo and workers > 1:
            assert sizes[-1] == 1 and sizes[0] == campaign.batch_size(todo, workers)


def test_measure_alternates_rounds_with_the_ceiling_and_accounts_the_cpu():
    spec = {**scaling.BENCH_SPEC, "cases": 3, "duration": 0.05}
    got = scaling.measure(spec, dask=False, rounds=2, ceiling_amount=TINY)
    assert set(got) == {"1-worker", "2-workers", "machine-ceiling"}
    one, two = got["1-worker"], got["2-workers"]
    assert len(one["rounds"]) == len(two["rounds"]) == 2
    assert two["speedup"]["n"] == 2 and math.isfinite(two["speedup"]["median"])
    assert set(two["cpu_s"]) == {"this process", "pool workers"} and two["cpu_s"]["pool workers"] > 0
    pool = two["pool_workers"]
    assert pool["user_s"] + pool["system_s"] == pytest.approx(two["cpu_s"]["pool workers"], rel=1e-12)
    assert one["pool_workers"] is None
    assert 0 < one["utilization"] <= 1.0 + 1e-9
    assert len(got["machine-ceiling"]["case"]["rounds"]) == 2
    assert two["of_ceiling"]["n"] == 2 and two["of_ceiling"]["min"] > 0
    for r in (one, two):  # every case in exactly one timed batch, the workers' CPU split at their batches
        line = r["timeline"]
        assert sum(w["cases"] for w in line["by_worker"].values()) == 3
        assert line["tasks_cpu_s"] > 0 and line["first_start_s"] >= 0 and line["after_s"] >= 0
    assert two["timeline"]["other_cpu_s"] == pytest.approx(
        two["cpu_s"]["pool workers"] - two["timeline"]["tasks_cpu_s"], rel=1e-12
    )


def test_timeline_splits_the_wall_time_at_the_batches():
    batches = [
        {"worker": "a", "start": 10.1, "end": 11.0, "cpu_s": 0.8, "cases": 2},
        {"worker": "a", "start": 11.2, "end": 12.0, "cpu_s": 0.7, "cases": 2},
        {"worker": "b", "start": 10.2, "end": 11.5, "cpu_s": 1.2, "cases": 3},
    ]
    got = scaling.timeline(batches, 10.0, 12.25)
    assert got["workers"] == 2 and got["batches"] == 3
    assert got["first_start_s"] == pytest.approx(0.1)
    assert got["between_s"] == pytest.approx(0.2)  # a: 11.0 -> 11.2; b: one batch
    assert got["finish_spread_s"] == pytest.approx(0.5)  # b idles from 11.5 to a's 12.0
    assert got["after_s"] == pytest.approx(0.25)
    assert got["tasks_cpu_s"] == pytest.approx(2.7)
    assert got["by_worker"]["a"]["cases"] == 4
    assert scaling.timeline([], 0.0, 1.0) == {"workers": 0, "batches": 0}


def test_bench_entries_carry_the_speedups_and_the_ceiling_as_ratios():
    from pinadapt.bench.campaign import bench_campaign

    spec = {**scaling.BENCH_SPEC, "cases": 2, "duration": 0.05}
    got = {t.name: t for t in bench_campaign(dask=False, rounds=1, spec=spec, ceiling_amount=TINY)}
    assert set(got) == {
        "campaign/1-worker", "campaign/2-workers", "campaign/machine-ceiling/python", "campaign/machine-ceiling/case"
    }  # fmt: skip
    assert "speed-up" in got["campaign/2-workers"].note and "machine ceiling" in got["campaign/2-workers"].note
    for t in got.values():
        assert t.ratio == pytest.approx(t.median_us / t.floor_us, rel=1e-12)


def test_the_docs_ceiling_example_runs(monkeypatch, capsys):
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "campaigns.md").read_text()
    code = text.split("### The machine's own ceiling", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    monkeypatch.setitem(ceiling.AMOUNT, "python", TINY["python"])  # the example's work, made small
    exec(compile(code, "docs/campaigns.md", "exec"), {})
    assert "'median'" in capsys.readouterr().out
