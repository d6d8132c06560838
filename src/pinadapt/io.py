"""Writing files so that an interrupted run never leaves a half-written file that looks complete."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from .exceptions import InvalidParameterError


def check_writable(path: str | Path, name: str = "output path") -> Path:
    """Refuse, before any work is done, an output path whose parent cannot hold files."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    for p in (parent, *parent.parents):
        if p.exists():
            if not p.is_dir():
                raise InvalidParameterError(name, str(path), f"{str(p)!r} is a file, not a folder")
            if not os.access(p, os.W_OK):
                raise InvalidParameterError(name, str(path), f"folder {str(p)!r} is not writable")
            break
    if path.is_dir():
        raise InvalidParameterError(name, str(path), "is a folder, expected a file name")
    return path


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to a temporary file beside ``path``, fsync it, then rename it over ``path``."""
    path = check_writable(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes it 0600: give the result the permissions open() would
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, obj) -> Path:
    """Write ``obj`` as JSON, atomically; NaN and infinities become ``null`` (strict JSON has no NaN)."""
    text = json.dumps(jsonable(obj), indent=2, sort_keys=False, allow_nan=False)
    return atomic_write_text(path, text + "\n")


def jsonable(obj):
    """``obj`` with numpy values turned into Python ones and non-finite floats into None, recursively."""
    import math

    import numpy as np

    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        x = float(obj)
        return x if math.isfinite(x) else None
    if isinstance(obj, (np.integer, np.bool_)):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if obj is None or isinstance(obj, (str, int, bool)):
        return obj
    return _json_default(obj)


def _json_default(o):
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


class JournalFile:
    """A file of lines appended as work finishes (``results.jsonl``): each :meth:`append` is flushed and fsynced,
    so an interruption loses at most the lines of the write it cut, and leaves at most one truncated last line.

    ``keep``: bytes of the existing file to keep (a truncated tail found by the reader is cut off first); None
    keeps it whole. Use as a context manager.
    """

    def __init__(self, path: str | Path, keep: int | None = None, *, sync: bool = True):
        self.path = Path(path)
        self.sync = sync
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "ab")  # noqa: SIM115 - closed by close()
        if keep is not None and keep < self._fh.tell():
            self._fh.truncate(keep)

    def append(self, lines: list[str]) -> None:
        """Append ``lines`` (each without its newline) at once."""
        if not lines:
            return
        self._fh.write("".join(line + "\n" for line in lines).encode("utf-8"))
        self._fh.flush()
        if self.sync:
            os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()

    def __enter__(self) -> JournalFile:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
