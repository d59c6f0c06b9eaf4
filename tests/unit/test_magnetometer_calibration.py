"""The magnetometer's sphere fit (magnetometer_calibration.py): a hard iron recovered from a
body that turns in yaw with a little tilt, its covariance against the scatter of seeded fits,
robust to a few disturbed readings; None for a body that does not turn; the misfit."""
import numpy as np
import pytest

from ins_gnss import frames
from ins_gnss.magnetometer_calibration import calibration_misfit, fit_hard_iron
from ins_gnss.units import DEG, MICRO_TESLA

FIELD_N = np.array([18.48, -4.20, 49.44]) * MICRO_TESLA
NOISE = 0.2 * MICRO_TESLA


def _readings(rng, g, yaw_span_deg=360.0, n=400, disturbed=0, tilt_deg=3.0):
    yaw = np.linspace(0.0, yaw_span_deg * DEG, n)
    roll, pitch = rng.normal(0.0, tilt_deg * DEG, n), rng.normal(0.0, tilt_deg * DEG, n)
    m = np.array([frames.euler_to_dcm(a, b, c).T @ FIELD_N for a, b, c in zip(roll, pitch, yaw)])
    m += g + NOISE * rng.standard_normal(m.shape)
    m[:disturbed] += 15.0 * MICRO_TESLA               # near steel
    return m, np.full(n, np.linalg.norm(FIELD_N))


def test_a_turning_body_gives_the_hard_iron_and_its_sigma(rng):
    g = np.array([20.0, -8.0, 5.0]) * MICRO_TESLA
    errors, sigmas = [], []
    for _ in range(40):
        m, norm = _readings(rng, g)
        fit = fit_hard_iron(m, norm)
        errors.append(fit.g - g)
        sigmas.append(np.sqrt(np.diag(fit.covariance)))
    errors, sigmas = np.array(errors), np.array(sigmas)
    assert np.all(np.abs(errors) < 4.5 * sigmas)           # 40 x 3 draws: P(fail) ~ 1e-3
    # the covariance is the scatter's: the RMS error over the mean sigma within 0.7-1.4
    ratio = np.sqrt(np.mean(errors ** 2, axis=0)) / sigmas.mean(axis=0)
    assert np.all((ratio > 0.7) & (ratio < 1.4)), ratio
    fit = fit_hard_iron(*_readings(rng, g))
    h, sigma = fit.raw_axes(np.diag([1.1, 0.9, 1.0]))      # g = A h: h and its sigma, A^-1 g
    np.testing.assert_allclose(h, fit.g / [1.1, 0.9, 1.0])
    np.testing.assert_allclose(sigma, np.sqrt(np.diag(fit.covariance)) / [1.1, 0.9, 1.0])


def test_disturbed_readings_move_the_fit_little(rng):
    g = np.array([20.0, -8.0, 5.0]) * MICRO_TESLA
    fit = fit_hard_iron(*_readings(rng, g, disturbed=20))     # 5 % of the readings, 15 uT off
    assert np.abs(fit.g - g).max() < 0.5 * MICRO_TESLA


def test_a_body_that_does_not_turn_gives_none(rng):
    g = np.array([20.0, -8.0, 5.0]) * MICRO_TESLA
    assert fit_hard_iron(*_readings(rng, g, yaw_span_deg=2.0, tilt_deg=0.0)) is None
    assert fit_hard_iron(*_readings(rng, g, n=10)) is None


@pytest.mark.parametrize("g_ut, expected_ut", [((0.0, 0.0, 0.0), 0.2), ((20.0, 0.0, 0.0), 5.0)])
def test_the_misfit_sees_a_calibration_the_config_lacks(rng, g_ut, expected_ut):
    m, norm = _readings(rng, np.array(g_ut) * MICRO_TESLA)
    misfit = calibration_misfit(m, norm) / MICRO_TESLA
    if expected_ut < 1.0:
        assert misfit == pytest.approx(expected_ut, rel=0.2)
    else:
        assert misfit > expected_ut
    assert calibration_misfit(np.empty((0, 3)), np.empty(0)) == 0.0


