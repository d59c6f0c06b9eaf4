#!/usr/bin/env python3
"""Time of `ins-gnss export` per format on a synthetic 1 h 200 Hz solution (720,000 rows).

The solution (every column `ins-gnss run` writes, at its CSV precision: a 1 km circle at
15 m/s from GPS second of week 345600) and a 10 Hz GNSS file with UBX quality columns
(fix_type, num_sv) are written to a temporary folder, removed at the end; nothing is kept.
Each format is exported by a fresh `ins-gnss export` process (wall time, best of --repeat,
import and reading included), with and without `--gnss`. No assertions: it prints the figures.

    python scripts/benchmarks/export.py [--hours 1] [--rate 200] [--repeat 1] [--json]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from ins_gnss import datafiles  # noqa: E402
from ins_gnss.pipeline import OTHER_FORMAT, SOLUTION_FORMATS  # noqa: E402

FORMATS = ("kml", "gpx", "geojson")
T0 = 345600.0                    # s, GPS seconds of week (Tuesday 00:00 GPS time)


def solution_columns(rows: int, rate: float) -> dict:
    """Every column of a solution file: a circle of 1 km radius at 15 m/s, slow sigma growth."""
    t = T0 + np.arange(rows) / rate
    phase = (t - T0) * 15.0 / 1000.0
    lat0, lon0 = 35.0, 139.0
    north, east = 1000.0 * np.sin(phase), 1000.0 * (1.0 - np.cos(phase))
    cols = {"time": t, "lat": lat0 + np.degrees(north / 6378137.0),
            "lon": lon0 + np.degrees(east / (6378137.0 * np.cos(np.radians(lat0)))),
            "height": 40.0 + np.sin(phase / 7.0)}
    for k, name in enumerate(("vel_n", "vel_e", "vel_d", "roll", "pitch", "yaw")):
        cols[name] = np.cos(phase + k)
    cols["yaw"] = np.mod(np.degrees(phase) + 90.0, 360.0)
    for name in ("pos_std_n", "pos_std_e", "pos_std_d"):
        cols[name] = 0.5 + 0.2 * np.abs(np.sin(phase / 3.0))
    for name in ("vel_std_n", "vel_std_e", "vel_std_d", "roll_std", "pitch_std", "yaw_std"):
        cols[name] = np.full(rows, 0.05)
    for sensor in ("gyro_bias", "accel_bias", "gyro_bias_std", "accel_bias_std"):
        for a in "xyz":
            cols[f"{sensor}_{a}"] = np.full(rows, 1e-5)
    cols["quality"] = (np.hypot(cols["pos_std_n"], cols["pos_std_e"]) > 0.95).astype(float)
    return cols


def write_inputs(folder: Path, hours: float, rate: float) -> tuple[Path, Path, int]:
    rows = int(round(hours * 3600 * rate))
    sol = solution_columns(rows, rate)
    solution = folder / "solution.csv"
    fmt = {n: SOLUTION_FORMATS.get(n, OTHER_FORMAT) for n in sol}
    datafiles.write_table(solution, sol, fmt)
    step = max(1, int(round(rate / 10.0)))
    gnss = {k: sol[k][::step] for k in ("time", "lat", "lon", "height")}
    gnss["fix_type"] = np.full(gnss["time"].size, 3.0)
    gnss["num_sv"] = 8.0 + (np.arange(gnss["time"].size) // 600) % 5
    gnss_path = folder / "gnss.csv"
    datafiles.write_table(gnss_path, gnss, {"time": "%.6f", "lat": "%.10f", "lon": "%.10f"})
    return solution, gnss_path, rows


def time_export(solution: Path, out: Path, extra=(), repeat=1) -> float:
    best = float("inf")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    for _ in range(repeat):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "ins_gnss", "export", str(solution), "-o",
                        str(out), "--gps-week", "2400", "-q", *extra], check=True, env=env)
        best = min(best, time.perf_counter() - start)
    return best


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=1.0)
    parser.add_argument("--rate", type=float, default=200.0, help="solution rate, Hz")
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    figures = {}
    with tempfile.TemporaryDirectory(prefix="ins-gnss-export-bench.") as tmp:
        folder = Path(tmp)
        solution, gnss, rows = write_inputs(folder, args.hours, args.rate)
        figures["rows"] = rows
        figures["solution_mb"] = round(solution.stat().st_size / 1e6, 1)
        for kind in FORMATS:
            out = folder / f"track.{kind}"
            figures[f"{kind}_s"] = round(time_export(solution, out, repeat=args.repeat), 2)
            figures[f"{kind}_mb"] = round(out.stat().st_size / 1e6, 1)
            figures[f"{kind}_gnss_s"] = round(time_export(solution, out, ("--gnss", str(gnss)),
                                                          args.repeat), 2)
    if args.json:
        print(json.dumps(figures))
        return 0
    print(f"solution: {rows:,} rows ({args.hours:g} h at {args.rate:g} Hz), "
          f"{figures['solution_mb']} MB CSV")
    for kind in FORMATS:
        print(f"{kind:8s} {figures[f'{kind}_s']:6.2f} s   with --gnss "
              f"{figures[f'{kind}_gnss_s']:6.2f} s   {figures[f'{kind}_mb']:7.1f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
