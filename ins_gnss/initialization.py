"""Starting the navigation from logged data: where, when and in which state it begins.

The navigation starts at the first GNSS fix inside the IMU time range at or after the epoch where
the attitude is known (the position is only known from a fix). The attitude of
`[initial] attitude` holds at the first IMU row; without it the package aligns itself
(alignment.py: levelling over an initial stationary period, gyrocompassing or GNSS course, or
levelling in motion). Either way it is carried to the start by mechanizing the IMU samples in
between (and so is `[initial] velocity` when given).
Otherwise the start velocity comes from the first fix's velocity or, without velocity columns,
from a least-squares line through the fixes of the first seconds.

The start needs only the beginning of the IMU log: find_start may be given a head of the file
(complete=False), and raises NeedMoreImu when what it decides depends on rows beyond it (the
stationary period, the yaw epoch, the levelling span or the start fix at or past its end).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import alignment, frames
from .config import Config
from .errors import InputError
from .datafiles import GnssData, ImuData
from .navigator import InitialState
from .strapdown import NavState, Strapdown, end_state

VELOCITY_FIT_SPAN = 2.0          # s of fixes for the least-squares start velocity
ASSUMED_ACCELERATION = 1.0       # m/s^2, 1-sigma allowance for acceleration over that span


class NeedMoreImu(Exception):
    """find_start was given a head of the IMU log that ends too early to decide the start."""


START_MARGIN = 2.0               # s of IMU data needed past what the start looks at


@dataclass(frozen=True)
class Start:
    """The navigation's start: the initial state, the index of the first IMU sample to push
    (its interval straddles or begins at the start time), that sample's interval start, the
    tangential frame, the index of the first fix to push after the start fix, and the
    self-alignment result when the attitude was not configured."""
    initial: InitialState
    first_imu: int
    previous_imu_time: float
    frame: frames.TangentialFrame
    next_fix: int
    alignment: alignment.AlignmentResult | None = None


def fix_sigmas(config: Config, gnss: GnssData, k):
    """(sigma_ned, velocity or None, sigma_vel or None) of fix k, with the config's defaults
    where the file has no sigma columns: (3,) arrays for an index k, (m, 3) for a slice. Both
    sigmas are times [gnss] sigma_scale k (m, m/s): the fix's R is (k sigma)^2."""
    shape = np.shape(gnss.time[k]) + (3,)
    fixes = config.gnss
    scale = fixes.sigma_scale
    sigma = (gnss.sigma_ned[k] if gnss.sigma_ned is not None else np.broadcast_to(
        [fixes.sigma_horizontal, fixes.sigma_horizontal, fixes.sigma_vertical], shape))
    if scale != 1.0:
        sigma = sigma * scale
    if gnss.vel_ned is None or not fixes.use_velocity:
        return sigma, None, None
    sigma_v = (gnss.sigma_vel[k] if gnss.sigma_vel is not None
               else np.full(shape, fixes.sigma_velocity))
    if scale != 1.0:
        sigma_v = sigma_v * scale
    return sigma, gnss.vel_ned[k], sigma_v


def _fit_velocity(frame, gnss: GnssData, config: Config, k0: int):
    """Least-squares velocity (local NED, m/s) and its 1-sigma from the fixes of the first seconds."""
    t0 = gnss.time[k0]
    sel = np.flatnonzero((gnss.time >= t0) & (gnss.time <= t0 + VELOCITY_FIT_SPAN))
    if sel.size < 2:
        sel = np.arange(k0, min(k0 + 2, len(gnss)))
    if sel.size < 2:
        raise InputError(f"{gnss.path}: one GNSS fix only: the start velocity is unknown; "
                         "set [initial] velocity")
    r = frame.from_geodetic(gnss.lat[sel], gnss.lon[sel], gnss.height[sel])
    tau = gnss.time[sel] - t0
    A = np.column_stack((np.ones_like(tau), tau))
    coef, *_ = np.linalg.lstsq(A, r, rcond=None)
    sigma_p = np.array([fix_sigmas(config, gnss, k)[0] for k in sel]).max(axis=0)
    var_slope = np.linalg.inv(A.T @ A)[1, 1]
    span = tau[-1]
    sigma_v = np.sqrt(sigma_p ** 2 * var_slope + (ASSUMED_ACCELERATION * span) ** 2)
    C_t_n = frame.C_t_n(gnss.lat[k0], gnss.lon[k0])
    return C_t_n @ coef[1], sigma_v


