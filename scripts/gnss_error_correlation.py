#!/usr/bin/env python3
"""How time-correlated are the real logs' GNSS position errors? (docs/validation.md, "GNSS error model")

For a log with an independent reference (comma2k19_example1: comma's fused pose; the lever arm
is zero) the fix's error is fix minus reference, interpolated to the fix time. For
rtklibexplorer_drive, whose reference is the fixes themselves, the position innovations of a
run with the gate off and the white-noise model (`--model white` of consistency_table.py) are
used instead: with white fix errors they would be white. Printed per axis (north, east, down):
the autocorrelation of the de-meaned series at lags of 1 epoch and 1, 2, 5, 10, 20, 30 s, the
white share (1 - ACF extrapolated to lag 0 from the first lags) and the e-folding time of the
correlated part.

    python scripts/gnss_error_correlation.py
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pymap3d

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from ins_gnss import datafiles, pipeline  # noqa: E402
from ins_gnss.config import load_config  # noqa: E402

sys.path.insert(0, str(REPO / "scripts"))
from consistency_table import white_model  # noqa: E402

DATA = REPO / "data" / "real"
LAGS_S = (1.0, 2.0, 5.0, 10.0, 20.0, 30.0)


def acf(x, lag):
    x = x - x.mean()
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x)) if lag < len(x) else float("nan")


def describe(name, series, dt):
    print(f"{name}: {len(series)} epochs at {1 / dt:.1f} Hz")
    for k, axis in enumerate("NED"):
        x = series[:, k]
        lags = [1] + [int(round(s / dt)) for s in LAGS_S]
        r = [acf(x, lag) for lag in lags]
        # white share: the drop between lag 0 and the correlated part seen at lags 1-2 s
        # (extrapolated back linearly in log); e-folding time from the first lag below 1/e of it
        r1, r2 = r[1], r[2]
        c0 = r1 * (r1 / r2) if r1 > 0 and r2 > 0 else float("nan")
        c0 = min(c0, 1.0)
        below = [s for s, v in zip(LAGS_S, r[1:]) if v < c0 / np.e]
        tau = below[0] if below else float("inf")
        print(f"  {axis}: std {x.std():.3f} m, ACF lag 1 epoch {r[0]:.2f}, "
              + ", ".join(f"{s:g} s {v:.2f}" for s, v in zip(LAGS_S, r[1:]))
              + f"; correlated share ~{c0:.2f}, ACF below share/e by {tau:g} s")


def comma():
    folder = DATA / "comma2k19_example1"
    g = datafiles.read_gnss(folder / "gnss.csv")
    t = datafiles.read_table(folder / "truth.csv")
    ok = (g.time >= t["time"][0]) & (g.time <= t["time"][-1])
    ref = [np.interp(g.time[ok], t["time"], t[k]) for k in ("lat", "lon", "height")]
    n, e, d = pymap3d.geodetic2ned(g.lat[ok], g.lon[ok], g.height[ok], *ref)
    describe("comma2k19_example1 (fix - comma pose)", np.column_stack([n, e, d]),
             float(np.median(np.diff(g.time))))


def rtklib():
    folder = DATA / "rtklibexplorer_drive"
    config = white_model(load_config(folder / "config.toml")).with_values(
        {"gnss": {"gate_probability": 1.0}})
    imu, gnss = datafiles.read_imu(folder / "imu.csv"), datafiles.read_gnss(folder / "gnss.csv")
    summary = pipeline.navigate(config, imu, gnss)
    q = pipeline.gnss_quality(summary.navigator)
    innov = np.column_stack([q["innov_n"], q["innov_e"], q["innov_d"]])
    describe("rtklibexplorer_drive (position innovations, gate off, white model)", innov,
             float(np.median(np.diff(q["time"]))))


if __name__ == "__main__":
    comma()
    rtklib()
