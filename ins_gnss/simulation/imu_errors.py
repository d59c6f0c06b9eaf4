"""The IMU error model: seed Eq. 15-16, its presets, one draw of its constants, and its
application to the exact increments.

IMU errors (seed Eq. 15-16), applied to the interval-mean rates omega, f:

    f~     = b_a + (I + M_a) f + nl_a + w_a,        nl_a = K2 * f^2 (per axis)
    omega~ = b_g + (I + M_g) omega + G_g f + w_g

b = turn-on constant N(0, bias_std^2) + first-order Gauss-Markov, exact discretization
b_k = exp(-dt/tau) b_{k-1} + sqrt(1 - exp(-2 dt/tau)) sigma n_k, b_0 ~ N(0, sigma^2); b_k is the
bias of the row ending at t_k. M = scale factor (diagonal) + misalignment (off-diagonal). The
white noise is a random increment: std ARW [rad/sqrt(s)] sqrt(dt) in dtheta, VRW [m/s/sqrt(s)]
sqrt(dt) in dv (ARW [deg/sqrt(h)] * pi/180/60, VRW [m/s/sqrt(h)] / 60).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..units import (DEG_PER_HOUR, DEG_PER_ROOT_HOUR, M_PER_S_PER_ROOT_HOUR, MICRO_G, MILLI_G,
                     PPM, STANDARD_GRAVITY)

G_UNIT = STANDARD_GRAVITY                # m/s^2 per g (the simulator's name for it)
MILLIRAD = 1.0e-3                        # rad per mrad


@dataclass(frozen=True)
class ImuErrorModel:
    """Every term of seed Eq. 15-16, in datasheet units (converted to SI by `realize`).

    Random terms are 1-sigma values drawn per axis (per element for M, G): turn-on bias,
    Gauss-Markov bias instability (correlation time bias_corr_time), scale factor (diagonal of
    M, ppm), misalignment (off-diagonal of M, mrad), accelerometer non-linearity K2
    (nl_a = K2 f^2, ug/g^2), gyro g-sensitivity (every element of G_g, deg/h/g); white noise from
    ARW / VRW. The explicit_* fields, when given, replace the corresponding random draw:
    explicit_gyro_bias (deg/h) and explicit_accel_bias (mg) per axis, explicit_M_g and
    explicit_M_a (3x3, dimensionless), explicit_K2_a (ug/g^2 per axis), explicit_G_g (3x3, deg/h/g).
    """
    gyro_arw: float = 0.0                 # deg/sqrt(h)
    accel_vrw: float = 0.0                # m/s/sqrt(h)
    gyro_bias_std: float = 0.0            # deg/h, turn-on
    accel_bias_std: float = 0.0           # mg, turn-on
    gyro_bias_instability: float = 0.0    # deg/h, Gauss-Markov 1-sigma
    accel_bias_instability: float = 0.0   # mg, Gauss-Markov 1-sigma
    bias_corr_time: float = 1000.0        # s
    gyro_scale_factor: float = 0.0        # ppm
    accel_scale_factor: float = 0.0       # ppm
    gyro_misalignment: float = 0.0        # mrad
    accel_misalignment: float = 0.0       # mrad
    accel_nonlinearity: float = 0.0       # ug/g^2
    gyro_g_sensitivity: float = 0.0       # deg/h/g
    explicit_gyro_bias: tuple | None = None
    explicit_accel_bias: tuple | None = None
    explicit_M_g: tuple | None = None
    explicit_M_a: tuple | None = None
    explicit_K2_a: tuple | None = None
    explicit_G_g: tuple | None = None

    @classmethod
    def preset(cls, name, **overrides) -> "ImuErrorModel":
        """A named grade (perfect, mems, tactical, consumer) with any field overridden."""
        if name not in IMU_PRESETS:
            raise InputError(f"imu_errors (--imu): unknown IMU grade {name!r} "
                             f"(known: {', '.join(IMU_PRESETS)})")
        return IMU_PRESETS[name].replace(**overrides)

    def replace(self, **overrides) -> "ImuErrorModel":
        names = {f.name for f in dataclasses.fields(self)}
        unknown = [k for k in overrides if k not in names]
        if unknown:
            raise InputError(f"IMU error model: unknown term {unknown[0]!r} "
                             f"(known: {', '.join(sorted(names))})")
        return dataclasses.replace(self, **overrides)

    def validate(self):
        """Raise InputError for a negative or non-finite 1-sigma or a bad correlation time."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name.startswith("explicit_"):
                if value is not None:
                    shape = (3, 3) if f.name[-3:] in ("M_g", "M_a", "G_g") else (3,)
                    arr = np.asarray(value, dtype=float)
                    if arr.shape != shape or not np.all(np.isfinite(arr)):
                        raise InputError(f"IMU error model: {f.name} must be {shape} finite "
                                         f"numbers, got {value!r}")
                continue
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise InputError(f"IMU error model: {f.name} must be a finite number >= 0, "
                                 f"got {value!r}")
        if self.bias_corr_time <= 0:
            raise InputError(f"IMU error model: bias_corr_time must be > 0 s, "
                             f"got {self.bias_corr_time!r}")

    def realize(self, rng: np.random.Generator) -> "ImuErrorRealization":
        """Draw the constant terms (SI). The draws use rng identically whatever the values, so a
        changed magnitude does not shift any other term's random numbers."""
        self.validate()
        n = rng.standard_normal(3 + 3 + 9 + 9 + 3 + 9)
        z_bg, z_ba, z_Mg, z_Ma, z_K2, z_G = (n[0:3], n[3:6], n[6:15].reshape(3, 3),
                                            n[15:24].reshape(3, 3), n[24:27], n[27:36].reshape(3, 3))
        eye = np.eye(3, dtype=bool)

        def mis(z, sf, ma):
            return np.where(eye, sf * PPM * z, ma * MILLIRAD * z)

        def pick(explicit, drawn, scale=1.0):
            return drawn if explicit is None else np.asarray(explicit, dtype=float) * scale

        return ImuErrorRealization(
            gyro_bias=pick(self.explicit_gyro_bias, self.gyro_bias_std * DEG_PER_HOUR * z_bg,
                           DEG_PER_HOUR),
            accel_bias=pick(self.explicit_accel_bias, self.accel_bias_std * MILLI_G * z_ba, MILLI_G),
            M_g=pick(self.explicit_M_g, mis(z_Mg, self.gyro_scale_factor, self.gyro_misalignment)),
            M_a=pick(self.explicit_M_a, mis(z_Ma, self.accel_scale_factor, self.accel_misalignment)),
            K2_a=pick(self.explicit_K2_a, self.accel_nonlinearity * z_K2) * MICRO_G / G_UNIT ** 2,
            G_g=pick(self.explicit_G_g, self.gyro_g_sensitivity * z_G) * DEG_PER_HOUR / G_UNIT,
            gyro_arw=self.gyro_arw * DEG_PER_ROOT_HOUR,
            accel_vrw=self.accel_vrw * M_PER_S_PER_ROOT_HOUR,
            gyro_bias_instability=self.gyro_bias_instability * DEG_PER_HOUR,
            accel_bias_instability=self.accel_bias_instability * MILLI_G,
            bias_corr_time=float(self.bias_corr_time))

    def unmodelled_terms(self) -> dict:
        """The terms the filter's config cannot express, with their values (datasheet units);
        scale factors and misalignment are written as [imu] keys (add_error_model_keys)."""
        terms = {}
        for name in ("accel_nonlinearity", "gyro_g_sensitivity",
                     "explicit_M_g", "explicit_M_a", "explicit_K2_a", "explicit_G_g"):
            value = getattr(self, name)
            if value is not None and np.any(np.asarray(value) != 0):
                terms[name] = value
        return terms


