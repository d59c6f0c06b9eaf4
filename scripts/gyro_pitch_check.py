#!/usr/bin/env python3
"""Does the gyro's pitch follow the road? A check of a car log's gyro noise figure against its
own GNSS velocities (docs/validation.md, rtklibexplorer_drive's known limit).

On a car driving straight at a steady speed the body's pitch is the road's grade, which the
GNSS velocity gives as the path angle gamma = atan2(-v_d, |v_ne|). The gyro's pitch is the
integral of theta_dot = (omega_y - b_y) cos(roll) - (omega_z - b_z) sin(roll) (Euler
kinematics), with the biases and roll of the run with every fix. Over every span of L seconds
that stays straight and steady (speed > 5 m/s, yaw rate < 3 deg/s, |dV/dt| < 0.5 m/s^2), the
change of (gyro pitch - gamma) is what the gyro got wrong plus the path angle's own noise
(suspension pitch, v_d noise; it does not grow with L). The script prints its RMS per L next
to what the config's gyro_arw predicts for it (gyro_arw sqrt(L)); then, for L = 5 s, its mean
and RMS rate by the vibration of the span's start (RMS of the pitch-axis gyro over 2 s), and
the spans where it is largest.

    python scripts/gyro_pitch_check.py [--case rtklibexplorer_drive] [--set SECTION.KEY=VALUE ...]
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
for folder in (REPO, REPO / "scripts"):
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))

from figures_common import load, run  # noqa: E402  (same folder)

SPANS = (1.0, 2.0, 5.0, 10.0, 15.0, 20.0)       # s
VIBRATION_BINS = (0.0, 4.0, 6.0, 8.0, 10.0, 20.0)   # deg/s RMS of the pitch-axis gyro over 2 s
MIN_SPEED = 5.0                                  # m/s
MAX_YAW_RATE = math.radians(3.0)                 # rad/s
MAX_ACCELERATION = 0.5                           # m/s^2
RAD_PER_ROOT_S_PER_DEG_PER_ROOT_H = math.radians(1.0) / 60.0


def gyro_pitch(imu, solution):
    """(time, theta) of the IMU samples: the gyro's integrated pitch (rad), bias-corrected."""
    dt = np.diff(imu.time, prepend=imu.time[0] - np.median(np.diff(imu.time)))
    t_sol = solution["time"]
    roll = np.radians(np.interp(imu.time, t_sol, solution["roll"]))
    b_y = np.interp(imu.time, t_sol, solution["gyro_bias_y"])
    b_z = np.interp(imu.time, t_sol, solution["gyro_bias_z"])
    omega = imu.dtheta_b / dt[:, None]
    theta_dot = (omega[:, 1] - b_y) * np.cos(roll) - (omega[:, 2] - b_z) * np.sin(roll)
    return imu.time, np.cumsum(theta_dot * dt)


def steady(gnss, imu):
    """Mask of the fixes where the car drives straight at a steady speed."""
    speed = np.hypot(gnss.vel_ned[:, 0], gnss.vel_ned[:, 1])
    spacing = float(np.median(np.diff(gnss.time)))
    width = max(1, int(round(2.0 / spacing)))
    acceleration = np.convolve(np.gradient(speed, gnss.time), np.ones(width) / width, "same")
    dt = np.median(np.diff(imu.time))
    n = max(1, int(round(1.0 / dt)))
    yaw_rate = np.convolve(imu.dtheta_b[:, 2] / dt, np.ones(n) / n, "same")
    yaw_rate = np.interp(gnss.time, imu.time, yaw_rate)
    return ((speed > MIN_SPEED) & (np.abs(yaw_rate) < MAX_YAW_RATE)
            & (np.abs(acceleration) < MAX_ACCELERATION))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", default="rtklibexplorer_drive")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    args = ap.parse_args(argv)
    config, imu, gnss = load(args.case, args.set)
    solution = run(config, imu, gnss)
    t_imu, theta = gyro_pitch(imu, solution)
    speed = np.hypot(gnss.vel_ned[:, 0], gnss.vel_ned[:, 1])
    gamma = np.arctan2(-gnss.vel_ned[:, 2], np.maximum(speed, 0.1))
    difference = np.degrees(np.interp(gnss.time, t_imu, theta) - gamma)
    ok = steady(gnss, imu)
    spacing = float(np.median(np.diff(gnss.time)))
    arw = math.sqrt(config.imu.gyro_psd) / RAD_PER_ROOT_S_PER_DEG_PER_ROOT_H   # deg/sqrt(h)
    print(f"{args.case}: {ok.sum()} of {len(ok)} fixes straight and steady; gyro_arw {arw:.2f} "
          f"deg/sqrt(h)")
    print("   L (s)   spans   RMS change of (gyro pitch - path angle) (deg)   gyro_arw predicts"
          "   ratio")
    bad_ok = np.cumsum(~ok)
    largest = None
    for span in SPANS:
        k = int(round(span / spacing))
        whole = ((bad_ok[k:] - bad_ok[:-k]) == 0) & ok[:-k]     # every fix of the span steady
        change = difference[k:] - difference[:-k]
        rms = float(np.sqrt(np.mean(change[whole] ** 2)))
        predicted = arw / 60.0 * math.sqrt(span)
        print(f"  {span:6.1f}  {whole.sum():6d}   {rms:8.3f}{'':38s}{predicted:8.3f}   "
              f"{rms / predicted:6.1f}")
        if span == 5.0:
            largest = (k, whole, change)
    k, whole, change = largest
    dt = float(np.median(np.diff(imu.time)))
    n = max(1, int(round(2.0 / dt)))
    omega_y = imu.dtheta_b[:, 1] / dt
    vibration = np.degrees(np.sqrt(np.convolve((omega_y - np.convolve(
        omega_y, np.ones(n) / n, "same")) ** 2, np.ones(n) / n, "same")))
    vibration = np.interp(gnss.time[:-k], imu.time, vibration)
    rate = change / 5.0
    print("  L = 5 s by vibration (pitch-axis gyro RMS over 2 s, deg/s): spans, mean and RMS of "
          "the change's rate (deg/s)")
    for lo, hi in zip(VIBRATION_BINS[:-1], VIBRATION_BINS[1:]):
        m = whole & (vibration >= lo) & (vibration < hi)
        if m.any():
            print(f"    {lo:4.0f}-{hi:<4.0f} {m.sum():5d}   {rate[m].mean():+.3f}   "
                  f"{np.sqrt(np.mean(rate[m] ** 2)):.3f}")
    order = np.argsort(-np.abs(np.where(whole, change, 0.0)))
    shown, starts = 0, []
    print("  largest changes over 5 s (s after the first fix: change in deg):")
    for i in order:
        if shown == 5 or not whole[i]:
            break
        start = gnss.time[i] - gnss.time[0]
        if any(abs(start - s) < 5.0 for s in starts):
            continue
        starts.append(start)
        shown += 1
        print(f"    {start:7.1f}: {change[i]:+.2f} (speed {speed[i]:.1f} m/s)")


if __name__ == "__main__":
    main()
