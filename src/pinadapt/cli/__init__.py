"""The ``pinadapt`` command: argparse subcommands, each a thin layer over the public API.

Every subcommand lives in its own module of this package with two functions, ``add_parser(subparsers)`` and
``run(args) -> int``; heavy imports happen inside ``run``, and inside ``add_parser`` only after its first statement,
``sub.add_parser(name, help=...)``: a command line builds the options of its own subcommand only, the others get
their name (and, for ``pinadapt --help``, their help), so that it imports no other subcommand's modules. Errors of
the package's own types end the command with exit status 2 and one line on stderr, never a traceback; Ctrl-C ends
it with status 130.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

#: Subcommands, in the order ``--help`` lists them.
COMMANDS = ("simulate", "paper", "view", "plot", "robots", "bench", "arms", "faults", "campaign", "real-loop")


def _columns() -> int:
    """The terminal's width as ``shutil.get_terminal_size().columns`` gives it (``COLUMNS``, else the terminal of
    standard output, else 80), without importing ``shutil`` (and its ``bz2``, ``lzma``), which a run needs not."""
    try:
        columns = int(os.environ["COLUMNS"])
    except (KeyError, ValueError):
        columns = 0
    if columns <= 0:
        try:
            columns = os.get_terminal_size(sys.__stdout__.fileno()).columns or 80  # type: ignore[union-attr]
        except (AttributeError, ValueError, OSError):
            columns = 80
    return columns


class _Formatter(argparse.HelpFormatter):
    """argparse's help formatter, its width from :func:`_columns` (argparse's own: ``shutil``'s width - 2)."""

    def __init__(self, prog: str, **kw):
        kw.setdefault("width", _columns() - 2)
        super().__init__(prog, **kw)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line on stderr (status 2), like the package's own errors."""

    def __init__(self, *args, **kw):
        kw.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kw)

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class _NameOnlyError(Exception):
    """Raised by :class:`_Names` once a subcommand's name and help are recorded: its options are not built."""


class _Names:
    """Stands in for the subparsers action in a subcommand's ``add_parser``: keeps its name and help, nothing else."""

    def __init__(self, sub):
        self._sub = sub

    def add_parser(self, name: str, **kw):
        self._sub.add_parser(name, help=kw.get("help"))
        raise _NameOnlyError


def chosen_command(argv: list[str] | None) -> str | None:
    """The subcommand a command line names: its first argument that is not an option (None: none)."""
    args = sys.argv[1:] if argv is None else argv
    return next((a for a in args if not a.startswith("-")), None)


def build_parser(only: str | None = "all") -> argparse.ArgumentParser:
    """The ``pinadapt`` parser: every subcommand's options (``only="all"``), or those of subcommand ``only`` alone
    (the other subcommands by name only, their modules not imported: no output of that command line shows their
    help; ``None`` or an unknown name: all by name and help, enough for ``pinadapt --help`` and for the error that
    lists the valid subcommands)."""
    parser = _Parser(
        prog="pinadapt",
        description="Model-based and adaptive control of robot manipulators on Pinocchio (Lee & Chung 1982).",
    )
    parser.add_argument("--version", action="version", version=f"pinadapt {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        if only in COMMANDS and name != only:  # a known subcommand chosen: the others by name, their modules unread
            sub.add_parser(name)
            continue
        try:
            mod = importlib.import_module(f"{__name__}.{name.replace('-', '_')}")
        except ModuleNotFoundError as exc:  # a command whose module is not there
            if exc.name != f"{__name__}.{name.replace('-', '_')}":
                raise
            continue
        try:
            mod.add_parser(sub if only in ("all", name) else _Names(sub))
        except _NameOnlyError:
            pass
    return parser


def _version() -> str:
    from .. import __version__

    return __version__


def _install_signal_handlers() -> None:
    """Ctrl-C (SIGINT) and SIGTERM end a command through KeyboardInterrupt, so ``with`` blocks close servers.

    A shell starting a command in the background ignores SIGINT for it; the handler is installed explicitly so
    that ``kill -INT`` still stops it cleanly. Only in the main thread (signal handlers cannot be set elsewhere).
    """
    import signal

    def _interrupt(signum, frame):
        raise KeyboardInterrupt

    try:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    except ValueError:  # not the main thread, where alone handlers can be set: nothing was set
        return
    signal.signal(signal.SIGTERM, _interrupt)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pinadapt`` console script."""
    import gc

    from ..exceptions import PinadaptError

    # The process's own command line (argv None): no collection while the parser's imports load the modules, whose
    # objects live as long as the process; they are then frozen out of later collections (gc.freeze). A caller's
    # main([...]) in its own process (tests) leaves the collector alone.
    collecting = argv is None and gc.isenabled()
    if collecting:
        gc.disable()
    _install_signal_handlers()
    from ..blas import environment_limits, limit_blas_threads, limited_by_environment

    raw = os.environ.get("PINADAPT_BLAS_THREADS", "1")
    try:
        threads = int(raw)
    except ValueError:
        threads = 0
    if threads < 1:
        if collecting:
            gc.enable()
        print(f"pinadapt: error: PINADAPT_BLAS_THREADS={raw!r}: expected an integer >= 1", file=sys.stderr)
        return 2
    # numpy not loaded yet and the environment already starting every BLAS at the limit: it loads with it
    preset = "numpy" not in sys.modules and environment_limits(threads)
    try:
        parser = build_parser(chosen_command(argv))
        args = parser.parse_args(argv)
        if not getattr(args, "command", None):
            parser.print_help()
            return 0
        import numpy  # noqa: F401  (its BLAS must be loaded for the limit to reach it; --help does without both)

        if preset:
            limited_by_environment(threads)
        else:
            limit_blas_threads(threads)
    finally:
        if collecting:
            gc.freeze()
            gc.enable()
    try:
        return int(args.func(args) or 0)
    except PinadaptError as exc:
        print(f"pinadapt {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"pinadapt {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
