"""WGS-84 normal gravity (earth.gravity_ecef) against published values and independent code.

References: NGA TR8350.2 (3rd ed.) tables of derived constants; Somigliana's formula with the
published constants; TR8350.2's second-order height expansion; Heiskanen & Moritz (1967) for the
plumb-line curvature; boule (Fatiando a Terra), an independent implementation of the same
closed form, used only here; finite differences of the normal potential U, which is a different
formula from the gravity components.
"""
import math

import numpy as np
import pymap3d
import pytest

from ins_gnss import earth, frames

LATITUDES = [-35.0, 0.0, 0.001, 10.0, 20.0, 30.0, 45.0, 60.0, 75.0, 89.0, 89.999, 90.0]
HEIGHTS = [0.0, 100.0, 1000.0, 10000.0, 100000.0]      # m above the ellipsoid
LON = 20.0                                              # deg; normal gravity has no longitude term


def r_e(lat_deg, h, lon_deg=LON):
    return np.array(pymap3d.geodetic2ecef(lat_deg, lon_deg, h))


def g_ned(lat_deg, h, lon_deg=LON):
    """Normal gravity resolved in local NED at (lat, lon, h) (m/s^2)."""
    C_e_n = frames.C_n_e(math.radians(lat_deg), math.radians(lon_deg)).T
    return C_e_n @ earth.gravity_ecef(r_e(lat_deg, h, lon_deg))


def test_derived_constants_match_tr8350():
    """TR8350.2's derived geometric and physical constants, from the four defining ones, to half a
    unit of their last printed digit. Its 10-decimal gravity values are matched to one unit of
    the last digit: they are truncated (the polar value 9.83218493786... is printed 9.8321849378)."""
    assert earth.B_WGS84 == pytest.approx(6356752.3142, abs=5e-5)
    assert earth.LINEAR_ECCENTRICITY == pytest.approx(5.2185400842339e5, abs=5e-9)
    assert earth.SECOND_ECCENTRICITY ** 2 == pytest.approx(6.73949674228e-3, abs=5e-15)
    assert earth.M_WGS84 == pytest.approx(0.00344978650684, abs=5e-15)
    assert earth.U0_WGS84 == pytest.approx(62636851.7146, abs=5e-5)
    assert -earth.J2_WGS84 / math.sqrt(5.0) == pytest.approx(-0.484166774985e-3, abs=5e-16)
    assert earth.SOMIGLIANA_K == pytest.approx(0.00193185265241, rel=1e-13)
    assert earth.G0_EQUATOR == pytest.approx(9.7803253359, abs=1e-10)
    assert earth.G0_POLE == pytest.approx(9.8321849378, abs=1e-10)


@pytest.mark.parametrize("lat", LATITUDES)
def test_on_the_ellipsoid_gravity_is_somigliana_along_the_normal(lat):
    """|g| at h = 0 is Somigliana's formula (here with TR8350.2's printed constants, not the
    package's derived ones) to 1e-10 m/s^2, and g has no horizontal component in local NED: the
    ellipsoid is a level surface."""
    s2 = math.sin(math.radians(lat)) ** 2
    published = 9.7803253359 * (1.0 + 0.00193185265241 * s2) / math.sqrt(1.0 - 0.00669437999014 * s2)
    g = g_ned(lat, 0.0)
    assert np.linalg.norm(g) == pytest.approx(published, abs=1e-10)
    assert np.linalg.norm(g) == pytest.approx(earth.somigliana_gravity(math.radians(lat)), abs=1e-12)
    assert g[2] > 0.0
    np.testing.assert_allclose(g[:2], 0.0, atol=1e-13)


def test_mean_over_the_ellipsoid_is_tr8350_mean_normal_gravity():
    """TR8350.2's 'mean value of normal gravity' 9.7976432222 m/s^2 is |g| averaged over the
    ellipsoid's surface: dA = R_N R_E cos L dL dlambda, integrated by Gauss-Legendre in L."""
    nodes, weights = np.polynomial.legendre.leggauss(200)
    lat = nodes * math.pi / 2
    r = np.stack(pymap3d.geodetic2ecef(np.degrees(lat), 0.0, 0.0), axis=-1)
    g = np.linalg.norm(earth.gravity_ecef(r), axis=-1)
    dA = weights * earth.meridian_radius(lat) * earth.transverse_radius(lat) * np.cos(lat)
    assert (dA @ g) / dA.sum() == pytest.approx(9.7976432222, abs=1e-10)


