"""Which results are rounding-sensitive, and their spread over replicas (the numbers of docs/rounding.md).

A replica is the same run with the start angles q0 of joints 2 and 3 moved by (k, -k) units in the last place,
k = 0, +1, -1, +2, -2, ... (k = 0: the run itself; joint 1 starts at 0, whose ulp is subnormal). One ulp is the
size by which another machine's BLAS kernel rounds the small products of a step differently, so the spread over
replicas is what a result may be on another machine. A result is called rounding-sensitive when it moves by more
than 1% over the replicas (or a replica's outcome changes: diverges or not).

Usage::

    python scripts/rounding_spreads.py table1            # max errors of each controller (2.3 kg; adaptive at 3 loads)
    python scripts/rounding_spreads.py rest              # one cycle with 5 s rests: break times, trace(P)
    python scripts/rounding_spreads.py forgetting        # r = 0.5, 0.8, 0.9 with a 10 s hold: break times
    python scripts/rounding_spreads.py long --count 3    # the 60 s long run without a guard
    python scripts/rounding_spreads.py all --out docs/rounding_numbers.md

The runs are the package's defaults (PUMA, the paper's motion, T = 1 ms, torques saturated); only what a line
names is changed.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

import pinadapt
from pinadapt import puma_params
from pinadapt.experiments.replicas import is_sensitive, replica_start_deg, spread, ulp_offsets
from pinadapt.io import atomic_write_text
from pinadapt.reliability import LONG_RUN_VARIANTS, long_run_study, select


def _g(x: float) -> str:
    return "nan" if not math.isfinite(x) else (f"{x:.4g}" if abs(x) < 1e4 else f"{x:.2g}")


def _range(values) -> str:
    s = spread(values)
    return f"{_g(s['median'])} ({_g(s['min'])}-{_g(s['max'])})"


def _replicas(count: int, **kw) -> list:
    return [pinadapt.run(q0_deg=replica_start_deg(k), compare=False, **kw) for k in ulp_offsets(count)]


def table1(count: int) -> str:
    """Max error per joint [deg] over replicas: every controller at 2.3 kg (T = 1 and 5 ms), adaptive at 3 loads."""
    cases = [
        ("pd", {}, 2.3, 1e-3),
        ("onestep-analytic", {"units": "deg"}, 2.3, 1e-3),
        ("tvlqr-analytic", {"units": "deg"}, 2.3, 1e-3),
        ("adaptive-residual", {}, 2.3, 1e-3),
        ("adaptive", {"units": "si"}, 2.3, 1e-3),
        ("adaptive", {"units": "deg"}, 0.0, 1e-3),
        ("adaptive", {"units": "deg"}, 1.15, 1e-3),
        ("adaptive", {"units": "deg"}, 2.3, 1e-3),
        ("adaptive", {"units": "deg"}, 2.3, 5e-3),
        ("adaptive", {"units": "si"}, 2.3, 5e-3),
    ]
    lines = [
        f"## Max error per joint over {count} replicas (median (min-max) [deg])\n",
        "| controller | load kg | T ms | joint 1 | joint 2 | joint 3 | diverged | sensitive |",
        "|---|---:|---:|---|---|---|---:|---|",
    ]
    for ctrl, opts, m, T in cases:
        if ctrl not in pinadapt.CONTROLLERS:
            continue
        runs = _replicas(count, controller=ctrl, payload=m, period=T, options=opts)
        e = np.array([np.full(3, np.nan) if r.diverged else pinadapt.compute_metrics(r).max_error_deg for r in runs])
        label = ctrl + (f" {opts['units']}" if "units" in opts else "")
        cells = [_range(e[:, j]) for j in range(3)]
        sens = any(is_sensitive(e[:, j]) for j in range(3)) or 0 < sum(r.diverged for r in runs) < len(runs)
        lines.append(
            f"| {label} | {m:g} | {T * 1e3:g} | {' | '.join(cells)} | {sum(r.diverged for r in runs)} | "
            f"{'yes' if sens else 'no'} |"
        )
    return "\n".join(lines) + "\n"


def _break_lines(title: str, runs, count: int) -> list[str]:
    broke = [r for r in runs if r.diverged]
    times = [r.steps * r.period for r in broke]
    tr = [float(np.nanmax(r.diagnostics["trace_P"])) for r in runs]
    return [
        f"| {title} | {len(broke)} of {count} | "
        + (", ".join(f"{t:.2f}" for t in sorted(times)) or "-")
        + f" | {_g(min(tr))}-{_g(max(tr))} |"
    ]


def rest(count: int) -> str:
    """One cycle of the paper's motion with 5 s rests (12 s; its first 6 s are the 1 s motion + 5 s hold)."""
    lines = [
        f"## A long rest without a guard (2.3 kg, degrees, r = 0.95), {count} replicas\n",
        "| run | stopped (P lost positive definiteness) | at t [s] | max trace(P) |",
        "|---|---|---|---|",
    ]
    runs = _replicas(count, controller="adaptive", payload=2.3, cycles=1, dwell=5.0, options={"units": "deg"})
    lines += _break_lines("forth, 5 s rest, back, 5 s rest", runs, count)
    first = [r for r in runs if r.diverged and r.steps * r.period <= 6.0]
    lines.append(
        f"\nWithin the first 6 s (the 1 s motion and a 5 s hold) {len(first)} of {count} replicas stop"
        + (f", at {', '.join(f'{r.steps * r.period:.2f}' for r in first)} s" if first else "")
        + "."
    )
    return "\n".join(lines) + "\n"


