"""Plausibility checks of the GNSS file alone (plausibility.py's layer 1 runs them, and
re-exports these names): its positions against its own velocity columns
(positions_vs_velocity, velocity_misfits), lat/lon that only radians explain (radian_box), and
the latency of its velocity against its positions (velocity_latency, latency_note).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import earth
from .errors import Finding
from .frames import wrap_pi
from .datafiles import GnssData
from .units import DEG, RAD_TO_DEG

# positions_vs_velocity
SPAN = 5.0                 # s, displacement baseline
MIN_DISPLACEMENT = 10.0    # m of travel by the velocity columns for a span to count
MIN_SPANS = 5
DISAGREE = 0.5             # median |d_pos - d_vel| / median |d_vel| above which the file is wrong
AGREE = 0.15               # ... below which a hypothesis explains it (real logs: < 0.02)


# velocity_latency
LATENCY_MIN_PAIRS = 100
LATENCY_RESOLVED = 0.01    # s: standard error below which an estimate counts (RTK fixes at
                           # 4 Hz: 0.001 s; 0.5 m fixes at 1 Hz: 0.4 s)
LATENCY_MARGIN = 0.02      # s between the estimate and the config's value worth a note


def _hypotheses(gnss: GnssData):
    """{name: (lat deg, lon deg)} for the readings of the file's lat/lon that are possible."""
    lat, lon = gnss.lat, gnss.lon
    out = {"as given": (lat, lon)}
    if np.all(np.abs(lat) <= math.pi / 2) and np.all(np.abs(lon) <= 2 * math.pi):
        out["radians"] = (lat * RAD_TO_DEG, lon * RAD_TO_DEG)
    if np.all(np.abs(lon) <= 90.0):
        out["swapped"] = (lon, lat)
    return out


def _displacement(lat, lon, i, j):
    """(north, east) m from fix i to fix j, local radii at the mid-latitude (spans of seconds:
    the flat-Earth error is below 1e-6 relative)."""
    mid = 0.5 * (lat[i] + lat[j]) * DEG
    dlon = (lon[j] - lon[i] + 180.0) % 360.0 - 180.0
    return np.column_stack(((lat[j] - lat[i]) * DEG * earth.meridian_radius(mid),
                            dlon * DEG * earth.transverse_radius(mid) * np.cos(mid)))


def _spans(time, span):
    """Index pairs (i, j): fix j the first at least `span` s after fix i, no gap over 2.5
    median intervals in between."""
    dt = np.diff(time)
    if dt.size == 0:
        return np.zeros(0, int), np.zeros(0, int)
    gaps = np.concatenate(([0], np.cumsum(dt > 2.5 * np.median(dt))))
    i = np.arange(time.size)
    j = np.searchsorted(time, time + span - 1e-6)
    ok = j < time.size
    i, j = i[ok], j[ok]
    ok = (gaps[j] == gaps[i]) & (time[j] - time[i] <= 1.5 * span)
    return i[ok], j[ok]


def velocity_misfits(gnss: GnssData):
    """(misfit per reading {name: median |d_pos - d_vel| / median |d_vel|}, d_pos as given
    (spans, 2) m, d_vel (spans, 2) m), or None without velocity columns or travel: d_pos from
    lat/lon over the spans of SPAN s, d_vel the trapezoid integral of vel_n, vel_e."""
    if gnss.vel_ned is None:
        return None
    i, j = _spans(gnss.time, SPAN)
    v = gnss.vel_ned[:, :2]
    cum = np.concatenate((np.zeros((1, 2)), np.cumsum(0.5 * (v[1:] + v[:-1])
                                                      * np.diff(gnss.time)[:, None], axis=0)))
    d_vel = cum[j] - cum[i]
    travel = np.linalg.norm(d_vel, axis=1)
    moving = travel > MIN_DISPLACEMENT
    if moving.sum() < MIN_SPANS:
        return None
    i, j, d_vel, travel = i[moving], j[moving], d_vel[moving], travel[moving]
    misfit, given = {}, None
    for name, (lat, lon) in _hypotheses(gnss).items():
        d_pos = _displacement(lat, lon, i, j)
        given = d_pos if given is None else given
        misfit[name] = float(np.median(np.linalg.norm(d_pos - d_vel, axis=1))
                             / np.median(travel))
    return misfit, given, d_vel


def positions_vs_velocity(gnss: GnssData) -> Finding | None:
    """The file's positions against its own velocity columns (module docstring, layer 1):
    wrong when the as-given misfit exceeds DISAGREE; a reading with misfit < AGREE is named."""
    measured = velocity_misfits(gnss)
    if measured is None or measured[0]["as given"] <= DISAGREE:
        return None
    misfit, given, d_vel = measured
    travel = np.linalg.norm(d_vel, axis=1)
    scale = float(np.median(np.linalg.norm(given, axis=1) / travel))
    turn = np.degrees(np.abs(wrap_pi(np.arctan2(given[:, 1], given[:, 0])
                                   - np.arctan2(d_vel[:, 1], d_vel[:, 0]))))
    what = (f"lat/lon and the file's own vel_n,vel_e disagree over {len(travel)} spans of "
            f"{SPAN:g} s (the positions move {scale:.3g} x as far, {np.median(turn):.0f} deg "
            "off course)")
    best = min((k for k in misfit if k != "as given"), key=misfit.get, default=None)
    if best is not None and misfit[best] < AGREE:
        cause = {"radians": "lat/lon in radians instead of degrees",
                 "swapped": "lat and lon swapped (the lat column holds longitudes)"}[best]
        return Finding(str(gnss.path), what, f"{cause}: read so, they agree to "
                       f"{100 * misfit[best]:.1f} %")
    return Finding(str(gnss.path), what, "velocity columns in another frame or unit, or a "
                   "wrong lat/lon column")


