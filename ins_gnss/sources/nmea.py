"""NMEA 0183 logs via `pynmeagps`: GGA position, GST sigma, RMC/VTG horizontal velocity and date.

Sentences (NMEA 0183 v4.10, as pynmeagps decodes them; any talker, GP/GN/GL/...):
- GGA: UTC time of the fix, lat/lon (signed deg), quality (0 invalid, 1 GPS, 2 DGPS, 4 RTK
  fixed, 5 RTK float, ...), HDOP, alt (m above mean sea level) and sep (geoid separation, m):
  ellipsoidal height = alt + sep. Fixes with quality 0 are skipped.
- GST: stdLat, stdLong, stdAlt (m, 1-sigma of the latitude, longitude and altitude errors)
  -> sigma_n, sigma_e, sigma_d.
- Without GST: sigma_n = sigma_e = HDOP * epe, sigma_d = 2 HDOP * epe, with epe the per-quality
  figure of EPE_BY_QUALITY (m). This is the convention of the ROS nmea_navsat_driver (its
  position_covariance (hdop * epe)^2, (hdop * epe)^2, (2 * hdop * epe)^2 and its epe table), a
  rough figure: DOP times an assumed range error, not a measured accuracy.
- RMC: status A (valid) / V (void), speed over ground (knots) and course over ground (deg from
  true north), and the date; VTG (no time field: it belongs to the epoch of the sentence before
  it): course (deg true) and speed (knots).
  vel_n = sog cos(cog), vel_e = sog sin(cog).

NMEA gives no vertical velocity. By default the fixes are written with vel_d = 0 and
sigma_vd = NMEA_SIGMA_VD (a sigma far larger than any vertical speed of a land vehicle, so the
filter learns next to nothing vertical from it), and sigma_vn = sigma_ve = NMEA_SIGMA_VH, an
assumed figure (NMEA states no speed accuracy; `sigma_velocity` / --nmea-velocity-sigma sets
it). Measured on simulated car runs (docs/sources.md): the horizontal RMS with these
velocities is within 1 % of the run on the full CSV when the assumed sigma matches the
receiver's (0.1 m/s there), 12-20 % worse at twice it, and position only is 75-120 % worse,
so velocity is written by default. `velocity=False` writes position only.

Nothing is dropped silently: each of these is skipped and counted by cause (Source.skipped,
convert.log), with its line: a sentence whose `*hh` checksum does not match ('bad checksum'),
the same rule as a UBX message's, a last line the file ends inside, without its checksum
('truncated final sentence': the epoch it belongs to is then incomplete and left out too,
'incomplete final epoch', unless the cut sentence's own time shows it began a new epoch), a
sentence without a checksum elsewhere or that pynmeagps cannot frame ('unreadable
sentence'), a GGA/GST/RMC with an empty time, a VTG before any epoch, an epoch without GGA
and a GGA with quality 0 or an empty position. A line that is no NMEA sentence at all (not
starting with '$' or '!') is refused, naming it: the file is then not an NMEA log.

Time: the GGA UTC time of day on the date of the RMC of the same epoch (the previous RMC's
date, advanced at midnight, where an epoch has none), turned into GPS time with the leap
seconds of that date (timebase.LEAP_SECONDS, or `leap`): GPS seconds of week.
"""
from __future__ import annotations

import datetime as _dt
import math
import re
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..units import KNOT                        # m/s per knot
from .optional import require
from .streams import NO_VELOCITY_SIGMA, GnssStream, Source, file_head
from .timebase import GpsTime, beyond_table, leap_note, leap_seconds, utc_to_gps

# nmea_navsat_driver's estimated position error per GGA quality (m)
EPE_BY_QUALITY = {1: 4.0, 2: 0.1, 4: 0.02, 5: 4.0, 9: 3.0}
EPE_DEFAULT = 4.0                 # m, other qualities
NMEA_SIGMA_VH = 0.1               # m/s, 1-sigma of the RMC/VTG north and east velocity
NMEA_SIGMA_VD = 10.0              # m/s, 1-sigma of the vel_d = 0 the log does not give
TIMED = ("GGA", "GST", "RMC")      # the sentences with a UTC time field (the second field)
_TIME = re.compile(rb"^(\d\d)(\d\d)(\d\d(?:\.\d+)?)$")
_CHECKSUM = re.compile(rb"\*([0-9A-Fa-f]{2})$")


