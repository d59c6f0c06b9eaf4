#!/usr/bin/env python3
"""Every withheld-fix protocol docs/validation.md quotes for rtklibexplorer_drive, for the shipped
config or one changed by --set: the horizontal and down RMS with every fix, then for each
protocol the largest horizontal error in each window (median, mean, RMS and worst, m) and the share
of the withheld epochs whose north and east errors are inside 3 sigma.

    python scripts/rtklib_protocols.py [--set SECTION.KEY=VALUE ...]

Protocols: the source's own 11 outages of 15 s (gnss_outages.csv: from 40 s after 243258.5,
every 45 s), 15 s every 45 s from 60 s after the first fix (the consistency table's), 10 s and
30 s every 60 s from 60 s (the "Accuracy" table's).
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

from ins_gnss import evaluate, datafiles, protocols  # noqa: E402
from ins_gnss.errors import InputError  # noqa: E402
from consistency_table import with_settings  # noqa: E402  (same folder)

DATA = REPO / "data" / "real"
RTKLIB = DATA / "rtklibexplorer_drive"


def protocols():
    """(label, withheld_drift arguments) of each protocol."""
    return (("the source's 11 outages of 15 s", dict(length=15.0, starts=protocols.RTKLIB_SOURCE_OUTAGES)),
            ("15 s every 45 s from 60 s", dict(length=15.0, period=45.0)),
            ("10 s every 60 s", dict(length=10.0)),
            ("30 s every 60 s", dict(length=30.0)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    args = ap.parse_args(argv)
    try:
        config = with_settings(DATA / "rtklibexplorer_drive" / "config.toml", args.set)
    except InputError as exc:                  # a bad --set key or value
        ap.error(str(exc))
    sol, _ = protocols.solve(RTKLIB, config=config)
    fig = evaluate.evaluate(sol, datafiles.read_table(DATA / "rtklibexplorer_drive" / "reference.csv"))
    print(f"rtklibexplorer_drive{' with ' + ', '.join(args.set) if args.set else ''}: every fix: "
          f"horizontal RMS {fig['horizontal_rms']:.3f} m, down {fig['pos_d_rms']:.3f} m")
    print(f"  {'fixes withheld':34s} {'median':>7s} {'mean':>7s} {'RMS':>7s} {'worst':>7s}   "
          "inside 3 sigma")
    for label, kwargs in protocols():
        drift, covered = protocols.withheld_drift(RTKLIB, config=config, **kwargs)
        drift = np.array(drift)
        print(f"  {label:34s} {np.median(drift):7.2f} {drift.mean():7.2f} "
              f"{np.sqrt(np.mean(drift ** 2)):7.2f} "
              f"{drift.max():7.1f}   {100 * covered:.0f} %")


if __name__ == "__main__":
    main()
