"""WGS-84 Earth model: constants, radii, Earth rate and normal gravity (SI units throughout).

Gravity here is *gravity* in Groves' sense: gravitation plus the centrifugal term of the Earth's
rotation, i.e. what a plumb line feels in the Earth-fixed frame (seed Eq. 4, g_b^t). The model is
WGS-84 *normal* gravity: the gradient of the potential U = V + Phi of the level ellipsoid (the
rotating ellipsoid that is itself the equipotential surface U = U0), in closed form in
ellipsoidal coordinates (Heiskanen & Moritz 1967, Physical Geodesy, sect. 2-7 to 2-9; NGA
TR8350.2, 3rd ed., ch. 3 and 4). On the ellipsoid it is Somigliana's formula exactly; above (and
a little below) it, it is exact, its north (meridional) component included. Its component normal
to the confocal ellipsoid agrees with an independent implementation (boule) to 1e-13 m/s^2, the
whole vector with differences of U to 1e-10 m/s^2 (tests/unit/test_earth.py).

Only the four WGS-84 defining constants (a, 1/f, GM, omega) are given; the others are derived
(H&M sect. 2-7; TR8350.2 ch. 3 and 4):

    b = a (1 - f),   E = sqrt(a^2 - b^2) (linear eccentricity),   e' = E / b,
    m = omega^2 a^2 b / GM,
    q(u)  = [(1 + 3 u^2/E^2) arctan(E/u) - 3 u/E] / 2,        q0  = q(b),
    q'(u) = 3 (1 + u^2/E^2) (1 - (u/E) arctan(E/u)) - 1,     q0' = q'(b),
    gamma_e = GM / (a b) (1 - m - m e' q0' / (6 q0))        normal gravity at the equator,
    gamma_p = GM / a^2 (1 + m e' q0' / (3 q0))              normal gravity at the pole,
    U0 = GM / E arctan(E/b) + omega^2 a^2 / 3,   J2 = e^2 / 3 (1 - 2 m e' / (15 q0)),

q and q' being evaluated by their power series in E/u (_q_functions), which do not cancel.

The gravity this module used before, J2-truncated gravitation (Groves Eq. 2.142, J2 = 1.082627e-3)
plus centrifugal, differs from normal gravity by (old minus new, local NED, m/s^2, at h = 0; within
1 % of these up to 10 km; tests/unit/test_earth.py::test_old_j2_model_differences checks them):

    latitude     0 deg     15 deg    30 deg    45 deg    60 deg    75 deg    89 deg
    north        0         +3.7e-5   +3.2e-5   -1.4e-5   -5.7e-5   -5.2e-5   -0.4e-5
    down        -4.4e-5    -1.7e-5   +3.3e-5   +4.8e-5   -0.2e-5   -8.0e-5   -11.8e-5

i.e. up to 5 ug of error in level and in tilt at mid-latitudes, which over 599 s free-inertial is
~9 m of height.
"""
from __future__ import annotations

import numpy as np

# WGS-84 defining constants (TR8350.2 Table 3.1)
A_WGS84 = 6378137.0                      # m, semi-major axis
F_WGS84 = 1.0 / 298.257223563            # flattening
GM_WGS84 = 3.986004418e14                # m^3/s^2, gravitational constant times Earth mass
OMEGA_IE = 7.292115e-5                   # rad/s, Earth rotation rate

# Derived geometric constants
B_WGS84 = A_WGS84 * (1.0 - F_WGS84)      # m, semi-minor axis
E2_WGS84 = F_WGS84 * (2.0 - F_WGS84)     # first eccentricity squared
LINEAR_ECCENTRICITY = np.sqrt(A_WGS84 ** 2 - B_WGS84 ** 2)    # m, E: focal distance
SECOND_ECCENTRICITY = LINEAR_ECCENTRICITY / B_WGS84          # e'

OMEGA_IE_E = np.array([0.0, 0.0, OMEGA_IE])   # rad/s, omega_ie^e