@dataclass(frozen=True)
class LatencyEstimate:
    """How late the file's velocity is against its positions (velocity_latency)."""
    latency: float             # s, mean of north and east
    standard_error: float      # s, of that mean (white residuals assumed)
    per_axis: tuple            # ((latency, standard_error, rms_before, rms_after, lag1_before,
                               #   lag1_after) north, (...) east); m/s for the RMS
    pairs: int                 # consecutive fixes used
    spacing: float             # s, their median interval


def _lag1(x):
    return float(np.corrcoef(x[:-1], x[1:])[0, 1])


def velocity_latency(gnss: GnssData) -> LatencyEstimate | None:
    """The velocity's latency against the file's own positions ([gnss] velocity_latency),
    or None without velocity columns or LATENCY_MIN_PAIRS consecutive fixes at the usual
    spacing. Between consecutive fixes k, k+1 the mean of the two velocities equals the
    position difference over dt up to the position noise and the track's curvature; a velocity
    that is the antenna's `latency` s earlier is short by latency * a, a = (v_k+1 - v_k) / dt,
    so d = (v_k + v_k+1) / 2 - (r_k+1 - r_k) / dt = -latency * a + e, fitted per horizontal
    axis (with an offset). Only RTK-grade positions (cm) resolve a few 0.01 s."""
    if gnss.vel_ned is None or len(gnss) < LATENCY_MIN_PAIRS + 1:
        return None
    dt = np.diff(gnss.time)
    spacing = float(np.median(dt))
    usual = np.abs(dt - spacing) < 0.01 * spacing
    if usual.sum() < LATENCY_MIN_PAIRS:
        return None
    k = np.flatnonzero(usual)
    d_pos = _displacement(gnss.lat, gnss.lon, k, k + 1) / dt[k, None]
    v = gnss.vel_ned[:, :2]
    d = 0.5 * (v[k] + v[k + 1]) - d_pos
    a = (v[k + 1] - v[k]) / dt[k, None]
    axes = []
    for j in range(2):
        if not np.std(a[:, j]) > 0.0:
            return None
        slope, offset = np.polyfit(a[:, j], d[:, j], 1)
        left = d[:, j] - (slope * a[:, j] + offset)
        axes.append((-float(slope), float(left.std() / (a[:, j].std() * np.sqrt(len(left)))),
                     float(d[:, j].std()), float(left.std()), _lag1(d[:, j]), _lag1(left)))
    latency = 0.5 * (axes[0][0] + axes[1][0])
    error = 0.5 * math.hypot(axes[0][1], axes[1][1])
    return LatencyEstimate(latency, error, tuple(axes), int(len(k)), spacing)


def latency_note(config, gnss: GnssData) -> str | None:
    """Advice (not an error) when the file's velocity is measurably later (or earlier) than
    [gnss] velocity_latency says: an estimate with a standard error below LATENCY_RESOLVED
    that differs from the configured value by more than LATENCY_MARGIN and 4 standard errors.
    None when it agrees, cannot be resolved, or the velocity is not used."""
    if not config.gnss.use_velocity:
        return None
    found = velocity_latency(gnss)
    if found is None or not found.standard_error < LATENCY_RESOLVED:
        return None
    configured = config.gnss.velocity_latency
    if abs(found.latency - configured) <= max(LATENCY_MARGIN, 4.0 * found.standard_error):
        return None
    return (f"{gnss.path}: the velocity columns lag the positions by {found.latency:.3f} +- "
            f"{found.standard_error:.3f} s over {found.pairs} consecutive fixes (configured "
            f"[gnss] velocity_latency = {configured:g} s); set velocity_latency = "
            f"{found.latency:.3f} (docs/validation.md, \"GNSS velocity latency\")")


def radian_box(gnss: GnssData) -> Finding | None:
    """Every fix within pi/2 rad of the equator and pi of the prime meridian: open sea in
    degrees (the Gulf of Guinea, no land), where radians put every place on Earth."""
    if not (np.all(np.abs(gnss.lat) <= math.pi / 2) and np.all(np.abs(gnss.lon) <= math.pi)):
        return None
    lat, lon = float(gnss.lat[0]) * RAD_TO_DEG, float(gnss.lon[0]) * RAD_TO_DEG
    return Finding(str(gnss.path), f"every fix lies within {math.pi / 2:.4g} deg of the equator "
                   f"and {math.pi:.4g} deg of the prime meridian (open sea south of Ghana)",
                   f"lat/lon in radians instead of degrees (as radians the first fix is "
                   f"{lat:.6f}, {lon:.6f} deg)")
