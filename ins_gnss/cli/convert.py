"""`ins-gnss convert`: ROS bags, UBX, NMEA, RTKLIB .pos, i2Nav text -> imu.csv, gnss.csv, ...
(sources.load, convert.write). Each source's parser library (rosbags, pyubx2, pynmeagps: the
extras "ros", "ublox", "nmea", all three "convert") is imported when a source of its format is
read, and its absence is one line naming the extra (sources/optional.py)."""
from __future__ import annotations

import sys


def add_subcommand(subparsers):
    """Register `convert` on an argparse subparsers object; func=run."""
    p = subparsers.add_parser(
        "convert", help="ROS bags, UBX, NMEA, RTKLIB .pos, i2Nav text -> imu.csv, gnss.csv, ...",
        description="Convert logs into imu.csv / gnss.csv / odometer.csv / truth.csv and a "
                    "config.toml skeleton on one time base. i2Nav files may be prefixed "
                    "imu:, gnss: or truth:.")
    p.add_argument("sources", nargs="+", metavar="SOURCE")
    p.add_argument("-o", "--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--time-base", choices=("gps-tow", "gps", "unix"), default=None,
                   help="gps-tow: GPS seconds of week (default for UBX, NMEA, RTKLIB, i2Nav); "
                        "unix: UTC seconds since 1970 (default for ROS bags); gps: GPS seconds "
                        "since 1980-01-06. Default: the IMU source's own")
    p.add_argument("--gps-week", type=int, default=None, metavar="N",
                   help="GPS week of sources that give seconds of week only (i2Nav)")
    p.add_argument("--leap-seconds", type=int, default=None, metavar="N",
                   help="GPS - UTC in s instead of the built-in table (18 since 2017)")
    p.add_argument("--imu-topic", default=None, help="ROS: the sensor_msgs/Imu topic")
    p.add_argument("--gnss-topic", default=None, help="ROS: the sensor_msgs/NavSatFix topic")
    p.add_argument("--velocity-topic", default=None,
                   help="ROS: a TwistStamped / TwistWithCovarianceStamped ENU velocity topic")
    p.add_argument("--odometer-topic", default=None,
                   help="ROS: nav_msgs/Odometry or a twist topic whose linear.x is wheel speed")
    p.add_argument("--imu-axes", choices=("flu", "frd"), default="flu",
                   help="ROS: axes the Imu messages use (default flu, REP 103)")
    p.add_argument("--no-nmea-velocity", action="store_true",
                   help="NMEA: write positions only, not the RMC/VTG horizontal velocity")
    p.add_argument("--nmea-velocity-sigma", type=float, default=None, metavar="M/S",
                   help="NMEA: 1-sigma of the RMC/VTG north/east velocity (default 0.1)")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Run `ins-gnss convert` from parsed arguments; bad input raises InputError."""
    from .. import convert
    from ..sources import load

    convert.check_outputs(args.sources, args.out)
    data = load(args.sources, time_base=args.time_base, gps_week=args.gps_week,
                leap=args.leap_seconds, imu_topic=args.imu_topic, gnss_topic=args.gnss_topic,
                velocity_topic=args.velocity_topic, odometer_topic=args.odometer_topic,
                imu_axes=args.imu_axes, nmea_velocity=not args.no_nmea_velocity,
                nmea_velocity_sigma=args.nmea_velocity_sigma)
    written = convert.write(data, args.out)
    if not args.quiet:
        sys.stdout.write(convert.describe(data, written))
    return 0