@pytest.mark.parametrize("lat", [0.0, 30.0, 45.0, 60.0, 90.0])
def test_height_dependence_matches_the_published_second_order_expansion(lat):
    """TR8350.2 ch. 4: g(h) = g0 [1 - 2/a (1 + f + m - 2 f sin^2 L) h + 3 h^2 / a^2];
    the expansion drops O(f^2) terms of the linear coefficient, worth ~1.2e-7 m/s^2 per km
    (the free-air gradient is 3.1e-3 m/s^2 per km)."""
    s2 = math.sin(math.radians(lat)) ** 2
    for h in [100.0, 1000.0, 5000.0, 10000.0]:
        g0 = earth.somigliana_gravity(math.radians(lat))
        expansion = g0 * (1.0 - 2.0 / earth.A_WGS84 * (1.0 + earth.F_WGS84 + earth.M_WGS84
                                                       - 2.0 * earth.F_WGS84 * s2) * h
                          + 3.0 * h * h / earth.A_WGS84 ** 2)
        assert np.linalg.norm(g_ned(lat, h)) == pytest.approx(expansion, abs=1.2e-7 * h / 1000.0)


@pytest.mark.parametrize("lat", [0.0, 0.001, 30.0, 45.0, 60.0, 89.0, 90.0])
def test_normal_component_matches_boule(lat):
    """boule's normal_gravity is gamma_u alone (Li & Goetze 2001 drop gamma_beta): the component
    of grad U along the normal of the confocal ellipsoid u = const through the point,
    n ~ (x / (u^2 + E^2), y / (u^2 + E^2), z / u^2). Agreement to 1e-12 m/s^2 at every height."""
    boule = pytest.importorskip("boule")
    for h in HEIGHTS:
        r = r_e(lat, h)
        x, y, z = r
        u2 = boule.WGS84.geodetic_to_ellipsoidal_harmonic((LON, lat, h))[2] ** 2
        n = np.array([x / (u2 + earth.LINEAR_ECCENTRICITY ** 2), y / (u2 + earth.LINEAR_ECCENTRICITY ** 2),
                      z / u2])
        gamma_u = -earth.gravity_ecef(r) @ n / np.linalg.norm(n)
        reference = boule.WGS84.normal_gravity((LON, lat, h), si_units=True)
        assert gamma_u == pytest.approx(reference, abs=1e-12), h


@pytest.mark.parametrize("lat", [0.5, 30.0, 45.0, 60.0, 89.0])
def test_gravity_is_the_gradient_of_the_potential(lat):
    """g = grad U, U by its own formula (earth.normal_potential) differenced with Richardson's
    extrapolation of central differences (steps 100 m and 200 m; truncation and rounding
    ~1e-10 m/s^2). This checks the north component above the ellipsoid, which is not zero
    (the plumb line curves), and U = U0 on the ellipsoid."""
    assert earth.normal_potential(r_e(lat, 0.0)) == pytest.approx(earth.U0_WGS84, abs=1e-7)
    for h in HEIGHTS[1:]:
        r = r_e(lat, h)

        def difference(e, step):
            return (earth.normal_potential(r + step * e) - earth.normal_potential(r - step * e)) / (2 * step)

        numeric = np.array([(4.0 * difference(e, 100.0) - difference(e, 200.0)) / 3.0 for e in np.eye(3)])
        np.testing.assert_allclose(earth.gravity_ecef(r), numeric, rtol=0, atol=1e-9)


@pytest.mark.parametrize("lat", [0.5, 30.0, 45.0, 60.0, 89.0])
def test_north_component_matches_boule_potential(lat):
    """The north component above the ellipsoid against boule's potential (independent code),
    differenced as above with 1 km and 2 km steps (boule's U carries ~1e-5 m^2/s^2 of rounding,
    so ~3e-8 m/s^2 here); it is ~8e-6 m/s^2 per km of height at 45 deg."""
    boule = pytest.importorskip("boule")
    C_e_n = frames.C_n_e(math.radians(lat), math.radians(LON)).T
    north_e = C_e_n[0]

    def U(r):
        return boule.WGS84.normal_gravity_potential(tuple(r), coordinate_system="cartesian")

    for h in [1000.0, 10000.0, 100000.0]:
        r = r_e(lat, h)

        def difference(step):
            return (U(r + step * north_e) - U(r - step * north_e)) / (2 * step)

        numeric = (4.0 * difference(1000.0) - difference(2000.0)) / 3.0
        assert g_ned(lat, h)[0] == pytest.approx(numeric, abs=1e-7), h


