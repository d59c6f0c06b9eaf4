#!/usr/bin/env python3
"""Is the IMU's clock off against the fixes'? (docs/validation.md, rtklibexplorer_drive's known limit)

Runs a log with its config.toml and `[imu] time_offset` set to each of the offsets given (s,
added to the IMU time stamps: IMU time + offset = GNSS time), and prints the mean and median
NIS/dof of the position and velocity innovations of every fix. A clock offset the config lacks
shows as innovations that shrink when the right offset is set.

    python scripts/imu_time_offset.py [LOG_DIR] [--offsets -0.12,-0.09,-0.064,-0.04,0,0.03]
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from ins_gnss import datafiles, pipeline  # noqa: E402
from ins_gnss.config import load_config  # noqa: E402

DEFAULT = REPO / "data" / "real" / "rtklibexplorer_drive"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log", nargs="?", type=Path, default=DEFAULT)
    parser.add_argument("--offsets", default="-0.12,-0.09,-0.064,-0.04,0,0.03")
    args = parser.parse_args(argv)
    config = load_config(args.log / "config.toml")
    imu, gnss = datafiles.read_imu(args.log / "imu.csv"), datafiles.read_gnss(args.log / "gnss.csv")
    print(f"{args.log.name}: NIS/dof of every fix's innovations, mean / median, for each "
          f"[imu] time_offset")
    for offset in (float(v) for v in args.offsets.split(",")):
        cfg = replace(config, imu_time_offset=offset)
        log = pipeline.navigate(cfg, imu, gnss, sink=lambda block: None).navigator.updates
        parts = []
        for kind in log.kinds:
            nis = log.nis_per_dof(kind)
            parts.append(f"{kind} {np.mean(nis):.2f} / {np.median(nis):.2f}")
        print(f"  time_offset {offset:+.3f} s: " + ", ".join(parts))


if __name__ == "__main__":
    main()
