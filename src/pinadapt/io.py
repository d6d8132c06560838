"""Writing outputs so that nothing but the named output changes, and an interrupted run leaves no half-written file.

- :func:`check_writable` checks a destination before any work: only a regular file (or a new name) is ever
  replaced, never a device, a link, a pipe or a folder; the nearest existing folder must accept a new file (a
  real probe: a temporary file created and removed at once, so that read-only mounts and ``/sys`` are caught,
  which ``os.access`` misses as root) and have free space. ``-`` names standard output on purpose.
- :func:`atomic_write_bytes` writes a temporary file beside the target, fsyncs it and renames it over the target;
  a failure (a full disk, a folder that became read-only) removes the temporary file and any folder it created
  and raises :class:`~pinadapt.exceptions.OutputError`, one line naming the path and the errno.
- :func:`staged_folder` builds a folder of results in a hidden staging folder and swaps them in at the end, with
  SIGINT/SIGTERM held back during the swap, so that the folder holds one complete run or the previous one.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import shutil
import signal
import stat
import sys
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from .exceptions import InvalidParameterError, OutputError

#: The output name that means standard output.
STDOUT = "-"


def is_stdout(path) -> bool:
    """True for the name ``-`` (write to standard output)."""
    return path is not None and str(path) == STDOUT


def _kind(mode: int) -> str:
    if stat.S_ISLNK(mode):
        return "a symbolic link"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISFIFO(mode):
        return "a named pipe"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def describe_os_error(exc: OSError) -> str:
    """``No space left on device (ENOSPC)``: the message and the errno's name of an OS error."""
    name = errno.errorcode.get(exc.errno or 0, "")
    text = exc.strerror or str(exc)
    return f"{text} ({name})" if name else text


def _free_bytes(folder: Path) -> int | None:
    try:
        st = os.statvfs(folder)
    except (OSError, AttributeError):
        return None
    blocks = st.f_bfree if hasattr(os, "geteuid") and os.geteuid() == 0 else st.f_bavail
    return blocks * st.f_frsize


def check_writable(path: str | Path, name: str = "output path", *, size: int = 0) -> Path:
    """Refuse, before any work is done, an output path that cannot or must not be written.

    Parameters
    ----------
    path : the output file; ``-`` is standard output (always accepted).
    name : the option's name, for the message.
    size : the output's expected size [bytes]; the destination's free space must hold it.

    Raises
    ------
    InvalidParameterError
        For a path that is a folder, a device, a symbolic link, a pipe or a socket (only regular files are
        replaced), below a file, in a folder that does not accept a new file, or on a disk without the space.
    """
    if is_stdout(path):
        return Path(STDOUT)
    path = Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        st = None
    except OSError as exc:  # ENOTDIR (a parent is a file), ELOOP, EACCES
        st = None
        if exc.errno not in (errno.ENOTDIR,):
            raise InvalidParameterError(name, str(path), describe_os_error(exc)) from exc
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            raise InvalidParameterError(name, str(path), "is a folder, expected a file name")
        if not stat.S_ISREG(st.st_mode):
            raise InvalidParameterError(
                name,
                str(path),
                f"{str(path)!r} is {_kind(st.st_mode)}: pinadapt replaces only regular files "
                f"(give {STDOUT} to write to standard output)",
            )
    parent = path.parent if str(path.parent) else Path(".")
    for p in (parent, *parent.parents):
        if os.path.lexists(p) or p.exists():
            if not p.is_dir():
                raise InvalidParameterError(name, str(path), f"{str(p)!r} is a file, not a folder")
            _probe(p, name, path)
            free = _free_bytes(p)
            if free is not None and free < max(int(size), 1):
                raise InvalidParameterError(
                    name, str(path), f"no space left on the device of {str(p)!r} ({free} bytes free, needs {size})"
                )
            break
    return path


def _probe(folder: Path, name: str, path: Path) -> None:
    """Create and remove a temporary file in ``folder``: the one test that read-only mounts and /sys cannot fool."""
    if not os.access(folder, os.W_OK):
        raise InvalidParameterError(name, str(path), f"folder {str(folder)!r} is not writable")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".pinadapt-probe-", dir=folder)
    except OSError as exc:
        raise InvalidParameterError(
            name, str(path), f"folder {str(folder)!r} is not writable ({describe_os_error(exc)})"
        ) from exc
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(tmp)