def is_nmea(path: Path) -> bool:
    if path.suffix.lower() in (".nmea", ".nma", ".gps"):
        return True
    head = file_head(path, 2048)
    lines = head.split(b"\n")
    lines = [l for l in (lines[:-1] if len(head) == 2048 else lines) if l.strip()]
    return bool(lines) and sum(l.lstrip().startswith((b"$", b"!")) for l in lines) >= len(lines) / 2


def _checksum_ok(line: bytes):
    """True/False for a sentence ending in '*hh' (the XOR of the bytes between '$' and '*'),
    None for one without a complete checksum field."""
    match = _CHECKSUM.search(line)
    if match is None:
        return None
    computed = 0
    for byte in line[1:match.start()]:
        computed ^= byte
    return computed == int(match.group(1), 16)


def _cut_time(line: bytes):
    """The UTC time (datetime.time) of a cut GGA/GST/RMC whose time field arrived whole (a comma
    after it), else None."""
    fields = line.split(b",")
    if len(fields) < 3 or fields[0][-3:].decode("ascii", "replace") not in TIMED:
        return None
    match = _TIME.match(fields[1])
    if match is None:
        return None
    seconds = float(match.group(3))
    try:
        return _dt.time(int(match.group(1)), int(match.group(2)), int(seconds),
                        round((seconds - int(seconds)) * 1e6))
    except ValueError:
        return None


