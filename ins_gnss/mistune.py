"""Spoil a simulated scenario's files the way users' files are spoiled, to probe the filter
with data made as a user's data is made: optimistic or pessimistic figures, a receiver's wrong
sigma, IMU rows missing. Used by scripts/robustness.py and the tests of the robust estimation.

    spoil(paths, "imu_x0.1", truth)     every [imu] figure of config.toml times 0.1
    spoil(paths, "sigma_x5", truth)     the sigma columns of gnss.csv times 5
    spoil(paths, "gap_10", truth)       10 s of IMU rows cut where the vehicle turns fastest

`paths` is what simulate.write_scenario returns; `truth` the scenario's truth table.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from . import datafiles

IMU_FIGURES = ("gyro_arw", "accel_vrw", "gyro_bias_std", "accel_bias_std",
               "gyro_bias_instability", "accel_bias_instability", "accel_scale_factor_std",
               "gyro_scale_factor_std", "accel_misalignment_std", "gyro_misalignment_std")
SIGMA_COLUMNS = ("sigma_n", "sigma_e", "sigma_d", "sigma_vn", "sigma_ve", "sigma_vd")


def scale_config(path, factor):
    """Multiply every [imu] figure of the config file at path by factor (text edit)."""
    lines = []
    section = None
    for line in Path(path).read_text().splitlines():
        head = re.match(r"\s*\[(\w+)\]", line)
        if head:
            section = head.group(1)
        m = re.match(r"(\s*(\w+)\s*=\s*)([-+0-9.eE]+)(.*)$", line)
        if section == "imu" and m and m.group(2) in IMU_FIGURES:
            line = f"{m.group(1)}{float(m.group(3)) * factor!r}{m.group(4)}"
        lines.append(line)
    Path(path).write_text("\n".join(lines) + "\n")


def scale_sigmas(path, factor):
    """Multiply the sigma columns of the GNSS file at path by factor."""
    table = datafiles.read_table(path)
    for name in SIGMA_COLUMNS:
        if name in table:
            table[name] = table[name] * factor
    datafiles.write_table(path, table, {n: "%.10f" if n in ("lat", "lon") else "%.9g" for n in table})


def turning_time(truth, after):
    """The truth epoch after `after` (s) where the yaw changes fastest (s)."""
    t = truth["time"]
    yaw = np.unwrap(np.radians(truth["yaw"]))
    rate = np.abs(np.gradient(yaw, t))
    ok = t > t[0] + after
    return float(t[ok][np.argmax(rate[ok])])


def cut_imu(path, start, length):
    """Remove the IMU file's rows in (start, start + length] s."""
    table = datafiles.read_table(path)
    keep = ~((table["time"] > start) & (table["time"] <= start + length))
    datafiles.write_table(path, {k: v[keep] for k, v in table.items()},
                   {n: "%.6f" if n == "time" else "%.12e" for n in table})


def spoil(paths, name, truth):
    """Spoil the scenario's files in place; returns the (start, end) of an IMU gap or None."""
    kind, _, value = name.partition("_")
    factor = float(value.lstrip("x"))
    if kind == "imu":
        scale_config(paths["config"], factor)
    elif kind == "sigma":
        scale_sigmas(paths["gnss"], factor)
    elif kind == "gap":
        t_gap = turning_time(truth, 120.0) - factor / 2
        cut_imu(paths["imu"], t_gap, factor)
        return (t_gap, t_gap + factor)
    return None


