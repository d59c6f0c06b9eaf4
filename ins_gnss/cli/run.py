"""`ins-gnss run`: navigate, IMU CSV + GNSS CSV -> solution CSV (pipeline.run_files)."""
from __future__ import annotations

import argparse
import math
import sys

from ..errors import InputError
from ..stack_room import with_stack_room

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
HEADING_CSV, BARO_CSV, MAG_CSV (--heading, --barometer, --magnetometer; optional):
          time,heading,sigma_heading[,pitch,sigma_pitch] (s, deg); time,pressure (Pa) or
          time,height (m); time,mag_x,mag_y,mag_z (uT, body FRD), all on the GNSS time base.
CONFIG    TOML in datasheet units: [imu] noise and bias figures, [gnss] lever_arm,
          [initial] attitude/velocity/origin, [filter]; every key optional, unknown keys are
          errors.

Bad input ends with exit status 2 and one line naming the file, row or key. So do files that
contradict each other (gyros in degrees, lat/lon in radians or swapped, ...): before the run
when the files alone show it, after it when the fixes and the IMU disagree (most fixes
rejected, or a median NIS/dof above 100); --force navigates and keeps the solution anyway.
"""


def output_rate(text):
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


def add_subcommand(subparsers) -> argparse.ArgumentParser:
    """Register `run` on an argparse subparsers object; func=run."""
    p = subparsers.add_parser("run", help="navigate: IMU CSV + GNSS CSV -> solution CSV",
                              description=RUN_DESCRIPTION,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("imu_csv", metavar="IMU_CSV",
                   help="IMU samples: CSV, or Parquet for a .parquet name")
    p.add_argument("gnss_csv", metavar="GNSS_CSV",
                   help="GNSS fixes: CSV, or Parquet for a .parquet name")
    p.add_argument("-c", "--config", metavar="CONFIG",
                   help="TOML configuration (defaults if omitted)")
    p.add_argument("-o", "--output", required=True, metavar="SOLUTION_CSV",
                   help="solution to write: CSV, or Parquet for a .parquet name (refused "
                        "if it or its .gnss side file would overwrite an input)")
    p.add_argument("--output-rate", metavar="HZ", default=None,
                   help="solution rows per second: the first IMU epoch at or after each "
                        "1/HZ s from the start (default: every IMU epoch)")
    p.add_argument("--odometer", metavar="ODO_CSV", default=None,
                   help="odometer speeds `time,speed` (s, m/s signed) fused as measurements "
                        "([vehicle] odometer_std, odometer_lever_arm, odometer_scale_std)")
    p.add_argument("--heading", metavar="HEADING_CSV", default=None,
                   help="dual-antenna GNSS heading `time,heading,sigma_heading[,pitch,"
                        "sigma_pitch]` (s, deg clockwise from true north, of the baseline "
                        "[heading] baseline) fused as measurements")
    p.add_argument("--barometer", metavar="BARO_CSV", default=None,
                   help="barometer `time,pressure` (Pa) or `time,height` (m, any datum: the "
                        "offset at the start is removed) fused as height measurements "
                        "([barometer] sigma, bias_std, bias_corr_time)")
    p.add_argument("--magnetometer", metavar="MAG_CSV", default=None,
                   help="magnetometer `time,mag_x,mag_y,mag_z` (uT, body FRD, raw) fused as "
                        "magnetic heading ([magnetometer] date needed; hard_iron, soft_iron, "
                        "sigma; the magnetometer extra: pygeomag)")
    p.add_argument("--force", action="store_true",
                   help="navigate and keep the solution even when the files contradict "
                        "each other (the warning is still printed)")
    p.add_argument("--smooth", action="store_true",
                   help="write the fixed-interval (forward-backward) smoother's solution: every "
                        "epoch estimated from all the fixes, before and after it; same columns")
    p.add_argument("--forward-output", metavar="CSV", default=None,
                   help="with --smooth: also write the forward filter's solution to CSV")
    p.add_argument("-q", "--quiet", action="store_true",
                   help="no progress bar and no summary line on stderr (warnings stay)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Run `ins-gnss run` from parsed arguments; bad input raises InputError. The package's
    import and the run happen in a data-stack chunk of their own (stack_room.py: ~0.3 s less
    CPU for the import on CPython 3.11)."""
    return with_stack_room(_run, args)


def _run(args) -> int:
    from ..pipeline import run_files
    from ..progress import Bar

    rate = output_rate(args.output_rate)
    if args.magnetometer is not None:
        from .extras import require
        require("pygeomag", "ins-gnss run --magnetometer")
    with Bar("navigating", unit=" rows", quiet=args.quiet, unit_scale=True) as bar:
        run_files(args.imu_csv, args.gnss_csv, args.config, args.output,
                  log=None if args.quiet else sys.stderr, output_rate=rate, force=args.force,
                  progress=bar, smooth=args.smooth, forward_output=args.forward_output,
                  odometer_csv=args.odometer, heading_csv=args.heading,
                  barometer_csv=args.barometer, magnetometer_csv=args.magnetometer)
    return 0
