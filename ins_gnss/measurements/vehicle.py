"""Vehicle aiding: the non-holonomic constraint, zero velocity, zero angular rate and
the odometer, each a Measurement (measurements/base.py) that Navigator.push_measurement takes.

Velocity of a vehicle point P (lever arm l_b from the IMU, m, body FRD) in body axes:

    u_b = C_t_b v_tb_t + omega_tb_b x l_b,        omega_tb_b = omega_ib_b - C_t_b omega_ie_t

and in the vehicle frame (x along the car's axis, y right, z down), rotated from the body frame
by a residual mounting pitch theta_m and yaw psi_m (the random-constant state MOUNTING, radians,
nominal values in NavState.aux; absent: zero):

    u_v = C_v_b^T u_b,        C_v_b = Rz(psi_m) Ry(theta_m)   (frames.euler_to_dcm(0, theta, psi))

(roll about the vehicle axis does not matter: it mixes two components that are both zero).
Linearized, truth minus estimate (docs/math.md, Eq. 1-2, 43-44), with C = C^_b_t, v = v^_tb_t, omega^ the corrected
angular rate and D_g = diag(1 / (1 + s^_g)) (I without scale-factor states; with misalignment
states (I + diag(s^_g) + M^_g)^-1, and + [l x] D_g J(omega^) delta_m_g below):

    delta u_b = C^T delta_v + (C^T [v x] + [l x] C^T [omega_ie_t x]) delta_psi
                + [l x] D_g (delta_b_g + diag(omega^) delta_s_g)
    d u_v / d theta_m = -Ry^T [e_y x] Rz^T u_b,      d u_v / d psi_m = -Ry^T Rz^T [e_z x] u_b

(delta C_t_b = -C^T [delta_psi x] from C_b_t = (I + [delta_psi x]) C^_b_t, and
delta omega_ib_b = -D_g (delta_b_g + diag(omega^) delta_s_g), error_model's sensor model).

    NonHolonomic     z = 0 = (u_v)_y,z + noise              dz = -(u^_v)_y,z
    Odometer         z = (1 + k) (u_v)_x + noise            dz = z - (1 + k^) (u^_v)_x
                     (k: odometer scale factor, the random-constant state ODOMETER_SCALE)
    ZeroVelocity     z = 0 = v_tb_t + noise                 dz = -v^,   H_v = I
    ZeroAngularRate  z = mean raw gyro over a window at rest = b_g + A_g C_t_b omega_ie_t,
                     A_g = I + diag(s_g) + M_g,   dz = z - b^_g - A^_g C^T omega_ie_t,
                     H_bg = I, H_sg = diag(C^T omega_ie_t), H_mg = J(C^T omega_ie_t),
                     H_psi = A^_g C^T [omega_ie_t x]

The rate in the lever-arm term is the measurement's own `omega_ib_b_raw` (the mean raw gyro
over a short window before `time`, bias-corrected here with the state's estimate) when given,
else the engine's rate of the last IMU interval (imu.omega_ib_b), which on a vibrating mount
carries degrees per second of vibration that is no motion of the vehicle.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..error_model import (AugmentedState, correction_matrix, misalignment_jacobian,
                           sensor_matrix, times_correction)
from ..frames import skew
from .base import finite_time, finite_vector, positive_sigma

MOUNTING = "vehicle_mounting"          # augmented state: residual pitch, yaw (rad) of the vehicle axes
ODOMETER_SCALE = "odometer_scale"      # augmented state: odometer scale factor k (dimensionless)
_E_Y, _E_Z = skew(np.array([0.0, 1.0, 0.0])), skew(np.array([0.0, 0.0, 1.0]))


def vehicle_states(vehicle, odometer=False) -> tuple:
    """The augmented states a config.VehicleConfig asks for: MOUNTING (2, random constants of
    prior nhc_mounting_std) with the non-holonomic constraint, ODOMETER_SCALE (1, prior
    odometer_scale_std) when an odometer is used; a zero prior means no state."""
    states = []
    if vehicle.non_holonomic and vehicle.nhc_mounting_std > 0:
        states.append(AugmentedState(MOUNTING, 2, sigma=vehicle.nhc_mounting_std))
    if odometer and vehicle.odometer_scale_std > 0:
        states.append(AugmentedState(ODOMETER_SCALE, 1, sigma=vehicle.odometer_scale_std))
    return tuple(states)


def corrected_rate(state, omega_ib_b_raw):
    """omega^_ib_b = D_g (omega~ - b^_g) (rad/s) of a raw body-axes gyro rate: (omega~ - b^_g) /
    (1 + s^_g) while M^_g = 0 (as error_model.times_correction)."""
    rate = np.asarray(omega_ib_b_raw, float) - state.b_g
    if state.m_g.any():
        return correction_matrix(state.s_g, state.m_g) @ rate
    return rate / (1.0 + state.s_g)


def vehicle_velocity(state, imu, lever_arm_b, omega_ib_b):
    """(u_v (3,), H (3, n)): the velocity of the vehicle point at lever_arm_b (m, body FRD) in
    the vehicle frame (m/s) and its Jacobian with respect to the error state (module docstring);
    omega_ib_b is the corrected angular rate (rad/s) for the lever-arm term."""
    layout = imu.layout
    C = state.C_b_t
    C_t_b = C.T
    lever = np.asarray(lever_arm_b, float)
    omega_tb_b = omega_ib_b - C_t_b @ imu.omega_ie_t
    L = skew(lever)
    u_b = C_t_b @ state.v_tb_t - L @ omega_tb_b              # omega x l = -[l x] omega
    H_b = np.zeros((3, layout.n))
    H_b[:, layout["v"]] = C_t_b
    H_b[:, layout["psi"]] = C_t_b @ skew(state.v_tb_t) + L @ C_t_b @ skew(imu.omega_ie_t)
    LD = times_correction(L, state.s_g, state.m_g)
    H_b[:, layout["b_g"]] = LD
    if layout.scale_factors:
        H_b[:, layout["s_g"]] = LD * omega_ib_b
    if "m_g" in layout:
        H_b[:, layout["m_g"]] = LD @ misalignment_jacobian(omega_ib_b)
    if MOUNTING not in layout:
        return u_b, H_b
    pitch, yaw = state.aux[MOUNTING]
    cp, sp, cy, sy = math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    R_y = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])      # Ry(pitch)
    R_z = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])      # Rz(yaw)
    A = R_y.T @ R_z.T                                          # C_v_b^T
    H = A @ H_b
    sl = layout[MOUNTING]
    H[:, sl.start] = -R_y.T @ _E_Y @ R_z.T @ u_b
    H[:, sl.start + 1] = -A @ _E_Z @ u_b
    return A @ u_b, H


def _owner(what, time) -> str:
    """'WHAT measurement at t=...' for error messages, after checking the time is finite."""
    owner = f"{what} measurement at t={time!r}"
    finite_time(owner, time)
    return owner


class _VehiclePoint:
    """What NonHolonomic and Odometer share: a point at lever_arm_b, a 1-sigma, an optional
    mean raw rate; `_velocity` gives (u_v, H) of vehicle_velocity for it."""

    def validate(self):
        owner = _owner(self.kind, self.time)
        positive_sigma(owner, "sigma", self.sigma, 1)
        finite_vector(owner, "lever_arm_b", self.lever_arm_b, 3)
        if self.omega_ib_b_raw is not None:
            finite_vector(owner, "omega_ib_b_raw", self.omega_ib_b_raw, 3)

    def _velocity(self, state, imu):
        raw = self.omega_ib_b_raw
        omega = imu.omega_ib_b if raw is None else corrected_rate(state, raw)
        return vehicle_velocity(state, imu, self.lever_arm_b, omega)


@dataclass(frozen=True, eq=False)
class NonHolonomic(_VehiclePoint):
    """The vehicle point at lever_arm_b (m, body FRD from the IMU, e.g. the rear axle's centre
    on the ground) neither slips sideways nor leaves the road: its lateral and vertical velocity
    in the vehicle frame are zero, each with 1-sigma `sigma` (m/s). omega_ib_b_raw: the mean raw
    gyro rate (rad/s, body) over a short window before `time`, or None (module docstring)."""
    time: float
    sigma: float
    lever_arm_b: np.ndarray
    omega_ib_b_raw: np.ndarray | None = None
    index: int = -1
    kind = "nhc"

    def innovation(self, state, imu):
        u_v, H = self._velocity(state, imu)
        return -u_v[1:], H[1:], np.eye(2) * self.sigma ** 2


@dataclass(frozen=True, eq=False)
class Odometer(_VehiclePoint):
    """A signed speed (m/s, positive forward) of the wheel at lever_arm_b (m, body FRD) along
    the vehicle's forward axis, 1-sigma `sigma` (m/s); the odometer reads (1 + k) times the true
    speed, k the ODOMETER_SCALE state when the layout has it (else exactly 1)."""
    time: float
    speed: float
    sigma: float
    lever_arm_b: np.ndarray
    omega_ib_b_raw: np.ndarray | None = None
    index: int = -1
    kind = "odometer"

    def validate(self):
        super().validate()
        finite_vector(f"odometer measurement at t={self.time!r}", "speed", self.speed, 1)

    def innovation(self, state, imu):
        u_v, H_u = self._velocity(state, imu)
        layout = imu.layout
        scale = 1.0
        H = H_u[:1]
        if ODOMETER_SCALE in layout:
            scale += float(state.aux[ODOMETER_SCALE][0])
            H = H * scale
            H[0, layout[ODOMETER_SCALE]] = u_v[0]
        return np.array([self.speed - scale * u_v[0]]), H, np.array([[self.sigma ** 2]])


def _identity_on(layout, block):
    """H (3, n_sensor) with I on `block`'s columns (a direct measurement of that block)."""
    H = np.zeros((3, layout.n_sensor))
    H[:, layout[block]] = np.eye(3)
    return H


