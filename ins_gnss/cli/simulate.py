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
    p.add_argument("--heading", action="store_true",
                   help="also write heading.csv: dual-antenna heading of --heading-baseline")
    p.add_argument("--heading-rate", default="1", metavar="HZ", help="default 1")
    p.add_argument("--heading-sigma", default="0.1", metavar="DEG", help="default 0.1")
    p.add_argument("--heading-baseline", default="1,0,0", metavar="X,Y,Z",
                   help="m, body FRD, primary to secondary antenna (default 1,0,0)")
    p.add_argument("--barometer", action="store_true",
                   help="also write barometer.csv: time,pressure (Pa, ISA) or time,height (m)")
    p.add_argument("--barometer-rate", default="10", metavar="HZ", help="default 10")
    p.add_argument("--barometer-sigma", default="0.3", metavar="M",
                   help="white noise of one reading, default 0.3")
    p.add_argument("--barometer-bias-std", default="1", metavar="M",
                   help="Gauss-Markov bias 1-sigma, default 1")
    p.add_argument("--barometer-bias-time", default="3600", metavar="S",
                   help="its correlation time, default 3600")
    p.add_argument("--barometer-datum", default="30", metavar="M",
                   help="constant offset of the barometer's height from the ellipsoid, "
                        "default 30")
    p.add_argument("--barometer-form", default="pressure", metavar="{pressure,height}",
                   help="default pressure")
    p.add_argument("--magnetometer", action="store_true",
                   help="also write magnetometer.csv: raw field (uT, body FRD) of the World "
                        "Magnetic Model (the magnetometer extra: pygeomag)")
    p.add_argument("--magnetometer-date", default="2026-06-01", metavar="YYYY-MM-DD",
                   help="date of the field (default 2026-06-01)")
    p.add_argument("--magnetometer-rate", default="10", metavar="HZ", help="default 10")
    p.add_argument("--magnetometer-sigma", default="0.2", metavar="UT",
                   help="white noise per axis, default 0.2")
    p.add_argument("--magnetometer-hard-iron", default="0,0,0", metavar="X,Y,Z",
                   help="uT, body FRD, added to the readings (the config gets it as "
                        "[magnetometer] hard_iron)")
    p.add_argument("--true-lever-arm", default=None, metavar="X,Y,Z",
                   help="m, body FRD: the antenna lever arm of the truth (the fixes); "
                        "config.toml keeps --lever-arm")
    p.add_argument("--true-time-offset", default="0", metavar="S",
                   help="imu.csv's stamps are written so that IMU time + S = GNSS time; "
                        "config.toml keeps [imu] time_offset = 0 (default 0)")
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

    sensors = _sensor_options(args)
    check_output_folder(args.out, "-o", sim.SCENARIO_FILES
                        + (("odometer.csv",) if args.odometer else ())
                        + tuple(f"{kind}.csv" for kind in sensors))    # before simulating

    with Bar("simulating", unit=" steps", total=sim.SIMULATE_STAGES + sim.WRITE_STAGES,
             quiet=args.quiet) as bar:
        _simulate_and_write(args, profile, number, model, seed, outages, truth_rate, form, bar,
                            sensors)
    return 0


def _sensor_options(args) -> dict:
    """The --heading/--barometer/--magnetometer options checked before simulating:
    {kind: keyword arguments of simulation.aiding_sensors' simulate_KIND}; also the
    --true-lever-arm and --true-time-offset values (args.true_lever_arm_b, args.true_offset)."""
    args.true_lever_arm_b = (None if args.true_lever_arm is None
                             else _numbers(args.true_lever_arm, "--true-lever-arm", 3))
    args.true_offset = _numbers(args.true_time_offset, "--true-time-offset", 1)[0]
    if abs(args.true_offset) > 10.0:
        raise InputError(f"--true-time-offset: {args.true_offset:g} s is implausible "
                         "(|S| <= 10 s)")
    sensors = {}
    if args.heading:
        sensors["heading"] = {
            "rate": _numbers(args.heading_rate, "--heading-rate", 1)[0],
            "sigma_deg": _numbers(args.heading_sigma, "--heading-sigma", 1)[0],
            "baseline_b": _numbers(args.heading_baseline, "--heading-baseline", 3)}
    if args.barometer:
        sensors["barometer"] = {
            "rate": _numbers(args.barometer_rate, "--barometer-rate", 1)[0],
            "sigma": _numbers(args.barometer_sigma, "--barometer-sigma", 1)[0],
            "bias_std": _numbers(args.barometer_bias_std, "--barometer-bias-std", 1)[0],
            "bias_corr_time": _numbers(args.barometer_bias_time, "--barometer-bias-time", 1)[0],
            "datum": _numbers(args.barometer_datum, "--barometer-datum", 1)[0],
            "form": _choice(args.barometer_form, "--barometer-form", ("pressure", "height"))}
    if args.magnetometer:
        from ..magnetic_field import decimal_year
        from .extras import require
        require("pygeomag", "ins-gnss simulate --magnetometer")
        try:
            decimal_year(args.magnetometer_date)
        except InputError:
            raise InputError(f"--magnetometer-date: expected YYYY-MM-DD, got "
                             f"{args.magnetometer_date!r}") from None
        sensors["magnetometer"] = {
            "date": args.magnetometer_date,
            "rate": _numbers(args.magnetometer_rate, "--magnetometer-rate", 1)[0],
            "sigma_ut": _numbers(args.magnetometer_sigma, "--magnetometer-sigma", 1)[0],
            "hard_iron_ut": _numbers(args.magnetometer_hard_iron, "--magnetometer-hard-iron", 3)}
    return sensors


def _simulate_and_write(args, profile, number, model, seed, outages, truth_rate, form, bar,
                        sensors):
    from .. import simulate as sim
    from ..simulation import aiding_sensors

    lever_arm_b = _numbers(args.lever_arm, "--lever-arm", 3)

    result = sim.simulate(profile=profile,
                      duration=number["--duration"], imu_rate=number["--imu-rate"],
                      gnss_rate=number["--gnss-rate"], imu_errors=model, seed=seed,
                      origin=_numbers(args.origin, "--origin", 3),
                      lever_arm_b=(lever_arm_b if args.true_lever_arm_b is None
                                   else args.true_lever_arm_b),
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
    # the truth's lever arm and clock offset; config.toml keeps what the user configures
    result.config["gnss"]["lever_arm"] = [float(v) for v in lever_arm_b]
    written = {kind: getattr(aiding_sensors, f"simulate_{kind}")(result, **kw)
               for kind, kw in sensors.items()}
    if "barometer" in written:
        written["barometer"] = written["barometer"][0]
    aiding_sensors.add_sensor_keys(result.config, sensors, number["--gnss-sigma-v"])
    sim.write_scenario(result, args.out, form, progress=bar, imu_time_offset=args.true_offset)
    folder = sim.output_folder(args.out)
    if args.odometer:
        sim.write_odometer(odometer, folder / "odometer.csv")
    for kind, data in written.items():
        getattr(aiding_sensors, f"write_{kind}")(folder / f"{kind}.csv", data)
