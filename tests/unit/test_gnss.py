"""Measurement models: each H against central finite differences of the nonlinear model."""
import numpy as np
import pytest

from ins_gnss import frames
from ins_gnss.measurements import gnss
from ins_gnss.strapdown import NavState

from support.helpers import random_rotation

LEVER = np.array([0.5, 0.2, -1.0])
SCALES = [1e-6] * 3 + [1e-4] * 3 + [1e-2] * 3 + [1e-5] * 3 + [1e-7] * 3


def random_state(rng):
    return NavState(0.0, random_rotation(rng), rng.normal(0, 20, 3), rng.normal(0, 500, 3),
                    rng.normal(0, 0.03, 3), rng.normal(0, 1e-3, 3))


@pytest.mark.parametrize("trial", range(5))
def test_position_measurement_jacobian(rng, trial):
    est = random_state(rng)
    dz0, H = gnss.position_innovation(est, gnss.antenna_position(est, LEVER), LEVER)
    np.testing.assert_allclose(dz0, 0.0, atol=1e-9)
    for j, h in enumerate(SCALES):
        dx = np.zeros(15)
        dx[j] = h
        plus = gnss.position_innovation(est, gnss.antenna_position(est.corrected(dx), LEVER), LEVER)[0]
        minus = gnss.position_innovation(est, gnss.antenna_position(est.corrected(-dx), LEVER), LEVER)[0]
        numeric = (plus - minus) / 2.0
        np.testing.assert_allclose(numeric, H @ dx, rtol=1e-5, atol=1e-12 + 1e-5 * np.abs(H @ dx).max())


@pytest.mark.parametrize("trial", range(5))
def test_velocity_measurement_jacobian(rng, frame, trial):
    """The truth's angular rate is omega~ - b_g, the estimate's omega~ - b^_g."""
    est = random_state(rng)
    omega_meas = rng.normal(0, 0.5, 3)
    omega_ie_t = frame.omega_ie_t

    def measured(state):
        return gnss.antenna_velocity(state, LEVER, omega_meas - state.b_g, omega_ie_t)

    _, H = gnss.velocity_innovation(est, measured(est), LEVER, omega_meas - est.b_g, omega_ie_t)
    for j, h in enumerate(SCALES):
        dx = np.zeros(15)
        dx[j] = h
        args = (LEVER, omega_meas - est.b_g, omega_ie_t)
        plus = gnss.velocity_innovation(est, measured(est.corrected(dx)), *args)[0]
        minus = gnss.velocity_innovation(est, measured(est.corrected(-dx)), *args)[0]
        numeric = (plus - minus) / 2.0
        np.testing.assert_allclose(numeric, H @ dx, rtol=1e-5,
                                   atol=1e-13 + 1e-5 * np.abs(H @ dx).max())
    assert np.abs(H[:, 12:15]).max() > 0.1        # the gyro-bias coupling of the lever arm


def test_nis_is_chi_square_for_consistent_noise(rng):
    P = np.diag(rng.uniform(0.5, 2.0, 15))
    H = rng.normal(0, 1, (3, 15))
    R = np.eye(3) * 0.7
    S = H @ P @ H.T + R
    L = np.linalg.cholesky(S)
    nis = [gnss.normalized_innovation_squared(L @ rng.standard_normal(3), H, P, R)
           for _ in range(4000)]
    assert np.mean(nis) == pytest.approx(3.0, rel=0.05)


# ------------------------------------------------------------------ correlated GNSS error states
def _context(layout, frame, omega_ib_b=np.zeros(3)):
    from ins_gnss.measurements.base import ImuContext
    return ImuContext(0.0, None, omega_ib_b, np.zeros(3), frame.omega_ie_t, frame, layout)


