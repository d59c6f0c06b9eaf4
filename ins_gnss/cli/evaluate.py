"""`ins-gnss evaluate`: error statistics of a solution against a reference trajectory
(evaluate.evaluate_files)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import InputError


def add_subcommand(subparsers) -> argparse.ArgumentParser:
    """Register `evaluate` on an argparse subparsers object; func=run."""
    p = subparsers.add_parser(
        "evaluate", help="error statistics of a solution against a reference trajectory",
        description="Interpolate the reference (truth) to the solution epochs and report "
                    "position, velocity, attitude and bias errors (solution - truth), their "
                    "consistency with the solution's 1-sigma, and drift in GNSS outages. "
                    "Exit status 1 when a --max/--min threshold is violated.")
    p.add_argument("solution", metavar="SOLUTION_CSV")
    p.add_argument("truth", metavar="TRUTH_CSV")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.add_argument("-o", "--output", metavar="FILE", help="also write the JSON figures to FILE")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--outages", metavar="START:END,...",
                     help="GNSS outages, absolute times in s")
    src.add_argument("--gnss", metavar="GNSS_CSV",
                     help="take the outages from the gaps of this GNSS file")
    p.add_argument("--gap-factor", type=float, default=3.0, metavar="X",
                   help="with --gnss: an outage is a gap longer than X times the median fix "
                        "interval (default 3)")
    p.add_argument("--forward", metavar="FORWARD_CSV",
                   help="the forward solution of a smoothed run (run --smooth --forward-output): "
                        "evaluated too, and compared with SOLUTION_CSV")
    p.add_argument("--max-truth-gap", type=float, default=None, metavar="S",
                   help="drop solution epochs inside truth gaps longer than S seconds "
                        "(default 3x the truth's median interval)")
    p.add_argument("--skip", type=float, default=0.0, metavar="S",
                   help="leave out the first S seconds of the solution (the filter's "
                        "convergence) from every figure (default 0)")
    p.add_argument("--window", metavar="START:END",
                   help="score only the solution epochs from START to END (absolute times, s)")
    p.add_argument("--max", action="append", default=[], metavar="NAME=VALUE",
                   help="fail (exit 1) if figure NAME exceeds VALUE, e.g. horizontal_rms=1.5; "
                        "repeatable")
    p.add_argument("--min", action="append", default=[], metavar="NAME=VALUE",
                   help="fail (exit 1) if figure NAME is below VALUE, e.g. "
                        "within_3sigma_pos_n=0.9; repeatable")
    p.add_argument("--force", action="store_true",
                   help="evaluate even when the truth's track lies a median of over 1 km from "
                        "the solution's, or SOLUTION_CSV has no sigma columns while TRUTH_CSV "
                        "has them (swapped arguments); otherwise exit 2")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Run `ins-gnss evaluate`; 0 when every threshold holds, 1 otherwise; InputError on bad
    input (the CLI turns it into exit status 2)."""
    from .. import evaluate as ev
    from .. import datafiles

    maxima = ev.parse_thresholds(args.max, "--max")
    minima = ev.parse_thresholds(args.min, "--min")
    if args.gap_factor is not None and not args.gap_factor > 1.0:
        raise InputError(f"--gap-factor {args.gap_factor}: must be greater than 1")
    if args.max_truth_gap is not None and not args.max_truth_gap > 0.0:
        raise InputError(f"--max-truth-gap {args.max_truth_gap}: must be positive (s)")
    ev.check_skip(args.skip)
    window = None if args.window is None else ev.parse_window(args.window)
    figures = ev.evaluate_files(args.solution, args.truth, outages=args.outages,
                                gnss_csv=args.gnss, gap_factor=args.gap_factor,
                                max_truth_gap=args.max_truth_gap, forward_csv=args.forward,
                                skip=args.skip, window=window, force=args.force)
    violations = ev.check_thresholds(figures, maxima, minima)
    if args.output:
        with datafiles.atomic_output(Path(args.output)) as fh:
            fh.write(ev.to_json(figures))
    sys.stdout.write(ev.to_json(figures) if args.json else ev.format_table(figures))
    for v in violations:
        print(f"ins-gnss evaluate: threshold violated: {v}", file=sys.stderr)
    return 1 if violations else 0
