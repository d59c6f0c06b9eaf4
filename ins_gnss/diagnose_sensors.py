"""`ins-gnss diagnose --magnetometer / --barometer / --heading`: the aiding sensors' files
against the IMU, the fixes and the config, without a filter run (diagnose.py's checks 5-7).

5. Magnetometer (the readings calibrated as the config says, m = A (raw - hard_iron)):
   - how far they lie off the World Magnetic Model's magnitude along the track (the robust RMS
     of |m| - |B|, magnetometer_calibration.calibration_misfit), against [magnetometer] sigma;
   - the sphere fit's hard iron (magnetometer_calibration.fit_hard_iron) and its 1-sigma: a
     finding with the `hard_iron` line when it is more than HARD_IRON_FINDING off the config's
     (and 3 sigma); its horizontal soft iron (the ellipticity e of the readings' circle), a
     finding with the `soft_iron` line beyond ELLIPTICITY_FINDING (and 3 sigma);
   - the field's dip in the body against the model's, with "down" from the IMU's mean specific
     force around each reading (d_b = -f_b / |f_b|, the body at rest or cruising): the opposite
     sign says the z axis points up, a difference over DIP_FINDING the axes or a soft iron;
   - the handedness: the magnetometer's heading change between readings HANDEDNESS_SPACING s
     apart against the gyro's turn about d_b over the same interval, the slope of the one on
     the other (least squares through zero over the intervals that turn): +1 for body FRD
     axes, -1 for mirrored ones (two axes swapped, or one negated).
6. Barometer: the scale of its height changes against the fixes' (both de-meaned; the fixes'
   heights regressed on the barometer's and the slope inverted, so that the fixes' metres of
   noise do not dilute it; only when the fixes' heights spread by MIN_HEIGHT_SPREAD): 1 for
   metres, 3.28 for feet; the datum (the mean difference) and the residual's standard
   deviation.
7. Dual-antenna heading: the heading minus the GNSS course over ground where the speed exceeds
   MIN_SPEED (alignment.course_over_ground: the fixes' velocities, else their positions),
   its mode (the densest MODE_BIN, then the circular mean within MODE_WINDOW of it,
   so that reversing leaves it alone), against the configured baseline's azimuth in the body:
   a vehicle that drives forward points along its course, so the mode is that azimuth.

All files are on the GNSS time base (docs/formats.md); the IMU's is IMU time + time_offset.
"""
from __future__ import annotations

import math

import numpy as np

from .alignment import course_over_ground
from .diagnose import Check, Finding
from .frames import wrap_pi
from .magnetometer_calibration import (calibration_fit, calibration_misfit, down_b,
                                       fit_hard_iron, z_axis_up)
from .measurements.magnetometer import MAX_MAGNITUDE_DEVIATION
from .units import DEG, MICRO_TESLA

HARD_IRON_FINDING = 1.0e-6     # T: a fitted hard iron this far from the config's is a finding
ELLIPTICITY_FINDING = 0.01     # a horizontal soft iron e beyond this (0.3 deg of heading)
DIP_FINDING = 10.0 * DEG       # rad
HANDEDNESS_SPACING = 1.0       # s between the readings whose heading change is compared
MIN_TURN = 2.0 * DEG           # rad: intervals turning less are left out of the slope
MIN_TOTAL_TURN = 90.0 * DEG    # rad: less turning in all, no handedness verdict
MIN_HEIGHT_SPREAD = 3.0        # m: the fixes' heights' standard deviation for a scale check
FEET = 1.0 / 0.3048            # a height file in feet changes this many times the metres
MIN_SPEED = 1.0                # m/s: the course over ground is the heading's reference above it
MODE_BIN, MODE_WINDOW = 5.0 * DEG, 20.0 * DEG
MIN_EPOCHS = 30


def _fmt(v_t):
    """uT to one decimal, no '-0.0'."""
    return ", ".join(f"{round(x / MICRO_TESLA, 1) + 0.0:.1f}" for x in v_t)


