"""`ins-gnss export`: a solution's track as KML, GPX or GeoJSON (export.export_file); each
format's library (simplekml, gpxpy, geojson) is the optional extra "export"."""
from __future__ import annotations

import argparse
import sys


def add_subcommand(subparsers) -> argparse.ArgumentParser:
    """Register `export` on an argparse subparsers object; func=run."""
    p = subparsers.add_parser(
        "export", help="a solution's track as KML, GPX or GeoJSON (needs the export extra)",
        description="Write the track of SOLUTION_CSV (CSV or Parquet) to TRACK.kml, .gpx or "
                    ".geojson (the format from the suffix): per point the UTC time, the "
                    "position with the ellipsoidal height, the horizontal 1-sigma, the "
                    "solution's quality flag and, with --gnss, the nearest fix's quality "
                    "columns.")
    p.add_argument("solution", metavar="SOLUTION_CSV")
    p.add_argument("-o", "--output", required=True, metavar="TRACK",
                   help="the file to write: .kml, .gpx or .geojson")
    p.add_argument("--time-base", choices=("gps-tow", "gps", "unix"), default="gps-tow",
                   help="the solution's time base, as `convert --time-base` writes it: gps-tow "
                        "(GPS seconds of week, the default; needs --gps-week), gps (GPS "
                        "seconds since 1980-01-06) or unix (UTC seconds since 1970)")
    p.add_argument("--gps-week", "--week", type=int, default=None, metavar="N", dest="gps_week",
                   help="GPS week of the first epoch (--time-base gps-tow)")
    p.add_argument("--leap-seconds", type=int, default=None, metavar="N",
                   help="GPS - UTC in s instead of the built-in table (18 since 2017)")
    p.add_argument("--gnss", metavar="GNSS_CSV",
                   help="GNSS fixes on the same time base: the nearest fix's quality columns "
                        "(q, ns, fix_type, num_sv, quality, status: those it has) per point")
    p.add_argument("--every", type=float, default=None, metavar="S",
                   help="keep the first epoch at or after each multiple of S seconds (and the "
                        "first and last epoch); default every epoch")
    p.add_argument("--name", default=None, help="the track's name (default: the file's stem)")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Run `ins-gnss export`; a missing library is an InputError naming the extra (exit 2)."""
    from .. import export
    from ..outputs import check_output_file, refuse_overwriting_inputs
    from .extras import require

    kind = export.format_of(args.output)
    if args.time_base == "gps-tow" and args.gps_week is None:
        export.utc_times([], "gps-tow", None, source=args.solution)     # the error, at once
    check_output_file(args.output, "-o")
    refuse_overwriting_inputs("-o", {"track": args.output},
                              {"solution": args.solution, "GNSS": args.gnss})
    require(export.LIBRARIES[kind], f"ins-gnss export -o {args.output}")
    track = export.export_file(args.solution, args.output, args.time_base, args.gps_week,
                               args.leap_seconds, args.gnss, args.every, args.name)
    if not args.quiet:
        for note in track.notes:
            print(f"ins-gnss: note: {note}", file=sys.stderr)
        times = export.iso_times(track.utc[[0, -1]])
        print(f"{args.output}: {len(track)} points of {track.epochs} epochs, {times[0]} to "
              f"{times[1]} UTC, properties {', '.join(p.name for p in track.properties)}")
    return 0
