"""The aiding sensors' figures (README.md, docs/validation.md "Aiding sensors"): each with and
without the sensor, from seeded simulations, navigated through pipeline.navigate.

    heading        consumer-IMU robot (simulate profile robot, 300 s, IMU 100 Hz, fixes 1 Hz):
                   yaw RMS without / with a dual-antenna heading (1 Hz, 0.1 deg, 1 m baseline)
    barometer      car (400 s, GNSS withheld 60 s from 200 s), consumer and MEMS IMUs: vertical
                   drift, max |e(t) - e(t_outage start)| of the height error inside the outage,
                   without / with a barometer (10 Hz ISA pressure, 0.3 m noise, a 1 m
                   Gauss-Markov bias of 1 h, a 30 m datum offset; [barometer] sigma 0.5,
                   bias_std 3.16 = sqrt(1^2 + 3^2): the bias and the start height's error)
    magnetometer   the robot with fixes without velocity: yaw RMS without / with a magnetometer
                   (10 Hz, 0.2 uT per axis, the World Magnetic Model at 2026-06-01)

Beside each: the mean NEES of the sensor's state with it (yaw or height error squared over the
solution's variance, at one epoch every NEES_SPACING s after the first NEES_SKIP s), and the
two-sided 95 % chi-square interval of that mean for as many epochs (which treats the sampled
epochs as independent: an indication, not a test).

Usage: python scripts/sensor_figures.py [--seeds N] [--which heading,barometer,magnetometer]
(default 1 seed each, seed 5; about 30 s on a 2-core machine)
"""
import argparse
import sys
from copy import deepcopy
from pathlib import Path

import numpy as np
from scipy import stats

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ins_gnss import pipeline, simulate  # noqa: E402
from ins_gnss.config import parse_config  # noqa: E402
from ins_gnss.simulation import aiding_sensors  # noqa: E402

NEES_SPACING = 10.0        # s between the epochs of the NEES mean
NEES_SKIP = 30.0           # s after the start left out (the initial yaw sigma of 5 deg)
MAGNETOMETER_DATE = "2026-06-01"
OUTAGE = (200.0, 60.0)     # s after the start, s
BARO_CONFIG_SIGMA = 0.5   # m, [barometer] sigma (the readings have 0.3 m)
# m, [barometer] bias_std: the 1 m bias and the start height's error (the first fix's 3 m
# vertical sigma), which the datum removed at the start carries (sensor_aiding.py)
BARO_CONFIG_BIAS_STD = float(np.hypot(1.0, 3.0))


def robot(seed, gnss_velocity=True):
    return simulate.simulate(profile="robot", duration=300, imu_rate=100, gnss_rate=1,
                             imu_errors="consumer", seed=seed, gnss_velocity=gnss_velocity)


def car(seed, imu):
    return simulate.simulate(profile="car", duration=400, imu_rate=100, gnss_rate=1,
                             imu_errors=imu, seed=seed, outages=[OUTAGE])


def navigate(result, sections=None, **sensors):
    """pipeline.navigate on a simulated result (its config with `sections` added); the
    solution as columns, time-aligned with result.truth (both at every IMU epoch), and the
    run summary."""
    document = deepcopy(result.config)
    document.update(sections or {})
    blocks = []
    summary = pipeline.navigate(parse_config(document, "sim"), result.imu, result.gnss,
                                sink=blocks.append, **sensors)
    sol = {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}
    rows = np.searchsorted(result.truth.time, sol["time"] - 1e-6)
    return sol, rows, summary


def yaw_errors(result, sol, rows):
    """(time s, yaw error deg wrapped to +-180, yaw_std deg)."""
    truth_yaw = result.truth.euler_deg[rows, 2]
    err = (sol["yaw"] - truth_yaw + 180.0) % 360.0 - 180.0
    return sol["time"], err, sol["yaw_std"]


def nees_samples(time, err, std, t_start):
    """(err / std)^2 at one epoch every NEES_SPACING s from NEES_SKIP s after t_start."""
    picks = np.searchsorted(time, np.arange(t_start + NEES_SKIP, time[-1], NEES_SPACING))
    picks = picks[picks < time.size]
    return (err[picks] / std[picks]) ** 2