def _body_imu(imu, C_imu_b, time_offset):
    """(time on the GNSS clock, dtheta_b, dv_b) of the IMU in body axes."""
    C = np.eye(3) if C_imu_b is None else C_imu_b
    return imu.time + time_offset, imu.dtheta_b @ C.T, imu.dv_b @ C.T


def _heading_levelled(m_b, d_b):
    """The magnetic azimuth (rad) of readings m_b levelled with the tilt of d_b (roll =
    atan2(d_y, d_z), pitch = -asin(d_x)), as measurements/magnetometer.py levels them."""
    roll = np.arctan2(d_b[:, 1], d_b[:, 2])
    pitch = -np.arcsin(np.clip(d_b[:, 0], -1.0, 1.0))
    sr, cr, sp, cp = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
    X = m_b[:, 0] * cp + (m_b[:, 1] * sr + m_b[:, 2] * cr) * sp
    Y = -(m_b[:, 1] * cr - m_b[:, 2] * sr)
    return np.arctan2(Y, X)


def handedness_slope(t_imu, dtheta_b, dv_b, time, m_b):
    """(slope, total turn rad): the magnetometer's heading change over the gyro's turn about
    the body's down axis (module docstring, 5); slope NaN when the run turns too little."""
    grid = np.arange(time[0], time[-1], HANDEDNESS_SPACING)
    k = np.searchsorted(time, grid).clip(0, len(time) - 1)
    k = np.unique(k)
    t = time[k]
    d = down_b(t_imu, dv_b, t)
    psi = _heading_levelled(m_b[k], d)
    cum = np.vstack((np.zeros(3), np.cumsum(dtheta_b, axis=0)))
    i = np.searchsorted(t_imu, t)
    turn = np.einsum("ij,ij->i", cum[i[1:]] - cum[i[:-1]], (d[1:] + d[:-1]) / 2.0)
    change = wrap_pi(psi[1:] - psi[:-1])
    use = np.isfinite(turn) & np.isfinite(change) & (np.abs(turn) > MIN_TURN)
    total = float(np.sum(np.abs(turn[use])))
    if total < MIN_TOTAL_TURN:
        return math.nan, total
    return float(np.sum(change[use] * turn[use]) / np.sum(turn[use] ** 2)), total


def magnetometer_check(config, imu, C_imu_b, gnss, data) -> Check:
    """Check 5 (module docstring) of sensor_files.MagnetometerData `data`: the handedness and
    the dip with the sphere fit's hard iron taken out where it has one (a hard iron the size
    of the field distorts the heading's turns)."""
    from .sensor_aiding import FieldAlongTrack

    check = Check("magnetometer")
    cfg = config.magnetometer
    m_b = (data.mag_b - cfg.hard_iron_b) @ cfg.soft_iron.T
    t_imu, dtheta_b, dv_b = _body_imu(imu, C_imu_b, config.imu.time_offset)
    inside = (data.time >= t_imu[0]) & (data.time <= t_imu[-1])
    time, m_b = data.time[inside], m_b[inside]
    rate = (len(time) - 1) / (time[-1] - time[0]) if len(time) > 1 else 0.0
    check.lines.append(f"{len(time)} readings inside the IMU's span, {rate:.1f} Hz")
    check.figures.update(readings=len(time), rate_hz=rate)
    if len(time) < MIN_EPOCHS:
        check.lines.append("too few readings for the checks")
        return check
    fitted = m_b
    if cfg.date is None:
        check.findings.append(Finding("magnetometer", "no [magnetometer] date: the field "
                                      "model's magnitude and dip checks need it (and the run "
                                      "its declination)", '[magnetometer] date = "YYYY-MM-DD"'))
    else:
        field_n = FieldAlongTrack(cfg.date, gnss, None).along(time)
        fitted = _field_checks(check, cfg, m_b, field_n, down_b(t_imu, dv_b, time))
    slope, total = handedness_slope(t_imu, dtheta_b, dv_b, time, fitted)
    check.figures.update(handedness_slope=slope, turned_deg=total / DEG)
    if math.isnan(slope):
        check.lines.append(f"handedness: the run turns {total / DEG:.0f} deg in all, too little "
                           f"to compare the heading with the gyro")
    else:
        check.lines.append(f"handedness: heading change / gyro turn {slope:+.2f} over "
                           f"{total / DEG:.0f} deg of turns (+1 for body FRD axes)")
        if slope < 0.0:
            check.findings.append(Finding("magnetometer", (
                f"the magnetometer's heading turns against the gyro (slope {slope:+.2f}): its "
                f"axes are not body FRD (two swapped, one negated, or z up)")))
    return check


