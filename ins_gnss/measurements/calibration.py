"""Calibration states of the GNSS measurements: the antenna lever arm and the IMU-GNSS clock
offset, estimated online when the config gives their prior sigma ([gnss] lever_arm_std, [imu]
time_offset_std). Both are random constants (error_model.AugmentedState, tau = inf) whose
nominal values in NavState.aux start at zero: the lever arm used is [gnss] lever_arm + the
LEVER_ARM state, the clock offset [imu] time_offset + the TIME_OFFSET state.

Lever arm (m, body FRD). The antenna's position and velocity depend on l_b linearly
(measurements/gnss.py, docs/math.md Eq. 38-42):

    d r_ta_t / d l_b = C^_b_t,        d v_ta_t / d l_b = C^_b_t [omega_tb_b x]

Clock offset tau (s). The engine runs on the IMU's time + [imu] time_offset; a fix stamped t
(GNSS time) was made when the engine's clock read t - tau, tau the part of the offset the
config lacks. So it measures the antenna at t - tau, to first order

    r_ta_t(t - tau) = r_ta_t(t) - v_ta_t tau,      v_ta_t(t - tau) = v_ta_t(t) - a_tb_t tau
    a_tb_t = C^_b_t f^_ib_b + g_t(r^) - 2 omega_ie_t x v^_tb_t   (Eq. 12, the lever arm's own
                                                                  acceleration left out)

and the prediction is the antenna's at the estimate tau^: dz = z - (r^_ta_t - v^_ta_t tau^),
H_tau = -v^_ta_t (position) and -a (velocity), a the fixes' own velocity differences where the
fixes come as arrays (gnss.velocity_rates: a single IMU sample's specific force carries the
mount's vibration, m/s^2 on a car roof, and noise in H biases the estimate toward zero), the
a_tb_t above for a fix pushed alone. The solution's epochs are then the engine's
shifted by tau^ (on the GNSS clock), as docs/formats.md says.
"""
from __future__ import annotations

import numpy as np

from ..error_model import AugmentedState
from ..frames import skew

LEVER_ARM = "lever_arm"          # augmented state: lever-arm correction (m, body FRD)
TIME_OFFSET = "time_offset"      # augmented state: clock-offset correction (s)


def calibration_states(lever_arm_std=None, time_offset_std=None) -> tuple:
    """The LEVER_ARM (3, prior 1-sigma lever_arm_std (3,) m) and TIME_OFFSET (1, prior
    time_offset_std s) blocks the config asks for; None or zero: no such state."""
    states = []
    if lever_arm_std is not None and np.any(np.asarray(lever_arm_std, float) > 0):
        sigma = np.maximum(np.asarray(lever_arm_std, float), 1e-6)   # a zero axis: ~fixed
        states.append(AugmentedState(LEVER_ARM, 3, sigma=tuple(sigma.tolist())))
    if time_offset_std is not None and float(time_offset_std) > 0:
        states.append(AugmentedState(TIME_OFFSET, 1, sigma=float(time_offset_std)))
    return tuple(states)


def has_calibration(layout) -> bool:
    """Whether the layout has a LEVER_ARM or TIME_OFFSET block."""
    return LEVER_ARM in layout or TIME_OFFSET in layout


def effective_lever_arm(lever_arm_b, state, layout):
    """[gnss] lever_arm plus the LEVER_ARM state's nominal value, if the layout has it."""
    if LEVER_ARM in layout:
        return np.asarray(lever_arm_b, float) + state.aux[LEVER_ARM]
    return lever_arm_b


def _widened(H, layout):
    """H with columns up to the last calibration block's."""
    n = max(layout[name].stop for name in (LEVER_ARM, TIME_OFFSET) if name in layout)
    if H.shape[1] >= n:
        return H
    out = np.zeros((H.shape[0], n))
    out[:, :H.shape[1]] = H
    return out


def _calibrated(dz, H, state, layout, lever_columns, rate):
    """dz, H with the LEVER_ARM columns lever_columns() and the TIME_OFFSET column -rate()
    (dz then predicts the antenna at t - tau^: dz + rate tau^); each callable is evaluated only
    when its block is in the layout (the callers check has_calibration first)."""
    H = _widened(H, layout)
    if LEVER_ARM in layout:
        H[:, layout[LEVER_ARM]] = lever_columns()
    if TIME_OFFSET in layout:
        r = rate()
        dz = dz + r * float(state.aux[TIME_OFFSET][0])
        H[:, layout[TIME_OFFSET]] = -r[:, None]
    return dz, H


def at_clock_offset(dz, H, state, layout, rate):
    """dz, H of an aiding sensor on the GNSS clock (a dual-antenna heading, a barometer, a
    magnetometer: docs/formats.md) with the TIME_OFFSET column: the reading stamped t was
    made at the engine's t - tau, so with rate = dz_pred/dt (the predicted measurement's rate,
    per row) dz + rate tau^ and H_tau = -rate, as for a fix (module docstring); unchanged
    without the state."""
    if TIME_OFFSET not in layout:
        return dz, H
    r = np.asarray(rate(), float)
    H = _widened(H, layout)
    H[:, layout[TIME_OFFSET]] = -r[:, None]
    return dz + r * float(state.aux[TIME_OFFSET][0]), H


def calibrate_position(dz, H, state, imu, v_ta_t):
    """dz, H of a position fix with the LEVER_ARM (C_b_t) and TIME_OFFSET (-v_ta_t) columns
    (module docstring); v_ta_t: a callable giving the antenna's nominal velocity (m/s, t)."""
    return _calibrated(dz, H, state, imu.layout, lambda: state.C_b_t, v_ta_t)


def calibrate_velocity(dz, H, state, imu, a_ta_t=None):
    """dz, H of a velocity fix with the LEVER_ARM (C_b_t [omega_tb_b x]) and TIME_OFFSET (-a)
    columns (module docstring); a_ta_t: the antenna's acceleration from the fixes (m/s^2, t;
    gnss.velocity_rates), else (None or NaN) the model's a_tb_t from the IMU's specific force."""
    def lever_columns():
        return state.C_b_t @ skew(imu.omega_ib_b - state.C_b_t.T @ imu.omega_ie_t)

    def acceleration():
        if a_ta_t is not None and np.all(np.isfinite(a_ta_t)):
            return np.asarray(a_ta_t, float)
        return (state.C_b_t @ imu.f_ib_b + imu.frame.gravity_t(state.r_tb_t)
                - 2.0 * np.cross(imu.omega_ie_t, state.v_tb_t))

    return _calibrated(dz, H, state, imu.layout, lever_columns, acceleration)


def with_initial_lever_arm(P0, layout, C_b_t):
    """P0 with the initial position's dependence on the lever arm: the start position is the
    first fix minus C_b_t l^, so its error is -C_b_t dl (plus the fix's own): P_rr grows by
    C P_ll C^T and P_rl = -C P_ll. Without it a lever arm 1 m off would start as a height
    error the filter believes is a few centimetres (an RTK fix's sigma)."""
    if LEVER_ARM not in layout:
        return P0
    P0 = P0.copy()
    r, lever = layout["r"], layout[LEVER_ARM]
    C = np.asarray(C_b_t, float)
    P_ll = P0[lever, lever]
    P0[r, r] += C @ P_ll @ C.T
    P0[r, lever] = -C @ P_ll
    P0[lever, r] = P0[r, lever].T
    return P0
