"""A solution's track as KML, GPX or GeoJSON for GIS tools (`ins-gnss export`).

The format is the output's suffix (FORMATS). Each is written with a maintained library, the
optional extra `export`: simplekml (KML), gpxpy (GPX), geojson (GeoJSON). Every exported point
is one solution epoch (or one kept by `every`, see `thin`) and carries:

* its position: latitude, longitude (deg, WGS-84) and the ellipsoidal height (m) as the
  altitude (KML `gx:coord`, GPX `ele`, GeoJSON's third coordinate). KML and GPX call their
  altitude "above mean sea level"; no geoid model is applied: it is the solution's height;
* its time in UTC (`utc_times`: the solution's time base, GPS seconds of week, GPS seconds or
  UNIX time, converted with the leap-second table of sources/timebase.py), ISO 8601 with a `Z`,
  to the millisecond when every epoch falls on one, else to the microsecond;
* the properties `height` (m), `sigma_horizontal` = sqrt(pos_std_n² + pos_std_e²) (m, 1σ), the
  solution's `quality` flag (docs/formats.md), and with a GNSS file the nearest fix's quality
  columns (`gnss_<column>` for each of GNSS_QUALITY_COLUMNS the file has) and `gnss_fix_dt`
  (s, that fix's time minus the epoch's).

Layout per format (what a GIS tool reads):

* KML: one Placemark holding a `gx:Track` (a `when` and a `gx:coord` per point; Google Earth's
  time slider and elevation profile) whose ExtendedData has one `gx:SimpleArrayData` per
  property, typed by a Schema of `gx:SimpleArrayField`s;
* GPX 1.1: one track, one segment, a `trkpt` per point with `ele`, `time`, `sat` (the fix's
  satellites, when the GNSS file has `num_sv` or `ns`) and `extensions` holding the properties
  as elements of the namespace NAMESPACE (prefix `ins`);
* GeoJSON (RFC 7946): a FeatureCollection whose first Feature is the track's LineString, then
  one Point Feature per point with the properties and `time`.

Speed (scripts/benchmarks/export.py: a 1 h 200 Hz solution, 720,000 rows, must take < 10 s).
The libraries hold a Python object per point and serialize it field by field (measured
on this 2-core machine): gpxpy's track points with their extensions about 20 µs a point (1.55 s
for 72,000), geojson's Feature and Point objects about 13 µs a point to build (0.96 s for
72,000), and with its LineString's coordinate cleaning a whole export of 720,000 rows took
26.6 s; simplekml's gx:Track makes a Coordinates object per point (17.9 s for 720,000). So each
library writes its document, with one placeholder where the points go (gpxpy: the GPX 1.1
root, namespaces and schema location, metadata, track and segment; simplekml: the Schema,
Placemark, gx:Track, altitudeMode and the SimpleArrayData elements; geojson: the
FeatureCollection and the LineString Feature), and the per-point text is spliced in, made
column by column with pyarrow's string kernels (decimal_text, time_text, _joined) in blocks
of BLOCK_POINTS, in the element layout of the format. 720,000 rows take 1.4-2.4 s per format,
reading the CSV included (3.5-5.8 s while other jobs loaded the machine). Numbers are printed to
LATLON_DECIMALS, HEIGHT_DECIMALS and SIGMA_DECIMALS decimals, as the shortest text of the
rounded value, never with an exponent.
"""
from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import datafiles
from .errors import InputError
from .sources.timebase import (SECONDS_PER_WEEK, TIME_BASES, GpsTime, beyond_table,
                               leap_note)

FORMATS = {".kml": "kml", ".gpx": "gpx", ".geojson": "geojson"}     # output suffix -> format
LIBRARIES = {"kml": "simplekml", "gpx": "gpxpy", "geojson": "geojson"}  # format -> import name
# the GNSS file's quality columns (docs/formats.md, `convert`): RTKLIB q, ns; UBX fix_type,
# num_sv; NMEA quality, num_sv; ROS status
GNSS_QUALITY_COLUMNS = ("q", "ns", "fix_type", "num_sv", "quality", "status")
SATELLITE_COLUMNS = ("num_sv", "ns")      # -> GPX <sat>
NAMESPACE = "urn:ins-gnss:export:1"       # GPX extension elements (prefix "ins")
LATLON_DECIMALS = 9                       # deg: 1e-9 deg = 0.1 mm
HEIGHT_DECIMALS = 4                       # m: 0.1 mm, the solution CSV's own precision
SIGMA_DECIMALS = 4                        # m
DT_DECIMALS = 6                           # s: the solution CSV's time precision
BLOCK_POINTS = 65536                      # GPX track points formatted at a time
MICRO = 1_000_000                         # microseconds per second


