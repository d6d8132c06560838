"""Whole processes, the metrics and ``pinadapt paper`` of this tree against an older one, alternated.

Each measurement runs as a subprocess of the tree it measures (``PYTHONPATH`` set to that tree's ``src``) and is
taken in alternation (old, new, old, new, ...), so that a burst of load from other processes falls on both alike.
CPU time is the child's user + system time from ``getrusage`` (its worker processes included), which preemption on
a shared machine does not inflate the way it inflates wall time. The BLAS thread variables are set to 1 in every
measured process, as ``pinadapt bench`` sets them for its subprocesses.

``processes``: ``python -c "import pinocchio, numpy"`` (the baseline of ``bench.processes``), then ``pinadapt
simulate --controller pd`` of the old and of the new tree; medians of ROUNDS rounds after a warm-up round, as ratios
to the baseline. ``metrics``: ``compute_metrics(result, robot=...)`` of a 1-s PD run and the run itself
(``pinadapt.bench.entries.closed_loop``), CPU time, 7 calls each per round. ``paper``: ``pinadapt paper`` (``--quick``
with ``--quick``) into a scratch folder per tree and round; then every table, JSON file and claim of both trees'
last outputs is compared byte for byte and every figure pixel for pixel.

Run: git archive <old commit> | tar -x -C /tmp/old       (the whole tree: the robots/ folder is read too)
     python scripts/startup_ab.py /tmp/old processes|metrics|paper [--rounds N] [--quick] [--cached-bytecode]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

NEW = Path(__file__).resolve().parents[1]
METRICS = """
import sys, time, numpy as np
from pinadapt.bench.entries import closed_loop
from pinadapt.closed_loop import simulate
from pinadapt.metrics import compute_metrics
for robot in ("puma3", "ur5", "panda"):
    setup, result = closed_loop(robot, "pd", payload=0.0, duration=1.0)
    sims, mets = [], []
    for _ in range(7):
        t0 = time.process_time(); simulate(setup.controller, setup.plant, setup.reference)
        sims.append(time.process_time() - t0)
        t0 = time.process_time(); compute_metrics(result, robot=setup.true_robot)
        mets.append(time.process_time() - t0)
    s, m = np.median(sims), np.median(mets)
    print(f"{robot}: metrics {m * 1e3:.2f} ms, sim/pd {s * 1e3:.1f} ms (CPU), ratio {m / s:.3f}")
"""


#: Extra environment of the timed processes (``--cached-bytecode`` sets it).
ENV: dict[str, str] = {}
#: The BLAS thread variables ``pinadapt bench --threads 1`` sets for its subprocesses, set here too.
THREADS = {k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")}


def run(tree: Path, args: list[str], cwd: str) -> tuple[float, float, str]:
    """Wall and CPU time [s] of ``python *args`` on ``tree``, and its stdout."""
    env = dict(os.environ, PYTHONPATH=str(tree / "src"), **THREADS, **ENV)
    if ENV:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, *args], env=env, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{tree}: {' '.join(args)}: exit status {proc.returncode}: {proc.stderr[-400:]}")
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime), proc.stdout


def processes(old: Path, rounds: int, tmp: str) -> None:
    times: dict[str, list[tuple[float, float]]] = {"baseline": [], "old": [], "new": []}
    for i in range(rounds + 1):
        base = run(NEW, ["-c", "import pinocchio, numpy"], tmp)
        runs = {name: run(tree, ["-m", "pinadapt", "simulate", "--controller", "pd"], tmp)
                for name, tree in (("old", old), ("new", NEW))}  # fmt: skip
        if i:  # round 0 warms the file cache
            times["baseline"].append(base[:2])
            for name, r in runs.items():
                times[name].append(r[:2])
    bw = statistics.median(w for w, _ in times["baseline"])
    bc = statistics.median(c for _, c in times["baseline"])
    for name, t in times.items():
        w, c = statistics.median(x for x, _ in t), statistics.median(y for _, y in t)
        print(f"{name:8s} wall {w * 1e3:7.1f} ms ({w / bw:.2f} x)   CPU {c * 1e3:7.1f} ms ({c / bc:.2f} x)")


def metrics(old: Path, rounds: int, tmp: str) -> None:
    for i in range(rounds):
        for name, tree in (("old", old), ("new", NEW)):
            for line in run(tree, ["-c", METRICS], tmp)[2].splitlines():
                print(f"round {i + 1} {name}: {line}")


def paper(old: Path, rounds: int, tmp: str, quick: bool) -> None:
    outs = {}
    for i in range(rounds):
        for name, tree in (("old", old), ("new", NEW)):
            out = outs[name] = Path(tmp) / f"{name}{i}"
            load = os.getloadavg()[0]
            cmd = ["-m", "pinadapt", "paper", "--out", str(out), "--no-progress"] + (["--quick"] if quick else [])
            wall, cpu, _ = run(tree, cmd, tmp)
            print(f"round {i + 1} {name}: wall {wall:.1f} s, CPU {cpu:.1f} s, load {load:.1f}-{os.getloadavg()[0]:.1f}")
    import numpy as np
    from PIL import Image

    for f in sorted(p.name for p in outs["old"].iterdir() if p.is_file() and p.name != "report.md"):
        same = (outs["old"] / f).read_bytes() == (outs["new"] / f).read_bytes()
        print(f"{f}: {'the same bytes' if same else 'DIFFERENT'}")
    for f in sorted((outs["old"] / "figures").glob("*.png")):
        a = np.asarray(Image.open(f).convert("RGBA"))
        b = np.asarray(Image.open(outs["new"] / "figures" / f.name).convert("RGBA"))
        print(f"figures/{f.name}: {'the same pixels' if a.shape == b.shape and (a == b).all() else 'DIFFERENT'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path, help="the older tree (with src/ and robots/)")
    ap.add_argument("what", choices=("processes", "metrics", "paper"))
    ap.add_argument("--rounds", type=int, default=None, help="rounds (default 15 processes, 2 metrics, 2 paper)")
    ap.add_argument("--quick", action="store_true", help="paper: --quick runs")
    ap.add_argument(
        "--cached-bytecode",
        action="store_true",
        help="processes: PYTHONDONTWRITEBYTECODE unset and bytecode kept in a scratch PYTHONPYCACHEPREFIX (the "
        "warm-up round writes it), as an installed package has it",
    )
    a = ap.parse_args()
    rounds = a.rounds or {"processes": 15, "metrics": 2, "paper": 2}[a.what]
    print(f"load {os.getloadavg()[0]:.1f}, {time.strftime('%H:%M UTC', time.gmtime())}")
    with tempfile.TemporaryDirectory(prefix="pinadapt-ab-") as tmp:
        if a.cached_bytecode:
            ENV["PYTHONPYCACHEPREFIX"] = str(Path(tmp) / "pycache")
        if a.what == "processes":
            processes(a.old, rounds, tmp)
        elif a.what == "metrics":
            metrics(a.old, rounds, tmp)
        else:
            paper(a.old, rounds, tmp, a.quick)
    print(f"load {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
