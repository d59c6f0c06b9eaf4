#!/usr/bin/env python3
"""The consistency table of docs/validation.md: accuracy, NEES and the share of epochs inside 3 sigma.

For every case (simulated scenarios, among them our versions of the honest-sigma acceptance cases, and
the real logs of data/real), run the filter with the case's config and score it against the
truth with ins_gnss.evaluate: horizontal RMS (m), yaw RMS (deg), and per group (position,
velocity, attitude) the share of epochs whose every component is inside 3 sigma (`in3s`) and the
mean NEES of the group's diagonal (`nees`, expected 3).

    python scripts/consistency_table.py                   # every case, the shipped model
    python scripts/consistency_table.py --model white     # the same, the filter told nothing of
                                                          # correlated GNSS error, scale factor,
                                                          # misalignment or vibration (the 15-state
                                                          # engine)
    python scripts/consistency_table.py --case robot_consumer --json out.json
    python scripts/consistency_table.py --case robot_consumer --seed 21 --set vehicle.non_holonomic=true
    python scripts/consistency_table.py --case car_mems_1h_outage --sim gnss_correlated_fraction=0
                            # another seed of a simulated case; a config key set (TOML value)
    python scripts/consistency_table.py --case robot_consumer --skip 60 --smooth
                            # only epochs from 60 s after the start; the smoothed solution

A simulated case writes its scenario (`ins-gnss simulate` files) to a temporary folder.
rtklibexplorer_drive is scored on withheld fixes: GNSS withheld 15 s every 45 s from 60 s after
the first fix (until 20 s before the last), against the withheld RTK fixes (its reference),
with `drift_median`/`drift_worst` the horizontal drift over the windows (m).

`yaw_sigma_rms` is the root of the mean yaw variance the filter reports (deg): the yaw RMS it
expects. When the filter's model is the truth's (a simulated case run with the simulator's
figures), that is, to the filter's linearisation, the least mean-square yaw error that any
estimator working from the data up to each epoch can expect; only more information (vehicle
aiding) or later data (`--smooth`, the fixed-interval smoother) can go below it.
"""
from __future__ import annotations

import argparse
import inspect
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from ins_gnss import evaluate, datafiles, pipeline, simulate  # noqa: E402
from ins_gnss.config import load_config, parse_config  # noqa: E402
from ins_gnss.errors import InputError  # noqa: E402

if sys.version_info >= (3, 11):
    import tomllib
else:                                            # pragma: no cover - Python 3.10
    import tomli as tomllib

DATA = REPO / "data" / "real"

