"""A starting hard iron from the magnetometer's own readings: the sphere fit a magnetometer
calibration does, with the field model's magnitude.

A hard iron g (T, in the calibrated axes: g = A h for the raw-axis offset h, A the soft iron)
shifts every calibrated reading m_i = A (raw_i - hard_iron) off the sphere of the field's
magnitude |B_i| (the World Magnetic Model's, magnetic_field.py), whatever the body's
attitude, so

    r_i(g) = |m_i - g| - |B_i| = e_i,        d r_i / d g = -(m_i - g)^T / |m_i - g|

is solved for g by Gauss-Newton from g = 0 (the configured calibration), each residual
weighted by Huber's weight on its size against the fit's own robust scale (a reading near
steel, a field anomaly, moves the fit little). The covariance is s^2 (J^T W J)^-1 with s^2
the weighted residual variance. A vehicle that turns through a full circle in yaw determines
all three axes (the z axis through the known magnitude); one that only drives straight
determines none, and the fit says so by its covariance (fit_hard_iron returns None beyond
MAX_CONDITION).

The Kalman filter's MAG_HARD_IRON states (measurements/magnetometer.py) then start from g
instead of from a hard iron that may be the size of the horizontal field: their heading
measurement is linearized at the estimate, and a 20 uT start error makes heading errors of
tens of degrees that no linearization follows (the fit keeps the states in the region
where it holds).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DOWN_WINDOW = 0.5            # s either side of a reading: the IMU samples of its down
HUBER_K = 1.5                # residuals beyond HUBER_K robust scales get weight k / |r|
MAX_ITERATIONS = 20
MIN_DOWN_SHARE = 0.1         # |B_d| / |B| above which the fit's dip sign is checked
MIN_READINGS = 20
Z_UP_RATIO = 0.5             # z negated fits with this share of the residual: z is up
MAX_CONDITION = 1.0e4        # cond(J^T W J) beyond this: some axis not determined by the turns
MEDIAN_CHI2_1 = 0.454936423119572   # median of chi-square(1)
STEP_TOLERANCE = 1.0e-10     # T: the iteration stops once the step is below this (0.1 nT)


@dataclass(frozen=True)
class HardIronFit:
    """g (3,) T in the calibrated axes, its covariance (3, 3) T^2, the readings used, the
    weighted residual RMS s (T); with `shaped` the horizontal soft iron (e, f) and their
    1-sigma (fit_hard_iron(ellipticity=True))."""
    g: np.ndarray
    covariance: np.ndarray
    readings: int
    residual_rms: float
    shaped: bool = False
    ellipticity: float = 0.0           # e: x against y
    skew: float = 0.0                  # f: the ellipse's axes at 45 deg to x and y
    ellipticity_std: float = 0.0
    skew_std: float = 0.0

    def scale(self) -> np.ndarray:
        """S = [[1 + e/2, f/2, 0], [f/2, 1 - e/2, 0], [0, 0, 1]]: the fitted readings are
        S (m - g)."""
        e, f = self.ellipticity, self.skew
        return np.array([[1.0 + e / 2.0, f / 2.0, 0.0], [f / 2.0, 1.0 - e / 2.0, 0.0],
                         [0.0, 0.0, 1.0]])

    def soft_iron_significant(self, sigmas=3.0) -> bool:
        """Whether e or f is over `sigmas` of its 1-sigma (False for a fit without them)."""
        return self.shaped and (abs(self.ellipticity) > sigmas * self.ellipticity_std
                                or abs(self.skew) > sigmas * self.skew_std)

    def raw_axes(self, soft_iron) -> tuple:
        """(h (3,) T, its 1-sigma (3,) T) in the raw axes: h = A^-1 g."""
        A_inv = np.linalg.inv(np.asarray(soft_iron, float))
        return A_inv @ self.g, np.sqrt(np.diag(A_inv @ self.covariance @ A_inv.T))


def calibration_misfit(m_b, field_norm) -> float:
    """How far the calibrated readings m_b (n, 3) T lie off the field model's sphere
    field_norm (n,) T: the robust RMS sqrt(median(r^2) / median(chi2_1)) of r = |m| - |B|
    (T; 0 with no readings). A hard or soft iron the calibration lacks, or a local anomaly,
    puts the readings off the sphere by more than the sensor's noise ([magnetometer] sigma):
    the run's summary then says so (sensor_aiding.SensorAiding.describe). It is not used as
    R: the misfit is a slowly varying error, and a larger R on readings whose error does not
    average out still pulls the yaw to their mean (a 20 uT hard iron: yaw RMS 7 -> 24 deg)."""
    m_b = np.asarray(m_b, float)
    if not len(m_b):
        return 0.0
    r = np.linalg.norm(m_b, axis=1) - np.asarray(field_norm, float)
    r = r[np.isfinite(r)]
    return float(np.sqrt(np.median(r ** 2) / MEDIAN_CHI2_1)) if r.size else 0.0


def down_b(t_imu, dv_b, times, window=DOWN_WINDOW):
    """The body's down unit vector (n, 3) at each of `times` (s, the IMU's clock): -sum(dv_b)
    over the IMU samples within +-window s, normed (the body at rest or cruising: its mean
    specific force is -g); NaN where no sample lies within it."""
    cum = np.vstack((np.zeros(3), np.cumsum(dv_b, axis=0)))
    lo = np.searchsorted(t_imu, np.asarray(times) - window)
    hi = np.searchsorted(t_imu, np.asarray(times) + window)
    f = cum[hi] - cum[lo]
    norm = np.linalg.norm(f, axis=1)
    good = (hi > lo) & (norm > 0.0)
    d = np.full((len(lo), 3), np.nan)
    d[good] = -f[good] / norm[good, None]
    return d


def _huber_weights(r, scale):
    a = np.abs(r) / scale
    return np.where(a <= HUBER_K, 1.0, HUBER_K / np.maximum(a, 1e-300))


def fit_hard_iron(m_b, field_norm, field_down=None, ellipticity=False) -> HardIronFit | None:
    """The hard iron g (T, calibrated axes) that puts the readings m_b (n, 3) T on the spheres
    of radius field_norm (n,) T (module docstring), or None when fewer than MIN_READINGS
    readings or the turns leave an axis undetermined.

    Parameters
    ----------
    m_b : (n, 3) array
        Calibrated readings (T, body FRD).
    field_norm : (n,) array
        The field model's magnitude at each reading (T).
    field_down : (n,) array or None
        The model field's down component at each reading (T, local NED). Given, the fit starts
        from the vertical hard iron median(m_z) - median(B_d) of a body near level (z down),
        and a fit whose readings' median z component (less the fit's) has the opposite sign to
        B_d is refused (None): the magnitude alone fits two vertical offsets as well when the
        body stays level, m_z - g_z = +-B_d, and a start at 0 takes the nearer, which for a
        vertical hard iron beyond -B_d is the wrong one.
    ellipticity : bool
        Also fit the horizontal soft iron that a body turning in yaw shows: the readings scaled
        by the symmetric S = [[1 + e/2, f/2, 0], [f/2, 1 - e/2, 0], [0, 0, 1]] before the
        sphere, (e, f) the ellipse of their horizontal circle (e along x and y, f at 45 deg).
        Its heading error goes round twice a turn (up to |(e, f)|/2 rad); a uniform
        horizontal scale changes no heading, and with the vertical scale it is one figure with
        g_z and the magnitude, so (e, f) is the soft iron such turns determine and the one
        that moves the heading. The fit's 1-sigma of (e, f) is not carried into the filter
        (0.004, about 0.1 deg of heading, on a 300 s robot).

    Returns
    -------
    HardIronFit or None
    """
    m_b = np.asarray(m_b, float)
    field_norm = np.asarray(field_norm, float)
    keep = np.all(np.isfinite(m_b), axis=1) & np.isfinite(field_norm)
    if field_down is not None:
        field_down = np.asarray(field_down, float)
        keep &= np.isfinite(field_down)
        field_down = field_down[keep]
    m_b, field_norm = m_b[keep], field_norm[keep]
    if len(m_b) < MIN_READINGS:
        return None
    g = np.zeros(3)
    if field_down is not None:
        g[2] = float(np.median(m_b[:, 2]) - np.median(field_down))
    unit = float(np.median(field_norm))      # T: e and f are solved as e * unit, like g
    shape = np.zeros(2)                      # (e, f)
    weights = np.ones(len(m_b))

    def jacobian():
        e, f = shape
        S = np.array([[1.0 + e / 2.0, f / 2.0, 0.0], [f / 2.0, 1.0 - e / 2.0, 0.0],
                      [0.0, 0.0, 1.0]])
        d = m_b - g
        u = d @ S.T
        norm = np.linalg.norm(u, axis=1)
        J = -(u @ S) / norm[:, None]
        if ellipticity:
            J_e = (u[:, 0] * d[:, 0] - u[:, 1] * d[:, 1]) / (2.0 * norm) / unit
            J_f = (u[:, 0] * d[:, 1] + u[:, 1] * d[:, 0]) / (2.0 * norm) / unit
            J = np.column_stack((J, J_e, J_f))
        return J, norm - field_norm

    for _ in range(MAX_ITERATIONS):
        J, r = jacobian()
        scale = max(1.4826 * float(np.median(np.abs(r - np.median(r)))), 1e-12)
        weights = _huber_weights(r, scale)
        JtWJ = (J * weights[:, None]).T @ J
        if not np.linalg.cond(JtWJ) < MAX_CONDITION:
            return None
        step = np.linalg.solve(JtWJ, -(J * weights[:, None]).T @ r)
        g = g + step[:3]
        if ellipticity:
            shape = shape + step[3:] / unit
        if np.linalg.norm(step) < STEP_TOLERANCE:
            break
    J, r = jacobian()
    JtWJ = (J * weights[:, None]).T @ J
    if not np.linalg.cond(JtWJ) < MAX_CONDITION:
        return None
    if field_down is not None:
        down, model = float(np.median(m_b[:, 2] - g[2])), float(np.median(field_down))
        if abs(model) > MIN_DOWN_SHARE * float(np.median(field_norm)) and down * model <= 0.0:
            return None
    s2 = float(np.sum(weights * r ** 2) / max(np.sum(weights) - J.shape[1], 1.0))
    covariance = s2 * np.linalg.inv(JtWJ)
    if not ellipticity:
        return HardIronFit(g, covariance, len(m_b), float(np.sqrt(s2)))
    shape_std = np.sqrt(np.diag(covariance)[3:]) / unit
    return HardIronFit(g, covariance[:3, :3], len(m_b), float(np.sqrt(s2)), True,
                       float(shape[0]), float(shape[1]), float(shape_std[0]),
                       float(shape_std[1]))


def calibration_fit(m_b, field_norm, field_down) -> HardIronFit | None:
    """The hard iron, with the horizontal soft iron where it is over 3 sigma: the fit with
    (e, f), else the hard iron alone (the soft iron not shown, or too few turns for it)."""
    fit = fit_hard_iron(m_b, field_norm, field_down, ellipticity=True)
    if fit is not None and fit.soft_iron_significant():
        return fit
    return fit_hard_iron(m_b, field_norm, field_down) or fit


def z_axis_up(m_b, field_norm, field_down) -> bool:
    """Whether the readings fit the field much better with their z negated (a z axis that
    points up): a level body's flipped z is fitted as well by a vertical hard iron of -2 B_d,
    but the body's tilt then leaves residuals the flipped readings do not (Z_UP_RATIO)."""
    flipped = np.asarray(m_b, float) * [1.0, 1.0, -1.0]
    as_given = fit_hard_iron(m_b, field_norm, field_down)
    upside = fit_hard_iron(flipped, field_norm, field_down)
    if upside is None:
        return False
    return as_given is None or upside.residual_rms < Z_UP_RATIO * as_given.residual_rms
