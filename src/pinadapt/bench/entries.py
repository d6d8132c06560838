"""The benchmark entries: per robot (step, reset, plant-step, sim), the synthetic chains, ``pinadapt paper``.

Every entry is a function ``(cfg, log) -> list[Timing]`` registered in :data:`ENTRIES` with :func:`entry`;
:func:`run_benchmarks` runs them in registration order. A new benchmark is one more such function.
"""

from __future__ import annotations

import gc
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from functools import partial
from operator import itemgetter
from pathlib import Path

import numpy as np

from .. import validation as val
from ..closed_loop import simulate
from ..controllers import CONTROLLERS
from ..controllers.base import filler
from ..exceptions import PinadaptError
from ..progress import Progress
from ..runs import Setup, SimulationSettings, build
from .floors import RESET_FLOOR, STEP_FLOOR, bare_pd_loop, floor_functions
from .harness import BenchConfig, Timing, missing, summarize, time_calls
from .machine import limit_blas_threads, machine_info

Log = Callable[[str], None]
#: The benchmark entries by name, in the order :func:`run_benchmarks` runs them.
ENTRIES: dict[str, Callable[[BenchConfig, Log], list[Timing]]] = {}


def entry(name: str):
    """Register ``fn(cfg, log) -> list[Timing]`` as the benchmark entry ``name`` (a decorator)."""

    def add(fn):
        ENTRIES[name] = fn
        return fn

    return add


def chain_urdf(n: int, *, link_length: float = 0.25, mass: float = 2.0) -> str:
    """URDF text of a synthetic n-joint serial arm (revolute joints about z, y, y, z, y, y, ...).

    Each link is a 0.25 m solid cylinder along z, its mass falling from ``mass`` by 10% per link; effort limits
    of 10 kN m so that no reference is refused as infeasible.
    """
    n = val.integer("n", n, low=1)
    parts = ['<?xml version="1.0"?>', f'<robot name="chain{n}">', '  <link name="base"/>']
    parent = "base"
    for i in range(n):
        m = mass * 0.9**i
        r = 0.04
        ixx = m * (3 * r**2 + link_length**2) / 12.0
        izz = 0.5 * m * r**2
        axis = "0 0 1" if i % 3 == 0 else "0 1 0"
        z = 0.0 if i == 0 else link_length
        parts += [
            f'  <joint name="j{i + 1}" type="revolute">',
            f'    <parent link="{parent}"/><child link="l{i + 1}"/>',
            f'    <origin xyz="0 0 {z}" rpy="0 0 0"/><axis xyz="{axis}"/>',
            '    <limit lower="-3.0" upper="3.0" effort="10000" velocity="10"/>',
            "  </joint>",
            f'  <link name="l{i + 1}">',
            f'    <inertial><origin xyz="0 0 {link_length / 2}" rpy="0 0 0"/><mass value="{m:.6f}"/>',
            f'      <inertia ixx="{ixx:.8f}" iyy="{ixx:.8f}" izz="{izz:.8f}" ixy="0" ixz="0" iyz="0"/></inertial>',
            "  </link>",
        ]
        parent = f"l{i + 1}"
    parts += [
        '  <joint name="tool_joint" type="fixed">',
        f'    <parent link="{parent}"/><child link="tool"/><origin xyz="0 0 {link_length}" rpy="0 0 0"/>',
        "  </joint>",
        '  <link name="tool"/>',
        "</robot>",
    ]
    return "\n".join(parts) + "\n"


def write_chain(n: int, folder: str | Path) -> Path:
    """Write :func:`chain_urdf` ``(n)`` as ``folder/chain<n>.urdf`` and return its path."""
    path = Path(folder) / f"chain{n}.urdf"
    path.write_text(chain_urdf(n))
    return path


def closed_loop(robot: str, controller: str, *, payload: float = 0.0, duration: float | None = None):
    """Build the default set-up for ``robot`` and ``controller`` and run it once: (setup, result)."""
    setup = build(SimulationSettings(robot=robot, controller=controller, payload=payload, duration=duration))
    result = simulate(setup.controller, setup.plant, setup.reference)
    return setup, result


def replay_steps(setup: Setup, result, delay: int = 0) -> np.ndarray:
    """Times [s] of one control period at every step of ``result``, fed the states and torques it recorded: the
    controller's part of :func:`pinadapt.simulate`'s period, ``compute_into(k, x, ff, fb)`` (its form of
    ``compute(k, q, v)``) then ``observe(k, tau)``.

    With ``delay`` = D the controller at step k gets the state recorded at step k - D (step 0's for k < D), as in a
    run with that delay (:func:`pinadapt.simulate`).
    """
    c, ref = setup.controller, setup.reference
    X, tau = np.hstack((result.q, result.v)), result.tau
    X.flags.writeable = False  # as the loop hands it
    steps = result.steps
    c.reset(ref)
    fill = filler(c)
    ff, fb = np.empty((2, steps, tau.shape[1]))
    out = np.full(steps, np.nan)
    perf = time.perf_counter
    enabled = gc.isenabled()
    gc.disable()
    try:
        for k in range(steps):
            j = k - delay if k > delay else 0
            xk, tk, fk, bk = X[j], tau[k], ff[k], fb[k]
            t0 = perf()
            fill(k, xk, fk, bk)
            c.observe(k, tk)
            out[k] = perf() - t0
    except (PinadaptError, np.linalg.LinAlgError):
        pass
    finally:
        if enabled:
            gc.enable()
    return out[np.isfinite(out)]


