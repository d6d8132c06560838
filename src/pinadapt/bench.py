"""Benchmarks: control-step latency, plant and simulation speed, growth with n, against the Pinocchio floor.

Run on demand (``pinadapt bench --json bench.json``), never as a timed unit test. Every figure is a median (and a
90th percentile) over repetitions after a warm-up, in microseconds, with the garbage collector off while timing:

``step/<controller>/<robot>``
    one control step, ``compute(k, q, v)`` then ``observe(k, tau)``, replayed along a recorded closed-loop run (the
    same inputs the controller saw in the simulation, so the RLS evolves exactly as it did there).
``reset/<controller>/<robot>``
    ``reset(reference)``: everything precomputed from the reference (nominal torques, linearization, the backward
    Riccati pass of Eqs. (18)-(19)).
``plant-step/<robot>``
    one RK4 period of the true plant, replaying the recorded torques.
``sim/<controller>/<robot>``
    the wall time of :func:`pinadapt.simulate` over the whole run (1 s at 1 kHz), reset included.
``paper``
    the wall time of the ``pinadapt paper`` command, in a subprocess.
``campaign/<how>``
    the wall time per case of a small campaign (:mod:`pinadapt.campaign.scaling`) with 1 worker, 2 local workers
    and a 2-worker Dask cluster on 127.0.0.1; ``floor_us`` is the seconds inside the runs per case and worker, the
    notes give the speed-ups over 1 worker and the machinery's overhead (drawing, scheduling, recording).
``floor/<what>/<robot>``
    the bare calls a step cannot avoid, timed in the same run: one RNEA, one ABA, the four ABA of an RK4 period,
    the RLS update (Eqs. 14-15) and the gain (Eq. 23) each written as the obvious numpy expressions, one
    linearization (RNEA + ``computeABADerivatives``). A result with a floor carries ``floor_us`` and
    ``ratio = median_us / floor_us``.

The floor of a simulation is ``floor(reset) + N (floor(step) + floor(rk4))``; that of a reset is ``N + 1`` times
the per-sample floor (one RNEA, or one linearization for the analytic controllers).
"""

from __future__ import annotations

import ctypes
import gc
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import pinocchio as pin

from . import validation as val
from .closed_loop import Setup, SimulationSettings, build, simulate
from .controllers import CONTROLLERS
from .exceptions import PinadaptError, UnknownNameError

#: Controllers benchmarked by default (those not registered are reported as missing).
CONTROLLER_NAMES = ("pd", "adaptive", "onestep-analytic", "tvlqr-analytic", "adaptive-residual")
#: Arms of the per-step benchmark: the paper's PUMA (n = 3), a UR5 (n = 6) and a Panda (n = 7).
ROBOTS = ("puma3", "ur5", "panda")
#: Joint counts of the synthetic chains of the scaling benchmark.
SCALING_N = (3, 4, 5, 6, 7, 12)
#: Controllers timed on the synthetic chains.
SCALING_CONTROLLERS = ("pd", "adaptive", "tvlqr-analytic", "adaptive-residual")
#: Environment variables that cap the BLAS/OpenMP thread pools.
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")


# ---------------------------------------------------------------------------------------------------- machine
def limit_blas_threads(threads: int = 1) -> dict:
    """Cap the BLAS thread pools of this process (and of its subprocesses) at ``threads``, and report them.

    Threaded OpenBLAS gains nothing on the tiny matrices of a control step, and when another process keeps a core
    busy its threads wait for each other: on this 2-core machine, with one CPU-bound process beside it, the reset
    of ``onestep-analytic`` on the PUMA took 1.56 s with two threads against 0.17 s with one (0.053 s either way
    on an idle machine). The cap is :func:`pinadapt.blas.limit_blas_threads` (which every ``pinadapt`` command
    applies); the environment variables are set too, for subprocesses, and each library's own
    ``*_get_num_threads`` reports what it runs with.

    Returns
    -------
    dict : ``threads``, ``env``, ``method`` and the libraries with their thread counts after the call.
    """
    from .blas import limit_blas_threads as _limit

    threads = val.integer("threads", threads, low=1)
    for name in THREAD_ENV:
        os.environ[name] = str(threads)
    _limit(threads)
    return {
        "threads": threads,
        "env": {k: os.environ[k] for k in THREAD_ENV},
        "method": "pinadapt.blas (OpenBLAS *_set_num_threads through ctypes)",
        "libraries": blas_threads(),
    }