def format_of(path) -> str:
    """The format ("kml", "gpx", "geojson") of an output path by its suffix (case-insensitive).

    Parameters
    ----------
    path : str or Path
        The output file name.

    Returns
    -------
    str
        The format's name, a value of FORMATS.

    Raises
    ------
    InputError
        For any other suffix, naming it and the suffixes known.
    """
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        shown = f"suffix {suffix!r}" if suffix else "no suffix"
        raise InputError(f"{path} (-o): {shown}; the format is chosen from the suffix: "
                         f"{', '.join(FORMATS)}")
    return FORMATS[suffix]


def utc_times(time, time_base: str, gps_week=None, leap_seconds=None,
              source="") -> np.ndarray:
    """UTC time stamps (datetime64[us]) of time tags in one of `convert`'s time bases.

    gps-tow  seconds since the start of GPS week `gps_week` (the week of the first epoch;
             past 604800 s the log runs on into the next weeks, as `convert` writes it):
             gps = 604800 week + tow;
    gps      GPS seconds since 1980-01-06 00:00:00 UTC: week = floor(t / 604800);
    unix     UTC seconds since 1970 (taken as they are).

    GPS to UTC subtracts the leap seconds n = GPS - UTC in force (the IERS table of
    sources/timebase.py: 18 s since 2017-01-01), or `leap_seconds` when given:
    unix = gps + 315964800 - n (GpsTime.seconds). Whole seconds and the fraction are converted
    apart, so the microseconds are those of the file.

    Parameters
    ----------
    time : array_like
        Time tags (s) in `time_base`.
    time_base : str
        "gps-tow", "gps" or "unix".
    gps_week : int, optional
        The GPS week of the first tag; required for "gps-tow".
    leap_seconds : int, optional
        GPS - UTC (s) instead of the table.
    source : str
        The file, for messages.

    Returns
    -------
    numpy.ndarray
        datetime64[us] UTC time stamps, one per tag.

    Raises
    ------
    InputError
        An unknown time base, "gps-tow" without `gps_week`, or tags the base cannot hold
        (seconds of week of the first epoch outside [0, 604800), negative GPS seconds).
    """
    t = np.asarray(time, dtype=float)
    where = f"{source}: " if source else ""
    if time_base not in TIME_BASES:
        raise InputError(f"--time-base: expected one of {', '.join(TIME_BASES)}, got "
                         f"{time_base!r}")
    if time_base == "unix":
        whole = np.floor(t)
        frac = t - whole
    else:
        if time_base == "gps-tow":
            if gps_week is None:
                raise InputError(f"{where}--time-base gps-tow needs --gps-week N: the GPS week "
                                 "of the first epoch (the times are seconds of that week)")
            if t.size and not 0.0 <= t[0] < SECONDS_PER_WEEK:
                raise InputError(f"{where}the first time {t[0]!r} s is no GPS second of week "
                                 f"(0 to {SECONDS_PER_WEEK}): --time-base gps or unix?")
            if int(gps_week) < 0:
                raise InputError(f"--gps-week: {gps_week} is negative")
            tags = GpsTime.from_tow(t, source, week=int(gps_week), leap=leap_seconds)
        else:
            if t.size and t[0] < 0.0:
                raise InputError(f"{where}the first time {t[0]!r} s is negative: no GPS time "
                                 "(seconds since 1980-01-06)")
            week = np.floor(t / SECONDS_PER_WEEK).astype(np.int64)
            tags = GpsTime(week, t - week * SECONDS_PER_WEEK, source, leap_seconds)
        whole_tow = np.floor(tags.tow)
        frac = tags.tow - whole_tow
        whole = GpsTime(tags.week, whole_tow, source, tags.leap).seconds("unix")
    micro = np.rint(frac * MICRO).astype(np.int64)
    return (np.rint(whole).astype(np.int64) * MICRO + micro).astype("datetime64[us]")


def iso_times(utc: np.ndarray) -> list[str]:
    """ISO 8601 UTC text (`2026-12-25T08:00:00.005Z`) of sorted datetime64[us] stamps:
    milliseconds when every stamp falls on one, else microseconds (time_text)."""
    return time_text(np.asarray(utc)).to_pylist()


