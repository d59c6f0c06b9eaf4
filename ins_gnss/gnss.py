"""Loosely coupled GNSS measurement models with the antenna lever arm (MATH.md).

Position, with l_b the lever arm (IMU to antenna, body FRD, m):
    r_ta_t = r_tb_t + C_b_t l_b
    z = r~_ta_t - (r^_tb_t + C^ l_b) = H x + noise,   H_r = I,   H_psi = -[(C^ l_b) x]
Velocity (antenna velocity in t):
    v_ta_t = v_tb_t + C_b_t (omega_tb_b x l_b),  omega_tb_b = omega_ib_b - C_t_b omega_ie_t
    H_v = I,  H_psi = -[(C^ (omega_tb_b x l_b)) x] + [(C^ l_b) x][omega_ie_t x],  H_bg = C^ [l_b x]
(the gyro-bias term because delta omega_ib_b = -delta b_g). With gyro scale-factor states
(n_states = 21), delta omega_ib_b = -D_g (delta b_g + diag(omega^) delta s_g), D_g = diag(1/(1+s^_g)),
so H_bg = C^ [l_b x] D_g and H_sg = C^ [l_b x] D_g diag(omega^_ib_b).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .error_model import BG, N_STATES, N_STATES_SF, POS, PSI, SG, VEL
from .frames import skew
from .strapdown import NavState


@dataclass(frozen=True)
class GnssFix:
    """One GNSS fix in the t frame: antenna position r_ta_t (m) with covariance R_r (m^2), and
    optionally the antenna velocity v_ta_t (m/s) with R_v ((m/s)^2). `index` is its row."""
    time: float
    r_ta_t: np.ndarray
    R_r: np.ndarray
    v_ta_t: np.ndarray | None = None
    R_v: np.ndarray | None = None
    index: int = -1


def antenna_position(state: NavState, lever_arm_b):
    """r_ta_t = r_tb_t + C_b_t l_b (m)."""
    return state.r_tb_t + state.C_b_t @ lever_arm_b


def antenna_velocity(state: NavState, lever_arm_b, omega_ib_b, omega_ie_t):
    """v_ta_t = v_tb_t + C_b_t (omega_tb_b x l_b), omega_tb_b = omega_ib_b - C_t_b omega_ie_t."""
    omega_tb_b = omega_ib_b - state.C_b_t.T @ omega_ie_t
    return state.v_tb_t + state.C_b_t @ np.cross(omega_tb_b, lever_arm_b)


def position_innovation(state: NavState, r_ta_t_meas, lever_arm_b, n_states=N_STATES):
    """(dz (3,), H (3, n_states)) for a measured antenna position in t."""
    lever_t = state.C_b_t @ lever_arm_b
    dz = r_ta_t_meas - (state.r_tb_t + lever_t)
    H = np.zeros((3, n_states))
    H[:, POS] = np.eye(3)
    H[:, PSI] = -skew(lever_t)
    return dz, H


def velocity_innovation(state: NavState, v_ta_t_meas, lever_arm_b, omega_ib_b, omega_ie_t,
                        n_states=N_STATES):
    """(dz (3,), H (3, n_states)) for a measured antenna velocity in t; omega_ib_b corrected."""
    C = state.C_b_t
    omega_tb_b = omega_ib_b - C.T @ omega_ie_t
    lever_rate_t = C @ (skew(omega_tb_b) @ lever_arm_b)     # np.cross costs ~10x more
    dz = v_ta_t_meas - (state.v_tb_t + lever_rate_t)
    H = np.zeros((3, n_states))
    H[:, VEL] = np.eye(3)
    H[:, PSI] = -skew(lever_rate_t) + skew(C @ lever_arm_b) @ skew(omega_ie_t)
    if n_states == N_STATES_SF:
        CLD = C @ skew(lever_arm_b) / (1.0 + state.s_g)
        H[:, BG] = CLD
        H[:, SG] = CLD * omega_ib_b
    else:
        H[:, BG] = C @ skew(lever_arm_b)
    return dz, H


def normalized_innovation_squared(dz, H, P, R):
    """NIS = dz^T (H P H^T + R)^-1 dz, chi-square with len(dz) degrees of freedom if consistent."""
    S = H @ P @ H.T + R
    return float(dz @ np.linalg.solve(S, dz))