_SERIES_TERMS = 9      # t^18 < 1e-16 for t = E/u < 0.13, i.e. u > 4,000 km (2,300 km deep)
_Q_SERIES = tuple(2.0 * (-1) ** (k + 1) * k / ((2 * k + 1) * (2 * k + 3))
                  for k in range(1, _SERIES_TERMS + 1))
_Q_PRIME_SERIES = tuple(6.0 * (-1) ** (k + 1) / ((2 * k + 1) * (2 * k + 3))
                        for k in range(1, _SERIES_TERMS + 1))


def _q_functions(u):
    """(q(u), q'(u)), the auxiliary functions of the normal potential; u in m, real or complex.

        q(u)  = [(1 + 3 u^2/E^2) arctan(E/u) - 3 u/E] / 2,
        q'(u) = 3 (1 + u^2/E^2) (1 - (u/E) arctan(E/u)) - 1,   dq/du = -q' E / (u^2 + E^2)
    (H&M sect. 2-7).
    The closed forms cancel 5 to 6 digits at u ~ b (q ~ 7e-5 from terms ~ 37), so they are
    evaluated as their power series in t = E/u, obtained by expanding arctan t:

        q  = 2 sum_{k>=1} (-1)^(k+1) k t^(2k+1) / ((2k+1)(2k+3)),
        q' = 6 sum_{k>=1} (-1)^(k+1) t^(2k) / ((2k+1)(2k+3)),

    alternating, truncated after _SERIES_TERMS terms (exact to rounding for u > 4,000 km).
    """
    t = LINEAR_ECCENTRICITY / u
    t2 = t * t
    q_sum, q_prime_sum = _Q_SERIES[-1], _Q_PRIME_SERIES[-1]       # Horner's rule in t^2
    for c_q, c_q_prime in zip(_Q_SERIES[-2::-1], _Q_PRIME_SERIES[-2::-1]):
        q_sum = q_sum * t2 + c_q
        q_prime_sum = q_prime_sum * t2 + c_q_prime
    return t * t2 * q_sum, t2 * q_prime_sum


# Derived physical constants of the level ellipsoid
Q0, Q0_PRIME = (float(v) for v in _q_functions(B_WGS84))          # q0 = q(b), q0' = q'(b)
M_WGS84 = OMEGA_IE ** 2 * A_WGS84 ** 2 * B_WGS84 / GM_WGS84     # m = omega^2 a^2 b / GM
U0_WGS84 = (GM_WGS84 / LINEAR_ECCENTRICITY * np.arctan(LINEAR_ECCENTRICITY / B_WGS84)
            + OMEGA_IE ** 2 * A_WGS84 ** 2 / 3.0)                # m^2/s^2, normal potential on it
J2_WGS84 = E2_WGS84 / 3.0 * (1.0 - 2.0 * M_WGS84 * SECOND_ECCENTRICITY / (15.0 * Q0))
G0_EQUATOR = GM_WGS84 / (A_WGS84 * B_WGS84) * (
    1.0 - M_WGS84 - M_WGS84 * SECOND_ECCENTRICITY * Q0_PRIME / (6.0 * Q0))   # m/s^2, gamma_e
G0_POLE = GM_WGS84 / A_WGS84 ** 2 * (
    1.0 + M_WGS84 * SECOND_ECCENTRICITY * Q0_PRIME / (3.0 * Q0))             # m/s^2, gamma_p
SOMIGLIANA_K = B_WGS84 * G0_POLE / (A_WGS84 * G0_EQUATOR) - 1.0   # k = (b g_p) / (a g_e) - 1


def transverse_radius(lat_rad):
    """R_E(L) = a / sqrt(1 - e^2 sin^2 L)  (m), prime-vertical radius of curvature."""
    return A_WGS84 / np.sqrt(1.0 - E2_WGS84 * np.sin(lat_rad) ** 2)


def meridian_radius(lat_rad):
    """R_N(L) = a (1 - e^2) / (1 - e^2 sin^2 L)^1.5  (m), meridian radius of curvature."""
    return A_WGS84 * (1.0 - E2_WGS84) / (1.0 - E2_WGS84 * np.sin(lat_rad) ** 2) ** 1.5


