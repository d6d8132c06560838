"""Long runs, the RLS covariance over them, and nothing lost (atomic writes, Ctrl-C).

Long runs: 60 s of the paper's motion forth and back (20 cycles of forth, 0.5 s rest, back, 0.5 s rest) at
T = 1 ms with the paper's adaptive controller in degrees without a guard, with the trace guard, and with
``adaptive-residual``: no NaN; the guard bounds trace(P) at every step; the literal run winds up (trace(P) far
beyond trace(P0), growing during each rest); the error does not grow from cycle to cycle: last cycle at most 1.5 x
the second (the first holds the start-up transient) and a creep below 1% of the second cycle's error per cycle.

The paper's controller fails the last criterion, for a reason the closed loop shows without any identification:
the one-step criterion (Eq. 21) with T = 1 ms gives the position error almost no restoring torque (three
closed-loop eigenvalues of Eq. (23) on the exact model within 2e-6 of 1, ``test_one_step_gain_has_no_position_
stiffness``), so a constant torque error (the unknown payload's gravity) makes the position drift during every rest;
its rows are marked xfail(strict): they fail the day the creep is fixed, so that the docs get updated.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pinadapt import io as pio
from pinadapt.cli import main
from pinadapt.controllers import CONTROLLERS
from pinadapt.reliability import (
    LONG_RUN_VARIANTS,
    TRACE_P0,
    creep_slope,
    cycle_errors,
    dwell_windup,
    long_run_study,
    rest_errors,
    select,
)
from pinadapt.reliability_report import plot_cycles, plot_errors
from replicas import replicas

LONG = 60.0  # [s]
MAX_GROWTH = 1.5  # last cycle / second cycle
MAX_CREEP = 0.01  # creep per cycle / second cycle's max error
LEG = 1.5  # [s] one leg: the 1 s motion and the 0.5 s rest
#: The literal (unguarded) long run may stop when rounding makes P indefinite, but not before this many legs (12 s):
#: measured, it completed (40 legs) or stopped after 24-25 legs (36.0 s with the start 1 ulp off here, 38.9 s on an
#: AMD EPYC); a third of the shortest, as the spread over other machines is not known. Creep and windup are
#: measured on the legs before the stop.
LITERAL_MIN_LEGS = 8
CREEP_REASON = (
    "the one-step gain (Eq. 23) gives the position almost no stiffness: the payload's gravity makes the error "
    "creep during each rest (docs/reliability.md)"
)


# --------------------------------------------------------------------------------------------- helpers
def test_cycle_and_rest_errors_of_a_known_log(make_result):
    # T = 0.1 s, legs of 0.3 s (0.2 s motion, 0.1 s rest), 2 cycles = 1.2 s: error of joint 1 is k deg at step k
    N = 12
    e = np.zeros((N + 1, 2))
    e[:, 0] = np.arange(N + 1)
    e[:, 1] = -0.5 * np.arange(N + 1)
    res = make_result(e, np.zeros((N, 2)), period=0.1)
    np.testing.assert_allclose(cycle_errors(res, 0.3), [[5, 2.5], [11, 5.5]])
    np.testing.assert_allclose(rest_errors(res, 0.3, 0.2), [[2, 1], [5, 2.5], [8, 4], [11, 5.5]])
    assert np.isnan(rest_errors(res, 0.3, 0.3)).all()  # no rest


def test_dwell_windup_and_creep_slope():
    T, leg, motion = 0.1, 0.4, 0.2  # rest of leg i: steps 4i + 2 .. 4i + 3
    trace = np.array([1, 1, 10, 30, 30, 30, 5, 50, 50], dtype=float)
    np.testing.assert_allclose(dwell_windup(trace, T, leg, motion), [3.0, 10.0])
    assert creep_slope([9.0, 1.0, 2.0, 3.0, 4.0]) == pytest.approx(1.0)  # the first cycle is left out
    assert creep_slope([1.0, 2.0, 2.0, 2.0]) == pytest.approx(0.0, abs=1e-12)
    assert math.isnan(creep_slope([1.0, 2.0]))


def test_one_step_gain_has_no_position_stiffness(puma):
    """Why the paper's controller creeps: its gain on the *exact* model leaves the position modes at ~1."""
    from pinadapt.controllers.analytic import stationary_gain
    from pinadapt.controllers.base import one_step_gain

    loaded = puma.with_payload(2.3)
    S = 180.0 / math.pi  # deg units: A_s = A, B_s = S B
    Q, R = 0.1 * np.eye(6), 1e-6 * np.eye(3)  # the paper's weights
    for q_deg in ((0.0, 45.0, 45.0), (90.0, -45.0, 135.0)):  # the motion's two ends, where the arm rests
        q = np.radians(q_deg)
        A, B = loaded.linearize_discrete(q, np.zeros(3), loaded.gravity(q), 1e-3, "zoh")
        lam = np.sort(np.abs(np.linalg.eigvals(A - S * B @ one_step_gain(A, S * B, Q, R))))[::-1]
        assert np.all(np.abs(1 - lam[:3]) < 2e-6), lam  # time constants of ~2000 s, or slightly unstable
        K, _ = stationary_gain(A, S * B, Q, R)  # the infinite-horizon LQ on the same weights does restore
        assert np.max(np.abs(np.linalg.eigvals(A - S * B @ K))) < 1 - 5e-4