@pytest.mark.parametrize("lat", [15.0, 30.0, 45.0, 60.0, 75.0])
def test_plumb_line_curvature_is_the_published_figure(lat):
    """The normal plumb line curves towards the equator with height by 0.17 arcsec per km times
    sin 2L, the figure H&M (ch. 5) give for its curvature: from curl g = 0, d g_N / dh =
    (1/R) d g0 / dL, so the angle is ~ -(g_p - g_e) / (g_e a) sin 2L h (0.1715 arcsec/km)."""
    for h in [1000.0, 10000.0]:
        g = g_ned(lat, h)
        angle_arcsec = math.degrees(math.atan2(g[0], g[2])) * 3600.0
        published = -0.17 * h / 1000.0 * math.sin(math.radians(2 * lat))
        assert angle_arcsec == pytest.approx(published, rel=0.02)


def test_points_in_arrays_and_shapes():
    """(..., 3) in, (..., 3) out, the same numbers as one point at a time; gradient likewise."""
    rng = np.random.default_rng(5)
    r = np.stack(pymap3d.geodetic2ecef(rng.uniform(-90, 90, 12), rng.uniform(-180, 180, 12),
                                       rng.uniform(-500, 20000, 12)), axis=-1).reshape(3, 4, 3)
    g = earth.gravity_ecef(r)
    G = earth.gravity_gradient_ecef(r)
    assert g.shape == (3, 4, 3) and G.shape == (3, 4, 3, 3)
    for index in np.ndindex(3, 4):
        np.testing.assert_array_equal(g[index], earth.gravity_ecef(r[index]))
        np.testing.assert_allclose(G[index], earth.gravity_gradient_ecef(r[index]), rtol=1e-14, atol=1e-22)


@pytest.mark.parametrize("lat, h", [(0.0, 0.0), (35.0, 40.0), (60.0, 10000.0), (89.9, 500.0),
                                    (90.0, 0.0), (-45.0, 100000.0)])
def test_gradient_is_exact_and_obeys_poisson(lat, h):
    """gravity_gradient_ecef against central differences of gravity_ecef (1 m steps), symmetric
    (it is the Hessian of U) and with trace 2 omega^2 (Laplace for V outside the masses plus
    the centrifugal potential's Laplacian)."""
    r = r_e(lat, h)
    G = earth.gravity_gradient_ecef(r)
    numeric = np.column_stack([(earth.gravity_ecef(r + e) - earth.gravity_ecef(r - e)) / 2.0
                               for e in np.eye(3)])
    np.testing.assert_allclose(G, numeric, rtol=0, atol=1e-14)
    np.testing.assert_allclose(G, G.T, rtol=0, atol=1e-19)
    assert np.trace(G) == pytest.approx(2.0 * earth.OMEGA_IE ** 2, abs=1e-19)


def j2_gravity_ecef(r):
    """The model this package used before: J2-truncated gravitation (Groves Eq. 2.142) with
    J2 = 1.082627e-3, plus the centrifugal omega^2 (x, y, 0)."""
    x, y, z = r
    r2 = r @ r
    zr2 = 5.0 * z * z / r2
    k = 1.5 * 1.082627e-3 * earth.A_WGS84 ** 2 / r2
    scale = -earth.GM_WGS84 / (r2 * math.sqrt(r2))
    w2 = earth.OMEGA_IE ** 2
    return np.array([scale * x * (1.0 + k * (1.0 - zr2)) + w2 * x,
                     scale * y * (1.0 + k * (1.0 - zr2)) + w2 * y,
                     scale * z * (1.0 + k * (3.0 - zr2))])


@pytest.mark.parametrize("lat, north, down", [(0.0, 0.0, -4.4e-5), (15.0, 3.7e-5, -1.7e-5),
                                              (30.0, 3.2e-5, 3.3e-5), (45.0, -1.4e-5, 4.8e-5),
                                              (60.0, -5.7e-5, -0.2e-5), (75.0, -5.2e-5, -8.0e-5),
                                              (89.0, -0.4e-5, -11.8e-5)])
def test_old_j2_model_differences(lat, north, down):
    """The old model minus normal gravity, in local NED: the table of earth's module docstring
    (~45 um/s^2 vertically and 20-57 um/s^2 north at mid-latitudes), at 0 and 10 km."""
    for h in [0.0, 10000.0]:
        C_e_n = frames.C_n_e(math.radians(lat), math.radians(LON)).T
        difference = C_e_n @ (j2_gravity_ecef(r_e(lat, h)) - earth.gravity_ecef(r_e(lat, h)))
        assert difference[0] == pytest.approx(north, abs=0.06e-5 + 0.01 * abs(north))
        assert difference[2] == pytest.approx(down, abs=0.06e-5 + 0.01 * abs(down))
