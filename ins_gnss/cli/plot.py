"""`ins-gnss plot`: PNG figures of a solution (plot.plot_files); needs matplotlib, the optional
extra "plot"."""
from __future__ import annotations

import argparse


def add_subcommand(subparsers) -> argparse.ArgumentParser:
    """Register `plot` on an argparse subparsers object; func=run."""
    p = subparsers.add_parser(
        "plot", help="PNG figures of a solution (needs matplotlib)",
        description="Write track.png, position/velocity/attitude_error.png, biases.png and "
                    "innovations.png (those the inputs allow) into OUTDIR.")
    p.add_argument("solution", metavar="SOLUTION_CSV")
    p.add_argument("--truth", metavar="TRUTH_CSV", help="reference trajectory for the errors")
    p.add_argument("--gnss", metavar="GNSS_CSV", help="GNSS fixes to draw; outages from its gaps")
    p.add_argument("--quality", metavar="QUALITY_CSV",
                   help="per-fix GNSS quality file: the SOLUTION.gnss.csv that `ins-gnss run` "
                        "writes beside the solution (time,accepted,nis,dof,innov_n,innov_e,"
                        "innov_d, ...); draws innovations.png")
    p.add_argument("-c", "--config", metavar="CONFIG",
                   help="the run's TOML config, for the gate drawn in innovations.png "
                        "([gnss] gate_probability; default 0.9999)")
    p.add_argument("--outages", metavar="START:END,...",
                   help="GNSS outages, absolute times in s (default: gaps of --gnss)")
    p.add_argument("--gap-factor", type=float, default=3.0, metavar="X",
                   help="an outage is a GNSS gap longer than X times the median interval")
    p.add_argument("--forward", metavar="FORWARD_CSV",
                   help="the forward solution of a smoothed run (run --smooth --forward-output): "
                        "drawn against SOLUTION_CSV, errors and +-3 sigma of both")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="folder for the PNGs")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Run `ins-gnss plot`; without matplotlib, InputError naming the extra (exit 2)."""
    from ..outputs import check_output_folder
    from ..progress import Bar
    from .extras import require

    require("matplotlib", "ins-gnss plot")
    from .. import plot

    check_output_folder(args.output, "-o")           # before the solution is read
    gate = plot.DEFAULT_GATE_PROBABILITY
    if args.config is not None:
        from ..config import load_config
        gate = load_config(args.config).gnss.gate_probability
    with Bar("plotting", unit=" steps", quiet=args.quiet) as bar:
        written = plot.plot_files(args.solution, args.output, truth_csv=args.truth,
                                  gnss_csv=args.gnss, quality_csv=args.quality,
                                  outages=args.outages, gap_factor=args.gap_factor,
                                  gate_probability=gate, progress=bar, forward_csv=args.forward)
    for path in written:
        print(path)
    return 0