# --------------------------------------------------------------------------------------------- long runs
class _LongRuns:
    """The 60 s long run of each variant, made when a test first asks for it (a ``rounding`` rerun then makes only
    the literal one): ``rows[key]`` the row of :func:`long_run_study`, ``results[key]`` the run."""

    def __init__(self):
        self.rows, self.results = {}, {}

    def get(self, key):
        if key not in self.rows:
            variants = [v for v in select(LONG_RUN_VARIANTS, [key], "long-run variant") if v.available()]
            if not variants:
                pytest.skip(f"controller of {key!r} is not registered")
            rows, results = long_run_study(LONG, variants=variants)
            self.rows[key], self.results[key] = rows[0], results[rows[0]["variant"]]
        return self.rows[key]


@pytest.fixture(scope="module")
def long_rows():
    return _LongRuns()


def _row(long_rows, key):
    return long_rows.get(key)


@pytest.mark.slow
@pytest.mark.parametrize("key", ["adaptive-deg-trace", "adaptive-residual"])
def test_long_run_stays_finite(long_rows, key):
    r = _row(long_rows, key)
    assert r["cycles"] == 20 and r["duration_s"] == pytest.approx(LONG)
    assert not r["nan_in_state"] and not r["diverged"], r["reason"]
    assert np.all(np.isfinite(r["cycle_max_error_deg"]))


@pytest.mark.slow
@pytest.mark.rounding
def test_literal_long_run_completes_or_stops_with_the_rls_reason(long_rows):
    """Without a guard the covariance winds up over the rests until rounding in Eq. (15) can make it indefinite;
    whether and when that happens within 60 s is rounding-sensitive (docs/reliability.md gives the spread over
    replicas). What holds on every machine: the run completes, or it stops with the RLS reason at the step named
    in it, after at least LITERAL_MIN_LEGS legs, with every value finite before and NaN after."""
    r = _row(long_rows, "adaptive-deg")
    res = long_rows.results["adaptive-deg"]
    assert r["cycles"] == 20
    k = res.steps
    assert np.all(np.isfinite(res.q_true[: k + 1])) and np.all(np.isfinite(res.tau[:k]))
    if res.diverged:
        assert "RLS covariance lost positive definiteness" in res.reason and f"step {k} " in res.reason, res.reason
        assert np.all(np.isnan(res.tau[k:])) and np.all(np.isnan(res.q_true[k + 1 :]))
        assert k * res.period >= LITERAL_MIN_LEGS * LEG
    else:
        assert r["duration_s"] == pytest.approx(LONG) and not r["nan_in_state"]


@pytest.mark.slow
def test_trace_guard_bounds_the_covariance_at_every_step(long_rows):
    r = _row(long_rows, "adaptive-deg-trace")
    res = long_rows.results["adaptive-deg-trace"]
    bound = res.settings["trace_max"]
    tr = np.asarray(res.diagnostics["trace_P"])
    assert np.all(np.isfinite(tr)) and np.max(tr) <= bound * (1 + 1e-12)
    assert r["trace_P_max"] == pytest.approx(np.max(tr))
    assert r["guard_active_fraction"] > 0  # the bound is reached: the guard is what keeps P there


