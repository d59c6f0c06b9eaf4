#!/usr/bin/env python3
"""Time of `ins-gnss report` on a synthetic 1-hour 200 Hz solution (720,000 rows).

Writes into a temporary folder a solution with every column of docs/formats.md (a car on a
figure-of-eight, errors a slow random walk, sigmas that grow inside 60-s GNSS outages every 10
min, bias estimates with their sigmas), a truth at the same 200 Hz, a 1 Hz GNSS file with the
outages and a NAME.gnss.csv with 2 % of its fixes rejected, then runs
`ins-gnss report SOLUTION --truth --gnss --quality -o report.html` in a fresh process and
prints its wall time, peak resident memory and the page's size. No assertions: it prints the
figures (docs/performance.md and README quote them).

    python scripts/benchmarks/report.py [--hours 1] [--rate 200] [--forward] [--keep DIR]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pymap3d

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from ins_gnss import datafiles  # noqa: E402

LAT0, LON0, H0 = 35.0, 139.0, 40.0
FMT = {"time": "%.6f", "lat": "%.10f", "lon": "%.10f", "height": "%.4f"}


def track(t):
    """A figure of eight of 1 km x 0.5 km driven in 120 s per loop: NED position (m), velocity
    (m/s) and yaw (deg)."""
    w = 2 * np.pi / 120.0
    n, e = 500.0 * np.sin(w * t), 250.0 * np.sin(2 * w * t)
    vn, ve = 500.0 * w * np.cos(w * t), 500.0 * w * np.cos(2 * w * t)
    return n, e, vn, ve, np.degrees(np.arctan2(ve, vn)) % 360.0


def make_files(folder: Path, hours: float, rate: float, forward: bool) -> dict:
    rng = np.random.default_rng(7)
    t0 = 345600.0
    t = t0 + np.arange(int(hours * 3600 * rate)) / rate
    rel = t - t0
    n, e, vn, ve, yaw = track(rel)
    lat, lon, h = pymap3d.ned2geodetic(n, e, 0.0 * n, LAT0, LON0, H0)
    size = t.size
    truth = {"time": t, "lat": lat, "lon": lon, "height": h, "vel_n": vn, "vel_e": ve,
             "vel_d": np.zeros(size), "roll": np.zeros(size), "pitch": np.zeros(size),
             "yaw": yaw}
    outage = (rel % 600.0 >= 300.0) & (rel % 600.0 < 360.0)
    grow = np.where(outage, (rel % 600.0 - 300.0), 0.0)
    sigma_h = 0.3 + 0.02 * grow ** 1.5

    def walk(scale):
        steps = rng.normal(0.0, scale, size // 200 + 2)
        return np.interp(np.arange(size) / 200.0, np.arange(steps.size), np.cumsum(steps) * 0.05)

    dn, de, dd = walk(0.2) + 0.3 * grow * outage / 60, walk(0.2), walk(0.3)
    slat, slon, sh = pymap3d.ned2geodetic(n + dn, e + de, dd, LAT0, LON0, H0)
    sol = {"time": t, "lat": slat, "lon": slon, "height": sh, "vel_n": vn + walk(0.01),
           "vel_e": ve + walk(0.01), "vel_d": walk(0.01), "roll": walk(0.01),
           "pitch": walk(0.01), "yaw": (yaw + walk(0.05)) % 360.0,
           "pos_std_n": sigma_h / np.sqrt(2), "pos_std_e": sigma_h / np.sqrt(2),
           "pos_std_d": 0.6 + 0.02 * grow, "vel_std_n": 0.05 + 0.004 * grow,
           "vel_std_e": 0.05 + 0.004 * grow, "vel_std_d": np.full(size, 0.05),
           "roll_std": np.full(size, 0.05), "pitch_std": np.full(size, 0.05),
           "yaw_std": 0.2 + 0.002 * grow}
    for k, a in enumerate("xyz"):
        sol[f"gyro_bias_{a}"] = 1e-5 * (k + 1) * (1 - np.exp(-rel / 300.0))
        sol[f"accel_bias_{a}"] = 2e-3 * (k - 1) * (1 - np.exp(-rel / 300.0))
        sol[f"gyro_bias_std_{a}"] = 5e-5 * np.exp(-rel / 600.0) + 2e-6
        sol[f"accel_bias_std_{a}"] = 3e-2 * np.exp(-rel / 600.0) + 1e-3
    sol["quality"] = (sigma_h > 50.0).astype(float)
    fix = (np.arange(size) % int(rate) == 0) & ~outage
    gnss = {k: truth[k][fix] for k in ("time", "lat", "lon", "height")}
    nfix = int(fix.sum())
    accepted = (rng.random(nfix) > 0.02).astype(float)
    quality = {"time": gnss["time"], "row": np.arange(nfix) + 2.0, "accepted": accepted,
               "recovery": np.zeros(nfix), "nis": rng.chisquare(6, nfix) * (2 - accepted) ** 4,
               "dof": np.full(nfix, 6.0), "noise_scale": np.ones(nfix)}
    for a in ("n", "e", "d", "vn", "ve", "vd"):
        quality[f"innov_{a}"] = rng.normal(0.0, 0.1 if a.startswith("v") else 0.8, nfix)
    paths = {"solution": folder / "solution.csv", "truth": folder / "truth.csv",
             "gnss": folder / "gnss.csv", "quality": folder / "solution.gnss.csv"}
    datafiles.write_table(paths["solution"], sol, FMT)
    datafiles.write_table(paths["truth"], truth, FMT)
    datafiles.write_table(paths["gnss"], gnss, FMT)
    datafiles.write_table(paths["quality"], quality, FMT)
    if forward:
        paths["forward"] = folder / "forward.csv"
        datafiles.write_table(paths["forward"], sol, FMT)
    return paths


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=1.0)
    parser.add_argument("--rate", type=float, default=200.0, help="solution rate, Hz")
    parser.add_argument("--forward", action="store_true",
                        help="also give a forward solution (a copy) with --forward")
    parser.add_argument("--keep", metavar="DIR", help="write the files into DIR and keep them")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="ins-gnss-report-") as tmp:
        folder = Path(args.keep or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        started = time.perf_counter()
        paths = make_files(folder, args.hours, args.rate, args.forward)
        print(f"inputs written in {time.perf_counter() - started:.1f} s "
              f"({os.path.getsize(paths['solution']) / 1e6:.0f} MB solution)")
        out = folder / "report.html"
        argv = [sys.executable, "-m", "ins_gnss", "report", str(paths["solution"]), "--truth",
                str(paths["truth"]), "--gnss", str(paths["gnss"]), "--quality",
                str(paths["quality"]), "-o", str(out)]
        if args.forward:
            argv += ["--forward", str(paths["forward"])]
        started = time.perf_counter()
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        err = proc.stderr.read().decode(errors="replace")
        _, status, usage = os.wait4(proc.pid, 0)
        seconds = time.perf_counter() - started
        if os.waitstatus_to_exitcode(status) != 0:
            print(f"ins-gnss report failed: {err.strip()}", file=sys.stderr)
            return 1
        rows = int(args.hours * 3600 * args.rate)
        print(f"ins-gnss report: {rows:,} solution rows in {seconds:.1f} s, peak RSS "
              f"{usage.ru_maxrss / 1024:.0f} MB, report.html {out.stat().st_size / 1e6:.1f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
