"""Loosely coupled GNSS measurements with the antenna lever arm (docs/math.md, Eq. 38-42): GnssPosition and
GnssVelocity, each a Measurement (measurements/base.py), usable alone or together.

Position, with l_b the lever arm (IMU to antenna, body FRD, m):
    r_ta_t = r_tb_t + C_b_t l_b
    z = r~_ta_t - (r^_tb_t + C^ l_b) = H x + noise,   H_r = I,   H_psi = -[(C^ l_b) x]
Velocity (antenna velocity in t):
    v_ta_t = v_tb_t + C_b_t (omega_tb_b x l_b),  omega_tb_b = omega_ib_b - C_t_b omega_ie_t
    H_v = I,  H_psi = -[(C^ (omega_tb_b x l_b)) x] + [(C^ l_b) x][omega_ie_t x],  H_bg = C^ [l_b x]
(the gyro-bias term because delta omega_ib_b = -delta b_g). With gyro scale-factor states
(n_states = 21), delta omega_ib_b = -D_g (delta b_g + diag(omega^) delta s_g), D_g = diag(1/(1+s^_g)),
so H_bg = C^ [l_b x] D_g and H_sg = C^ [l_b x] D_g diag(omega^_ib_b); with gyro misalignment
states (error_model) also H_mg = C^ [l_b x] D_g J(omega^_ib_b), D_g then (I + diag(s^_g) + M^_g)^-1.

Time-correlated position error ([gnss] correlation_time tau > 0, correlated_fraction c > 0). The
fix's error in t is e = sqrt(c) L u + w: L = C_n^t diag(sigma_ned) the square root of the fix's
covariance (sigma from the file or [gnss] sigma_*), u (3,) a unit-variance first-order
Gauss-Markov state per local NED axis (error_model.AugmentedState "gnss_pos_error", sigma 1,
correlation time tau), w white with covariance (1 - c) L L^T. So each fix's total covariance is
still L L^T (the file's sigma), c of it correlated, exactly also when sigma varies from fix to
fix (the state is unit-variance; the fix's own sigma scales it in H):

    z = r~_ta_t - (r^_tb_t + C^ l_b + sqrt(c) L u^),   H_u = sqrt(c) L,   R = (1 - c) L L^T

(u^ the state's nominal value, fed back like any other). Velocity stays white: Doppler
velocity errors are close to white (docs/validation.md, "GNSS error model").
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import math

from ..error_model import (BG, N_STATES, N_STATES_SF, SG, AugmentedState,
                           StateLayout, misalignment_jacobian, times_correction)
from .. import kernels
from ..frames import skew
from ..limits import (MAX_ABS_LAT_DEG, MAX_ABS_LON_DEG, MAX_PLAUSIBLE_GNSS_SIGMA,
                      MAX_PLAUSIBLE_GNSS_VELOCITY, MAX_PLAUSIBLE_GNSS_VELOCITY_SIGMA,
                      MAX_PLAUSIBLE_HEIGHT)
from ..strapdown import NavState
from .base import finite_time, finite_vector, positive_sigma, widened
from .calibration import (calibrate_position, calibrate_velocity, effective_lever_arm,
                          has_calibration)

_ZERO3 = np.zeros(3)          # the position kernel's unused angular rates


def antenna_position(state: NavState, lever_arm_b):
    """r_ta_t = r_tb_t + C_b_t l_b (m)."""
    return state.r_tb_t + state.C_b_t @ lever_arm_b


def antenna_velocity(state: NavState, lever_arm_b, omega_ib_b, omega_ie_t):
    """v_ta_t = v_tb_t + C_b_t (omega_tb_b x l_b), omega_tb_b = omega_ib_b - C_t_b omega_ie_t."""
    omega_tb_b = omega_ib_b - state.C_b_t.T @ omega_ie_t
    return state.v_tb_t + state.C_b_t @ np.cross(omega_tb_b, lever_arm_b)


def position_innovation(state: NavState, r_ta_t_meas, lever_arm_b, n_states=N_STATES):
    """(dz (3,), H (3, n_states)) for a measured antenna position in t (kernels.gnss_innovation,
    kind 0: dz = r~_ta_t - (r^_tb_t + C^ l_b), H = [-[(C^ l_b) x], 0, I, 0...])."""
    dz, H = np.empty(3), np.empty((3, n_states))
    try:
        kernels.gnss_innovation(0, state.C_b_t, state.r_tb_t, r_ta_t_meas, lever_arm_b, _ZERO3,
                                _ZERO3, dz, H)
    except (ValueError, BufferError, TypeError):     # not C-contiguous float64 (3,) arrays
        kernels.PYTHON["gnss_innovation"](0, state.C_b_t, state.r_tb_t, r_ta_t_meas,
                                          lever_arm_b, _ZERO3, _ZERO3, dz, H)
    return dz, H


def velocity_innovation(state: NavState, v_ta_t_meas, lever_arm_b, omega_ib_b, omega_ie_t,
                        n_states=N_STATES, layout: StateLayout | None = None):
    """(dz (3,), H (3, n_states)) for a measured antenna velocity in t; omega_ib_b corrected.
    With a layout, H has layout.n_sensor columns (scale-factor and misalignment blocks filled)."""
    if layout is None:
        layout = StateLayout(n_states == N_STATES_SF)
    # dz, H_psi, H_v and the bias-only model's H_bg = C^ [l_b x]: kernels.gnss_innovation,
    # kind 1 (lever_rate_t = C^ (omega_tb_b x l_b); H_psi = -[a x] + [b x][omega_ie_t x])
    dz, H = np.empty(3), np.empty((3, layout.n_sensor))
    try:
        kernels.gnss_innovation(1, state.C_b_t, state.v_tb_t, v_ta_t_meas, lever_arm_b,
                                omega_ib_b, omega_ie_t, dz, H)
    except (ValueError, BufferError, TypeError):     # not C-contiguous float64 (3,) arrays
        kernels.PYTHON["gnss_innovation"](1, state.C_b_t, state.v_tb_t, v_ta_t_meas,
                                          lever_arm_b, omega_ib_b, omega_ie_t, dz, H)
    if layout.motion_coupled:
        CLD = times_correction(state.C_b_t @ skew(lever_arm_b), state.s_g, state.m_g)
        H[:, BG] = CLD
        if layout.scale_factors:
            H[:, SG] = CLD * omega_ib_b
        if "m_g" in layout:
            H[:, layout["m_g"]] = CLD @ misalignment_jacobian(omega_ib_b)
    return dz, H


def normalized_innovation_squared(dz, H, P, R):
    """NIS = dz^T (H P H^T + R)^-1 dz, chi-square with len(dz) degrees of freedom if consistent."""
    S = H @ P @ H.T + R
    return float(dz @ np.linalg.solve(S, dz))


@dataclass(frozen=True)
class GnssObservation:
    """A GNSS fix of the antenna as a user gives it: geodetic position (deg, deg, m) with its
    1-sigma north/east/down (m), and/or local-NED velocity (m/s) with its 1-sigma (m/s).
    Either part may be absent (None): a velocity-only or position-only fix. `index` is the row
    of the source file (for the per-fix records).

    Parameters
    ----------
    time : float
        Time of the fix (s, the IMU's time base).
    lat_deg, lon_deg, height : float or None, optional
        Antenna position: latitude and longitude (deg, WGS-84), height above the ellipsoid (m).
    sigma_ned : array_like (3,) or None, optional
        1-sigma of the position, north/east/down (m).
    velocity_n : array_like (3,) or None, optional
        Antenna velocity, local NED (m/s).
    sigma_velocity_ned : array_like (3,) or None, optional
        1-sigma of the velocity (m/s).
    index : int, optional
        Row of the source file (-1: none).

    Returns
    -------
    GnssObservation
        A frozen value, for Navigator.push_gnss.
    """
    time: float
    lat_deg: float | None = None
    lon_deg: float | None = None
    height: float | None = None
    sigma_ned: np.ndarray | None = None
    velocity_n: np.ndarray | None = None
    sigma_velocity_ned: np.ndarray | None = None
    index: int = -1


CORRELATED_ERROR_BLOCK = "gnss_pos_error"     # the AugmentedState of the correlated fix error


def correlated_error_states(config) -> tuple:
    """The augmented states the configuration's GNSS error model needs: the unit-variance
    Gauss-Markov position error u (3, correlation time [gnss] correlation_time) when both
    correlation_time and correlated_fraction are > 0, else none."""
    tau = float(config.gnss.correlation_time)
    share = float(config.gnss.correlated_fraction)
    if tau > 0.0 and share > 0.0:
        return (AugmentedState(CORRELATED_ERROR_BLOCK, 3, 1.0, tau),)
    return ()


# The bound of each field of a fix (deg, deg, m, m/s per component; sigmas in m and m/s per
# NED axis): the file reader's (limits)
FIX_LIMITS = {"lat_deg": MAX_ABS_LAT_DEG, "lon_deg": MAX_ABS_LON_DEG,
              "height": MAX_PLAUSIBLE_HEIGHT, "velocity_n": MAX_PLAUSIBLE_GNSS_VELOCITY,
              "sigma_ned": MAX_PLAUSIBLE_GNSS_SIGMA,
              "sigma_velocity_ned": MAX_PLAUSIBLE_GNSS_VELOCITY_SIGMA}
_SIGMA_UNITS = {"sigma_ned": "m", "sigma_velocity_ned": "m/s"}


def _refusal(time, name, got) -> ValueError:
    got = got[0] if len(got) == 1 else got
    if name in _SIGMA_UNITS and all(map(math.isfinite, np.ravel(got))) and min(np.ravel(got)) > 0:
        unit = _SIGMA_UNITS[name]
        return ValueError(f"GNSS fix at t={float(time)!r}: {name} {got} {unit} is beyond any "
                          f"receiver (at most {FIX_LIMITS[name]:g} {unit})")
    need = ("finite and > 0" if name.startswith("sigma") else
            f"finite within [-{FIX_LIMITS[name]:g}, {FIX_LIMITS[name]:g}]" if name in FIX_LIMITS
            else "finite")
    return ValueError(f"GNSS fix at t={float(time)!r}: {name} must be {need}, got {got}")


def check_fixes(time, fields):
    """ValueError naming the field and the first fix (by its time) with a value that is not
    finite, beyond its FIX_LIMITS bound, or, for a sigma (a name that starts so), not > 0:
    what datafiles.read_gnss refuses in a file. time (m,) s; fields: (name, values (m,) or (m, k))."""
    m = len(time)
    for name, values in fields:
        values = np.asarray(values, float).reshape(m, -1)
        bad = ~np.isfinite(values).all(axis=1)
        if name.startswith("sigma"):
            bad |= ~(values > 0).all(axis=1)
        if name in FIX_LIMITS:
            bad |= (np.abs(values) > FIX_LIMITS[name]).any(axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            raise _refusal(time[k], name, values[k].tolist())


def _check_bound(time, name, values):
    """check_fixes for one fix's field whose values (a list of floats) are known finite."""
    if max(map(abs, values)) > FIX_LIMITS[name]:
        raise _refusal(time, name, values)


def measurements_from(fix: GnssObservation, frame, lever_arm_b, correlated_fraction=0.0,
                      velocity_latency=0.0) -> list:
    """The GnssPosition and/or GnssVelocity of a user's fix, in the t frame of `frame` (see
    measurements_from_arrays). Refuses (ValueError naming the field) NaN/inf values, values
    beyond FIX_LIMITS, sigmas <= 0 or not finite, and a fix with neither part."""
    owner = f"GNSS fix at t={fix.time!r}"
    time = finite_time(owner, fix.time)
    has_position = fix.lat_deg is not None or fix.lon_deg is not None or fix.height is not None
    has_velocity = fix.velocity_n is not None
    if not (has_position or has_velocity):
        raise ValueError(f"{owner}: neither a position (lat_deg, lon_deg, height) nor a velocity")
    position = velocity = None
    if has_position:
        position = (finite_vector(owner, "lat_deg", fix.lat_deg, 1),
                    finite_vector(owner, "lon_deg", fix.lon_deg, 1),
                    finite_vector(owner, "height", fix.height, 1),
                    positive_sigma(owner, "sigma_ned", fix.sigma_ned, 3)[None])
        for name, value in zip(("lat_deg", "lon_deg", "height", "sigma_ned"), position):
            _check_bound(time, name, value.ravel().tolist())
    if has_velocity:
        velocity = (finite_vector(owner, "velocity_n", fix.velocity_n, 3)[None],
                    positive_sigma(owner, "sigma_velocity_ned", fix.sigma_velocity_ned, 3)[None])
        _check_bound(time, "velocity_n", velocity[0][0].tolist())
        _check_bound(time, "sigma_velocity_ned", velocity[1][0].tolist())
    return measurements_from_arrays(np.array([time]), position, velocity, frame, lever_arm_b,
                                    np.array([fix.index]), correlated_fraction,
                                    velocity_latency)[0]


def measurements_from_arrays(time, position, velocity, frame, lever_arm_b, index=None,
                             correlated_fraction=0.0, velocity_latency=0.0, acceleration_n=None):
    """GNSS fixes given as arrays -> per fix the list [GnssPosition, GnssVelocity] (either may be
    absent), converted to the t frame of `frame` at once:

        r_ta_t from geodetic (lat, lon, h) through the frame's origin (pymap3d),
        R = C_n_t diag(sigma^2) C_t_n with C_n_t the local NED at the fix to t;

    with correlated_fraction c > 0 the position's R keeps the white (1 - c) of that and
    L_correlated = sqrt(c) C_n_t diag(sigma) scales the correlated-error state (module doc).
    With velocity_latency (s) the velocity part is the antenna velocity at time - latency, and
    is applied there (the engine splits the IMU interval at it): exact for a receiver whose
    velocity lags its position by that much.

    time (m,) s; position = (lat_deg (m,), lon_deg (m,), height (m,), sigma_ned (m, 3)) or None;
    velocity = (velocity_n (m, 3), sigma_velocity_ned (m, 3)) or None; index (m,) source rows.
    The values must be finite and the sigmas > 0 (the callers check: the readers, or
    measurements_from). A velocity-only fix is rotated with the NED at the frame's origin (its
    own position is unknown; across a tangential frame's span the two differ by < 1e-3 rad per
    6 km). acceleration_n (m, 3) m/s^2 local NED or None: the antenna's
    acceleration at each fix for the clock-offset state (velocity_rates over the whole file,
    so that a fix at the edge of a pushed block is not differenced one-sided); None: from
    these fixes' own velocities."""
    m = len(time)
    lever = np.asarray(lever_arm_b, float)
    index = np.full(m, -1) if index is None else np.asarray(index)
    if position is not None:
        lat, lon, h, sigma = position
        if m == 1:              # a fix pushed alone: the one-point forms, 1/20 of the array ones
            point = (float(lat[0]), float(lon[0]))
            r_ta_t = frame.point_from_geodetic(*point, float(h[0]))[None]
            C_n_t = frame.C_t_n(*point).T[None]
        else:
            r_ta_t = frame.from_geodetic(lat, lon, h).reshape(m, 3)
            C_n_t = np.swapaxes(frame.C_t_n_many(lat, lon), 1, 2)
        share = float(correlated_fraction)
        R_r = (C_n_t * (sigma ** 2 * (1.0 - share))[:, None, :]) @ np.swapaxes(C_n_t, 1, 2)
        L = None if share <= 0.0 else C_n_t * (sigma * math.sqrt(share))[:, None, :]
    else:
        C_n_t = np.broadcast_to(frame.C_t_n(frame.lat0_deg, frame.lon0_deg).T, (m, 3, 3))
        L = None
    if velocity is not None:
        vel, sigma_v = velocity
        v_ta_t = np.einsum("mij,mj->mi", C_n_t, vel)
        R_v = (C_n_t * (sigma_v ** 2)[:, None, :]) @ np.swapaxes(C_n_t, 1, 2)
        a_ta_t = (velocity_rates(time, v_ta_t) if acceleration_n is None
                  else np.einsum("mij,mj->mi", C_n_t, np.asarray(acceleration_n, float)))
    out = []
    for k in range(m):
        t, row = float(time[k]), int(index[k])
        parts = []
        if position is not None:
            parts.append(GnssPosition(t, r_ta_t[k], R_r[k], lever, row,
                                      None if L is None else L[k]))
        if velocity is not None:
            parts.append(GnssVelocity(t - velocity_latency, v_ta_t[k], R_v[k], lever, row,
                                      None if a_ta_t is None else a_ta_t[k]))
        out.append(parts)
    return out


@dataclass(eq=False, slots=True)
class GnssPosition:
    """Antenna position r_ta_t (m, in t) with white-noise covariance R (m^2); lever arm l_b (m,
    body FRD); L_correlated (3, 3, m) or None: the time-correlated error is L_correlated u, u the
    CORRELATED_ERROR_BLOCK state (module doc). Without that block in the layout the correlated
    part is treated as white (R + L L^T), the marginal covariance of one fix."""
    time: float
    r_ta_t: np.ndarray
    R: np.ndarray
    lever_arm_b: np.ndarray
    index: int = -1
    L_correlated: np.ndarray | None = None
    kind = "gnss_position"
    validate = None               # checked where made (measurements_from, check_fixes)

    def innovation(self, state: NavState, imu):
        layout = imu.layout
        L = self.L_correlated
        lever = effective_lever_arm(self.lever_arm_b, state, layout)
        if L is None or CORRELATED_ERROR_BLOCK not in layout:
            dz, H = position_innovation(state, self.r_ta_t, lever, layout.n_sensor)
            R = self.R if L is None else self.R + L @ L.T
        else:
            block = layout[CORRELATED_ERROR_BLOCK]
            dz, H = position_innovation(state, self.r_ta_t, lever, block.stop)
            H[:, block] = L
            dz, R = dz - L @ state.aux[CORRELATED_ERROR_BLOCK], self.R
        if has_calibration(layout):
            dz, H = calibrate_position(dz, H, state, imu, lambda: antenna_velocity(
                state, lever, imu.omega_ib_b, imu.omega_ie_t))
        return dz, H, R

    def fingerprint(self):
        return (self.kind, self.time, self.r_ta_t.tobytes(), self.R.tobytes())

    def widen(self, P, dz, layout):
        """Recovery: the position variance widened by the squared innovation."""
        return widened(P, layout["r"], dz)


MAX_RATE_SPAN = 2.5          # s: fixes further apart give no acceleration (velocity_rates)


def velocity_rates(time, v_ta_t):
    """The antenna's acceleration (m/s^2, t) at each fix from the fixes' own velocities: the
    central difference (v_k+1 - v_k-1) / (t_k+1 - t_k-1), one-sided at an end or a gap, NaN
    where no neighbour lies within MAX_RATE_SPAN; None for fewer than 2 fixes. It is the clock
    offset state's velocity column (measurements/calibration.py): the IMU's specific force of
    one sample carries the mount's vibration (m/s^2 on a car roof), whose noise in H would pull
    the offset's estimate toward zero."""
    m = len(time)
    if m < 2:
        return None
    t = np.asarray(time, float)
    dt = np.diff(t)
    near = dt <= MAX_RATE_SPAN
    slope = np.diff(v_ta_t, axis=0) / dt[:, None]
    a = np.full((m, 3), np.nan)
    before = np.concatenate(([False], near))           # fix k has a near fix k-1
    after = np.concatenate((near, [False]))            # and k+1
    both = before & after
    k = np.flatnonzero(both)
    a[k] = (v_ta_t[k + 1] - v_ta_t[k - 1]) / (t[k + 1] - t[k - 1])[:, None]
    only_before = np.flatnonzero(before & ~after)
    a[only_before] = slope[only_before - 1]
    only_after = np.flatnonzero(after & ~before)
    a[only_after] = slope[only_after]
    return a


@dataclass(eq=False, slots=True)
class GnssVelocity:
    """Antenna velocity v_ta_t (m/s, in t) with covariance R ((m/s)^2); lever arm l_b (m);
    a_ta_t (3,) m/s^2 or None: the antenna's acceleration from the neighbouring fixes
    (velocity_rates), for the clock-offset state only."""
    time: float
    v_ta_t: np.ndarray
    R: np.ndarray
    lever_arm_b: np.ndarray
    index: int = -1
    a_ta_t: np.ndarray | None = None
    kind = "gnss_velocity"
    validate = None               # checked where made (measurements_from, check_fixes)

    def innovation(self, state: NavState, imu):
        layout = imu.layout
        lever = effective_lever_arm(self.lever_arm_b, state, layout)
        dz, H = velocity_innovation(state, self.v_ta_t, lever, imu.omega_ib_b,
                                    imu.omega_ie_t, layout=layout)
        if has_calibration(layout):
            dz, H = calibrate_velocity(dz, H, state, imu, self.a_ta_t)
        return dz, H, self.R

    def fingerprint(self):
        return (self.kind, self.time, self.v_ta_t.tobytes(), self.R.tobytes())

    def widen(self, P, dz, layout):
        """Recovery: the velocity variance widened by the squared innovation."""
        return widened(P, layout["v"], dz)
