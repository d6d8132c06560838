"""Record the model-based controllers' runs and precomputation, or compare them with a recording.

The runs whose numbers a change of the reset's, the plant's or the loop's arithmetic may move: PD, ``adaptive`` (SI,
degrees, the trace guard), ``onestep-analytic``, ``tvlqr-analytic`` (ZOH and Euler) and ``adaptive-residual`` (B
correction, bias only, the payload-mass prior, degrees) on the PUMA at 0 and 2.3 kg and T = 1 and 5 ms, and PD,
``adaptive`` and the three model-based controllers on the UR5 and the Panda with 1 kg (43 runs). For each, the
closed-loop arrays and diagnostics of :func:`pinadapt.simulate` and the controller's precomputed A, B, K (and
P(k+1)) are stored; ``compare`` prints, per run, the largest difference of every array relative to that array's
largest magnitude, and whether it is bit for bit (the numbers in docs/bench.md).

``cpu`` prints the reset of ``adaptive`` and of each model-based controller on the PUMA, the UR5 and the Panda in
CPU time (``time.process_time``, which a shared machine's preemption does not inflate, unlike the wall time of
``pinadapt bench``) against N + 1 times its floor (``bench.floors.RESET_FLOOR``: one RNEA for ``adaptive``, the
linearization for the others), timed in alternation in the same process.

``parts`` splits each of those resets into its parts, timed alone in CPU time on the same reference: the nominal
torques (one RNEA per sample), the linearization (one ``computeABADerivatives`` per sample), the ZOH
(``zoh_series`` on the whole stack), the one-step gains or the Riccati pass (:func:`riccati_pass`, four calls per
sample) and its terminal DARE, ``adaptive-residual``'s records (``plan_rows``), and what is left of the reset; each
as a ratio to N + 1 linearization floors and per sample, with the cost of each call of a Riccati step timed alone
(the numbers of docs/bench.md's account of the reset).

``scan`` times the backward Riccati pass batched over time (the parallel-in-time form: the per-sample maps
P(k) = f_k(P(k+1)) composed by pairs with stacked numpy calls, 2 log2 N levels instead of N steps, then all gains
in one stacked solve) against :func:`riccati_pass` and prints how far its K and P(k+1) are from the sequential pass.

``accuracy`` runs :func:`riccati_pass` and the standard form of the pass (M = G' P G + diag(Q, R), K = M_22^-1 M_21,
P = M_11 - M_12 K, :func:`riccati_reference`) in double and in 80-bit long double on the A(k), B(k) of
``tvlqr-analytic`` and ``adaptive-residual`` (SI and degrees) on the PUMA (2.3 kg), the UR5 and the Panda (1 kg) at
T = 1 and 5 ms, and prints the largest difference of K and P(k+1), per sample relative to its largest entry.

``ab OLD/src`` times the resets of ``tvlqr-analytic`` and ``adaptive-residual`` on the three arms for this tree and
for an older one (its Riccati pass, ZOH, linearization and ``adaptive-residual``'s ``plan_rows``, loaded beside this
tree's as ``scripts/speed_ab.py`` loads them), alternated in one process with the linearization floor, in CPU time:
the least and the median of the rounds.

``nudge`` compares with the same runs whose start configuration is moved by 1 ulp per nonzero entry: how
rounding-sensitive each run is in the tree it is run on, whatever the change.

Run: python scripts/reset_comparison.py record before.npz   (on the tree before the change)
     python scripts/reset_comparison.py compare before.npz  (on the tree after it)
     python scripts/reset_comparison.py nudge before.npz    (on the tree before it: the runs' own sensitivity)
     python scripts/reset_comparison.py cpu                 (on either tree)
     python scripts/reset_comparison.py parts               (on either tree)
     python scripts/reset_comparison.py scan
     python scripts/reset_comparison.py accuracy
     python scripts/reset_comparison.py ab OLD/src [rounds]   (OLD from git archive <commit> src | tar -x -C OLD)
"""

from __future__ import annotations

import sys

import numpy as np

import pinadapt

