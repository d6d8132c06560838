"""A campaign as data: robots, controllers with their options, a case count, a seed and one distribution per
uncertain quantity; and the draw of case i from its own seeded stream.

A spec is a TOML file (or the same content as a dict)::

    name = "puma"
    cases = 1000
    seed = 1982
    baseline = "pd"                       # the label the others are compared with (default: a controller "pd")

    [parameters]
    robot = "puma3"                       # a constant
    payload = { uniform = [0.0, 3.0] }    # [kg]
    payload_offset = { uniform = [[-0.1, -0.1, -0.1], [0.1, 0.1, 0.1]] }   # a box [m]
    inertia_scale = { uniform = [0.8, 1.2], size = "links" }             # one factor per link
    period = { choice = [0.001, 0.005] }  # [s]

    [[controllers]]
    name = "adaptive"
    label = "adaptive (deg, trace)"
    options = { units = "deg", guard = "trace" }

A parameter is a constant (a number, string, boolean or list) or a table with one distribution: ``uniform = [lo,
hi]`` (scalars or vectors of one length; ``size`` an integer or ``"links"`` draws a vector from scalar bounds),
``loguniform = [lo, hi]`` (the same, uniform in log), ``integers = [lo, hi]`` (inclusive) or ``choice = [v, ...]``
(equally likely). Parameter names are the fields of :class:`pinadapt.SimulationSettings` (but ``controller``,
``options`` and ``seed``) and, with an ``effects`` preset, ``friction_scale`` and ``armature_scale`` (the preset's
viscous/Coulomb friction and armature multiplied by the drawn factor). A controller option written ``"$name"``
takes the case's value of parameter ``name`` (``delay = "$delay"``: a controller told the case's delay).

Case i draws each parameter from its own stream: ``SeedSequence(seed).spawn(cases)[i]`` (equal to
``SeedSequence(seed, spawn_key=(i,))``, so a case is drawn without drawing the others), extended by the CRC-32
of the parameter's name. A case does not depend on the case count, on the other cases or on the other parameters:
any subset of cases gives the numbers it gives within the whole, and adding a parameter leaves the others' draws.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..exceptions import InvalidParameterError, UnknownNameError

#: Top-level keys of a spec.
SPEC_KEYS = ("name", "cases", "seed", "baseline", "duration", "parameters", "controllers")
#: Keys of one controller entry.
CONTROLLER_KEYS = ("name", "label", "options")
#: Distribution kinds.
KINDS = ("uniform", "loguniform", "integers", "choice")
#: Parameters drawn as factors of an ``effects`` preset.
SCALE_PARAMETERS = ("friction_scale", "armature_scale")
#: Fields of SimulationSettings a campaign sets itself.
RESERVED = ("controller", "options", "seed")
#: Lower bounds of the parameters that have one: (bound, open?) -- a mass is >= 0, a period > 0, ...
DOMAINS: dict[str, tuple[float, bool]] = {
    "payload": (0.0, False),
    "period": (0.0, True),
    "inertia_scale": (0.0, True),
    "motion_duration": (0.0, True),
    "duration": (0.0, True),
    "substeps": (1.0, False),
    "delay": (0.0, False),
    "friction_scale": (0.0, False),
    "armature_scale": (0.0, False),
    "viscous": (0.0, False),
    "coulomb": (0.0, False),
    "armature": (0.0, False),
    "coulomb_velocity": (0.0, True),
    "actuator_lag": (0.0, False),
    "quantization": (0.0, True),
    "cycles": (0.0, False),
    "dwell": (0.0, False),
}
#: Parameters that take whole numbers.
INTEGER_PARAMETERS = ("delay", "substeps", "cycles")


class SpecError(InvalidParameterError):
    """A campaign spec that cannot be run: the message names the key and what is expected."""

    def __init__(self, where: str, problem: str):
        super().__init__(where, None, problem)


def settings_fields() -> tuple[str, ...]:
    from .. import SimulationSettings

    return tuple(SimulationSettings.__dataclass_fields__)


def parameter_names() -> tuple[str, ...]:
    """Every name a spec's ``[parameters]`` accepts."""
    names = [f for f in settings_fields() if f not in RESERVED]
    if "effects" in names:
        names += list(SCALE_PARAMETERS)
    return tuple(names)


