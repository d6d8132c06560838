"""The ``.npz`` file of a run: :meth:`SimulationResult.save` and :meth:`SimulationResult.load`.

Its own module, imported by the runs that save or load, so that a run that does neither compiles and imports none
of it (nor ``json``, ``zipfile``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from .result import SimulationResult


def save(result: SimulationResult, path: str | Path) -> Path:
    """Write ``result`` to ``path`` (``.npz``), atomically: :meth:`SimulationResult.save`."""
    import io

    from .io import _json_default, atomic_write_bytes  # (pinadapt.io, imported by the runs that save)

    arrays = {k: getattr(result, k) for k in result._ARRAYS}
    arrays.update({k: getattr(result, k) for k in result._OPTIONAL if getattr(result, k) is not None})
    arrays.update({f"diag__{k}": np.asarray(v) for k, v in result.diagnostics.items()})
    meta = {
        "settings": result.settings,
        "diverged": bool(result.diverged),
        "reason": result.reason,
        "steps": int(result.steps),
        "wall_time_s": float(result.wall_time_s),
    }
    arrays["meta_json"] = np.array(json.dumps(meta, default=_json_default))  # numpy values in settings too
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    path = Path(path)
    atomic_write_bytes(path, buf.getvalue())
    return path


def load(cls: type[SimulationResult], path: str | Path) -> SimulationResult:
    """Read a run written by :func:`save`, trusting nothing in the file: :meth:`SimulationResult.load`."""
    import zipfile
    import zlib

    from .exceptions import PinadaptError

    path = Path(path)
    try:
        arrays, meta = _read_npz(path, cls._ARRAYS + cls._OPTIONAL)
        diag = {k[len("diag__") :]: v for k, v in arrays.items() if k.startswith("diag__")}
        kwargs: dict[str, Any] = {k: arrays[k] for k in cls._ARRAYS + cls._OPTIONAL if k in arrays}
        result = cls(**kwargs, diagnostics=diag, **meta)
        _check_layout(result)
    except _BadRunError as exc:
        raise PinadaptError(f"{str(path)!r} is not a pinadapt run (.npz): {exc}") from None
    except (OSError, EOFError, ValueError, zipfile.BadZipFile, zlib.error) as exc:
        # An empty file raises EOFError, a truncated one BadZipFile, a corrupt deflate stream zlib.error.
        raise PinadaptError(f"{str(path)!r} is not a pinadapt run (.npz): {exc}") from exc
    return result


class _BadRunError(Exception):
    """A problem of a saved run's content (turned into the one PinadaptError of :meth:`SimulationResult.load`)."""


#: Members a run may hold besides its arrays and diagnostics, and the keys of its metadata.
_META_KEYS: dict[str, type | tuple[type, ...]] = {
    "settings": dict,
    "diverged": bool,
    "reason": str,
    "steps": int,
    "wall_time_s": (int, float),
}
#: At most this many members (the arrays and a few dozen diagnostics).
_MAX_MEMBERS = 512


