"""CPU time of the closed loop, the plant period and the reset against an older tree, alternated in one process.

The older tree's ``plant``, ``closed_loop``, ``linearization``, ``model`` (its ``mass_matrix`` and
``linearize_many``), ``controllers.base`` (its Riccati pass), ``controllers.analytic``, ``controllers.pd`` and
``controllers.adaptive`` are loaded beside this tree's from ``OLD/pinadapt`` (the rest of pinadapt is shared), and
every figure of ``pinadapt bench`` that they make (``sim/...``, ``reset/...``, ``plant-step/...`` as ``Plant.step``)
is timed for both, alternately, with ``time.process_time`` (which a shared machine's preemption does not inflate),
against the floors of ``pinadapt.bench.floor_functions`` timed in the same rounds; each figure is the least of its
rounds' samples (the one least disturbed by the other processes), and both trees' runs are checked equal bit for
bit. For this tree also ``bare/pd/...`` (the barest PD loop, :func:`pinadapt.bench.bare_pd_loop`) and the loop's
form of the plant period (``Plant.step_into``, as ``plant-step`` replays it now). ``--drake`` times instead the PD
loop of ``peer/drake/pd/puma3`` in Drake and in both trees (CPU and wall time).

Run: git archive <old commit> src | tar -x -C /tmp/old
     python scripts/speed_ab.py /tmp/old/src [--robots puma3,ur5,panda] [--controllers pd,...] [--rounds 7]
     python scripts/speed_ab.py /tmp/old/src --drake [--rounds 7]
     python scripts/speed_ab.py /tmp/old/src --cases       (the runs of CASES, every array compared)
"""

from __future__ import annotations

import argparse
import gc
import importlib.util
import sys
import time
from pathlib import Path

import numpy as np

import pinadapt
import pinadapt.closed_loop as new_cl
import pinadapt.controllers.analytic as an
from pinadapt.bench import bare_pd_loop, floor_functions, replay_plant
from pinadapt.bench.floors import RESET_FLOOR, STEP_FLOOR
from pinadapt.runs import SimulationSettings, build

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reset_comparison import cpu_seconds as cpu  # noqa: E402  (the scripts' one CPU-time helper)

MODULES = ("linearization", "plant", "model", "closed_loop", "controllers.base", "controllers.pd")
MODULES += ("controllers.adaptive", "controllers.analytic")


def load_old(src: Path) -> dict:
    """The older tree's modules, each as ``pinadapt._old_<name>`` in pinadapt's packages (relative imports shared)."""
    old = {}
    for name in MODULES:
        package = "pinadapt.controllers" if name.startswith("controllers.") else "pinadapt"
        short = name.split(".")[-1]
        spec = importlib.util.spec_from_file_location(
            f"{package}._old_{short}", src / "pinadapt" / (name.replace(".", "/") + ".py")
        )
        mod = importlib.util.module_from_spec(spec)
        mod.__package__ = package
        sys.modules[spec.name] = mod
        spec.loader.exec_module(mod)
        old[short] = mod
    old["closed_loop"].Plant = old["plant"].Plant
    old["analytic"].riccati_pass, old["analytic"].discretize = old["base"].riccati_pass, old["linearization"].discretize
    return old


class OldWorld:
    """While active, the shared modules call the older tree's Riccati pass, ZOH, mass matrix and linearization."""

    def __init__(self, old: dict):
        R = pinadapt.RobotModel
        lin = old["linearization"]
        self.swaps = [
            (an, "riccati_pass", old["base"].riccati_pass),
            (an, "discretize", lin.discretize),
            (R, "mass_matrix", old["model"].RobotModel.mass_matrix),
            (R, "linearize_many", lambda self, qs, vs, taus: lin.linearize_many(self.model, self.data, qs, vs, taus)),
        ]

    def run(self, fn):
        def wrapped():
            kept = [(obj, name, getattr(obj, name)) for obj, name, _ in self.swaps]
            for obj, name, value in self.swaps:
                setattr(obj, name, value)
            try:
                return fn()
            finally:
                for obj, name, value in kept:
                    setattr(obj, name, value)

        return wrapped


def old_plant(old: dict, plant):
    p = old["plant"].Plant.__new__(old["plant"].Plant)
    p.__dict__.update(plant.__getstate__())
    p.reset(plant.q, plant.v)
    return p


def old_classes(old: dict) -> dict:
    """The controller classes of the old tree, by registry name."""
    return {
        "pd": old["pd"].PDComputedTorque,
        "adaptive": old["adaptive"].PaperAdaptive,
        "onestep-analytic": old["analytic"].OneStepAnalytic,
        "tvlqr-analytic": old["analytic"].TVLQRAnalytic,
    }