IMU_PRESETS = {
    "perfect": ImuErrorModel(),
    "mems": ImuErrorModel(gyro_arw=0.3, accel_vrw=0.1, gyro_bias_std=10.0, accel_bias_std=3.0,
                          gyro_bias_instability=3.0, accel_bias_instability=0.2,
                          bias_corr_time=1000.0),
    "tactical": ImuErrorModel(gyro_arw=0.05, accel_vrw=0.03, gyro_bias_std=1.0,
                              accel_bias_std=0.3, gyro_bias_instability=0.3,
                              accel_bias_instability=0.05, bias_corr_time=1000.0),
    "consumer": ImuErrorModel(gyro_arw=0.5, accel_vrw=0.3, gyro_bias_std=100.0,
                              accel_bias_std=10.0, gyro_bias_instability=20.0,
                              accel_bias_instability=1.0, bias_corr_time=300.0),
}


@dataclass(frozen=True)
class ImuErrorRealization:
    """One draw of the Eq. 15-16 constants, SI: turn-on biases (rad/s, m/s^2), M_g, M_a
    (dimensionless 3x3), K2_a (per axis, 1/(m/s^2): nl_a = K2_a f^2), G_g (rad/s per m/s^2), white
    noise ARW (rad/sqrt(s)) and VRW (m/s/sqrt(s)), Gauss-Markov sigmas (rad/s, m/s^2) and tau (s)."""
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    M_g: np.ndarray
    M_a: np.ndarray
    K2_a: np.ndarray
    G_g: np.ndarray
    gyro_arw: float
    accel_vrw: float
    gyro_bias_instability: float
    accel_bias_instability: float
    bias_corr_time: float