# name: (simulate() keyword arguments, ImuErrorModel overrides of the preset in 'imu')
CASES = {
    # the honest-sigma acceptance cases, our versions
    "aircraft_tactical_5hz_gm60": (dict(profile="aircraft", duration=900.0, imu_rate=100.0,
                                        gnss_rate=5.0, imu="tactical", seed=11,
                                        gnss_correlation_time=60.0,
                                        gnss_correlated_fraction=0.5),
                                   dict(gyro_scale_factor=100.0, accel_scale_factor=100.0,
                                        gyro_misalignment=0.1, accel_misalignment=0.1)),
    "car_mems_10hz": (dict(profile="car", duration=600.0, imu_rate=100.0, gnss_rate=10.0,
                           imu="mems", seed=12, gnss_correlation_time=30.0,
                           gnss_correlated_fraction=0.5),
                      dict(gyro_scale_factor=1000.0, accel_scale_factor=1000.0,
                           gyro_misalignment=1.0, accel_misalignment=1.0)),
    "robot_consumer": (dict(profile="robot", duration=600.0, imu_rate=100.0, gnss_rate=1.0,
                            imu="consumer", seed=13, gnss_sigma_h=0.5, gnss_sigma_v=1.0,
                            gnss_sigma_vel=0.05, gnss_correlation_time=30.0,
                            gnss_correlated_fraction=0.5),
                       dict(gyro_scale_factor=5000.0, accel_scale_factor=3000.0,
                            gyro_misalignment=3.0, accel_misalignment=3.0)),
    "car_mems_1h_outage": (dict(profile="car", duration=3600.0, imu_rate=100.0, gnss_rate=1.0,
                                imu="mems", seed=14, outages=[(3000.0, 60.0)],
                                gnss_correlation_time=60.0, gnss_correlated_fraction=0.5),
                           dict(gyro_scale_factor=1000.0, accel_scale_factor=1000.0,
                                gyro_misalignment=1.0, accel_misalignment=1.0)),
    "car_mems_20min_outage": (dict(profile="car", duration=1200.0, imu_rate=100.0, gnss_rate=1.0,
                                   imu="mems", seed=14, outages=[(900.0, 60.0)],
                                   gnss_correlation_time=60.0, gnss_correlated_fraction=0.5),
                              dict(gyro_scale_factor=1000.0, accel_scale_factor=1000.0,
                                   gyro_misalignment=1.0, accel_misalignment=1.0)),
    # the regression gate's scenarios (white GNSS noise, bias-only IMU)
    "car_mems_seed1_outage": (dict(profile="car", duration=150.0, imu="mems", seed=1,
                                   outages=[(70.0, 20.0)]), {}),
    "car_mems_seed2": (dict(profile="car", duration=120.0, imu="mems", seed=2), {}),
    "aircraft_mems_seed3_outage": (dict(profile="aircraft", duration=150.0, imu="mems", seed=3,
                                        outages=[(80.0, 20.0)]), {}),
}
REAL = ("psins_fog_mems", "comma2k19_example1", "rtklibexplorer_drive")
GROUPS = {"pos": ("pos_n", "pos_e", "pos_d"), "vel": ("vel_n", "vel_e", "vel_d"),
          "att": ("roll", "pitch", "yaw")}


def white_model(config):
    """The config with the filter told nothing of correlated GNSS error, scale factors,
    misalignment or vibration ([imu] gyro_arw_per_vibration): the 15-state engine before those
    models were added."""
    return config.with_values({
        "imu": {"accel_scale_factor_std": 0.0, "gyro_scale_factor_std": 0.0,
                "accel_misalignment_std": 0.0, "gyro_misalignment_std": 0.0,
                "gyro_arw_per_vibration": 0.0},
        "gnss": {"correlation_time": 0.0, "correlated_fraction": 0.0}})


def score(solution, truth, mask=None, start=0.0):
    """Figures of one run: RMS, share of epochs inside 3 sigma per group, group NEES; for yaw
    also its mean sigma and the root of its mean variance (deg) and its own NEES (expected 1).
    Only epochs where mask(time) holds, and from `start` s after the solution's first one
    (`ins-gnss evaluate --skip`)."""
    solution, _ = evaluate.select_epochs(solution, start)
    al = evaluate.align(solution, truth)
    keep = np.ones(al.time.size, bool) if mask is None else mask(al.time)
    out = {"epochs": int(keep.sum())}
    if "pos_n" in al.err:
        out["horizontal_rms"] = float(np.sqrt(np.mean(al.mag["horizontal"][keep] ** 2)))
    if "yaw" in al.err:
        out["yaw_rms"] = float(np.sqrt(np.mean(al.err["yaw"][keep] ** 2)))
        if "yaw" in al.sigma:
            out["yaw_sigma_mean"] = float(np.mean(al.sigma["yaw"][keep]))
            out["yaw_sigma_rms"] = float(np.sqrt(np.mean(al.sigma["yaw"][keep] ** 2)))
            out["nees_yaw"] = float(np.mean((al.err["yaw"][keep] / al.sigma["yaw"][keep]) ** 2))
    for group, states in GROUPS.items():
        if not all(s in al.err and s in al.sigma for s in states):
            continue
        ratio = np.array([np.abs(al.err[s][keep]) / al.sigma[s][keep] for s in states])
        out[f"in3s_{group}"] = float(np.mean(np.all(ratio <= 3.0, axis=0)))
        out[f"nees_{group}"] = float(np.mean(np.sum(ratio ** 2, axis=0)))
    return out


