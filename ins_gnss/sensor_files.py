"""The aiding-sensor files of `ins-gnss run`: dual-antenna heading, barometer and magnetometer
tables (CSV or Parquet, docs/formats.md), read, validated and converted to SI once, here.

    heading.csv        time,heading,sigma_heading[,pitch,sigma_pitch]   s, deg (azimuth of the
                       baseline primary -> secondary antenna, clockwise from true north)
    barometer.csv      time,pressure (Pa)  or  time,height (m, any datum)
    magnetometer.csv   time,mag_x,mag_y,mag_z                            s, uT (body FRD, raw)

Every error is one line naming the file, the row and the column (InputError).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import tables
from .datafiles import check_time
from .errors import InputError
from .units import DEG, MICRO_TESLA

HEADING_COLUMNS = ("time", "heading", "sigma_heading")
HEADING_PITCH_COLUMNS = ("pitch", "sigma_pitch")
BAROMETER_COLUMNS = ("time",)
MAGNETOMETER_COLUMNS = ("time", "mag_x", "mag_y", "mag_z")

PLAUSIBLE_PRESSURE = (5.0e3, 1.2e5)        # Pa: 20 km up to the deepest mine (hPa slip: x100)
PLAUSIBLE_HEIGHT = (-1.0e3, 5.0e4)         # m
MAX_HEADING_SIGMA = 90.0                   # deg
MAX_FIELD = 1000.0                         # uT: the Earth's field is 25-65 uT; nT or gauss slips


@dataclass
class HeadingData:
    """time (n,) s; heading, sigma_heading (n,) rad; pitch, sigma_pitch (n,) rad or None."""
    path: Path
    time: np.ndarray
    heading: np.ndarray
    sigma_heading: np.ndarray
    pitch: np.ndarray | None = None
    sigma_pitch: np.ndarray | None = None
    rows: np.ndarray | None = None

    def __len__(self):
        return len(self.time)


@dataclass
class BarometerData:
    """time (n,) s; height (n,) m: the file's height, or its pressure's ISA altitude
    (measurements.barometer.pressure_altitude); `source` says which the file gave."""
    path: Path
    time: np.ndarray
    height: np.ndarray
    source: str = "height"
    rows: np.ndarray | None = None

    def __len__(self):
        return len(self.time)


@dataclass
class MagnetometerData:
    """time (n,) s; mag_b (n, 3) T, body FRD, as the sensor gave it (calibration: [magnetometer]
    hard_iron, soft_iron)."""
    path: Path
    time: np.ndarray
    mag_b: np.ndarray
    rows: np.ndarray | None = None

    def __len__(self):
        return len(self.time)


def _read(path, required, optional, what):
    path = Path(path)
    table, line = tables.read_columns(path, required, optional, what)
    label = ((lambda i: f"data row {int(line[i])}") if tables.is_parquet(path)
             else (lambda i: f"row {int(line[i])}"))
    check_time(path, table["time"], rows=label)
    return path, table, line, label


def _refuse_outside(path, label, name, values, low, high, unit, hint):
    bad = np.flatnonzero(~((values >= low) & (values <= high)))
    if bad.size:
        raise InputError(f"{path}: {label(bad[0])}: {name} {float(values[bad[0]])!r} {unit} is "
                         f"outside [{low:g}, {high:g}] {unit} ({hint})")


def read_heading(path) -> HeadingData:
    """Read a dual-antenna heading table (module docstring); degrees become radians."""
    path, table, line, label = _read(path, HEADING_COLUMNS, HEADING_PITCH_COLUMNS, "heading")
    present = [c for c in HEADING_PITCH_COLUMNS if c in table]
    if len(present) == 1:
        raise InputError(f"{path}: has {present[0]} without "
                         f"{({'pitch', 'sigma_pitch'} - set(present)).pop()}: give both or neither")
    _refuse_outside(path, label, "heading", table["heading"], -360.0, 360.0, "deg",
                    "degrees clockwise from true north")
    for name in ("sigma_heading",) + (("sigma_pitch",) if present else ()):
        _refuse_outside(path, label, name, table[name], 1e-9, MAX_HEADING_SIGMA, "deg",
                        "a 1-sigma in degrees, > 0")
    if present:
        _refuse_outside(path, label, "pitch", table["pitch"], -90.0, 90.0, "deg",
                        "the baseline's elevation in degrees")
    return HeadingData(path, table["time"], table["heading"] * DEG, table["sigma_heading"] * DEG,
                       table["pitch"] * DEG if present else None,
                       table["sigma_pitch"] * DEG if present else None, line)


def read_barometer(path) -> BarometerData:
    """Read a barometer table: `time,pressure` (Pa, converted with the standard atmosphere) or
    `time,height` (m); one of the two, not both."""
    from .measurements.barometer import pressure_altitude

    path, table, line, label = _read(path, BAROMETER_COLUMNS, ("pressure", "height"), "barometer")
    given = [c for c in ("pressure", "height") if c in table]
    if len(given) != 1:
        raise InputError(f"{path}: a barometer table has a pressure (Pa) or a height (m) column, "
                         f"exactly one; found {given or 'neither'}")
    if given[0] == "pressure":
        _refuse_outside(path, label, "pressure", table["pressure"], *PLAUSIBLE_PRESSURE, "Pa",
                        "pascals: hPa or mbar x 100")
        return BarometerData(path, table["time"], pressure_altitude(table["pressure"]),
                             "pressure", line)
    _refuse_outside(path, label, "height", table["height"], *PLAUSIBLE_HEIGHT, "m", "metres")
    return BarometerData(path, table["time"], table["height"], "height", line)


def read_magnetometer(path) -> MagnetometerData:
    """Read a magnetometer table `time,mag_x,mag_y,mag_z` (uT, body FRD); uT become T."""
    path, table, line, label = _read(path, MAGNETOMETER_COLUMNS, (), "magnetometer")
    mag = np.column_stack([table[c] for c in MAGNETOMETER_COLUMNS[1:]])
    norm = np.linalg.norm(mag, axis=1)
    _refuse_outside(path, label, "|mag|", norm, 0.0, MAX_FIELD, "uT",
                    "micro-tesla: nT / 1000, gauss x 100")
    return MagnetometerData(path, table["time"], mag * MICRO_TESLA, line)