@dataclass(frozen=True)
class Distribution:
    """One parameter's law: ``kind`` (``constant`` or one of :data:`KINDS`) and its arguments."""

    name: str
    kind: str
    args: tuple
    size: int | str | None = None

    def support(self) -> list:
        """Values that bound the draws: the constant, both ends of a range, every choice."""
        if self.kind == "constant":
            return [self.args[0]]
        if self.kind == "choice":
            return list(self.args)
        return [self.args[0], self.args[1]]

    def draw(self, rng: np.random.Generator, links: int):
        """One value, as plain Python (floats, ints, strings, lists)."""
        if self.kind == "constant":
            return copy.deepcopy(self.args[0])
        if self.kind == "choice":
            return copy.deepcopy(self.args[int(rng.integers(len(self.args)))])
        lo, hi = (np.asarray(a, dtype=float) for a in self.args)
        shape = lo.shape
        if self.size is not None:
            shape = (links if self.size == "links" else int(self.size),)
        if self.kind == "integers":
            return int(rng.integers(int(lo), int(hi) + 1))
        u = rng.random(shape)
        if self.kind == "uniform":
            x = lo + (hi - lo) * u
        else:
            x = np.exp(np.log(lo) + (np.log(hi) - np.log(lo)) * u)
        return x.tolist() if np.ndim(x) else float(x)


@dataclass(frozen=True)
class ControllerEntry:
    """A controller of the campaign: its ``label`` (unique), registry ``name`` and constructor ``options``."""

    label: str
    name: str
    options: dict = field(default_factory=dict)

    def resolve(self, params: dict) -> dict:
        """The options with every ``"$name"`` replaced by the case's parameter ``name``."""
        out = {}
        for k, v in self.options.items():
            if isinstance(v, str) and v.startswith("$"):
                v = params[v[1:]]
            out[k] = v
        return out


@dataclass(frozen=True)
class Spec:
    """A parsed, checked campaign (see the module's docstring); ``raw`` is the normalized dict it came from."""

    name: str
    cases: int
    seed: int
    baseline: str | None
    duration: float | None
    parameters: dict[str, Distribution]
    controllers: tuple[ControllerEntry, ...]
    raw: dict

    def with_cases(self, n: int) -> Spec:
        """The same campaign with its first ``n`` cases."""
        n = _integer("--cases", n, 1)
        return parse({**self.raw, "cases": n})

    def fingerprint(self) -> str:
        """A hash of everything but the case count: two specs with the same fingerprint draw the same cases."""
        body = {k: v for k, v in self.raw.items() if k != "cases"}
        return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:16]

    def labels(self) -> list[str]:
        return [c.label for c in self.controllers]


def load(spec) -> Spec:
    """A :class:`Spec` from a path to a TOML file, a dict or a Spec."""
    if isinstance(spec, Spec):
        return spec
    if isinstance(spec, (str, Path)):
        return parse(read_toml(spec))
    if isinstance(spec, dict):
        return parse(spec)
    raise SpecError("spec", f"expected a TOML path, a dict or a Spec, got {type(spec).__name__}")


