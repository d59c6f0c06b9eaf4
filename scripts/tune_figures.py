#!/usr/bin/env python3
"""The figures of README "Tuning a config": `ins-gnss tune` started from [imu] figures 10x
optimistic, against the simulator's true figures, on simulated MEMS logs.

For each profile: simulate (100 Hz IMU, 1 Hz fixes with sigma columns, the "mems" grade),
spoil the config (mistune.spoil "imu_x0.1": every [imu] figure x0.1), then `ins-gnss run` with
the true config, with the spoiled one and with what `ins-gnss tune` makes of the spoiled one,
each scored by `ins-gnss evaluate` against the truth: horizontal RMS (m) and the share of
epochs inside 3 sigma, the smallest over north, east, down and the three velocities.

    python scripts/tune_figures.py [--profile car --profile robot] [--duration 360] [--seed 31]
        [--keep DIR]
"""
from __future__ import annotations

import argparse
import contextlib
import io as _io
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from ins_gnss import cli, evaluate, datafiles, mistune, simulate  # noqa: E402

STATES = ("pos_n", "pos_e", "pos_d", "vel_n", "vel_e", "vel_d")


def _cli(argv):
    """cli.main, its stdout returned; a nonzero status raises."""
    out = _io.StringIO()
    with contextlib.redirect_stdout(out):
        code = cli.main([str(a) for a in argv])
    if code != 0:
        raise SystemExit(f"ins-gnss {' '.join(map(str, argv))}: exit {code}")
    return out.getvalue()


def score(paths, config, name):
    """(horizontal RMS m, smallest 3-sigma share over STATES) of `ins-gnss run -c config`."""
    solution = paths["imu"].parent / f"{name}.csv"
    _cli(["run", paths["imu"], paths["gnss"], "-c", config, "-o", solution, "-q"])
    figures = evaluate.evaluate_files(solution, paths["truth"])
    return figures["horizontal_rms"], min(figures[f"within_3sigma_{s}"] for s in STATES)


def case(profile, duration, seed, folder):
    result = simulate.simulate(profile=profile, duration=duration, imu_rate=100.0, gnss_rate=1.0,
                               imu_errors=simulate.ImuErrorModel.preset("mems"), seed=seed)
    paths = simulate.write_scenario(result, folder)
    true_config = folder / "config_true.toml"
    true_config.write_text(paths["config"].read_text())
    mistune.spoil(paths, "imu_x0.1", datafiles.read_table(paths["truth"]))
    tuned = folder / "tuned.toml"
    started, cpu = time.perf_counter(), time.process_time()
    table = _cli(["tune", paths["imu"], paths["gnss"], "-c", paths["config"], "-o", tuned, "-q"])
    seconds = (time.perf_counter() - started, time.process_time() - cpu)
    rows = {name: score(paths, config, name) for name, config in
            (("true figures", true_config), ("x0.1 figures", paths["config"]),
             ("tuned", tuned))}
    return rows, table, seconds


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", action="append", default=None)
    ap.add_argument("--duration", type=float, default=360.0)
    ap.add_argument("--seed", type=int, default=31)
    ap.add_argument("--keep", metavar="DIR", help="write the cases' files under DIR/PROFILE")
    args = ap.parse_args(argv)
    print(f"| profile ({args.duration:g} s, seed {args.seed}) | config | horizontal RMS (m) | "
          "x true | min 3-sigma share (pos, vel) | tune: wall (CPU) s |")
    print("|---|---|---|---|---|---|")
    for profile in args.profile or ["car", "robot"]:
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(args.keep) / profile if args.keep else Path(tmp)
            folder.mkdir(parents=True, exist_ok=True)
            rows, table, seconds = case(profile, args.duration, args.seed, folder)
        truth_rms = rows["true figures"][0]
        for name, (rms, share) in rows.items():
            print(f"| {profile} | {name} | {rms:.3f} | {rms / truth_rms:.2f} | {share * 100:.1f} % "
                  f"| {f'{seconds[0]:.0f} ({seconds[1]:.0f})' if name == 'tuned' else ''} |")
        print(table, file=sys.stderr)


if __name__ == "__main__":
    main()
