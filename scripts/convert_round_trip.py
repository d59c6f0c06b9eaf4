"""Round-trip figures of `ins-gnss convert` (docs/sources.md).

Simulates a car scenario, writes it as each source format (ins_gnss/source_writers.py: the
rosbags writers, pyubx2 and pynmeagps generation, RTKLIB and i2Nav text), converts each with
`ins-gnss convert --time-base gps-tow`, runs `ins-gnss run` on the result with the scenario's
config, and prints per format the largest horizontal difference from the run on the scenario's
own CSVs and the horizontal RMS against truth. Usage: python scripts/convert_round_trip.py
[--duration S] [--seed N]
"""
import argparse
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pymap3d

from ins_gnss import datafiles, simulate
from ins_gnss import source_writers as W
from ins_gnss.cli import main
from ins_gnss.pipeline import run_files
from ins_gnss.protocols import solution_errors


def horizontal_rms(solution, truth):
    err = solution_errors(solution, truth)
    return float(np.sqrt(np.mean(np.sum(err["pos_ned"][:, :2] ** 2, axis=1))))


def main_(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument("--duration", type=float, default=120.0)
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args(argv)
    root = Path(tempfile.mkdtemp(prefix="convert_round_trip_"))
    try:
        r = simulate.simulate(profile="car", duration=args.duration, imu_rate=100.0,
                              gnss_rate=1.0, seed=args.seed, gnss_time_offset=0.01)
        simulate.write_scenario(r, root / "csv")
        truth = datafiles.read_table(root / "csv" / "truth.csv")
        table = datafiles.read_table(root / "csv" / "gnss.csv")
        datafiles.write_table(root / "csv" / "gnss_position.csv",
                       {k: table[k] for k in ("time", "lat", "lon", "height", "sigma_n",
                                              "sigma_e", "sigma_d")},
                       {"lat": "%.12f", "lon": "%.12f"})
        refs = {}
        for name, gnss in (("velocity", "gnss.csv"), ("position", "gnss_position.csv")):
            run_files(root / "csv" / "imu.csv", root / "csv" / gnss, root / "csv" / "config.toml",
                      root / f"ref_{name}.csv", log=None)
            refs[name] = datafiles.read_table(root / f"ref_{name}.csv")
        (root / "i2nav").mkdir()
        cases = [
            ("ROS 2 bag, sqlite3", [W.write_bag(root / "b2", r)], "velocity", []),
            ("ROS 2 bag, MCAP", [W.write_bag(root / "b3", r, storage="mcap")], "velocity", []),
            ("ROS 1 bag", [W.write_bag(root / "b1.bag", r, ros1=True)], "velocity", []),
            ("UBX NAV-PVT", [W.write_ubx(root / "pvt.ubx", r)], "velocity", []),
            ("RTKLIB .pos", [W.write_pos(root / "sol.pos", r)], "velocity", []),
            ("i2Nav text (no GNSS velocity)", list(W.write_i2nav(root / "i2nav", r))[:2],
             "position", []),
            ("NMEA GGA+GST+RMC", [W.write_nmea(root / "log.nmea", r)], "velocity", []),
            ("NMEA, position only", [root / "log.nmea"], "velocity", ["--no-nmea-velocity"]),
        ]
        ref_rms = {k: horizontal_rms(v, truth) for k, v in refs.items()}
        print(f"CSV run: horizontal RMS {ref_rms['velocity']:.4f} m (with GNSS velocity), "
              f"{ref_rms['position']:.4f} m (position only)")
        print("| source | max horizontal difference from the CSV run | horizontal RMS | vs CSV run |")
        print("|---|---|---|---|")
        for k, (name, sources, ref, extra) in enumerate(cases):
            out = root / f"out{k}"
            code = main(["convert", *map(str, sources), "-o", str(out), "--time-base",
                         "gps-tow", "-q", *extra])
            assert code == 0, name
            imu = out / "imu.csv" if (out / "imu.csv").exists() else root / "csv" / "imu.csv"
            run_files(imu, out / "gnss.csv", root / "csv" / "config.toml", out / "sol.csv", log=None)
            sol = datafiles.read_table(out / "sol.csv")
            n, e, _ = pymap3d.geodetic2ned(sol["lat"], sol["lon"], sol["height"],
                                           refs[ref]["lat"], refs[ref]["lon"], refs[ref]["height"])
            rms = horizontal_rms(sol, truth)
            print(f"| {name} | {np.max(np.hypot(n, e)) * 100:.3f} cm | {rms:.4f} m | "
                  f"{(rms / ref_rms[ref] - 1) * 100:+.2f} % |")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main_()
