"""Scenario simulator: exact truth, exact IMU (inverse mechanization), Eq. 15-16 errors, GNSS.

Truth (profiles in scenarios.py). The histories give the local-NED velocity v_eb^n(tau) and the
attitude C_b^n = Rz(yaw) Ry(pitch) Rx(roll) analytically. The position solves

    dL/dt = v_N / (R_N(L) + h),   dlambda/dt = v_E / ((R_E(L) + h) cos L),   dh/dt = -v_D

by Gauss-Legendre collocation (s nodes, order 2s) on a grid that contains every epoch needed
and every profile breakpoint, so position is consistent with velocity to rounding. In the
tangential frame t (Earth-fixed, NED axes at the origin), with C_n^t = C_e^t C_n^e(L, lambda)
and the transport rate omega_en^n = (v_E/(R_E+h), -v_N/(R_N+h), -v_E tan L/(R_E+h)):

    r_tb^t = C_e^t (r_eb^e - r_et^e),   v_tb^t = C_n^t v_eb^n,   C_b^t = C_n^t C_b^n
    a_tb^t = dv_tb^t/dt = C_n^t (dv_eb^n/dt + omega_en^n x v_eb^n)
    omega_tb^b = C_n^b omega_en^n + omega_nb^b,
    omega_nb^b = (roll' - yaw' sin pitch,
                  pitch' cos roll + yaw' sin roll cos pitch,
                  -pitch' sin roll + yaw' cos roll cos pitch)

Exact IMU (inverting seed Eq. 1 and 4):

    omega_ib^b = omega_tb^b + C_t^b omega_ie^t                                      (rad/s)
    f_ib^b     = C_t^b (a_tb^t + 2 omega_ie^t x v_tb^t - g^t(r_tb^t))                (m/s^2)

with g^t = TangentialFrame.gravity_t (WGS-84 normal gravity, the filter's model). The
increments over (t_{k-1}, t_k] are dtheta_b = int omega_ib^b dt (rad) and dv_b = int f_ib^b dt
(m/s), Gauss-Legendre quadrature of the analytic rates split at breakpoints: what an IMU
outputs (integrated rates, not rotation vectors). The rates form is increments / dt.

IMU errors (seed Eq. 15-16), applied to the interval-mean rates omega, f:

    f~     = b_a + (I + M_a) f + nl_a + w_a,        nl_a = K2 * f^2 (per axis)
    omega~ = b_g + (I + M_g) omega + G_g f + w_g

b = turn-on constant N(0, bias_std^2) + first-order Gauss-Markov, exact discretization
b_k = exp(-dt/tau) b_{k-1} + sqrt(1 - exp(-2 dt/tau)) sigma n_k, b_0 ~ N(0, sigma^2); b_k is the
bias of the row ending at t_k. M = scale factor (diagonal) + misalignment (off-diagonal). The
white noise is a random increment: std ARW [rad/sqrt(s)] sqrt(dt) in dtheta, VRW [m/s/sqrt(s)]
sqrt(dt) in dv (ARW [deg/sqrt(h)] * pi/180/60, VRW [m/s/sqrt(h)] / 60).

GNSS at the antenna (lever arm l^b, body FRD, IMU to antenna):

    r_ta^t = r_tb^t + C_b^t l^b,    v_ta^t = v_tb^t + C_b^t (omega_tb^b x l^b)

reported as geodetic lat/lon/h and local-NED velocity (at the antenna), with Gaussian noise in
local NED (sigma_h north/east, sigma_v down, sigma_vel per velocity axis). The velocity noise is
white; the position noise per NED axis is e_k = sigma (sqrt(c) u_k + sqrt(1 - c) n_k): a share c
(`gnss_correlated_fraction`) of its variance first-order Gauss-Markov with correlation time tau
(`gnss_correlation_time`), u_k a unit-variance sequence on the fix epochs discretized exactly
(gauss_markov), stationary from the first epoch, the rest white (c = 0 or tau = 0: all white).

Time: IMU rows at t_k = t0 + k / imu_rate, k = 0..N (row k covers (t_{k-1}, t_k]); truth epochs
are IMU sample times; GNSS epochs at t0 + gnss_time_offset + j / gnss_rate, by default not on
IMU sample times. tau = t - t0 is the time since the start.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import earth, frames, io
from .config import DEG_PER_HOUR, DEG_PER_ROOT_HOUR, M_PER_S_PER_ROOT_HOUR, MILLI_G
from .errors import InputError
from .scenarios import PROFILES, Profile, make_profile

DEG = frames.DEG                         # rad per degree
G_UNIT = 9.80665                         # m/s^2 per g
MICRO_G = 9.80665e-6                     # m/s^2 per ug
PPM = 1.0e-6                             # per ppm
MILLIRAD = 1.0e-3                        # rad per mrad
GNSS_SIGMA_FLOOR = 1.0e-3                # m, m/s: sigma reported for noise-free GNSS (must be > 0)

DEFAULT_T0 = 345600.0                    # s, GPS seconds of week (Monday 00:00)
DEFAULT_ORIGIN = (35.0, 139.0, 40.0)     # deg, deg, m
DEFAULT_LEVER_ARM = (0.5, 0.2, -1.0)     # m, body FRD
DEFAULT_GNSS_TIME_OFFSET = 0.0037        # s, GNSS epochs between IMU samples
MAX_STEP = 0.02                          # s, longest collocation sub-interval of the truth path
CHUNK = 50000                            # sub-intervals per vectorized kinematics evaluation


# --------------------------------------------------------------------------------------------
# Truth kinematics
# --------------------------------------------------------------------------------------------

def _gauss_legendre(n_nodes):
    """Nodes c (fractions of the sub-interval), weights b and the collocation matrix
    A_il = int_0^{c_i} l_l(x) dx (l_l the Lagrange basis on the nodes), on [0, 1]."""
    x, w = np.polynomial.legendre.leggauss(n_nodes)
    c, b = 0.5 * (x + 1.0), 0.5 * w
    powers = np.arange(n_nodes)
    V = c[:, None] ** powers
    W = c[:, None] ** (powers + 1) / (powers + 1)
    return c, b, W @ np.linalg.inv(V)


def _mv(C, v):
    """C v for stacks: (N, 3, 3) @ (N, 3) -> (N, 3)."""
    return np.einsum("nij,nj->ni", C, v)


def _mtv(C, v):
    """C^T v for stacks: (N, 3, 3), (N, 3) -> (N, 3)."""
    return np.einsum("nji,nj->ni", C, v)


def _gravity_t_many(frame, r_tb_t):
    """g_b^t = C_e^t g_b^e(r_et^e + C_t^e r_tb^t) (m/s^2) for r_tb_t of shape (N, 3): the
    stacked form of TangentialFrame.gravity_t (which takes one point)."""
    return earth.gravity_ecef(frame.r_eb_e(r_tb_t)) @ frame.C_e_t.T


def _velocity_n(p):
    """v_eb^n = v (cos g cos psi, cos g sin psi, -sin g) and its time derivative (m/s, m/s^2)."""
    cg, sg, cp, sp = np.cos(p.gamma), np.sin(p.gamma), np.cos(p.heading), np.sin(p.heading)
    u = np.stack([cg * cp, cg * sp, -sg], -1)
    du = np.stack([-sg * p.gamma_dot * cp - cg * sp * p.heading_dot,
                   -sg * p.gamma_dot * sp + cg * cp * p.heading_dot,
                   -cg * p.gamma_dot], -1)
    return p.speed[:, None] * u + 0.0, p.speed_dot[:, None] * u + p.speed[:, None] * du  # no -0.0


@dataclass(frozen=True)
class Kinematics:
    """Truth states at times tau (s since start), SI; first axis = epoch.

    lat, lon (rad), height (m); r_tb_t (m), v_tb_t (m/s), a_tb_t = dv_tb_t/dt (m/s^2) in t;
    v_eb_n (m/s, local NED); C_b_n, C_b_t (N, 3, 3); roll, pitch, yaw (rad, relative to local
    NED); omega_tb_b, omega_ib_b (rad/s), f_ib_b (m/s^2) in body FRD.
    """
    tau: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    height: np.ndarray
    r_tb_t: np.ndarray
    v_tb_t: np.ndarray
    a_tb_t: np.ndarray
    v_eb_n: np.ndarray
    C_b_n: np.ndarray
    C_b_t: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    yaw: np.ndarray
    omega_tb_b: np.ndarray
    omega_ib_b: np.ndarray
    f_ib_b: np.ndarray


def kinematics(profile: Profile, frame: frames.TangentialFrame, tau, geodetic) -> Kinematics:
    """All truth states at times tau (s, shape (N,)) given the geodetic position there
    (geodetic (N, 3): lat rad, lon rad, h m), by the equations of the module docstring."""
    tau = np.asarray(tau, dtype=float).ravel()
    lat, lon, hgt = geodetic[:, 0], geodetic[:, 1], geodetic[:, 2]
    p = profile.evaluate(tau)
    v_eb_n, a_eb_n = _velocity_n(p)
    R_N = earth.meridian_radius(lat) + hgt
    R_E = earth.transverse_radius(lat) + hgt
    omega_en_n = np.stack([v_eb_n[:, 1] / R_E, -v_eb_n[:, 0] / R_N,
                           -v_eb_n[:, 1] * np.tan(lat) / R_E], -1)
    C_n_t = np.swapaxes(frame.C_t_n_many(lat / DEG, lon / DEG), -1, -2)
    C_b_n = frames.euler_to_dcm_many(p.roll, p.pitch, p.heading)
    C_b_t = C_n_t @ C_b_n
    v_tb_t = _mv(C_n_t, v_eb_n)
    a_tb_t = _mv(C_n_t, a_eb_n + np.cross(omega_en_n, v_eb_n))
    sr, cr, sp, cp = np.sin(p.roll), np.cos(p.roll), np.sin(p.pitch), np.cos(p.pitch)
    omega_nb_b = np.stack([p.roll_dot - p.heading_dot * sp,
                           p.pitch_dot * cr + p.heading_dot * sr * cp,
                           -p.pitch_dot * sr + p.heading_dot * cr * cp], -1)
    omega_tb_b = _mtv(C_b_n, omega_en_n) + omega_nb_b
    r_tb_t = frame.from_geodetic(lat / DEG, lon / DEG, hgt)
    omega_ie_t = frame.omega_ie_t
    g_t = _gravity_t_many(frame, r_tb_t)
    omega_ib_b = omega_tb_b + _mtv(C_b_t, np.broadcast_to(omega_ie_t, v_tb_t.shape))
    f_ib_b = _mtv(C_b_t, a_tb_t + 2.0 * np.cross(omega_ie_t, v_tb_t) - g_t)
    return Kinematics(tau=tau, lat=lat, lon=lon, height=hgt, r_tb_t=r_tb_t, v_tb_t=v_tb_t,
                      a_tb_t=a_tb_t, v_eb_n=v_eb_n, C_b_n=C_b_n, C_b_t=C_b_t, roll=p.roll,
                      pitch=p.pitch, yaw=p.heading, omega_tb_b=omega_tb_b,
                      omega_ib_b=omega_ib_b, f_ib_b=f_ib_b)


@dataclass(frozen=True)
class TruthPath:
    """The position solution on a grid: knots (K,) s, nodes (K-1, s) s, weights (s,) (fractions
    of each sub-interval), geodetic (lat rad, lon rad, h m) at knots (K, 3) and nodes (K-1, s, 3)."""
    profile: Profile
    frame: frames.TangentialFrame
    knots: np.ndarray
    nodes: np.ndarray
    weights: np.ndarray
    geo_knots: np.ndarray
    geo_nodes: np.ndarray

    def index(self, tau):
        """Indices of the knots equal to tau (every tau must be a knot)."""
        idx = np.minimum(np.searchsorted(self.knots, tau), self.knots.size - 1)
        if np.any(self.knots[idx] != tau):
            raise ValueError("tau is not on the knot grid")
        return idx

    def states(self, tau) -> Kinematics:
        """Truth states at knot times tau."""
        idx = self.index(np.asarray(tau, dtype=float).ravel())
        return kinematics(self.profile, self.frame, self.knots[idx], self.geo_knots[idx])

    def rate_integrals(self):
        """int omega_ib^b dt and int f_ib^b dt over each sub-interval (K-1, 3): Gauss-Legendre."""
        n_sub, s = self.nodes.shape
        h = np.diff(self.knots)
        dtheta = np.empty((n_sub, 3))
        dv = np.empty((n_sub, 3))
        for start in range(0, n_sub, CHUNK):
            sl = slice(start, min(start + CHUNK, n_sub))
            m = sl.stop - sl.start
            k = kinematics(self.profile, self.frame, self.nodes[sl].ravel(),
                           self.geo_nodes[sl].reshape(-1, 3))
            w = (h[sl, None] * self.weights[None, :])[..., None]
            dtheta[sl] = (k.omega_ib_b.reshape(m, s, 3) * w).sum(axis=1)
            dv[sl] = (k.f_ib_b.reshape(m, s, 3) * w).sum(axis=1)
        return dtheta, dv


def _merge_knots(required, extras, tol=1e-9):
    """Sorted union of required times (kept bit-exact) and extras farther than tol from them."""
    required = np.unique(np.asarray(required, dtype=float))
    extras = np.unique(np.asarray(extras, dtype=float))
    if extras.size:
        i = np.clip(np.searchsorted(required, extras), 1, required.size - 1) if required.size > 1 \
            else np.zeros(extras.size, int)
        near = np.minimum(np.abs(extras - required[i]), np.abs(extras - required[i - 1]))
        extras = extras[near > tol]
        if extras.size > 1:
            extras = extras[np.concatenate([[True], np.diff(extras) > tol])]
    return np.union1d(required, extras)


def _fill_gaps(points, max_step):
    """Insert equally spaced points into every gap longer than max_step (s)."""
    gaps = np.diff(points)
    n = np.maximum(np.ceil(gaps / max_step - 1e-9).astype(int), 1)
    extra = n - 1
    if not extra.any():
        return points
    idx = np.repeat(np.arange(gaps.size), extra)
    first = np.repeat(np.cumsum(extra) - extra, extra)
    j = np.arange(idx.size) - first + 1
    return np.sort(np.concatenate([points, points[idx] + gaps[idx] * j / n[idx]]))


def solve_path(profile: Profile, frame: frames.TangentialFrame, tau_required, n_nodes=4,
               max_step=MAX_STEP, max_iterations=60) -> TruthPath:
    """Position history on a grid containing tau_required (s), 0 (where the position is the
    frame origin), the profile's breakpoints and gaps no longer than max_step (s).

    Gauss collocation, Y_i = y_j + h sum_l A_il F(Y_l), y_{j+1} = y_j + h sum_l b_l F(Y_l), solved
    for all sub-intervals at once by Picard iteration: F depends on position only through the
    radii and tan L, so each pass contracts the error by ~ (distance / Earth radius).
    """
    tau_required = np.asarray(tau_required, dtype=float).ravel()
    lo, hi = min(tau_required.min(), 0.0), max(tau_required.max(), 0.0)
    extras = np.concatenate([[0.0], profile.breakpoints(lo, hi)])
    knots = _fill_gaps(_merge_knots(tau_required, extras), max_step)
    i0 = int(np.argmin(np.abs(knots)))
    c, b, A = _gauss_legendre(n_nodes)
    h = np.diff(knots)
    nodes = knots[:-1, None] + h[:, None] * c[None, :]
    v_n, _ = _velocity_n(profile.evaluate(nodes.ravel()))
    v_n = v_n.reshape(nodes.shape + (3,))
    lat0, lon0, h0 = frame.lat0_deg * DEG, frame.lon0_deg * DEG, frame.h0
    d_nodes = np.zeros(nodes.shape + (3,))       # (lat, lon, h) - origin at the nodes
    d_knots = np.zeros((knots.size, 3))
    for _ in range(max_iterations):
        lat = lat0 + d_nodes[..., 0]
        hgt = h0 + d_nodes[..., 2]
        F = np.stack([v_n[..., 0] / (earth.meridian_radius(lat) + hgt),
                      v_n[..., 1] / ((earth.transverse_radius(lat) + hgt) * np.cos(lat)),
                      -v_n[..., 2]], -1)
        increments = h[:, None] * np.einsum("l,mlk->mk", b, F)
        cumulative = np.concatenate([np.zeros((1, 3)), np.cumsum(increments, axis=0)])
        d_knots = cumulative - cumulative[i0]
        d_new = d_knots[:-1, None, :] + h[:, None, None] * np.einsum("il,mlk->mik", A, F)
        change = np.abs(d_new - d_nodes).max(axis=(0, 1)) if d_new.size else np.zeros(3)
        d_nodes = d_new
        if change[0] < 1e-16 and change[1] < 1e-16 and change[2] < 1e-10:
            break
    else:                                                    # pragma: no cover - diverging profile
        raise RuntimeError(f"truth path did not converge (last change {change})")
    origin = np.array([lat0, lon0, h0])
    return TruthPath(profile=profile, frame=frame, knots=knots, nodes=nodes, weights=b,
                     geo_knots=origin + d_knots, geo_nodes=origin + d_nodes)


def truth_states(profile, frame, tau, n_nodes=4, max_step=MAX_STEP) -> Kinematics:
    """Truth states at any times tau (s since start)."""
    tau = np.asarray(tau, dtype=float).ravel()
    return solve_path(profile, frame, tau, n_nodes, max_step).states(tau)


def _interval_sums(path: TruthPath, tau_samples):
    """dtheta_b, dv_b over (tau_{k-1}, tau_k] for k = 1..len(tau_samples)-1 on a solved path."""
    dtheta_sub, dv_sub = path.rate_integrals()
    idx = path.index(tau_samples)
    end = idx[-1]                          # sub-intervals after the last sample do not count
    return (np.add.reduceat(dtheta_sub[:end], idx[:-1], axis=0),
            np.add.reduceat(dv_sub[:end], idx[:-1], axis=0))


def true_increments(profile, frame, tau_samples, n_nodes=4, subdivide=1, max_step=MAX_STEP):
    """Exact increments dtheta_b = int omega_ib^b dt (rad), dv_b = int f_ib^b dt (m/s) over
    (tau_{k-1}, tau_k], k = 1..len(tau_samples)-1 (sorted, s since start); each interval is
    split into `subdivide` equal parts (and at breakpoints), n_nodes Gauss nodes per part."""
    tau_samples = np.asarray(tau_samples, dtype=float)
    extra = []
    if subdivide > 1:
        f = np.arange(1, subdivide) / subdivide
        extra = (tau_samples[:-1, None] + np.diff(tau_samples)[:, None] * f).ravel()
    path = solve_path(profile, frame, np.concatenate([tau_samples, extra]), n_nodes, max_step)
    return _interval_sums(path, tau_samples)


# --------------------------------------------------------------------------------------------
# IMU errors (seed Eq. 15-16)
# --------------------------------------------------------------------------------------------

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


# --------------------------------------------------------------------------------------------
# The scenario
# --------------------------------------------------------------------------------------------

@dataclass
class ImuData:
    """IMU rows: time (N,) s; dtheta_b (N, 3) rad, dv_b (N, 3) m/s measured increments over
    (t_{k-1}, t_k]; dtheta_true_b, dv_true_b the error-free increments; dt (s) interval."""
    time: np.ndarray
    dt: float
    dtheta_b: np.ndarray
    dv_b: np.ndarray
    dtheta_true_b: np.ndarray
    dv_true_b: np.ndarray

    @property
    def gyro(self):
        """Mean measured angular rate over each interval, dtheta_b / dt (rad/s)."""
        return self.dtheta_b / self.dt

    @property
    def accel(self):
        """Mean measured specific force over each interval, dv_b / dt (m/s^2)."""
        return self.dv_b / self.dt


@dataclass
class GnssData:
    """GNSS fixes at the antenna (after outages): time (M,) s; lat, lon (deg), height (m);
    vel_n (M, 3) m/s local NED at the antenna; sigma_ned (M, 3) m and sigma_vel (M, 3) m/s as
    reported; true antenna r_ta_t (M, 3) m, v_ta_t (M, 3) m/s; has_velocity, has_sigmas: which
    optional column blocks the file carries."""
    time: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    height: np.ndarray
    vel_n: np.ndarray
    sigma_ned: np.ndarray
    sigma_vel: np.ndarray
    r_ta_t: np.ndarray
    v_ta_t: np.ndarray
    has_velocity: bool = True
    has_sigmas: bool = True


@dataclass
class TruthData:
    """Truth at the truth epochs (IMU sample times): time (N,) s, the Kinematics there
    (`states`: r_tb_t, v_tb_t, C_b_t, lat/lon rad, v_eb_n, roll/pitch/yaw rad, ...), the true
    biases gyro_bias (N, 3) rad/s and accel_bias (N, 3) m/s^2 of the IMU row at each epoch."""
    time: np.ndarray
    states: Kinematics
    gyro_bias: np.ndarray
    accel_bias: np.ndarray

    @property
    def lat_deg(self):
        return self.states.lat / DEG

    @property
    def lon_deg(self):
        return self.states.lon / DEG

    @property
    def height(self):
        return self.states.height

    @property
    def euler_deg(self):
        """(N, 3) roll, pitch, yaw in degrees, yaw in [0, 360)."""
        yaw = np.mod(self.states.yaw / DEG, 360.0)
        yaw = np.where(yaw >= 360.0, 0.0, yaw)
        return np.column_stack([self.states.roll / DEG, self.states.pitch / DEG, yaw])


@dataclass
class SimulationResult:
    """A whole scenario: IMU, GNSS and truth arrays, the frame, the error model and its draw,
    and the config document (datasheet units, docs/formats.md keys only)."""
    profile: Profile
    frame: frames.TangentialFrame
    t0: float
    imu: ImuData
    gnss: GnssData
    truth: TruthData
    imu_errors: ImuErrorModel
    imu_realization: ImuErrorRealization
    lever_arm_b: np.ndarray
    config: dict
    seed: int


def _finite(name, value, option, low=-math.inf, high=math.inf, low_open=False):
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} ({option}): expected a number, got {value!r}") from None
    if not math.isfinite(x) or x < low or x > high or (low_open and x == low):
        bound = (f"> {low:g}" if low_open else f">= {low:g}") if high == math.inf else \
            f"in {'(' if low_open else '['}{low:g}, {high:g}]"
        raise InputError(f"{name} ({option}): must be a finite number {bound}, got {value!r}")
    return x


def _vector3(name, value, option):
    try:
        vec = [float(v) for v in value]
    except (TypeError, ValueError):
        raise InputError(f"{name} ({option}): expected 3 numbers, got {value!r}") from None
    if len(vec) != 3 or not all(math.isfinite(v) for v in vec):
        raise InputError(f"{name} ({option}): expected 3 finite numbers, got {value!r}")
    return vec


SEED_STREAMS = ("imu_constants", "gyro_bias", "accel_bias", "gyro_noise", "accel_noise",
                "gnss_position", "gnss_velocity", "initial", "gnss_correlated")
# (SeedSequence.spawn children are numbered: a stream appended here leaves the others unchanged)


def simulate(profile="car", duration=600.0, imu_rate=100.0, gnss_rate=1.0, imu_errors="mems",
             seed=0, origin=DEFAULT_ORIGIN, lever_arm_b=DEFAULT_LEVER_ARM, gnss_sigma_h=1.5,
             gnss_sigma_v=3.0, gnss_sigma_vel=0.1, outages=(), gnss_velocity=True,
             gnss_sigmas=True, t0=DEFAULT_T0, truth_rate=None,
             gnss_time_offset=DEFAULT_GNSS_TIME_OFFSET, align_gnss=False,
             attitude_std=(1.0, 1.0, 5.0), velocity_std=(0.1, 0.1, 0.1),
             perturb_initial=False, n_nodes=4, gnss_correlation_time=0.0,
             gnss_correlated_fraction=0.0, *, progress=None) -> SimulationResult:
    """Simulate a scenario (see the module docstring for the equations).

    profile: 'car', 'aircraft', 'robot', 'cart', 'stationary' or a scenarios.Profile; duration (s); imu_rate,
    gnss_rate, truth_rate (Hz; truth_rate must divide imu_rate, None = imu_rate); imu_errors: a
    preset name or an ImuErrorModel; origin (lat deg, lon deg, h m) of t, where the IMU is at the
    first row; lever_arm_b (m, body FRD); gnss_sigma_h / gnss_sigma_v (m, 1-sigma north-east /
    down), gnss_sigma_vel (m/s); outages: (start s after t0, duration s) windows without fixes;
    gnss_velocity / gnss_sigmas: write those column blocks; t0 (s): time of the first IMU row;
    gnss_time_offset (s): GNSS epochs at t0 + offset + j / gnss_rate (align_gnss: offset 0);
    attitude_std (deg), velocity_std (m/s): the initial uncertainty written to the config,
    whose initial attitude/velocity are the truth (perturbed by those sigmas if perturb_initial).
    gnss_correlation_time (s) and gnss_correlated_fraction (0..1): the time-correlated share of
    the position noise (module docstring), written into the config as [gnss] correlation_time
    and correlated_fraction.
    Random streams (numpy SeedSequence(seed).spawn) are separate per use: SEED_STREAMS.
    progress: a progress.Bar (or None), given SIMULATE_STAGES steps.

    Parameters
    ----------
    profile : str or scenarios.Profile, optional
        The trajectory: 'car', 'aircraft', 'robot', 'cart', 'stationary' or a Profile.
    duration, imu_rate, gnss_rate, truth_rate : float, optional
        Seconds; Hz (truth_rate must divide imu_rate; None: imu_rate).
    imu_errors : str or ImuErrorModel, optional
        An IMU_PRESETS name or an ImuErrorModel (datasheet units).
    seed : int, optional
        The seed of every random stream (>= 0).
    origin, lever_arm_b : sequence of 3 float, optional
        (lat deg, lon deg, h m) of the first IMU row; IMU to antenna (m, body FRD).
    gnss_sigma_h, gnss_sigma_v, gnss_sigma_vel : float, optional
        1-sigma of the fixes (m north-east, m down, m/s).
    outages : sequence of (float, float), optional
        (start s after t0, duration s) windows without fixes.
    gnss_velocity, gnss_sigmas, align_gnss, perturb_initial : bool, optional
        As above.
    t0, gnss_time_offset : float, optional
        Time of the first IMU row (s); GNSS epochs at t0 + offset + j / gnss_rate.
    attitude_std, velocity_std : sequence of 3 float, optional
        The initial 1-sigma written to the config (deg, m/s).
    n_nodes : int, optional
        Gauss-Legendre nodes per interval of the exact increments.
    gnss_correlation_time, gnss_correlated_fraction : float, optional
        The time-correlated part of the position noise (s; share 0..1).
    progress : progress.Bar or None, optional
        Given SIMULATE_STAGES steps.

    Returns
    -------
    SimulationResult
        The IMU, GNSS and truth data, the frame, the error model and its draw, and the
        config document; write_scenario writes them as imu.csv, gnss.csv, truth.csv and
        config.toml.
    """
    step = _stepper(progress)
    if isinstance(profile, str):
        if profile not in PROFILES:
            raise InputError(f"profile (--profile): unknown profile {profile!r} "
                             f"(known: {', '.join(PROFILES)})")
    elif not isinstance(profile, Profile):
        raise InputError(f"profile (--profile): expected a name or a Profile, got {profile!r}")
    duration = _finite("duration", duration, "--duration", 0.0, 30 * 86400.0, low_open=True)
    imu_rate = _finite("imu_rate", imu_rate, "--imu-rate", 0.0, 10000.0, low_open=True)
    gnss_rate = _finite("gnss_rate", gnss_rate, "--gnss-rate", 0.0, imu_rate, low_open=True)
    t0 = _finite("t0", t0, "--t0", -1e9, 1e9)
    if isinstance(imu_errors, str):
        imu_errors = ImuErrorModel.preset(imu_errors)
    elif not isinstance(imu_errors, ImuErrorModel):
        raise InputError(f"imu_errors (--imu): expected a preset name or an ImuErrorModel, "
                         f"got {imu_errors!r}")
    imu_errors.validate()
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed (--seed): expected an integer >= 0, got {seed!r}")
    lat0, lon0, h0 = _vector3("origin", origin, "--origin")
    _finite("origin latitude", lat0, "--origin", -89.0, 89.0)
    _finite("origin longitude", lon0, "--origin", -180.0, 360.0)
    _finite("origin height", h0, "--origin", -1000.0, 50000.0)
    lever = np.array(_vector3("lever_arm_b", lever_arm_b, "--lever-arm"))
    if np.linalg.norm(lever) > 100.0:
        raise InputError(f"lever_arm_b (--lever-arm): {lever.tolist()} m is implausibly long")
    sigma_h = _finite("gnss_sigma_h", gnss_sigma_h, "--gnss-sigma", 0.0, 1e4)
    sigma_v = _finite("gnss_sigma_v", gnss_sigma_v, "--gnss-sigma-v", 0.0, 1e4)
    sigma_vel = _finite("gnss_sigma_vel", gnss_sigma_vel, "--gnss-sigma-vel", 0.0, 1e3)
    offset = 0.0 if align_gnss else _finite("gnss_time_offset", gnss_time_offset,
                                            "--gnss-time-offset", 0.0, 1.0 / gnss_rate)
    windows = []
    for window in outages:
        try:
            start, length = (float(v) for v in window)
        except (TypeError, ValueError):
            raise InputError(f"outages (--outage): expected (start, duration) pairs, "
                             f"got {window!r}") from None
        _finite("outage start", start, "--outage")
        _finite("outage duration", length, "--outage", 0.0, low_open=True)
        windows.append((start, length))
    decimation = 1
    if truth_rate is not None:
        truth_rate = _finite("truth_rate", truth_rate, "--truth-rate", 0.0, imu_rate, low_open=True)
        decimation = int(round(imu_rate / truth_rate))
        if abs(decimation * truth_rate - imu_rate) > 1e-9 * imu_rate:
            raise InputError(f"truth_rate (--truth-rate): {truth_rate:g} Hz must divide the IMU "
                             f"rate {imu_rate:g} Hz")
    attitude_std = _vector3("attitude_std", attitude_std, "--attitude-std")
    velocity_std = _vector3("velocity_std", velocity_std, "--velocity-std")
    if min(attitude_std) <= 0 or min(velocity_std) <= 0:
        raise InputError("attitude_std / velocity_std: standard deviations must be > 0")
    if not 2 <= int(n_nodes) <= 12:
        raise InputError(f"n_nodes: expected 2..12 Gauss nodes, got {n_nodes!r}")
    gnss_error = gnss_error_model(gnss_correlation_time, gnss_correlated_fraction)

    streams = dict(zip(SEED_STREAMS,
                       (np.random.default_rng(s) for s in
                        np.random.SeedSequence(int(seed)).spawn(len(SEED_STREAMS)))))
    frame = frames.TangentialFrame(lat0, lon0, h0)
    if isinstance(profile, str):
        profile = make_profile(profile, duration)

    n_rows = int(math.floor(duration * imu_rate + 1e-9)) + 1
    dt = 1.0 / imu_rate
    tau_samples = np.arange(-1, n_rows) / imu_rate       # row k covers (tau_{k-1}, tau_k]
    n_fix = int(math.floor((duration - offset) * gnss_rate + 1e-9)) + 1
    tau_gnss = offset + np.arange(max(n_fix, 0)) / gnss_rate
    if tau_gnss.size == 0:
        raise InputError(f"duration (--duration): {duration:g} s holds no GNSS epoch")

    step("trajectory")
    path = solve_path(profile, frame, np.concatenate([tau_samples, tau_gnss]), n_nodes)
    step("IMU increments")
    dtheta_true, dv_true = _interval_sums(path, tau_samples)
    step("IMU errors")
    realization = imu_errors.realize(streams["imu_constants"])
    dtheta_m, dv_m, b_g, b_a = apply_imu_errors(dtheta_true, dv_true, dt, realization, streams)
    step("truth")
    imu = ImuData(time=t0 + tau_samples[1:], dt=dt, dtheta_b=dtheta_m, dv_b=dv_m,
                  dtheta_true_b=dtheta_true, dv_true_b=dv_true)

    truth_rows = np.arange(0, n_rows, decimation)
    truth = TruthData(time=imu.time[truth_rows], states=path.states(tau_samples[1:][truth_rows]),
                      gyro_bias=b_g[truth_rows], accel_bias=b_a[truth_rows])

    step("GNSS")
    gnss = _gnss_fixes(path, tau_gnss, t0, lever, (sigma_h, sigma_v, sigma_vel), windows,
                       streams, gnss_velocity, gnss_sigmas, gnss_error)
    step(None)
    config = _config_document(imu_errors, lever, truth, attitude_std, velocity_std,
                              perturb_initial, streams["initial"], (lat0, lon0, h0))
    add_error_model_keys(config, imu_errors, gnss_error)
    return SimulationResult(profile=profile, frame=frame, t0=t0, imu=imu, gnss=gnss, truth=truth,
                            imu_errors=imu_errors, imu_realization=realization,
                            lever_arm_b=lever, config=config, seed=int(seed))


def antenna_states(states: Kinematics, lever_arm_b):
    """r_ta^t = r_tb^t + C_b^t l^b (m), v_ta^t = v_tb^t + C_b^t (omega_tb^b x l^b) (m/s)."""
    lever = np.broadcast_to(np.asarray(lever_arm_b, dtype=float), states.r_tb_t.shape)
    r_ta_t = states.r_tb_t + _mv(states.C_b_t, lever)
    v_ta_t = states.v_tb_t + _mv(states.C_b_t, np.cross(states.omega_tb_b, lever))
    return r_ta_t, v_ta_t


ODOMETER_STREAM = len(SEED_STREAMS)     # the odometer's own child of SeedSequence(seed)


@dataclass
class OdometerData:
    """Simulated odometer speeds: time (k,) s, speed (k,) m/s as measured (signed), the true
    forward speed of the wheel point true_speed (k,) m/s, and the scale error k (dimensionless:
    speed = (1 + k) true_speed + noise)."""
    time: np.ndarray
    speed: np.ndarray
    true_speed: np.ndarray
    scale_error: float


def simulate_odometer(result: SimulationResult, rate=10.0, lever_arm_b=(0.0, 0.0, 0.0),
                      scale_error=5000.0, sigma=0.05) -> OdometerData:
    """An odometer on a simulated run: the forward speed (body x) of the wheel point at
    lever_arm_b (m, body FRD from the IMU),

        u_x = [C_t_b v_tb_t + omega_tb_b x l_b]_x,     speed = (1 + k) u_x + sigma n

    at the truth epochs every 1/rate s (rate Hz must divide the truth rate), k = scale_error
    (ppm), white noise sigma (m/s) from the seed's own random stream (the other streams, and so
    the IMU and GNSS, are unchanged). The simulated vehicle's body point moves along its x axis
    (it does not slip: scenarios.py), like a rear axle, so lever_arm_b = 0 is that axle. A
    wheel at rest (|u_x| < 1 mm/s) reads 0 exactly, as an encoder without ticks does."""
    rate = _finite("odometer rate", rate, "--odometer-rate", 0.0, low_open=True)
    scale = _finite("odometer scale error", scale_error, "--odometer-scale", -1e5, 1e5) * PPM
    sigma = _finite("odometer sigma", sigma, "--odometer-sigma", 0.0, 100.0)
    lever = np.array(_vector3("odometer lever arm", lever_arm_b, "--odometer-lever-arm"))
    truth = result.truth
    truth_dt = float(np.median(np.diff(truth.time)))
    step = int(round(1.0 / (rate * truth_dt)))
    if step < 1 or abs(step * rate * truth_dt - 1.0) > 1e-6:
        raise InputError(f"odometer rate (--odometer-rate): {rate:g} Hz must divide the truth "
                         f"rate {1.0 / truth_dt:g} Hz")
    rows = np.arange(0, truth.time.size, step)
    s = truth.states
    u_b = _mtv(s.C_b_t[rows], s.v_tb_t[rows]) + np.cross(s.omega_tb_b[rows], lever)
    rng = np.random.default_rng(np.random.SeedSequence(result.seed).spawn(ODOMETER_STREAM + 1)[-1])
    noise = sigma * rng.standard_normal(rows.size) * (np.abs(u_b[:, 0]) >= 1e-3)
    speed = (1.0 + scale) * u_b[:, 0] + noise
    return OdometerData(truth.time[rows], speed, u_b[:, 0], scale)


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


def add_error_model_keys(config, model: "ImuErrorModel", gnss_error):
    """Write the true figures of the error terms the filter can model into the config document:
    [gnss] correlation_time (s) and correlated_fraction (always, so the scenario does not depend on
    the defaults), and [imu] *_scale_factor_std (ppm) and *_misalignment_std (ppm = urad; the
    model's mrad times 1000) where nonzero."""
    config["gnss"]["correlation_time"] = float(gnss_error[0])
    config["gnss"]["correlated_fraction"] = float(gnss_error[1])
    for key, value in (("accel_scale_factor_std", model.accel_scale_factor),
                       ("gyro_scale_factor_std", model.gyro_scale_factor),
                       ("accel_misalignment_std", model.accel_misalignment * MILLIRAD / PPM),
                       ("gyro_misalignment_std", model.gyro_misalignment * MILLIRAD / PPM)):
        if value > 0:
            config["imu"][key] = float(value)


def _gnss_fixes(path, tau_gnss, t0, lever, sigmas, windows, streams, with_velocity, with_sigmas,
                gnss_error=(0.0, 0.0)):
    """Noisy antenna fixes at tau_gnss, outage windows removed (noise is drawn for every epoch,
    so an outage does not change the other fixes)."""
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
    sigma_ned = np.tile(reported, (m, 1))
    return GnssData(time=t0 + tau_gnss[keep], lat=lat[keep], lon=lon[keep], height=height[keep],
                    vel_n=(v_ta_n + noise_vel)[keep], sigma_ned=sigma_ned,
                    sigma_vel=np.full((m, 3), max(sigma_vel, GNSS_SIGMA_FLOOR)),
                    r_ta_t=r_ta_t[keep], v_ta_t=v_ta_t[keep],
                    has_velocity=bool(with_velocity), has_sigmas=bool(with_sigmas))


def _config_document(model, lever, truth, attitude_std, velocity_std, perturb, rng, origin):
    """The docs/formats.md config (datasheet units) for the filter; initial values at the first row."""
    attitude = truth.euler_deg[0].copy()
    velocity = truth.states.v_eb_n[0].copy()
    z_att, z_vel = rng.standard_normal(3), rng.standard_normal(3)
    if perturb:
        attitude = attitude + z_att * np.asarray(attitude_std)
        attitude[2] = np.mod(attitude[2], 360.0)
        velocity = velocity + z_vel * np.asarray(velocity_std)
    return {
        "imu": {"gyro_arw": model.gyro_arw, "accel_vrw": model.accel_vrw,
                "gyro_bias_std": model.gyro_bias_std, "accel_bias_std": model.accel_bias_std,
                "gyro_bias_instability": model.gyro_bias_instability,
                "accel_bias_instability": model.accel_bias_instability,
                "bias_corr_time": model.bias_corr_time},
        "gnss": {"lever_arm": [float(v) for v in lever]},
        "initial": {"attitude": [float(v) for v in attitude],
                    "attitude_std": [float(v) for v in attitude_std],
                    "velocity": [float(v) for v in velocity],
                    "velocity_std": [float(v) for v in velocity_std],
                    "origin": [float(v) for v in origin]},
    }


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------

TIME_FORMAT = "%.9f"                    # s; 1 ns at ~6e5 s (15 significant digits)
DATA_FORMAT = "%.15e"                   # 16 significant digits: increments round-trip to ~1e-16
ANGLE_FORMAT = "%.12f"                  # deg; 1e-12 deg = 0.1 um on the Earth


def _toml_value(value):
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(float(value))


def config_toml(result: SimulationResult, include_origin=True) -> str:
    """The config document as TOML text, with a comment naming the simulated error terms the
    docs/formats.md keys cannot express."""
    unmodelled = result.imu_errors.unmodelled_terms()
    lines = [f"# ins-gnss simulate: profile {result.profile.name}, seed {result.seed}, "
             f"t0 {result.t0!r} s",
             "# Not expressible in this config (the filter omits them): accelerometer "
             "non-linearity, gyro g-sensitivity, explicit M/K2/G matrices;",
             "# simulated here: " + (", ".join(f"{k} = {np.asarray(v).tolist()}"
                                               for k, v in unmodelled.items()) or "none (all zero)")]
    for section, table in result.config.items():
        lines.append(f"\n[{section}]")
        for key, value in table.items():
            if key == "origin" and not include_origin:
                continue
            lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def output_folder(out_dir, option="--out") -> Path:
    """The output folder, created if missing; InputError if it is a file or cannot be made."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out} ({option}): exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out} ({option}): cannot create the folder ({exc.strerror})") from None
    return out


def _stepper(progress):
    """step(name): finish the previous stage of `progress` (a progress.Bar or None), start
    `name` (None: the last stage is done)."""
    state = {"started": False}

    def step(name):
        if progress is None:
            return
        if state["started"]:
            progress(1)
        state["started"] = name is not None
        if name is not None:
            progress.stage(name)
    return step


SIMULATE_STAGES = 5            # progress steps of simulate(); write_scenario adds WRITE_STAGES
SCENARIO_FILES = ("imu.csv", "gnss.csv", "truth.csv", "config.toml")     # write_scenario's
WRITE_STAGES = 3


def write_scenario(result: SimulationResult, out_dir, imu_form="increments",
                   include_origin=True, *, progress=None) -> dict:
    """Write imu.csv, gnss.csv, truth.csv and config.toml (docs/formats.md schemas) into out_dir,
    each atomically; returns {name: path}. imu_form: 'increments' or 'rates'. progress: a
    progress.Bar (or None), given WRITE_STAGES steps."""
    step = _stepper(progress)
    if imu_form not in ("increments", "rates"):
        raise InputError(f"imu_form (--form): expected 'increments' or 'rates', got {imu_form!r}")
    out = output_folder(out_dir)
    paths = {name: out / f"{name}.{ext}" for name, ext in
             (("imu", "csv"), ("gnss", "csv"), ("truth", "csv"), ("config", "toml"))}

    step("writing imu.csv")
    imu = result.imu
    names = io.IMU_INCREMENT_COLUMNS if imu_form == "increments" else io.IMU_RATE_COLUMNS
    a, b = (imu.dtheta_b, imu.dv_b) if imu_form == "increments" else (imu.gyro, imu.accel)
    columns = {names[0]: imu.time}
    columns.update({n: a[:, i] for i, n in enumerate(names[1:4])})
    columns.update({n: b[:, i] for i, n in enumerate(names[4:7])})
    io.write_table(paths["imu"], columns, {n: TIME_FORMAT if n == "time" else DATA_FORMAT
                                           for n in names})

    step("writing gnss.csv")
    g = result.gnss
    columns = {"time": g.time, "lat": g.lat, "lon": g.lon, "height": g.height}
    if g.has_sigmas:
        columns.update({n: g.sigma_ned[:, i] for i, n in enumerate(io.GNSS_SIGMA_COLUMNS)})
    if g.has_velocity:
        columns.update({n: g.vel_n[:, i] for i, n in enumerate(io.GNSS_VELOCITY_COLUMNS)})
        if g.has_sigmas:
            columns.update({n: g.sigma_vel[:, i]
                            for i, n in enumerate(io.GNSS_VELOCITY_SIGMA_COLUMNS)})
    fmt = {"time": TIME_FORMAT, "lat": ANGLE_FORMAT, "lon": ANGLE_FORMAT, "height": "%.6f"}
    fmt.update({n: "%.9f" for n in io.GNSS_VELOCITY_COLUMNS})
    io.write_table(paths["gnss"], columns, fmt)

    step("writing truth.csv")
    t = result.truth
    s = t.states
    euler = t.euler_deg
    columns = {"time": t.time, "lat": t.lat_deg, "lon": t.lon_deg, "height": s.height,
               "vel_n": s.v_eb_n[:, 0], "vel_e": s.v_eb_n[:, 1], "vel_d": s.v_eb_n[:, 2],
               "roll": euler[:, 0], "pitch": euler[:, 1], "yaw": euler[:, 2]}
    for i, axis in enumerate("xyz"):
        columns[f"gyro_bias_{axis}"] = t.gyro_bias[:, i]
    for i, axis in enumerate("xyz"):
        columns[f"accel_bias_{axis}"] = t.accel_bias[:, i]
    fmt = {n: DATA_FORMAT for n in columns}
    fmt.update({"time": TIME_FORMAT, "lat": ANGLE_FORMAT, "lon": ANGLE_FORMAT, "height": "%.9f",
                "roll": ANGLE_FORMAT, "pitch": ANGLE_FORMAT, "yaw": ANGLE_FORMAT})
    io.write_table(paths["truth"], columns, fmt)

    with io.atomic_output(paths["config"]) as fh:
        fh.write(config_toml(result, include_origin))
    step(None)
    return paths


def write_odometer(odometer: OdometerData, path) -> Path:
    """odometer.csv (`time,speed`, s and m/s: the schema of `ins-gnss run --odometer`)."""
    io.write_table(path, {"time": odometer.time, "speed": odometer.speed},
                   {"time": TIME_FORMAT, "speed": "%.6f"})
    return Path(path)


# ins_gnss.simulate(...) is simulate(...) (callable_module.py)
from .callable_module import make_callable  # noqa: E402

make_callable(__name__)
