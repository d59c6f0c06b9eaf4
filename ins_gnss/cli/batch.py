"""`ins-gnss batch`: run and evaluate the cases of a TOML manifest in parallel (batch.run_batch,
which navigates with pipeline.run_files and evaluates with evaluate.evaluate_files)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_subcommand(subparsers) -> argparse.ArgumentParser:
    """Register `batch` on an argparse subparsers object; func=run. Its epilog is the manifest
    and output sections of ins_gnss.batch's docstring (batch.manifest_help)."""
    from .. import batch

    p = subparsers.add_parser(
        "batch", help="run and evaluate the cases of a TOML manifest in parallel",
        description="Navigate and evaluate every case of MANIFEST (real logs or seeded "
                    "simulations), each in its own process; write summary.csv, summary.json "
                    "and junit.xml into OUTDIR. Exit status 1 if any case failed.",
        epilog=batch.manifest_help(), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("manifest", metavar="MANIFEST")
    p.add_argument("-o", "--output", default="batch_out", metavar="OUTDIR",
                   help="output folder (default: batch_out)")
    p.add_argument("-j", "--jobs", type=int, default=None, metavar="N",
                   help="parallel processes (default: the number of CPUs)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a Dask cluster, e.g. tcp://10.0.0.5:8786 (needs distributed)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Run `ins-gnss batch`: 0 when every case passed, 1 otherwise; InputError (exit 2) for a
    bad manifest, or --scheduler without distributed (the extra "dask")."""
    from .. import batch

    if args.scheduler:
        from .extras import require
        require("distributed", "ins-gnss batch --scheduler")
    summary = batch.run_batch(args.manifest, args.output, jobs=args.jobs,
                              scheduler=args.scheduler, quiet=args.quiet)
    sys.stdout.write(batch.format_results(summary["cases"]))
    out = Path(args.output)
    print(f"wrote {out / 'summary.csv'}, {out / 'summary.json'}, {out / 'junit.xml'}")
    c = summary["counts"]
    return 0 if c["failed"] == 0 and c["error"] == 0 else 1
