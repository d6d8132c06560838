"""Hashes of ``adaptive-residual``'s runs with a delay, to check a change of its step bit for bit against an older tree.

Every case is one :func:`pinadapt.run` (PUMA, 2.3 kg) on a plant with delay D and the controller's assumed delay
and options; its hash is the SHA-256 of the run's states, torques (applied, commanded, both parts), saturation
flags and every diagnostic array (the lazy ones too). The cases: D = 0, 1, 2 with the delay estimate on and off,
without plant effects and with ``puma560``, without the preview; the saturation preview at D = 0, 1, 2 (and fixed
at D = 1); an assumed delay one period off from the plant's, both directions (the estimate's switch); T = 5 ms
with the preview; and D = 1, 2 (the default options) through ``compute(k, q, v)`` (a wrapper that hides the
controller's ``compute_into`` from the loop).

Run: python scripts/delay_step_check.py --save /tmp/new.json                  (this tree)
     PYTHONPATH=/tmp/old/src python scripts/delay_step_check.py --save /tmp/old.json   (an older tree's src)
     python scripts/delay_step_check.py --against /tmp/old.json [--save ...]  (exit 1 on a difference)
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys

import numpy as np

import pinadapt
from pinadapt.controllers import Controller


class ComputeOnly(Controller):
    """``inner`` as a controller with ``compute`` only (the loop then calls ``compute(k, q, v)``)."""

    def __init__(self, inner):
        super().__init__(inner.model)
        self.inner, self.name = inner, inner.name

    def reset(self, reference):
        self.inner.reset(reference)

    def compute(self, k, q, v):
        return self.inner.compute(k, q, v)

    def observe(self, k, tau):
        self.inner.observe(k, tau)

    def diagnostics(self):
        return self.inner.diagnostics()


def cases() -> dict[str, dict]:
    """name -> overrides of :func:`pinadapt.run`."""
    out: dict[str, dict] = {}
    for effects in (None, "puma560"):
        for D in (0, 1, 2):
            for est in (False, True):
                options = {"estimate_delay": est, "preview": False}
                out[f"D{D}-est{int(est)}-{effects}"] = dict(delay=D, effects=effects, options=options)
    for D in (0, 1, 2):
        out[f"D{D}-preview-puma560"] = dict(delay=D, effects="puma560", options={"preview": True})
    fixed, ungated = {"preview": True, "estimate_delay": False}, {"preview": True, "preview_gated": False}
    out["D1-fixed-preview-puma560"] = dict(delay=1, effects="puma560", options=fixed)
    out["D1-preview-ungated-puma560"] = dict(delay=1, effects="puma560", options=ungated)
    for plant, assumed in ((1, 2), (2, 1), (1, 0)):
        out[f"plant{plant}-assume{assumed}-puma560"] = dict(
            delay=plant, effects="puma560", options={"delay": assumed, "estimate_delay": True}
        )
    for D in (1, 2):
        out[f"T5ms-D{D}-preview-puma560"] = dict(period=5e-3, delay=D, effects="puma560", options={"preview": True})
    for D in (1, 2):
        out[f"D{D}-via-compute-puma560"] = dict(delay=D, effects="puma560", via_compute=True)
    return out


def digest(res) -> str:
    h = hashlib.sha256()
    for name in ("q", "v", "q_true", "v_true", "tau", "tau_cmd", "tau_ff", "tau_fb", "saturated"):
        h.update(name.encode())
        h.update(np.ascontiguousarray(getattr(res, name)).tobytes())
    diag = res.diagnostics
    for key in sorted(diag):
        value = np.asarray(diag[key])
        h.update(key.encode())
        h.update(np.ascontiguousarray(value).tobytes())
    h.update(f"{res.diverged}{res.reason}{res.steps}".encode())
    return h.hexdigest()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--save", help="write the hashes to this JSON file")
    ap.add_argument("--against", help="compare with the hashes of this JSON file")
    ap.add_argument("--only", nargs="*", help="case names (default all)")
    args = ap.parse_args(argv)
    hashes = {}
    for name, over in cases().items():
        if args.only and name not in args.only:
            continue
        over = dict(over)
        if over.pop("via_compute", False):
            setup = pinadapt.build(pinadapt.SimulationSettings(controller="adaptive-residual", payload=2.3, **over))
            ctrl = ComputeOnly(setup.controller)
            res = pinadapt.simulate(ctrl, setup.plant, setup.reference, delay=over["delay"])
        else:
            res = pinadapt.run(controller="adaptive-residual", payload=2.3, compare=False, **over)
        hashes[name] = digest(res)
        delays = res.diagnostics.get("delay")
        switched = "" if delays is None else f"  delays acted on {sorted(set(delays.tolist()))}"
        print(f"{name:34s} {hashes[name][:16]}{switched}", flush=True)
    if args.save:
        with open(args.save, "w") as f:
            json.dump(hashes, f, indent=1)
    if args.against:
        with open(args.against) as f:
            old = json.load(f)
        bad = [k for k in hashes if old.get(k) != hashes[k]]
        print(f"{len(hashes) - len(bad)} of {len(hashes)} cases identical" + (f"; differ: {bad}" if bad else ""))
        return 1 if bad else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
