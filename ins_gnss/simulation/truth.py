"""Truth: the exact path and kinematics of a profile, and the exact IMU increments.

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

The antenna (antenna_states): r_ta^t = r_tb^t + C_b^t l^b, v_ta^t = v_tb^t + C_b^t (omega_tb^b x l^b).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import earth, frames
from ..scenarios import Profile
from ..units import DEG

MAX_STEP = 0.02                          # s, longest collocation sub-interval of the truth path
CHUNK = 50000                            # sub-intervals per vectorized kinematics evaluation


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


def antenna_states(states: Kinematics, lever_arm_b):
    """r_ta^t = r_tb^t + C_b^t l^b (m), v_ta^t = v_tb^t + C_b^t (omega_tb^b x l^b) (m/s)."""
    lever = np.broadcast_to(np.asarray(lever_arm_b, dtype=float), states.r_tb_t.shape)
    r_ta_t = states.r_tb_t + _mv(states.C_b_t, lever)
    v_ta_t = states.v_tb_t + _mv(states.C_b_t, np.cross(states.omega_tb_b, lever))
    return r_ta_t, v_ta_t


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