def _parse_lines(path: Path, skipped):
    """([(line number, parsed sentence)], cut): every sentence that reads, in order; those
    that do not are added to `skipped` (the module docstring). `cut`: None, or (line number,
    the time of the cut sentence or None) when the file ends inside its last sentence. A
    line that is not an NMEA sentence raises InputError naming it."""
    pynmeagps = require("pynmeagps", "nmea", "NMEA 0183 logs", path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot be read ({exc.strerror})") from None
    out, cut = [], None
    lines = data.split(b"\n")
    last = len(lines)                    # the line the file may end inside (no line break)
    for lineno, line in enumerate(lines, start=1):
        line = line.strip()
        if not line:
            continue
        if not line.startswith((b"$", b"!")):
            raise InputError(f"{path}: line {lineno}: not an NMEA sentence "
                             f"({line[:40].decode('ascii', 'replace')!r})")
        text = line[:40].decode("ascii", "replace")
        valid = _checksum_ok(line)
        if valid is None and lineno == last:
            skipped.add(f"line {lineno}", "truncated final sentence",
                        f"{text!r}: the file ends before its checksum")
            cut = (lineno, _cut_time(line))
            continue
        if valid is False:
            skipped.add(f"line {lineno}", "bad checksum", repr(text))
            continue
        if valid is None:
            skipped.add(f"line {lineno}", "unreadable sentence", f"{text!r}: no *hh checksum")
            continue
        try:
            msg = pynmeagps.NMEAReader.parse(line + b"\r\n", validate=pynmeagps.VALCKSUM,
                                             msgmode=pynmeagps.GET)
        except Exception as exc:
            raise InputError(f"{path}: line {lineno}: {exc}".replace("\n", " ")) from None
        if msg is None:
            skipped.add(f"line {lineno}", "unreadable sentence", repr(text))
            continue
        out.append((lineno, msg))
    return out, cut


def _number(value):
    """A float from a decoded field; '' (empty) -> nan."""
    if value is None or value == "":
        return math.nan
    return float(value)


def read(path, leap=None, velocity=True, sigma_velocity=None) -> Source:
    """GGA (+ GST, RMC, VTG) epochs of an NMEA log (see the module docstring)."""
    path = Path(path)
    source = Source(path, "nmea", "gps-tow")
    skipped = source.skipped
    sentences, cut = _parse_lines(path, skipped)
    if not sentences:
        raise InputError(f"{path}: no NMEA sentence found"
                         + (f" that reads ({skipped.summary()})" if skipped else ""))
    epochs = []               # dicts: time, GGA, GST, RMC, VTG, line
    counts = {}
    for lineno, msg in sentences:
        kind = msg.msgID
        counts[kind] = counts.get(kind, 0) + 1
        if kind == "VTG":
            if epochs:
                epochs[-1]["VTG"] = msg
            else:
                skipped.add(f"line {lineno}", "VTG before any epoch",
                            "a VTG belongs to the epoch of the sentence before it")
            continue
        if kind not in TIMED:
            continue
        t = msg.time
        if not isinstance(t, _dt.time):
            skipped.add(f"line {lineno}", "sentence without a time", f"{kind} with an empty "
                        "time field")
            continue
        if not epochs or epochs[-1]["time"] != t:
            epochs.append({"time": t, "line": lineno})
        epochs[-1][kind] = msg
    if cut is not None and epochs and (cut[1] is None or cut[1] == epochs[-1]["time"]):
        last = epochs.pop()           # the cut sentence was (or may have been) part of it
        skipped.add(f"line {last['line']}", "incomplete final epoch",
                    f"{last['time'].isoformat()} UTC ("
                    + ", ".join(k for k in ("GGA", "GST", "RMC", "VTG") if k in last)
                    + f" read, line {cut[0]} cut)")
    if not any("GGA" in e for e in epochs):
        found = ", ".join(f"{k} x{v}" for k, v in sorted(counts.items()))
        raise InputError(f"{path}: no GGA sentence with a time (found: {found})")
    _assign_dates(path, epochs)
    rows, invalid, no_velocity, from_hdop = [], 0, 0, 0
    for e in epochs:
        gga = e.get("GGA")
        if gga is None:
            skipped.add(f"line {e['line']}", "epoch without GGA",
                        f"{e['time'].isoformat()} UTC: "
                        + ", ".join(k for k in ("GST", "RMC", "VTG") if k in e) + " only")
            continue
        quality = int(_number(gga.quality)) if gga.quality != "" else 0
        lat, lon, alt, sep = (_number(gga.lat), _number(gga.lon), _number(gga.alt),
                              _number(gga.sep))
        if quality == 0 or not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)):
            invalid += 1
            skipped.add(f"line {e['line']}", "GGA fix invalid",
                        "quality 0" if quality == 0 else "empty position")
            continue
        height = alt + (sep if math.isfinite(sep) else 0.0)
        gst = e.get("GST")
        sigma = None
        if gst is not None:
            sigma = (_number(gst.stdLat), _number(gst.stdLong), _number(gst.stdAlt))
        if sigma is None or not all(math.isfinite(s) and s > 0 for s in sigma):
            hdop = _number(gga.HDOP)
            if not (math.isfinite(hdop) and hdop > 0):
                raise InputError(f"{path}: line {e['line']}: GGA without HDOP and no GST: "
                                 "no sigma for the fix")
            epe = EPE_BY_QUALITY.get(quality, EPE_DEFAULT)
            sigma = (hdop * epe, hdop * epe, 2.0 * hdop * epe)
            from_hdop += 1
        vel = _horizontal_velocity(e)
        if vel is None:
            no_velocity += 1
        utc = _dt.datetime.combine(e["date"], e["time"])
        rows.append((utc, lat, lon, height, *sigma, vel, quality, _number(gga.numSV),
                     math.isfinite(sep)))
    if not rows:
        raise InputError(f"{path}: none of the {counts.get('GGA', 0)} GGA fixes is valid "
                         "(quality 0 or empty position)")
    times = _gps_times(path, [r[0] for r in rows], leap)
    arr = np.array([r[1:7] for r in rows], dtype=float)
    gnss = GnssStream(times, arr[:, 0], arr[:, 1], arr[:, 2], sigma_ned=arr[:, 3:6],
                      extra={"quality": np.array([r[8] for r in rows], float),
                             "num_sv": np.array([r[9] for r in rows], float)})
    if velocity and no_velocity < len(rows):
        vel = np.array([r[7] if r[7] is not None else (0.0, 0.0) for r in rows], dtype=float)
        gnss.vel_ned = np.column_stack([vel, np.zeros(len(rows))])
        vh = NMEA_SIGMA_VH if sigma_velocity is None else float(sigma_velocity)
        if not vh > 0:
            raise InputError(f"--nmea-velocity-sigma: must be > 0 m/s, got {sigma_velocity!r}")
        gnss.sigma_vel = np.tile([vh, vh, NMEA_SIGMA_VD], (len(rows), 1))
        missing = np.array([r[7] is None for r in rows])
        gnss.sigma_vel[missing] = NO_VELOCITY_SIGMA
    source.gnss = gnss
    listing = ", ".join(f"{k} x{v}" for k, v in sorted(counts.items()))
    source.notes.append(f"NMEA sentences: {listing}")
    source.notes.append(
        f"GNSS: {len(rows)} GGA fixes, {invalid} invalid skipped; sigma from GST on "
        f"{len(rows) - from_hdop}, from HDOP x epe on {from_hdop}; horizontal velocity from "
        f"RMC/VTG on {len(rows) - no_velocity}"
        + ("" if velocity and no_velocity < len(rows) else " (velocity not written)")
        + (f", vel_d = 0 with sigma_vd {NMEA_SIGMA_VD:g} m/s" if gnss.vel_ned is not None else ""))
    if leap is None and beyond_table(rows[-1][0]):
        source.notes.append(leap_note(rows[-1][0]))
    if not all(r[10] for r in rows):
        source.notes.append("warning: GGA without geoid separation: those heights are above "
                            "mean sea level, not the ellipsoid")
    return source


