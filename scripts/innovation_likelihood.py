#!/usr/bin/env python3
"""The log-likelihood of a shipped log's GNSS innovations, for its config or for a sweep of one
config key: a noise figure chosen from the fixes alone.

For a Gaussian filter the innovations dz_k of the fixes, with their predicted covariances
S_k = H_k P_k^- H_k^T + R_k, are independent, and the log-likelihood of the data given the
model is (the prediction-error decomposition; Schweppe 1965, Mehra 1970)

    log L = -1/2 sum_k (dz_k^T S_k^-1 dz_k + log det S_k + m_k log 2 pi).

A noise figure of the model is best supported by the fixes where log L peaks; two nats below
the peak is the approximate 95 % interval of one figure (likelihood ratio, chi-square(1)/2 =
1.92). It is printed per measurement kind (position, velocity), each from its own block of S,
from the update events of the Navigator's epoch log (the P before the update, H, R and dz of
every accepted measurement, as the smoother reads them), with the median NIS/dof beside it. A
kind's sum is the log-likelihood of its own innovations, each conditioned on every measurement
before it; where both kinds share one update (no velocity_latency) it takes each kind's
marginal at that epoch (a composite likelihood: the two sums are then not to be added).

    python scripts/innovation_likelihood.py rtklibexplorer_drive \
        --sweep imu.gyro_arw_per_vibration=0,0.42,0.85,1.5 [--set SECTION.KEY=VALUE ...]

`ins-gnss tune` fits the figures on the same terms (ins_gnss/tune.py, README "Tuning a config").
Only the accepted measurements enter (a gated-out fix has no update event); the logs shipped
with gate_probability = 1 use every fix. The case is a folder of data/real/ or any folder that
holds a config.toml, imu.csv and gnss.csv (e.g. what `ins-gnss simulate -o DIR` writes).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
for folder in (REPO, REPO / "scripts"):
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))

from ins_gnss import datafiles, pipeline  # noqa: E402
from ins_gnss.errors import InputError  # noqa: E402
from ins_gnss.tune import KINDS, InnovationTerms  # noqa: E402
from consistency_table import with_settings  # noqa: E402  (same folder)

DATA = REPO / "data" / "real"


# The epoch-log hook: each update event's NIS, log det S and size per kind, from its own block of
# S = H P^- H^T + R, the rows told apart by H (a GNSS position row is a unit row in the position
# columns, a velocity row in the velocity columns; rows of other aids are left out). It lives in
# the package, where `ins-gnss tune` sums the same terms to fit the figures (ins_gnss/tune.py);
# its kind_figures are the sums printed here (and by `ins-gnss diagnose`).
UpdateTerms = InnovationTerms


def likelihood(folder: Path, settings: list[str]) -> dict:
    """{kind: (fixes, log L (nats), median and mean NIS/dof)} of the run of a log folder (its
    config.toml, imu.csv and gnss.csv) with `settings` ("SECTION.KEY=VALUE"), the figures
    held as given ([gnss] adaptive_noise = false unless a setting says otherwise)."""
    folder = Path(folder)
    config = with_settings(folder / "config.toml", settings)
    if not any(item.startswith("gnss.adaptive_noise") for item in settings):
        # the likelihood of the figures as given: learnt noise scales would absorb the very
        # mis-tuning the sweep is to show (as ins-gnss tune fits them)
        config = config.with_values({"gnss": {"adaptive_noise": False}})
    hook = UpdateTerms()
    pipeline.navigate(config, datafiles.read_imu(folder / "imu.csv"), datafiles.read_gnss(folder / "gnss.csv"),
                      epoch_log=hook)
    return hook.kind_figures()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("case", help="a folder of data/real/ (e.g. rtklibexplorer_drive), or the path "
                    "of any folder with config.toml, imu.csv and gnss.csv")
    ap.add_argument("--sweep", metavar="SECTION.KEY=V1,V2,...",
                    help="run once per value of one key")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="fixed changes to the config, for every run")
    args = ap.parse_args(argv)
    folder = DATA / args.case if (DATA / args.case / "config.toml").exists() else Path(args.case)
    if not all((folder / name).exists() for name in ("config.toml", "imu.csv", "gnss.csv")):
        ap.error(f"{args.case!r}: neither a shipped log of {DATA} nor a folder with config.toml, "
                 "imu.csv and gnss.csv")
    runs = [("shipped config", [])]
    if args.sweep:
        key, _, values = args.sweep.partition("=")
        if not values:
            ap.error("--sweep needs SECTION.KEY=V1,V2,...")
        runs = [(f"{key} = {v}", [f"{key}={v}"]) for v in values.split(",")]
    try:
        results = [(label, likelihood(folder, args.set + extra)) for label, extra in runs]
    except InputError as exc:                  # a bad --set / --sweep key or value, a bad file
        ap.error(str(exc))
    kinds = [k for k, _ in KINDS if k in results[0][1]]
    best = {k: max(r[k][1] for _, r in results) for k in kinds}
    print(f"{args.case}{' with ' + ', '.join(args.set) if args.set else ''}: log-likelihood of "
          "the fixes' innovations (nats; below the best of the sweep), median NIS/dof")
    for label, r in results:
        cells = [f"{k} {r[k][1]:10.1f} ({r[k][1] - best[k]:7.1f}) {r[k][2]:.3f}" for k in kinds]
        print(f"  {label:40s} " + " | ".join(cells))
    print("  fixes: " + ", ".join(f"{k} {results[0][1][k][0]}" for k in kinds))


if __name__ == "__main__":
    main()
