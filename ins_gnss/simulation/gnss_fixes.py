"""The GNSS fixes of a simulated run: at the antenna, with white and time-correlated noise,
reported sigmas and outages.

GNSS at the antenna (lever arm l^b, body FRD, IMU to antenna):

    r_ta^t = r_tb^t + C_b^t l^b,    v_ta^t = v_tb^t + C_b^t (omega_tb^b x l^b)

reported as geodetic lat/lon/h and local-NED velocity (at the antenna), with Gaussian noise in
local NED (sigma_h north/east, sigma_v down, sigma_vel per velocity axis). The velocity noise is
white; the position noise per NED axis is e_k = sigma (sqrt(c) u_k + sqrt(1 - c) n_k): a share c
(`gnss_correlated_fraction`) of its variance first-order Gauss-Markov with correlation time tau
(`gnss_correlation_time`), u_k a unit-variance sequence on the fix epochs discretized exactly
(gauss_markov), stationary from the first epoch, the rest white (c = 0 or tau = 0: all white).
"""
from __future__ import annotations

import math

import numpy as np

from .data import SIMULATED_PATH, SimulatedGnss
from .common import _finite
from .imu_errors import gauss_markov
from .truth import _mtv, _mv, antenna_states

GNSS_SIGMA_FLOOR = 1.0e-3                # m, m/s: sigma reported for noise-free GNSS (must be > 0)


def gnss_error_model(correlation_time, correlated_fraction):
    """(tau s, share) of the fixes' time-correlated position error, validated: tau >= 0 (0:
    white), share in [0, 1]."""
    tau = _finite("gnss_correlation_time", correlation_time, "--gnss-correlation-time", 0.0, 1e7)
    share = _finite("gnss_correlated_fraction", correlated_fraction,
                    "--gnss-correlated-fraction", 0.0, 1.0)
    return (tau, share) if tau > 0.0 and share > 0.0 else (0.0, 0.0)


def gnss_position_noise(white_normals, tau_gnss, sigma_ned, gnss_error, rng):
    """The fixes' position noise in local NED (M, 3) m: sigma_ned (3,) times
    sqrt(1 - c) n + sqrt(c) u, n = white_normals (M, 3), u a unit-variance first-order
    Gauss-Markov sequence per axis with correlation time tau on the epochs tau_gnss (equally
    spaced; exact discretization), (tau, c) = gnss_error. rng draws u's normals (always, so the
    other streams never depend on the model)."""
    tau, share = gnss_error
    correlated_normals = rng.standard_normal(white_normals.shape)
    if share == 0.0:
        return white_normals * sigma_ned
    dt = float(tau_gnss[1] - tau_gnss[0]) if tau_gnss.size > 1 else 1.0
    u = gauss_markov(correlated_normals, dt, 1.0, tau)
    return (math.sqrt(1.0 - share) * white_normals + math.sqrt(share) * u) * sigma_ned


def _gnss_fixes(path, tau_gnss, t0, lever, sigmas, windows, streams, with_velocity, with_sigmas,
                gnss_error=(0.0, 0.0)):
    """Noisy antenna fixes at tau_gnss, outage windows removed (noise is drawn for every epoch,
    so an outage does not change the other fixes), as a SimulatedGnss holding the columns the
    file will have: without with_velocity no vel_ned, without with_sigmas no sigma_ned (and no
    sigma_vel without either); the velocity noise is drawn all the same."""
    sigma_h, sigma_v, sigma_vel = sigmas
    frame = path.frame
    r_ta_t, v_ta_t = antenna_states(path.states(tau_gnss), lever)
    lat_a, lon_a, _ = frame.to_geodetic(r_ta_t)
    C_t_n = frame.C_t_n_many(lat_a, lon_a)
    v_ta_n = _mv(C_t_n, v_ta_t)
    noise_ned = gnss_position_noise(streams["gnss_position"].standard_normal(r_ta_t.shape), tau_gnss,
                                    np.array([sigma_h, sigma_h, sigma_v]), gnss_error,
                                    streams["gnss_correlated"])
    noise_vel = streams["gnss_velocity"].standard_normal(r_ta_t.shape) * sigma_vel
    lat, lon, height = frame.to_geodetic(r_ta_t + _mtv(C_t_n, noise_ned))
    keep = np.ones(tau_gnss.size, dtype=bool)
    for start, length in windows:
        keep &= ~((tau_gnss >= start) & (tau_gnss <= start + length))
    m = int(keep.sum())
    reported = [max(sigma_h, GNSS_SIGMA_FLOOR)] * 2 + [max(sigma_v, GNSS_SIGMA_FLOOR)]
    sigma_ned = np.tile(reported, (m, 1)) if with_sigmas else None
    vel_ned = (v_ta_n + noise_vel)[keep] if with_velocity else None
    sigma_vel = (np.full((m, 3), max(sigma_vel, GNSS_SIGMA_FLOOR))
                 if with_sigmas and with_velocity else None)
    return SimulatedGnss(SIMULATED_PATH, t0 + tau_gnss[keep], lat[keep], lon[keep], height[keep],
                         sigma_ned, vel_ned, sigma_vel, r_ta_t=r_ta_t[keep], v_ta_t=v_ta_t[keep])
