#!/usr/bin/env python3
"""Is the IMU's clock off against the fixes'? (docs/validation.md, rtklibexplorer_drive's known limit)

Runs a log with its config.toml and `[imu] time_offset` set to each of the offsets given (s,
added to the IMU time stamps: IMU time + offset = GNSS time), the figures as given and every
fix used, and prints the mean and median NIS/dof of the position and velocity innovations of
every fix; then the offset where the log-likelihood of the innovations peaks, refined by
parabolas, with its 1.92-nat interval. A clock offset the config lacks shows as innovations
that shrink when the right offset is set. The runs and the peak are those of `ins-gnss
diagnose` (ins_gnss/diagnose_offset.py), which does this for any log:

    python scripts/imu_time_offset.py [LOG_DIR] [--offsets -0.12,-0.09,-0.064,-0.04,0,0.03]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from ins_gnss import datafiles, diagnose_offset, tune  # noqa: E402

if sys.version_info >= (3, 11):
    import tomllib
else:                                            # pragma: no cover - Python 3.10
    import tomli as tomllib

DEFAULT = REPO / "data" / "real" / "rtklibexplorer_drive"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log", nargs="?", type=Path, default=DEFAULT)
    parser.add_argument("--offsets", default="-0.12,-0.09,-0.064,-0.04,0,0.03")
    args = parser.parse_args(argv)
    document = tomllib.loads((args.log / "config.toml").read_text())
    imu, gnss = datafiles.read_imu(args.log / "imu.csv"), datafiles.read_gnss(args.log / "gnss.csv")
    offsets = [float(v) for v in args.offsets.split(",")]
    fit = tune.Fit(document, imu, gnss, ["time_offset"], str(args.log / "config.toml"),
                   by_kind=True)
    print(f"{args.log.name}: NIS/dof of every fix's innovations, mean / median, for each "
          f"[imu] time_offset")
    for offset in offsets:
        kinds = fit.kinds(dict(fit.values, time_offset=offset))
        print(f"  time_offset {offset:+.3f} s: " + ", ".join(
            f"{kind} {mean:.2f} / {median:.2f}" for kind, (_, _, median, mean) in kinds.items()))
    if len(set(offsets)) >= 3:
        sweep = diagnose_offset.sweep_offsets(fit, fit.values["time_offset"], offsets)
        print("  " + diagnose_offset.time_offset_check(sweep, len(fit.reference)).lines[-1])


if __name__ == "__main__":
    main()
