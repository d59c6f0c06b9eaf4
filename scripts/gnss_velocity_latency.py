#!/usr/bin/env python3
"""Does a receiver's velocity lag its position? (docs/validation.md, "GNSS velocity latency")

Between consecutive fixes k, k+1 (dt = t_k+1 - t_k) the mean of the two reported velocities
should equal the position difference over dt, (r_k+1 - r_k) / dt, up to the position noise
(sqrt(2) sigma / dt) and the curvature of the track. A velocity that is the antenna's velocity
`latency` s before the time stamp is short by latency * a, a = (v_k+1 - v_k) / dt, so the
difference d = (v_k + v_k+1) / 2 - (r_k+1 - r_k) / dt is fitted per horizontal axis as
d = -latency * a + e. Printed: the latency (s), the RMS of d before and after removing it
(m/s), the lag-1 autocorrelation of the difference before and after, and the file's median
velocity sigma (ins_gnss.plausibility.velocity_latency; `ins-gnss run` prints a note when the
estimate and the config disagree). The ± is the fit's standard error (white residuals
assumed). Only consecutive fixes of the file's usual spacing are used, and only for RTK-grade
positions is the position difference accurate enough to see a latency of a few 0.01 s.

    python scripts/gnss_velocity_latency.py [GNSS_CSV]   (default: rtklibexplorer_drive)
    python scripts/gnss_velocity_latency.py --run [LOG_DIR]

--run runs the filter on LOG_DIR's imu.csv and gnss.csv (default: data/real/
rtklibexplorer_drive) with its config.toml, and again with velocity_latency = 0, and prints for
both the median NIS/dof of the position and velocity innovations and the lag-1 and lag-4
autocorrelation of their horizontal components (mean of north and east).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from ins_gnss import datafiles, pipeline, plausibility  # noqa: E402
from ins_gnss.config import load_config  # noqa: E402

DEFAULT = REPO / "data" / "real" / "rtklibexplorer_drive" / "gnss.csv"


def autocorrelation(x, lag):
    return float(np.corrcoef(x[:-lag], x[lag:])[0, 1])


def innovation_figures(folder):
    """Run the log with its config and with velocity_latency = 0; print the innovations'
    median NIS/dof and lag-1 / lag-4 autocorrelation (horizontal, mean of north and east)."""
    config = load_config(folder / "config.toml")
    imu, gnss = datafiles.read_imu(folder / "imu.csv"), datafiles.read_gnss(folder / "gnss.csv")
    without = config.with_values({"gnss": {"velocity_latency": 0.0}})
    for label, cfg in ((f"velocity_latency = {config.gnss.velocity_latency:g} s", config),
                       ("velocity_latency = 0", without)):
        log = pipeline.navigate(cfg, imu, gnss, sink=lambda block: None).navigator.updates
        parts = []
        for kind in log.kinds:
            nis = np.median(log.nis_per_dof(kind))
            dz = np.array([log.innovation(k)
                           for k in np.flatnonzero(log.kind_mask(kind)).tolist()])[:, :2]
            lag1, lag4 = (np.mean([autocorrelation(dz[:, j], lag) for j in range(2)])
                          for lag in (1, 4))
            parts.append(f"{kind} median NIS/dof {nis:.2f}, autocorrelation lag 1 / 4 "
                         f"{lag1:.2f} / {lag4:.2f}")
        print(f"{folder.name}, {label}: " + "; ".join(parts))


def main(argv):
    if argv and argv[0] == "--run":
        innovation_figures(Path(argv[1]) if len(argv) > 1 else DEFAULT.parent)
        return
    path = Path(argv[0]) if argv else DEFAULT
    g = datafiles.read_gnss(path)
    found = plausibility.velocity_latency(g)
    if found is None:
        sys.exit(f"{path}: no velocity columns, or fewer than "
                 f"{plausibility.LATENCY_MIN_PAIRS} consecutive fixes at the usual spacing")
    print(f"{path}: {found.pairs} pairs of fixes {found.spacing:.3f} s apart, median velocity "
          f"sigma {np.median(g.sigma_vel[:, :2]):.3f} m/s, position sigma "
          f"{np.median(g.sigma_ned[:, :2]):.3f} m")
    for axis, (latency, error, before, after, lag1_before, lag1_after) in zip("ne", found.per_axis):
        print(f"  {axis}: latency {latency:.3f} ± {error:.3f} s; RMS of the difference "
              f"{before:.3f} m/s, {after:.3f} with it removed; lag-1 autocorrelation "
              f"{lag1_before:.2f} before, {lag1_after:.2f} after")
    print(f"velocity_latency = {found.latency:.3f}   # s, [gnss] (± {found.standard_error:.3f})")


if __name__ == "__main__":
    main(sys.argv[1:])
