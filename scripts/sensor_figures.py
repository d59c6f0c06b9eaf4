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
    azimuth        a MEMS car's heading whose baseline the config gives 10 deg off: yaw RMS
                   without it, as configured and with [heading] azimuth_std = 20 deg (seeds
                   3, 4, 5)
    hard_iron      the same magnetometer with a 20 uT hard iron the config lacks: yaw RMS
                   without it, as configured, and with [magnetometer] hard_iron_std = 30 uT
                   (the sphere fit and the hard-iron states), the hard iron's error and sigma

Beside each: the mean NEES of the sensor's state with it (yaw or height error squared over the
solution's variance, at one epoch every NEES_SPACING s after the first NEES_SKIP s), and the
two-sided 95 % chi-square interval of that mean for as many epochs (which treats the sampled
epochs as independent: an indication, not a test).

Usage: python scripts/sensor_figures.py [--seeds N] [--which heading,barometer,magnetometer,hard_iron,azimuth]
(default 1 seed each, seed 5; about 30 s on a 2-core machine)
"""
import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ins_gnss.sensor_protocols import (azimuth_case, barometer_case,  # noqa: E402
                                       chi2_interval, hard_iron_case, heading_case,
                                       magnetometer_case)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--which", default="heading,barometer,magnetometer,hard_iron,azimuth")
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
    if "hard_iron" in which:
        print("\nmagnetometer with a 20 uT hard iron the config lacks, robot without GNSS velocity:")
        for seed in seeds:
            r = hard_iron_case(seed)
            low, high = chi2_interval(r["nees"].size)
            print(f"seed {seed}: yaw RMS without the magnetometer {r['without']:.2f} deg, as "
                  f"configured {r['configured']:.2f} deg (Q's learnt scale {r['alpha']:.3g}), "
                  f"with hard_iron_std {r['with']:.2f} deg (NEES {r['nees'].mean():.2f}, "
                  f"{low:.2f}-{high:.2f}); hard iron error "
                  + " ".join(f"{e:+.3f}" for e in r["error"]) + " uT, 1-sigma "
                  + " ".join(f"{v:.3f}" for v in r["sigma"]) + " uT")
    if "azimuth" in which:
        print("\nMEMS car, the heading's baseline configured 10 deg off, yaw RMS after 100 s:")
        for seed in seeds:
            r = azimuth_case(seed - 2)                 # seeds 3, 4, 5 (the car's)
            print(f"seed {seed - 2}: no heading {r['without']:.2f} deg, as configured "
                  f"{r['configured']:.2f} deg (Q x{r['alpha_configured']:.0f}), with "
                  f"azimuth_std 20 deg {r['with']:.2f} deg; azimuth error {r['azimuth']:+.2f} +- "
                  f"{r['azimuth_std']:.2f} deg (truth {r['truth']:+.2f})")


if __name__ == "__main__":
    main()
