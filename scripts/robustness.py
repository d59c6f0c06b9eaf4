#!/usr/bin/env python3
"""Mis-tuned and gappy runs, as a user's own logs are: does the filter keep the track?

Each case is a simulated scenario (`ins-gnss simulate` files in a temporary folder) run through
`ins-gnss run`'s own path (pipeline.run_files) twice: once with the simulator's figures (the
right ones) and once spoiled the way users' files are spoiled:

    imu_x0.1 / imu_x10    every [imu] noise and bias figure of the config times 0.1 / 10
    sigma_x0.2 / sigma_x5 the receiver's sigma columns of gnss.csv times 0.2 / 5
    gap_1 / gap_10 / gap_60   IMU rows missing for 1, 10 or 60 s while the vehicle turns
                          (fixes go on)

Printed per case: how the run ended (exit 0, or 2 with the refusal), the horizontal RMS after
the first 60 s (m), the worst horizontal error after 60 s outside the IMU gap and 10 s after it
(m; the issue's divergence bound is 3 m), the share of fixes the gate rejected, and the ratio of
the spoiled run's RMS to the right run's (target <= 1.5).

    python scripts/robustness.py                      # every case
    python scripts/robustness.py --case car --spoil gap_10
    python scripts/robustness.py --rtklib             # the rtklib drive with the source's own
                                                      # figures (config_datasheet.toml)
"""
from __future__ import annotations

import argparse
import contextlib
import io as _io
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from ins_gnss import evaluate, datafiles, pipeline, simulate  # noqa: E402
from ins_gnss.mistune import spoil  # noqa: E402
from ins_gnss.errors import InputError  # noqa: E402

CASES = {
    "car": dict(profile="car", duration=420.0, imu_rate=100.0, gnss_rate=1.0, imu="mems", seed=31),
    "aircraft": dict(profile="aircraft", duration=420.0, imu_rate=100.0, gnss_rate=5.0,
                     imu="tactical", seed=32),
    "robot": dict(profile="robot", duration=420.0, imu_rate=100.0, gnss_rate=1.0, imu="consumer",
                  seed=33, gnss_sigma_h=0.5, gnss_sigma_v=1.0, gnss_sigma_vel=0.05),
}
SPOILS = ("imu_x0.1", "imu_x10", "sigma_x0.2", "sigma_x5", "gap_1", "gap_10", "gap_60")
SKIP = 60.0                  # s: convergence left out of every figure
AFTER_GAP = 10.0             # s after a gap left out of the worst error
DIVERGED = 3.0               # m: horizontal error that counts as a lost track


def score(solution_csv, truth, gap=None):
    sol = datafiles.read_table(solution_csv)
    sol, _ = evaluate.select_epochs(sol, SKIP)
    al = evaluate.align(sol, truth)
    h = al.mag["horizontal"]
    keep = np.ones(h.size, bool)
    if gap is not None:
        keep &= ~((al.time >= gap[0]) & (al.time <= gap[1] + AFTER_GAP))
    return float(np.sqrt(np.mean(h[keep] ** 2))), float(h[keep].max())


def run_case(case, spoiled, workdir):
    kwargs = dict(CASES[case])
    errors = simulate.ImuErrorModel.preset(kwargs.pop("imu"))
    result = simulate.simulate(imu_errors=errors, **kwargs)
    out = {}
    for name in (None, spoiled):
        with tempfile.TemporaryDirectory(dir=workdir) as tmp:
            paths = simulate.write_scenario(result, tmp)
            truth = datafiles.read_table(paths["truth"])
            gap = spoil(paths, name, truth) if name else None
            solution = Path(tmp) / "solution.csv"
            log = _io.StringIO()
            try:
                with contextlib.redirect_stderr(log):
                    summary = pipeline.run_files(paths["imu"], paths["gnss"], paths["config"],
                                                 solution, log=None, warn=log)
            except InputError as error:
                out[name] = dict(exit=2, message=str(error)[:160])
                continue
            rms, worst = score(solution, truth, gap)
            n_fix = summary.fixes_used + summary.fixes_rejected
            out[name] = dict(exit=0, rms=rms, worst=worst,
                             rejected=summary.fixes_rejected / max(n_fix, 1),
                             describe=summary.describe())
    return out[None], out[spoiled]


