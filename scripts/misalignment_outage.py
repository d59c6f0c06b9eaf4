#!/usr/bin/env python3
"""How the misalignment model changes the outage drift: seeded 20-minute MEMS car drives
(1000 ppm scale factors, 1 mrad misalignment per entry, 50 % of the GNSS variance Gauss-Markov
with 60 s, GNSS withheld 900-960 s), each run with the true figures in the config and the
misalignment states estimated (the default), as Schmidt-consider states
(`estimate_misalignment = false`), or left out of the filter (`*_misalignment_std = 0`).

    python scripts/misalignment_outage.py [--seeds 12] [--first-seed 31] [--jobs 2]

Prints, per model, the mean over the seeds of the largest horizontal error in the outage, of the
horizontal RMS over the whole run, and the share of position epochs inside 3 sigma.
"""
from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
for path in (REPO, REPO / "scripts"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

import consistency_table as ct  # noqa: E402
from ins_gnss import evaluate  # noqa: E402

CASE = "car_mems_20min_outage"


MODELS = {
    "estimated": lambda c: c,
    "consider": lambda c: c.with_values({"imu": {"estimate_misalignment": False}}),
    "left out": lambda c: c.with_values({"imu": {"accel_misalignment_std": 0.0,
                                                 "gyro_misalignment_std": 0.0}}),
}


def one_seed(seed):
    (start, length), = ct.CASES[CASE][0]["outages"]
    config, imu, gnss, truth = ct.simulated_inputs(CASE, seed=seed)
    out = {}
    for name, configure in MODELS.items():
        solution = ct.run(configure(config), imu, gnss)
        al = evaluate.align(solution, truth)
        t = al.time - al.time[0]
        h = al.mag["horizontal"]
        outage = (t >= start) & (t <= start + length + 1.0)
        figures = ct.score(solution, truth)
        out[name] = (float(h[outage].max()), figures["horizontal_rms"], figures["in3s_pos"])
    return seed, out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=12)
    p.add_argument("--first-seed", type=int, default=31)
    p.add_argument("--jobs", type=int, default=2)
    args = p.parse_args(argv)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    with ProcessPoolExecutor(args.jobs) as pool:
        results = dict(pool.map(one_seed, seeds))
    for seed in seeds:
        print(f"seed {seed}: " + ", ".join(f"{name} {fig[0]:.1f} m" for name, fig
                                          in results[seed].items()), file=sys.stderr)
    print(f"{len(results)} seeds of {CASE}")
    print(f"{'model':<10}{'outage max (m)':>16}{'worse than estimated':>22}"
          f"{'horizontal RMS (m)':>20}{'in3s pos':>10}")
    for name in MODELS:
        fig = np.array([results[s][name] for s in seeds])
        worse = sum(results[s][name][0] > results[s]["estimated"][0] for s in seeds)
        print(f"{name:<10}{fig[:, 0].mean():>16.2f}{worse:>17d} of {len(fig)}"
              f"{fig[:, 1].mean():>20.3f}{fig[:, 2].mean():>10.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