def _mechanize_between(state: NavState, imu: ImuData, frame, t_end) -> NavState:
    """Carry `state` (at an IMU row time) to t_end with the IMU samples in between, the last one
    cut at t_end (constant rate within an interval)."""
    if t_end <= state.time:
        return state
    i = int(np.searchsorted(imu.time, state.time, side="right"))   # first interval after
    j = int(np.searchsorted(imu.time, t_end, side="right"))        # time[j-1] <= t_end < time[j]
    times, dth, dv = imu.time[i:j], imu.dtheta_b[i:j], imu.dv_b[i:j]
    if imu.time[j - 1] < t_end and j < len(imu):
        fraction = (t_end - imu.time[j - 1]) / (imu.time[j] - imu.time[j - 1])
        times = np.append(times, t_end)
        dth = np.vstack((dth, fraction * imu.dtheta_b[j]))
        dv = np.vstack((dv, fraction * imu.dv_b[j]))
    if not len(times):
        return state
    return end_state(state, Strapdown(frame).mechanize(state, times, dth, dv))


def _self_align(config: Config, imu: ImuData, gnss: GnssData, frame, C_n_t):
    """Attitude (C_b_t at an IMU row time t_ref), its 1-sigma (rad), bias estimates and the
    AlignmentResult, without [initial] attitude: alignment.align, with a GNSS-course yaw carried
    back from its own epoch to t_ref through the (bias-corrected) gyro increments."""
    found = alignment.align(imu, gnss, config.imu)
    t_ref = float(found.roll_pitch_time)
    roll, pitch, yaw = found.attitude
    b_g = found.gyro_bias_b if found.gyro_bias_b is not None else np.zeros(3)
    b_a = found.accel_bias_b if found.accel_bias_b is not None else np.zeros(3)
    std = np.array(found.attitude_std, float)
    C_b_t = C_n_t @ frames.euler_to_dcm(roll, pitch, yaw)
    if found.yaw_time > t_ref + _TIME_EPS:
        probe = NavState(t_ref, C_b_t, np.zeros(3), np.zeros(3), np.zeros(3), b_g)
        carried = _mechanize_between(probe, imu, frame, found.yaw_time)
        yaw_carried = frames.dcm_to_euler(C_n_t.T @ carried.C_b_t)[2]
        delta = (yaw - yaw_carried + np.pi) % (2.0 * np.pi) - np.pi
        C_b_t = C_n_t @ frames.euler_to_dcm(0.0, 0.0, delta) @ C_n_t.T @ C_b_t
        gyro_std = (found.gyro_bias_std if found.gyro_bias_std is not None
                    else np.full(3, config.imu.gyro_bias_std))
        std[2] = np.hypot(std[2], gyro_std.max() * (found.yaw_time - t_ref))
    biases = (b_a, found.accel_bias_std, b_g, found.gyro_bias_std)
    return t_ref, C_b_t, std, biases, found


_TIME_EPS = 1e-9