def _median_dip(m_b, d_b):
    """The median dip (rad) of readings m_b about the body's down d_b (NaN rows left out)."""
    good = np.all(np.isfinite(d_b), axis=1)
    dip = np.arcsin(np.clip(np.einsum("ij,ij->i", m_b[good], d_b[good])
                            / np.linalg.norm(m_b[good], axis=1), -1.0, 1.0))
    return float(np.median(dip)) if dip.size else math.nan


def _field_checks(check, cfg, m_b, field_n, d_b):
    """The magnitude, dip and sphere-fit parts of check 5; returns the readings with the
    fitted hard iron taken out (m_b where there is no fit). A dip of the wrong sign with the
    magnitude right is a z axis that points up (a flip leaves |m| alone; a vertical hard iron
    beyond -B_d, which also turns the dip's sign, moves it): no hard iron is fitted then."""
    norm_b = np.linalg.norm(field_n, axis=1)
    misfit = calibration_misfit(m_b, norm_b)
    check.lines.append(f"off the field model's magnitude ({np.median(norm_b) / MICRO_TESLA:.1f} "
                       f"uT) as calibrated: {misfit / MICRO_TESLA:.2f} uT robust RMS, "
                       f"{misfit / cfg.sigma:.1f}x [magnetometer] sigma")
    check.figures.update(misfit_ut=misfit / MICRO_TESLA,
                         field_ut=float(np.median(norm_b)) / MICRO_TESLA)
    model_dip = float(np.median(np.arctan2(field_n[:, 2],
                                           np.hypot(field_n[:, 0], field_n[:, 1]))))
    dip = _median_dip(m_b, d_b)
    check.figures["model_dip_deg"] = model_dip / DEG
    wrong_sign = abs(model_dip) > DIP_FINDING and dip * model_dip < 0.0
    if (wrong_sign and misfit < MAX_MAGNITUDE_DEVIATION * float(np.median(norm_b))) \
            or z_axis_up(m_b, norm_b, field_n[:, 2]):
        check.lines.append(f"dip {dip / DEG:+.1f} deg (median) against the model's "
                           f"{model_dip / DEG:+.1f}")
        check.figures["dip_deg"] = dip / DEG
        check.findings.append(Finding("magnetometer", (
            f"the field's dip in the body is {dip / DEG:+.0f} deg where the model's is "
            f"{model_dip / DEG:+.0f}, and the readings fit the field with their z negated: "
            f"the magnetometer's z axis points up; the file must be body FRD (z down)")))
        return m_b
    fit = calibration_fit(m_b, norm_b, field_n[:, 2])
    shaped = fit_hard_iron(m_b, norm_b, field_n[:, 2], ellipticity=True)
    if fit is None:
        check.lines.append("sphere fit: none (the turns leave an axis undetermined, or the "
                           "fit's dip has the model's opposite sign)")
    else:
        h_b, sigma_b = fit.raw_axes(cfg.soft_iron)
        total_b = cfg.hard_iron_b + h_b
        check.lines.append(f"sphere fit: hard iron [{_fmt(total_b)}] +- [{_fmt(sigma_b)}] uT "
                           f"(the config's [{_fmt(cfg.hard_iron_b)}]), residual "
                           f"{fit.residual_rms / MICRO_TESLA:.2f} uT")
        check.figures.update(hard_iron_ut=(total_b / MICRO_TESLA).tolist(),
                             hard_iron_std_ut=(sigma_b / MICRO_TESLA).tolist())
        off = np.abs(h_b)
        if np.any((off > HARD_IRON_FINDING) & (off > 3.0 * sigma_b)):
            check.findings.append(Finding("magnetometer", (
                f"the readings' sphere fit puts the hard iron "
                f"{np.linalg.norm(h_b) / MICRO_TESLA:.1f} uT from the config's (or estimate "
                f"it: hard_iron_std)"), f"[magnetometer] hard_iron = [{_fmt(total_b)}]"))
        if shaped is not None:
            check.lines.append(f"horizontal soft iron: e {shaped.ellipticity:+.4f} +- "
                               f"{shaped.ellipticity_std:.4f}, f {shaped.skew:+.4f} +- "
                               f"{shaped.skew_std:.4f} (the readings scaled by [[1 + e/2, f/2], "
                               f"[f/2, 1 - e/2]])")
            check.figures.update(ellipticity=shaped.ellipticity,
                                 ellipticity_std=shaped.ellipticity_std, skew=shaped.skew,
                                 skew_std=shaped.skew_std)
        if fit.shaped and np.hypot(fit.ellipticity, fit.skew) > ELLIPTICITY_FINDING:
            A = fit.scale() @ cfg.soft_iron
            size = np.hypot(fit.ellipticity, fit.skew)
            check.findings.append(Finding("magnetometer", (
                f"the readings' horizontal circle is an ellipse (e {fit.ellipticity:+.3f}, f "
                f"{fit.skew:+.3f}): a soft iron the config lacks, up to {size / 2 / DEG:.1f} deg "
                f"of heading"), "[magnetometer] soft_iron = ["
                + ", ".join("[" + ", ".join(f"{round(v, 4) + 0.0:.4f}" for v in row) + "]"
                            for row in A) + "]"))
        m_b = m_b - fit.g
        dip = _median_dip(m_b, d_b)
    check.lines.append(f"dip {dip / DEG:+.1f} deg (median{'' if fit is None else ', the fit taken out'}) "
                       f"against the model's {model_dip / DEG:+.1f}")
    check.figures["dip_deg"] = dip / DEG
    if abs(dip - model_dip) > DIP_FINDING:
        check.findings.append(Finding("magnetometer", (
            f"the field's dip in the body is {(dip - model_dip) / DEG:+.0f} deg off the "
            f"model's: the axes, a soft iron or a local anomaly")))
    return m_b


