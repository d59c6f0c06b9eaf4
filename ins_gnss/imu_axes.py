"""Which way the IMU's axes point (plausibility layer 1, `imu_axes`): the mean specific force
of the first VERTICAL_WINDOW s against the gravity direction the [initial] attitude roll/pitch
give. Far off (AXES_OFF) while the axes read another way put it back (AXES_ON), the IMU's axes
are named with the [imu] mounting that undoes them:

* forward-left-up (y and z negated: ROS's REP 103 axes, the commonest mistake) when the IMU's
  x specific force follows the GNSS along-track acceleration (forward_slope about +1);
* backward-right-up (x and z negated) when it opposes it (about -1);
* a z axis negated alone (a left-handed frame, which no mounting undoes) when, x known, the
  turns put the centripetal force on the wrong side (_lateral_reversed);
* a hedged "z axis points up" when the motion cannot tell where x points.

Every such finding is a hint (decisive=False): it names the cause when the innovations fail
the run. Body axes are forward-right-down; C_imu_b is the configured mounting (x_b = C_imu_b
x_imu), and the mounting named is composed with it.
"""
from __future__ import annotations

import math

import numpy as np

from . import alignment, frames
from .datafiles import GnssData, ImuData
from .errors import Finding
from .imu_blocks import (BLOCK, MIN_LATERAL, MIN_SPEED, MIN_TURN_RATE, MIN_TURNS, MIN_WINDOWS,
                         TURN_SPAN, VERTICAL_WINDOW, _Blocks, _blocks, _vertical_rates)
from .units import DEG

# imu_axes
AXES_OFF = 60.0 * DEG      # measured gravity this far from the configured attitude's: wrong
AXES_ON = 20.0 * DEG       # ... and a reading of the axes this close explains it
MIN_ALONG_TRACK = 0.3      # m/s^2: spread of the GNSS along-track acceleration the slope needs
FLU = np.diag([1.0, -1.0, -1.0])   # forward-left-up <-> forward-right-down (roll 180 deg)
BRU = np.diag([-1.0, 1.0, -1.0])   # backward-right-up <-> forward-right-down (pitch 180 deg)


def forward_slope(b: _Blocks, gnss: GnssData) -> float | None:
    """Least-squares slope of the IMU's x specific force (m/s^2, block sums over spans of
    TURN_SPAN s) against the GNSS along-track acceleration (m/s^2, the speed's change over the
    same spans) while moving faster than MIN_SPEED: about +1 with x forward, -1 with x
    backward; None with fewer than MIN_WINDOWS spans or an acceleration spread below
    MIN_ALONG_TRACK."""
    series = alignment.course_over_ground(gnss)
    t, speed = series.time, series.speed
    inside = (t > b.time[0]) & (t < b.time[-1])
    t, speed = t[inside], speed[inside]
    if t.size < 2:
        return None
    q = np.searchsorted(t, t + TURN_SPAN - 1e-6)
    p = np.flatnonzero(q < t.size)
    q = q[p]
    span = t[q] - t[p]
    ok = (span <= 1.5 * TURN_SPAN) & (speed[p] > MIN_SPEED) & (speed[q] > MIN_SPEED)
    p, q, span = p[ok], q[ok], span[ok]
    if p.size < MIN_WINDOWS:
        return None
    along = (speed[q] - speed[p]) / span
    if not np.std(along) > MIN_ALONG_TRACK:
        return None
    cum = np.concatenate(([0.0], np.cumsum(b.dv[:, 0])))
    t_cum = np.concatenate(([b.time[0] - b.dt[0]], b.time))
    f_x = (np.interp(t[q], t_cum, cum) - np.interp(t[p], t_cum, cum)) / span
    slope, _ = np.polyfit(along, f_x, 1)
    return float(slope)


def _lateral_reversed(b: _Blocks) -> bool:
    """Do the IMU's turns put the centripetal force on the wrong side? In a turn it points to
    the side the vehicle turns to, so the lateral specific force (to the right of body x,
    _vertical_rates) and the yaw rate (about down) share their sign in right-handed axes with x
    forward; a mirrored frame (one axis negated) or x pointing backward gives opposite signs.
    True when over MIN_TURNS turning blocks and at least 80 % of them say so."""
    yaw_rate, lateral = _vertical_rates(b)
    omega = yaw_rate / b.dt
    turning = (np.abs(omega) > MIN_TURN_RATE) & (np.abs(lateral) > MIN_LATERAL)
    if turning.sum() < MIN_TURNS:
        return False
    return float(np.mean(lateral[turning] * omega[turning] < 0.0)) > 0.8