def find_start(config: Config, imu: ImuData, gnss: GnssData, complete=True,
               last_time=None) -> Start:
    """Choose the start epoch and build the initial state (see the module docstring).

    `imu` is the whole log, or with complete=False its first rows (NeedMoreImu when they do not
    suffice); last_time() gives the log's last time for the error message when the files do
    not overlap (default: the last row of `imu`)."""
    t_first, t_end = float(imu.time[0]), float(imu.time[-1])
    if not np.any((gnss.time >= t_first) & (gnss.time < t_end)):
        if not complete and np.any(gnss.time >= t_end):
            raise NeedMoreImu
        t_last = float(last_time()) if last_time is not None else t_end
        raise InputError(f"{gnss.path}: no GNSS fix inside the IMU time range "
                         f"{t_first:.3f}..{t_last:.3f} s of {imu.path}: the fixes span "
                         f"{float(gnss.time[0]):.3f}..{float(gnss.time[-1]):.3f} s (the files "
                         "do not overlap)")
    given = config.initial                  # [initial]: what is known of the start
    origin = given.origin or (float(gnss.lat[0]), float(gnss.lon[0]), float(gnss.height[0]))
    frame = frames.TangentialFrame(*origin)
    k_any = int(np.argmax(gnss.time >= t_first))
    C_n_t0 = frame.C_t_n(gnss.lat[k_any], gnss.lon[k_any]).T

    found = None
    b_a, b_g = np.zeros(3), np.zeros(3)
    sigma_ba = sigma_bg = None
    if given.attitude is None:
        try:
            t_ref, C_ref, attitude_std, (b_a, sigma_ba, b_g, sigma_bg), found = _self_align(
                config, imu, gnss, frame, C_n_t0)
        except InputError:
            if complete:
                raise
            raise NeedMoreImu from None         # decided on the whole log only
    else:
        t_ref, C_ref = float(t_first), C_n_t0 @ frames.euler_to_dcm(*given.attitude)
        attitude_std = np.asarray(given.attitude_std, float)
    inside = np.flatnonzero((gnss.time >= t_ref) & (gnss.time < t_end))
    if inside.size == 0:
        if not complete:
            raise NeedMoreImu
        raise InputError(f"{gnss.path}: no GNSS fix after t={t_ref:.3f} s, where the attitude "
                         "is known: nothing to start from")
    k0 = int(inside[0])
    t_start = float(gnss.time[k0])
    if not complete and t_end < _needed_until(t_start, found) + START_MARGIN:
        raise NeedMoreImu
    r_ta_t = frame.from_geodetic(gnss.lat[k0], gnss.lon[k0], gnss.height[k0])
    C_n_t0 = frame.C_t_n(gnss.lat[k0], gnss.lon[k0]).T

    # Carry the attitude (and a configured velocity) from t_ref to the start fix.
    v_ref_n = given.velocity_n if given.velocity_n is not None else np.zeros(3)
    state = NavState(t_ref, C_ref, C_n_t0 @ v_ref_n, r_ta_t.copy(), b_a, b_g)
    state = _mechanize_between(state, imu, frame, t_start)
    elapsed = t_start - t_ref

    noise = config.imu
    gyro_sigma = noise.gyro_bias_std if sigma_bg is None else float(np.max(sigma_bg))
    att_var = attitude_std ** 2 + (gyro_sigma * elapsed) ** 2 + noise.gyro_psd * elapsed
    roll, pitch, yaw = (float(a) for a in frames.dcm_to_euler(C_n_t0.T @ state.C_b_t))
    sigma, vel, sigma_vel = fix_sigmas(config, gnss, k0)
    if given.velocity_n is not None:
        velocity_n = C_n_t0.T @ state.v_tb_t
        accel_sigma = noise.accel_bias_std if sigma_ba is None else float(np.max(sigma_ba))
        velocity_std = np.sqrt(given.velocity_std ** 2 + (accel_sigma * elapsed) ** 2
                               + (9.81 * np.sqrt(att_var.max()) * elapsed) ** 2
                               + noise.accel_psd * elapsed)
    elif vel is not None:
        velocity_n, velocity_std = vel, sigma_vel     # antenna velocity; lever-arm rate ignored
    else:
        velocity_n, velocity_std = _fit_velocity(frame, gnss, config, k0)
    r_tb_t = r_ta_t - state.C_b_t @ config.gnss.lever_arm_b
    lat, lon, h = frame.to_geodetic(r_tb_t)
    position_std = (np.full(3, config.filter.position_std) if config.filter.position_std > 0
                    else sigma)
    initial = InitialState(
        time=t_start, lat_deg=float(lat), lon_deg=float(lon), height=float(h),
        velocity_n=np.asarray(velocity_n, float), attitude=np.array([roll, pitch, yaw]),
        position_std=np.asarray(position_std, float), velocity_std=np.asarray(velocity_std, float),
        attitude_std=np.sqrt(att_var), gyro_bias=b_g, accel_bias=b_a,
        gyro_bias_std=sigma_bg, accel_bias_std=sigma_ba, from_antenna_fix=True)
    j = int(np.searchsorted(imu.time, t_start, side="right"))  # time[j-1] <= t_start < time[j]
    return Start(initial, j, float(imu.time[j - 1]), frame, next_fix=k0 + 1, alignment=found)


def _needed_until(t_start, found) -> float:
    """The latest IMU time the start depends on: the start fix, and with a self-alignment the
    end of its stationary period, its yaw epoch and its levelling span."""
    if found is None:
        return t_start
    times = [t_start, found.yaw_time, found.roll_pitch_time + alignment.MOTION_SPAN]
    if found.stationary is not None:
        times.append(found.stationary.end_time + 1.0)       # + the detector's window
    return max(times)


def describe(start: Start) -> str:
    """One line on how the navigation starts (for the log), with the alignment if there was one."""
    i = start.initial
    r, p, y = (math.degrees(a) for a in i.attitude)
    sr, sp, sy = (math.degrees(a) for a in i.attitude_std)
    text = (f"start at t={i.time:.3f} s: lat {i.lat_deg:.8f} lon {i.lon_deg:.8f} h {i.height:.2f} m, "
            f"v_ned {np.round(i.velocity_n, 3).tolist()} m/s, roll/pitch/yaw "
            f"{r:.3f}/{p:.3f}/{y % 360:.3f} +- {sr:.2f}/{sp:.2f}/{sy:.2f} deg")
    if start.alignment is not None:
        text += "; " + start.alignment.describe()
    return text
