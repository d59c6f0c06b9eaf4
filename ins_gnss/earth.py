"""WGS-84 Earth model: constants, radii, Earth rate and gravity (SI units throughout).

Gravity here is *gravity* in Groves' sense: gravitation plus the centrifugal term of the Earth's
rotation, i.e. what a plumb line feels in the Earth-fixed frame (seed Eq. 4, g_b^t).
"""
from __future__ import annotations

import numpy as np

A_WGS84 = 6378137.0                      # m, semi-major axis
F_WGS84 = 1.0 / 298.257223563            # flattening
E2_WGS84 = F_WGS84 * (2.0 - F_WGS84)     # first eccentricity squared
B_WGS84 = A_WGS84 * (1.0 - F_WGS84)      # m, semi-minor axis
OMEGA_IE = 7.292115e-5                   # rad/s, Earth rotation rate
GM_WGS84 = 3.986004418e14                # m^3/s^2, gravitational constant times Earth mass
J2_WGS84 = 1.082627e-3                   # second zonal harmonic
G0_EQUATOR = 9.7803253359                # m/s^2, Somigliana normal gravity at the equator
SOMIGLIANA_K = 0.00193185265241          # Somigliana constant k = (b g_p) / (a g_e) - 1

OMEGA_IE_E = np.array([0.0, 0.0, OMEGA_IE])   # rad/s, omega_ie^e


def transverse_radius(lat_rad):
    """R_E(L) = a / sqrt(1 - e^2 sin^2 L)  (m), prime-vertical radius of curvature."""
    return A_WGS84 / np.sqrt(1.0 - E2_WGS84 * np.sin(lat_rad) ** 2)


def meridian_radius(lat_rad):
    """R_N(L) = a (1 - e^2) / (1 - e^2 sin^2 L)^1.5  (m), meridian radius of curvature."""
    return A_WGS84 * (1.0 - E2_WGS84) / (1.0 - E2_WGS84 * np.sin(lat_rad) ** 2) ** 1.5


def somigliana_gravity(lat_rad):
    """g0(L) = g_e (1 + k sin^2 L) / sqrt(1 - e^2 sin^2 L)  (m/s^2), normal gravity on the ellipsoid.

    The g0 of seed Eq. 7.
    """
    s2 = np.sin(lat_rad) ** 2
    return G0_EQUATOR * (1.0 + SOMIGLIANA_K * s2) / np.sqrt(1.0 - E2_WGS84 * s2)


def geocentric_surface_radius(lat_rad):
    """r_eS^e(L) = R_E(L) sqrt(cos^2 L + (1 - e^2)^2 sin^2 L)  (m), Earth centre to the ellipsoid
    surface at geodetic latitude L (the r_eS^e of seed Eq. 7)."""
    return transverse_radius(lat_rad) * np.sqrt(
        np.cos(lat_rad) ** 2 + (1.0 - E2_WGS84) ** 2 * np.sin(lat_rad) ** 2)


def gravitation_ecef(r_eb_e):
    """gamma_ib^e: gravitational acceleration (m/s^2) at ECEF position r_eb_e (m), J2 model.

    gamma = -GM / r^3 [ r + 1.5 J2 (a/r)^2 ((1 - 5 z^2/r^2) x, (1 - 5 z^2/r^2) y, (3 - 5 z^2/r^2) z) ]
    (Groves, 2nd ed., Eq. 2.142). Works on complex input too (used for the complex-step gradient).
    """
    r_eb_e = np.asarray(r_eb_e)
    x, y, z = r_eb_e[..., 0], r_eb_e[..., 1], r_eb_e[..., 2]
    r2 = x * x + y * y + z * z
    r = np.sqrt(r2)
    zr2 = 5.0 * z * z / r2
    k = 1.5 * J2_WGS84 * A_WGS84 ** 2 / r2
    scale = -GM_WGS84 / (r2 * r)
    return np.stack([scale * x * (1.0 + k * (1.0 - zr2)),
                     scale * y * (1.0 + k * (1.0 - zr2)),
                     scale * z * (1.0 + k * (3.0 - zr2))], axis=-1)


def gravity_ecef(r_eb_e):
    """g_b^e = gamma_ib^e + omega_ie^2 (x, y, 0)  (m/s^2): gravitation plus centrifugal, at r_eb_e (m)."""
    r_eb_e = np.asarray(r_eb_e)
    centrifugal = OMEGA_IE ** 2 * np.stack(
        [r_eb_e[..., 0], r_eb_e[..., 1], np.zeros_like(r_eb_e[..., 2])], axis=-1)
    return gravitation_ecef(r_eb_e) + centrifugal


def gravity_gradient_ecef(r_eb_e):
    """d g_b^e / d r_eb^e (1/s^2), the exact Jacobian of gravity_ecef, by complex-step differentiation.

    Complex step (Im g(r + i h e_j) / h) has no subtractive cancellation, so the result is exact to
    rounding. Eq. 7 of the seed keeps only the radial part of this matrix,
    2 g0 / r_eS * r r^T / |r|^2; the full gradient also has the horizontal -g/r terms that give the
    Schuler feedback, and the J2 and centrifugal parts (see gravity_gradient_eq7).
    """
    r_eb_e = np.asarray(r_eb_e, dtype=float)
    h = 1e-20 * np.linalg.norm(r_eb_e)   # m; any tiny step is exact with complex step
    gradient = np.empty((3, 3))
    for j in range(3):
        r_c = r_eb_e.astype(complex)
        r_c[j] += 1j * h
        gradient[:, j] = gravity_ecef(r_c).imag / h
    return gradient


def gravity_gradient_eq7(r_eb_e, lat_rad):
    """Seed Eq. 7 in e: (2 g0(L) / r_eS^e(L)) r_eb^e (r_eb^e)^T / |r_eb^e|^2  (1/s^2).

    The radial-only approximation of the gravity gradient; kept for reference and comparison.
    """
    r_eb_e = np.asarray(r_eb_e, dtype=float)
    return (2.0 * somigliana_gravity(lat_rad) / geocentric_surface_radius(lat_rad)
            * np.outer(r_eb_e, r_eb_e) / (r_eb_e @ r_eb_e))
