"""RTKLIB solution files (`.pos`, from rnx2rtkp / RTKPOST / RTKNAVI, demo5 included): plain text.

Format (RTKLIB manual, appendix "Solution file"; solution.c outsolheads/outpos): header lines
start with '%'; the last of them names the columns, e.g.

    %  GPST          latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)
       sdne(m)  sdeu(m)  sdun(m) age(s)  ratio   [vn(m/s) ve(m/s) vu(m/s) sdvn sdve sdvu ...]

Fields are separated by spaces or by commas (the CSV option). The first two fields are the
time: `yyyy/mm/dd hh:mm:ss.sss` or `week tow` (the "time format" option), in the time system
the header names: GPST, UTC or JST (UTC + 9 h). Positions must be latitude/longitude in decimal
degrees (the "llh" format; ECEF, ENU and deg-min-sec are refused with a message). Heights
follow the header legend "lat/lon/height=WGS84/ellipsoidal" (a "geodetic" height, above the
geoid, is reported as a warning). Q: 1 fix, 2 float, 3 sbas, 4 dgps, 5 single, 6 ppp; kept as
the column `q` of gnss.csv with `ns`. sdn, sde, sdu (m) -> sigma_n, sigma_e, sigma_d; the
signed cross terms sdne, sdeu, sdun are not carried. Velocity columns where present: vel_n =
vn, vel_e = ve, vel_d = -vu with sdvn, sdve, sdvu. RTKLIB prints sigmas with 4 decimals, so a
0.0000 is raised to SIGMA_FLOOR (the print resolution).

Time: GPS seconds of week (GPST as written; UTC and JST through the leap seconds).
"""
from __future__ import annotations

import datetime as _dt
import math
import re
from pathlib import Path

import numpy as np

from ..errors import InputError
from .streams import GnssStream, Source, drop_repeats, file_head
from .timebase import GpsTime, beyond_table, leap_note, utc_to_gps

SIGMA_FLOOR = 1e-4                 # m, m/s: RTKLIB's print resolution of the sigmas
TIME_SYSTEMS = {"GPST": 0.0, "UTC": 0.0, "JST": 9 * 3600.0}    # s ahead of UTC (for UTC, JST)
Q_NAMES = {1: "fix", 2: "float", 3: "sbas", 4: "dgps", 5: "single", 6: "ppp"}
_SPLIT = re.compile(r"[,\s]+")


def is_pos(path: Path) -> bool:
    if path.suffix.lower() == ".pos":
        return True
    head = file_head(path)
    return b"latitude(" in head and b"%" in head


def _name(token):
    """A column name without its unit: 'sdn(m)' -> 'sdn'."""
    return token.split("(")[0].lower()


def _header(path, lines):
    """(time system, column names after the two time fields, height is ellipsoidal, index of the
    first data line)."""
    names, system, ellipsoidal, first = None, None, True, 0
    for k, line in enumerate(lines):
        if not line.startswith("%"):
            if line.strip():
                first = k
                break
            continue
        text = line[1:].strip()
        if "height=" in text and "geodetic" in text.split("height=")[1][:40]:
            ellipsoidal = False
        tokens = [t for t in _SPLIT.split(text) if t]
        if tokens and tokens[0] in TIME_SYSTEMS and len(tokens) > 3:
            system, names = tokens[0], [_name(t) for t in tokens[1:]]
            raw = tokens[1:]
    else:
        first = len(lines)
    if names is None:
        raise InputError(f"{path}: no RTKLIB column header ('%  GPST  latitude(deg) "
                         "longitude(deg) height(m) ...'); write the solution with the header on")
    if "latitude" not in names or "longitude" not in names or "height" not in names:
        form = ("ECEF x/y/z" if "x-ecef" in names else "ENU baseline" if "e-baseline" in names
                else "deg-min-sec latitude/longitude" if any("d'" in t for t in raw) else
                "unknown")
        raise InputError(f"{path}: RTKLIB positions as {form}: only latitude/longitude in "
                         "degrees are read (set the solution format to lat/lon/height, deg)")
    if any("d'" in t for t in raw):
        raise InputError(f"{path}: RTKLIB latitude/longitude in deg-min-sec: set the output "
                         "to decimal degrees")
    return system, names, ellipsoidal, first


def _time(path, lineno, a, b, system, leap):
    """(week, tow) of one row's two time fields."""
    try:
        if "/" in a:
            utc = _dt.datetime.strptime(f"{a} {b}", "%Y/%m/%d %H:%M:%S.%f" if "." in b
                                        else "%Y/%m/%d %H:%M:%S")
            if system == "GPST":                      # a GPS calendar time: no leap seconds
                return utc_to_gps(utc, leap=0), None
            utc -= _dt.timedelta(seconds=TIME_SYSTEMS[system])
            return utc_to_gps(utc, leap), utc
        week, tow = int(a), float(b)
        if not (week >= 0 and 0 <= tow < 604800.0 + 1.0):
            raise ValueError
        if system != "GPST":
            raise InputError(f"{path}: line {lineno}: week/seconds time in {system}: expected "
                             "GPST for that time format")
        return (week, tow), None
    except ValueError:
        raise InputError(f"{path}: line {lineno}: time {a} {b!r} is neither yyyy/mm/dd "
                         "hh:mm:ss.sss nor GPS week and seconds") from None


