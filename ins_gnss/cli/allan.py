"""`ins-gnss allan`: Allan deviation of a stationary IMU log -> an [imu] config table
(allan.analyse); needs allantools (the extra "allan"), and matplotlib ("plot") for -o."""
from __future__ import annotations

import sys
from pathlib import Path

from ..errors import InputError


def add_subcommand(subparsers):
    """Register `allan` on an argparse subparsers object; func=run."""
    p = subparsers.add_parser(
        "allan", help="Allan deviation of a stationary IMU log -> an [imu] config table",
        description="Allan deviation per axis of a stationary IMU log and a fit of the filter's "
                    "noise model (white + first-order Gauss-Markov bias); prints a TOML [imu] "
                    "table on stdout. Needs allantools (pip install \".[allan]\").")
    p.add_argument("imu_csv")
    p.add_argument("-o", "--out", default=None, metavar="DIR",
                   help="also draw DIR/allan.png (needs matplotlib, \".[plot]\")")
    p.add_argument("--segment", action="append", default=[], metavar="START:END",
                   help="stationary span of the log (s, its time base; repeatable; default: "
                        "the whole log)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Run `ins-gnss allan`; a missing allantools (or matplotlib with -o) is InputError naming
    the extra, before the log is read."""
    from .. import allan, datafiles
    from .extras import require

    require("allantools", "ins-gnss allan")
    if args.out is not None:
        require("matplotlib", "ins-gnss allan -o")
    segments = allan.parse_segments(args.segment)
    if args.out is not None:
        from ..outputs import check_output_folder
        check_output_folder(args.out, "-o", ("allan.png",))      # before the log is read
    imu = datafiles.read_imu(args.imu_csv)
    if segments:
        for s, e in segments:
            if e <= imu.time[0] or s >= imu.time[-1]:
                raise InputError(f"--segment {s!r}:{e!r}: outside the log "
                                 f"[{imu.time[0]!r}, {imu.time[-1]!r}]")
    result = allan.analyse(imu, segments)
    if args.out is not None:
        from ..simulate import output_folder
        allan.plot_allan(result, output_folder(args.out, "--out"))
    sys.stdout.write(allan.format_toml(result, Path(args.imu_csv).name))
    return 0