def somigliana_gravity(lat_rad):
    """g0(L) = g_e (1 + k sin^2 L) / sqrt(1 - e^2 sin^2 L)  (m/s^2), normal gravity on the ellipsoid.

    The g0 of seed Eq. 7 (TR8350.2 ch. 4); |gravity_ecef| on the ellipsoid equals it.
    """
    s2 = np.sin(lat_rad) ** 2
    return G0_EQUATOR * (1.0 + SOMIGLIANA_K * s2) / np.sqrt(1.0 - E2_WGS84 * s2)


def geocentric_surface_radius(lat_rad):
    """r_eS^e(L) = R_E(L) sqrt(cos^2 L + (1 - e^2)^2 sin^2 L)  (m), Earth centre to the ellipsoid
    surface at geodetic latitude L (the r_eS^e of seed Eq. 7)."""
    return transverse_radius(lat_rad) * np.sqrt(
        np.cos(lat_rad) ** 2 + (1.0 - E2_WGS84) ** 2 * np.sin(lat_rad) ** 2)


def _ellipsoidal(r_eb_e):
    """Ellipsoidal-harmonic coordinates of ECEF points r_eb_e (m, (..., 3), real or complex).

    x = sqrt(u^2 + E^2) cos(beta) cos(lambda), y = sqrt(u^2 + E^2) cos(beta) sin(lambda),
    z = u sin(beta), so with p^2 = x^2 + y^2 and r^2 = p^2 + z^2 (H&M ch. 1, TR8350.2 ch. 4):

        u^2 = [r^2 - E^2 + sqrt((r^2 - E^2)^2 + 4 E^2 z^2)] / 2,
        sin^2(beta) = z^2 / u^2,   cos^2(beta) = p^2 / (u^2 + E^2).

    Returns x, y, z, u (m), u^2 + E^2 (m^2), sin^2(beta), cos^2(beta). Only algebraic
    functions, no arctan2, so the complex step of gravity_gradient_ecef goes through.
    """
    r_eb_e = np.asarray(r_eb_e)
    x, y, z = r_eb_e[..., 0], r_eb_e[..., 1], r_eb_e[..., 2]
    E2 = LINEAR_ECCENTRICITY ** 2
    p2, z2 = x * x + y * y, z * z
    d = p2 + z2 - E2
    u2 = 0.5 * (d + np.sqrt(d * d + 4.0 * E2 * z2))
    Q2 = u2 + E2
    return x, y, z, np.sqrt(u2), Q2, z2 / u2, p2 / Q2


def normal_potential(r_eb_e):
    """U = V + Phi (m^2/s^2), the WGS-84 normal gravity potential at ECEF r_eb_e (m, (..., 3)):

        U(u, beta) = GM/E arctan(E/u) + omega^2 a^2 / 2 (q(u)/q0) (sin^2 beta - 1/3)
                     + omega^2 / 2 (u^2 + E^2) cos^2 beta                   (H&M sect. 2-7)

    (the last term is the centrifugal potential omega^2 (x^2 + y^2) / 2). U = U0_WGS84 on the
    ellipsoid. Kept as the independent reference the tests differentiate.
    """
    _, _, _, u, Q2, sin2_beta, cos2_beta = _ellipsoidal(r_eb_e)
    E = LINEAR_ECCENTRICITY
    w2 = OMEGA_IE ** 2
    q, _ = _q_functions(u)
    return (GM_WGS84 / E * np.arctan(E / u)
            + 0.5 * w2 * A_WGS84 ** 2 * q / Q0 * (sin2_beta - 1.0 / 3.0)
            + 0.5 * w2 * Q2 * cos2_beta)


