"""`ins-gnss diagnose`: what a log shows before it is tuned (ins_gnss/diagnose.py): IMU and
GNSS rates, gaps, units and axes, the GNSS velocity latency, the IMU-GNSS time offset by the
likelihood of the fixes' innovations, the median NIS/dof with the config's figures, and the
aiding sensors' files (ins_gnss/diagnose_sensors.py)."""
from __future__ import annotations


def add_subcommand(subparsers):
    """Register `diagnose` with func=run."""
    from ..diagnose_offset import OFFSET_SWEEP

    p = subparsers.add_parser(
        "diagnose", help="check a log before tuning: rates, gaps, units, axes, latency, "
                         "time offset, noise figures",
        description="Check a log against its config: IMU rate, gaps, units and axes; GNSS "
                    "rate, gaps, sigma columns and velocity latency; the IMU-GNSS time offset "
                    "([imu] time_offset: IMU time + time_offset = GNSS time) where the fixes' "
                    "innovations are most likely, with its 1.92-nat interval; the median "
                    "NIS/dof of the innovations with the config's figures. Each check prints "
                    "its figures and, where the log disagrees with the config, the config "
                    "line to write. Exit 0 with the report; bad input: exit 2, one line.")
    p.add_argument("imu_csv", metavar="IMU_CSV")
    p.add_argument("gnss_csv", metavar="GNSS_CSV")
    p.add_argument("-c", "--config", metavar="CONFIG",
                   help="TOML configuration (defaults if omitted)")
    p.add_argument("--offsets", metavar="LIST", default=None,
                   help="[imu] time_offset values to sweep, s, comma-separated, at least 3 "
                        f"(default {','.join(f'{v:g}' for v in OFFSET_SWEEP)}; the config's "
                        "own value is always run; a list that starts with a minus needs the "
                        "= form: --offsets=-0.1,0,0.1)")
    p.add_argument("--json", metavar="OUT.json", default=None,
                   help="also write the figures as JSON (atomically)")
    p.add_argument("--heading", metavar="HEADING_CSV", default=None,
                   help="dual-antenna heading file: its heading against the GNSS course over "
                        "ground and the [heading] baseline")
    p.add_argument("--barometer", metavar="BARO_CSV", default=None,
                   help="barometer file: its datum and the scale of its heights against the "
                        "fixes' (feet?)")
    p.add_argument("--magnetometer", metavar="MAG_CSV", default=None,
                   help="magnetometer file: its readings against the field model's magnitude "
                        "and dip, the sphere fit's hard iron, its axes' handedness against "
                        "the gyro (the magnetometer extra: pygeomag)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from ..diagnose_report import diagnose_files
    from ..progress import Bar

    if args.magnetometer is not None:
        from .extras import require
        require("pygeomag", "ins-gnss diagnose --magnetometer")
    with Bar("diagnosing", unit=" runs", quiet=args.quiet) as bar:
        diagnose_files(args.imu_csv, args.gnss_csv, args.config, args.offsets, args.json,
                       progress=bar, heading=args.heading, barometer=args.barometer,
                       magnetometer=args.magnetometer)
    return 0