def barometer_check(config, gnss, data) -> Check:
    """Check 6 (module docstring) of sensor_files.BarometerData `data`."""
    check = Check("barometer")
    inside = (data.time >= gnss.time[0]) & (data.time <= gnss.time[-1])
    time, height = data.time[inside], data.height[inside]
    check.lines.append(f"{len(time)} readings inside the fixes' span ({data.source})")
    check.figures.update(readings=len(time), source=data.source)
    if len(time) < MIN_EPOCHS:
        check.lines.append("too few readings for the checks")
        return check
    h_gnss = np.interp(time, gnss.time, gnss.height)
    spread = float(np.std(h_gnss))
    datum = float(np.mean(height - h_gnss))
    check.lines.append(f"datum: the barometer's heights {datum:+.1f} m from the fixes' (mean); "
                       f"the fixes' heights spread {spread:.1f} m")
    check.figures.update(datum_m=datum, gnss_height_spread_m=spread)
    if spread < MIN_HEIGHT_SPREAD:
        check.lines.append(f"scale: not checked (the heights spread less than "
                           f"{MIN_HEIGHT_SPREAD:g} m)")
        return check
    x, y = h_gnss - h_gnss.mean(), height - height.mean()
    # the fixes' heights carry metres of noise, the barometer's decimetres: regressed on the
    # barometer (then inverted) the slope is not diluted by the fixes' noise
    slope = float(y @ y / (x @ y)) if x @ y > 0.0 else math.nan
    residual = float(np.std(y - slope * x))
    check.lines.append(f"scale: its height change / the fixes' {slope:.3f}, residual "
                       f"{residual:.2f} m (sigma {config.barometer.sigma:g} m)")
    check.figures.update(scale=slope, residual_m=residual)
    if not slope > 0.0:
        check.findings.append(Finding("barometer", "the barometer's heights do not follow the "
                                      "fixes' (they fall as the fixes rise): its sign or column"))
    elif abs(slope / FEET - 1.0) < 0.1:
        check.findings.append(Finding("barometer", (
            f"the barometer's heights change {slope:.2f}x the fixes': feet, not metres "
            f"(height / 3.2808)")))
    elif abs(slope - 1.0) > 0.2:
        check.findings.append(Finding("barometer", (
            f"the barometer's heights change {slope:.2f}x the fixes': a unit or a conversion "
            f"off")))
    return check


