"""The ``nyud`` command line.

Every subcommand lives in its own module under :mod:`nyud.cli.commands` (discovered
automatically) or in a third-party package registered under the ``nyud.commands`` entry-point
group. A command module defines::

    def register(subparsers) -> None:
        parser = subparsers.add_parser("name", help="...", description="...")
        parser.add_argument(...)
        parser.set_defaults(func=run)

    def run(args) -> int: ...

``run`` returns the exit code. Library errors (:class:`nyud.errors.NyudError`) become one line
on stderr (``nyud: <message>``) and their ``exit_code`` (2 for user faults); operating-system
errors (read-only or full disk, permissions; HDF5's too) become ``nyud: PATH: reason`` and exit
2; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from importlib.metadata import entry_points

from nyud import __version__, progress
from nyud.cli.common import describe_os_error
from nyud.errors import NyudError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nyud",
        description="Build NYU-Depth-style RGB-D datasets and benchmark methods on them.",
    )
    parser.add_argument("--version", action="version", version=f"nyud {__version__}")
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress bars")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers.required = True
    from nyud.cli import commands

    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        importlib.import_module(f"{commands.__name__}.{info.name}").register(subparsers)
    for entry in entry_points(group="nyud.commands"):
        entry.load()(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    args = parser.parse_args(argv)
    progress.set_enabled(not args.quiet)
    try:
        code = args.func(args)
    except NyudError as exc:
        if args.debug:
            raise
        print(f"nyud: {exc}", file=sys.stderr)
        return exc.exit_code
    except BrokenPipeError:  # before OSError, of which it is one
        return _closed_pipe()
    except OSError as exc:
        # a read-only or full disk, a missing permission: the user's environment, not a bug
        if args.debug:
            raise
        print(f"nyud: {describe_os_error(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("nyud: interrupted", file=sys.stderr)
        return 130
    try:
        sys.stdout.flush()  # a reader that stopped early (`| head`) shows here, quietly handled
    except BrokenPipeError:
        return _closed_pipe()
    return int(code or 0)


def _closed_pipe() -> int:
    """The reader of our output went away (``nyud ... | head``): stop quietly, as Unix tools do.

    stdout is pointed at /dev/null so that Python's own flush at exit cannot raise again; the
    status is 141 (128 + SIGPIPE), what a shell reports for a tool killed by SIGPIPE.
    """
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # pragma: no cover - stdout without a file descriptor
        pass
    return 141


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
