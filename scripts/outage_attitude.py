#!/usr/bin/env python3
"""How fast does the attitude of a free-running INS leave the aided one on a real log?
(docs/validation.md, rtklibexplorer_drive's known limit)

Runs the log once with every fix (the aided solution) and twice with fixes withheld for
`--length` s every 2 x `--spacing` s (the two runs interleave, so windows start every
`--spacing` s). For each window it prints the roll, pitch and yaw of the free-running solution
minus the aided one at the window's end and the free run's own 1-sigma there; then the RMS over
the windows next to the mean sigma. Where the RMS is well above the sigma, the model's gyro
error is too small for how the sensor behaves in that drive. `--window START` also prints, for
the one window of the source's 15 s spacing (fixes withheld in (START, START + 15) s from the
first fix), the pitch divergence second by second and its rate.

    python scripts/outage_attitude.py [--case rtklibexplorer_drive] [--length 10] [--spacing 20]
        [--window 285] [--set SECTION.KEY=VALUE ...]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
for folder in (REPO, REPO / "scripts"):
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))

from figures_common import load, run  # noqa: E402  (same folder)
from ins_gnss import protocols  # noqa: E402

withheld = protocols.withhold          # (gnss, starts, length): the fixes outside the windows

ANGLES = ("roll", "pitch", "yaw")


def wrapped(deg):
    return (deg + 180.0) % 360.0 - 180.0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", default="rtklibexplorer_drive")
    parser.add_argument("--length", type=float, default=10.0)
    parser.add_argument("--spacing", type=float, default=20.0)
    parser.add_argument("--window", type=float, default=None)
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    args = parser.parse_args(argv)
    config, imu, gnss = load(args.case, args.set)
    t0 = gnss.time[0]
    aided = run(config, imu, gnss)
    rows = []
    for offset in (0.0, args.spacing):
        starts = np.arange(t0 + 2 * args.spacing + offset, gnss.time[-1] - args.length - 20.0,
                           2 * args.spacing)
        free = run(config, imu, withheld(gnss, starts, args.length))
        for a in starts:
            k = np.searchsorted(aided["time"], a + args.length - 0.05)
            rows.append((a - t0, [wrapped(free[c][k] - aided[c][k]) for c in ANGLES],
                         [free[c + "_std"][k] for c in ANGLES]))
    rows.sort(key=lambda r: r[0])
    print(f"{args.case}: attitude of the free run minus the aided one after {args.length:g} s "
          f"without fixes (deg), and the free run's 1 sigma")
    for start, d, s in rows:
        print(f"  window from {start:5.0f} s: roll {d[0]:6.2f} pitch {d[1]:6.2f} yaw {d[2]:6.2f}"
              f"   sigma {s[0]:.2f} {s[1]:.2f} {s[2]:.2f}")
    d = np.array([r[1] for r in rows])
    s = np.array([r[2] for r in rows])
    print(f"  RMS over {len(rows)} windows: roll {np.sqrt(np.mean(d[:, 0] ** 2)):.2f} pitch "
          f"{np.sqrt(np.mean(d[:, 1] ** 2)):.2f} yaw {np.sqrt(np.mean(d[:, 2] ** 2)):.2f}; mean "
          f"sigma {s[:, 0].mean():.2f} {s[:, 1].mean():.2f} {s[:, 2].mean():.2f}")
    if args.window is not None:
        a = t0 + args.window
        free = run(config, imu, withheld(gnss, [a], 15.0))
        print(f"window ({args.window:g}, {args.window + 15:g}) s: pitch, free minus aided (deg)")
        seconds = np.arange(0.0, 15.0, 1.0)
        diff = []
        for dt in seconds:
            k = np.searchsorted(aided["time"], a + dt)
            diff.append(wrapped(free["pitch"][k] - aided["pitch"][k]))
            print(f"  {dt:4.0f} s: {diff[-1]:6.2f}")
        rate = np.polyfit(seconds, diff, 1)[0]
        print(f"  rate {rate:.3f} deg/s = {rate * 3600:.0f} deg/h")


if __name__ == "__main__":
    main()
