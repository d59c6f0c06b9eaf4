"""Self-alignment: the initial roll, pitch and yaw from the data, without [initial] attitude.

Conventions: body b is FRD, local navigation n is NED, C_b^n = Rz(yaw) Ry(pitch) Rx(roll)
(frames.euler_to_dcm). The level frame h is n rotated by yaw about down: C_b^h = Ry(pitch) Rx(roll),
C_b^n = Rz(yaw) C_b^h. SI inside: rad, rad/s, m/s^2, s. Over an alignment (seconds to minutes,
metres of travel) t and n differ by < 1e-5 rad, so t is not distinguished from n here.

Paths chosen by `align`:

1. Stationary start (`detect_stationary` finds >= min_stationary s at rest from the first row):
   * levelling (`level`) from the mean specific force over the period; roll/pitch hold over the
     whole period (the vehicle does not rotate while parked), in particular at its first row;
   * yaw by gyrocompassing (`gyrocompass`) when `can_gyrocompass` says the gyro is good enough
     (then yaw also holds over the whole period), else
   * yaw = GNSS course over ground at the first epoch after the period with horizontal speed
     > 3 m/s (`yaw_from_gnss`): that yaw holds at THAT epoch (t_yaw), not at the period. The
     caller carries it back to the start by mechanizing the IMU samples in between (bias-corrected
     with `AlignmentResult.gyro_bias_b`): yaw(t0) = yaw(t_yaw) - (gyro yaw change t0 -> t_yaw).
2. Start in motion: roll/pitch by *motion levelling* (`motion_level`) over the first few seconds
   that have GNSS: the specific force rotated into the body frame at the span start with the gyro
   increments, minus the GNSS-measured mean acceleration; roll/pitch hold at the span start.
   Yaw = GNSS course (holds at t_yaw, as above).

The result states explicitly when each angle holds (roll_pitch_time, yaw_time).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d

from . import earth, frames
from .config import ImuConfig
from .errors import InputError
from .frames import wrap_pi
from .stationary import (ACCEL_SHIFT_FLOOR, ACCEL_VARIATION_FLOOR, GNSS_REST_SPEED,  # noqa: F401
                         GYRO_SHIFT_FLOOR, GYRO_VARIATION_FLOOR, K_SIGMA, MIN_STATIONARY, SMOOTHING,
                         StationaryPeriod, detect_stationary, stationary_thresholds)
from .stationary import intervals as _intervals, period as _period
from .units import DEG, DEG_PER_S  # noqa: F401 (alignment.DEG_PER_S)
from .units import STANDARD_GRAVITY as G_NOMINAL   # m/s^2: accelerometer errors -> angles

# GNSS course defaults
SPEED_THRESHOLD = 3.0                     # m/s
SIDESLIP_STD = 2.0 * DEG                  # rad, car: sideslip/crab and lever-arm allowance
TIMING_STD = 0.1                          # s, IMU-GNSS time-tag uncertainty (times the course rate)
COURSE_BASELINE = 1.0                     # s, fix spacing for course from positions
MIN_COURSE_YAW_STD = 5.0 * DEG            # rad, floor of the yaw sigma given to the filter

# motion levelling defaults
MOTION_SPAN = 4.0                         # s
MOTION_ALLOWANCE = 1.0 * DEG              # rad, vibration, lever arm, time sync, non-rigid mount
MAX_GYROCOMPASS_STD = 3.0                 # deg
GRAVITY_MODEL_STD = 5e-4                  # m/s^2, normal gravity vs true (anomalies ~50 mGal)


def level(f_mean_b):
    """(roll, pitch) in rad from the mean specific force f (m/s^2, body FRD) of a vehicle at rest.

    At rest f_ib^b = -C_n^b g^n = g (sin pitch, -sin roll cos pitch, -cos roll cos pitch), so

        roll = atan2(-f_y, -f_z),      pitch = atan2(f_x, sqrt(f_y^2 + f_z^2)).
    """
    fx, fy, fz = (float(v) for v in f_mean_b)
    return math.atan2(-fy, -fz), math.atan2(fx, math.hypot(fy, fz))


def _accel_bias_total(noise: ImuConfig):
    """1-sigma accelerometer bias (m/s^2): turn-on and Gauss-Markov parts in quadrature."""
    return math.hypot(noise.accel_bias_std, noise.accel_bias_markov_std)


def _gyro_bias_total(noise: ImuConfig):
    """1-sigma gyro bias (rad/s): turn-on and Gauss-Markov parts in quadrature."""
    return math.hypot(noise.gyro_bias_std, noise.gyro_bias_markov_std)


def leveling_std(noise: ImuConfig, duration):
    """1-sigma (rad) of roll and pitch from levelling over `duration` s:

        sigma = sqrt(sigma_ba^2 + S_a / T) / g

    sigma_ba (m/s^2): the accelerometer bias (turn-on and Gauss-Markov 1-sigma in quadrature), a
    horizontal bias b being indistinguishable from a tilt b/g; S_a / T: the white noise (VRW^2,
    (m/s)^2/s) averaged over T s. The bias term dominates for any duration over a second.
    """
    return math.sqrt(_accel_bias_total(noise) ** 2 + noise.accel_psd / duration) / G_NOMINAL


def C_b_h(roll, pitch):
    """C_b^h = Ry(pitch) Rx(roll): body to the level frame (NED axes turned by yaw about down)."""
    return frames.euler_to_dcm(roll, pitch, 0.0)


# -------------------------------------------------------------------------------- gyrocompassing
def gyrocompass(omega_mean_b, roll, pitch, lat_rad):
    """Yaw (rad, [0, 2 pi)) from the mean angular rate at rest (rad/s, body) and roll/pitch (rad).

    At rest omega_ib^b = C_n^b omega_ie^n with omega_ie^n = Omega (cos L, 0, -sin L). In the level
    frame, omega^h = C_b^h omega_ib^b = Rz(yaw)^T omega_ie^n = Omega (cos L cos yaw,
    -cos L sin yaw, -sin L), hence

        yaw = atan2(-omega^h_y, omega^h_x).

    Only the direction of the horizontal component is used; lat_rad (rad) is checked: at the
    poles (|cos L| < 1e-3) there is no horizontal Earth rate and ValueError is raised.
    """
    if abs(math.cos(lat_rad)) < 1e-3:
        raise ValueError(f"lat_rad: {lat_rad!r} rad is at a pole, gyrocompassing is impossible")
    omega_h = C_b_h(roll, pitch) @ np.asarray(omega_mean_b, dtype=float)
    return math.atan2(-omega_h[1], omega_h[0]) % (2.0 * math.pi)


def gyrocompass_std(noise: ImuConfig, duration, lat_rad):
    """1-sigma (rad) of the gyrocompass yaw over `duration` s at latitude lat_rad (rad):

        sigma^2 = (sigma_bg^2 + S_g / T) / (Omega cos L)^2 + (sigma_level tan L)^2

    sigma_bg (rad/s): gyro bias (turn-on and Gauss-Markov in quadrature), S_g = ARW^2 (rad^2/s),
    Omega = 7.292115e-5 rad/s; the second term is the vertical Earth rate Omega sin L leaking
    into the horizontal through the levelling error sigma_level (`leveling_std`). E.g. a MEMS gyro
    of 10 deg/h at 35 deg: 10 / (15.04 cos 35 deg) = 0.81 rad.
    """
    horizontal = earth.OMEGA_IE * abs(math.cos(lat_rad))
    if horizontal == 0.0:
        return math.inf
    gyro = (_gyro_bias_total(noise) ** 2 + noise.gyro_psd / duration) / horizontal ** 2
    tilt = (leveling_std(noise, duration) * math.tan(lat_rad)) ** 2
    return math.sqrt(gyro + tilt)


def can_gyrocompass(noise: ImuConfig, duration, lat_rad, max_std_deg=MAX_GYROCOMPASS_STD):
    """True when gyrocompass_std(noise, duration, lat_rad) <= max_std_deg (deg, default 3):
    gyrocompassing is then better than a GNSS course (~2-5 deg) and needs no motion. In practice
    it needs a gyro bias below ~0.5 deg/h at mid latitudes (tactical to navigation grade)."""
    return gyrocompass_std(noise, duration, lat_rad) <= max_std_deg * DEG


# ----------------------------------------------------------------------------------- GNSS course
@dataclass(frozen=True)
class CourseSeries:
    """Course over ground per epoch: time (s), course (rad, from north, clockwise, [0, 2 pi)),
    horizontal speed (m/s), course_std (rad, 1-sigma from the GNSS noise only), source
    ('velocity' or 'positions')."""
    time: np.ndarray
    course: np.ndarray
    speed: np.ndarray
    course_std: np.ndarray
    source: str


def _perpendicular_sigma(sigma_n, sigma_e, course):
    """1-sigma of a NED error across the track: sqrt((sigma_n sin c)^2 + (sigma_e cos c)^2)."""
    return np.hypot(sigma_n * np.sin(course), sigma_e * np.cos(course))


def course_over_ground(gnss, baseline=COURSE_BASELINE, sigma_velocity=0.2, sigma_position=2.0):
    """Course over ground chi = atan2(v_E, v_N) (rad) at every usable epoch of `gnss`
    (datafiles.GnssData: time s, lat/lon deg, height m, sigma_ned m, vel_ned m/s, sigma_vel m/s).

    * With velocity columns: v from the columns; sigma_chi = sigma_perp(v) / |v_h|, sigma_perp
      the velocity 1-sigma across the track (sigma_vel, or sigma_velocity m/s when absent).
    * Without: v = (r_j - r_k) / (t_j - t_k) for fix pairs ~`baseline` s apart (the first fix
      at least baseline - 1 ms later, pairs over 2 baseline apart are skipped: outages), r_j in
      the local NED frame of fix k (pymap3d.geodetic2ned), the epoch being the midpoint;
      sigma_perp = sqrt(sigma_perp,k^2 + sigma_perp,j^2) / (t_j - t_k) from sigma_ned (or
      sigma_position m). Conservative: much of a fix's error is common to fixes 1 s apart.
    """
    time = np.asarray(gnss.time, dtype=float)
    if gnss.vel_ned is not None:
        v = np.asarray(gnss.vel_ned, dtype=float)
        course = np.arctan2(v[:, 1], v[:, 0]) % (2.0 * math.pi)
        speed = np.hypot(v[:, 0], v[:, 1])
        sv = (np.asarray(gnss.sigma_vel, dtype=float) if gnss.sigma_vel is not None
              else np.full((time.size, 3), sigma_velocity))
        perp = _perpendicular_sigma(sv[:, 0], sv[:, 1], course)
        with np.errstate(divide="ignore"):
            std = np.where(speed > 0, perp / np.maximum(speed, 1e-300), np.inf)
        return CourseSeries(time, course, speed, std, "velocity")
    j = np.searchsorted(time, time + baseline - 1e-3)
    ok = j < time.size
    k, j = np.flatnonzero(ok), j[ok]
    span = time[j] - time[k]
    keep = span <= 2.0 * baseline
    k, j, span = k[keep], j[keep], span[keep]
    north, east, _ = pymap3d.geodetic2ned(gnss.lat[j], gnss.lon[j], gnss.height[j],
                                          gnss.lat[k], gnss.lon[k], gnss.height[k])
    vn, ve = np.asarray(north, float) / span, np.asarray(east, float) / span
    course = np.arctan2(ve, vn) % (2.0 * math.pi)
    speed = np.hypot(vn, ve)
    sp = (np.asarray(gnss.sigma_ned, dtype=float) if gnss.sigma_ned is not None
          else np.full((time.size, 3), sigma_position))
    perp = np.hypot(_perpendicular_sigma(sp[k, 0], sp[k, 1], course),
                    _perpendicular_sigma(sp[j, 0], sp[j, 1], course)) / span
    with np.errstate(divide="ignore"):
        std = np.where(speed > 0, perp / np.maximum(speed, 1e-300), np.inf)
    return CourseSeries(0.5 * (time[k] + time[j]), course, speed, std, "positions")


def course_at(gnss, t, baseline=COURSE_BASELINE, sigma_velocity=0.2, sigma_position=2.0):
    """(time, course rad, speed m/s, course_std rad) of the course epoch nearest to t (s)."""
    series = course_over_ground(gnss, baseline, sigma_velocity, sigma_position)
    if series.time.size == 0:
        raise ValueError("gnss: no epoch to compute a course from")
    k = int(np.argmin(np.abs(series.time - t)))
    return (float(series.time[k]), float(series.course[k]), float(series.speed[k]),
            float(series.course_std[k]))


def yaw_from_gnss(gnss, speed_threshold=SPEED_THRESHOLD, sideslip_std=SIDESLIP_STD, after=None,
                  baseline=COURSE_BASELINE, timing_std=TIMING_STD, sigma_velocity=0.2,
                  sigma_position=2.0):
    """(time s, yaw rad in [0, 2 pi), yaw_std rad) from the GNSS course over ground at the first
    epoch (at or after `after` s, if given) whose horizontal speed exceeds speed_threshold (m/s),
    or None if there is none. Course from `course_over_ground` (velocity columns, else position
    differences `baseline` s apart).

    Assumption: yaw = course chi, i.e. the vehicle moves along its body x axis (a car without
    sideslip; the antenna's lever-arm velocity is ignored). Hence

        sigma_yaw^2 = sigma_chi^2 + sigma_slip^2 + (chi_dot timing_std)^2

    sigma_chi from the GNSS noise, sigma_slip (default 2 deg) the sideslip/crab and lever-arm
    allowance of a car (too small for a boat or an aircraft in wind: pass a larger one), chi_dot
    (rad/s) the course rate to the next epoch (its noise part, sigma_chi,k^2 + sigma_chi,k+1^2,
    subtracted from the squared change) times the IMU-GNSS time-tag uncertainty (0.1 s).
    The yaw holds at the returned time only.
    """
    series = course_over_ground(gnss, baseline, sigma_velocity, sigma_position)
    valid = (series.speed > speed_threshold) & np.isfinite(series.course_std)
    if after is not None:
        valid &= series.time >= after
    hits = np.flatnonzero(valid)
    if hits.size == 0:
        return None
    k = int(hits[0])
    rate2 = 0.0                                  # squared course rate beyond its noise
    if k + 1 < series.time.size and series.speed[k + 1] > 0.5 * speed_threshold:
        step = series.time[k + 1] - series.time[k]
        rate2 = max(0.0, (float(wrap_pi(series.course[k + 1] - series.course[k])) ** 2
                          - series.course_std[k] ** 2 - series.course_std[k + 1] ** 2)) / step ** 2
    std = math.sqrt(series.course_std[k] ** 2 + sideslip_std ** 2 + rate2 * timing_std ** 2)
    return float(series.time[k]), float(series.course[k]), std


# ------------------------------------------------------------------------------ motion levelling
def _gnss_velocity_at(gnss, t):
    """Antenna velocity (local NED, m/s) at t by linear interpolation of the velocity columns."""
    v = np.asarray(gnss.vel_ned, dtype=float)
    return np.array([np.interp(t, gnss.time, v[:, i]) for i in range(3)])


def gnss_mean_acceleration(gnss, t0, t1, sigma_velocity=0.2, sigma_position=2.0):
    """Mean acceleration a_n = (v(t1) - v(t0)) / (t1 - t0) (m/s^2, local NED) and its 1-sigma
    (m/s^2, per axis). With velocity columns: v interpolated at t0, t1, sigma = sqrt(2) sigma_v /
    (t1 - t0). Without: a least-squares quadratic r(tau) = r0 + v0 tau + a tau^2 / 2 through the
    fixes in [t0, t1] (NED of the first fix), sigma from its covariance with sigma_ned (or
    sigma_position m). None if fewer than 3 fixes."""
    span = t1 - t0
    if gnss.vel_ned is not None:
        a = (_gnss_velocity_at(gnss, t1) - _gnss_velocity_at(gnss, t0)) / span
        sv = (np.asarray(gnss.sigma_vel, dtype=float).max(axis=0) if gnss.sigma_vel is not None
              else np.full(3, sigma_velocity))
        return a, math.sqrt(2.0) * sv / span
    sel = np.flatnonzero((gnss.time >= t0) & (gnss.time <= t1))
    if sel.size < 3:
        return None
    k0 = sel[0]
    r = np.column_stack([np.asarray(c, float) for c in pymap3d.geodetic2ned(
        gnss.lat[sel], gnss.lon[sel], gnss.height[sel],
        gnss.lat[k0], gnss.lon[k0], gnss.height[k0])])
    tau = gnss.time[sel] - t0
    A = np.column_stack([np.ones_like(tau), tau, 0.5 * tau * tau])
    coef, *_ = np.linalg.lstsq(A, r, rcond=None)
    sp = (np.asarray(gnss.sigma_ned, dtype=float)[sel].max(axis=0) if gnss.sigma_ned is not None
          else np.full(3, sigma_position))
    return coef[2], sp * math.sqrt(np.linalg.inv(A.T @ A)[2, 2])


def motion_level(time, dtheta_b, dv_b, i0, i1, a_n=None, yaw=0.0):
    """(roll, pitch) in rad of the body at row i0's time from the rows i0+1..i1-1 of a moving vehicle.

    Each increment dv_k is rotated into the body frame b0 of row i0 with the gyro increments
    (C_{b_k}^{b0} = prod exp([dtheta x]), Earth and transport rates neglected over seconds), so

        F = sum C_{b_k}^{b0} dv_k / T = C_n^{b0} (a_n - g^n)

    with a_n the mean acceleration over the span (m/s^2, local NED, e.g. from GNSS; None = 0) and
    g^n = (0, 0, g). In the level frame a_h = Rz(yaw)^T a_n (yaw rad, e.g. the GNSS course), and
    roll/pitch solve  level(F - C_h^{b0}(roll, pitch) a_h)  by fixed-point iteration (contraction
    ~ |a| / g). Rotation compensation removes the error of roll/pitch changes during the span.
    """
    C = np.eye(3)
    total = np.zeros(3)
    duration = 0.0
    for k in range(i0 + 1, i1):
        phi = dtheta_b[k]
        half = frames.rotation_matrix(0.5 * phi)     # mid-interval attitude for dv
        total += C @ half @ dv_b[k]
        C = C @ frames.rotation_matrix(phi)
        duration += time[k] - time[k - 1]
    F = total / duration
    roll, pitch = level(F)
    if a_n is None:
        return roll, pitch
    c, s = math.cos(yaw), math.sin(yaw)
    a_h = np.array([c * a_n[0] + s * a_n[1], -s * a_n[0] + c * a_n[1], a_n[2]])
    for _ in range(6):
        roll, pitch = level(F - C_b_h(roll, pitch).T @ a_h)
    return roll, pitch


# ----------------------------------------------------------------------------------- alignment
@dataclass(frozen=True)
class AlignmentResult:
    """The initial attitude found from the data.

    attitude (3,) rad roll, pitch, yaw (yaw in [0, 2 pi)) of the body relative to local NED;
    attitude_std (3,) rad 1-sigma. roll/pitch hold at roll_pitch_time (s) and the yaw at yaw_time
    (s); they differ when the yaw is a GNSS course: then the caller carries the yaw from yaw_time
    back to roll_pitch_time with the gyro increments. With a stationary period both angles hold
    over the whole period (the vehicle does not rotate), and roll_pitch_time is its first row.
    method: a one-line description. stationary: the period used, or None.

    gyro_bias_b (rad/s) and accel_bias_b (m/s^2), body axes, with 1-sigma gyro_bias_std and
    accel_bias_std, are optional by-products of a stationary period (None otherwise):
    * gyro: omega_mean - C_h^b (0, 0, -Omega sin L), i.e. the vertical Earth rate removed and the
      unknown horizontal one (yaw not from gyrocompassing) left in the sigma, Omega cos L / sqrt 2
      per level axis; not given when gyrocompassing (the horizontal bias is then in the yaw);
    * accel: (|f_mean| - g(L, h)) f_mean / |f_mean|, along the vertical only (horizontal bias
      cannot be told from tilt: its sigma stays the configured one).
    """
    attitude: np.ndarray
    attitude_std: np.ndarray
    roll_pitch_time: float
    yaw_time: float
    method: str
    stationary: StationaryPeriod | None = None
    gyro_bias_b: np.ndarray | None = None
    gyro_bias_std: np.ndarray | None = None
    accel_bias_b: np.ndarray | None = None
    accel_bias_std: np.ndarray | None = None

    def describe(self) -> str:
        r, p, y = (math.degrees(a) for a in self.attitude)
        sr, sp, sy = (math.degrees(a) for a in self.attitude_std)
        return (f"alignment: {self.method}; roll {r:.3f} +- {sr:.2f}, pitch {p:.3f} +- {sp:.2f} "
                f"deg at t={self.roll_pitch_time:.3f}; yaw {y:.2f} +- {sy:.2f} deg at "
                f"t={self.yaw_time:.3f}")


def gravity_magnitude(lat_rad, height=0.0):
    """|g| (m/s^2) of the package's gravity model (WGS-84 normal gravity) at (L, h)."""
    r_e = np.array(pymap3d.geodetic2ecef(math.degrees(lat_rad), 0.0, height))
    return float(np.linalg.norm(earth.gravity_ecef(r_e)))


def _trim_with_gnss(period, time, dt, dtheta_b, dv_b, gnss, rest_speed, min_duration):
    """End the period at the first GNSS velocity inside it with horizontal speed > rest_speed."""
    if period is None or gnss is None or gnss.vel_ned is None:
        return period
    v = np.asarray(gnss.vel_ned, dtype=float)
    inside = (gnss.time >= period.start_time - dt[0]) & (gnss.time <= period.end_time)
    fast = np.flatnonzero(inside & (np.hypot(v[:, 0], v[:, 1]) > rest_speed))
    if fast.size == 0:
        return period
    end = int(np.searchsorted(time, gnss.time[fast[0]], side="left"))
    if end < 2:
        return None
    trimmed = _period(time, dt, dtheta_b, dv_b, period.start_index, end)
    return trimmed if trimmed.duration >= min_duration else None


def _bias_estimates(period, roll, pitch, lat_rad, height, noise, gyrocompassed):
    C_h_b = C_b_h(roll, pitch).T
    f = period.f_mean_b
    g = gravity_magnitude(lat_rad, height)
    accel_bias = (np.linalg.norm(f) - g) * f / np.linalg.norm(f)
    white_a = math.sqrt(noise.accel_psd / period.duration)
    level_a = np.array([_accel_bias_total(noise), _accel_bias_total(noise),
                        math.hypot(white_a, GRAVITY_MODEL_STD)])
    accel_std = np.sqrt((C_h_b ** 2) @ (level_a ** 2))
    if gyrocompassed:
        return None, None, accel_bias, accel_std
    omega_ie_h = np.array([0.0, 0.0, -earth.OMEGA_IE * math.sin(lat_rad)])
    gyro_bias = period.omega_mean_b - C_h_b @ omega_ie_h
    horizontal = earth.OMEGA_IE * abs(math.cos(lat_rad)) / math.sqrt(2.0)
    level_std = np.array([horizontal, horizontal, 0.0])
    white_g = math.sqrt(noise.gyro_psd / period.duration)
    gyro_std = np.sqrt((C_h_b ** 2) @ (level_std ** 2) + white_g ** 2)
    return gyro_bias, gyro_std, accel_bias, accel_std


def align(imu, gnss, noise: ImuConfig, lat_rad=None, height=None, *, window=1.0,
          min_stationary=MIN_STATIONARY, rest_speed=GNSS_REST_SPEED,
          speed_threshold=SPEED_THRESHOLD, sideslip_std=SIDESLIP_STD,
          min_course_yaw_std=MIN_COURSE_YAW_STD, max_gyrocompass_std_deg=MAX_GYROCOMPASS_STD,
          motion_span=MOTION_SPAN, motion_allowance=MOTION_ALLOWANCE, sigma_velocity=0.2,
          sigma_position=2.0, detector_options=None) -> AlignmentResult:
    """Align from an IMU log (datafiles.ImuData) and GNSS fixes (datafiles.GnssData); see the module docstring.

    lat_rad (rad) and height (m) default to the first GNSS fix. Stationary path: the period of
    `detect_stationary` (window s, detector_options passed on), ended earlier by any GNSS velocity
    over rest_speed (m/s) inside it, must last >= min_stationary s. The GNSS-course yaw sigma is
    floored at min_course_yaw_std (5 deg) so that the filter is not over-confident while the
    vehicle turns and accelerates (yaw becomes observable then). Motion levelling uses the first
    motion_span s (4 s) that have GNSS, with sigma
    sqrt(sigma_ba^2 + sigma_a^2) / g (+) sigma_bg T / 2 (+) motion_allowance (1 deg),
    sigma_a the GNSS acceleration 1-sigma. Raises InputError when the yaw cannot be found
    (no gyrocompassing and the GNSS speed never exceeds speed_threshold).
    """
    time = np.asarray(imu.time, dtype=float)
    dth, dv = np.asarray(imu.dtheta_b, dtype=float), np.asarray(imu.dv_b, dtype=float)
    dt = _intervals(time)
    where = getattr(imu, "path", None) or "IMU"
    if lat_rad is None:
        lat_rad = math.radians(float(gnss.lat[0]))
    if height is None:
        height = float(gnss.height[0])
    course_kw = dict(speed_threshold=speed_threshold, sideslip_std=sideslip_std,
                     sigma_velocity=sigma_velocity, sigma_position=sigma_position)

    def no_yaw(why):
        return InputError(f"{where}: self-alignment failed: {why}, and GNSS speed never "
                          f"exceeds {speed_threshold:g} m/s (no course over ground); set "
                          "[initial] attitude")

    period = detect_stationary(time, dth, dv, noise, window=window, min_duration=min_stationary,
                               **(detector_options or {}))
    period = _trim_with_gnss(period, time, dt, dth, dv, gnss, rest_speed, min_stationary)

    if period is not None:
        roll, pitch = level(period.f_mean_b)
        s_level = leveling_std(noise, period.duration)
        gyro_ok = can_gyrocompass(noise, period.duration, lat_rad, max_gyrocompass_std_deg)
        biases = _bias_estimates(period, roll, pitch, lat_rad, height, noise, gyro_ok)
        head = f"levelling {period.duration:.1f} s"
        if gyro_ok:
            yaw = gyrocompass(period.omega_mean_b, roll, pitch, lat_rad)
            s_yaw = gyrocompass_std(noise, period.duration, lat_rad)
            method = (f"{head} + gyrocompassing: roll/pitch/yaw hold over the stationary "
                      f"period {period.start_time:.3f}..{period.end_time:.3f}")
            yaw_time = period.start_time
        else:
            found = yaw_from_gnss(gnss, after=period.end_time, **course_kw)
            if found is None:
                raise no_yaw(f"the gyro cannot gyrocompass (yaw 1-sigma "
                             f"{math.degrees(gyrocompass_std(noise, period.duration, lat_rad)):.1f}"
                             f" deg > {max_gyrocompass_std_deg:g} deg)")
            yaw_time, yaw, s_yaw = found
            s_yaw = max(s_yaw, min_course_yaw_std)
            method = (f"{head} + GNSS course at t={yaw_time:.3f}: roll/pitch hold over the "
                      f"stationary period {period.start_time:.3f}..{period.end_time:.3f}, "
                      f"yaw holds at t={yaw_time:.3f} only")
        return AlignmentResult(np.array([roll, pitch, yaw]), np.array([s_level, s_level, s_yaw]),
                               period.start_time, float(yaw_time), method, period, *biases)

    # In motion from the start.
    found = yaw_from_gnss(gnss, **course_kw)
    if found is None:
        raise no_yaw("the log starts in motion")
    yaw_time, yaw, s_yaw = found
    s_yaw = max(s_yaw, min_course_yaw_std)
    t0 = max(time[0], float(gnss.time[0]))
    i0 = int(np.searchsorted(time, t0, side="left"))
    i1 = int(np.searchsorted(time, time[i0] + motion_span, side="right"))
    i1 = min(max(i1, i0 + 2), time.size)
    if i1 - i0 < 2:
        raise InputError(f"{where}: self-alignment failed: too few IMU rows after the first "
                         "GNSS fix to level")
    t_start, t_end = float(time[i0]), float(time[i1 - 1])
    acc = gnss_mean_acceleration(gnss, t_start, t_end, sigma_velocity, sigma_position)
    a_n, s_a = (None, np.zeros(3)) if acc is None else acc
    roll, pitch = motion_level(time, dth, dv, i0, i1, a_n, yaw)
    span = t_end - t_start
    s_acc = math.sqrt(_accel_bias_total(noise) ** 2 + float(np.max(s_a[:2])) ** 2)
    s_level = math.sqrt((s_acc / G_NOMINAL) ** 2 + (_gyro_bias_total(noise) * span / 2) ** 2
                        + motion_allowance ** 2)
    compensation = ("uncompensated" if acc is None else
                    "GNSS acceleration from " + ("velocity" if gnss.vel_ned is not None
                                                 else "positions"))
    method = (f"in motion: levelling {span:.1f} s while moving (gyro-rotated, {compensation}) "
              f"at t={t_start:.3f} + GNSS course at t={yaw_time:.3f}: roll/pitch hold at "
              f"t={t_start:.3f}, yaw at t={yaw_time:.3f} only")
    return AlignmentResult(np.array([roll, pitch, yaw]), np.array([s_level, s_level, s_yaw]),
                           t_start, float(yaw_time), method, None)
