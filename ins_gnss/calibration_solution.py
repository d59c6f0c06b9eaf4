"""The calibration states in the solution (measurements/calibration.py estimates them): the
values the rows carry, their correction by the smoother, and the solution columns.

A row carries, per chunk of mechanized samples (like the bias estimates), the estimates it was
mechanized with:

    lever_arm   (3,) m, body FRD: [gnss] lever_arm + the LEVER_ARM state (the lever arm used)
    time_offset (1,) s: [imu] time_offset + tau^ (the estimated IMU-to-GNSS clock offset)
    time_shift  (1,) s: tau^ alone, the part of the offset the config lacks

and the solution's epochs are the engine's shifted by it: time = t_engine + tau^ (the engine's
clock is the IMU's + [imu] time_offset; a GNSS epoch t is the engine's t - tau, so an engine
epoch is the GNSS epoch t_engine + tau). The smoother adds its smoothed errors of the two
states to these values (the configured parts are constants), so a smoothed solution is
shifted by the smoothed tau. Where the forward estimate moves back by more than the rows'
spacing (while it converges), the rows at or before the last epoch handed out are left out, so
the solution's time stays strictly increasing (increasing). Without the states nothing is
recorded and nothing shifts.

Columns (docs/formats.md), before `quality`: lever_arm_x, _y, _z and lever_arm_std_x, _y, _z
(m), time_offset and time_offset_std (s); the sigmas from the compact covariance, whose
entry 18 + i is the variance of state i >= 9 (solution.compact_covariance).
"""
from __future__ import annotations

import numpy as np

from .measurements.calibration import LEVER_ARM, TIME_OFFSET

FIELDS = (("lever_arm", 3), ("time_offset", 1), ("time_shift", 1))   # per-row record widths


def fields_for(layout) -> tuple:
    """The FIELDS a layout's rows carry: lever_arm with LEVER_ARM, time_offset and time_shift
    with TIME_OFFSET; () with neither."""
    out = ()
    if LEVER_ARM in layout:
        out += (FIELDS[0],)
    if TIME_OFFSET in layout:
        out += FIELDS[1:]
    return out


def row_values(aux, layout, lever_arm_b, time_offset) -> dict:
    """The calibration values of rows mechanized with the augmented states' nominal values
    `aux` (NavState.aux), the configured lever_arm_b (3,) m and time_offset s (module
    docstring); {} without the states."""
    out = {}
    if LEVER_ARM in layout:
        out["lever_arm"] = np.asarray(lever_arm_b, float) + aux[LEVER_ARM]
    if TIME_OFFSET in layout:
        tau = float(aux[TIME_OFFSET][0])
        out["time_offset"] = np.array([float(time_offset) + tau])
        out["time_shift"] = np.array([tau])
    return out


def corrected(cols, dx, layout) -> dict:
    """The row values `cols` (name: (k, width)) corrected by the smoothed errors dx (k, n)."""
    out = {}
    if "lever_arm" in cols:
        out["lever_arm"] = cols["lever_arm"] + dx[:, layout[LEVER_ARM]]
    if "time_offset" in cols:
        d_tau = dx[:, layout[TIME_OFFSET]]
        out["time_offset"] = cols["time_offset"] + d_tau
        out["time_shift"] = cols["time_shift"] + d_tau
    return out


def add_columns(out, data, layout) -> None:
    """Add the calibration columns to the solution columns `out` from the rows' `data`
    (their calibration values and P_compact), and shift out["time"] by time_shift."""
    if layout is None or not ("lever_arm" in data or "time_offset" in data):
        return
    Pc = np.asarray(data["P_compact"], float)
    if "lever_arm" in data:
        first = 18 + layout[LEVER_ARM].start
        var = np.maximum(Pc[:, first:first + 3], 0.0)
        for axis, k in zip("xyz", range(3)):
            out[f"lever_arm_{axis}"] = data["lever_arm"][:, k]
        for axis, k in zip("xyz", range(3)):
            out[f"lever_arm_std_{axis}"] = np.sqrt(var[:, k])
    if "time_offset" in data:
        out["time"] = np.asarray(data["time"], float) + data["time_shift"][:, 0]
        out["time_offset"] = data["time_offset"][:, 0]
        out["time_offset_std"] = np.sqrt(np.maximum(Pc[:, 18 + layout[TIME_OFFSET].start], 0.0))


def increasing(out, after):
    """The solution columns `out` without the rows whose shifted time is not after `after` (s;
    the last epoch handed out before) nor after the row before them: where the clock-offset
    estimate moves back by more than the rows' spacing (the first fixes, while it converges)
    those epochs were written already. Returns (columns, the new last time); `out` as it is
    without a time_offset column or when its times increase past `after`."""
    if "time_offset" not in out or len(out["time"]) == 0:
        return out, after
    t = np.asarray(out["time"], float)
    running = np.maximum.accumulate(np.concatenate(([after], t)))
    keep = t > running[:-1]
    last = float(running[-1])
    if keep.all():
        return out, last
    return {k: np.asarray(v)[keep] for k, v in out.items()}, last