def thin(time, every=None) -> np.ndarray:
    """Indices of the epochs kept by `--every S`: the first epoch at or after each multiple of
    S seconds of the time base (epoch k is kept when floor(t_k / S) > floor(t_(k-1) / S), the
    time rounded to the file's microsecond), and always the first and the last epoch.

    Parameters
    ----------
    time : array_like
        Strictly increasing times (s).
    every : float, optional
        S (s, > 0); None keeps every epoch.

    Returns
    -------
    numpy.ndarray
        Sorted indices into `time`.
    """
    t = np.asarray(time, dtype=float)
    if every is None or t.size <= 2:
        return np.arange(t.size)
    slot = np.floor((t + 0.5e-6) / float(every))
    keep = np.concatenate(([True], slot[1:] > slot[:-1]))
    keep[-1] = True
    return np.flatnonzero(keep)


def nearest_fix(fix_time, time) -> np.ndarray:
    """Index of the nearest fix (in time) to each of `time` (both sorted, s; ties: the
    earlier fix)."""
    fix_time = np.asarray(fix_time, dtype=float)
    time = np.asarray(time, dtype=float)
    after = np.clip(np.searchsorted(fix_time, time), 1, fix_time.size - 1) \
        if fix_time.size > 1 else np.zeros(time.size, np.intp)
    if fix_time.size <= 1:
        return after
    before = after - 1
    return np.where(time - fix_time[before] <= fix_time[after] - time, before, after)


@dataclass
class Property:
    """One per-point property: its name, values, unit (text, "" for none) and the decimals it
    is printed with (None: an integer)."""
    name: str
    values: np.ndarray
    unit: str = ""
    decimals: int | None = None

    @property
    def integer(self) -> bool:
        return self.decimals is None


@dataclass
class Track:
    """The points to export: name, lat/lon (deg), height (m), utc (datetime64[us]), the
    properties (Property, in the order written), the GNSS satellite count per point or None,
    how many solution epochs there were, and notes for the user (the leap-second table's
    validity, a GNSS file without quality columns)."""
    name: str
    lat: np.ndarray
    lon: np.ndarray
    height: np.ndarray
    utc: np.ndarray
    properties: list = field(default_factory=list)
    satellites: np.ndarray | None = None
    epochs: int = 0
    notes: list = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.lat.size)


def _integral(values) -> bool:
    return bool(np.all(values == np.rint(values)))


def read_track(solution_path, time_base: str = "gps-tow", gps_week=None, leap_seconds=None,
               gnss_path=None, every=None, name=None) -> Track:
    """Read a solution (CSV or Parquet) and, optionally, its GNSS file into a Track.

    Parameters
    ----------
    solution_path : str or Path
        A solution of `ins-gnss run` (at least time, lat, lon, height; pos_std_n/e and quality
        are exported when present).
    time_base, gps_week, leap_seconds
        The solution's time base (utc_times).
    gnss_path : str or Path, optional
        A GNSS file on the same time base: the nearest fix's GNSS_QUALITY_COLUMNS become
        properties (none there: a note, nothing else).
    every : float, optional
        Keep one epoch per `every` seconds (thin).
    name : str, optional
        The track's name (default: the solution file's stem).

    Returns
    -------
    Track

    Raises
    ------
    InputError
        A bad or missing file, column or value (one line naming it), or a bad time base.
    """
    if every is not None and not (math.isfinite(every) and every > 0.0):
        raise InputError(f"--every: {every!r} s; expected a time over 0 s")
    if time_base == "gps-tow" and gps_week is None:
        utc_times(np.zeros(0), time_base, gps_week, leap_seconds, str(solution_path))
    table = datafiles.read_table(solution_path, ("time", "lat", "lon", "height"),
                                 what="solution", optional=("pos_std_n", "pos_std_e",
                                                            "quality"), unknown=False)
    datafiles.check_time(solution_path, table["time"])
    keep = thin(table["time"], every)
    time = table["time"][keep]
    utc = utc_times(time, time_base, gps_week, leap_seconds, str(solution_path))
    track = Track(name or Path(solution_path).stem, table["lat"][keep], table["lon"][keep],
                  table["height"][keep], utc, epochs=int(table["time"].size))
    last = utc[-1].astype(_dt.datetime).date()
    if time_base != "unix" and leap_seconds is None and beyond_table(last):
        track.notes.append(leap_note(last).removeprefix("note: "))
    track.properties.append(Property("height", track.height, "m", HEIGHT_DECIMALS))
    if "pos_std_n" in table and "pos_std_e" in table:
        sigma = np.hypot(table["pos_std_n"][keep], table["pos_std_e"][keep])
        track.properties.append(Property("sigma_horizontal", sigma, "m", SIGMA_DECIMALS))
    if "quality" in table:
        track.properties.append(Property("quality", table["quality"][keep]))
    if gnss_path is not None:
        _add_gnss(track, time, gnss_path)
    return track


