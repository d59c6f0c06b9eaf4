"""Bring your own data: read ROS bags, u-blox UBX, NMEA, RTKLIB .pos and i2Nav text logs into
the package's arrays (datafiles.ImuData, datafiles.GnssData), on one time base.

    from ins_gnss import sources
    data = sources.load(["drive.bag"], time_base="gps-tow")
    summary = pipeline.navigate(config, data.imu, data.gnss)        # no CSV step

One module per source family (rosbag, ublox, nmea, rtklib, i2nav), each returning a
streams.Source; timebase.py holds GPS time, leap seconds and week rollover, axes.py the axis
conversions (ROS forward-left-up to our forward-right-down, ENU to NED). `ins-gnss convert`
(ins_gnss/convert.py) writes what `load` returns as the contract's CSV files.

Time bases (`time_base`, `ins-gnss convert --time-base`): 'gps-tow' GPS seconds of week (the
default for UBX, NMEA, RTKLIB and i2Nav sources), 'unix' UTC seconds since 1970 (the default for
ROS bags, as stamped), 'gps' GPS seconds since 1980-01-06. Default: the base of the source
that gives the IMU (else the GNSS). Streams from several sources end on the one base; sources
whose clocks do not overlap are refused.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import datafiles
from ..config import parse_config
from ..errors import InputError
from . import i2nav, nmea, rosbag, rtklib, ublox
from .streams import Source
from .timebase import TIME_BASES, with_week

KINDS = ("rosbag", "ubx", "nmea", "rtklib") + i2nav.KINDS


def detect_kind(path: Path) -> str:
    """The source family of a path, from its suffix or its first bytes."""
    if not path.exists():
        raise InputError(f"{path}: file not found")
    if rosbag.is_bag(path):
        return "rosbag"
    if path.is_dir():
        raise InputError(f"{path}: a folder that is not a ROS 2 bag (no metadata.yaml)")
    if ublox.is_ubx(path):
        return "ubx"
    if rtklib.is_pos(path):
        return "rtklib"
    if nmea.is_nmea(path):
        return "nmea"
    kind = i2nav.detect(path)
    if kind is not None:
        return kind
    raise InputError(f"{path}: unknown source type (expected a ROS bag (.bag, .db3, .mcap or a "
                     "bag folder), u-blox .ubx, NMEA, RTKLIB .pos, or i2Nav text; prefix "
                     "imu:, gnss: or truth: for i2Nav files)")


def read_source(spec, kind=None, imu_topic=None, gnss_topic=None, velocity_topic=None,
                odometer_topic=None, imu_axes="flu", leap=None, nmea_velocity=True,
                nmea_velocity_sigma=None) -> Source:
    """One source as read (its own time tags); `spec` may carry an i2Nav prefix (imu:PATH)."""
    prefixed, text = i2nav.parse_kind(str(spec))
    path = Path(text)
    kind = kind or prefixed or detect_kind(path)
    if not path.exists():
        raise InputError(f"{path}: file not found")
    if kind == "rosbag":
        return rosbag.read(path, imu_topic, gnss_topic, velocity_topic, odometer_topic,
                           imu_axes, leap)
    if kind == "ubx":
        return ublox.read(path, leap)
    if kind == "nmea":
        return nmea.read(path, leap, nmea_velocity, nmea_velocity_sigma)
    if kind == "rtklib":
        return rtklib.read(path, leap)
    if kind in i2nav.KINDS:
        return i2nav.read(path, kind)
    raise InputError(f"{path}: unknown source kind {kind!r} (known: {', '.join(KINDS)})")


@dataclass
class Loaded:
    """Everything the sources gave, on one time base (s): imu (datafiles.ImuData) with `imu_form` and
    its file columns `imu_columns` (rates or increments as the source gave them), gnss
    (datafiles.GnssData) with `gnss_extra` columns, odometer / truth ({column: array}) or None."""
    time_base: str
    sources: list
    imu: datafiles.ImuData | None = None
    imu_form: str | None = None
    imu_columns: dict | None = None
    gnss: datafiles.GnssData | None = None
    gnss_extra: dict = field(default_factory=dict)
    odometer: dict | None = None
    truth: dict | None = None
    lever_arm_b: np.ndarray | None = None
    imu_noise: dict = field(default_factory=dict)
    gnss_defaults_used: list = field(default_factory=list)


def _one(sources, attr, what):
    found = [(s, getattr(s, attr)) for s in sources if getattr(s, attr) is not None]
    if len(found) > 1:
        raise InputError(f"{found[0][0].path} and {found[1][0].path}: both give {what}; "
                         "convert one of them at a time")
    return found[0] if found else (None, None)


def load(specs, time_base=None, gps_week=None, leap=None, **options) -> Loaded:
    """Read the sources and put their streams on one time base (module docstring). `options`
    go to read_source (imu_topic, gnss_topic, velocity_topic, odometer_topic, imu_axes,
    nmea_velocity, nmea_velocity_sigma). Raises InputError for unreadable sources and clocks that do not overlap."""
    if time_base is not None and time_base not in TIME_BASES:
        raise InputError(f"--time-base: expected one of {', '.join(TIME_BASES)}, got {time_base!r}")
    sources = [read_source(s, leap=leap, **options) for s in specs]
    if not sources:
        raise InputError("no source given")
    (imu_src, imu_s), (gnss_src, gnss_s) = _one(sources, "imu", "IMU data"), _one(sources, "gnss", "GNSS fixes")
    (odo_src, odo_s), (truth_src, truth_s) = (_one(sources, "odometer", "odometer data"),
                                              _one(sources, "truth", "a trajectory"))
    if imu_s is None and gnss_s is None and odo_s is None and truth_s is None:
        raise InputError(f"{sources[0].path}: no IMU, GNSS, odometer or trajectory data")
    base = time_base or (imu_src or gnss_src or odo_src or truth_src).natural_base
    streams = [s for s in (imu_s, gnss_s, odo_s, truth_s) if s is not None]
    if gps_week is not None:
        for s in streams:
            s.times = with_week(s.times, gps_week)
    weeks = [int(s.times.week[0]) for s in streams if s.times.week is not None and len(s.times)]
    week0 = min(weeks) if weeks else None
    out = Loaded(base, sources)
    if imu_s is not None:
        _set_imu(out, imu_src, imu_s, imu_s.times.seconds(base, week0))
    if gnss_s is not None:
        _set_gnss(out, gnss_src, gnss_s, gnss_s.times.seconds(base, week0))
    if odo_s is not None:
        t = odo_s.times.seconds(base, week0)
        datafiles.check_time(odo_src.path, t, "odometer time")
        out.odometer = {"time": t, "speed": odo_s.speed}
    if truth_s is not None:
        t = truth_s.times.seconds(base, week0)
        out.truth = {"time": t, **truth_s.columns}
    out.lever_arm_b = next((s.lever_arm_b for s in sources if s.lever_arm_b is not None), None)
    _check_overlap(out, imu_src, gnss_src, odo_src)
    return out


def _set_imu(out: Loaded, src: Source, stream, time):
    """datafiles.ImuData from a stream (rates -> increments over (t_{k-1}, t_k], as datafiles.read_imu)."""
    if len(time) < 2:
        raise InputError(f"{src.path}: needs at least 2 IMU samples, found {len(time)}")
    datafiles.check_time(src.path, time, "IMU time")
    dt = np.diff(time, prepend=2 * time[0] - time[1])
    names = datafiles.IMU_RATE_COLUMNS if stream.form == "rates" else datafiles.IMU_INCREMENT_COLUMNS
    datafiles.check_imu_units(src.path, stream.form, names, stream.a, stream.b, dt)
    if stream.form == "rates":
        dtheta, dv = stream.a * dt[:, None], stream.b * dt[:, None]
    else:
        dtheta, dv = stream.a, stream.b
    out.imu = datafiles.ImuData(src.path, time, dtheta, dv, stream.form)
    out.imu_form = stream.form
    out.imu_columns = {names[0]: time, **{n: stream.a[:, i] for i, n in enumerate(names[1:4])},
                       **{n: stream.b[:, i] for i, n in enumerate(names[4:7])}}
    out.imu_noise = dict(stream.noise)


def _set_gnss(out: Loaded, src: Source, stream, time):
    """datafiles.GnssData; sigmas the source leaves unknown (NaN) take the config defaults."""
    datafiles.check_time(src.path, time, "GNSS time")
    defaults = parse_config({}, "defaults").gnss
    sigma, sigma_vel = stream.sigma_ned, stream.sigma_vel
    if sigma is not None and np.isnan(sigma).any():
        sigma = np.where(np.isnan(sigma), [defaults.sigma_horizontal, defaults.sigma_horizontal,
                                           defaults.sigma_vertical], sigma)
        out.gnss_defaults_used.append("position sigma")
    if sigma_vel is not None and np.isnan(sigma_vel).any():
        sigma_vel = np.where(np.isnan(sigma_vel), defaults.sigma_velocity, sigma_vel)
        out.gnss_defaults_used.append("velocity sigma")
    for block, what in ((sigma, "position sigma"), (sigma_vel, "velocity sigma")):
        if block is not None and np.any(block <= 0):
            k = int(np.argwhere(block <= 0)[0][0])
            raise InputError(f"{src.path}: fix {k + 1}: {what} {block[k].tolist()} must be > 0")
    out.gnss = datafiles.GnssData(src.path, time, stream.lat, stream.lon, stream.height, sigma,
                           stream.vel_ned, sigma_vel)
    out.gnss_extra = dict(stream.extra)


def _span(t):
    return f"{t[0]:.3f} .. {t[-1]:.3f} s"


def _check_overlap(out: Loaded, imu_src, gnss_src, odo_src):
    """The IMU and the GNSS (and odometer) clocks must share some time."""
    if out.imu is None:
        return
    t = out.imu.time
    for data, src, what in ((out.gnss, gnss_src, "GNSS"), (out.odometer, odo_src, "odometer")):
        if data is None:
            continue
        u = data.time if hasattr(data, "time") else data["time"]
        if u[-1] < t[0] or u[0] > t[-1]:
            where = (str(imu_src.path) if src is imu_src
                     else f"{imu_src.path} and {src.path}")
            raise InputError(f"{where}: the IMU and {what} clocks do not overlap "
                             f"({out.time_base}: IMU {_span(t)}, {what} {_span(u)}); "
                             "are both on the same time base?")