def replay_plant(setup: Setup, result) -> np.ndarray:
    """Times [s] of one plant period at every step of ``result``, fed the torques it commanded, in the closed loop's
    form (:meth:`pinadapt.Plant.step_into`, writing into rows of records like the run's)."""
    plant, ref = setup.plant, setup.reference
    plant.reset(ref.q[0], ref.v[0])
    cmd = result.tau_cmd
    steps = result.steps
    X = np.empty((steps + 1, plant.state.shape[0]))
    X[0] = plant.state
    tau, sat = np.empty((steps, cmd.shape[1])), np.zeros((steps, cmd.shape[1]), dtype=bool)
    out = np.empty(steps)
    perf = time.perf_counter
    step_into = plant.step_into
    enabled = gc.isenabled()
    gc.disable()
    try:
        for k in range(steps):
            tk, xk = cmd[k], X[k + 1]
            t0 = perf()
            step_into(tk, xk, tau, sat, k)
            out[k] = perf() - t0
    finally:
        if enabled:
            gc.enable()
    return out


def bench_robot(
    robot: str,
    controllers: Sequence[str],
    cfg: BenchConfig,
    *,
    label: str | None = None,
    n_joints: int | None = None,
    log: Callable[[str], None] = lambda s: None,
) -> list[Timing]:
    """Floors, per-step, reset, plant-step and simulation figures of ``controllers`` on one robot.

    The floors are sampled in blocks before each controller's benchmarks and after the last one, so that they
    span the same stretch of time as the figures they are compared with (the machine's load drifts); each ratio
    is taken against the median of all their samples.
    """
    label = label or robot
    payload = cfg.payload.get(label, 0.0)
    out: list[Timing] = []
    measured: list[tuple[Timing, Callable[[dict[str, float]], float | None]]] = []  # figure, its floor
    floor_fns: dict[str, Callable[[], object]] = {}
    floor_samples: dict[str, list[np.ndarray]] = {}
    block = max(1, cfg.floor_reps // (len(controllers) + 1))
    n = None

    def sample_floors() -> None:
        for key, fn in floor_fns.items():
            floor_samples.setdefault(key, []).append(time_calls(fn, block, max(1, block // 10)))

    plant_done = False
    for name in controllers:
        if name not in CONTROLLERS:
            note = f"controller {name!r} is not registered in CONTROLLERS"
            out += [missing(f"{kind}/{name}/{label}", note) for kind in ("step", "reset", "sim")]
            continue
        log(f"  {name} on {label}")
        try:
            setup, result = closed_loop(robot, name, payload=payload, duration=cfg.duration)
        except PinadaptError as exc:
            note = f"could not run: {exc}"
            out += [missing(f"{kind}/{name}/{label}", note) for kind in ("step", "reset", "sim")]
            continue
        n = setup.nominal.nv
        N = setup.reference.steps
        note = f"diverged: {result.reason}" if result.diverged else ""
        if not floor_fns:
            floor_fns = floor_functions(setup)
        sample_floors()
        sf, rf = STEP_FLOOR.get(name), RESET_FLOOR.get(name)
        # per step: replays of the recorded run
        for _ in range(cfg.warmup):
            replay_steps(setup, result)
        samples = np.concatenate([replay_steps(setup, result) for _ in range(cfg.replays)])
        t = summarize(f"step/{name}/{label}", samples, n=n, note=note)

        def step_floor(f: dict[str, float], sf: str | None = sf) -> float | None:
            return f.get(sf) if sf else None

        measured.append((t, step_floor))
        # reset: everything that depends only on the reference
        t = summarize(
            f"reset/{name}/{label}", time_calls(partial(setup.controller.reset, setup.reference), cfg.resets), n=n
        )

        def reset_floor(f: dict[str, float], rf: str | None = rf, N: int = N) -> float | None:
            return (N + 1) * f[rf] if rf else None

        measured.append((t, reset_floor))
        if not plant_done:
            for _ in range(cfg.warmup):
                replay_plant(setup, result)
            s = np.concatenate([replay_plant(setup, result) for _ in range(cfg.replays)])
            measured.append((summarize(f"plant-step/{label}", s, n=n), itemgetter("rk4")))
            plant_done = True
        # the whole run, reset included: floor(reset) + N (floor(step) + floor(rk4))
        t = summarize(
            f"sim/{name}/{label}",
            time_calls(partial(simulate, setup.controller, setup.plant, setup.reference), cfg.sims),
            n=n,
            note=note,
        )

        def sim_floor(f: dict[str, float], sf: str | None = sf, rf: str | None = rf, N: int = N) -> float | None:
            if sf is None:
                return None
            return ((N + 1) * f[rf] if rf else 0.0) + N * (f[sf] + f["rk4"])

        measured.append((t, sim_floor))
        if name == "pd":  # the same loop with nothing but the floor's calls and the arithmetic between them
            try:
                bare = bare_pd_loop(setup)
            except ValueError as exc:
                out.append(missing(f"bare/pd/{label}", str(exc)))
            else:
                note = "the floor's calls, the PD arithmetic and the RK4 kernel; no records, checks or clipping"
                measured.append((summarize(f"bare/pd/{label}", time_calls(bare, cfg.sims), n=n, note=note), sim_floor))
    if floor_fns:
        sample_floors()
    floors: dict[str, float] = {}
    for key, blocks in floor_samples.items():
        t = summarize(f"floor/{key}/{label}", np.concatenate(blocks), n=n)
        assert t.median_us is not None  # every block holds at least one sample
        floors[key] = t.median_us
        out.append(t)
    out += [t.with_floor(floor_of(floors)) for t, floor_of in measured]
    return out


def paper_command() -> list[str] | None:
    """The command line of ``pinadapt paper``, or None when that subcommand does not exist yet."""
    import importlib.util

    try:
        if importlib.util.find_spec("pinadapt.cli.paper") is None:
            return None
    except ModuleNotFoundError:
        return None
    return [sys.executable, "-m", "pinadapt", "paper", "--no-progress"]


def bench_paper(timeout: float, repeat: int = 1, args: Sequence[str] = ()) -> Timing:
    """Wall time of ``pinadapt paper`` in a subprocess (in a scratch folder, with the same thread limits)."""
    cmd = paper_command()
    if cmd is None:
        return missing("paper", "`pinadapt paper` does not exist yet (no pinadapt.cli.paper)")
    times = []
    for _ in range(repeat):
        with tempfile.TemporaryDirectory(prefix="pinadapt-bench-paper-") as tmp:
            t0 = time.perf_counter()
            try:
                proc = subprocess.run([*cmd, *args], cwd=tmp, capture_output=True, text=True, timeout=timeout)
            except subprocess.TimeoutExpired:
                return missing("paper", f"timed out after {timeout:g} s")
            dt = time.perf_counter() - t0
        if proc.returncode != 0:
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or [""]
            return missing("paper", f"exit status {proc.returncode}: {tail[0]}")
        times.append(dt)
    return summarize("paper", times, note=" ".join(["pinadapt", "paper", *args]))


@entry("robots")
def bench_robots(cfg: BenchConfig, log: Log) -> list[Timing]:
    """Every controller of ``cfg`` on every named robot."""
    out: list[Timing] = []
    for robot in cfg.robots:
        log(f"robot {robot}")
        out += bench_robot(robot, cfg.controllers, cfg, log=log)
    return out


@entry("scaling")
def bench_scaling(cfg: BenchConfig, log: Log) -> list[Timing]:
    """The scaling controllers on synthetic chains of ``cfg.scaling_n`` joints."""
    out: list[Timing] = []
    if cfg.scaling_n:
        with tempfile.TemporaryDirectory(prefix="pinadapt-bench-chain-") as tmp:
            for n in cfg.scaling_n:
                path = write_chain(n, tmp)
                log(f"chain of {n} joints")
                out += bench_robot(str(path), cfg.scaling_controllers, cfg, label=f"chain{n}", log=log)
    return out


@entry("paper")
def bench_paper_entry(cfg: BenchConfig, log: Log) -> list[Timing]:
    """``pinadapt paper`` as a subprocess, when ``cfg.paper``."""
    if not cfg.paper:
        return []
    log("pinadapt paper")
    return [bench_paper(cfg.paper_timeout)]


def entries_to_run(cfg: BenchConfig) -> list[str]:
    """The names of the entries :func:`run_benchmarks` runs on ``cfg``, in order."""
    return [name for name in ENTRIES if name not in cfg.skip]


def run_benchmarks(cfg: BenchConfig | None = None, *, threads: int = 1, progress: Progress | None = None) -> dict:
    """Run every entry of :data:`ENTRIES` on ``cfg`` with ``threads`` BLAS threads.

    ``progress`` counts one item per entry (its total: ``len(entries_to_run(cfg))``) and shows what each entry
    is timing as its messages; None runs silently.

    Returns
    -------
    dict : ``{"machine": {...}, "results": [{"name", "median_us", "p90_us", "samples", "floor_us"?, "ratio"?}]}``,
    the ``bench.json`` schema.
    """
    cfg = cfg or BenchConfig()
    blas = limit_blas_threads(threads)
    machine = machine_info(blas)
    results: list[Timing] = []
    t_start = time.perf_counter()
    log: Log = progress.message if progress is not None else (lambda s: None)
    for name in entries_to_run(cfg):
        results += ENTRIES[name](cfg, log)
        if progress is not None:
            progress.step(name)
    machine["load_average_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    machine["bench_wall_s"] = time.perf_counter() - t_start
    machine["config"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()}
    return {"machine": machine, "results": [t.to_dict() for t in results]}