def run(config, imu, gnss, smooth=False):
    """The solution's columns (arrays) of the forward filter, or with `smooth` of the
    fixed-interval smoother (`ins-gnss run --smooth`)."""
    blocks = []
    if smooth:
        pipeline.smooth_navigate(config, imu, gnss, blocks.append)
    else:
        pipeline.navigate(config, imu, gnss, sink=blocks.append)
    return {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}


def apply_settings(document, settings):
    """Set each "section.key=value" (value in TOML syntax) in a config document (a dict), in
    place; InputError for a value that is not TOML (parse_config checks the keys after)."""
    for item in settings:
        name, _, value = item.partition("=")
        section, _, key = name.partition(".")
        try:
            document.setdefault(section, {})[key] = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            raise InputError(f"--set {item!r}: expected SECTION.KEY=VALUE with a TOML value "
                             "(true, 1.5, [0, 0, 1])") from None
    return document


def with_settings(path, settings=()):
    """The config at `path` with each "section.key=value" (value in TOML syntax) set."""
    if not settings:
        return load_config(path)
    document = apply_settings(tomllib.loads(Path(path).read_text()), settings)
    return parse_config(document, f"{path} with --set")


def simulated_inputs(name, workdir=None, seed=None, settings=(), simulation=None):
    """(config, imu, gnss, truth) of a simulated case, through the files `ins-gnss simulate`
    writes (in a temporary folder); `simulation`: simulate() arguments to change."""
    kwargs, overrides = CASES[name]
    kwargs = dict(kwargs, **(simulation or {}))
    if seed is not None:
        kwargs["seed"] = seed
    errors = simulate.ImuErrorModel.preset(kwargs.pop("imu"), **overrides)
    result = simulate.simulate(imu_errors=errors, **kwargs)
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        paths = simulate.write_scenario(result, tmp)
        return (with_settings(paths["config"], settings), datafiles.read_imu(paths["imu"]),
                datafiles.read_gnss(paths["gnss"]), datafiles.read_table(paths["truth"]))


def simulated_case(name, model="shipped", workdir=None, seed=None, settings=(), simulation=None,
                   smooth=False, start=0.0):
    """score() of a simulated case (the smoothed solution with `smooth`, epochs from `start` s
    on); with outages also the horizontal RMS inside them (`horizontal_rms_outages`) and outside
    (`horizontal_rms_fixes`), and the outages' share of the mean square (`outage_share`), over
    every epoch."""
    config, imu, gnss, truth = simulated_inputs(name, workdir, seed, settings, simulation)
    if model == "white":
        config = white_model(config)
    solution = run(config, imu, gnss, smooth)
    out = score(solution, truth, start=start)
    outages = CASES[name][0].get("outages", ())
    if outages:
        al = evaluate.align(solution, truth)
        t = al.time - truth["time"][0]
        inside = np.any([(t >= a) & (t < a + length) for a, length in outages], axis=0)
        square = al.mag["horizontal"] ** 2
        out.update(horizontal_rms_outages=float(np.sqrt(np.mean(square[inside]))),
                   horizontal_rms_fixes=float(np.sqrt(np.mean(square[~inside]))),
                   outage_share=float(square[inside].sum() / square.sum()))
    return out


def withheld_windows(times, length=15.0, period=45.0, first=60.0, tail=20.0):
    """Start times of the withheld windows (s): every `period` from `first` after the first fix
    while the window ends `tail` before the last fix."""
    return np.arange(times[0] + first, times[-1] - length - tail, period)