def read_toml(path) -> dict:
    """The dict of a TOML file (``tomllib`` on Python >= 3.11, ``tomli`` before)."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]
    p = Path(path)
    if not p.is_file():
        raise SpecError(str(p), "the campaign spec does not exist" if not p.exists() else "is not a file")
    try:
        with open(p, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(str(p), f"not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(str(p), f"cannot be read: {exc}") from None


def _integer(where: str, x, low: int) -> int:
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)) or x < low:
        raise SpecError(where, f"expected an integer >= {low}, got {x!r}")
    return int(x)


def _number(where: str, x) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise SpecError(where, f"expected a finite number, got {x!r}")
    return float(x)


def _numbers(where: str, x):
    """A finite number or a list of them (one level)."""
    if isinstance(x, list):
        if not x:
            raise SpecError(where, "an empty list")
        return [_number(where, v) for v in x]
    return _number(where, x)


def parse_distribution(name: str, value) -> Distribution:
    where = f"parameters.{name}"
    if not isinstance(value, dict):
        return Distribution(name, "constant", (value,))
    kinds = [k for k in value if k in KINDS]
    extra = sorted(set(value) - set(KINDS) - {"size"})
    if extra:
        raise SpecError(where, f"unknown key {extra[0]!r}; a distribution is one of {', '.join(KINDS)} (+ size)")
    if len(kinds) != 1:
        raise SpecError(where, f"expected exactly one of {', '.join(KINDS)}, got {kinds or 'none'}")
    kind = kinds[0]
    arg = value[kind]
    size = value.get("size")
    good_size = size == "links" or (isinstance(size, int) and not isinstance(size, bool) and size > 0)
    if size is not None and not good_size:
        raise SpecError(where + ".size", f"expected an integer >= 1 or 'links', got {size!r}")
    if kind == "choice":
        if not isinstance(arg, list) or not arg:
            raise SpecError(where, "choice: expected a non-empty list of values")
        if size is not None:
            raise SpecError(where + ".size", "size goes with uniform or loguniform, not choice")
        return Distribution(name, kind, tuple(arg))
    if not isinstance(arg, list) or len(arg) != 2:
        raise SpecError(where, f"{kind}: expected [low, high], got {arg!r}")
    lo, hi = (_numbers(where, a) for a in arg)
    if kind == "integers":
        if size is not None or isinstance(lo, list) or isinstance(hi, list) or lo != int(lo) or hi != int(hi):
            raise SpecError(where, f"integers: expected two whole numbers [low, high], got {arg!r}")
        if hi < lo:
            raise SpecError(where, f"empty range [{lo:g}, {hi:g}]")
        return Distribution(name, kind, (int(lo), int(hi)))
    a, b = np.atleast_1d(lo), np.atleast_1d(hi)
    if isinstance(lo, list) != isinstance(hi, list) or a.shape != b.shape:
        raise SpecError(where, f"{kind}: low and high must both be numbers or lists of one length, got {arg!r}")
    if isinstance(lo, list) and size is not None:
        raise SpecError(where + ".size", "size goes with scalar bounds (vector bounds give their own length)")
    if np.any(b <= a):
        raise SpecError(where, f"empty range [{lo}, {hi}] (low must be < high; a fixed value is a constant)")
    if kind == "loguniform" and np.any(a <= 0):
        raise SpecError(where, f"loguniform needs low > 0, got {lo}")
    return Distribution(name, kind, (lo, hi), size)


def _check_domain(d: Distribution) -> None:
    where = f"parameters.{d.name}"
    if d.name in INTEGER_PARAMETERS:
        for v in d.support():
            if isinstance(v, bool) or not isinstance(v, int):
                raise SpecError(where, f"expected whole numbers, got {v!r}")
    if d.name not in DOMAINS:
        return
    low, open_ = DOMAINS[d.name]
    for v in d.support():
        if v is None:
            continue
        arr = np.asarray(v, dtype=object)
        try:
            vals = np.asarray(arr, dtype=float).ravel()
        except (TypeError, ValueError):
            raise SpecError(where, f"expected numbers, got {v!r}") from None
        if not np.all(np.isfinite(vals)):
            raise SpecError(where, f"must be finite, got {v!r}")
        bad = vals <= low if open_ else vals < low
        if np.any(bad):
            what = "negative mass" if d.name == "payload" else "out of range"
            raise SpecError(where, f"{what}: {v!r}; must be {'>' if open_ else '>='} {low:g}")


def parse(raw: dict) -> Spec:
    """Check a spec dict (every key known, every range non-empty, every name registered) and parse it.

    Raises :class:`SpecError` (or :class:`pinadapt.UnknownNameError`) naming the first problem.
    """
    from ..controllers import CONTROLLERS

    if not isinstance(raw, dict):
        raise SpecError("spec", f"expected a table, got {type(raw).__name__}")
    raw = copy.deepcopy(raw)
    extra = sorted(set(raw) - set(SPEC_KEYS))
    if extra:
        raise SpecError("spec", f"unknown key {extra[0]!r}; valid keys: {', '.join(SPEC_KEYS)}")
    name = raw.get("name", "campaign")
    if not isinstance(name, str):
        raise SpecError("name", f"expected a string, got {name!r}")
    cases = _integer("cases", raw.get("cases", 100), 1)
    seed = _integer("seed", raw.get("seed", 0), 0)
    duration = raw.get("duration")
    if duration is not None and not _number("duration", duration) > 0:
        raise SpecError("duration", f"must be > 0 [s], got {duration!r}")
    params_raw = raw.get("parameters", {})
    if not isinstance(params_raw, dict):
        raise SpecError("parameters", "expected a table of name = value or distribution")
    valid = parameter_names()
    params: dict[str, Distribution] = {}
    for k, v in params_raw.items():
        if k not in valid:
            hint = " (a campaign sets it per case)" if k in RESERVED else ""
            raise SpecError(f"parameters.{k}", f"unknown parameter{hint}; valid: {', '.join(valid)}")
        params[k] = parse_distribution(k, v)
        _check_domain(params[k])
    if any(k in params for k in SCALE_PARAMETERS) and "effects" not in params:
        raise SpecError("parameters", 'friction_scale / armature_scale scale a preset: set effects = "<preset>"')
    ctrl_raw = raw.get("controllers")
    if not isinstance(ctrl_raw, list) or not ctrl_raw:
        raise SpecError("controllers", "expected a non-empty list of [[controllers]] with a name each")
    entries: list[ControllerEntry] = []
    for i, c in enumerate(ctrl_raw):
        where = f"controllers[{i}]"
        if isinstance(c, str):
            c = {"name": c}
        if not isinstance(c, dict) or "name" not in c:
            raise SpecError(where, "expected a table with a name")
        extra = sorted(set(c) - set(CONTROLLER_KEYS))
        if extra:
            raise SpecError(where, f"unknown key {extra[0]!r}; valid keys: {', '.join(CONTROLLER_KEYS)}")
        if c["name"] not in CONTROLLERS:
            raise UnknownNameError("controller", c["name"], CONTROLLERS)
        options = c.get("options", {})
        if not isinstance(options, dict):
            raise SpecError(where + ".options", "expected a table of option = value")
        for k, v in options.items():
            if isinstance(v, str) and v.startswith("$") and v[1:] not in params:
                raise SpecError(f"{where}.options.{k}", f"{v!r} names no parameter; parameters: {', '.join(params)}")
        label = c.get("label", c["name"])
        if not isinstance(label, str) or label in [e.label for e in entries]:
            raise SpecError(where + ".label", f"labels must be distinct strings, got {label!r} twice or not a string")
        entries.append(ControllerEntry(label, c["name"], options))
    baseline = raw.get("baseline")
    labels = [e.label for e in entries]
    if baseline is None:
        baseline = next((e.label for e in entries if e.name == "pd"), None)
    elif baseline not in labels:
        raise UnknownNameError("baseline", baseline, labels)
    return Spec(name, cases, seed, baseline, duration, params, tuple(entries), raw)


# ------------------------------------------------------------------------------------------------ drawing a case
def case_stream(seed: int, case: int, parameter: str) -> np.random.Generator:
    """The generator of ``parameter`` in case ``case``: child ``case`` of ``SeedSequence(seed)``, extended by the
    CRC-32 of the parameter's name."""
    ss = np.random.SeedSequence(seed, spawn_key=(case, zlib.crc32(parameter.encode())))
    return np.random.default_rng(ss)