def _read_npz(path: Path, names: tuple[str, ...]) -> tuple[dict[str, np.ndarray], dict]:
    """The arrays and the metadata of a saved run, each member's size and header checked before its data is read."""
    import zipfile

    from . import budget

    limit = budget.memory_budget()
    with zipfile.ZipFile(path) as z:
        infos = z.infolist()
        if len(infos) > _MAX_MEMBERS:
            raise _BadRunError(f"{len(infos)} members (a run has fewer than {_MAX_MEMBERS})")
        total = sum(i.file_size for i in infos)
        if total > limit:
            raise _BadRunError(
                f"its members declare {budget.gib(total)} uncompressed "
                f"({budget.gib(sum(i.compress_size for i in infos))} compressed), above the memory budget of "
                f"{budget.gib(limit)} ({budget.ENV_MEMORY} raises it)"
            )
        members = {i.filename[:-4]: i for i in infos if i.filename.endswith(".npy")}
        missing = [k for k in ("meta_json", *names) if k not in members and k not in SimulationResult._OPTIONAL]
        if missing:
            raise _BadRunError(f"no array {missing[0]!r}")
        extra = sorted(set(members) - {"meta_json", *names} - {k for k in members if k.startswith("diag__")})
        if extra:
            raise _BadRunError(f"unexpected member {extra[0]!r}")
        arrays = {}
        for key, info in members.items():
            with z.open(info) as fh:
                version = np.lib.format.read_magic(fh)
                header = (
                    np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
                )
                shape, fortran, dtype = header(fh)
                if dtype.hasobject:
                    raise _BadRunError(f"{key!r} holds Python objects")
                nbytes = int(np.prod(shape, dtype=np.float64)) * dtype.itemsize
                if nbytes > info.file_size:
                    raise _BadRunError(
                        f"{key!r} declares shape {shape} ({nbytes} bytes) in a member of {info.file_size}"
                    )
                data = fh.read(nbytes + 1)
                if len(data) != nbytes:
                    raise _BadRunError(f"{key!r} holds {len(data)} bytes of data, its header says {nbytes}")
                arr = np.frombuffer(data, dtype=dtype).reshape(shape, order="F" if fortran else "C")
                arrays[key] = arr.copy()
    raw = arrays.pop("meta_json")
    if raw.shape != () or raw.dtype.kind != "U":
        raise _BadRunError("meta_json is not one string")
    try:
        meta = json.loads(str(raw))
    except json.JSONDecodeError as exc:
        raise _BadRunError(f"meta_json is not JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise _BadRunError(f"meta_json is a {type(meta).__name__}, expected an object")
    if set(meta) != set(_META_KEYS):
        odd = sorted(set(meta) ^ set(_META_KEYS))
        raise _BadRunError(f"meta_json key {odd[0]!r} {'is unexpected' if odd[0] in meta else 'is missing'}")
    for key, kind in _META_KEYS.items():
        ok = isinstance(meta[key], kind) and not (kind is int and isinstance(meta[key], bool))
        if not ok:
            raise _BadRunError(
                f"meta_json {key!r} is {type(meta[key]).__name__}, expected {getattr(kind, '__name__', 'a number')}"
            )
    if not isinstance(meta["settings"].get("robot", ""), str):
        raise _BadRunError("settings 'robot' is not a string")
    return arrays, meta


def _check_layout(r: SimulationResult) -> None:
    """Shapes and dtypes of every array against N = len(t) - 1 and nq, nv of q, v; finite recorded samples."""
    t = r.t
    if t.ndim != 1 or t.dtype.kind != "f":
        raise _BadRunError(f"t has shape {t.shape} and dtype {t.dtype}, expected (N + 1,) floats")
    if len(t) < 2:
        raise _BadRunError(f"t has {len(t)} sample{'s' if len(t) != 1 else ''}; a run has at least 2")
    if not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)):
        raise _BadRunError("t is not finite and increasing")
    N = len(t) - 1
    for name in ("q", "v"):
        a = getattr(r, name)
        if a.ndim != 2 or a.shape[0] != N + 1 or a.shape[1] < 1:
            raise _BadRunError(f"{name} has shape {a.shape}, expected ({N + 1}, n) for the {N + 1} samples of t")
    nq, nv = r.q.shape[1], r.v.shape[1]
    want = {
        "q_true": (N + 1, nq), "v_true": (N + 1, nv), "q_ref": (N + 1, nq), "v_ref": (N + 1, nv),
        "a_ref": (N + 1, nv), "error": (N + 1, nv), "tau": (N, nv), "tau_cmd": (N, nv), "tau_ff": (N, nv),
        "tau_fb": (N, nv), "saturated": (N, nv), "step_time_s": (N,),
    }  # fmt: skip
    for name, shape in want.items():
        a = getattr(r, name)
        kind = "b" if name == "saturated" else "f"
        if name == "step_time_s" and a.shape == (0,):  # a hand-made result without timings (the default)
            continue
        if a.shape != shape or a.dtype.kind != kind:
            raise _BadRunError(
                f"{name} has shape {a.shape} and dtype {a.dtype}, expected {shape} "
                f"{'booleans' if kind == 'b' else 'floats'} (N = {N}, nq = {nq}, nv = {nv})"
            )
    em = r.error_measured
    if em is not None and (em.shape != (N + 1, nv) or em.dtype.kind != "f"):
        raise _BadRunError(f"error_measured has shape {em.shape} and dtype {em.dtype}, expected ({N + 1}, {nv}) floats")
    for name, a in r.diagnostics.items():
        if a.ndim < 1 or a.shape[0] != N or a.dtype.kind not in "fbiu":
            raise _BadRunError(
                f"diagnostic {name!r} has shape {a.shape} and dtype {a.dtype}, expected ({N}, ...) numbers"
            )
    if not 0 <= r.steps <= N:
        raise _BadRunError(f"steps = {r.steps}, expected 0 to {N}")
    period = r.settings.get("period")
    if isinstance(period, (int, float)) and not math.isclose(float(t[1] - t[0]), float(period), rel_tol=1e-6):
        raise _BadRunError(f"t is sampled every {t[1] - t[0]:g} s, the settings say period = {period!r} s")
    if not np.all(np.isfinite(r.q_ref)):
        raise _BadRunError("q_ref is not finite")
    k = r.steps if r.diverged else r.steps + 1  # a diverged run's last sample may be what was not finite
    for name in ("q", "v", "q_true", "v_true", "error", "tau"):
        n = min(k, r.steps) if name == "tau" else k
        if not np.all(np.isfinite(getattr(r, name)[:n])):
            raise _BadRunError(f"{name} is not finite over the {n} recorded samples (steps = {r.steps})")
