#!/usr/bin/env python3
"""Does a receiver's velocity lag its position? (README, "GNSS velocity latency")

Between consecutive fixes k, k+1 (dt = t_k+1 - t_k) the mean of the two reported velocities
should equal the position difference over dt, (r_k+1 - r_k) / dt, up to the position noise
(sqrt(2) sigma / dt) and the curvature of the track. A velocity that is the antenna's velocity
`latency` s before the time stamp is short by latency * a, a = (v_k+1 - v_k) / dt, so the
difference d = (v_k + v_k+1) / 2 - (r_k+1 - r_k) / dt is fitted per horizontal axis as
d = -latency * a + e. Printed: the latency (s), the RMS of d before and after removing it
(m/s), the lag-1 and lag-4 autocorrelation of what is left, and the file's median velocity
sigma. The ± is the fit's standard error (white residuals assumed). Only consecutive fixes of the file's usual spacing are used, and only for RTK-grade
positions is the position difference accurate enough to see a latency of a few 0.01 s.

    python scripts/gnss_velocity_latency.py [GNSS_CSV]   (default: rtklibexplorer_drive)
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pymap3d

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from ins_gnss import io  # noqa: E402

DEFAULT = REPO / "data" / "real" / "rtklibexplorer_drive" / "gnss.csv"


def autocorrelation(x, lag):
    return float(np.corrcoef(x[:-lag], x[lag:])[0, 1])


def main(argv):
    path = Path(argv[0]) if argv else DEFAULT
    g = io.read_gnss(path)
    if g.vel_ned is None:
        sys.exit(f"{path}: no velocity columns")
    r_ned = np.column_stack(pymap3d.geodetic2ned(g.lat, g.lon, g.height,
                                                 g.lat[0], g.lon[0], g.height[0]))
    dt = np.diff(g.time)
    usual = np.abs(dt - np.median(dt)) < 0.01 * np.median(dt)
    d = (0.5 * (g.vel_ned[1:] + g.vel_ned[:-1]) - np.diff(r_ned, axis=0) / dt[:, None])[usual]
    a = (np.diff(g.vel_ned, axis=0) / dt[:, None])[usual]
    print(f"{path}: {usual.sum()} pairs of fixes {np.median(dt):.3f} s apart, median velocity "
          f"sigma {np.median(g.sigma_vel[:, :2]):.3f} m/s, position sigma "
          f"{np.median(g.sigma_ned[:, :2]):.3f} m")
    latencies = []
    for j, axis in enumerate("ne"):
        slope, offset = np.polyfit(a[:, j], d[:, j], 1)
        left = d[:, j] - (slope * a[:, j] + offset)
        latencies.append(-slope)
        standard_error = left.std() / (a[:, j].std() * np.sqrt(len(left)))
        print(f"  {axis}: latency {-slope:.3f} ± {standard_error:.3f} s; RMS of the difference {d[:, j].std():.3f} m/s, "
              f"{left.std():.3f} with it removed; autocorrelation lag 1 / 4: "
              f"{autocorrelation(d[:, j], 1):.2f} / {autocorrelation(d[:, j], 4):.2f} before, "
              f"{autocorrelation(left, 1):.2f} / {autocorrelation(left, 4):.2f} after")
    print(f"velocity_latency = {np.mean(latencies):.3f}   # s, [gnss]")


if __name__ == "__main__":
    main(sys.argv[1:])
