"""Frames and rotations: skew matrices, rotation vectors, Euler angles, the tangential frame.

Names read like Groves: C_b_t is C_b^t (body to tangential), r_tb_t is the position of b with
respect to the t origin, resolved in t. Angles are radians inside the package.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pymap3d

from . import earth
from .units import DEG  # noqa: F401 (frames.DEG: rad per degree)
_HALF_THREE_I = 1.5 * np.eye(3)


def as_floats(v):
    """A small vector or matrix as (nested lists of) Python floats: 3-vector algebra and small
    arrays built from floats are several times cheaper than numpy calls on (3,) arrays."""
    return v.tolist() if isinstance(v, np.ndarray) else np.asarray(v, float).tolist()


def wrap_pi(angle):
    """Angle (rad, scalar or array) wrapped to [-pi, pi)."""
    return (np.asarray(angle) + math.pi) % (2.0 * math.pi) - math.pi


def skew(v):
    """[v x]: the matrix with [v x] w = v x w."""
    x, y, z = as_floats(v)
    return np.array(((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0)))


def unskew(S):
    """The vector v of the skew-symmetric part of S ([v x] = (S - S^T) / 2)."""
    return 0.5 * np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])


def rotation_matrix(phi):
    """exp([phi x]) by Rodrigues: I + sin|phi|/|phi| [phi x] + (1 - cos|phi|)/|phi|^2 [phi x]^2."""
    x, y, z = as_floats(phi)
    angle2 = x * x + y * y + z * z
    if angle2 < 1e-16:
        a, b = 1.0, 0.5
    else:
        angle = math.sqrt(angle2)
        a, b = math.sin(angle) / angle, (1.0 - math.cos(angle)) / angle2
    # I + a K + b K^2 with K = [phi x], K^2 = phi phi^T - |phi|^2 I, written out
    return np.array(((1.0 + b * (x * x - angle2), -a * z + b * x * y, a * y + b * x * z),
                     (a * z + b * x * y, 1.0 + b * (y * y - angle2), -a * x + b * y * z),
                     (-a * y + b * x * z, a * x + b * y * z, 1.0 + b * (z * z - angle2))))


def rotation_matrices(phi):
    """rotation_matrix for an (n, 3) array of rotation vectors: (n, 3, 3). The series of a and b
    below |phi| = 1e-4 rad (their truncation error is then below 1e-18)."""
    phi = np.asarray(phi, dtype=float)
    x, y, z = phi[:, 0], phi[:, 1], phi[:, 2]
    angle2 = x * x + y * y + z * z
    small = angle2 < 1e-8
    angle = np.sqrt(np.where(small, 1.0, angle2))
    a = np.where(small, 1.0 - angle2 / 6.0, np.sin(angle) / angle)
    b = np.where(small, 0.5 - angle2 / 24.0, (1.0 - np.cos(angle)) / np.where(small, 1.0, angle2))
    out = np.empty((len(phi), 3, 3))
    out[:, 0, 0], out[:, 1, 1], out[:, 2, 2] = (1.0 + b * (x * x - angle2), 1.0 + b * (y * y - angle2),
                                                1.0 + b * (z * z - angle2))
    out[:, 0, 1], out[:, 1, 0] = -a * z + b * x * y, a * z + b * x * y
    out[:, 0, 2], out[:, 2, 0] = a * y + b * x * z, -a * y + b * x * z
    out[:, 1, 2], out[:, 2, 1] = -a * x + b * y * z, a * x + b * y * z
    return out


def rotation_vector(C):
    """The rotation vector phi with exp([phi x]) = C (|phi| < pi)."""
    cos_angle = max(-1.0, min(1.0, 0.5 * (np.trace(C) - 1.0)))
    angle = math.acos(cos_angle)
    v = np.array([C[2, 1] - C[1, 2], C[0, 2] - C[2, 0], C[1, 0] - C[0, 1]])
    if angle < 1e-6:
        return 0.5 * v
    if math.pi - angle < 1e-6:        # near pi: axis from the symmetric part
        B = 0.5 * (C + np.eye(3))
        axis = B[np.argmax(np.diag(B))]
        axis = axis / np.linalg.norm(axis)
        return angle * axis * (1.0 if axis @ v >= 0 else -1.0)
    return angle / (2.0 * math.sin(angle)) * v


def orthonormalize(C):
    """The nearest rotation matrix to C (3 x 3), C (3/2 I - 1/2 C^T C): the polar decomposition
    by one symmetric correction step. ndarray.dot: the same product as @ for 3 x 3 at half its
    call overhead (kernels.orthonormalize is the compiled twin, for the hot path)."""
    return C.dot(_HALF_THREE_I - 0.5 * C.T.dot(C))


def euler_to_dcm(roll, pitch, yaw):
    """C_b^n = Rz(yaw) Ry(pitch) Rx(roll) for ZYX Euler angles (rad): body to local NED."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    return np.array([[cp * cy, -cr * sy + sr * sp * cy, sr * sy + cr * sp * cy],
                     [cp * sy, cr * cy + sr * sp * sy, -sr * cy + cr * sp * sy],
                     [-sp, sr * cp, cr * cp]])


