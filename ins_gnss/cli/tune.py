"""`ins-gnss tune`: fit a config's noise figures to the log's own GNSS innovations
(ins_gnss/tune.py does the fit; this module is its command line)."""
from __future__ import annotations


def add_subcommand(subparsers):
    """Register `tune` on an argparse subparsers object; func=run."""
    from ..tune import DEFAULT_KEYS, PASSES

    p = subparsers.add_parser(
        "tune", help="fit a config's noise figures to the log's own GNSS innovations",
        description="Fit [imu] gyro_arw, accel_vrw, gyro_bias_std, accel_bias_std, "
                    "gyro_bias_instability, accel_bias_instability, time_offset and [gnss] "
                    "sigma_scale (or sigma_* when the fixes have no sigma columns), "
                    "correlated_fraction and correlation_time by maximum likelihood of the "
                    "fixes' innovations (no reference trajectory), with adaptive_noise = false "
                    "and gate_probability = 1; write CONFIG back to TUNED_TOML with the fitted "
                    "values commented, every other key kept, and print old against new.")
    p.add_argument("imu_csv", metavar="IMU_CSV")
    p.add_argument("gnss_csv", metavar="GNSS_CSV")
    p.add_argument("-c", "--config", metavar="CONFIG", help="TOML configuration to start "
                   "from (defaults if omitted)")
    p.add_argument("-o", "--output", required=True, metavar="TUNED_TOML",
                   help="the tuned config to write (refused if it is an input)")
    p.add_argument("--keys", nargs="+", default=None, metavar="KEY",
                   help="figures to fit, in the fit's order whatever the order given "
                        f"(default: all: {', '.join(DEFAULT_KEYS)})")
    p.add_argument("--passes", type=int, default=PASSES, metavar="N",
                   help=f"coordinate-ascent passes (default {PASSES}; 1-10)")
    p.add_argument("--force", action="store_true",
                   help="tune even when the files contradict each other")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from ..progress import Bar
    from ..tune import tune_files

    with Bar("tuning", unit=" runs", quiet=args.quiet) as bar:
        tune_files(args.imu_csv, args.gnss_csv, args.config, args.output, args.keys,
                   args.passes, args.force, progress=bar)
    return 0