def blas_threads() -> list[dict]:
    """The OpenBLAS libraries loaded in this process (found in ``/proc/self/maps``) and their thread counts."""
    try:
        with open("/proc/self/maps") as fh:
            paths = sorted({line.split()[-1] for line in fh if "openblas" in line.lower()})
    except OSError:
        return []
    out = []
    for path in (p for p in paths if p.startswith("/")):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads", "openblas_get_num_threads"):
            getter = getattr(lib, name, None)
            if getter is not None:
                out.append({"library": Path(path).name, "threads": int(getter())})
                break
    return out


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info(blas: dict | None = None) -> dict:
    """A description of the machine and the software: CPU, cores, load, Python, numpy, scipy, Pinocchio, BLAS."""
    import scipy

    from . import __version__

    try:
        affinity = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        affinity = None
    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    return {
        "description": f"{_cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"numpy {np.__version__}, Pinocchio {pin.__version__}",
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "cores_available": affinity,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "pinocchio": pin.__version__,
        "pinadapt": __version__,
        "blas": blas if blas is not None else {"threads": None, "env": {k: os.environ.get(k) for k in THREAD_ENV}},
        "load_average": load,
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


# ---------------------------------------------------------------------------------------------------- timing
@dataclass
class Timing:
    """One benchmark figure [us]: median and 90th percentile over ``samples`` timed repetitions."""

    name: str
    median_us: float | None
    p90_us: float | None
    samples: int
    floor_us: float | None = None
    ratio: float | None = None
    n: int | None = None
    note: str = ""

    def with_floor(self, floor_us: float | None) -> Timing:
        if floor_us is None or self.median_us is None or not floor_us > 0:
            return self
        return replace(self, floor_us=floor_us, ratio=self.median_us / floor_us)

    def to_dict(self) -> dict:
        d = asdict(self)
        for key in ("floor_us", "ratio", "n"):
            if d[key] is None:
                del d[key]
        if not d["note"]:
            del d["note"]
        return d


def summarize(name: str, seconds: Iterable[float], *, n: int | None = None, note: str = "") -> Timing:
    """Median and p90 [us] of per-call times [s]."""
    s = np.asarray(list(seconds), dtype=float) * 1e6
    if s.size == 0:
        return Timing(name, None, None, 0, n=n, note=note or "no samples")
    return Timing(name, float(np.median(s)), float(np.percentile(s, 90)), int(s.size), n=n, note=note)


def missing(name: str, note: str) -> Timing:
    """A figure that could not be measured, with the reason."""
    return Timing(name, None, None, 0, note=note)


def time_calls(fn: Callable[[], object], repeat: int, warmup: int = 1, number: int = 1) -> np.ndarray:
    """Per-call times [s] of ``fn``: ``warmup`` untimed calls, then ``repeat`` samples of ``number`` calls each."""
    repeat = val.integer("repeat", repeat, low=1)
    number = val.integer("number", number, low=1)
    for _ in range(warmup):
        fn()
    out = np.empty(repeat)
    perf = time.perf_counter
    enabled = gc.isenabled()
    gc.disable()
    try:
        for i in range(repeat):
            t0 = perf()
            for _ in range(number):
                fn()
            out[i] = (perf() - t0) / number
    finally:
        if enabled:
            gc.enable()
    return out


# ---------------------------------------------------------------------------------------------------- settings
@dataclass
class BenchConfig:
    """What to run and how often.

    Attributes
    ----------
    robots : arms of the per-step benchmarks.
    controllers : controllers benchmarked (unregistered ones are reported as missing).
    replays : timed closed-loop replays per controller (each of N steps) after ``warmup`` untimed ones.
    resets, sims : timed repetitions of ``reset`` and of a whole simulation (after one warm-up).
    floor_reps : timed repetitions of each floor call (after ``floor_reps // 10`` warm-up calls).
    scaling_n : joint counts of the synthetic chains (empty: no scaling benchmark).
    paper : time ``pinadapt paper``; ``paper_timeout`` [s].
    duration : length of a run [s] (None: the motion's 1 s; shorter only for smoke tests).
    """

    robots: tuple[str, ...] = ROBOTS
    controllers: tuple[str, ...] = CONTROLLER_NAMES
    replays: int = 5
    warmup: int = 1
    resets: int = 5
    sims: int = 5
    floor_reps: int = 5000
    scaling_n: tuple[int, ...] = SCALING_N
    scaling_controllers: tuple[str, ...] = SCALING_CONTROLLERS
    paper: bool = True
    paper_timeout: float = 900.0
    duration: float | None = None
    payload: dict = field(default_factory=lambda: {"puma3": 2.3})
    campaign: bool = True
    campaign_dask: bool = True

    def __post_init__(self) -> None:
        # Refuse a bad value before any timing (unregistered controllers stay: they are reported as missing).
        from .model import available_robots

        for r in self.robots:
            if r not in available_robots() and not (Path(r).suffix or "/" in r):
                raise UnknownNameError("robot", r, available_robots())
        self.replays = val.integer("replays", self.replays, low=1)
        self.scaling_n = tuple(val.integer("scaling n", n, low=1) for n in self.scaling_n)
        if self.duration is not None:
            self.duration = val.positive("duration", self.duration)

    @classmethod
    def quick(cls, **overrides) -> BenchConfig:
        """Few repetitions (a rough look in well under a minute, without ``pinadapt paper``)."""
        base = {"replays": 1, "resets": 1, "sims": 1, "floor_reps": 500, "paper": False, "campaign": False}
        return cls(**{**base, **overrides})


# ---------------------------------------------------------------------------------------------------- robots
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


# ---------------------------------------------------------------------------------------------------- pieces
def closed_loop(robot: str, controller: str, *, payload: float = 0.0, duration: float | None = None):
    """Build the default set-up for ``robot`` and ``controller`` and run it once: (setup, result)."""
    setup = build(SimulationSettings(robot=robot, controller=controller, payload=payload, duration=duration))
    result = simulate(setup.controller, setup.plant, setup.reference)
    return setup, result


def replay_steps(setup: Setup, result) -> np.ndarray:
    """Times [s] of ``compute`` + ``observe`` at every step of ``result``, fed the states and torques it recorded."""
    c, ref = setup.controller, setup.reference
    q, v, tau = result.q, result.v, result.tau
    steps = result.steps
    c.reset(ref)
    out = np.full(steps, np.nan)
    perf = time.perf_counter
    enabled = gc.isenabled()
    gc.disable()
    try:
        for k in range(steps):
            qk, vk, tk = q[k], v[k], tau[k]
            t0 = perf()
            c.compute(k, qk, vk)
            c.observe(k, tk)
            out[k] = perf() - t0
    except (PinadaptError, np.linalg.LinAlgError):
        pass
    finally:
        if enabled:
            gc.enable()
    return out[np.isfinite(out)]


def replay_plant(setup: Setup, result) -> np.ndarray:
    """Times [s] of one plant period at every step of ``result``, fed the torques it commanded."""
    plant, ref = setup.plant, setup.reference
    plant.reset(ref.q[0], ref.v[0])
    cmd = result.tau_cmd
    out = np.empty(result.steps)
    perf = time.perf_counter
    enabled = gc.isenabled()
    gc.disable()
    try:
        for k in range(result.steps):
            tk = cmd[k]
            t0 = perf()
            plant.step(tk)
            out[k] = perf() - t0
    finally:
        if enabled:
            gc.enable()
    return out


def floor_functions(setup: Setup, seed: int = 0) -> dict[str, Callable[[], object]]:
    """The bare calls of one step, each a closure over realistic arguments (a mid-run reference sample).

    ``rnea``, ``aba``: one Pinocchio call; ``rk4``: the four ABA of an RK4 period; ``linearize``: RNEA and
    ``computeABADerivatives``; ``rls``: Eqs. (14)-(15) as numpy expressions; ``gain``: Eq. (23) and Eq. (22);
    ``adaptive``: ``rls`` then ``gain``; ``feedback``: dx and -K dx (the analytic controllers' step);
    ``residual``: the adaptive-residual step (residual, its RLS update, -K x and the cancelling n x n solve).
    """
    robot = setup.nominal
    model, data = robot.model, robot.model.createData()
    ref = setup.reference
    k = len(ref.t) // 2
    q, v, a = ref.q[k].copy(), ref.v[k].copy(), ref.a[k].copy()
    tau = pin.rnea(model, data, q, v, a).copy()
    n = robot.nv
    rng = np.random.default_rng(seed)
    # RLS state: Theta (3n, 2n), P (3n, 3n) SPD, regressor phi (3n,), measured y (2n,); forgetting r.
    Theta = np.vstack((0.5 * np.eye(2 * n), np.hstack((np.zeros((n, n)), np.eye(n)))))
    G = rng.normal(size=(3 * n, 3 * n))
    P = 10.0 * np.eye(3 * n) + G @ G.T
    phi, y, r = rng.normal(size=3 * n), rng.normal(size=2 * n), 0.95
    # Gain: A (2n, 2n), B (2n, n), Q = 0.1 I, R = 1e-6 I, x (2n,).
    A = Theta[: 2 * n].T.copy()
    B = Theta[2 * n :].T.copy()
    Q, R, x = 0.1 * np.eye(2 * n), 1e-6 * np.eye(n), rng.normal(size=2 * n)
    K = rng.normal(size=(n, 2 * n))
    qd, vd = ref.q[k], ref.v[k]
    aba, rnea = pin.aba, pin.rnea

    def f_rnea():
        return rnea(model, data, q, v, a)

    def f_aba():
        return aba(model, data, q, v, tau)

    def f_rk4():
        aba(model, data, q, v, tau)
        aba(model, data, q, v, tau)
        aba(model, data, q, v, tau)
        return aba(model, data, q, v, tau)

    def f_linearize():
        rnea(model, data, q, v, a)
        return pin.computeABADerivatives(model, data, q, v, tau)

    def f_rls():
        Pphi = P @ phi
        g = Pphi / (phi @ Pphi + r)
        err = Theta.T @ phi - y
        return Theta - np.outer(g, err), (P - np.outer(g, Pphi)) / r  # Eqs. (14), (15)

    def f_gain():
        QB = Q @ B
        return -np.linalg.solve(R + B.T @ QB, QB.T @ A) @ x  # Eqs. (23), (22)

    def f_adaptive():
        f_rls()
        return f_gain()

    def f_feedback():
        return -K @ np.concatenate((q - qd, v - vd))

    # adaptive-residual (B correction): residual RLS on phi = [1; tau / tau_s] (n + 1,) with 2n outputs, TV-LQ
    # feedback and the cancelling input du_c = -(B_e' P B_e)^-1 B_e' P c_e, all from precomputed A, B, K, P(k+1).
    # The fewest numpy expressions the arithmetic needs: the RLS state is one array [Theta'; P] (2n + n + 1, n + 1),
    # so one product gives Theta' phi and P phi, and one rank-one update corrects both (Eqs. 14-15).
    m = n + 1
    TP = np.vstack((1e-3 * rng.normal(size=(2 * n, m)), np.eye(m)))
    phi_r = rng.normal(size=m)
    P_next = np.eye(2 * n) + 0.1 * (G[: 2 * n, : 2 * n] @ G[: 2 * n, : 2 * n].T)
    IAB = np.hstack((np.eye(2 * n), -A, -B))  # residual y = [I -A -B] [x; x_prev; du_prev]
    xz = rng.normal(size=5 * n)
    PhiA = np.vstack((np.zeros(n + 1), np.hstack((np.diag(1.0 / (np.abs(tau) + 1.0)), np.zeros((n, 1))))))
    PhiA[:, n] = phi_r  # (m, n + 1): [B_e, c_e] = Theta_c' PhiA + [B, 0]
    B0 = np.hstack((B, np.zeros((2 * n, 1))))
    solve1 = getattr(getattr(np.linalg, "_umath_linalg", None), "solve1", np.linalg.solve)  # numpy's own kernel

    def f_residual():
        y = IAB.dot(xz)
        w = TP.dot(phi_r)
        w[: 2 * n] -= y
        ws = w / math.sqrt(phi_r.dot(w[2 * n :]) + r)
        TPn = TP - ws[:, None].dot(ws[None, 2 * n :])  # Eqs. (14)-(15), before the division of P by r
        du_fb = -K.dot(x)  # Eq. (17)
        E = TPn[: 2 * n].dot(PhiA)
        E += B0
        M = E.T.dot(P_next.dot(E))
        return du_fb - solve1(M[:n, :n], M[:n, n])

    return {
        "rnea": f_rnea,
        "aba": f_aba,
        "rk4": f_rk4,
        "linearize": f_linearize,
        "rls": f_rls,
        "gain": f_gain,
        "adaptive": f_adaptive,
        "feedback": f_feedback,
        "residual": f_residual,
    }


#: Which floor a controller's step and reset are measured against (per sample for the reset).
STEP_FLOOR = {
    "pd": "rnea",
    "adaptive": "adaptive",
    "onestep-analytic": "feedback",
    "tvlqr-analytic": "feedback",
    "adaptive-residual": "residual",
}
RESET_FLOOR = {
    "adaptive": "rnea",
    "onestep-analytic": "linearize",
    "tvlqr-analytic": "linearize",
    "adaptive-residual": "linearize",
}


# ---------------------------------------------------------------------------------------------------- suites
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
        measured.append((t, lambda f, sf=sf: f.get(sf)))
        # reset: everything that depends only on the reference
        ref = setup.reference
        t = summarize(
            f"reset/{name}/{label}", time_calls(lambda c=setup.controller, r=ref: c.reset(r), cfg.resets), n=n
        )
        measured.append((t, lambda f, rf=rf, N=N: (N + 1) * f[rf] if rf else None))
        if not plant_done:
            for _ in range(cfg.warmup):
                replay_plant(setup, result)
            s = np.concatenate([replay_plant(setup, result) for _ in range(cfg.replays)])
            measured.append((summarize(f"plant-step/{label}", s, n=n), lambda f: f["rk4"]))
            plant_done = True
        # the whole run, reset included: floor(reset) + N (floor(step) + floor(rk4))
        t = summarize(
            f"sim/{name}/{label}",
            time_calls(lambda s=setup: simulate(s.controller, s.plant, s.reference), cfg.sims),
            n=n,
            note=note,
        )

        def sim_floor(f, sf=sf, rf=rf, N=N):
            if sf is None:
                return None
            return ((N + 1) * f[rf] if rf else 0.0) + N * (f[sf] + f["rk4"])

        measured.append((t, sim_floor))
    if floor_fns:
        sample_floors()
    floors: dict[str, float] = {}
    for key, blocks in floor_samples.items():
        t = summarize(f"floor/{key}/{label}", np.concatenate(blocks), n=n)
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


def bench_campaign(*, dask: bool = True, log: Callable[[str], None] = lambda s: None) -> list[Timing]:
    """``campaign/<how>``: wall time per case of :data:`pinadapt.campaign.scaling.BENCH_SPEC` with 1 worker,
    2 local workers and a 2-worker Dask cluster, against the seconds inside the runs (``floor_us``); the notes give
    the speed-ups over 1 worker and the machinery's overhead per case."""
    from .campaign.scaling import measure

    got = measure(dask=dask, log=log)
    one = got["1-worker"]
    out = []
    for key, r in got.items():
        per_case = r["wall_s"] / r["cases"] * 1e6
        note = f"{r['cases']} cases, {r['cases_per_s']:.2f} cases/s"
        if key == "1-worker":
            note += f"; machinery overhead {r['overhead_fraction']:.1%} of the simulation time (target < 5%)"
        else:
            target = 1.8 if key == "2-workers" else 1.7
            note += f"; speed-up {one['wall_s'] / r['wall_s']:.2f}x over 1 worker (target >= {target:g}x)"
        out.append(
            Timing(f"campaign/{key}", per_case, per_case, 1, note=note).with_floor(
                r["sim_s"] / r["cases"] * 1e6 / (1 if key == "1-worker" else 2)
            )
        )
    return out


def run_benchmarks(
    cfg: BenchConfig | None = None, *, threads: int = 1, log: Callable[[str], None] = lambda s: None
) -> dict:
    """Run every benchmark of ``cfg`` with ``threads`` BLAS threads.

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
    for robot in cfg.robots:
        log(f"robot {robot}")
        results += bench_robot(robot, cfg.controllers, cfg, log=log)
    if cfg.scaling_n:
        with tempfile.TemporaryDirectory(prefix="pinadapt-bench-chain-") as tmp:
            for n in cfg.scaling_n:
                path = write_chain(n, tmp)
                log(f"chain of {n} joints")
                results += bench_robot(str(path), cfg.scaling_controllers, cfg, label=f"chain{n}", log=log)
    if cfg.paper:
        log("pinadapt paper")
        results.append(bench_paper(cfg.paper_timeout))
    if cfg.campaign:
        results += bench_campaign(dask=cfg.campaign_dask, log=log)
    machine["load_average_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    machine["bench_wall_s"] = time.perf_counter() - t_start
    machine["config"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()}
    return {"machine": machine, "results": [t.to_dict() for t in results]}


# ---------------------------------------------------------------------------------------------------- output
def result_map(report: dict) -> dict[str, dict]:
    """Results of a report by name."""
    return {r["name"]: r for r in report["results"]}


def format_table(report: dict, *, markdown: bool = False) -> str:
    """The results as a text (or markdown) table: name, median, p90, floor, ratio [us]."""

    def num(x, fmt="{:.1f}"):
        return "" if x is None else fmt.format(x)

    rows = [
        (
            r["name"],
            num(r["median_us"]),
            num(r["p90_us"]),
            num(r.get("floor_us")),
            num(r.get("ratio"), "{:.2f}"),
            r.get("note", ""),
        )
        for r in report["results"]
    ]
    head = ("name", "median [us]", "p90 [us]", "floor [us]", "ratio", "note")
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * 4 + ["---"]) + "|"]
        lines += ["| " + " | ".join(row) + " |" for row in rows]
        return "\n".join(lines)
    w = [max(len(row[i]) for row in [head, *rows]) for i in range(5)]
    fmt = f"{{:<{w[0]}}}  {{:>{w[1]}}}  {{:>{w[2]}}}  {{:>{w[3]}}}  {{:>{w[4]}}}  {{}}"
    return "\n".join(fmt.format(*row).rstrip() for row in [head, *rows])


def scaling_points(report: dict, prefix: str) -> tuple[np.ndarray, np.ndarray]:
    """(n, median_us) of the synthetic-chain results named ``<prefix>/chain<n>``, sorted by n."""
    pts = []
    for r in report["results"]:
        name = r["name"]
        if name.startswith(prefix + "/chain") and r["median_us"] is not None:
            pts.append((int(name.rsplit("chain", 1)[1]), r["median_us"]))
    pts.sort()
    return np.array([p[0] for p in pts], dtype=int), np.array([p[1] for p in pts], dtype=float)


def plot_scaling(report: dict, path: str | Path) -> Path:
    """Log-log figure of the per-call cost against the number of joints (synthetic chains; named arms as marks)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .plots import save_figure

    series = [
        ("step/adaptive", "adaptive step (Eqs. 14-15, 23)", "C0", "-"),
        ("floor/adaptive", "floor: RLS + gain as numpy expressions", "C0", ":"),
        ("step/adaptive-residual", "adaptive-residual step", "C4", "-"),
        ("step/pd", "PD computed-torque step", "C1", "-"),
        ("plant-step", "plant RK4 period", "C2", "-"),
        ("floor/rk4", "floor: 4 ABA", "C2", ":"),
        ("floor/rnea", "floor: 1 RNEA", "C3", ":"),
    ]
    arms = {"puma3": ("o", "PUMA (3)"), "ur5": ("s", "UR5 (6)"), "panda": ("^", "Panda (7)")}
    res = result_map(report)
    fig = Figure(figsize=(9.0, 4.8))  # Agg canvas, no pyplot: the caller's backend is left alone
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for prefix, label, color, style in series:
        n, us = scaling_points(report, prefix)
        if n.size:
            ax.plot(n, us, style, color=color, marker=".", label=label)
        for arm, (marker, _) in arms.items():
            r = res.get(f"{prefix}/{arm}")
            if r and r["median_us"] is not None and r.get("n"):
                ax.plot([r["n"]], [r["median_us"]], marker, color=color, mfc="none", ms=7)
    for _, (marker, label) in arms.items():
        ax.plot([], [], marker, color="k", mfc="none", label=label)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ticks = sorted({n for p, *_ in series for n in scaling_points(report, p)[0]})
    if ticks:
        ax.set_xticks(ticks)
        ax.set_xticklabels([str(t) for t in ticks])
        ax.minorticks_off()
    ax.set_xlabel("joints n (synthetic chains; hollow marks: real arms)")
    ax.set_ylabel("median time per call [us]")
    ax.set_title("Cost per sampling period against n")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    return save_figure(fig, path, dpi=120)  # atomic: a temporary file beside it, then a rename


def growth_exponent(report: dict, prefix: str) -> float | None:
    """Least-squares slope of log(median) against log(n) over the synthetic chains (cost ~ n^slope)."""
    n, us = scaling_points(report, prefix)
    if n.size < 2:
        return None
    return float(np.polyfit(np.log(n), np.log(us), 1)[0])


__all__ = [
    "BenchConfig",
    "bench_campaign",
    "CONTROLLER_NAMES",
    "ROBOTS",
    "SCALING_N",
    "Timing",
    "bench_paper",
    "blas_threads",
    "bench_robot",
    "chain_urdf",
    "closed_loop",
    "floor_functions",
    "format_table",
    "growth_exponent",
    "limit_blas_threads",
    "machine_info",
    "plot_scaling",
    "replay_plant",
    "replay_steps",
    "result_map",
    "run_benchmarks",
    "summarize",
    "time_calls",
    "write_chain",
]