def read(path, leap=None) -> Source:
    """The llh solution rows of an RTKLIB .pos file (see the module docstring)."""
    path = Path(path)
    try:
        lines = path.read_text(errors="strict").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot be read as text ({exc.__class__.__name__})") from None
    system, names, ellipsoidal, first = _header(path, lines)
    col = {n: i for i, n in enumerate(names)}
    ncols = 2 + len(names)
    weeks, tows, rows, linenos, last_utc = [], [], [], [], None
    for lineno, line in enumerate(lines[first:], start=first + 1):
        if not line.strip() or line.startswith("%"):
            continue
        fields = [f for f in _SPLIT.split(line.strip()) if f]
        if len(fields) < ncols:
            raise InputError(f"{path}: line {lineno}: {len(fields)} fields, the header names "
                             f"{ncols} (time counts 2)")
        (week, tow), utc = _time(path, lineno, fields[0], fields[1], system, leap)
        last_utc = utc or last_utc
        try:
            values = [float(v) for v in fields[2:ncols]]
        except ValueError:
            bad = next(v for v in fields[2:ncols] if not _is_float(v))
            raise InputError(f"{path}: line {lineno}: {bad!r} is not a number") from None
        if not all(math.isfinite(v) for v in values):
            raise InputError(f"{path}: line {lineno}: a value is not finite")
        weeks.append(week)
        tows.append(tow)
        rows.append(values)
        linenos.append(lineno)
    if not rows:
        raise InputError(f"{path}: no solution rows after the header")
    data = np.array(rows)
    times = GpsTime(np.array(weeks, np.int64), np.array(tows), str(path), leap)

    def column(name, default=None):
        return data[:, col[name]] if name in col else default

    lat, lon, height = column("latitude"), column("longitude"), column("height")
    bad = np.flatnonzero((np.abs(lat) > 90) | (np.abs(lon) > 360))
    if bad.size:
        raise InputError(f"{path}: row {bad[0] + 1} of the data: latitude/longitude "
                         f"{lat[bad[0]]!r}, {lon[bad[0]]!r} out of range for degrees")
    sigma = vel = sigma_vel = None
    if all(k in col for k in ("sdn", "sde", "sdu")):
        sigma = np.maximum(np.abs(np.column_stack([column("sdn"), column("sde"), column("sdu")])),
                           SIGMA_FLOOR)
    if all(k in col for k in ("vn", "ve", "vu")):
        vel = np.column_stack([column("vn"), column("ve"), -column("vu")])
        if all(k in col for k in ("sdvn", "sdve", "sdvu")):
            sigma_vel = np.maximum(np.abs(np.column_stack(
                [column("sdvn"), column("sdve"), column("sdvu")])), SIGMA_FLOOR)
    q = column("q", np.zeros(len(data)))
    extra = {"q": q, "ns": column("ns", np.zeros(len(data)))}
    order = np.argsort(times.seconds("gps"), kind="stable")      # rows need not be in order
    times = GpsTime(times.week[order], times.tow[order], times.source, times.leap)
    pick = (lambda a: None if a is None else a[order])
    source = Source(path, "rtklib", "gps-tow")
    line_of = np.array(linenos)[order]
    times, lat, lon, height, sigma, vel, sigma_vel, q, ns, dropped = drop_repeats(
        times, lat[order], lon[order], height[order], pick(sigma), pick(vel), pick(sigma_vel),
        extra["q"][order], extra["ns"][order], skipped=source.skipped,
        where=lambda k: f"line {line_of[k]}")
    source.gnss = GnssStream(times, lat, lon, height, sigma, vel, sigma_vel, {"q": q, "ns": ns})
    by_q = ", ".join(f"Q={int(k)} ({Q_NAMES.get(int(k), '?')}) x{int(np.sum(q == k))}"
                     for k in np.unique(q))
    source.notes.append(f"GNSS: RTKLIB solution, {system} time, {len(lat)} rows: {by_q}"
                        + (", with velocity" if vel is not None else "")
                        + (f", {dropped} repeated times dropped" if dropped else ""))
    if not ellipsoidal:
        source.notes.append("warning: the header says height=geodetic (above the geoid), "
                            "not ellipsoidal")
    if system != "GPST" and leap is None and last_utc is not None and beyond_table(last_utc):
        source.notes.append(leap_note(last_utc))
    return source


def _is_float(text):
    try:
        float(text)
        return True
    except ValueError:
        return False