def _angle(a, b) -> float:
    """The angle (rad) between vectors a and b."""
    return math.atan2(float(np.linalg.norm(np.cross(a, b))), float(np.dot(a, b)))


def imu_axes(config, imu: ImuData, gnss: GnssData, blocks: _Blocks | None = None,
             C_imu_b=None) -> Finding | None:
    """The IMU's axes against the [initial] attitude roll/pitch (module docstring): a hint
    naming the axes and the [imu] mounting that undoes them (composed with the configured
    one, C_imu_b) when the mean specific force of the first VERTICAL_WINDOW s lies more than
    AXES_OFF from the configured gravity direction; None without an [initial] attitude."""
    if config.initial.attitude is None:
        return None
    b = blocks if blocks is not None else _blocks(imu, C_imu_b)
    if len(b.time) < 10:
        return None
    n = min(len(b.f), int(round(VERTICAL_WINDOW / BLOCK)))
    f = b.dv[:n].sum(axis=0) / b.dt[:n].sum()
    roll, pitch = float(config.initial.attitude[0]), float(config.initial.attitude[1])
    expected = np.array([math.sin(pitch), -math.sin(roll) * math.cos(pitch),
                         -math.cos(roll) * math.cos(pitch)])         # f_b / g at rest
    off = _angle(f, expected)
    if off <= AXES_OFF:
        return None
    mounted = " after the configured [imu] mounting" if np.any(config.imu.mounting) else ""
    what = (f"the accelerometers put gravity {math.degrees(off):.0f} deg from where the "
            "[initial] attitude roll/pitch put it (mean specific force of the first "
            f"{VERTICAL_WINDOW:g} s: {f[0]:.2f}, {f[1]:.2f}, {f[2]:.2f} m/s^2 in body "
            f"axes{mounted})")
    slope = forward_slope(b, gnss) if gnss is not None else None
    forward = None if slope is None else (1 if 0.5 < slope < 2.0 else
                                          -1 if -2.0 < slope < -0.5 else 0)
    C_old = np.eye(3) if C_imu_b is None else np.asarray(C_imu_b, float)

    def mounting_for(flip):
        angles = np.round(np.degrees(frames.dcm_to_euler(flip @ C_old)), 6)
        return ", ".join(f"{0.0 if abs(a) < 5e-7 else a:.6g}" for a in angles)

    z_up = _angle(FLU @ f, expected) < AXES_ON           # (BRU @ f is the same to first order)
    if z_up and forward in (1, -1) and _lateral_reversed(b) != (forward == -1):
        cols = "dtheta_z, dvel_z" if imu.form == "increments" else "gyro_z, accel_z"
        return Finding(str(imu.path), what + "; in turns the centripetal force is on the side "
                       "the gyros turn away from", "the IMU z axis alone looks negated (a "
                       "left-handed frame, which no [imu] mounting undoes): negate " + cols,
                       decisive=False)
    if z_up and forward in (1, -1):
        flip, name, negated = ((FLU, "forward-left-up", "y and z") if forward == 1
                               else (BRU, "backward-right-up", "x and z"))
        return Finding(str(imu.path), what, f"IMU axes look {name}: {negated} negated"
                       f"{mounted}; set [imu] mounting = [{mounting_for(flip)}]",
                       decisive=False, note=True)
    if z_up:
        return Finding(str(imu.path), what, f"the IMU z axis points up{mounted}: forward-left-up "
                       f"axes (y and z negated; [imu] mounting = [{mounting_for(FLU)}]) are the "
                       "usual reason, but the log's motion does not show which way its x axis "
                       "points", decisive=False)
    return Finding(str(imu.path), what, "IMU axes other than forward-right-down ([imu] "
                   "mounting) or a wrong [initial] attitude roll/pitch", decisive=False)
