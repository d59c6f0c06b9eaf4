"""`ins-gnss simulate`: write imu.csv, gnss.csv, truth.csv and config.toml for a scenario
(simulate.simulate, simulate.write_scenario)."""
from __future__ import annotations

import dataclasses
import math

from ..errors import InputError


def add_subcommand(subparsers):
    """Register `simulate` on an argparse subparsers object; func=run."""
    from .. import simulate as sim

    p = subparsers.add_parser(
        "simulate", help="write imu.csv, gnss.csv, truth.csv and config.toml for a scenario",
        description="Simulate a scenario: exact truth and IMU from the Earth model, seed "
                    "Eq. 15-16 IMU errors, GNSS fixes at the antenna.")
    p.add_argument("-o", "--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--profile", default="car", metavar="{" + ",".join(sim.PROFILES) + "}")
    p.add_argument("--duration", default="600", metavar="S", help="seconds (default 600)")
    p.add_argument("--imu-rate", default="100", metavar="HZ", help="default 100")
    p.add_argument("--gnss-rate", default="1", metavar="HZ", help="default 1")
    p.add_argument("--truth-rate", default=None, metavar="HZ", help="default: the IMU rate")
    p.add_argument("--imu", default="mems", metavar="{" + ",".join(sim.IMU_PRESETS) + "}",
                   help="IMU error grade (default mems)")
    p.add_argument("--imu-param", action="append", default=[], metavar="TERM=VALUE",
                   help="override one ImuErrorModel term in datasheet units, e.g. "
                        "gyro_scale_factor=300 (repeatable)")
    p.add_argument("--form", default="increments", metavar="{increments,rates}")
    p.add_argument("--seed", default="0", metavar="N")
    p.add_argument("--origin", default=",".join(str(v) for v in sim.DEFAULT_ORIGIN),
                   metavar="LAT,LON,H", help="deg,deg,m")
    p.add_argument("--lever-arm", default=",".join(str(v) for v in sim.DEFAULT_LEVER_ARM),
                   metavar="X,Y,Z", help="m, body FRD, IMU to antenna")
    p.add_argument("--gnss-sigma", default="1.5", metavar="M", help="horizontal 1-sigma (m)")
    p.add_argument("--gnss-sigma-v", default="3.0", metavar="M", help="vertical 1-sigma (m)")
    p.add_argument("--gnss-sigma-vel", default="0.1", metavar="M/S")
    p.add_argument("--outage", action="append", default=[], metavar="START:DURATION",
                   help="seconds after the start (repeatable)")
    p.add_argument("--gnss-correlation-time", default="0", metavar="S",
                   help="correlation time of the time-correlated part of the position noise "
                        "(s; default 0: white)")
    p.add_argument("--gnss-correlated-fraction", default="0", metavar="SHARE",
                   help="share 0..1 of the position noise variance that is correlated "
                        "(default 0)")
    p.add_argument("--no-gnss-velocity", action="store_true")
    p.add_argument("--no-gnss-sigmas", action="store_true")
    p.add_argument("--gnss-time-offset", default=str(sim.DEFAULT_GNSS_TIME_OFFSET), metavar="S")
    p.add_argument("--align-gnss", action="store_true", help="GNSS epochs on IMU sample times")
    p.add_argument("--t0", default=str(sim.DEFAULT_T0), metavar="S",
                   help="time of the first IMU row")
    p.add_argument("--odometer", action="store_true",
                   help="also write odometer.csv (time,speed): the body point's forward speed")
    p.add_argument("--odometer-rate", default="10", metavar="HZ", help="default 10")
    p.add_argument("--odometer-scale", default="5000", metavar="PPM",
                   help="odometer scale error (default 5000 ppm = 0.5 %%)")
    p.add_argument("--odometer-sigma", default="0.05", metavar="M/S",
                   help="white noise, default 0.05")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def _numbers(text, option, count):
    parts = str(text).split(",")
    try:
        values = [float(v) for v in parts]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        what = "a number" if count == 1 else f"{count} comma-separated numbers"
        raise InputError(f"{option}: expected {what}, got {text!r}")
    return values


def _choice(text, option, choices):
    if text not in choices:
        raise InputError(f"{option}: expected one of {', '.join(choices)}, got {text!r}")
    return text