RUNS = [
    (robot, payload, period, controller, options)
    for robot, payload, period in [("puma3", 0.0, 1e-3), ("puma3", 2.3, 1e-3), ("puma3", 2.3, 5e-3)]
    for controller, options in [
        ("pd", {}),
        ("adaptive", {}),
        ("adaptive", {"units": "deg"}),
        ("adaptive", {"guard": "trace"}),
        ("onestep-analytic", {}),
        ("tvlqr-analytic", {}),
        ("tvlqr-analytic", {"discretization": "euler"}),
        ("adaptive-residual", {}),
        ("adaptive-residual", {"correction": "none"}),
        ("adaptive-residual", {"prior": "payload-mass"}),
        ("adaptive-residual", {"units": "deg"}),
    ]
] + [
    (robot, 1.0, 1e-3, controller, options)
    for robot in ("ur5", "panda")
    for controller, options in [
        ("pd", {}),
        ("adaptive", {}),
        ("onestep-analytic", {}),
        ("tvlqr-analytic", {}),
        ("adaptive-residual", {}),
    ]
]
ARRAYS = ("q_true", "v_true", "tau", "tau_ff", "tau_fb", "error")
PRECOMPUTED = ("A", "B", "K", "P_next")


def label(robot, payload, period, controller, options) -> str:
    opts = ",".join(f"{k}={v}" for k, v in options.items())
    return f"{controller}[{opts}]/{robot}/{payload:g}kg/{period * 1e3:g}ms"


def arrays() -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for robot, payload, period, controller, options in RUNS:
        s = pinadapt.SimulationSettings(
            robot=robot, payload=payload, period=period, controller=controller, options=options
        )
        setup = pinadapt.build(s)
        res = pinadapt.simulate(setup.controller, setup.plant, setup.reference)
        name = label(robot, payload, period, controller, options)
        for a in ARRAYS:
            out[f"{name}|{a}"] = np.asarray(getattr(res, a))
        for key, value in res.diagnostics.items():
            out[f"{name}|diag:{key}"] = np.asarray(value, dtype=float)
        for a in PRECOMPUTED:
            if hasattr(setup.controller, a):
                out[f"{name}|pre:{a}"] = np.asarray(getattr(setup.controller, a))
    return out


def compare(path: str) -> None:
    old = dict(np.load(path))
    new = arrays()
    runs: dict[str, list[str]] = {}
    for key in sorted(old):
        name, what = key.split("|")
        a, b = old[key], new.get(key)
        if b is None or a.shape != b.shape:
            runs.setdefault(name, []).append(f"{what}: missing or reshaped")
            continue
        if np.array_equal(a, b, equal_nan=True):
            continue
        scale = np.nanmax(np.abs(a)) or 1.0
        runs.setdefault(name, []).append(f"{what} {np.nanmax(np.abs(a - b)) / scale:.1e}")
    for robot, payload, period, controller, options in RUNS:
        name = label(robot, payload, period, controller, options)
        print(f"{name}: " + ("bit for bit" if name not in runs else "; ".join(runs[name])))


def nudged_reset(reset):
    """``Plant.reset`` with the start configuration's nonzero entries moved up by 1 ulp."""

    def wrapped(self, q0, v0):
        q0 = np.asarray(q0, dtype=float)
        return reset(self, np.where(q0 != 0.0, np.nextafter(q0, np.inf), q0), v0)

    return wrapped


def cpu_seconds(fn, number: int) -> float:
    """CPU time [s] per call of ``fn`` over ``number`` calls (after one untimed call), the collector off."""
    import gc
    import time

    fn()
    gc.disable()
    t0 = time.process_time()
    for _ in range(number):
        fn()
    gc.enable()
    return (time.process_time() - t0) / number