def figures(old: dict, robots, controllers, rounds: int) -> None:
    classes = old_classes(old)
    world = OldWorld(old)
    for robot in robots:
        plant_done = False
        for name in controllers:
            settings = SimulationSettings(robot=robot, controller=name, payload=2.3 if robot == "puma3" else 0.0)
            s, s_old = build(settings), build(settings)
            ref, N = s.reference, s.reference.steps
            c_old = s_old.controller
            if name in classes:
                c_old.__class__ = classes[name]
            p_old = old_plant(old, s_old.plant)
            sim_old = world.run(lambda c=c_old, p=p_old, ref=ref: old["closed_loop"].simulate(c, p, ref))
            sim_new = lambda s=s: new_cl.simulate(s.controller, s.plant, s.reference)  # noqa: E731
            reset_old = world.run(lambda c=c_old, ref=ref: c.reset(ref))
            reset_new = lambda s=s: s.controller.reset(s.reference)  # noqa: E731
            a, b = sim_old(), sim_new()
            same = all(
                np.array_equal(getattr(a, k), getattr(b, k), equal_nan=True)
                for k in ("q_true", "v_true", "tau", "tau_cmd", "tau_ff", "tau_fb", "saturated", "error")
            )
            taus = list(b.tau_cmd[:N])

            def replay(p, taus=taus, ref=ref):
                def run():
                    p.reset(ref.q[0], ref.v[0])
                    for t in taus:
                        p.step(t)

                return run

            ff = floor_functions(s)
            sf, rf = STEP_FLOOR[name], RESET_FLOOR.get(name)
            bare = bare_pd_loop(s) if name == "pd" else None
            into = replay_into(s, b)
            keys = ("step", "rk4", "lin", "so", "sn", "ro", "rn", "po", "pn", "pi", "bare")
            T: dict[str, list[float]] = {k: [] for k in keys}
            for _ in range(rounds):
                T["step"].append(cpu(ff[sf], 2000))
                T["rk4"].append(cpu(ff["rk4"], 2000))
                T["lin"].append(cpu(ff[rf], 500) * (N + 1) if rf else 0.0)
                T["so"].append(cpu(sim_old, 1))
                T["sn"].append(cpu(sim_new, 1))
                if rf:
                    T["ro"].append(cpu(reset_old, 2))
                    T["rn"].append(cpu(reset_new, 2))
                if bare is not None:
                    T["bare"].append(cpu(bare, 1))
                if not plant_done:
                    T["po"].append(cpu(replay(p_old), 1) / N)
                    T["pn"].append(cpu(replay(s.plant), 1) / N)
                    T["pi"].append(cpu(into, 1) / N)
            m = {k: min(v) if v else float("nan") for k, v in T.items()}
            floor = m["lin"] + N * (m["step"] + m["rk4"])
            ms = f"{m['so'] * 1e3:.1f} -> {m['sn'] * 1e3:.1f} ms, floor {floor * 1e3:.1f}"
            print(f"sim/{name}/{robot}: {m['so'] / floor:.2f} -> {m['sn'] / floor:.2f} x floor ({ms}); same: {same}")
            if bare is not None:
                print(f"bare/{name}/{robot}: {m['bare'] / floor:.2f} x floor ({m['bare'] * 1e3:.1f} ms)")
            if rf:
                print(f"reset/{name}/{robot}: {m['ro'] / m['lin']:.2f} -> {m['rn'] / m['lin']:.2f} x floor "
                      f"({m['ro'] * 1e3:.1f} -> {m['rn'] * 1e3:.1f} ms, floor {m['lin'] * 1e3:.1f})")  # fmt: skip
            if not plant_done:
                print(f"plant-step/{robot}: {m['po'] / m['rk4']:.2f} -> {m['pn'] / m['rk4']:.2f} x floor "
                      f"({m['po'] * 1e6:.1f} -> {m['pn'] * 1e6:.1f} us, floor {m['rk4'] * 1e6:.1f}); the loop's "
                      f"Plant.step_into {m['pi'] / m['rk4']:.2f} x floor ({m['pi'] * 1e6:.1f} us)")  # fmt: skip
                plant_done = True
            sys.stdout.flush()


def replay_into(setup, result):
    """The new tree's plant period in the loop's form (``Plant.step_into`` into rows), as ``plant-step`` times it."""

    def run():
        replay_plant(setup, result)

    return run