@pytest.mark.parametrize("g_z_ut", [-60.0, -40.0, 30.0, 80.0])
def test_a_level_body_gets_the_vertical_hard_iron_of_the_right_root(rng, g_z_ut):
    """A body that stays near level fits the magnitude with m_z - g_z = +-B_d alike: with the
    model's down component the fit starts on the right root (a start at 0 took the other for a
    vertical hard iron beyond -B_d: -60 uT came out +38.7 uT)."""
    g = np.array([5.0, 0.0, g_z_ut]) * MICRO_TESLA
    m, norm = _readings(rng, g, tilt_deg=1.0)
    fit = fit_hard_iron(m, norm, np.full(len(norm), FIELD_N[2]))
    np.testing.assert_allclose(fit.g, g, atol=0.2 * MICRO_TESLA)
    wrong = fit_hard_iron(m, norm)                         # no down component: from 0
    if g_z_ut < -FIELD_N[2] / MICRO_TESLA:
        assert wrong is None or abs(wrong.g[2] - g[2]) > 10 * MICRO_TESLA


def test_the_ellipticity_of_a_horizontal_soft_iron(rng):
    """Readings whose x and y are scaled by 1/1.05 and 1/0.95 (a soft iron S = diag(1.05,
    0.95, 1) undone by the fit): e = 0.1 within 3 sigma, the hard iron as without it; e ~ 0
    for readings without one."""
    g = np.array([20.0, -8.0, 5.0]) * MICRO_TESLA
    m, norm = _readings(rng, g)
    down = np.full(len(norm), FIELD_N[2])
    plain = fit_hard_iron(m, norm, down, ellipticity=True)
    assert abs(plain.ellipticity) < 3.0 * plain.ellipticity_std
    squeezed = (m - g) / [1.05, 0.95, 1.0] + g
    fit = fit_hard_iron(squeezed, norm, down, ellipticity=True)
    assert abs(fit.ellipticity - 0.1) < 3.0 * fit.ellipticity_std and fit.ellipticity_std < 0.01
    np.testing.assert_allclose(fit.g, g, atol=0.2 * MICRO_TESLA)
    assert abs(fit.skew) < 3.0 * fit.skew_std and fit.soft_iron_significant()
    on_sphere = np.linalg.norm((squeezed - fit.g) @ fit.scale().T, axis=1)
    assert np.std(on_sphere - norm) < 0.3 * MICRO_TESLA       # the noise, 0.2 uT a component


def test_a_soft_iron_at_45_degrees_is_the_skew(rng):
    """An ellipse whose axes lie at 45 deg to x and y ([[1, .05], [.05, 1]] applied to the
    readings): f takes it (e alone did not: 2.9 deg of heading were left)."""
    g = np.array([20.0, -8.0, 5.0]) * MICRO_TESLA
    m, norm = _readings(rng, g)
    D = np.array([[1.0, 0.05, 0.0], [0.05, 1.0, 0.0], [0.0, 0.0, 1.0]])
    skewed = (m - g) @ D.T + g
    fit = fit_hard_iron(skewed, norm, np.full(len(norm), FIELD_N[2]), ellipticity=True)
    np.testing.assert_allclose(fit.scale()[:2, :2] @ D[:2, :2] / fit.scale()[0, 0],
                               np.eye(2), atol=0.01)
    assert abs(fit.skew + 0.1) < 3.0 * fit.skew_std


def test_a_z_axis_up_is_told_from_a_vertical_hard_iron(rng):
    """z negated with a 30 uT horizontal hard iron: the flipped readings fit far better (the
    tilt's residuals), so z is up; a true -60 uT vertical hard iron is not."""
    from ins_gnss.magnetometer_calibration import z_axis_up
    down = None
    m, norm = _readings(rng, np.array([30.0, -10.0, 0.0]) * MICRO_TESLA, tilt_deg=3.0)
    down = np.full(len(norm), FIELD_N[2])
    assert z_axis_up(m * [1.0, 1.0, -1.0], norm, down)
    m, norm = _readings(rng, np.array([5.0, 0.0, -60.0]) * MICRO_TESLA, tilt_deg=3.0)
    assert not z_axis_up(m, norm, down)
    nan_down = down.copy()
    nan_down[3] = np.nan                                       # a NaN is left out, no error
    assert fit_hard_iron(m, norm, nan_down) is not None