def run(args) -> int:
    """Run `ins-gnss simulate` from parsed arguments; bad values raise InputError."""
    from .. import simulate as sim

    form = _choice(args.form, "--form", ("increments", "rates"))
    profile = _choice(args.profile, "--profile", tuple(sim.PROFILES))
    number = {opt: _numbers(getattr(args, attr), opt, 1)[0] for opt, attr in
              (("--duration", "duration"), ("--imu-rate", "imu_rate"),
               ("--gnss-rate", "gnss_rate"), ("--gnss-sigma", "gnss_sigma"),
               ("--gnss-sigma-v", "gnss_sigma_v"), ("--gnss-sigma-vel", "gnss_sigma_vel"),
               ("--gnss-time-offset", "gnss_time_offset"), ("--t0", "t0"),
               ("--gnss-correlation-time", "gnss_correlation_time"),
               ("--gnss-correlated-fraction", "gnss_correlated_fraction"))}
    truth_rate = None if args.truth_rate is None else _numbers(args.truth_rate, "--truth-rate", 1)[0]
    try:
        seed = int(args.seed)
    except ValueError:
        raise InputError(f"--seed: expected an integer >= 0, got {args.seed!r}") from None
    outages = []
    for text in args.outage:
        parts = text.split(":")
        try:
            start, length = (float(v) for v in parts)
        except ValueError:
            raise InputError(f"--outage: expected START:DURATION in seconds, got {text!r}") from None
        outages.append((start, length))
    overrides = {}
    fields = {f.name for f in dataclasses.fields(sim.ImuErrorModel)
              if not f.name.startswith("explicit_")}
    for text in args.imu_param:
        key, _, value = text.partition("=")
        if key not in fields:
            raise InputError(f"--imu-param: unknown term {key!r} "
                             f"(known: {', '.join(sorted(fields))})")
        overrides[key] = _numbers(value, f"--imu-param {key}", 1)[0]
    model = sim.ImuErrorModel.preset(_choice(args.imu, "--imu", tuple(sim.IMU_PRESETS)),
                                     **overrides)
    from ..outputs import check_output_folder
    from ..progress import Bar

    check_output_folder(args.out, "-o", sim.SCENARIO_FILES + (("odometer.csv",) if args.odometer
                                                          else ()))    # before simulating

    with Bar("simulating", unit=" steps", total=sim.SIMULATE_STAGES + sim.WRITE_STAGES,
             quiet=args.quiet) as bar:
        _simulate_and_write(args, profile, number, model, seed, outages, truth_rate, form, bar)
    return 0


def _simulate_and_write(args, profile, number, model, seed, outages, truth_rate, form, bar):
    from .. import simulate as sim

    result = sim.simulate(profile=profile,
                      duration=number["--duration"], imu_rate=number["--imu-rate"],
                      gnss_rate=number["--gnss-rate"], imu_errors=model, seed=seed,
                      origin=_numbers(args.origin, "--origin", 3),
                      lever_arm_b=_numbers(args.lever_arm, "--lever-arm", 3),
                      gnss_sigma_h=number["--gnss-sigma"], gnss_sigma_v=number["--gnss-sigma-v"],
                      gnss_sigma_vel=number["--gnss-sigma-vel"], outages=outages,
                      gnss_velocity=not args.no_gnss_velocity,
                      gnss_sigmas=not args.no_gnss_sigmas, t0=number["--t0"],
                      truth_rate=truth_rate, gnss_time_offset=number["--gnss-time-offset"],
                      align_gnss=args.align_gnss,
                      gnss_correlation_time=number["--gnss-correlation-time"],
                      gnss_correlated_fraction=number["--gnss-correlated-fraction"], progress=bar)
    if args.odometer:
        odometer = sim.simulate_odometer(
            result, _numbers(args.odometer_rate, "--odometer-rate", 1)[0],
            scale_error=_numbers(args.odometer_scale, "--odometer-scale", 1)[0],
            sigma=_numbers(args.odometer_sigma, "--odometer-sigma", 1)[0])
    sim.write_scenario(result, args.out, form, progress=bar)
    if args.odometer:
        sim.write_odometer(odometer, sim.output_folder(args.out) / "odometer.csv")