def gravity_ecef(r_eb_e):
    """g_b^e = grad U (m/s^2): WGS-84 normal gravity at ECEF r_eb_e (m); shape (..., 3).

    In ellipsoidal coordinates (H&M sect. 2-7; TR8350.2 ch. 4), with
    w = sqrt((u^2 + E^2 sin^2 beta) / (u^2 + E^2)),

        dU/du    = -GM / (u^2 + E^2) - omega^2 a^2 E / (u^2 + E^2) (q'(u)/q0) (sin^2 beta / 2 - 1/6)
                   + omega^2 u cos^2 beta
        dU/dbeta = K sin beta cos beta,   K = omega^2 (a^2 q(u)/q0 - (u^2 + E^2)),
        gamma_u = (1/w) dU/du,   gamma_beta = 1 / (w sqrt(u^2 + E^2)) dU/dbeta

    (gamma_beta here is the component towards increasing beta, i.e. north; sources differ in the
    sign they print it with; tests/unit/test_earth.py checks it against differences of U). Resolved
    in ECEF by grad U = sum_i h_i^-2 (dU/dq_i) dr/dq_i, with the metric h_u^2 = w^2,
    h_beta^2 = w^2 (u^2 + E^2), and D = u^2 + E^2 sin^2 beta = w^2 (u^2 + E^2):

        (g_x, g_y) = (x, y) (u dU/du - K sin^2 beta) / D
        g_z        = z ((u^2 + E^2) dU/du / u + K cos^2 beta) / D.

    Exact (to rounding) wherever u > 4,000 km, i.e. anywhere less than 2,300 km deep: on the
    ellipsoid |g| is Somigliana's g0(L) and g is along the ellipsoid normal; above it, the exact
    continuation. Accepts complex input (for the complex-step gradient).
    """
    x, y, z, u, Q2, sin2_beta, cos2_beta = _ellipsoidal(r_eb_e)
    E = LINEAR_ECCENTRICITY
    w2 = OMEGA_IE ** 2
    q, q_prime = _q_functions(u)
    dU_du = (-GM_WGS84 / Q2
             - w2 * A_WGS84 ** 2 * E / Q2 * q_prime / Q0 * (0.5 * sin2_beta - 1.0 / 6.0)
             + w2 * u * cos2_beta)
    K = w2 * (A_WGS84 ** 2 * q / Q0 - Q2)
    D = u * u + E ** 2 * sin2_beta
    horizontal = (u * dU_du - K * sin2_beta) / D
    return np.stack([x * horizontal, y * horizontal,
                     z * (Q2 * dU_du / u + K * cos2_beta) / D], axis=-1)


_COMPLEX_STEP = 1e-6                                  # m; the error is O((h/|r|)^2), nil
_COMPLEX_STEPS = 1j * _COMPLEX_STEP * np.eye(3)


def gravity_gradient_ecef(r_eb_e):
    """d g_b^e / d r_eb^e (1/s^2), the exact Jacobian of gravity_ecef, by complex step: r_eb_e (m)
    of shape (3,) or (..., 3), result (3, 3) or (..., 3, 3), [i, j] = d g_i / d r_j.

    Complex step (Im g(r + i h e_j) / h) has no subtractive cancellation, so the result is exact to
    rounding; the three steps are evaluated in one vectorized call. Eq. 7 of the seed keeps only
    the radial part of this matrix, 2 g0 / r_eS * r r^T / |r|^2; the full gradient also has the
    horizontal -g/r terms that give the Schuler feedback, and the ellipsoidal and centrifugal
    parts (see gravity_gradient_eq7).
    """
    r_steps = np.asarray(r_eb_e, dtype=float)[..., None, :] + _COMPLEX_STEPS  # r + i h e_j
    return np.swapaxes(gravity_ecef(r_steps).imag / _COMPLEX_STEP, -1, -2)


def gravity_gradient_eq7(r_eb_e, lat_rad):
    """Seed Eq. 7 in e: (2 g0(L) / r_eS^e(L)) r_eb^e (r_eb^e)^T / |r_eb^e|^2  (1/s^2).

    The radial-only approximation of the gravity gradient; kept for reference and comparison.
    """
    r_eb_e = np.asarray(r_eb_e, dtype=float)
    return (2.0 * somigliana_gravity(lat_rad) / geocentric_surface_radius(lat_rad)
            * np.outer(r_eb_e, r_eb_e) / (r_eb_e @ r_eb_e))
