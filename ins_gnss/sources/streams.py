"""What a source reader returns before the time base is chosen: streams tagged with GpsTime.

Every reader (rosbag, ublox, nmea, rtklib, i2nav) returns one `Source`; `ins_gnss.sources.load`
puts the streams of all the sources given on one time base and builds datafiles.ImuData / datafiles.GnssData.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from .timebase import GpsTime

# Velocity 1-sigma written for a fix whose source gives no velocity while others do (the GNSS
# CSV's velocity block is all rows or none): with R = (1000 m/s)^2 such a row carries no
# velocity information (Kalman gain ~ 1e-7 for the 0.1 m/s velocities of a running filter).
NO_VELOCITY_SIGMA = 1000.0      # m/s


@dataclass
class ImuStream:
    """IMU samples: `a` gyro (rad/s) or angle increments (rad), `b` accelerometer (m/s^2) or
    velocity increments (m/s), both (n, 3) in body FRD; form 'rates' or 'increments'.
    `noise`: {'gyro_arw': deg/sqrt(h), 'accel_vrw': m/s/sqrt(h)} where the source states it."""
    times: GpsTime
    a: np.ndarray
    b: np.ndarray
    form: str
    what: str = ""
    noise: dict = field(default_factory=dict)


@dataclass
class GnssStream:
    """Fixes at the antenna: lat, lon (deg), height (m, WGS-84 ellipsoid); sigma_ned (n, 3) m or
    None; vel_ned (n, 3) m/s or None with sigma_vel (n, 3) m/s or None; `extra` columns
    written beside the contract's (e.g. RTKLIB's Q flag), all (n,)."""
    times: GpsTime
    lat: np.ndarray
    lon: np.ndarray
    height: np.ndarray
    sigma_ned: np.ndarray | None = None
    vel_ned: np.ndarray | None = None
    sigma_vel: np.ndarray | None = None
    extra: dict = field(default_factory=dict)
    what: str = ""


@dataclass
class OdometerStream:
    """Wheel speed along the body x axis (m/s, signed: negative reversing)."""
    times: GpsTime
    speed: np.ndarray
    what: str = ""


@dataclass
class TruthStream:
    """A reference trajectory: lat, lon (deg), height (m), vel_n/e/d (m/s), roll/pitch/yaw (deg)."""
    times: GpsTime
    columns: dict
    what: str = ""


@dataclass
class Skipped:
    """The records a reader left out, in file order: (where, cause, detail) each, `where` the
    byte, line, message or epoch (as an error names it), `cause` one of the reader's fixed
    phrases ('bad checksum', 'truncated final message', ...) and `detail` what was there.
    Nothing a source holds is dropped without an entry: `ins-gnss convert` counts them by cause
    on its summary and lists them one by one in convert.log."""
    records: list = field(default_factory=list)

    def add(self, where: str, cause: str, detail: str = "") -> None:
        self.records.append((where, cause, detail))

    def __len__(self) -> int:
        return len(self.records)

    def counts(self) -> dict:
        """{cause: number of records}, causes in the order first met."""
        out = {}
        for _, cause, _ in self.records:
            out[cause] = out.get(cause, 0) + 1
        return out

    def summary(self) -> str:
        """'nothing skipped', or '3 skipped: bad checksum x2, truncated final message x1'."""
        if not self.records:
            return "nothing skipped"
        causes = ", ".join(f"{cause} x{n}" for cause, n in self.counts().items())
        return f"{len(self.records)} skipped: {causes}"


@dataclass
class Source:
    """One source file (or bag) as read: its streams, the time base its own tags use
    ('unix' for ROS bags, 'gps-tow' for the others), the lever arm (m, body FRD, IMU to antenna)
    where the source tells it, lines describing what was found, and the records left out
    (`skipped`)."""
    path: Path
    kind: str
    natural_base: str
    imu: ImuStream | None = None
    gnss: GnssStream | None = None
    odometer: OdometerStream | None = None
    truth: TruthStream | None = None
    lever_arm_b: np.ndarray | None = None
    notes: list = field(default_factory=list)
    skipped: Skipped = field(default_factory=Skipped)

    def streams(self):
        return [s for s in (self.imu, self.gnss, self.odometer, self.truth) if s is not None]


def file_head(path, size=4096) -> bytes:
    """The first `size` bytes of a file (b"" when it cannot be read), for telling formats apart."""
    try:
        with open(path, "rb") as fh:
            return fh.read(size)
    except OSError:
        return b""


def strictly_increasing(path, times: GpsTime, lines):
    """Check that the tags increase (the CSV contract): name the line (lines[k]: the file
    line of tag k) where the time first repeats or goes backwards."""
    absolute = times.seconds("gps-tow")
    dt = np.diff(absolute)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        verb = "repeats" if dt[k - 1] == 0 else "goes backwards"
        raise InputError(f"{path}: line {lines[k]}: time {verb} ({absolute[k]!r} s after "
                         f"{absolute[k - 1]!r} s)")


def drop_repeats(times: GpsTime, *arrays, skipped: Skipped | None = None, where=None):
    """Keep the first of samples whose tags repeat exactly (a logger writing a message twice);
    returns (times, arrays..., number dropped). Each dropped sample is added to `skipped`
    (cause 'repeated time tag'), named by where(k) (k: its index; default 'sample k+1')."""
    absolute = times.seconds("gps-tow")
    keep = np.concatenate([[True], np.diff(absolute) != 0])
    dropped = int(np.count_nonzero(~keep))
    if not dropped:
        return (times, *arrays, 0)
    if skipped is not None:
        for k in np.flatnonzero(~keep).tolist():
            skipped.add(where(k) if where is not None else f"sample {k + 1}",
                        "repeated time tag", f"{absolute[k]:.3f} s of week, as the one before")
    week = None if times.week is None else times.week[keep]
    kept = GpsTime(week, times.tow[keep], times.source, times.leap)
    return (kept, *[None if a is None else a[keep] for a in arrays], dropped)