@pytest.mark.slow
@pytest.mark.rounding
def test_literal_run_winds_up(long_rows):
    """On the finite part of the run (all of it, or up to where P broke): trace(P) far beyond trace(P0) = 1.35e4,
    growing during the rests, when nothing is excited (the values over replicas: docs/reliability.md)."""
    r = _row(long_rows, "adaptive-deg")
    assert r["trace_P_max"] > 1e6 * TRACE_P0
    assert r["trace_P_dwell_growth_median"] > 10


@pytest.mark.slow
@pytest.mark.parametrize(
    "key",
    [
        pytest.param("adaptive-deg", marks=[pytest.mark.xfail(reason=CREEP_REASON, strict=True), pytest.mark.rounding]),
        pytest.param("adaptive-deg-trace", marks=pytest.mark.xfail(reason=CREEP_REASON, strict=True)),
        "adaptive-residual",
    ],
)
def test_error_does_not_grow_from_cycle_to_cycle(long_rows, key):
    r = _row(long_rows, key)
    second = max(r["second_cycle_max_error_deg"])
    last = max(r["last_cycle_max_error_deg"])
    assert last <= MAX_GROWTH * second, (second, last)
    assert r["creep_deg_per_cycle"] <= MAX_CREEP * second, r["creep_deg_per_cycle"]


@pytest.mark.slow
@pytest.mark.rounding
def test_paper_adaptive_creeps_at_rest_not_in_motion(long_rows):
    """The creep is a drift of the rest position: the error at the end of the rests grows, over the legs before P
    broke if it did (at least LITERAL_MIN_LEGS of them). How it grows is rounding-sensitive: on one replica
    steadily (0.07 -> 1.5 deg over 40 legs, correlation with the leg number 0.998), on another (start 1 ulp off)
    by 0.02-0.03 deg per leg for 6 legs, then a jump to 2.0 deg that stays until P breaks at 36 s (correlation
    0.75); so the growth is asserted, its steadiness is not."""
    r = _row(long_rows, "adaptive-deg")
    rest = np.asarray(r["rest_error_deg"])  # (40,) one per leg, NaN after a stop
    rest = rest[: np.argmin(np.isfinite(rest))] if not np.all(np.isfinite(rest)) else rest
    assert len(rest) >= LITERAL_MIN_LEGS, len(rest)
    first, last = rest[:4].mean(), rest[-4:].mean()
    assert last > 5 * first, rest  # measured 21x and 23x on the two replicas above
    assert np.all(rest[:4] < rest[-4:].min()), rest  # none of the first rests is as far off as the last ones


@pytest.mark.rounding
def test_a_long_rest_winds_the_unguarded_identifier_up_and_not_the_guarded_one():
    """Windup's consequence: one cycle with 5 s rests. Nothing is excited at rest, P grows by up to 1/r per step
    (the paper's r = 0.95), and without a guard trace(P) passes 1e15-1e18, where eps trace(P) is of the order of
    phi' P phi + r and rounding can make P indefinite: some replicas stop so in a rest (4 of 11, docs/rounding.md),
    others complete. Asserted for each of 3 replicas: the windup, and
    that the run completes or stops with the RLS reason after the motion; the trace guard keeps P bounded and the
    run finite."""
    from pinadapt import SimulationSettings, build, run_setup

    def run(guard):
        s = SimulationSettings(
            controller="adaptive", payload=2.3, cycles=1, dwell=5.0, options={"units": "deg", "guard": guard}
        )
        return run_setup(build(s), compare=False)

    for literal in replicas(lambda: run("none"), 3):
        tr = np.asarray(literal.diagnostics["trace_P"])
        # measured 3.5e15 .. 1.9e18 over 22 replicas (two families: scripts/rounding_spreads.py, tests/replicas.py)
        assert np.nanmax(tr) > 1e10 * TRACE_P0, np.nanmax(tr)
        if literal.diverged:
            assert "positive definite" in literal.reason and f"step {literal.steps} " in literal.reason
            assert literal.steps * literal.period > 1.0  # in a rest, after the motion
        else:
            assert np.all(np.isfinite(literal.tau))
    guarded = run("trace")
    assert not guarded.diverged, guarded.reason
    tr = np.asarray(guarded.diagnostics["trace_P"])
    assert np.all(np.isfinite(tr)) and tr.max() <= guarded.settings["trace_max"] * (1 + 1e-12)