def cpu() -> None:
    from pinadapt.bench import floor_functions
    from pinadapt.bench.floors import RESET_FLOOR

    for robot in ("puma3", "ur5", "panda"):
        for name in ("adaptive", "onestep-analytic", "tvlqr-analytic", "adaptive-residual"):
            s = pinadapt.SimulationSettings(robot=robot, controller=name, payload=2.3 if robot == "puma3" else 0.0)
            setup = pinadapt.build(s)
            c, ref = setup.controller, setup.reference
            floor = floor_functions(setup)[RESET_FLOOR[name]]
            floors, resets = [], []
            for _ in range(5):  # alternated: the floor's and the reset's samples span the same stretch of time
                floors.append(cpu_seconds(floor, 2000) * (ref.steps + 1))
                resets.append(cpu_seconds(lambda c=c, ref=ref: c.reset(ref), 2))
            f, r = float(np.median(floors)), float(np.median(resets))
            print(f"reset/{name}/{robot}: {r * 1e3:.1f} ms CPU, floor {f * 1e3:.1f} ms, ratio {r / f:.2f}", flush=True)


def riccati_calls(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> dict[str, float]:
    """CPU time [s] of each of the four calls of a Riccati step (:func:`riccati_pass`'s loop) timed alone, on
    Fortran-ordered arrays as the loop has them (the factorization on a copy of M each time, not in place)."""
    from pinadapt.blas import scipy_linalg

    linalg = scipy_linalg()
    symm, gemm, syrk, potrf = linalg.blas.dsymm, linalg.blas.dgemm, linalg.blas.dsyrk, linalg.lapack.dpotrf
    p, n = B.shape
    Ht = np.concatenate((B, A), axis=1).T  # H' in Fortran order, as the loop has it
    P = np.asfortranarray(linalg.solve_discrete_are(A, B, Q, R))
    RQ = np.asfortranarray(np.block([[R, np.zeros((n, p))], [np.zeros((p, n)), Q]]))
    HP = symm(1.0, P, Ht, 0.0, None, 1)
    M = gemm(1.0, HP, Ht, 1.0, RQ, 0, 1)
    U = potrf(M, 0, 1)[0]
    out = np.zeros((p, p), order="F")
    number = 20000
    return {
        "dsymm H' P": cpu_seconds(lambda: symm(1.0, P, Ht, 0.0, None, 1), number),
        "dgemm (H' P) H + diag(R, Q)": cpu_seconds(lambda: gemm(1.0, HP, Ht, 1.0, RQ, 0, 1), number),
        "dpotrf M": cpu_seconds(lambda: potrf(M, 0, 1), number),
        "dsyrk U2' U2": cpu_seconds(lambda: syrk(1.0, U[n:, n:], 0.0, out, 1, 0, 1), number),
    }


def _compose(F1, G1, Q1, F2, G2, Q2):
    """f1 o f2 of stacked Riccati maps f(X) = Q + F' X (I + G X)^-1 F (f2 applied first), as one map (F, G, Q); its
    G and Q re-symmetrized."""
    p = F1.shape[-1]
    W = np.matmul(G1, Q2)
    W += np.eye(p)
    Z = np.linalg.solve(W, np.concatenate((F1, np.matmul(G1, np.swapaxes(F2, 1, 2))), axis=2))
    Z1, Z2 = Z[:, :, :p], Z[:, :, p:]
    G = G2 + np.matmul(F2, Z2)
    Q = Q1 + np.matmul(np.swapaxes(F1, 1, 2), np.matmul(Q2, Z1))
    return np.matmul(F2, Z1), (G + np.swapaxes(G, 1, 2)) * 0.5, (Q + np.swapaxes(Q, 1, 2)) * 0.5


def _suffixes(F, G, Q):
    """The compositions f_k o f_{k+1} o ... o f_{m-1} for every k, by pairs (2 log2 m levels of stacked calls)."""
    m = len(F)
    if m == 1:
        return F, G, Q
    h = m // 2
    pairs = _compose(F[0 : 2 * h : 2], G[0 : 2 * h : 2], Q[0 : 2 * h : 2], F[1 : 2 * h : 2], G[1 : 2 * h : 2],
                     Q[1 : 2 * h : 2])  # fmt: skip
    if m % 2:
        pairs = tuple(np.concatenate((a, b[-1:])) for a, b in zip(pairs, (F, G, Q), strict=True))
    sF, sG, sQ = _suffixes(*pairs)
    out = [np.empty_like(F), np.empty_like(G), np.empty_like(Q)]
    for o, v in zip(out, (sF, sG, sQ), strict=True):
        o[0::2] = v
    odd = np.arange(1, m, 2)
    odd, last = odd[(odd + 1) // 2 < len(sF)], odd[(odd + 1) // 2 >= len(sF)]
    nxt = (odd + 1) // 2
    for o, v in zip(out, _compose(F[odd], G[odd], Q[odd], sF[nxt], sG[nxt], sQ[nxt]), strict=True):
        o[odd] = v
    for o, v in zip(out, (F, G, Q), strict=True):
        o[last] = v[last]
    return tuple(out)


def scan_pass(A, B, Q, R, P_end):
    """The backward pass of Eqs. (18)-(19) in the parallel-in-time form: P(k) = f_k(P(k+1)) with
    f_k(X) = Q + A' X (I + B R^-1 B' X)^-1 A (the same map by the matrix inversion lemma), composed by pairs with
    stacked calls (an associative scan), then K(k) = (R + B' P(k+1) B)^-1 B' P(k+1) A for all k in one stacked solve.
    Returns what :func:`riccati_pass` returns."""
    N1, p, n = B.shape
    zero = np.zeros((1, p, p))
    F = np.concatenate((A, zero))
    G = np.concatenate((B @ np.linalg.inv(R) @ np.swapaxes(B, 1, 2), zero))
    QQ = np.concatenate((np.broadcast_to(Q, (N1, p, p)), P_end[None]))  # the last map is the constant P(N+1)
    P = _suffixes(F, G, QQ)[2]  # P(0), ..., P(N+1)
    BtP = np.swapaxes(B, 1, 2) @ P[1:]
    return np.linalg.solve(R + BtP @ B, BtP @ A), P[1:], P[0]


def scan() -> None:
    """The Riccati pass batched over time (:func:`scan_pass`) against :func:`riccati_pass`: CPU time, alternated,
    and the largest difference of K and P(k+1) relative to their largest magnitude."""
    from pinadapt.controllers.base import riccati_pass, solve_dare

    for robot, units in (("puma3", "si"), ("puma3", "deg"), ("ur5", "si"), ("panda", "si")):
        s = pinadapt.SimulationSettings(robot=robot, controller="tvlqr-analytic",
                                        payload=2.3 if robot == "puma3" else 0.0, options={"units": units})  # fmt: skip
        setup = pinadapt.build(s)
        c = setup.controller
        c.reset(setup.reference)
        A, B, Q, R = c.A, c.B, c.Q, c.R
        S = solve_dare(A[-1], B[-1], Q, R)
        K0, P0, _ = riccati_pass(A, B, Q, R, S)
        K1, P1, _ = scan_pass(A, B, Q, R, S)
        seq, par = [], []
        for _ in range(3):
            seq.append(cpu_seconds(lambda A=A, B=B, Q=Q, R=R, S=S: riccati_pass(A, B, Q, R, S), 3))
            par.append(cpu_seconds(lambda A=A, B=B, Q=Q, R=R, S=S: scan_pass(A, B, Q, R, S), 3))
        dK = np.abs(K1 - K0).max() / np.abs(K0).max()
        dP = np.abs(P1 - P0).max() / np.abs(P0).max()
        t_seq, t_par = np.median(seq) * 1e3, np.median(par) * 1e3
        print(f"{robot} ({units}): sequential {t_seq:.1f} ms CPU, by pairs {t_par:.1f} ms; "
              f"K off by {dK:.1e}, P(k+1) by {dP:.1e} (relative)", flush=True)  # fmt: skip


def parts() -> None:
    """The reset of each model-based controller split into its parts (CPU time, ratio to N + 1 linearization
    floors, per sample)."""
    from pinadapt.bench import floor_functions
    from pinadapt.controllers.analytic import reference_linearization
    from pinadapt.controllers.base import one_step_gain, riccati_pass, solve_dare
    from pinadapt.controllers.residual_plan import plan_rows
    from pinadapt.linearization import series_terms, zoh_series

    for robot in ("puma3", "ur5", "panda"):
        for name in ("onestep-analytic", "tvlqr-analytic", "adaptive-residual"):
            s = pinadapt.SimulationSettings(robot=robot, controller=name, payload=2.3 if robot == "puma3" else 0.0)
            setup = pinadapt.build(s)
            c, ref, m = setup.controller, setup.reference, setup.nominal
            c.reset(ref)
            N1, T = len(ref.t), ref.period
            floor = floor_functions(setup)["linearize"]
            A_c, B_c = m.linearize_many(ref.q, ref.v, c.u_n)
            timed = {
                "reset": lambda c=c, ref=ref: c.reset(ref),
                "RNEA (u_n)": lambda c=c, ref=ref: pinadapt.Controller.reset(c, ref),
                "ABA derivatives": lambda m=m, ref=ref, c=c: m.linearize_many(ref.q, ref.v, c.u_n),
                "ZOH": lambda A_c=A_c, B_c=B_c, T=T: zoh_series(A_c, B_c, T),
                "linearization (with the ZOH)": lambda m=m, ref=ref, c=c: reference_linearization(m, ref, c.u_n),
            }
            if name == "onestep-analytic":
                timed["one-step gains"] = lambda c=c: one_step_gain(c.A, c.B, c.Q, c.R)
            else:
                timed["Riccati pass"] = lambda c=c: riccati_pass(c.A, c.B, c.Q, c.R, c.P_next[-1])
                timed["terminal DARE"] = lambda c=c: solve_dare(c.A[-1], c.B[-1], c.Q, c.R)
            if name == "adaptive-residual":
                timed["records (plan_rows)"] = lambda c=c, ref=ref: plan_rows(
                    ref, c.u_n, c.A, c.B, c.K, c.P_next, c.scale, same_space=c._same_space, dets=c.guards_rank
                )
            rounds: dict[str, list[float]] = {"floor": []}
            for _ in range(3):  # alternated
                rounds["floor"].append(cpu_seconds(floor, 2000) * N1)
                for key, fn in timed.items():
                    rounds.setdefault(key, []).append(cpu_seconds(fn, 3))
            t = {key: float(np.median(v)) for key, v in rounds.items()}
            f = t["floor"]
            own = ("RNEA (u_n)", "linearization (with the ZOH)", "one-step gains", "Riccati pass", "terminal DARE",
                   "records (plan_rows)")  # fmt: skip
            t["rest"] = t["reset"] - sum(t[key] for key in own if key in t)
            print(f"reset/{name}/{robot}: N + 1 = {N1}, floor {f * 1e3:.2f} ms CPU ({f / N1 * 1e6:.2f} us a sample)")
            for key, value in t.items():
                if key != "floor":
                    per = value / N1 * 1e6
                    print(f"  {key:30s} {value * 1e3:7.2f} ms  {value / f:5.2f} floors  {per:6.2f} us/sample")
            if name == "tvlqr-analytic":
                X = np.concatenate((A_c, B_c), axis=2) * T
                norm = np.abs(X).sum(axis=1).max(axis=1)
                terms = series_terms(norm)
                small = [cpu_seconds(lambda a=A_c[:K], b=B_c[:K], T=T: zoh_series(a, b, T), 300) for K in (1, 8)]
                print(f"  ZOH: 1-norms of T [A_c B_c] {norm.min():.3f}-{norm.max():.3f} (none scaled above 1), "
                      f"{terms.min()}-{terms.max()} terms; one call on 1 / 8 matrices {small[0] * 1e6:.0f} / "
                      f"{small[1] * 1e6:.0f} us")  # fmt: skip
                calls = riccati_calls(c.A[-1], c.B[-1], c.Q, c.R)
                total = sum(calls.values())
                listed = ", ".join(f"{key} {v * 1e6:.2f}" for key, v in calls.items())
                print(f"  a Riccati step's four calls alone [us]: {listed}; sum {total * 1e6:.2f}", flush=True)


def accuracy() -> None:
    """:func:`riccati_pass` and the standard form in double against the standard form in long double."""
    from pinadapt.controllers.base import riccati_pass, riccati_reference

    def off(x, ref) -> float:
        return float((np.abs(x - ref).max(axis=(1, 2)) / np.abs(ref).max(axis=(1, 2))).max())

    for robot in ("puma3", "ur5", "panda"):
        for period in (1e-3, 5e-3):
            for name in ("tvlqr-analytic", "adaptive-residual"):
                for units in ("si", "deg"):
                    payload = 2.3 if robot == "puma3" else 1.0
                    s = pinadapt.SimulationSettings(
                        robot=robot, controller=name, period=period, payload=payload, options={"units": units}
                    )
                    setup = pinadapt.build(s)
                    c = setup.controller
                    c.reset(setup.reference)
                    R = getattr(c, "_R_plan", c.R)
                    A, B, S = c.A, c.B, c.P_next[-1]
                    K, P_next, _ = riccati_pass(A, B, c.Q, R, S)
                    K_std, P_std = riccati_reference(A, B, c.Q, R, S, dtype=np.float64)
                    K_ld, P_ld = riccati_reference(A, B, c.Q, R, S)
                    print(f"{name}[{units}]/{robot}/{period * 1e3:g}ms: pass K {off(K, K_ld):.1e} P "
                          f"{off(P_next, P_ld[1:]):.1e}; standard form K {off(K_std, K_ld):.1e} P "
                          f"{off(P_std[1:], P_ld[1:]):.1e} (against long double); pass against the standard form "
                          f"K {off(K, K_std):.1e}", flush=True)  # fmt: skip


def ab(old_src: str, rounds: int) -> None:
    """The resets of this tree and of the tree at ``old_src``, alternated (see the module's docstring)."""
    import importlib.util
    from pathlib import Path

    import pinadapt.controllers.residual as residual
    from pinadapt.bench import floor_functions

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from speed_ab import OldWorld, load_old

    src = Path(old_src)
    world = OldWorld(load_old(src))
    name = "pinadapt.controllers._old_residual_plan"
    spec = importlib.util.spec_from_file_location(name, src / "pinadapt" / "controllers" / "residual_plan.py")
    assert spec is not None and spec.loader is not None
    plan = importlib.util.module_from_spec(spec)
    plan.__package__ = "pinadapt.controllers"
    sys.modules[name] = plan
    spec.loader.exec_module(plan)
    world.swaps.append((residual, "plan_rows", plan.plan_rows))
    for robot in ("puma3", "ur5", "panda"):
        for controller in ("tvlqr-analytic", "adaptive-residual"):
            payload = 2.3 if robot == "puma3" else 0.0
            setup = pinadapt.build(pinadapt.SimulationSettings(robot=robot, controller=controller, payload=payload))
            floor = floor_functions(setup)["linearize"]
            old = world.run(lambda c=setup.controller, ref=setup.reference: c.reset(ref))
            new = lambda c=setup.controller, ref=setup.reference: c.reset(ref)  # noqa: E731
            T: dict[str, list[float]] = {"floor": [], "old": [], "new": []}
            for _ in range(rounds):
                T["floor"].append(cpu_seconds(floor, 500) * len(setup.reference.t))
                T["old"].append(cpu_seconds(old, 2))
                T["new"].append(cpu_seconds(new, 2))
            for how, f in (("least", min), ("median", np.median)):
                m = {k: float(f(v)) for k, v in T.items()}
                print(f"reset/{controller}/{robot} ({how} of {rounds}): {m['old'] * 1e3:.1f} -> "
                      f"{m['new'] * 1e3:.1f} ms CPU, floor {m['floor'] * 1e3:.1f} ms; ratio "
                      f"{m['old'] / m['floor']:.2f} -> {m['new'] / m['floor']:.2f}", flush=True)  # fmt: skip


def main() -> None:
    pinadapt.limit_blas_threads(1)
    if sys.argv[1] == "cpu":
        cpu()
        return
    if sys.argv[1] == "parts":
        parts()
        return
    if sys.argv[1] == "scan":
        scan()
        return
    if sys.argv[1] == "accuracy":
        accuracy()
        return
    if sys.argv[1] == "ab":
        ab(sys.argv[2], int(sys.argv[3]) if len(sys.argv) > 3 else 7)
        return
    what, path = sys.argv[1], sys.argv[2]
    if what == "record":
        np.savez_compressed(path, **arrays())
    elif what == "nudge":
        pinadapt.Plant.reset = nudged_reset(pinadapt.Plant.reset)
        compare(path)
    else:
        compare(path)


if __name__ == "__main__":
    main()