def gauss_markov(normals, dt, sigma, tau):
    """First-order Gauss-Markov sequence from standard normals (n, m), exact discretization:

        b_0 = sigma n_0,   b_k = phi b_{k-1} + sqrt(1 - phi^2) sigma n_k,   phi = exp(-dt/tau)

    (stationary from the start, 1-sigma `sigma`, correlation time tau s, step dt s). Vectorized
    in blocks: b_{s+j} = phi^j (phi b_{s-1} + sum_{i<=j} phi^-i d_{s+i}) with phi^-j <= e^30.
    """
    normals = np.asarray(normals, dtype=float)
    if sigma == 0.0 or normals.shape[0] == 0:
        return np.zeros_like(normals)
    drive = sigma * math.sqrt(-math.expm1(-2.0 * dt / tau)) * normals
    drive[0] = sigma * normals[0]
    phi = math.exp(-dt / tau)
    block = max(1, int(30.0 * tau / dt))
    out = np.empty_like(drive)
    state = np.zeros(normals.shape[1:])
    for start in range(0, drive.shape[0], block):
        seg = drive[start:start + block]
        pw = np.exp(-np.arange(seg.shape[0]) * (dt / tau)).reshape((-1,) + (1,) * (seg.ndim - 1))
        out[start:start + seg.shape[0]] = pw * (phi * state + np.cumsum(seg / pw, axis=0))
        state = out[start + seg.shape[0] - 1]
    return out


def apply_imu_errors(dtheta_b, dv_b, dt, realization: ImuErrorRealization, rngs):
    """Measured increments and the true bias history (seed Eq. 15-16, see the module docstring).

    dtheta_b, dv_b (N, 3): true increments (rad, m/s); dt (s): interval length; rngs: dict of
    Generators 'gyro_bias', 'accel_bias', 'gyro_noise', 'accel_noise'. Returns
    (dtheta~ (N, 3) rad, dv~ (N, 3) m/s, b_g (N, 3) rad/s, b_a (N, 3) m/s^2) with

        dtheta~ = (b_g + (I + M_g) omega + G_g f) dt + ARW sqrt(dt) n_g
        dv~     = (b_a + (I + M_a) f + K2 f^2) dt + VRW sqrt(dt) n_a
    with omega = dtheta/dt, f = dv/dt.
    """
    r = realization
    n = dtheta_b.shape[0]
    b_g = r.gyro_bias + gauss_markov(rngs["gyro_bias"].standard_normal((n, 3)), dt,
                                     r.gyro_bias_instability, r.bias_corr_time)
    b_a = r.accel_bias + gauss_markov(rngs["accel_bias"].standard_normal((n, 3)), dt,
                                      r.accel_bias_instability, r.bias_corr_time)
    w_g = r.gyro_arw * math.sqrt(dt) * rngs["gyro_noise"].standard_normal((n, 3))
    w_a = r.accel_vrw * math.sqrt(dt) * rngs["accel_noise"].standard_normal((n, 3))
    dtheta_m = dtheta_b + dtheta_b @ r.M_g.T + dv_b @ r.G_g.T + b_g * dt + w_g
    dv_m = dv_b + dv_b @ r.M_a.T + r.K2_a * dv_b ** 2 / dt + b_a * dt + w_a
    return dtheta_m, dv_m, b_g, b_a
