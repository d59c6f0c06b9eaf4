"""Scoring protocols shared by the tests and the scripts that print the figures they bound:
a log folder's run, its errors against a reference, and the withheld-fix windows.

`solution_errors` compares a solution with a truth or reference table independently of
`ins_gnss.evaluate` (its own interpolation and pymap3d's NED), so the tests can use it as a
second opinion. `withheld_drift` is the protocol of docs/validation.md for
rtklibexplorer_drive: its fixes withheld in windows, the largest horizontal error inside each
window and the share of the withheld epochs inside 3 sigma.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import datafiles, pipeline
from .config import load_config

# rtklibexplorer_drive: the source's 11 outages of 15 s (drive_config.py's pattern, the gaps
# of gnss_outages.csv): from 40 s after 243258.5, every 45 s (s, GPS seconds of week)
RTKLIB_SOURCE_OUTAGES = 243258.5 + 40.0 + 45.0 * np.arange(11)


def solution_columns(config, imu, gnss, **kwargs):
    """(solution columns {name: array}, RunSummary) of pipeline.navigate (`kwargs` go to it)."""
    blocks = []
    summary = pipeline.navigate(config, imu, gnss, sink=blocks.append, **kwargs)
    return {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}, summary


def solve(folder, gnss_file="gnss.csv", gnss=None, config=None):
    """(solution columns, RunSummary) of a log folder (imu.csv, its GNSS file and config.toml)
    with its config (or `config`) and its fixes (or `gnss`, a GnssData)."""
    folder = Path(folder)
    config = load_config(folder / "config.toml") if config is None else config
    imu = datafiles.read_imu(folder / "imu.csv")
    gnss = gnss if gnss is not None else datafiles.read_gnss(folder / gnss_file)
    return solution_columns(config, imu, gnss)


def withhold(gnss, starts, length):
    """The GnssData without its fixes strictly inside the windows (s0, s0 + length), s0 in
    `starts` (s)."""
    keep = np.ones(len(gnss), bool)
    for s0 in starts:
        keep &= ~((gnss.time > s0) & (gnss.time < s0 + length))
    return gnss.subset(keep)


def solution_errors(solution, truth, after=None):
    """Errors solution - truth at the solution epochs inside the truth span (truth interpolated
    linearly; yaw unwrapped first). Returns dict with time, pos_ned (m), vel_ned (m/s),
    att (deg roll/pitch/yaw, wrapped) and the matching 1-sigma arrays, plus bias errors if the
    truth has them. Independent of ins_gnss.evaluate on purpose."""
    import pymap3d

    t = solution["time"]
    keep = (t >= truth["time"][0]) & (t <= truth["time"][-1])
    if after is not None:
        keep &= t >= after
    t = t[keep]

    def interp(key, angle=False):
        values = np.unwrap(np.radians(truth[key])) if angle else truth[key]
        out = np.interp(t, truth["time"], values)
        return np.degrees(out) if angle else out

    sol = {k: v[keep] for k, v in solution.items()}
    n, e, d = pymap3d.geodetic2ned(sol["lat"], sol["lon"], sol["height"],
                                   interp("lat"), interp("lon"), interp("height"))
    out = {"time": t, "pos_ned": np.column_stack([n, e, d]),
           "pos_std": np.column_stack([sol[f"pos_std_{a}"] for a in "ned"])}
    if "vel_n" in truth:
        out["vel_ned"] = np.column_stack([sol[f"vel_{a}"] - interp(f"vel_{a}") for a in "ned"])
        out["vel_std"] = np.column_stack([sol[f"vel_std_{a}"] for a in "ned"])
    if "roll" in truth:
        att = np.column_stack([sol[k] - interp(k, angle=True) for k in ("roll", "pitch", "yaw")])
        out["att"] = (att + 180.0) % 360.0 - 180.0
        out["att_std"] = np.column_stack([sol[f"{k}_std"] for k in ("roll", "pitch", "yaw")])
    for group in ("gyro_bias", "accel_bias"):
        if f"{group}_x" in truth:
            out[group] = np.column_stack([sol[f"{group}_{a}"] - interp(f"{group}_{a}") for a in "xyz"])
            out[f"{group}_std"] = np.column_stack([sol[f"{group}_std_{a}"] for a in "xyz"])
    return out


def withheld_drift(folder, length, period=60.0, first=60.0, starts=None, config=None):
    """A log folder (rtklibexplorer_drive: gnss.csv, reference.csv) with its fixes withheld in
    windows of `length` s: every `period` s from `first` s after the first fix while a window
    ends 20 s before the last fix, or at `starts` (s, GPS seconds of week); `config` instead of
    the shipped one. Returns (the largest horizontal error against the reference inside each
    window (m), the share of the withheld epochs whose north and east errors are inside
    3 sigma)."""
    folder = Path(folder)
    g = datafiles.read_gnss(folder / "gnss.csv")
    if starts is None:
        starts = np.arange(g.time[0] + first, g.time[-1] - length - 20.0, period)
    sol, _ = solve(folder, gnss=withhold(g, starts, length), config=config)
    err = solution_errors(sol, datafiles.read_table(folder / "reference.csv"))
    drift, covered = [], []
    for s0 in starts:
        inside = (err["time"] > s0) & (err["time"] < s0 + length)
        drift.append(np.hypot(err["pos_ned"][inside, 0], err["pos_ned"][inside, 1]).max())
        covered.append(np.all(np.abs(err["pos_ned"][inside, :2])
                              <= 3 * err["pos_std"][inside, :2], axis=1))
    return drift, float(np.mean(np.concatenate(covered)))