@pytest.mark.parametrize("trial", range(3))
def test_correlated_position_error_measurement(rng, frame, trial):
    """z = r_ta_t + sqrt(c) L u + w: the innovation subtracts the state's nominal u^, H's
    u-block is sqrt(c) L (L = C_n^t diag(sigma)), R the white (1 - c) share, and H dx matches
    the finite difference of the nonlinear model in every state, u included."""
    from ins_gnss import error_model as em
    from ins_gnss.config import load_config
    c, sigma, tau = 0.6, np.array([1.5, 2.0, 3.0]), 30.0
    config = load_config().with_values({"gnss": {"correlation_time": tau,
                                                 "correlated_fraction": c}})
    states = gnss.correlated_error_states(config)
    assert states == (em.AugmentedState(gnss.CORRELATED_ERROR_BLOCK, 3, 1.0, tau),)
    layout = em.StateLayout(augmented=states)
    est = random_state(rng)
    est.aux = {gnss.CORRELATED_ERROR_BLOCK: rng.normal(0, 1, 3)}
    lat, lon, h = frame.to_geodetic(est.r_tb_t + est.C_b_t @ LEVER)
    fix = gnss.GnssObservation(0.0, float(lat), float(lon), float(h), sigma)
    C_n_t = frame.C_t_n(float(lat), float(lon)).T
    L = np.sqrt(c) * C_n_t * sigma

    def z_of(state):                 # the error-free measurement of a state, its u included
        r = gnss.antenna_position(state, LEVER) + L @ state.aux[gnss.CORRELATED_ERROR_BLOCK]
        la, lo, hh = frame.to_geodetic(r)
        return replace_fix(fix, la, lo, hh)

    def replace_fix(f, la, lo, hh):
        from dataclasses import replace
        return replace(f, lat_deg=float(la), lon_deg=float(lo), height=float(hh))

    ctx = _context(layout, frame)
    f0 = z_of(est)
    C_n_t = frame.C_t_n(f0.lat_deg, f0.lon_deg).T      # R and L are rotated at the fix itself
    (m,) = gnss.measurements_from(f0, frame, LEVER, c)
    dz0, H, R = m.innovation(est, ctx)
    np.testing.assert_allclose(dz0, 0.0, atol=1e-5)
    L = np.sqrt(c) * C_n_t * sigma
    np.testing.assert_allclose(R, (1 - c) * (C_n_t * sigma ** 2) @ C_n_t.T, rtol=1e-9)
    np.testing.assert_allclose(H[:, layout[gnss.CORRELATED_ERROR_BLOCK]], L, rtol=1e-9)
    np.testing.assert_allclose(R + L @ L.T, (C_n_t * sigma ** 2) @ C_n_t.T, rtol=1e-9)
    scales = SCALES + [1e-3] * 3
    for j, step in enumerate(scales):
        dx = np.zeros(layout.n)
        dx[j] = step
        plus = gnss.measurements_from(z_of(est.corrected(dx, layout)), frame, LEVER, c)[0]
        minus = gnss.measurements_from(z_of(est.corrected(-dx, layout)), frame, LEVER, c)[0]
        numeric = (plus.innovation(est, ctx)[0] - minus.innovation(est, ctx)[0]) / 2.0
        np.testing.assert_allclose(numeric, H @ dx, rtol=1e-5, atol=1e-9 + 1e-5 * np.abs(H @ dx).max())
    # without the state (white model of the same fix) the correlated share is added to R
    white = m.innovation(est, _context(em.StateLayout(), frame))
    np.testing.assert_allclose(white[2], (C_n_t * sigma ** 2) @ C_n_t.T, rtol=1e-9)


@pytest.mark.parametrize("nominal_m", [False, True])
@pytest.mark.parametrize("trial", range(3))
def test_velocity_measurement_misalignment_columns(rng, frame, trial, nominal_m):
    """With gyro scale-factor and misalignment states, H's b_g, s_g and m_g columns are the
    finite differences of the lever-arm velocity with omega = (I + S + M)^-1 (omega~ - b_g), at
    M^ = 0 and at a nonzero estimate M^ (estimated misalignment)."""
    from ins_gnss import error_model as em
    layout = em.StateLayout(True, misalignment=(1e-3, 1e-3))
    est = random_state(rng)
    est.s_g = rng.normal(0, 5e-3, 3)
    if nominal_m:
        est.m_g = rng.normal(0, 3e-3, 6)
    omega_meas = rng.normal(0, 0.5, 3)

    def omega_of(state):
        return em.correction_matrix(state.s_g, state.m_g) @ (omega_meas - state.b_g)

    _, H = gnss.velocity_innovation(est, np.zeros(3), LEVER, omega_of(est), frame.omega_ie_t,
                                    layout=layout)
    for j in [k for name in ("b_g", "s_g", "m_g") for k in range(layout[name].start,
                                                                  layout[name].stop)]:
        dx = np.zeros(layout.n)
        dx[j] = 1e-6

        def v_of(sign):
            truth = est.corrected(sign * dx, layout)
            return gnss.antenna_velocity(truth, LEVER, omega_of(truth), frame.omega_ie_t)

        numeric = (v_of(1.0) - v_of(-1.0)) / 2.0
        np.testing.assert_allclose(numeric, H @ dx, rtol=1e-5, atol=1e-15)


@pytest.mark.parametrize("share", [0.0, 0.6])
def test_one_fix_takes_the_one_point_path_to_the_same_measurement(rng, share):
    """measurements_from_arrays converts a single fix (push_gnss) with the one-point forms
    (TangentialFrame.point_from_geodetic, C_t_n) and several with the array forms (pymap3d):
    the same r_ta_t (to 1e-8 m, 6 km to 300 km from the origin), R, L and v_ta_t."""
    frame = frames.TangentialFrame(35.0, 139.0, 40.0)
    m = 6
    lat = 35.0 + rng.uniform(-3.0, 3.0, m)
    lon = 139.0 + rng.uniform(-3.0, 3.0, m)
    h = rng.uniform(-100.0, 1e4, m)
    sigma = rng.uniform(0.5, 3.0, (m, 3))
    vel, sigma_v = rng.normal(0, 30, (m, 3)), rng.uniform(0.05, 0.5, (m, 3))
    many = gnss.measurements_from_arrays(np.arange(m, dtype=float), (lat, lon, h, sigma),
                                         (vel, sigma_v), frame, LEVER, None, share)
    for k in range(m):
        (one,) = gnss.measurements_from_arrays(
            np.array([float(k)]), (lat[k:k + 1], lon[k:k + 1], h[k:k + 1], sigma[k:k + 1]),
            (vel[k:k + 1], sigma_v[k:k + 1]), frame, LEVER, None, share)
        (p1, v1), (p, v) = one, many[k]
        np.testing.assert_allclose(p1.r_ta_t, p.r_ta_t, rtol=0, atol=1e-8)
        np.testing.assert_allclose(p1.R, p.R, rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(v1.v_ta_t, v.v_ta_t, rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(v1.R, v.R, rtol=1e-13, atol=1e-16)
        if share:
            np.testing.assert_allclose(p1.L_correlated, p.L_correlated, rtol=1e-13, atol=1e-14)
        else:
            assert p1.L_correlated is None and p.L_correlated is None