def case_seed(seed: int, case: int) -> int:
    """The seed of case ``case``'s measurement noise: the first word of its own SeedSequence child."""
    return int(np.random.SeedSequence(seed, spawn_key=(case,)).generate_state(1)[0])


def draw_case(spec: Spec, case: int, links: dict[str, int] | None = None) -> dict:
    """The parameters of case ``case`` (0-based), as plain Python values, in the spec's order.

    ``links``: moving links per robot name (for ``size = "links"``); loaded when not given.
    """
    case = _integer("case", case, 0)
    out: dict = {}
    names = list(spec.parameters)
    if "robot" in spec.parameters:  # the robot first: "links" depends on it
        names.remove("robot")
        out["robot"] = spec.parameters["robot"].draw(case_stream(spec.seed, case, "robot"), 0)
    robot = out.get("robot", "puma3")
    n_links = (links or {}).get(robot) or robot_links(robot)
    for name in names:
        out[name] = spec.parameters[name].draw(case_stream(spec.seed, case, name), n_links)
    return out


_LINKS: dict[str, int] = {}


def robot_links(robot: str) -> int:
    """Moving links of ``robot`` (cached per process)."""
    if robot not in _LINKS:
        from ..model import load_robot

        _LINKS[robot] = load_robot(robot).model.njoints - 1
    return _LINKS[robot]


def robots(spec: Spec) -> list[str]:
    """Every robot a case can draw."""
    d = spec.parameters.get("robot")
    return ["puma3"] if d is None else [str(v) for v in d.support()]


def settings_for(spec: Spec, case: int, entry: ControllerEntry, params: dict | None = None):
    """The :class:`pinadapt.SimulationSettings` of case ``case`` with controller ``entry``."""
    from .. import SimulationSettings

    p = draw_case(spec, case) if params is None else params
    fields = {k: v for k, v in p.items() if k not in SCALE_PARAMETERS}
    for k in ("payload_offset", "q0_deg", "qf_deg", "noise_std", "inertia_scale"):
        if isinstance(fields.get(k), list):
            fields[k] = tuple(fields[k])
    if spec.duration is not None and "duration" not in fields:
        fields["duration"] = spec.duration
    fields.update(_scaled_effects(p))
    seed = case_seed(spec.seed, case)
    return SimulationSettings(controller=entry.name, options=entry.resolve(p), seed=seed, **fields)


def _scaled_effects(p: dict) -> dict:
    """viscous/coulomb/armature arrays: the ``effects`` preset's (:func:`pinadapt.effects.load_preset`),
    multiplied by the drawn scales (explicit arrays override the preset in the settings)."""
    if not any(k in p for k in SCALE_PARAMETERS):
        return {}
    from ..effects import load_preset

    base = load_preset(p["effects"])
    out = {}
    if "friction_scale" in p:
        out["viscous"] = tuple((np.asarray(base["viscous"]) * p["friction_scale"]).tolist())
        out["coulomb"] = tuple((np.asarray(base["coulomb"]) * p["friction_scale"]).tolist())
    if "armature_scale" in p:
        out["armature"] = tuple((np.asarray(base["armature"]) * p["armature_scale"]).tolist())
    return out


__all__ = [
    "ControllerEntry",
    "Distribution",
    "Spec",
    "SpecError",
    "case_seed",
    "case_stream",
    "draw_case",
    "load",
    "parameter_names",
    "parse",
    "read_toml",
    "settings_for",
]