def _missing_dirs(folder: Path) -> list[Path]:
    """The folders of ``folder``'s chain that do not exist yet, outermost first."""
    out = []
    for p in (folder, *folder.parents):
        if p.exists():
            break
        out.append(p)
    return out[::-1]


def _remove_dirs(dirs: list[Path]) -> None:
    for d in reversed(dirs):
        with contextlib.suppress(OSError):
            d.rmdir()  # only if empty


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to a temporary file beside ``path``, fsync it, then rename it over ``path``.

    ``-`` writes to standard output. Raises :class:`~pinadapt.exceptions.OutputError` when the write fails (a
    full disk, a read-only folder), after removing the temporary file and the folders it created.
    """
    if is_stdout(path):
        out = sys.stdout.buffer if hasattr(sys.stdout, "buffer") else None
        if out is None:
            sys.stdout.write(data.decode("utf-8", "replace"))
        else:
            sys.stdout.flush()
            out.write(data)
            out.flush()
        return Path(STDOUT)
    path = check_writable(path)
    created = _missing_dirs(path.parent)
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes it 0600: give the result the permissions open() would
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        try:  # the place may have changed since the check: never rename over anything but a regular file
            mode = os.lstat(path).st_mode
        except FileNotFoundError:
            mode = None
        if mode is not None and not stat.S_ISREG(mode):
            raise OutputError(str(path), f"it is now {_kind(mode)}; pinadapt replaces only regular files")
        os.replace(tmp, path)
        tmp = None
    except BaseException as exc:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        _remove_dirs(created)
        if isinstance(exc, OSError):
            raise OutputError(str(path), describe_os_error(exc)) from exc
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


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back (delivered when the block ends): a swap of files is not cut in the middle."""
    sigs = {signal.SIGINT, signal.SIGTERM}
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


_STAGE_NAME = re.compile(r"^\.pinadapt-(?:staging|old)-(\d+)-")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return True  # another user's process, or a pid that cannot be probed: leave its folder alone
    return True


def _remove_stale_stages(out: Path) -> None:
    """Remove the staging folders that a killed process (SIGKILL, a power cut) left in ``out``: those named
    with the pid of a process that no longer runs."""
    for entry in os.listdir(out):
        m = _STAGE_NAME.match(entry)
        if m and not _alive(int(m.group(1))) and (out / entry).is_dir() and not (out / entry).is_symlink():
            shutil.rmtree(out / entry, ignore_errors=True)


@contextlib.contextmanager
def staged_folder(out: str | Path, owned: Iterable[str] = (), name: str = "--out") -> Iterator[Path]:
    """Build a folder of results in a hidden staging folder inside ``out``, then swap them in, all at once.

    The body writes into the yielded folder. When it ends normally, every entry it made replaces the entry of
    the same name in ``out``, and the entries named in ``owned`` that the body did not make (a previous run's
    files) are removed, with SIGINT and SIGTERM held back; other files in ``out`` are left alone. When the body
    raises (an error, Ctrl-C, SIGTERM), the staging folder is removed, and ``out`` too if this call created it:
    ``out`` holds the previous complete run, or nothing.

    Raises
    ------
    InvalidParameterError
        When ``out`` is not a folder or does not accept files (checked first).
    OutputError
        When the swap fails.
    """
    out = Path(out)
    check_writable(out / ".pinadapt-staging", name)
    created = _missing_dirs(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        _remove_stale_stages(out)
        stage = Path(tempfile.mkdtemp(prefix=f".pinadapt-staging-{os.getpid()}-", dir=out))
    except OSError as exc:
        _remove_dirs(created)
        raise OutputError(str(out), describe_os_error(exc)) from exc
    try:
        yield stage
        with _signals_held():
            trash = Path(tempfile.mkdtemp(prefix=f".pinadapt-old-{os.getpid()}-", dir=out))
            made = sorted(os.listdir(stage))
            for entry in sorted(set(owned) | set(made)):
                if os.path.lexists(out / entry):
                    os.rename(out / entry, trash / entry)
            for entry in made:
                os.rename(stage / entry, out / entry)
            stage.rmdir()
            shutil.rmtree(trash, ignore_errors=True)
    except BaseException as exc:
        shutil.rmtree(stage, ignore_errors=True)
        _remove_dirs(created)
        if isinstance(exc, OSError):
            raise OutputError(str(out), describe_os_error(exc)) from exc
        raise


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