def heading_check(config, gnss, data) -> Check:
    """Check 7 (module docstring) of sensor_files.HeadingData `data`."""
    check = Check("dual-antenna heading")
    series = course_over_ground(gnss)
    t, course, speed = series.time, series.course, series.speed
    k = np.searchsorted(t, data.time).clip(1, len(t) - 1)
    k = np.where(np.abs(t[k - 1] - data.time) < np.abs(t[k] - data.time), k - 1, k)
    near = np.abs(t[k] - data.time) <= 0.5
    moving = near & (speed[k] > MIN_SPEED)
    diff = wrap_pi(data.heading[moving] - course[k[moving]])
    check.lines.append(f"{len(data.time)} readings, {int(moving.sum())} while moving over "
                       f"{MIN_SPEED:g} m/s")
    check.figures.update(readings=len(data.time), moving=int(moving.sum()))
    if diff.size < MIN_EPOCHS:
        check.lines.append("too few moving epochs to compare with the course over ground")
        return check
    bins = np.floor((diff + math.pi) / MODE_BIN).astype(int)
    mode = (np.bincount(bins).argmax() + 0.5) * MODE_BIN - math.pi
    close = np.abs(wrap_pi(diff - mode)) <= MODE_WINDOW
    mean = math.atan2(np.mean(np.sin(diff[close])), np.mean(np.cos(diff[close])))
    b = config.heading.baseline_b
    expected = math.atan2(b[1], b[0])
    check.lines.append(f"heading minus course over ground: {mean / DEG:+.1f} deg (mode, "
                       f"{close.mean():.0%} of the moving epochs within {MODE_WINDOW / DEG:.0f} "
                       f"deg); the [heading] baseline's azimuth in the body "
                       f"{expected / DEG:+.1f} deg")
    check.figures.update(heading_minus_course_deg=mean / DEG, baseline_azimuth_deg=expected / DEG)
    off = float(wrap_pi(mean - expected))
    if abs(off) > 10.0 * DEG:
        length = math.hypot(b[0], b[1])
        fix = [length * math.cos(mean), length * math.sin(mean), float(b[2])]
        check.findings.append(Finding("dual-antenna heading", (
            f"the heading reads {mean / DEG:+.0f} deg from the course over ground, the "
            f"[heading] baseline says {expected / DEG:+.0f}: a baseline {off / DEG:+.0f} deg "
            f"off (the antennas' order, or their mounting)"),
            "[heading] baseline = [" + ", ".join(f"{round(v, 2) + 0.0:.2f}" for v in fix) + "]"))
    return check


def sensor_checks(config, imu, C_imu_b, gnss, heading=None, barometer=None,
                  magnetometer=None) -> list:
    """Checks 5-7 for the files given (sensor_files' data or None), in that order."""
    checks = []
    if magnetometer is not None:
        checks.append(magnetometer_check(config, imu, C_imu_b, gnss, magnetometer))
    if barometer is not None:
        checks.append(barometer_check(config, gnss, barometer))
    if heading is not None:
        checks.append(heading_check(config, gnss, heading))
    return checks
