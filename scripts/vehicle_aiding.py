"""Outage drift with and without each vehicle aid (docs/validation.md, "Vehicle aiding"), as markdown tables.

Simulated MEMS car (`--sim`): `--seeds` seeded 300 s drives (the car profile, MEMS IMU at
100 Hz, 1 Hz fixes with 1.5 m / 0.1 m/s noise), GNSS withheld 60 s from `--outage` s after the
start: 120 (default; an 8 s stop at 160-168 s falls inside) or e.g. 190 (no stop: 25 m/s, a
hill, turns, braking). Per aid: the largest horizontal error inside the outage
(median and worst over the seeds), its along-track share (the error's component along the truth
heading at that epoch, median of |along| / horizontal), and the horizontal RMS with GNSS present.
The odometer is simulate.simulate_odometer (0.5 % scale error, 0.05 m/s noise, 10 Hz), fused with
[vehicle] odometer_std = 0.05. "misaligned" rows: the IMU axes 0.5 deg off the vehicle's in
pitch and yaw, the two mounting states estimated (default) or assumed zero.

rtklibexplorer_drive (`--rtklib`): the shipped config plus [vehicle] keys, RTK fixes withheld
(a) in the source's demo windows, 15 s every 45 s from 40 s after 243258.5 (11 windows: the
gaps of gnss_outages.csv), (b) 60 s every 150 s from 60 s (3 windows). Per window the largest
horizontal error against the withheld RTK fixes; RMS, mean and worst over the windows, and the
share of withheld epochs whose north and east errors are inside the reported 3 sigma.

Usage: python scripts/vehicle_aiding.py [--sim [--outage S]] [--rtklib] [--seeds N]   (both by
default; the simulated table takes about 1 s per seed and aid alone on a 2-core machine)
"""
import argparse
import sys
from copy import deepcopy
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "scripts"))

from ins_gnss import frames, datafiles, pipeline, protocols, simulate  # noqa: E402
from ins_gnss.config import load_config, parse_config  # noqa: E402
from ins_gnss.errors import InputError  # noqa: E402
from consistency_table import apply_settings, with_settings  # noqa: E402  (same folder)
from ins_gnss.protocols import RTKLIB_SOURCE_OUTAGES as SOURCE_OUTAGES  # noqa: E402
from ins_gnss.protocols import solution_errors  # noqa: E402

if sys.version_info >= (3, 11):
    import tomllib
else:                                            # pragma: no cover
    import tomli as tomllib

NHC, ZUPT = {"non_holonomic": True}, {"zero_velocity": True}
BOTH = {**NHC, **ZUPT}
SIM_OUTAGE_LENGTH = 60.0
SIM_AIDS = [("none", {}, False, None), ("NHC", NHC, False, None), ("ZUPT", ZUPT, False, None),
            ("NHC + ZUPT", BOTH, False, None), ("odometer", {}, True, None),
            ("NHC + odometer", NHC, True, None), ("NHC + ZUPT + odometer", BOTH, True, None),
            ("NHC + ZUPT, misaligned 0.5 deg, mounting estimated", BOTH, False, (-0.5, 0.5)),
            ("NHC + ZUPT, misaligned 0.5 deg, mounting assumed zero",
             dict(BOTH, nhc_mounting_std=0.0), False, (-0.5, 0.5))]
RTKLIB = REPO / "data" / "real" / "rtklibexplorer_drive"
RTK_T0 = 243258.5
RTK_AIDS = [("none", {}), ("NHC", NHC), ("ZUPT", ZUPT), ("NHC + ZUPT", BOTH)]


def _solution(blocks):
    return {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}


def sim_case(result, vehicle, odometer, mounting_deg, outage_start):
    """(max horizontal error in the outage, |along| share at it, RMS outside) of one drive."""
    imu, gnss = result.imu, result.gnss
    document = deepcopy(result.config)
    if mounting_deg is not None:
        C = frames.euler_to_dcm(0.0, *np.radians(mounting_deg))     # x_imu = C^T x_vehicle
        imu = datafiles.ImuData("sim", imu.time, imu.dtheta_b @ C, imu.dv_b @ C, "increments")
        C_b_n = frames.euler_to_dcm(*np.radians(document["initial"]["attitude"])) @ C
        document["initial"]["attitude"] = list(np.degrees(frames.dcm_to_euler(C_b_n)) % 360.0)
    document["vehicle"] = dict(vehicle, **({"odometer_std": 0.05} if odometer else {}))
    odo = None
    if odometer:
        odo = simulate.simulate_odometer(result, scale_error=5000.0, sigma=0.05)
    blocks = []
    pipeline.navigate(parse_config(document, "sim"), imu, gnss, sink=blocks.append, odometer=odo)
    t = result.truth
    err = solution_errors(_solution(blocks), {"time": t.time, "lat": t.lat_deg,
                                              "lon": t.lon_deg, "height": t.states.height})
    h = np.hypot(err["pos_ned"][:, 0], err["pos_ned"][:, 1])
    start = result.t0 + outage_start
    inside = (err["time"] >= start) & (err["time"] <= start + SIM_OUTAGE_LENGTH + 1.0)
    k = np.flatnonzero(inside)[np.argmax(h[inside])]
    yaw = np.interp(err["time"][k], t.time, np.unwrap(t.states.yaw))
    along = err["pos_ned"][k, 0] * np.cos(yaw) + err["pos_ned"][k, 1] * np.sin(yaw)
    return h[k], abs(along) / h[k], float(np.sqrt(np.mean(h[~inside] ** 2)))