def _horizontal_velocity(epoch):
    """(vel_n, vel_e) m/s from the epoch's RMC (status A) or VTG, or None."""
    for kind, speed_field, course_field in (("RMC", "spd", "cog"), ("VTG", "sogn", "cogt")):
        msg = epoch.get(kind)
        if msg is None or (kind == "RMC" and msg.status != "A"):
            continue
        sog, cog = _number(getattr(msg, speed_field)), _number(getattr(msg, course_field))
        if math.isfinite(sog) and (math.isfinite(cog) or sog == 0.0):
            speed = sog * KNOT
            course = math.radians(cog) if math.isfinite(cog) else 0.0
            return speed * math.cos(course), speed * math.sin(course)
    return None


def _assign_dates(path, epochs):
    """epoch['date'] from its RMC; others from the nearest RMC, a day on per midnight passed."""
    dated = [k for k, e in enumerate(epochs) if "RMC" in e and isinstance(e["RMC"].date, _dt.date)]
    if not dated:
        raise InputError(f"{path}: no RMC sentence with a date: NMEA times of day need it to "
                         "become GPS time")
    first = dated[0]
    date = epochs[first]["RMC"].date
    for k in range(first, -1, -1):                     # backwards from the first dated epoch
        if k < first and epochs[k]["time"] > epochs[k + 1]["time"]:
            date -= _dt.timedelta(days=1)
        epochs[k]["date"] = date
    date = epochs[first]["RMC"].date
    for k in range(first + 1, len(epochs)):
        e = epochs[k]
        if "RMC" in e and isinstance(e["RMC"].date, _dt.date):
            date = e["RMC"].date
        elif e["time"] < epochs[k - 1]["time"]:
            date += _dt.timedelta(days=1)
        e["date"] = date


def _gps_times(path, utc_list, leap) -> GpsTime:
    weeks, tows = [], []
    for utc in utc_list:
        week, tow = utc_to_gps(utc, leap)
        weeks.append(week)
        tows.append(tow)
    n = leap_seconds(utc_list[0]) if leap is None else int(leap)
    return GpsTime(np.array(weeks, np.int64), np.array(tows), str(path), n)