def _moving(state, max_speed) -> bool:
    """Whether the nominal speed |v^_tb_t| exceeds max_speed (m/s): the filter knows the
    vehicle moves, and a zero-velocity or zero-rate update is refused (a NaN innovation, which
    the engine rejects and records)."""
    return float(np.linalg.norm(state.v_tb_t)) > max_speed


@dataclass(frozen=True, eq=False)
class ZeroVelocity:
    """The IMU is at rest in the Earth-fixed frame: v_tb_t = 0 with 1-sigma `sigma` (m/s) per
    axis (ZUPT). Refused (NaN innovation, recorded as rejected) when the nominal speed exceeds
    max_speed (m/s): a stop detected where the vehicle moves at constant velocity."""
    time: float
    sigma: float
    max_speed: float = math.inf
    index: int = -1
    kind = "zupt"

    def validate(self):
        positive_sigma(_owner("zero-velocity", self.time), "sigma", self.sigma, 1)

    def innovation(self, state, imu):
        dz = np.full(3, np.nan) if _moving(state, self.max_speed) else -state.v_tb_t
        return dz, _identity_on(imu.layout, "v"), np.eye(3) * self.sigma ** 2


@dataclass(frozen=True, eq=False)
class ZeroAngularRate:
    """The body does not rotate relative to the Earth (heading hold, ZARU): omega_raw_b is the
    mean raw gyro rate (rad/s, body axes, before bias correction) over a window at rest ending
    at `time`, R (3, 3) its noise covariance ((rad/s)^2); it measures the gyro bias plus the
    Earth rate (module docstring). Refused like ZeroVelocity above max_speed (m/s)."""
    time: float
    omega_raw_b: np.ndarray
    R: np.ndarray
    max_speed: float = math.inf
    index: int = -1
    kind = "zaru"

    def validate(self):
        owner = _owner("zero-angular-rate", self.time)
        finite_vector(owner, "omega_raw_b", self.omega_raw_b, 3)
        R = finite_vector(owner, "R", self.R, 9).reshape(3, 3)
        if not np.allclose(R, R.T) or np.any(np.linalg.eigvalsh(R) <= 0):
            raise ValueError(f"{owner}: R must be symmetric positive definite, got {R.tolist()}")

    def innovation(self, state, imu):
        layout = imu.layout
        earth_b = state.C_b_t.T @ imu.omega_ie_t
        A = sensor_matrix(state.s_g, state.m_g)                         # D_g^-1
        dz = np.asarray(self.omega_raw_b, float) - state.b_g - A @ earth_b
        H = _identity_on(layout, "b_g")
        H[:, layout["psi"]] = A @ (state.C_b_t.T @ skew(imu.omega_ie_t))
        if layout.scale_factors:
            H[:, layout["s_g"]] = np.diag(earth_b)
        if "m_g" in layout:
            H[:, layout["m_g"]] = misalignment_jacobian(earth_b)
        if _moving(state, self.max_speed):
            dz = np.full(3, np.nan)
        return dz, H, np.asarray(self.R, float)
