"""Where the navigation starts: InitialState (the public record Navigator(config, initial)
takes), the nominal state it gives in the t frame and its initial covariance P0 (math.md
Eq. 37). navigator.InitialState and ins_gnss.InitialState are this class.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import error_model as em
from . import frames
from .measurements.calibration import with_initial_lever_arm
from .strapdown import NavState

__all__ = ["InitialState", "initial_nominal_state", "initial_covariance"]


@dataclass(frozen=True)
class InitialState:
    """Where the navigation starts: time (s), body position (deg, deg, m), local-NED velocity
    (m/s), roll/pitch/yaw (rad) and 1-sigma values (m north/east/down, m/s, rad).

    Parameters
    ----------
    time : float
        s, on the GNSS clock: the state holds here (the first pushed IMU sample ends after it).
    lat_deg, lon_deg, height : float
        The IMU's geodetic position: deg, deg, m above the WGS-84 ellipsoid.
    velocity_n : ndarray (3,)
        Local north-east-down velocity, m/s.
    attitude : ndarray (3,)
        Roll, pitch, yaw of the body (x forward, y right, z down) in local NED, rad.
    position_std, velocity_std, attitude_std : ndarray (3,)
        1-sigma: m north/east/down, m/s, rad roll/pitch/yaw.
    gyro_bias, accel_bias : ndarray (3,), optional
        Initial estimates, rad/s and m/s^2 (default 0).
    gyro_bias_std, accel_bias_std : ndarray (3,) or None, optional
        Their 1-sigma; None takes the [imu] turn-on and instability figures.
    from_antenna_fix : bool, optional
        True when the position is a GNSS fix minus C_b_t l (the antenna's, moved to the IMU
        with the configured lever arm: initialization.find_start), so that its error carries
        the lever arm's (a lever-arm state's prior is coupled to it); False (default) for an
        IMU position known by itself (surveyed).

    Returns
    -------
    InitialState
        A frozen record for Navigator(config, initial).
    """
    time: float
    lat_deg: float
    lon_deg: float
    height: float
    velocity_n: np.ndarray
    attitude: np.ndarray
    position_std: np.ndarray
    velocity_std: np.ndarray
    attitude_std: np.ndarray
    gyro_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))     # rad/s
    accel_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))    # m/s^2
    gyro_bias_std: np.ndarray | None = None     # rad/s; None -> [imu] turn-on + instability
    accel_bias_std: np.ndarray | None = None    # m/s^2; None -> [imu] turn-on + instability
    from_antenna_fix: bool = False              # position = fix - C_b_t l (see above)


def initial_nominal_state(initial: InitialState, frame, layout: em.StateLayout):
    """The nominal state at initial.time in the t frame of `frame` (frames.TangentialFrame):
    C_b_t = C_n_t C_b_n(roll, pitch, yaw), v_tb_t = C_n_t v_n, r_tb_t from the geodetic
    position, the initial bias estimates, the augmented states' nominal values zero.

    Parameters
    ----------
    initial : InitialState
    frame : frames.TangentialFrame
    layout : error_model.StateLayout
        The error-state layout (its augmented blocks get their aux entries).

    Returns
    -------
    (NavState, ndarray (3, 3))
        The state, and C_n_t (local NED to t at the initial position) for initial_covariance.
    """
    C_b_n = frames.euler_to_dcm(*initial.attitude)
    C_n_t = frame.C_t_n(initial.lat_deg, initial.lon_deg).T
    state = NavState(
        time=float(initial.time), C_b_t=C_n_t @ C_b_n,
        v_tb_t=C_n_t @ np.asarray(initial.velocity_n, float),
        r_tb_t=frame.from_geodetic(initial.lat_deg, initial.lon_deg, initial.height),
        b_a=np.array(initial.accel_bias, float), b_g=np.array(initial.gyro_bias, float),
        aux={a.name: np.zeros(a.size) for a in layout.augmented})
    return state, C_n_t


def initial_covariance(initial: InitialState, layout: em.StateLayout, noise, C_n_t):
    """P0 (n x n, layout's order, SI, Eq. 37): the attitude sigmas through the Euler-error
    Jacobian, velocity and position sigmas (NED) rotated to t; the bias variances turn-on plus
    in-run from `noise` (config's [imu] section) unless initial gives their sigmas; the scale
    factors' and the misalignment and augmented blocks' priors; with a lever-arm state
    (measurements/calibration.py) and a start from an antenna fix (initial.from_antenna_fix)
    the initial position's error coupled to it: the start is a fix minus C_b_t l^, so
    P_rr += C P_ll C^T and P_rl = -C P_ll (with_initial_lever_arm).

    Parameters
    ----------
    initial : InitialState
    layout : error_model.StateLayout
    noise : config.ImuConfig
        The [imu] noise figures, SI.
    C_n_t : ndarray (3, 3)
        Local NED to t at the initial position (initial_nominal_state).

    Returns
    -------
    ndarray (n, n)
    """
    E = frames.euler_error_jacobian(*initial.attitude)
    P0 = np.zeros((layout.n, layout.n))
    P_psi_n = E @ np.diag(np.asarray(initial.attitude_std) ** 2) @ E.T
    P0[em.PSI, em.PSI] = C_n_t @ P_psi_n @ C_n_t.T
    P0[em.VEL, em.VEL] = C_n_t @ np.diag(np.asarray(initial.velocity_std) ** 2) @ C_n_t.T
    P0[em.POS, em.POS] = C_n_t @ np.diag(np.asarray(initial.position_std) ** 2) @ C_n_t.T
    # the bias sums turn-on + in-run (error_model: random walk from that variance)
    ba_var = (np.full(3, noise.accel_bias_std ** 2 + noise.accel_bias_markov_std ** 2)
              if initial.accel_bias_std is None else np.asarray(initial.accel_bias_std) ** 2)
    bg_var = (np.full(3, noise.gyro_bias_std ** 2 + noise.gyro_bias_markov_std ** 2)
              if initial.gyro_bias_std is None else np.asarray(initial.gyro_bias_std) ** 2)
    P0[em.BA, em.BA] = np.diag(ba_var)
    P0[em.BG, em.BG] = np.diag(bg_var)
    if layout.scale_factors:
        P0[em.SA, em.SA] = np.eye(3) * noise.accel_scale_factor_std ** 2
        P0[em.SG, em.SG] = np.eye(3) * noise.gyro_scale_factor_std ** 2
    P0 = layout.initial_covariance_augmented(P0)
    if not initial.from_antenna_fix:
        return P0
    C_b_t = C_n_t @ frames.euler_to_dcm(*initial.attitude)
    return with_initial_lever_arm(P0, layout, C_b_t)
