"""Rotations, Euler angles, the tangential frame and the Earth model."""
import math

import numpy as np
import pytest
import pymap3d

from ins_gnss import earth, frames

from support.helpers import random_rotation


def test_rotation_vector_round_trip(rng):
    for _ in range(50):
        C = random_rotation(rng, scale=3.0)
        np.testing.assert_allclose(frames.rotation_matrix(frames.rotation_vector(C)), C, atol=1e-12)
        np.testing.assert_allclose(C @ C.T, np.eye(3), atol=1e-14)


def test_euler_round_trip_and_convention():
    C = frames.euler_to_dcm(math.radians(10), math.radians(20), math.radians(30))
    # ZYX: the body x axis in NED points at yaw 30 deg, pitch 20 deg up
    x_n = C[:, 0]
    assert math.degrees(math.atan2(x_n[1], x_n[0])) == pytest.approx(30.0)
    assert math.degrees(-math.asin(x_n[2])) == pytest.approx(20.0)
    r, p, y = frames.dcm_to_euler(C)
    assert np.degrees([r, p, y]) == pytest.approx([10, 20, 30])


def test_euler_error_jacobian(rng):
    for _ in range(10):
        rpy = rng.uniform([-3, -1.4, -3], [3, 1.4, 3])
        C = frames.euler_to_dcm(*rpy)
        E = frames.euler_error_jacobian(*rpy)
        d = 1e-6 * rng.standard_normal(3)
        C2 = frames.euler_to_dcm(*(rpy + d))
        np.testing.assert_allclose(frames.unskew(C2 @ C.T), E @ d, rtol=1e-4, atol=1e-12)


def test_tangential_frame_round_trip(frame):
    lat, lon, h = 35.01, 139.02, 120.0
    r = frame.from_geodetic(lat, lon, h)
    np.testing.assert_allclose(frame.to_geodetic(r), (lat, lon, h), rtol=0, atol=1e-9)
    x, y, z = pymap3d.geodetic2ecef(lat, lon, h)
    np.testing.assert_allclose(frame.r_eb_e(r), [x, y, z], atol=1e-6)
    np.testing.assert_allclose(frame.r_tb_t(frame.r_eb_e(r)), r, atol=1e-6)
    np.testing.assert_allclose(frame.from_geodetic(35.0, 139.0, 40.0), 0.0, atol=1e-9)


def test_C_t_n_is_identity_at_origin_and_tilts_away(frame):
    np.testing.assert_allclose(frame.C_t_n(35.0, 139.0), np.eye(3), atol=1e-12)
    C = frame.C_t_n(35.0, 139.1)     # 0.1 deg east: a 0.1 deg turn about the Earth's axis
    phi = frames.rotation_vector(C)
    assert math.degrees(np.linalg.norm(phi)) == pytest.approx(0.1, rel=1e-3)
    axis_t = frame.omega_ie_t / np.linalg.norm(frame.omega_ie_t)
    assert abs(phi @ axis_t) / np.linalg.norm(phi) == pytest.approx(1.0, abs=1e-3)
    np.testing.assert_allclose(frame.C_t_n_many([35.0, 35.0], [139.0, 139.1])[1], C, atol=1e-14)


def test_omega_ie_in_t(frame):
    w = frame.omega_ie_t
    assert np.linalg.norm(w) == pytest.approx(earth.OMEGA_IE)
    assert w[0] == pytest.approx(earth.OMEGA_IE * math.cos(math.radians(35)))
    assert w[1] == pytest.approx(0.0, abs=1e-20)
    assert w[2] == pytest.approx(-earth.OMEGA_IE * math.sin(math.radians(35)))


def test_somigliana_and_surface_radius():
    assert earth.somigliana_gravity(0.0) == pytest.approx(9.7803253359, abs=1e-10)
    assert earth.somigliana_gravity(math.pi / 2) == pytest.approx(9.8321849378, abs=1e-10)
    assert earth.geocentric_surface_radius(0.0) == pytest.approx(earth.A_WGS84)
    assert earth.geocentric_surface_radius(math.pi / 2) == pytest.approx(earth.B_WGS84)


def test_point_to_geodetic_matches_pymap3d(frame, rng):
    """The closed-form single-point conversion equals pymap3d's (the reference) from 100 km
    below to 1000 km above the ellipsoid, at every latitude."""
    import pymap3d
    for _ in range(200):
        lat, lon = rng.uniform(-89.9, 89.9), rng.uniform(-180, 180)
        h = rng.uniform(-1e5, 1e6)
        x, y, z = pymap3d.geodetic2ecef(lat, lon, h)
        got = frames.geodetic_from_ecef(x, y, z)
        assert abs(got[0] - lat) < 1e-13 and abs(got[1] - lon) < 1e-13 and abs(got[2] - h) < 1e-8
    r = np.array([1234.5, -6789.0, -321.0])
    ref = frame.to_geodetic(r)
    got = frame.point_to_geodetic(r)
    np.testing.assert_allclose(got[:2], [float(ref[0]), float(ref[1])], rtol=0, atol=1e-13)
    assert abs(got[2] - float(ref[2])) < 1e-8


def test_point_from_geodetic_matches_pymap3d(frame, rng):
    """The one-point geodetic -> ECEF -> t conversion (a fix pushed alone) equals pymap3d's
    (from_geodetic, the array path) to 1e-8 m, near the origin and 1000 km from it, from 100 km
    below to 1000 km above the ellipsoid, at every latitude."""
    import pymap3d
    for _ in range(200):
        lat, lon = rng.uniform(-89.9, 89.9), rng.uniform(-180, 180)
        h = rng.uniform(-1e5, 1e6)
        np.testing.assert_allclose(frames.ecef_from_geodetic(lat, lon, h),
                                   pymap3d.geodetic2ecef(lat, lon, h), rtol=0, atol=1e-8)
    for scale in (1e-3, 0.1, 10.0):
        lat = 35.0 + rng.uniform(-scale, scale, 20)
        lon = 139.0 + rng.uniform(-scale, scale, 20)
        h = rng.uniform(-100.0, 1e4, 20)
        ref = frame.from_geodetic(lat, lon, h)
        got = np.array([frame.point_from_geodetic(*p) for p in zip(lat, lon, h)])
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-8)