def drake(old: dict, rounds: int) -> None:
    from pinadapt.bench.peers import drake_pd_loop, pd_setup

    s, s_old = pd_setup("puma3", 2.3, None), pd_setup("puma3", 2.3, None)
    c_old = s_old.controller
    c_old.__class__ = old["pd"].PDComputedTorque
    p_old = old_plant(old, s_old.plant)
    runs = {
        "drake": drake_pd_loop(s),
        "old": lambda: old["closed_loop"].simulate(c_old, p_old, s.reference),
        "new": lambda: new_cl.simulate(s.controller, s.plant, s.reference),
    }
    cpu_s: dict[str, list[float]] = {k: [] for k in runs}
    wall: dict[str, list[float]] = {k: [] for k in runs}
    for fn in runs.values():
        fn()
    for _ in range(rounds):
        for k, fn in runs.items():
            gc.disable()
            t0, w0 = time.process_time(), time.perf_counter()
            fn()
            cpu_s[k].append(time.process_time() - t0)
            wall[k].append(time.perf_counter() - w0)
            gc.enable()
    for what, T in (("CPU", cpu_s), ("wall", wall)):
        m = {k: float(np.median(v)) for k, v in T.items()}
        old_t, new_t = f"{m['old'] * 1e3:.1f} ms", f"{m['new'] * 1e3:.1f} ms"
        print(f"{what} (median of {rounds}): Drake {m['drake'] * 1e3:.1f} ms; pinadapt before {old_t} "
              f"(ratio {m['old'] / m['drake']:.2f}), after {new_t} (ratio {m['new'] / m['drake']:.2f})")  # fmt: skip


#: Runs beyond the comparison runs of reset_comparison.py: noise, quantization, delays, saturation, friction,
#: continuous joints (kinova, nq = 9, nv = 6), MuJoCo, diverging runs, the other controllers.
CASES = [
    dict(robot="puma3", controller="pd", noise_std=(1e-4, 1e-3)),
    dict(robot="puma3", controller="adaptive", quantization=1e-4),
    dict(robot="puma3", controller="pd", delay=2),
    dict(robot="puma3", controller="adaptive", delay=1),
    dict(robot="puma3", controller="pd", options={"Kp": 1e8, "Kv": 1e4}, saturate=False),
    dict(robot="puma3", controller="pd", payload=2.3, viscous=[1.0, 2.0, 0.5], coulomb=[2.0, 1.0, 1.0]),
    dict(robot="kinova", controller="pd"),
    dict(robot="kinova", controller="adaptive"),
    dict(robot="panda", controller="onestep-analytic", payload=1.0),
    dict(robot="puma3", controller="pd", payload=12.0),
    dict(robot="puma3", controller="adaptive-residual", delay=1),
    dict(robot="puma3", controller="dob"),
    dict(robot="puma3", controller="slotine-li"),
    dict(robot="puma3", controller="pd", plant="mujoco"),
    dict(robot="puma3", controller="adaptive", plant="mujoco", payload=2.3),
]
FIELDS = ("q", "v", "q_true", "v_true", "tau", "tau_cmd", "tau_ff", "tau_fb", "saturated", "error", "error_measured")


def cases(old: dict) -> None:
    """Each run of CASES in both trees: whether every array, diagnostic, the reason and the saturation count agree."""
    classes = old_classes(old)
    world = OldWorld(old)
    for case in CASES:
        settings = SimulationSettings(**case)
        s, s_old = build(settings), build(settings)
        if settings.controller in classes:
            s_old.controller.__class__ = classes[settings.controller]
        p_old = old_plant(old, s_old.plant) if type(s_old.plant) is pinadapt.Plant else s_old.plant
        d = settings.delay
        a = world.run(
            lambda c=s_old.controller, p=p_old, r=s_old.reference, d=d: old["closed_loop"].simulate(c, p, r, delay=d)
        )()
        b = new_cl.simulate(s.controller, s.plant, s.reference, delay=d)
        differ = [f for f in FIELDS if not np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True)]
        differ += [
            f"diag:{k}"
            for k in a.diagnostics
            if not np.array_equal(
                np.asarray(a.diagnostics[k], float), np.asarray(b.diagnostics[k], float), equal_nan=True
            )
        ]
        if a.reason != b.reason or p_old.saturated_steps != s.plant.saturated_steps:
            differ.append("reason or saturation count")
        what = f"diverged at step {b.steps}" if b.diverged else f"{int(b.saturated.any(axis=1).sum())} saturated steps"
        print(f"{case}: {what}; " + ("bit for bit" if not differ else f"DIFFER: {differ}"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path, help="the older tree's src folder")
    ap.add_argument("--robots", default="puma3,ur5,panda")
    ap.add_argument("--controllers", default="pd,adaptive,onestep-analytic,tvlqr-analytic,adaptive-residual")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--drake", action="store_true")
    ap.add_argument("--cases", action="store_true", help="compare the runs of CASES in both trees")
    a = ap.parse_args()
    pinadapt.limit_blas_threads(1)
    old = load_old(a.old)
    if a.cases:
        cases(old)
    elif a.drake:
        drake(old, a.rounds)
    else:
        figures(old, a.robots.split(","), a.controllers.split(","), a.rounds)


if __name__ == "__main__":
    main()