def _add_gnss(track: Track, time, gnss_path) -> None:
    """The nearest fix's quality columns as gnss_* properties, and gnss_fix_dt."""
    gnss = datafiles.read_table(gnss_path, ("time",), what="GNSS")
    datafiles.check_time(gnss_path, gnss["time"])
    present = [c for c in GNSS_QUALITY_COLUMNS if c in gnss]
    if not present:
        track.notes.append(f"{gnss_path}: no GNSS quality column "
                           f"({', '.join(GNSS_QUALITY_COLUMNS)}): no gnss_* properties")
        return
    k = nearest_fix(gnss["time"], time)
    for column in present:
        values = gnss[column][k]
        track.properties.append(Property(f"gnss_{column}", values, "",
                                         None if _integral(values) else 6))
    track.properties.append(Property("gnss_fix_dt", gnss["time"][k] - time, "s", DT_DECIMALS))
    sats = next((c for c in SATELLITE_COLUMNS if c in present), None)
    if sats is not None and _integral(gnss[sats]) and np.all(gnss[sats] >= 0):
        track.satellites = np.rint(gnss[sats][k]).astype(np.int64)


# ----------------------------------------------------------------------------- text columns
# The per-point text is made column by column with pyarrow's string kernels (no Python object
# per point): each number column cast to its shortest text, the columns and the markup between
# them joined element-wise, and a block's rows taken as the bytes of the joined array's buffer.

