"""The aiding sensors of a run: which dual-antenna heading, barometer and magnetometer
measurements (measurements/heading.py, barometer.py, magnetometer.py) `ins-gnss run` pushes,
and when, with the extra states they need.

Rates. A barometer's error is not white over tenths of a second (wind gusts, turbulence at the
port, the sensor's own filter), and a magnetometer's disturbances last as long as the vehicle
stays near their source, so neither is applied at its raw rate:

    BAROMETER_INTERVAL = 0.5 s      the readings of each interval on an absolute grid from the
                                    start are averaged (the mean height at their mean time; the
                                    noise of the mean is sigma / sqrt(n), R takes it so)
    MAGNETOMETER_INTERVAL = 0.5 s   the last reading of each interval is used (a body turning at
                                    55 deg/s turns 27 deg in one: no mean of body-axis vectors)
    heading                         every reading (a dual-antenna receiver's heading is solved
                                    per epoch from carrier phase: white at its 1-20 Hz rate)

Datum. A barometer's height (its pressure's ISA altitude, or a height file's) is on a datum of
its own, tens of metres from the ellipsoid. The offset between the two at the start (the first
barometer mean minus the initial height) is removed from every reading, so that the bias state
(a Gauss-Markov process of 1-sigma [barometer] bias_std) starts near zero and carries only what
is left of it (the initial height's error) and its drift with the weather (1 hPa, 8 m, in hours).

All the files are on the GNSS time base, as the fixes are (IMU time + [imu] time_offset = GNSS
time); a reading before the run's start or after its last IMU sample is not used.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import InputError
from .units import DEG, MICRO_TESLA
from .measurements.barometer import BarometerHeight, barometer_state
from .measurements.heading import HEADING_AZIMUTH, DualAntennaHeading, heading_state
from .magnetometer_calibration import calibration_fit, calibration_misfit, z_axis_up
from .measurements.magnetometer import MAG_HARD_IRON, MagneticHeading, magnetometer_state

BAROMETER_INTERVAL = 0.5           # s
MAGNETOMETER_INTERVAL = 0.5        # s
# the sphere fit's sigma is of the noise it sees; a residual soft iron or a field anomaly
# biases it beyond that, so the states start with this many of its sigmas
FIT_SIGMA_FACTOR = 3.0
# T: the field model's magnitude error near the ground (the WMM's global 1-sigma of F is about
# 0.15 uT; crustal anomalies and a vehicle's own steel add up to a few uT) moves the fitted hard
# iron about one to one (a 1 uT error in |B| moves the vertical one by 1.07 uT where the dip is
# 49 deg), which the fit's own sigma does not see: the states start with at least this
START_SIGMA_FLOOR = 1.0e-6
Q_NOTE_SCALE = 16.0         # Q's learnt scale beyond this while a heading sensor is applied
MISFIT_NOTE_FACTOR = 5.0    # readings this many sigmas off the field's sphere get a note
FIELD_MODEL_SPACING = 10.0         # s between evaluations of the field model along the track
SENSOR_KINDS = ("heading", "barometer", "magnetometer")
_TIME_EPS = 1e-9


class SensorAiding:
    """The measurements of the heading, barometer and magnetometer data given (each may be
    None) for each IMU block, in time order; `states` are the extra error states they need."""

    def __init__(self, config, t_start, heading=None, barometer=None, magnetometer=None,
                 gnss=None, start_geodetic=None):
        """config: the run's Config ([heading], [barometer], [magnetometer] in SI); t_start (s)
        the navigation's start; heading, barometer, magnetometer: sensor_files' data or None;
        gnss (datafiles.GnssData or None) and start_geodetic (lat deg, lon deg, h m): where the
        field model is evaluated and the barometer's datum is taken."""
        self.config = config
        self.t_start = float(t_start)
        self._cursor = self.t_start - _TIME_EPS
        self.heading, self.barometer, self.magnetometer = heading, barometer, magnetometer
        self.epochs = {kind: 0 for kind in SENSOR_KINDS}
        self.states = ()
        self.hard_iron_fit_b = None        # T: the sphere fit's start of the hard-iron states
        self.ellipticity_fit = None        # the fit's horizontal soft iron (e, f), where applied
        self.z_axis_up = False             # the readings fit far better with z negated
        self.magnetometer_sigma = config.magnetometer.sigma   # T, with the soft iron's own
        self.soft_iron = config.magnetometer.soft_iron   # A the readings are calibrated with
        self.magnetometer_misfit = None    # T: the readings off the field's sphere (a note)
        self.barometer_datum = 0.0          # m: barometer height minus ellipsoidal, at the start
        if heading is not None and config.heading.azimuth_std > 0.0:
            self.states += (heading_state(config.heading.azimuth_std),)
        if barometer is not None:
            self.states += (barometer_state(config.barometer.bias_std,
                                           config.barometer.bias_corr_time),)
            self._baro = self._barometer_means(barometer)
            if start_geodetic is not None and self._baro[0].size:
                self.barometer_datum = float(self._baro[1][0] - start_geodetic[2])
                self._baro = (self._baro[0], self._baro[1] - self.barometer_datum, self._baro[2])
        if magnetometer is not None:
            if config.magnetometer.date is None:
                raise InputError("--magnetometer needs [magnetometer] date (YYYY-MM-DD) for the "
                                 "World Magnetic Model's field")
            self._mag = self._magnetometer_samples(magnetometer)
            # the model's field at each reading, once (the fit, the misfit and the headings)
            self._mag_field_n = FieldAlongTrack(config.magnetometer.date, gnss,
                                                start_geodetic).along(self._mag[0])
            if config.magnetometer.hard_iron_std_b is not None:
                self.states += (magnetometer_state(self._start_hard_iron()),)
            self.magnetometer_misfit = calibration_misfit(
                self._mag[1], np.linalg.norm(self._mag_field_n, axis=1))

    def _barometer_means(self, data):
        """(time, height, sigma) of each BAROMETER_INTERVAL's mean reading."""
        slot = np.floor((data.time - self.t_start) / BAROMETER_INTERVAL + 1e-9)
        keep = data.time >= self.t_start - _TIME_EPS
        slot, time, height = slot[keep], data.time[keep], data.height[keep]
        if not slot.size:
            return np.empty(0), np.empty(0), np.empty(0)
        _, first, count = np.unique(slot, return_index=True, return_counts=True)
        sums_t = np.add.reduceat(time, first)
        sums_h = np.add.reduceat(height, first)
        return (sums_t / count, sums_h / count,
                self.config.barometer.sigma / np.sqrt(count))

    def _magnetometer_samples(self, data):
        """(time, calibrated m_b (T)) of the last reading of each MAGNETOMETER_INTERVAL."""
        keep = data.time >= self.t_start - _TIME_EPS
        time, raw = data.time[keep], data.mag_b[keep]
        slot = np.floor((time - self.t_start) / MAGNETOMETER_INTERVAL + 1e-9)
        last = np.flatnonzero(np.append(np.diff(slot) != 0, True)) if slot.size else slot
        last = last.astype(int)
        magnetometer = self.config.magnetometer
        calibrated = (raw[last] - magnetometer.hard_iron_b) @ magnetometer.soft_iron.T
        return time[last], calibrated

    def _start_hard_iron(self):
        """The MAG_HARD_IRON states' prior 1-sigma (3,) T: [magnetometer] hard_iron_std, or,
        where the readings' sphere fit (magnetometer_calibration.py) determines the hard iron
        better, the fit's sigma times FIT_SIGMA_FACTOR (at least START_SIGMA_FLOOR), the
        readings then corrected by the fit (the states start from it: self.hard_iron_fit_b),
        and by its horizontal soft iron S where the fit tells it from zero by 3 sigmas
        (calibration_fit; the readings S (m - g), the measurements' soft iron S A:
        self.soft_iron). Readings that fit far better with z negated (z_axis_up) get no fit.
        The fit takes every reading of the run, later ones too: the forward solution's start
        is a calibration made from the whole file."""
        magnetometer = self.config.magnetometer
        prior = np.asarray(magnetometer.hard_iron_std_b, float)
        time, m_b = self._mag
        field_n = self._mag_field_n
        norm_b = np.linalg.norm(field_n, axis=1)
        if z_axis_up(m_b, norm_b, field_n[:, 2]):
            self.z_axis_up = True              # no fit: the note says so
            return prior
        fit = calibration_fit(m_b, norm_b, field_n[:, 2])
        if fit is None:
            return prior
        h_b, sigma_b = fit.raw_axes(magnetometer.soft_iron)
        sigma_b = np.maximum(FIT_SIGMA_FACTOR * sigma_b, START_SIGMA_FLOOR)
        if not np.all(sigma_b < prior):
            return prior
        self.hard_iron_fit_b = h_b
        if fit.soft_iron_significant():
            # the soft iron's own 1-sigma is a heading error of up to |sigma_(e,f)| / 2 rad,
            # a field error across the horizontal field of about |B_NE| times that
            shape_sigma = float(np.hypot(fit.ellipticity_std, fit.skew_std))
            horizontal = float(np.median(np.hypot(field_n[:, 0], field_n[:, 1])))
            self.magnetometer_sigma = float(np.hypot(magnetometer.sigma,
                                                     horizontal * shape_sigma / 2.0))
            self.ellipticity_fit = (fit.ellipticity, fit.skew)
            self.soft_iron = fit.scale() @ magnetometer.soft_iron
            self._mag = (time, (m_b - fit.g) @ fit.scale().T)
        else:
            self._mag = (time, m_b - fit.g)
        return sigma_b

    def block(self, block) -> list:
        """The measurements with time in (the previous block's end, this block's end]."""
        lo, hi = self._cursor, float(block.time[-1])
        self._cursor = max(lo, hi)
        out = []
        if self.heading is not None:
            h = self.heading
            for i in _between(h.time, lo, hi):
                out.append(DualAntennaHeading(
                    float(h.time[i]), float(h.heading[i]), float(h.sigma_heading[i]),
                    self.config.heading.baseline_b,
                    None if h.pitch is None else float(h.pitch[i]),
                    None if h.sigma_pitch is None else float(h.sigma_pitch[i]),
                    index=int(h.rows[i]) if h.rows is not None else -1))
        if self.barometer is not None:
            time, height, sigma = self._baro
            out += [BarometerHeight(float(time[i]), float(height[i]), float(sigma[i]))
                    for i in _between(time, lo, hi)]
        if self.magnetometer is not None:
            time, m_b = self._mag
            out += [MagneticHeading(float(time[i]), m_b[i], self.magnetometer_sigma,
                                    self._mag_field_n[i],
                                    soft_iron=self.soft_iron)
                    for i in _between(time, lo, hi)]
        for m in out:
            self.epochs[m.kind] += 1
        out.sort(key=lambda m: m.time)
        return out


    def describe(self, updates, navigator=None) -> str:
        """The summary-line part: for each sensor given, its epochs applied by the filter and
        rejected by the innovation gate (of the `updates` log, navigator.UpdateLog), e.g.
        '; sensor updates: heading 300 applied (2 rejected), barometer 600 applied', the notes
        on them, and with the Navigator at the end the sensors' calibration states' estimates
        (the hard iron, the baseline's azimuth error) with their 1-sigma."""
        accepted = updates.column("accepted")
        parts, notes = [], []
        for kind, data in zip(SENSOR_KINDS, (self.heading, self.barometer, self.magnetometer)):
            if data is None:
                continue
            mine = updates.kind_mask(kind)
            applied = int(np.count_nonzero(accepted[mine]))
            rejected = int(np.count_nonzero(~accepted[mine]))
            parts.append(f"{kind} {applied} applied ({rejected} rejected)")
            if kind != "barometer" and applied >= rejected and applied:
                q_scale = float(updates.column("process_scale")[mine].max())
                if q_scale > Q_NOTE_SCALE:
                    notes.append(f"; Q's noise scale grew to x{q_scale:.3g} while the {kind} was "
                                 f"applied: it may disagree with the fixes by some degrees ("
                                 + ("the [heading] baseline's azimuth? `ins-gnss diagnose "
                                    "--heading` compares it with the course over ground)"
                                    if kind == "heading" else "its calibration?)"))
            if kind != "barometer" and rejected > applied:
                refused = np.flatnonzero(mine & ~accepted)
                angles = np.array([updates.innovation(int(k))[0] for k in refused])
                angles = angles[np.isfinite(angles)]        # (a non-finite innovation: NaN)
                if not angles.size:
                    continue
                dz = np.arctan2(np.mean(np.sin(angles)), np.mean(np.cos(angles))) / DEG
                notes.append(f"; the {kind} disagrees with the GNSS-aided attitude by a mean "
                             f"{dz:+.1f} deg at its rejected epochs: "
                             + ("the [heading] baseline, the antennas' order, or the [initial] "
                                "attitude's yaw?" if kind == "heading"
                                else "its calibration, a disturbed field, or the [initial] "
                                "attitude's yaw?"))
        return (("; sensor updates: " + ", ".join(parts) if parts else "") + "".join(notes)
                + self._magnetometer_note() + self._estimates(navigator))

    def _estimates(self, navigator) -> str:
        """'; magnetometer hard iron at the end (x, y, z) +- (..) uT; heading baseline azimuth
        error a +- s deg' for the calibration states the Navigator has, or ''. The hard iron is
        the one used at the end: [magnetometer] hard_iron + the fit's start + the state's."""
        if navigator is None:
            return ""
        layout, text = navigator.layout, ""
        if MAG_HARD_IRON not in layout and HEADING_AZIMUTH not in layout:
            return ""
        aux, variance = navigator.state.aux, np.diag(navigator.covariance)
        if MAG_HARD_IRON in layout:
            h = (self.config.magnetometer.hard_iron_b + aux[MAG_HARD_IRON]
                 + (0.0 if self.hard_iron_fit_b is None else self.hard_iron_fit_b))
            sigma = np.sqrt(variance[layout[MAG_HARD_IRON]])
            text += ("; magnetometer hard iron at the end ("
                     + ", ".join(f"{v / MICRO_TESLA:+.2f}" for v in h) + ") +- ("
                     + ", ".join(f"{v / MICRO_TESLA:.2f}" for v in sigma) + ") uT")
        if HEADING_AZIMUTH in layout:
            a, var = float(aux[HEADING_AZIMUTH][0]), float(variance[layout[HEADING_AZIMUTH]][0])
            text += (f"; heading baseline azimuth error at the end {a / DEG:+.2f} +- "
                     f"{math.sqrt(var) / DEG:.2f} deg")
        return text

    def _magnetometer_note(self) -> str:
        """The hard iron the states started from, and a calibration that does not fit."""
        text = ""
        if self.hard_iron_fit_b is not None:
            h = ", ".join(f"{v / MICRO_TESLA:+.2f}" for v in self.hard_iron_fit_b)
            text += f"; magnetometer hard iron started from the readings' sphere fit ({h}) uT"
            if self.ellipticity_fit is not None:
                text += (f", with a horizontal soft iron [[1 + e/2, f/2], [f/2, 1 - e/2]], "
                         f"e = {self.ellipticity_fit[0]:+.4f}, f = {self.ellipticity_fit[1]:+.4f}")
        if self.z_axis_up:
            text += ("; the magnetometer's readings fit the field far better with their z "
                     "negated: its z axis points up? (the file must be body FRD; no hard-iron "
                     "fit made)")
        misfit, sigma = self.magnetometer_misfit, self.config.magnetometer.sigma
        if misfit is not None and misfit > MISFIT_NOTE_FACTOR * sigma:
            text += (f"; the magnetometer's readings lie {misfit / MICRO_TESLA:.2g} uT (robust "
                     f"RMS) off the field model's magnitude, {misfit / sigma:.0f}x its sigma: a "
                     f"hard or soft iron the config lacks (hard_iron_std estimates the hard "
                     f"iron) or a local anomaly")
        return text


