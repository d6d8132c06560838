"""``delay-step/adaptive-residual/D<d>/<robot>``: the delay-aware ``adaptive-residual`` step against the plain one.

One run of the paper's case (2.3 kg) per delay D in (0, 1, 2), on a plant with that delay and the controller told
it; each run's steps, ``compute`` then ``observe``, are replayed with the measurements the controller saw (those
of step k - D) and the torques applied, the delays alternately so that all see the same load. The delayed
figures carry the D = 0 median (the plain controller, bit for bit the one without the option) as their floor, so
their ratio is the delay-aware step's cost relative to the plain step of the same run (target: at most 1.5).
``delay-step/adaptive-residual/D<d>-estimate/<robot>`` (d = 0, 1) is the step with the online delay estimate
(``estimate_delay``: the candidates d -+ 1 identified next to it while the evidence is open), against the same
floor; its note gives the steps at which the evidence was open and the mean step (the median is a closed step's).
``D1-fixed`` is the D = 1 step with the estimate off, whatever the default. ``D1-preview-puma560`` is the D = 1
step with the saturation preview (``preview=True``) on a plant with the ``puma560`` effects, whose torque limits
clip (without them the preview never acts), ``D1-puma560`` the same without the preview: their medians are an
ordinary step's (their ratios are to the D = 0 step without effects, not targets); the preview's note gives the
largest step, which its plans make, and the plans per replay.
"""

from __future__ import annotations

import numpy as np

from ..closed_loop import simulate
from ..exceptions import PinadaptError
from ..runs import SimulationSettings, build
from .entries import Log, entry, replay_steps
from .harness import BenchConfig, Timing, missing, summarize

#: The delays [periods] timed; the first is the plain step, the others' floor.
DELAYS = (0, 1, 2)

#: The variants timed: (name, delay, options beyond the default's); the first is the floor; ``effects`` of the
#: plant: :data:`EFFECTS`.
VARIANTS: tuple[tuple[str, int, dict], ...] = (
    ("D0", 0, {"estimate_delay": False}), ("D1", 1, {}), ("D2", 2, {}), ("D1-fixed", 1, {"estimate_delay": False}),
    ("D1-estimate", 1, {"estimate_delay": True}), ("D0-estimate", 0, {"estimate_delay": True}),
    ("D1-puma560", 1, {"preview": False}), ("D1-preview-puma560", 1, {"preview": True}),
)  # fmt: skip

#: The plant effects of a variant (:func:`pinadapt.effects.presets`), by name; the others have none.
EFFECTS = {"D1-puma560": "puma560", "D1-preview-puma560": "puma560"}


def bench_delay(cfg: BenchConfig, robot: str = "puma3", payload: float = 2.3) -> list[Timing]:
    """The step of ``adaptive-residual`` with D = 0, 1, 2 on ``robot``, replays alternating."""
    runs = {}
    for key, D, options in VARIANTS:
        s = SimulationSettings(
            robot=robot, controller="adaptive-residual", payload=payload, duration=cfg.duration, delay=D,
            options=dict(options), effects=EFFECTS.get(key),
        )  # fmt: skip
        try:
            setup = build(s)
            runs[key] = (setup, simulate(setup.controller, setup.plant, setup.reference, delay=D), D)
        except PinadaptError as exc:
            return [missing(f"delay-step/adaptive-residual/{v[0]}/{robot}", f"could not run: {exc}") for v in VARIANTS]
    samples: dict[str, list[np.ndarray]] = {key: [] for key in runs}
    for _ in range(cfg.warmup):
        for setup, res, D in runs.values():
            replay_steps(setup, res, D)
    for _ in range(cfg.replays):
        for key, (setup, res, D) in runs.items():
            samples[key].append(replay_steps(setup, res, D))
    out = []
    for key, (setup, res, _) in runs.items():
        note = f"diverged: {res.reason}" if res.diverged else ""
        times = np.concatenate(samples[key])
        if key != VARIANTS[0][0]:
            note = (note + "; " if note else "") + "floor: the D = 0 step (target ratio <= 1.5)"
        opened = setup.controller.diagnostics().get("delay_evidence_open")
        if opened is not None:  # (the last replay's controller state: the same steps as every replay)
            share = f"{int(np.sum(opened))} of {len(opened)}"
            note += f"; evidence open at {share} steps, mean {np.mean(times) * 1e6:.3g} us"
        if key in EFFECTS:
            note = note.replace("(target ratio <= 1.5)", "without effects (no target)")
        preview = getattr(setup.controller, "_preview", None)
        if preview is not None:  # (the last replay's: the same plans as every replay)
            mean = "" if "mean" in note else f", mean {np.mean(times) * 1e6:.3g} us"
            note += f"{mean}; largest step {np.max(times) * 1e3:.3g} ms, {preview.solves} plans per replay"
        name = f"delay-step/adaptive-residual/{key}/{robot}"
        out.append(summarize(name, times, n=setup.nominal.nv, note=note))
    plain = out[0].median_us
    return [out[0]] + [t.with_floor(plain) for t in out[1:]]


@entry("delay")
def bench_delay_entry(cfg: BenchConfig, log: Log) -> list[Timing]:
    """:func:`bench_delay` on the PUMA with 2.3 kg."""
    log("delay: adaptive-residual with D = 0, 1, 2, D = 1 fixed, D = 0, 1 estimated, D = 1 with effects and preview")
    return bench_delay(cfg)


__all__ = ["DELAYS", "EFFECTS", "VARIANTS", "bench_delay"]