def decimal_text(values, decimals=None):
    """pyarrow StringArray of numbers rounded to `decimals` (None: integers), each the
    shortest text that reads back as the rounded double, never with an exponent (XML's
    xsd:decimal has none: the few such values are printed with %.{decimals}f)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    x = np.asarray(values, dtype=float)
    if decimals is None:
        return pa.array(np.rint(x).astype(np.int64)).cast(pa.string())
    x = np.round(x, decimals) + 0.0                     # + 0.0: no "-0"
    text = pa.array(x).cast(pa.string())
    odd = pc.match_substring(text, "e")
    if odd.true_count:
        fmt = f"%.{decimals}f"
        fixed = [fmt % v for v in x[np.asarray(odd)].tolist()]
        text = pc.replace_with_mask(text, odd, pa.array(fixed, pa.string()))
    return text


def time_text(utc: np.ndarray):
    """pyarrow StringArray of ISO 8601 UTC stamps of sorted datetime64[us] times (iso_times'
    text): each second's text made once, each fraction's once, joined per point."""
    import pyarrow as pa
    import pyarrow.compute as pc

    micro = utc.astype(np.int64)
    whole, frac = np.divmod(micro, MICRO)
    starts = np.concatenate(([True], whole[1:] != whole[:-1]))
    first, run = np.flatnonzero(starts), np.cumsum(starts) - 1
    seconds = np.datetime_as_string(whole[first].astype("datetime64[s]")).tolist()
    digits = 3 if not np.any(frac % 1000) else 6
    frac = frac // 1000 if digits == 3 else frac
    values, which = np.unique(frac, return_inverse=True)
    fractions = [f".{v:0{digits}d}Z" for v in values.tolist()]
    return pc.binary_join_element_wise(pa.array(seconds).take(pa.array(run)),
                                       pa.array(fractions).take(pa.array(which.ravel())), "")


def _joined(*parts) -> memoryview:
    """The rows of parts (StringArrays of one length and str markup between them) joined, as
    one run of UTF-8 bytes (a view of the joined array's buffer)."""
    import pyarrow.compute as pc

    rows = pc.binary_join_element_wise(*parts, "")
    offsets = np.frombuffer(rows.buffers()[1], np.int32)
    lo, hi = int(offsets[rows.offset]), int(offsets[rows.offset + len(rows)])
    return memoryview(rows.buffers()[2])[lo:hi]


def _blocks(track: Track, names=None):
    """(slice, {name: StringArray}) per BLOCK_POINTS points, for the columns `names` (default
    all): lon, lat, height, time and `p:NAME` for each property."""
    makers = {"lon": lambda part: decimal_text(track.lon[part], LATLON_DECIMALS),
              "lat": lambda part: decimal_text(track.lat[part], LATLON_DECIMALS),
              "height": lambda part: decimal_text(track.height[part], HEIGHT_DECIMALS),
              "time": lambda part: time_text(track.utc[part])}
    for p in track.properties:
        makers[f"p:{p.name}"] = (lambda part, p=p: decimal_text(p.values[part], p.decimals))
    names = list(makers) if names is None else names
    for lo in range(0, len(track), BLOCK_POINTS):
        part = slice(lo, min(lo + BLOCK_POINTS, len(track)))
        yield part, {name: makers[name](part) for name in names}


def _spliced(document: str, bulk: dict):
    """The pieces of `document` with each placeholder (a key of `bulk`, appearing once)
    replaced by the pieces its generator yields (bulk[key]())."""
    places = sorted((document.index(key), key) for key in bulk)
    at = 0
    for where, key in places:
        yield document[at:where].encode("utf-8")
        yield from bulk[key]()
        at = where + len(key)
    yield document[at:].encode("utf-8")


# ----------------------------------------------------------------------------- writers

def kml_pieces(track: Track):
    """The KML document in pieces of bytes: simplekml's document (a Schema of
    gx:SimpleArrayField per property; one Placemark with a gx:Track, altitudeMode absolute,
    whose ExtendedData holds a gx:SimpleArrayData per property), the gx:Track's `when`,
    `gx:coord` (lon lat height) and `gx:value` lists spliced in from the text columns."""
    import simplekml

    kml = simplekml.Kml(name=track.name)
    schema = kml.newschema(name="ins_gnss_point")
    for prop in track.properties:
        schema.newgxsimplearrayfield(
            name=prop.name, type=simplekml.Types.int if prop.integer else simplekml.Types.float,
            displayname=f"{prop.name} ({prop.unit})" if prop.unit else prop.name)
    trk = kml.newgxtrack(name=track.name, altitudemode=simplekml.AltitudeMode.absolute)
    ends = iso_times(track.utc[[0, -1]])
    trk.description = (f"{len(track)} points of {track.epochs} epochs, {ends[0]} to "
                       f"{ends[1]}; altitude: ellipsoidal height (m), no geoid applied")
    trk.newwhen(["@@when@@"])
    trk.newgxcoord([("@@coord@@", "", "")])
    data = trk.extendeddata.schemadata
    data.schemaurl = schema.id          # simplekml writes "#id"
    for prop in track.properties:
        data.newgxsimplearraydata(prop.name, [f"@@value:{prop.name}@@"])
    document = kml.kml(format=False)
    mode = "<altitudeMode>absolute</altitudeMode>"     # first in gx:Track (KML 2.2's order)
    document = document.replace(mode, "", 1).replace("<gx:Track>", "<gx:Track>" + mode, 1)
    whole = document.index("<gx:coord>@@coord@@")
    document = (document[:whole] + "@@coord@@"
                + document[document.index("</gx:coord>", whole) + len("</gx:coord>"):])

    def column(name, head, tail, *others):
        def pieces():
            for _, text in _blocks(track, ("lon", "lat", "height") if others else (name,)):
                if others:
                    yield _joined(head, text["lon"], " ", text["lat"], " ", text["height"],
                                  tail)
                else:
                    yield _joined(head, text[name], tail)
        return pieces

    bulk = {"<when>@@when@@</when>": column("time", "<when>", "</when>"),
            "@@coord@@": column(None, "<gx:coord>", "</gx:coord>", True)}
    for prop in track.properties:
        bulk[f"<gx:value>@@value:{prop.name}@@</gx:value>"] = column(
            f"p:{prop.name}", "<gx:value>", "</gx:value>")
    return _spliced(document, bulk)


def gpx_pieces(track: Track):
    """The GPX 1.1 document in pieces of bytes: gpxpy's document (metadata, namespaces, one
    track, one segment) with the segment's `trkpt`s spliced in from the text columns (`ele`,
    `time`, `sat`, `extensions` with an ins:* element per property)."""
    import gpxpy.gpx

    gpx = gpxpy.gpx.GPX()
    gpx.creator = "ins-gnss export"
    gpx.nsmap["ins"] = NAMESPACE
    gpx.name = track.name
    gpx.description = (f"{len(track)} points of {track.epochs} solution epochs; ele: "
                       "ellipsoidal height (m), no geoid applied; ins:* extensions: "
                       + ", ".join(f"{p.name} ({p.unit})" if p.unit else p.name
                                   for p in track.properties))
    gpx.time = track.utc[0].astype(_dt.datetime).replace(tzinfo=_dt.timezone.utc)
    gpx_track = gpxpy.gpx.GPXTrack(name=track.name)
    gpx.tracks.append(gpx_track)
    gpx_track.segments.append(gpxpy.gpx.GPXTrackSegment())
    document = gpx.to_xml(version="1.1")
    start = document.index("<trkseg>") + len("<trkseg>")
    end = document.index("</trkseg>", start)
    document = document[:start] + "\n@@points@@" + document[start:end].strip("\n") + \
        document[end:]

    def points():
        for part, text in _blocks(track):
            parts = ['      <trkpt lat="', text["lat"], '" lon="', text["lon"],
                     '">\n        <ele>', text["height"], "</ele>\n        <time>",
                     text["time"], "</time>\n"]
            if track.satellites is not None:
                parts += ["        <sat>", decimal_text(track.satellites[part]), "</sat>\n"]
            parts.append("        <extensions>")
            for prop in track.properties:
                parts += [f"<ins:{prop.name}>", text[f"p:{prop.name}"], f"</ins:{prop.name}>"]
            parts.append("</extensions>\n      </trkpt>\n")
            yield _joined(*parts)
    return _spliced(document, {"@@points@@": points})


def geojson_pieces(track: Track):
    """The GeoJSON document in pieces of bytes: geojson's FeatureCollection of the track's
    LineString Feature and the Point Features (time and properties), their coordinates and
    the points spliced in from the text columns."""
    import geojson

    ends = iso_times(track.utc[[0, -1]])
    line = geojson.Feature(geometry=geojson.LineString([[0.0, 0.0], [0.0, 0.0]]),
                           properties={"name": track.name, "kind": "track", "start": ends[0],
                                       "end": ends[1], "points": len(track),
                                       "epochs": track.epochs,
                                       "altitude": "ellipsoidal height (m)"})
    line["geometry"]["coordinates"] = "@@coordinates@@"
    collection = geojson.FeatureCollection([line])
    collection["features"].append("@@points@@")
    document = geojson.dumps(collection)

    def coordinates():
        yield b"["
        for part, text in _blocks(track, ("lon", "lat", "height")):
            if part.start:
                yield b", "
            rows = _joined("[", text["lon"], ", ", text["lat"], ", ", text["height"], "], ")
            yield rows[:-2]
        yield b"]"

    def points():
        for part, text in _blocks(track):
            if part.start:
                yield b", "
            parts = ['{"type": "Feature", "geometry": {"type": "Point", "coordinates": [',
                     text["lon"], ", ", text["lat"], ", ", text["height"],
                     ']}, "properties": {"time": "', text["time"], '"']
            for prop in track.properties:
                parts += [f', "{prop.name}": ', text[f"p:{prop.name}"]]
            parts.append("}}, ")
            yield _joined(*parts)[:-2]
    return _spliced(document, {'"@@coordinates@@"': coordinates, '"@@points@@"': points})


WRITERS = {"kml": kml_pieces, "gpx": gpx_pieces, "geojson": geojson_pieces}


def write_track(track: Track, path) -> None:
    """Write `track` atomically (datafiles.atomic_output) in the format of `path`'s suffix.

    Parameters
    ----------
    track : Track
    path : str or Path
        `.kml`, `.gpx` or `.geojson`.
    """
    pieces = WRITERS[format_of(path)](track)
    with datafiles.atomic_output(path, binary=True) as fh:
        for piece in pieces:
            fh.write(piece)


def export_file(solution_path, output, time_base="gps-tow", gps_week=None, leap_seconds=None,
                gnss_path=None, every=None, name=None) -> Track:
    """Read a solution and write its track to `output` (KML, GPX or GeoJSON by suffix).

    Parameters
    ----------
    solution_path, time_base, gps_week, leap_seconds, gnss_path, every, name
        As read_track.
    output : str or Path
        The file to write (`.kml`, `.gpx`, `.geojson`), replaced atomically.

    Returns
    -------
    Track
        What was written.
    """
    format_of(output)
    track = read_track(solution_path, time_base, gps_week, leap_seconds, gnss_path, every, name)
    write_track(track, output)
    return track