def line(case, spoiled, right, bad):
    if bad["exit"] != 0:
        return f"{case:<9}{spoiled:<11} exit 2: {bad['message']}"
    ratio = bad["rms"] / right["rms"] if right.get("exit") == 0 else math.nan
    flag = "over 3 m" if bad["worst"] > DIVERGED else "ok"
    return (f"{case:<9}{spoiled:<11} exit 0  rms {bad['rms']:8.3f} m  worst {bad['worst']:9.2f} m"
            f"  rejected {100 * bad['rejected']:5.1f} %  right {right.get('rms', math.nan):6.3f} m"
            f"  ratio {ratio:6.2f}  {flag}")


def rtklib():
    """The rtklib drive with config_datasheet.toml: horizontal RMS against the RTK reference
    with every fix, and inside the source's 15 s outages (gnss_outages.csv)."""
    folder = REPO / "data" / "real" / "rtklibexplorer_drive"
    reference = datafiles.read_table(folder / "reference.csv")
    runs = (("gnss.csv", "", False), ("gnss_outages.csv", "", False),
            ("gnss_outages.csv", "\n[vehicle]\nnon_holonomic = true\n", False),
            ("gnss_outages.csv", "", True))
    for name, extra, smooth in runs:
        with tempfile.TemporaryDirectory() as tmp:
            solution = Path(tmp) / "solution.csv"
            config = Path(tmp) / "config.toml"
            config.write_text((folder / "config_datasheet.toml").read_text() + extra)
            label = ("" if not extra else ", non_holonomic") + (", smoothed" if smooth else "")
            try:
                summary = pipeline.run_files(folder / "imu.csv", folder / name, config,
                                             solution, log=None, warn=_io.StringIO(),
                                             smooth=smooth)
            except InputError as error:
                print(f"rtklib {name}: exit 2: {error}")
                continue
            sol = datafiles.read_table(solution)
            al = evaluate.align(sol, reference)
            h = al.mag["horizontal"]
            if name == "gnss.csv":
                print(f"rtklib datasheet, every fix: horizontal RMS {np.sqrt(np.mean(h ** 2)):.3f} m,"
                      f" {summary.fixes_rejected} of {summary.fixes_used + summary.fixes_rejected}"
                      f" fixes rejected")
            else:
                g = datafiles.read_gnss(folder / name).time
                gaps = np.flatnonzero(np.diff(g) > 5.0)
                inside = np.any([(al.time > g[k]) & (al.time < g[k + 1]) for k in gaps], axis=0)
                print(f"rtklib datasheet{label}, the source's {gaps.size} outages: horizontal RMS "
                      f"inside them {np.sqrt(np.mean(h[inside] ** 2)):.2f} m, worst "
                      f"{h[inside].max():.1f} m")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--case", action="append", choices=list(CASES))
    p.add_argument("--spoil", action="append", choices=list(SPOILS))
    p.add_argument("-v", "--verbose", action="store_true", help="print each run's summary")
    p.add_argument("--rtklib", action="store_true",
                   help="only the rtklib drive with the source's datasheet figures")
    args = p.parse_args(argv)
    if args.rtklib:
        rtklib()
        return 0
    for case in args.case or CASES:
        for spoiled in args.spoil or SPOILS:
            if spoiled.startswith("gap") and case != "car" and not args.spoil:
                continue
            right, bad = run_case(case, spoiled, None)
            print(line(case, spoiled, right, bad), flush=True)
            if args.verbose and bad["exit"] == 0:
                print("    " + bad["describe"], flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