# --------------------------------------------------------------------------------------------- the command
@pytest.fixture(scope="module")
def long_cli(tmp_path_factory):
    out = tmp_path_factory.mktemp("long")
    argv = ["faults", "--out", str(out), "--no-faults", "--duration", "6", "--quiet", "--replicas", "2"]
    assert main([*argv, "--long-variants", "adaptive-si", "adaptive-deg"]) == 0
    return out


@pytest.mark.rounding
def test_faults_command_long_runs_table_and_figures(long_cli):
    """The table and figures of ``faults --long-variants``; each row with the time its run lasted (the literal
    reading in degrees may stop when P breaks, rounding-sensitive: then with the RLS reason)."""
    assert sorted(p.name for p in long_cli.iterdir()) == [
        "faults.md",
        "long_run_cycles.png",
        "long_run_trace.png",
        "long_runs.json",
    ]
    rows = json.loads((long_cli / "long_runs.json").read_text())["rows"]
    assert [r["key"] for r in rows] == ["adaptive-si", "adaptive-deg"]
    md = (long_cli / "faults.md").read_text()
    assert "--long-variants adaptive-si adaptive-deg" in md
    assert "Rows of the paper's controller are 2 replicas" in md
    for row in rows:
        assert f"| {row['variant']} | " in md
        assert row["replica_offsets"] == [0, 1] and len(row["replicas"]) == 2
        for r in row["replicas"]:  # each replica's run, as its own row
            assert r["cycles"] == 2 and r["variant"] == row["variant"]
            if r["diverged"]:
                assert "RLS covariance lost positive definiteness" in r["reason"], r["reason"]
            else:
                assert r["duration_s"] == pytest.approx(6.0)
    for png in ("long_run_cycles.png", "long_run_trace.png"):
        assert (long_cli / png).read_bytes()[:4] == b"\x89PNG"


@pytest.mark.rounding
def test_literal_si_run_winds_up_and_fails(long_cli):
    (si,) = [r for r in json.loads((long_cli / "long_runs.json").read_text())["rows"] if r["key"] == "adaptive-si"]
    assert si["trace_P_max"] > 1e6 * TRACE_P0  # measured 4.8e11 in 6 s
    assert max(si["max_error_deg"]) > 10  # the literal reading does not track (measured 78 deg)


# --------------------------------------------------------------------------------------------- nothing lost
@pytest.fixture(scope="module")
def small_run():
    from pinadapt import run

    return run(controller="pd", duration=0.02)


def _writers(res):
    """(name, write(path)) for every kind of result file pinadapt writes."""
    rows = [{"variant": "x", "cycle_max_error_deg": [1.0, 2.0]}]
    return [
        ("text", lambda p: pio.atomic_write_text(p, "# table\n" * 1000)),
        ("json", lambda p: pio.atomic_write_json(p, {"rows": list(range(1000)), "nan": math.nan})),
        ("npz", lambda p: res.save(p)),
        ("png errors", lambda p: plot_errors({"pd": res}, p, "t")),
        ("png cycles", lambda p: plot_cycles(rows, p)),
    ]


