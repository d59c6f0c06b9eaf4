"""Filter consistency: the true error state, NEES, and chi-square bounds for Monte-Carlo tests.

For a consistent filter the normalized estimation error squared
    NEES = dx^T P^-1 dx,   dx = truth - estimate (15 states: psi, v, r, b_a, b_g; 21 with s_a, s_g)
is chi-square with n degrees of freedom; its average over N independent runs, times N, is
chi-square with N n degrees of freedom (Bar-Shalom, Li, Kirubarajan, 2001, sec. 5.4).
"""
from __future__ import annotations

import functools
import math

import numpy as np

from . import frames


def error_state(C_b_t, v_tb_t, r_tb_t, accel_bias, gyro_bias, estimate, n_states=15,
                accel_scale=None, gyro_scale=None):
    """dx (n_states,) truth minus estimate: dpsi from C_true = exp([dpsi x]) C^ (Eq. 25), dv, dr,
    db_a, db_g, and with n_states = 21 ds_a, ds_g (true diagonal scale factors, dimensionless,
    default zero); `estimate` is a strapdown.NavState; all SI, in t."""
    dpsi = frames.rotation_vector(C_b_t @ estimate.C_b_t.T)
    parts = [dpsi, v_tb_t - estimate.v_tb_t, r_tb_t - estimate.r_tb_t,
             accel_bias - estimate.b_a, gyro_bias - estimate.b_g]
    if n_states > 15:
        s_a = np.zeros(3) if accel_scale is None else np.asarray(accel_scale, float)
        s_g = np.zeros(3) if gyro_scale is None else np.asarray(gyro_scale, float)
        parts += [s_a - estimate.s_a, s_g - estimate.s_g]
    return np.concatenate(parts)


def nees(dx, P):
    """dx^T P^-1 dx for one epoch (any matching sub-vector and sub-matrix)."""
    return float(dx @ np.linalg.solve(P, dx))


@functools.lru_cache(maxsize=256)      # the gate asks for the same few (p, dof) at every fix
def chi_square_quantile(p, dof):
    """Quantile of chi-square with dof degrees of freedom: exact (scipy.special.chdtri, the
    inverse of the upper tail; scipy comes with filterpy). The Wilson-Hilferty approximation
    used before is 3.5 % high at 3 dof and p = 0.9999 (21.84 against 21.11)."""
    if p >= 1.0:
        return math.inf
    from scipy.special import chdtri
    return float(chdtri(dof, 1.0 - p))


def average_nees_bounds(dof, runs, probability=0.99):
    """Two-sided interval that the run-average NEES falls in with `probability`."""
    tail = 0.5 * (1.0 - probability)
    return (chi_square_quantile(tail, dof * runs) / runs,
            chi_square_quantile(1.0 - tail, dof * runs) / runs)
