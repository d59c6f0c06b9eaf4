"""`ins-gnss report`: one self-contained interactive HTML page of a solution (report.py);
needs plotly, the optional extra "report"."""
from __future__ import annotations

import argparse


def add_subcommand(subparsers) -> argparse.ArgumentParser:
    """Register `report` on an argparse subparsers object; func=run."""
    p = subparsers.add_parser(
        "report", help="an interactive HTML report of a solution (needs plotly)",
        description="Write one self-contained HTML page (plotly.js inline; only the map tiles "
                    "come from the network): a summary table, the track on a map coloured by "
                    "the horizontal sigma with GNSS outages, rejected fixes and recoveries, and "
                    "zoomable panels on one time axis (sigmas, errors with +-3 sigma, "
                    "innovations, biases).")
    p.add_argument("solution", metavar="SOLUTION_CSV",
                   help="the solution (the smoothed one when --forward is given)")
    p.add_argument("--truth", metavar="TRUTH_CSV",
                   help="reference trajectory: error panels with +-3 sigma and RMS errors")
    p.add_argument("--gnss", metavar="GNSS_CSV",
                   help="GNSS fixes (a map trace); the outages from its gaps")
    p.add_argument("--quality", metavar="QUALITY_CSV",
                   help="the SOLUTION.gnss.csv that `ins-gnss run` writes beside the solution: "
                        "innovation panels, rejected fixes and recoveries")
    p.add_argument("--forward", metavar="FORWARD_CSV",
                   help="the forward solution of a smoothed run (run --smooth --forward-output)")
    p.add_argument("--outages", metavar="START:END,...",
                   help="GNSS outages, absolute times in s (default: gaps of --gnss, else of "
                        "the fix times of --quality)")
    p.add_argument("--gap-factor", type=float, default=3.0, metavar="X",
                   help="an outage is a GNSS gap longer than X times the median interval")
    p.add_argument("--max-points", type=int, default=4000, metavar="N",
                   help="points per drawn curve (display only; min/max of N/2 buckets kept), "
                        "100-100000 (default 4000)")
    p.add_argument("-o", "--output", required=True, metavar="REPORT_HTML",
                   help="the HTML file to write")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Run `ins-gnss report`; without plotly, InputError naming the extra (exit 2)."""
    from ..outputs import check_output_file
    from .extras import require

    check_output_file(args.output, "-o")             # before anything is read
    plotly = require("plotly", "ins-gnss report")
    from plotly import graph_objects

    from ..errors import InputError
    from .extras import install_hint

    if not hasattr(graph_objects, "Scattermap"):       # plotly 5.24 brought the map traces
        raise InputError(f"ins-gnss report needs plotly 5.24 or later (found "
                         f"{getattr(plotly, '__version__', '?')}): {install_hint('plotly')} "
                         "--upgrade")
    from .. import report

    written = report.write_report(args.solution, args.output, truth_csv=args.truth,
                                  gnss_csv=args.gnss, quality_csv=args.quality,
                                  forward_csv=args.forward, outages=args.outages,
                                  gap_factor=args.gap_factor, max_points=args.max_points)
    print(f"{written.path} ({written.size / 1e6:.1f} MB)")
    return 0