@pytest.mark.parametrize("fail_at", ["write", "fsync", "replace", "ctrl-c"])
def test_an_interrupted_write_leaves_nothing_behind(tmp_path, monkeypatch, fail_at, small_run):
    class BoomError(Exception):
        pass

    writers = _writers(small_run)
    real_fdopen = os.fdopen

    class HalfFile:
        """A file that writes half of what it is given, then fails (a full disk, a killed process)."""

        def __init__(self, fh):
            self.fh = fh

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()

        def write(self, data):
            self.fh.write(data[: len(data) // 2])
            self.fh.flush()
            raise BoomError("disk full")

        def __getattr__(self, name):
            return getattr(self.fh, name)

    if fail_at == "write":
        monkeypatch.setattr(pio.os, "fdopen", lambda fd, mode: HalfFile(real_fdopen(fd, mode)))
    elif fail_at == "fsync":
        monkeypatch.setattr(pio.os, "fsync", lambda fd: (_ for _ in ()).throw(BoomError("I/O error")))
    elif fail_at == "replace":
        monkeypatch.setattr(pio.os, "replace", lambda a, b: (_ for _ in ()).throw(BoomError("rename failed")))
    else:
        monkeypatch.setattr(pio.os, "replace", lambda a, b: (_ for _ in ()).throw(KeyboardInterrupt()))
    expected = KeyboardInterrupt if fail_at == "ctrl-c" else BoomError
    for name, write in writers:
        folder = tmp_path / name.replace(" ", "_")
        folder.mkdir()
        new = folder / "new.out"
        with pytest.raises(expected):
            write(new)
        old = folder / "old.out"
        old.write_bytes(b"complete old result")
        with pytest.raises(expected):
            write(old)
        assert sorted(p.name for p in folder.iterdir()) == ["old.out"], name  # no partial target, no temp file
        assert old.read_bytes() == b"complete old result"


def test_atomic_write_makes_a_normal_file(tmp_path):
    p = pio.atomic_write_text(tmp_path / "sub" / "a.md", "x\n")
    assert p.read_text() == "x\n" and [q.name for q in p.parent.iterdir()] == ["a.md"]
    mode = p.stat().st_mode & 0o777
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o666 & ~umask  # what open() would have made, not mkstemp's 0600


#: Places in the package that write a file without pinadapt.io, with the reason they may: a new one fails.
KNOWN_DIRECT_WRITES = {
    ("entries.py", "path.write_text(chain_urdf(n))"): "a scratch URDF in a temporary folder of the benchmark",
}
_WRITE = re.compile(
    r"\.write_text\(|\.write_bytes\(|savefig\((?!buf)|np\.savez(_compressed)?\((?!buf)|open\([^)]*['\"][wax]b?['\"]"
)


def test_every_result_file_goes_through_pinadapt_io():
    src = Path(__file__).resolve().parents[1] / "src" / "pinadapt"
    found = {}
    for path in sorted(src.rglob("*.py")):
        if path.name == "io.py":
            continue
        for line in path.read_text().splitlines():
            code = line.split("#", 1)[0].strip()
            if _WRITE.search(code):
                found[(path.name, code)] = str(path.relative_to(src))
    unknown = sorted(set(found) - set(KNOWN_DIRECT_WRITES))
    assert not unknown, f"write these through pinadapt.io (atomic): {unknown}"


# --------------------------------------------------------------------------------------------- Ctrl-C
def _interrupt_after_first_line(argv: list[str], cwd: Path, marker: str) -> subprocess.CompletedProcess:
    """Start ``python -m pinadapt argv``, wait for a stderr line containing ``marker``, send SIGINT, collect."""
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "pinadapt", *argv],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    lines = []
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline:
            line = proc.stderr.readline()
            if not line:
                break
            lines.append(line)
            if marker in line:
                time.sleep(0.3)  # well inside the runs
                proc.send_signal(signal.SIGINT)
                break
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, "".join(lines) + err)


def test_ctrl_c_during_faults_exits_130_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    argv = ["faults", "--out", str(out), "--no-long", "--variants", "pd", "adaptive-deg"]
    p = _interrupt_after_first_line(argv, tmp_path, "faults: ")
    assert p.returncode == 130, p.stderr[-2000:]
    assert "Traceback" not in p.stderr
    assert p.stderr.strip().splitlines()[-1] == "pinadapt faults: interrupted"
    assert not out.exists() or list(out.iterdir()) == []  # every file is written after the runs


def test_ctrl_c_during_paper_exits_130_and_leaves_no_partial_file(tmp_path):
    if "paper" not in _command_names():
        pytest.skip("`pinadapt paper` does not exist in this tree")
    out = tmp_path / "out"
    p = _interrupt_after_first_line(["paper", "--quick", "--out", str(out)], tmp_path, "[")
    assert p.returncode == 130, p.stderr[-2000:]
    assert "Traceback" not in p.stderr
    assert p.stderr.strip().splitlines()[-1] == "pinadapt paper: interrupted"
    left = [f for f in out.rglob("*")] if out.exists() else []
    assert not [f for f in left if f.name.endswith(".tmp")], left


def _command_names() -> set[str]:
    import argparse

    from pinadapt.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return set(sub.choices)


def test_registered_variants_are_known():
    # the long-run study covers every adaptive controller that is registered
    adaptive = {v.controller for v in LONG_RUN_VARIANTS}
    assert {"adaptive"} <= adaptive
    assert all(c in adaptive or not c.startswith("adaptive") for c in CONTROLLERS), sorted(CONTROLLERS)