class FieldAlongTrack:
    """The field model's B_n (T, local NED) along the GNSS track (or at the start), evaluated
    every FIELD_MODEL_SPACING s and interpolated: it changes by ~0.01 deg per km."""

    def __init__(self, date, gnss, start_geodetic):
        from .magnetic_field import FieldModel
        model = FieldModel(date)
        if gnss is not None and len(gnss.time):
            knots = np.unique(np.concatenate((np.arange(gnss.time[0], gnss.time[-1],
                                                        FIELD_MODEL_SPACING), [gnss.time[-1]])))
            k = np.searchsorted(gnss.time, knots).clip(0, len(gnss.time) - 1)
            self._time = gnss.time[k]
            self._field = np.array([model.field_ned(gnss.lat[i], gnss.lon[i], gnss.height[i])
                                    for i in k])
        else:
            lat, lon, h = start_geodetic
            self._time = np.array([0.0])
            self._field = model.field_ned(lat, lon, h)[None]

    def along(self, times) -> np.ndarray:
        """B_n (n, 3) T at each of `times` (s)."""
        return np.column_stack([np.interp(times, self._time, self._field[:, i])
                                for i in range(3)])


def _between(time, lo, hi):
    return np.flatnonzero((time > lo + _TIME_EPS) & (time <= hi + _TIME_EPS))