def real_case(name, model="shipped", length=15.0, period=45.0, settings=(), smooth=False,
              start=0.0):
    folder = DATA / name
    config = with_settings(folder / "config.toml", settings)
    if model == "white":
        config = white_model(config)
    imu = datafiles.read_imu(folder / "imu.csv")
    gnss = datafiles.read_gnss(folder / "gnss.csv")
    if name != "rtklibexplorer_drive":
        return score(run(config, imu, gnss, smooth), datafiles.read_table(folder / "truth.csv"),
                     start=start)
    starts = withheld_windows(gnss.time, length, period)
    keep = np.ones(len(gnss), bool)
    for s0 in starts:
        keep &= ~((gnss.time > s0) & (gnss.time < s0 + length))
    withheld = gnss.subset(keep)
    solution = run(config, imu, withheld, smooth)
    inside = lambda t: np.any([(t > s0) & (t < s0 + length) for s0 in starts], axis=0)  # noqa
    out = score(solution, datafiles.read_table(folder / "reference.csv"), inside, start)
    al = evaluate.align(solution, datafiles.read_table(folder / "reference.csv"))
    drift = [al.mag["horizontal"][(al.time > s0) & (al.time < s0 + length)].max()
             for s0 in starts]
    out.update(drift_median=float(np.median(drift)), drift_worst=float(np.max(drift)),
               windows=len(starts))
    return out


COLUMNS = ("horizontal_rms", "yaw_rms", "in3s_pos", "in3s_vel", "in3s_att", "nees_pos",
           "nees_vel", "nees_att", "drift_median", "drift_worst")


def format_rows(rows):
    head = f"{'case':<30}" + "".join(f"{c:>15}" for c in COLUMNS)
    lines = [head]
    for name, fig in rows.items():
        cells = "".join(f"{fig[c]:>15.3f}" if c in fig else f"{'-':>15}" for c in COLUMNS)
        lines.append(f"{name:<30}{cells}")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--case", action="append", default=None,
                   help=f"only these cases (repeatable): {', '.join(list(CASES) + list(REAL))}")
    p.add_argument("--model", choices=("shipped", "white"), default="shipped")
    p.add_argument("--json", default=None, help="also write the figures to this file")
    p.add_argument("--seed", type=int, default=None,
                   help="simulated cases: this seed instead of the case's own")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="set a config key (TOML value, e.g. vehicle.zero_velocity=true; "
                        "repeatable)")
    p.add_argument("--sim", action="append", default=[], metavar="ARGUMENT=VALUE",
                   help="simulated cases: a simulate() argument to change (TOML value, e.g. "
                        "gnss_correlated_fraction=0; repeatable)")
    p.add_argument("--smooth", action="store_true",
                   help="score the fixed-interval smoother's solution (ins-gnss run --smooth)")
    p.add_argument("--skip", dest="start", type=float, default=0.0, metavar="SECONDS",
                   help="score only the epochs from this many seconds after the solution's "
                        "first one, as ins-gnss evaluate --skip (the outage figures still "
                        "cover every epoch)")
    args = p.parse_args(argv)
    try:
        evaluate.check_skip(args.start)
    except InputError as error:
        p.error(str(error))
    names = args.case or list(CASES) + list(REAL)
    simulation = {}
    for item in args.sim:
        key, _, value = item.partition("=")
        if key not in inspect.signature(simulate.simulate).parameters:
            p.error(f"--sim {item!r}: simulate() has no argument {key!r}")
        try:
            simulation[key] = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            p.error(f"--sim {item!r}: expected ARGUMENT=VALUE with a TOML value")
    rows = {}
    for name in names:
        t0 = time.monotonic()
        try:
            if name in CASES:
                rows[name] = simulated_case(name, args.model, seed=args.seed, settings=args.set,
                                            simulation=simulation, smooth=args.smooth,
                                            start=args.start)
            elif name in REAL:
                rows[name] = real_case(name, args.model, settings=args.set, smooth=args.smooth,
                                       start=args.start)
            else:
                p.error(f"unknown case {name!r}")
        except InputError as error:
            p.error(str(error))
        rows[name]["seconds"] = round(time.monotonic() - t0, 1)
        print(f"{name}: " + ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}"
                                      for k, v in rows[name].items()), file=sys.stderr)
    print(format_rows(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
