"""The `ins-gnss` command line: a thin layer over the package; bad input -> one line, exit 2."""
from __future__ import annotations

import argparse
import math
import os
import signal
import sys

from .errors import InputError

EXIT_BAD_INPUT = 2


def _output_rate(text):
    """--output-rate HZ: a finite number > 0 (None: every IMU epoch)."""
    if text is None:
        return None
    try:
        rate = float(text)
    except ValueError:
        rate = math.nan
    if not math.isfinite(rate) or rate <= 0:
        raise InputError(f"--output-rate: expected a rate in Hz > 0, got {text!r}")
    return rate


def _run(args) -> int:
    from .pipeline import run_files
    from .progress import Bar

    rate = _output_rate(args.output_rate)
    with Bar("navigating", unit=" rows", quiet=args.quiet, unit_scale=True) as bar:
        run_files(args.imu_csv, args.gnss_csv, args.config, args.output,
                  log=None if args.quiet else sys.stderr, output_rate=rate, force=args.force,
                  progress=bar, smooth=args.smooth, forward_output=args.forward_output,
                  odometer_csv=args.odometer)
    return 0


def version_text() -> str:
    """`ins-gnss --version`: the package version, Python and numpy, and which compiled kernels
    are in use (ins_gnss.compiled.status(), printed as it is)."""
    import platform

    import numpy

    from . import __version__, compiled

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


RUN_DESCRIPTION = """\
Navigate: fuse IMU_CSV and GNSS_CSV into SOLUTION_CSV (and SOLUTION.gnss.csv beside it: one row
per fix with accepted, nis, dof and the innovations). Formats, frames and units: docs/formats.md.

IMU_CSV   header row, one row per sample, strictly increasing time (s); either form:
            increments  time,dtheta_x,dtheta_y,dtheta_z,dvel_x,dvel_y,dvel_z   (rad, m/s over
                        the interval ending at time)
            rates       time,gyro_x,gyro_y,gyro_z,accel_x,accel_y,accel_z     (rad/s, m/s^2)
          body axes x forward, y right, z down; extra columns are ignored.
GNSS_CSV  time,lat,lon,height (s, deg, deg, m above the WGS-84 ellipsoid) of the antenna;
          optional sigma_n,sigma_e,sigma_d (m, 1 sigma), vel_n,vel_e,vel_d (m/s, local NED)
          and sigma_vn,sigma_ve,sigma_vd (m/s).
CONFIG    TOML in datasheet units: [imu] noise and bias figures, [gnss] lever_arm,
          [initial] attitude/velocity/origin, [filter]; every key optional, unknown keys are
          errors.

Bad input ends with exit status 2 and one line naming the file, row or key. So do files that
contradict each other (gyros in degrees, lat/lon in radians or swapped, ...): before the run
when the files alone show it, after it when the fixes and the IMU disagree (most fixes
rejected, or a median NIS/dof above 100); --force navigates and keeps the solution anyway.
"""


SUBCOMMAND_MODULES = ("evaluate", "simulate", "plot", "batch", "convert", "allan")   # = commands


def build_parser(command=None) -> argparse.ArgumentParser:
    """The parser; with `command` (the command about to run) only that command's module is
    imported (import time: `ins-gnss run` needs none of the others)."""
    parser = argparse.ArgumentParser(prog="ins-gnss", description=(
        "Loosely coupled INS/GNSS: tangential-frame strapdown with a closed-loop error-state "
        "Kalman filter."))
    parser.add_argument("--version", action=_Version)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="navigate: IMU CSV + GNSS CSV -> solution CSV",
                         description=RUN_DESCRIPTION,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    run.add_argument("imu_csv", metavar="IMU_CSV",
                     help="IMU samples: CSV, or Parquet for a .parquet name")
    run.add_argument("gnss_csv", metavar="GNSS_CSV",
                     help="GNSS fixes: CSV, or Parquet for a .parquet name")
    run.add_argument("-c", "--config", metavar="CONFIG",
                     help="TOML configuration (defaults if omitted)")
    run.add_argument("-o", "--output", required=True, metavar="SOLUTION_CSV",
                     help="solution to write: CSV, or Parquet for a .parquet name (refused "
                          "if it or its .gnss side file would overwrite an input)")
    run.add_argument("--output-rate", metavar="HZ", default=None,
                     help="solution rows per second: the first IMU epoch at or after each "
                          "1/HZ s from the start (default: every IMU epoch)")
    run.add_argument("--odometer", metavar="ODO_CSV", default=None,
                     help="odometer speeds `time,speed` (s, m/s signed) fused as measurements "
                          "([vehicle] odometer_std, odometer_lever_arm, odometer_scale_std)")
    run.add_argument("--force", action="store_true",
                     help="navigate and keep the solution even when the files contradict "
                          "each other (the warning is still printed)")
    run.add_argument("--smooth", action="store_true",
                     help="write the fixed-interval (forward-backward) smoother's solution: every "
                          "epoch estimated from all the fixes, before and after it; same columns")
    run.add_argument("--forward-output", metavar="CSV", default=None,
                     help="with --smooth: also write the forward filter's solution to CSV")
    run.add_argument("-q", "--quiet", action="store_true",
                     help="no progress bar and no summary line on stderr (warnings stay)")
    run.set_defaults(func=_run)
    for module in SUBCOMMAND_MODULES:
        if command is not None and module != command:
            continue
        try:
            mod = __import__(f"ins_gnss.{module}", fromlist=["add_subcommand"])
        except ImportError:             # a tool not present in this installation
            continue
        mod.add_subcommand(sub)
    return parser


class Terminated(BaseException):
    """SIGTERM, raised like KeyboardInterrupt so that every temporary output and the smoother's
    epoch log are removed on the way out (a BaseException: no `except Exception` stops it)."""


def _terminate(signum, frame):
    raise Terminated


def main(argv=None) -> int:
    words = [a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("-")]
    command = words[0] if words and words[0] in ("run",) + SUBCOMMAND_MODULES else None
    parser = build_parser(command)
    args = parser.parse_args(argv)
    try:
        previous, installed = signal.signal(signal.SIGTERM, _terminate), True
    except ValueError:                   # not the main thread: leave SIGTERM alone
        previous, installed = None, False
    try:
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
    finally:
        if installed:
            signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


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


if __name__ == "__main__":
    console_main()