def chi2_interval(n, dof=1, probability=0.95):
    """The two-sided interval of the mean of n chi-square(dof) / dof draws."""
    tail = (1.0 - probability) / 2.0
    return (stats.chi2.ppf(tail, n * dof) / n, stats.chi2.ppf(1.0 - tail, n * dof) / n)


def heading_case(seed):
    result = robot(seed)
    heading = aiding_sensors.simulate_heading(result, rate=1.0, baseline_b=(1.0, 0.0, 0.0),
                                              sigma_deg=0.1)
    out = {}
    for name, sensors, sections in (("without", {}, {}),
                                    ("with", {"heading": heading},
                                     {"heading": {"baseline": [1.0, 0.0, 0.0]}})):
        sol, rows, _ = navigate(result, sections, **sensors)
        t, err, std = yaw_errors(result, sol, rows)
        out[name] = float(np.sqrt(np.mean(err ** 2)))
        if name == "with":
            out["nees"] = nees_samples(t, err, std, result.t0)
    return out


def magnetometer_case(seed):
    result = robot(seed, gnss_velocity=False)
    mag = aiding_sensors.simulate_magnetometer(result, MAGNETOMETER_DATE, rate=10.0,
                                               sigma_ut=0.2)
    out = {}
    for name, sensors, sections in (("without", {}, {}),
                                    ("with", {"magnetometer": mag},
                                     {"magnetometer": {"date": MAGNETOMETER_DATE,
                                                       "sigma": 0.2}})):
        sol, rows, _ = navigate(result, sections, **sensors)
        t, err, std = yaw_errors(result, sol, rows)
        out[name] = float(np.sqrt(np.mean(err ** 2)))
        if name == "with":
            out["nees"] = nees_samples(t, err, std, result.t0)
    return out


def vertical_drift(result, sol, rows):
    """max |e(t) - e(t_start)| of the height error (m) inside the outage, and the height
    errors and their sigmas (m) over the run."""
    err = sol["height"] - result.truth.states.height[rows]
    start = result.t0 + OUTAGE[0]
    inside = (sol["time"] >= start) & (sol["time"] <= start + OUTAGE[1])
    first = np.flatnonzero(inside)[0]
    return float(np.max(np.abs(err[inside] - err[first]))), err, sol["pos_std_d"]


def barometer_case(seed, imu):
    result = car(seed, imu)
    baro, _ = aiding_sensors.simulate_barometer(result, rate=10.0, sigma=0.3, bias_std=1.0,
                                                bias_corr_time=3600.0, form="pressure",
                                                datum=30.0)
    out = {}
    for name, sensors, sections in (("without", {}, {}),
                                    ("with", {"barometer": baro},
                                     {"barometer": {"sigma": BARO_CONFIG_SIGMA,
                                                    "bias_std": BARO_CONFIG_BIAS_STD,
                                                    "bias_corr_time": 3600.0}})):
        sol, rows, _ = navigate(result, sections, **sensors)
        out[name], err, std = vertical_drift(result, sol, rows)
        if name == "with":
            out["nees"] = nees_samples(sol["time"], err, std, result.t0)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--which", default="heading,barometer,magnetometer")
    args = parser.parse_args(argv)
    seeds = range(5, 5 + args.seeds)
    cases = []
    which = args.which.split(",")
    if "heading" in which:
        cases.append(("heading, robot yaw RMS (deg)", [heading_case(s) for s in seeds]))
    if "barometer" in which:
        for imu in ("consumer", "mems"):
            cases.append((f"barometer, {imu} car vertical drift in 60 s (m)",
                          [barometer_case(s, imu) for s in seeds]))
    if "magnetometer" in which:
        cases.append(("magnetometer, robot without GNSS velocity, yaw RMS (deg)",
                      [magnetometer_case(s) for s in seeds]))
    print("| figure | without | with | NEES with (95 % interval) |")
    print("|---|---|---|---|")
    for label, runs in cases:
        nees = np.concatenate([r["nees"] for r in runs])
        low, high = chi2_interval(nees.size)
        without = ", ".join(f"{r['without']:.2f}" for r in runs)
        with_ = ", ".join(f"{r['with']:.2f}" for r in runs)
        print(f"| {label} | {without} | {with_} | {nees.mean():.2f} ({low:.2f}-{high:.2f}, "
              f"{nees.size} epochs) |")


if __name__ == "__main__":
    main()
