"""The `ins-gnss` command line: a thin layer over the package; bad input -> one line, exit 2.

One module per subcommand, registered explicitly in SUBCOMMAND_MODULES (the order of
`ins-gnss --help`): each has `add_subcommand(subparsers)`, which registers the subcommand with
`func=run`, and `run(args)`, which calls the package's functions and returns the exit status.
Only the module of the command about to run is imported (`ins-gnss run` imports none of the
others), and an error at its import is an error, not a missing subcommand. An optional extra a
subcommand needs (matplotlib for plot, allantools for allan, distributed for batch
--scheduler, rosbags/pyubx2/pynmeagps for convert) is imported inside its `run`, and when it is
missing the command ends with exit status 2 and one line naming the extra to install
(extras.require, sources/optional.py).
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

from ..errors import InputError
from ..interrupts import Terminated, sigterm_raises  # noqa: F401 (Terminated: API)

EXIT_BAD_INPUT = 2

SUBCOMMAND_MODULES = ("run", "evaluate", "simulate", "plot", "batch", "convert", "allan",
                      "tune", "report", "export", "diagnose")                  # = commands


def version_text() -> str:
    """`ins-gnss --version`: the package version, Python and numpy, and which compiled kernels
    are in use (ins_gnss.compiled.status(), printed as it is)."""
    import platform

    import numpy

    from .. import __version__, compiled

    kernels = ", ".join(f"{name} {'in use' if used else 'not in use'}"
                        for name, used in compiled.status().items())
    if compiled.DISABLED:
        kernels += " (INS_GNSS_NO_COMPILED is set: the Python code runs)"
    elif not all(compiled.status().values()):
        kernels += (" (not built: the Python code of ins_gnss/kernels.py runs, the same "
                    "results, many times slower)")
    return (f"ins-gnss {__version__} (Python {platform.python_version()}, numpy "
            f"{numpy.__version__})\ncompiled kernels: {kernels}")


class _Version(argparse.Action):
    """--version, computed only when asked for (it imports the kernels)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help="show the version and whether the compiled kernels are in use, then exit"):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(version_text())
        parser.exit()


def subcommand_module(name: str):
    """The module of subcommand `name` (ins_gnss.cli.<name>), imported; whatever its import
    raises propagates."""
    return importlib.import_module(f"{__name__}.{name}")


def build_parser(command=None) -> argparse.ArgumentParser:
    """The parser; with `command` (the command about to run) only that command's module is
    imported (import time: `ins-gnss run` needs none of the others)."""
    parser = argparse.ArgumentParser(prog="ins-gnss", description=(
        "Loosely coupled INS/GNSS: tangential-frame strapdown with a closed-loop error-state "
        "Kalman filter."))
    parser.add_argument("--version", action=_Version)
    sub = parser.add_subparsers(dest="command", required=True)
    for name in SUBCOMMAND_MODULES:
        if command is None or name == command:
            subcommand_module(name).add_subcommand(sub)
    return parser


def main(argv=None) -> int:
    words = [a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("-")]
    command = words[0] if words and words[0] in SUBCOMMAND_MODULES else None
    parser = build_parser(command)
    args = parser.parse_args(argv)
    try:
        with sigterm_raises():
            return int(args.func(args) or 0)
    except InputError as exc:
        print(f"ins-gnss: error: {exc}".replace("\n", " "), file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("ins-gnss: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print("ins-gnss: terminated", file=sys.stderr)
        return 143


def console_main() -> None:
    """The `ins-gnss` command (and `python -m ins_gnss`): main(), then the process ends with its
    status without the interpreter's teardown. pyarrow's native thread pools can still hold a
    worker at teardown (after an error while a file was being read ahead, or at random), and
    destroying it aborts the process ('terminate called without an active exception', exit
    134, apache/arrow#34314) after the right message and status were already decided. Every
    output is complete or removed before main() returns; only the standard streams need
    flushing. A reader that closes the pipe early (`ins-gnss --version | head -0`) ends it
    quietly with status 1, as a broken pipe has nothing left to say. multiprocessing's exit
    handlers, which the teardown would run, are run here (_release_multiprocessing): without
    them every `ins-gnss batch` left its pymp-* folder in the temporary folder."""
    try:
        code = main()
    except SystemExit as exc:            # argparse: --help, --version (0), a usage error (2)
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        if isinstance(exc.code, str):
            print(exc.code, file=sys.stderr)
    except BrokenPipeError:
        _release_multiprocessing()
        os._exit(1)
    _release_multiprocessing()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):       # a closed pipe: nothing more can be said there
            pass
    os._exit(code)


def _release_multiprocessing() -> None:
    """What multiprocessing does at interpreter exit (util._exit_function, its atexit
    handler), for a process that ends with os._exit: stop the children left running and run
    the finalizers, among them the removal of its pymp-* temporary folder (the batch fork
    server's socket). Nothing when multiprocessing was never imported."""
    util = sys.modules.get("multiprocessing.util")
    if util is not None:
        try:
            util._exit_function()
        except Exception:                # pragma: no cover - best effort on the way out
            pass