def forgetting(count: int) -> str:
    """Stronger forgetting without a guard: 1 s motion + 10 s hold at 2.3 kg, SI and degrees."""
    lines = [
        f"## Forgetting r < 0.95 without a guard (2.3 kg, 1 s motion + 10 s hold), {count} replicas\n",
        "| units | r | stopped | at t [s] | max trace(P) |",
        "|---|---:|---|---|---|",
    ]
    for units in ("deg", "si"):
        for r in (0.5, 0.8, 0.9):
            runs = _replicas(
                count, controller="adaptive", payload=2.3, duration=11.0, options={"units": units, "forgetting": r}
            )
            (line,) = _break_lines(f"{units} | {r:g}", runs, count)
            lines.append(line)
    return "\n".join(lines) + "\n"


def long(count: int) -> str:
    """The 60 s long run (20 cycles, 0.5 s rests) of the paper's controller in degrees without a guard."""
    lines = [
        f"## The 60 s long run without a guard (adaptive deg, 2.3 kg), {count} replicas\n",
        "| replica k | lasted s | max trace(P) | trace(P) growth per rest (median) | rest error first 4 -> last 4 legs "
        "[deg] | reason |",
        "|---:|---:|---|---|---|---|",
    ]
    var = select(LONG_RUN_VARIANTS, ["adaptive-deg"], "long-run variant")
    for k in ulp_offsets(count):
        from unittest import mock

        # long_run_study builds its own settings: the replica's start is given through its q0 default
        with mock.patch.object(puma_params, "Q_START_DEG", replica_start_deg(k)):
            rows, _ = long_run_study(60.0, variants=var)
        r = rows[0]
        rest_e = np.asarray(r["rest_error_deg"])
        fin = rest_e[np.isfinite(rest_e)]
        lines.append(
            f"| {k:+d} | {r['duration_s']:.1f} | {_g(r['trace_P_max'])} | {_g(r['trace_P_dwell_growth_median'])} | "
            f"{_g(fin[:4].mean())} -> {_g(fin[-4:].mean())} ({len(fin)} legs) | {r['reason'][:60] or 'completed'} |"
        )
    return "\n".join(lines) + "\n"


SECTIONS = {"table1": table1, "rest": rest, "forgetting": forgetting, "long": long}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("section", choices=[*SECTIONS, "all"])
    p.add_argument("--count", type=int, default=None, help="replicas (default 11; 3 for 'long')")
    p.add_argument("--out", default=None, help="write the markdown here (default: stdout)")
    a = p.parse_args(argv)
    if a.count is not None and a.count < 1:
        print(f"rounding_spreads.py: --count must be >= 1, got {a.count}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    names = list(SECTIONS) if a.section == "all" else [a.section]
    parts = [SECTIONS[n](a.count or (3 if n == "long" else 11)) for n in names]
    args = " ".join(sys.argv[1:] if argv is None else argv)
    parts.append(f"(generated by `python scripts/rounding_spreads.py {args}` in {time.perf_counter() - t0:.0f} s)\n")
    text = "\n".join(parts)
    if a.out:
        atomic_write_text(a.out, text)  # as every pinadapt output: complete or not at all
    else:
        print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
