#!/usr/bin/env python3
"""The real-log accuracy figures of docs/validation.md ("Accuracy", real logs), printed from the shipped
data and configs in data/real: the same runs tests/real_data/test_real_data.py bounds.

    python scripts/accuracy_real.py

psins_fog_mems and comma2k19_example1 against their references (roll/pitch/yaw RMS, deg;
horizontal RMS, m; psins' final bias estimates against the source's eb0/db0);
rtklibexplorer_drive with every fix (horizontal and down RMS against the RTK reference, the
median NIS/dof of the position and velocity innovations its accel_vrw is set by) and
with the fixes withheld 10 s and 30 s every 60 s (the largest horizontal error inside each
window: median and worst, m; share of withheld epochs inside 3 sigma).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ins_gnss import evaluate, datafiles, protocols

DATA = Path(__file__).resolve().parent.parent / "data" / "real"
DEG_PER_HOUR = np.pi / 180 / 3600
MILLI_G = 9.80665e-3


def solve(name):
    return protocols.solve(DATA / name)


def attitude_line(name, truth):
    sol, _ = solve(name)
    fig = evaluate.evaluate(sol, datafiles.read_table(DATA / name / truth))
    print(f"{name}: roll/pitch/yaw RMS {fig['roll_rms']:.2f}/{fig['pitch_rms']:.2f}/"
          f"{fig['yaw_rms']:.2f} deg, horizontal RMS {fig['horizontal_rms']:.2f} m")
    return sol


def withheld(length):
    drift, covered = protocols.withheld_drift(DATA / "rtklibexplorer_drive", length)
    print(f"rtklibexplorer_drive, fixes withheld {length:.0f} s every 60 s ({len(drift)} "
          f"windows): drift median {np.median(drift):.1f} m, worst {max(drift):.1f} m, "
          f"{100 * covered:.0f} % of withheld epochs inside 3 sigma")


def main():
    sol = attitude_line("psins_fog_mems", "truth.csv")
    b_g = [sol[f"gyro_bias_{a}"][-1] / DEG_PER_HOUR for a in "xyz"]
    b_a = [sol[f"accel_bias_{a}"][-1] / MILLI_G for a in "xyz"]
    print("  gyro bias [" + ", ".join(f"{b:.1f}" for b in b_g) + "] deg/h (source eb0 "
          "[158.9, -213.6, -84.5]); accel bias [" + ", ".join(f"{b:.1f}" for b in b_a)
          + "] mg (db0 [-7.2, 2.9, 4.7])")
    attitude_line("comma2k19_example1", "truth.csv")
    sol, summary = solve("rtklibexplorer_drive")
    fig = evaluate.evaluate(sol, datafiles.read_table(DATA / "rtklibexplorer_drive" / "reference.csv"))
    print(f"rtklibexplorer_drive, every fix: horizontal RMS {fig['horizontal_rms']:.3f} m, "
          f"down RMS {fig['pos_d_rms']:.3f} m, {summary.fixes_rejected} of "
          f"{summary.fixes_used + summary.fixes_rejected} fixes rejected by the gate")
    log = summary.navigator.updates
    print("  median NIS/dof of the innovations: "
          + ", ".join(f"{kind} {np.median(log.nis_per_dof(kind)):.2f}"
                      for kind in log.kinds) + " (chi-square(3) median 0.79)")
    for length in (10.0, 30.0):
        withheld(length)


if __name__ == "__main__":
    main()
