"""The `ins-gnss` command line: a thin layer over the package; bad input -> one line, exit 2."""
from __future__ import annotations

import argparse
import math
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
    run_files(args.imu_csv, args.gnss_csv, args.config, args.output,
              log=None if args.quiet else sys.stderr, output_rate=_output_rate(args.output_rate),
              odometer_csv=args.odometer)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ins-gnss", description=(
        "Loosely coupled INS/GNSS: tangential-frame strapdown with a closed-loop error-state "
        "Kalman filter."))
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="navigate: IMU CSV + GNSS CSV -> solution CSV")
    run.add_argument("imu_csv")
    run.add_argument("gnss_csv")
    run.add_argument("-c", "--config", help="TOML configuration (defaults if omitted)")
    run.add_argument("-o", "--output", required=True, help="solution CSV to write")
    run.add_argument("--output-rate", metavar="HZ", default=None,
                     help="solution rows per second: the first IMU epoch at or after each "
                          "1/HZ s from the start (default: every IMU epoch)")
    run.add_argument("--odometer", metavar="ODO_CSV", default=None,
                     help="odometer speeds `time,speed` (s, m/s signed) fused as measurements "
                          "([vehicle] odometer_std, odometer_lever_arm, odometer_scale_std)")
    run.add_argument("-q", "--quiet", action="store_true", help="no summary line on stderr")
    run.set_defaults(func=_run)
    for module in ("evaluate", "simulate", "plot", "batch", "convert"):
        try:
            mod = __import__(f"ins_gnss.{module}", fromlist=["add_subcommand"])
        except ImportError:             # a tool not present in this installation
            continue
        mod.add_subcommand(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"ins-gnss: error: {exc}".replace("\n", " "), file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("ins-gnss: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
