"""Dual-antenna heading, barometer and magnetometer readings on a simulated run, each from the
truth at the truth epochs every 1/rate s and from a random stream of its own (the IMU, GNSS and
odometer streams, and so their data, are unchanged by them).

    heading   = atan2(b_E, b_N) + sigma n,  pitch = atan2(-b_D, |b_NE|) + sigma_p n,
                b_n = C_b_n l_b (measurements/heading.py)
    height    = h + b + sigma n,  b first-order Gauss-Markov (bias_std, bias_corr_time), its
                start drawn from the stationary distribution; as pressure: the ISA pressure of
                that height (measurements/barometer.py inverted)
    mag_raw_b = A^-1 (C_b_n^T B_n) + h_b + sigma n,  B_n the World Magnetic Model's field along
                the track at the date (magnetic_field.py), so that [magnetometer] hard_iron = h_b,
                soft_iron = A calibrate it back: m_b = A (mag_raw_b - h_b)
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .. import datafiles
from ..errors import InputError
from ..measurements.barometer import (ISA_EXPONENT, ISA_LAPSE_RATE, ISA_SEA_LEVEL_PRESSURE,
                                      ISA_SEA_LEVEL_TEMPERATURE)
from ..sensor_files import BarometerData, HeadingData, MagnetometerData
from ..units import DEG
from .common import _finite, _vector3
from .data import SIMULATED_PATH
from .odometer import ODOMETER_STREAM
from .scenario_files import TIME_FORMAT

if TYPE_CHECKING:                                   # pragma: no cover
    from .result import SimulationResult

HEADING_STREAM = ODOMETER_STREAM + 1     # children of SeedSequence(seed) after the odometer's
BAROMETER_STREAM = ODOMETER_STREAM + 2
MAGNETOMETER_STREAM = ODOMETER_STREAM + 3
FIELD_MODEL_SPACING = 10.0               # s between field-model evaluations (interpolated)


def _stream(result, index):
    return np.random.default_rng(np.random.SeedSequence(result.seed).spawn(index + 1)[-1])


def _rows(result, rate, option):
    rate = _finite(f"{option[2:]} rate", rate, option, 0.0, low_open=True)
    time = result.truth.time
    truth_dt = float(np.median(np.diff(time)))
    step = int(round(1.0 / (rate * truth_dt)))
    if step < 1 or abs(step * rate * truth_dt - 1.0) > 1e-6:
        raise InputError(f"{option[2:]} rate ({option}): {rate:g} Hz must divide the truth rate "
                         f"{1.0 / truth_dt:g} Hz")
    return np.arange(0, time.size, step)


def simulate_heading(result: SimulationResult, rate=1.0, baseline_b=(1.0, 0.0, 0.0),
                     sigma_deg=0.1, sigma_pitch_deg=None) -> HeadingData:
    """Dual-antenna heading (and pitch, with sigma_pitch_deg) of the baseline l_b (m, body FRD,
    primary to secondary antenna), white noise of the given 1-sigmas (deg)."""
    rows = _rows(result, rate, "--heading-rate")
    baseline = np.array(_vector3("heading baseline", baseline_b, "--heading-baseline"))
    sigma = _finite("heading sigma", sigma_deg, "--heading-sigma", 0.0, 90.0, low_open=True) * DEG
    b_n = np.einsum("nij,j->ni", result.truth.states.C_b_n[rows], baseline)
    rng = _stream(result, HEADING_STREAM)
    heading = np.arctan2(b_n[:, 1], b_n[:, 0]) + sigma * rng.standard_normal(rows.size)
    heading = np.mod(heading, 2.0 * np.pi)
    pitch = sigma_pitch = None
    if sigma_pitch_deg is not None:
        sp = _finite("heading pitch sigma", sigma_pitch_deg, "--heading-sigma-pitch", 0.0, 90.0,
                     low_open=True) * DEG
        pitch = (np.arctan2(-b_n[:, 2], np.hypot(b_n[:, 0], b_n[:, 1]))
                 + sp * rng.standard_normal(rows.size))
        sigma_pitch = np.full(rows.size, sp)
    return HeadingData(SIMULATED_PATH, result.truth.time[rows], heading,
                       np.full(rows.size, sigma), pitch, sigma_pitch)


def isa_pressure(height_m):
    """The ISA troposphere's pressure (Pa) at pressure altitude h (m): barometer's inverse."""
    return ISA_SEA_LEVEL_PRESSURE * (1.0 - ISA_LAPSE_RATE * np.asarray(height_m, float)
                                     / ISA_SEA_LEVEL_TEMPERATURE) ** (1.0 / ISA_EXPONENT)


def simulate_barometer(result: SimulationResult, rate=10.0, sigma=0.3, bias_std=1.0,
                       bias_corr_time=3600.0, form="height", datum=0.0
                       ) -> tuple[BarometerData, np.ndarray]:
    """Barometer readings (height m, or form 'pressure' in Pa through the ISA) with white noise
    sigma (m), a Gauss-Markov bias (bias_std m, bias_corr_time s: 1 m over an hour is a slow
    weather change) and a constant datum offset (m); returns the data and the true bias (m)
    at each reading (the datum not included)."""
    rows = _rows(result, rate, "--barometer-rate")
    sigma = _finite("barometer sigma", sigma, "--barometer-sigma", 0.0, 100.0)
    bias_std = _finite("barometer bias", bias_std, "--barometer-bias-std", 0.0, 1000.0)
    tau = _finite("barometer bias time", bias_corr_time, "--barometer-bias-time", 0.0,
                  low_open=True)
    if form not in ("height", "pressure"):
        raise InputError(f"barometer form: 'height' or 'pressure', got {form!r}")
    time = result.truth.time[rows]
    rng = _stream(result, BAROMETER_STREAM)
    bias = np.empty(rows.size)
    bias[0] = bias_std * rng.standard_normal()
    phi = np.exp(-np.diff(time) / tau)
    drive = bias_std * np.sqrt(1.0 - phi ** 2) * rng.standard_normal(rows.size - 1)
    for k in range(1, rows.size):
        bias[k] = phi[k - 1] * bias[k - 1] + drive[k - 1]
    height = (result.truth.states.height[rows] + float(datum) + bias
              + sigma * rng.standard_normal(rows.size))
    if form == "pressure":
        return BarometerData(SIMULATED_PATH, time, height, "pressure"), bias
    return BarometerData(SIMULATED_PATH, time, height, "height"), bias


def simulate_magnetometer(result: SimulationResult, date, rate=10.0, sigma_ut=0.2,
                          hard_iron_ut=(0.0, 0.0, 0.0), soft_iron=None) -> MagnetometerData:
    """Raw magnetometer readings (T, body FRD) of the WMM field along the track at `date`, with
    hard iron h_b (uT), soft iron A (3x3; the calibration matrix, identity by default) and white
    noise sigma (uT) per axis."""
    from ..magnetic_field import FieldModel
    from ..units import MICRO_TESLA

    rows = _rows(result, rate, "--magnetometer-rate")
    sigma = _finite("magnetometer sigma", sigma_ut, "--magnetometer-sigma", 0.0, 100.0)
    hard = np.array(_vector3("hard iron", hard_iron_ut, "--magnetometer-hard-iron")) * MICRO_TESLA
    A = np.eye(3) if soft_iron is None else np.asarray(soft_iron, float).reshape(3, 3)
    model = FieldModel(date)
    s = result.truth.states
    time = result.truth.time
    knots = np.unique(np.concatenate((np.arange(time[0], time[-1], FIELD_MODEL_SPACING),
                                      [time[-1]])))
    k_rows = np.searchsorted(time, knots).clip(0, time.size - 1)
    field_knots = np.array([model.field_ned(s.lat[k] / DEG, s.lon[k] / DEG, s.height[k])
                            for k in k_rows])
    field_n = np.column_stack([np.interp(time[rows], time[k_rows], field_knots[:, i])
                               for i in range(3)])
    m_b = np.einsum("nji,nj->ni", s.C_b_n[rows], field_n)
    rng = _stream(result, MAGNETOMETER_STREAM)
    raw = np.linalg.solve(A, m_b.T).T + hard + sigma * MICRO_TESLA * rng.standard_normal(m_b.shape)
    return MagnetometerData(SIMULATED_PATH, time[rows], raw)


def add_sensor_keys(config: dict, sensors: dict, start_height_std=0.0) -> None:
    """Write the true figures of the simulated sensors into the config document (datasheet
    units, as docs/formats.md): `sensors` maps 'heading', 'barometer', 'magnetometer' to the
    keyword arguments their simulate_* function was given (the CLI's).

    [barometer] bias_std is the bias left once the run removes the datum at its start
    (sensor_aiding.py), whose offset is taken against the initial height: that height's error
    (`start_height_std`, m: the first fix's vertical 1-sigma) joins the true Gauss-Markov
    bias, bias_std = sqrt(bias_std_true^2 + start_height_std^2)."""
    if "heading" in sensors:
        config["heading"] = {"baseline": [float(v) for v in sensors["heading"]["baseline_b"]]}
    if "barometer" in sensors:
        b = sensors["barometer"]
        config["barometer"] = {"sigma": float(b["sigma"]),
                               "bias_std": float(np.hypot(b["bias_std"], start_height_std)),
                               "bias_corr_time": float(b["bias_corr_time"])}
    if "magnetometer" in sensors:
        m = sensors["magnetometer"]
        config["magnetometer"] = {"sigma": float(m["sigma_ut"]),
                                  "hard_iron": [float(v) for v in m["hard_iron_ut"]],
                                  "date": str(m["date"])}


def write_heading(path, data: HeadingData) -> None:
    """heading.csv as docs/formats.md gives it: degrees."""
    columns = {"time": data.time, "heading": data.heading / DEG,
               "sigma_heading": data.sigma_heading / DEG}
    if data.pitch is not None:
        columns.update(pitch=data.pitch / DEG, sigma_pitch=data.sigma_pitch / DEG)
    datafiles.write_table(path, columns, {"time": TIME_FORMAT} | {
        n: "%.9f" for n in columns if n != "time"})


def write_barometer(path, data: BarometerData) -> None:
    """barometer.csv: time,height (m) or time,pressure (Pa, the ISA pressure of the height)."""
    if data.source == "pressure":
        columns = {"time": data.time, "pressure": isa_pressure(data.height)}
    else:
        columns = {"time": data.time, "height": data.height}
    datafiles.write_table(path, columns, {"time": TIME_FORMAT, "pressure": "%.4f",
                                          "height": "%.4f"})


def write_magnetometer(path, data: MagnetometerData) -> None:
    """magnetometer.csv: time,mag_x,mag_y,mag_z in uT."""
    from ..units import MICRO_TESLA
    mag = data.mag_b / MICRO_TESLA
    datafiles.write_table(path, {"time": data.time, "mag_x": mag[:, 0], "mag_y": mag[:, 1],
                                 "mag_z": mag[:, 2]}, {"time": TIME_FORMAT, "mag_x": "%.6f",
                                                        "mag_y": "%.6f", "mag_z": "%.6f"})
