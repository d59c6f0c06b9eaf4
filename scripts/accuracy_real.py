#!/usr/bin/env python3
"""The README's real-log accuracy figures ("Accuracy", real logs), printed from the shipped
data and configs in data/real: the same runs tests/test_real_data.py bounds.

    python scripts/accuracy_real.py

psins_fog_mems and comma2k19_example1 against their references (roll/pitch/yaw RMS, deg;
horizontal RMS, m; psins' final bias estimates against the source's eb0/db0);
rtklibexplorer_drive with every fix (horizontal and down RMS against the RTK reference) and
with the fixes withheld 10 s and 30 s every 60 s (the largest horizontal error inside each
window: median and worst, m; share of withheld epochs inside 3 sigma).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "data" / "real"
sys.path.insert(0, str(ROOT / "tests"))

from ins_gnss import evaluate, io, pipeline          # noqa: E402
from ins_gnss.config import load_config              # noqa: E402
from helpers import solution_errors                  # noqa: E402

DEG_PER_HOUR = np.pi / 180 / 3600
MILLI_G = 9.80665e-3


def solve(name, gnss=None):
    folder = DATA / name
    config = load_config(folder / "config.toml")
    gnss = gnss if gnss is not None else io.read_gnss(folder / "gnss.csv")
    blocks = []
    summary = pipeline.navigate(config, io.read_imu(folder / "imu.csv"), gnss,
                                sink=blocks.append)
    return {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}, summary


def attitude_line(name, truth):
    sol, _ = solve(name)
    fig = evaluate.evaluate(sol, io.read_table(DATA / name / truth))
    print(f"{name}: roll/pitch/yaw RMS {fig['roll_rms']:.2f}/{fig['pitch_rms']:.2f}/"
          f"{fig['yaw_rms']:.2f} deg, horizontal RMS {fig['horizontal_rms']:.2f} m")
    return sol


def withheld(length):
    folder = DATA / "rtklibexplorer_drive"
    g = io.read_gnss(folder / "gnss.csv")
    starts = np.arange(g.time[0] + 60.0, g.time[-1] - length - 20.0, 60.0)
    keep = np.ones(len(g), bool)
    for s0 in starts:
        keep &= ~((g.time > s0) & (g.time < s0 + length))
    kept = io.GnssData(g.path, g.time[keep], g.lat[keep], g.lon[keep], g.height[keep],
                       g.sigma_ned[keep], g.vel_ned[keep], g.sigma_vel[keep])
    sol, _ = solve("rtklibexplorer_drive", gnss=kept)
    err = solution_errors(sol, io.read_table(folder / "reference.csv"))
    drift, covered = [], []
    for s0 in starts:
        inside = (err["time"] > s0) & (err["time"] < s0 + length)
        drift.append(np.hypot(err["pos_ned"][inside, 0], err["pos_ned"][inside, 1]).max())
        covered.append(np.all(np.abs(err["pos_ned"][inside, :2])
                              <= 3 * err["pos_std"][inside, :2], axis=1))
    print(f"rtklibexplorer_drive, fixes withheld {length:.0f} s every 60 s ({len(starts)} "
          f"windows): drift median {np.median(drift):.1f} m, worst {max(drift):.1f} m, "
          f"{100 * np.mean(np.concatenate(covered)):.0f} % of withheld epochs inside 3 sigma")


def main():
    sol = attitude_line("psins_fog_mems", "truth.csv")
    b_g = [sol[f"gyro_bias_{a}"][-1] / DEG_PER_HOUR for a in "xyz"]
    b_a = [sol[f"accel_bias_{a}"][-1] / MILLI_G for a in "xyz"]
    print("  gyro bias [" + ", ".join(f"{b:.1f}" for b in b_g) + "] deg/h (source eb0 "
          "[158.9, -213.6, -84.5]); accel bias [" + ", ".join(f"{b:.1f}" for b in b_a)
          + "] mg (db0 [-7.2, 2.9, 4.7])")
    attitude_line("comma2k19_example1", "truth.csv")
    sol, summary = solve("rtklibexplorer_drive")
    fig = evaluate.evaluate(sol, io.read_table(DATA / "rtklibexplorer_drive" / "reference.csv"))
    print(f"rtklibexplorer_drive, every fix: horizontal RMS {fig['horizontal_rms']:.3f} m, "
          f"down RMS {fig['pos_d_rms']:.3f} m, {summary.fixes_rejected} of "
          f"{summary.fixes_used + summary.fixes_rejected} fixes rejected by the gate")
    for length in (10.0, 30.0):
        withheld(length)


if __name__ == "__main__":
    main()