def sim_table(seeds, outage_start):
    results = {name: [] for name, *_ in SIM_AIDS}
    for seed in range(seeds):
        result = simulate.simulate(profile="car", duration=300.0, imu_errors="mems", seed=seed,
                                   outages=[(outage_start, SIM_OUTAGE_LENGTH)])
        for name, vehicle, odometer, mounting in SIM_AIDS:
            results[name].append(sim_case(result, vehicle, odometer, mounting, outage_start))
            print(f"  seed {seed} {name}: {np.round(results[name][-1], 3).tolist()}",
                  file=sys.stderr, flush=True)
    print(f"\nSimulated MEMS car, 60 s outage from {outage_start:g} s, {seeds} seeds\n")
    print("| aid | max drift, median (m) | worst (m) | along-track share | RMS with GNSS (m) |")
    print("|---|---|---|---|---|")
    for name, rows in results.items():
        a = np.array(rows)
        print(f"| {name} | {np.median(a[:, 0]):.2f} | {a[:, 0].max():.2f} | "
              f"{np.median(a[:, 1]) * 100:.0f} % | {np.median(a[:, 2]):.2f} |")


def rtk_windows(kind):
    """(start times (s, GPS seconds of week), length (s)) of a withheld-window protocol."""
    if kind == "15 s every 45 s":
        return SOURCE_OUTAGES, 15.0
    return RTK_T0 + np.array([60.0, 210.0, 360.0]), 60.0


def rtk_case(vehicle, windows, settings=()):
    """(largest horizontal error per window (m), share of the withheld epochs inside 3 sigma)
    of rtklibexplorer_drive with its config, the [vehicle] keys `vehicle` and `settings`
    ("SECTION.KEY=VALUE", the value in TOML) and its fixes withheld in `windows` (rtk_windows):
    ins_gnss.protocols.withheld_drift (what tests/real_data bounds), so every protocol docs/validation.md quotes withholds and scores the
    same epochs."""
    document = apply_settings(tomllib.loads((RTKLIB / "config.toml").read_text()), settings)
    document["vehicle"] = vehicle
    starts, length = windows
    drift, covered = protocols.withheld_drift(RTKLIB, length, starts=starts,
                                              config=parse_config(document, "rtklib"))
    return np.array(drift), covered


def rtk_table(settings=()):
    print(f"\nrtklibexplorer_drive, shipped config{' with ' + ', '.join(settings) if settings else ''}"
          " plus [vehicle] keys\n")
    print("| windows | aid | drift RMS (m) | mean (m) | worst (m) | inside 3 sigma |")
    print("|---|---|---|---|---|---|")
    per_window = []
    for kind in ("15 s every 45 s", "60 s every 150 s"):
        for name, vehicle in RTK_AIDS:
            drift, cover = rtk_case(vehicle, rtk_windows(kind), settings)
            print(f"| {kind} ({len(drift)}) | {name} | {np.sqrt(np.mean(drift ** 2)):.2f} | "
                  f"{drift.mean():.2f} | {drift.max():.2f} | {cover * 100:.0f} % |", flush=True)
            if kind.startswith("60"):
                per_window.append(f"{name} {' '.join(f'{d:.1f}' for d in drift)}")
    print("\n60 s every 150 s, largest horizontal error per window (m): " + "; ".join(per_window))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim", action="store_true")
    parser.add_argument("--rtklib", action="store_true")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="a change to the rtklib config (TOML value), e.g. "
                             "imu.gyro_arw_per_vibration=0")
    parser.add_argument("--outage", type=float, default=120.0, metavar="S",
                        help="start of the simulated 60 s outage after the start (default 120)")
    args = parser.parse_args(argv)
    both = not (args.sim or args.rtklib)
    load_config(RTKLIB / "config.toml")               # fail early on a broken checkout
    if args.set:
        try:                                           # every --set checked before the runs
            with_settings(RTKLIB / "config.toml", args.set)
        except InputError as exc:                      # a bad key or value: exit 2, no traceback
            parser.error(str(exc))
    if args.rtklib or both:
        rtk_table(args.set)
    if args.sim or both:
        sim_table(args.seeds, args.outage)


if __name__ == "__main__":
    main()