def euler_to_dcm_many(roll, pitch, yaw):
    """C_b^n = Rz(yaw) Ry(pitch) Rx(roll) for arrays of ZYX Euler angles (rad): (N, 3, 3);
    the vectorized euler_to_dcm."""
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    return np.stack([np.stack([cp * cy, -cr * sy + sr * sp * cy, sr * sy + cr * sp * cy], -1),
                     np.stack([cp * sy, cr * cy + sr * sp * sy, -sr * cy + cr * sp * sy], -1),
                     np.stack([-sp, sr * cp, cr * cp], -1)], -2)


def dcm_to_euler(C_b_n):
    """(roll, pitch, yaw) in rad, yaw in (-pi, pi], of C_b^n; works on (..., 3, 3) stacks."""
    C = np.asarray(C_b_n)
    roll = np.arctan2(C[..., 2, 1], C[..., 2, 2])
    pitch = -np.arcsin(np.clip(C[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(C[..., 1, 0], C[..., 0, 0])
    return roll, pitch, yaw


def euler_error_jacobian(roll, pitch, yaw):
    """E with delta_psi^n = E (d roll, d pitch, d yaw) for C_b^n = (I + [delta_psi^n x]) C^_b^n.

    For C = Rz(yaw) Ry(pitch) Rx(roll) a left perturbation is the sum of the three elementary
    rotations, each about its own axis expressed in n: z, Rz y, Rz Ry x.
    """
    cp, sp, cy, sy = math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    return np.array([[cp * cy, -sy, 0.0],
                     [cp * sy, cy, 0.0],
                     [-sp, 0.0, 1.0]])


def C_n_e(lat_rad, lon_rad):
    """C_n^e: local NED at geodetic (lat, lon) to ECEF."""
    sl, cl, so, co = math.sin(lat_rad), math.cos(lat_rad), math.sin(lon_rad), math.cos(lon_rad)
    return np.array([[-sl * co, -so, -cl * co],
                     [-sl * so, co, -cl * so],
                     [cl, 0.0, -sl]])


def C_n_e_many(lat_rad, lon_rad):
    """C_n^e for arrays of latitude and longitude (rad): shape (N, 3, 3)."""
    sl, cl, so, co = np.sin(lat_rad), np.cos(lat_rad), np.sin(lon_rad), np.cos(lon_rad)
    z = np.zeros_like(sl)
    return np.stack([np.stack([-sl * co, -so, -cl * co], -1),
                     np.stack([-sl * so, co, -cl * so], -1),
                     np.stack([cl, z, -sl], -1)], -2)


_A, _B, _E2 = earth.A_WGS84, earth.B_WGS84, earth.E2_WGS84
_EP2 = _E2 / (1.0 - _E2)              # second eccentricity squared


def geodetic_from_ecef(x, y, z):
    """(lat_deg, lon_deg, h m) of an ECEF point (m, floats), Heikkinen's closed form (exact, no
    iteration; see TangentialFrame.point_to_geodetic)."""
    p2 = x * x + y * y
    p = math.sqrt(p2)
    F = 54.0 * _B * _B * z * z
    G = p2 + (1.0 - _E2) * z * z - _E2 * (_A * _A - _B * _B)
    c = _E2 * _E2 * F * p2 / (G * G * G)
    s = (1.0 + c + math.sqrt(c * c + 2.0 * c)) ** (1.0 / 3.0)
    k = s + 1.0 / s + 1.0
    P = F / (3.0 * k * k * G * G)
    Q = math.sqrt(1.0 + 2.0 * _E2 * _E2 * P)
    r0 = (-(P * _E2 * p) / (1.0 + Q)
          + math.sqrt(max(0.0, 0.5 * _A * _A * (1.0 + 1.0 / Q)
                          - P * (1.0 - _E2) * z * z / (Q * (1.0 + Q)) - 0.5 * P * p2)))
    d = p - _E2 * r0
    U = math.sqrt(d * d + z * z)
    V = math.sqrt(d * d + (1.0 - _E2) * z * z)
    z0 = _B * _B * z / (_A * V)
    h = U * (1.0 - _B * _B / (_A * V))
    lat = math.atan2(z + _EP2 * z0, p)
    return math.degrees(lat), math.degrees(math.atan2(y, x)), h


def ecef_from_geodetic(lat_deg, lon_deg, h):
    """(x, y, z) ECEF (m, floats) of one geodetic point (deg, deg, m): r = ((N + h) cos L cos l,
    (N + h) cos L sin l, (N (1 - e^2) + h) sin L), N = a / sqrt(1 - e^2 sin^2 L), the closed
    form pymap3d.geodetic2ecef evaluates for arrays."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    sl, cl = math.sin(lat), math.cos(lat)
    N = _A / math.sqrt(1.0 - _E2 * sl * sl)
    return ((N + h) * cl * math.cos(lon), (N + h) * cl * math.sin(lon), (N * (1.0 - _E2) + h) * sl)


@dataclass(frozen=True)
class TangentialFrame:
    """The t frame: Earth-fixed, origin at (lat0, lon0, h0), axes north-east-down at the origin.

    r_et_e is the origin in ECEF (m); C_e_t rotates ECEF vectors into t. Conversions use pymap3d
    on the WGS-84 ellipsoid. Angles in degrees at this boundary (lat0_deg, lon0_deg).
    """
    lat0_deg: float
    lon0_deg: float
    h0: float
    r_et_e: np.ndarray = field(init=False, repr=False, compare=False)
    C_e_t: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        r_et_e = np.array(pymap3d.geodetic2ecef(self.lat0_deg, self.lon0_deg, self.h0))
        object.__setattr__(self, "r_et_e", r_et_e)
        object.__setattr__(self, "C_e_t", C_n_e(self.lat0_deg * DEG, self.lon0_deg * DEG).T)

    @property
    def C_t_e(self):
        return self.C_e_t.T

    @property
    def omega_ie_t(self):
        """omega_ie^t = C_e^t omega_ie^e (rad/s)."""
        return self.C_e_t @ earth.OMEGA_IE_E

    def r_eb_e(self, r_tb_t):
        """r_eb^e = r_et^e + C_t^e r_tb^t (m); r_tb_t may be (3,) or (N, 3)."""
        return self.r_et_e + np.asarray(r_tb_t) @ self.C_e_t

    def r_tb_t(self, r_eb_e):
        """r_tb^t = C_e^t (r_eb^e - r_et^e) (m)."""
        return (np.asarray(r_eb_e) - self.r_et_e) @ self.C_e_t.T

    def from_geodetic(self, lat_deg, lon_deg, h):
        """r_tb^t (m) of geodetic points (deg, deg, m), scalars or arrays (shape (..., 3))."""
        n, e, d = pymap3d.geodetic2ned(lat_deg, lon_deg, h, self.lat0_deg, self.lon0_deg, self.h0)
        return np.stack([np.asarray(n, float), np.asarray(e, float), np.asarray(d, float)], -1)

    def point_from_geodetic(self, lat_deg, lon_deg, h):
        """r_tb^t (m, shape (3,)) of one geodetic point (floats: deg, deg, m): from_geodetic for
        a single point (a fix pushed alone), C_e^t (r_eb^e - r_et^e) with r_eb^e from
        ecef_from_geodetic; agrees with pymap3d to < 1e-8 m (tests/unit/test_frames.py)."""
        return self.C_e_t @ (np.array(ecef_from_geodetic(lat_deg, lon_deg, h)) - self.r_et_e)

    def to_geodetic(self, r_tb_t):
        """(lat_deg, lon_deg, h) of points r_tb^t (m), shape (3,) or (N, 3)."""
        r = np.asarray(r_tb_t, dtype=float)
        lat, lon, h = pymap3d.ned2geodetic(r[..., 0], r[..., 1], r[..., 2],
                                           self.lat0_deg, self.lon0_deg, self.h0)
        return np.asarray(lat, float), np.asarray(lon, float), np.asarray(h, float)

    def point_to_geodetic(self, r_tb_t):
        """(lat_deg, lon_deg, h) floats of one point r_tb^t (m): to_geodetic for a single
        point, ~30x faster (the engine's position reads). ECEF to geodetic by Heikkinen's exact
        closed form (Heikkinen 1982, as given by Zhu 1994, IEEE Trans. AES 30(3) 957-961),
        which agrees with pymap3d to < 10 nm in height and 1e-13 deg for points
        between 100 km below and 1000 km above the ellipsoid (tests/unit/test_frames.py)."""
        x, y, z = (self.r_et_e + np.asarray(r_tb_t, float) @ self.C_e_t).tolist()
        return geodetic_from_ecef(x, y, z)

    def C_t_n(self, lat_deg, lon_deg):
        """C_t^n = C_e^n(L, lambda) C_t^e for one position (deg)."""
        return C_n_e(lat_deg * DEG, lon_deg * DEG).T @ self.C_t_e

    def C_t_n_many(self, lat_deg, lon_deg):
        """C_t^n for arrays of positions (deg): shape (N, 3, 3)."""
        C_n_e_arr = C_n_e_many(np.asarray(lat_deg) * DEG, np.asarray(lon_deg) * DEG)
        return np.swapaxes(C_n_e_arr, -1, -2) @ self.C_t_e

    def gravity_t(self, r_tb_t):
        """g_b^t = C_e^t g_b^e(r_et^e + C_t^e r_tb^t) (m/s^2), g_b^e the WGS-84 normal gravity
        vector of earth.gravity_ecef (Somigliana on the ellipsoid, exact above it)."""
        return self.C_e_t @ earth.gravity_ecef(self.r_eb_e(r_tb_t))

    def gravity_gradient_t(self, r_tb_t):
        """Gamma = C_e^t (d g^e / d r^e) C_t^e (1/s^2): d g_b^t / d r_tb^t, the exact gradient of
        gravity_t (earth.gravity_gradient_ecef)."""
        return self.C_e_t @ earth.gravity_gradient_ecef(self.r_eb_e(r_tb_t)) @ self.C_t_e
