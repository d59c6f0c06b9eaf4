"""The Earth's main magnetic field at a place and date, from the World Magnetic Model.

The model's coefficients are not hand-coded here: pygeomag (an optional extra,
`pip install "ins_gnss[magnetometer]"`) evaluates the WMM (NOAA/NCEI and BGS, the model of
record for navigation; its 2025 epoch is valid 2025.0-2030.0). Its output is the field in local
NED (north X, east Y, down Z) in nT at geodetic latitude, longitude (deg) and height above the
ellipsoid (km); here SI: tesla, metres.
"""
from __future__ import annotations

import datetime as _dt
import math

import numpy as np

from .errors import InputError
from .units import NANO_TESLA

M_PER_KM = 1000.0


def decimal_year(date) -> float:
    """A date (datetime.date, or 'YYYY-MM-DD') as the decimal year the WMM takes."""
    if isinstance(date, str):
        try:
            date = _dt.date.fromisoformat(date)
        except ValueError:
            raise InputError(f"magnetometer date {date!r}: expected YYYY-MM-DD") from None
    start = _dt.date(date.year, 1, 1)
    days = (_dt.date(date.year + 1, 1, 1) - start).days
    return date.year + (date.toordinal() - start.toordinal()) / days


class FieldModel:
    """The WMM at one date: field_ned(lat_deg, lon_deg, height_m) -> (3,) T in local NED."""

    def __init__(self, date):
        try:
            from pygeomag import GeoMag
        except ImportError:
            raise InputError('the magnetometer needs pygeomag (an optional extra): '
                             'pip install "ins_gnss[magnetometer]"') from None
        self.year = decimal_year(date)
        self._model = GeoMag()

    def field_ned(self, lat_deg, lon_deg, height_m) -> np.ndarray:
        r = self._model.calculate(glat=float(lat_deg), glon=float(lon_deg),
                                  alt=float(height_m) / M_PER_KM, time=self.year,
                                  allow_date_outside_lifespan=True)
        return np.array([r.x, r.y, r.z]) * NANO_TESLA

    def declination(self, lat_deg, lon_deg, height_m) -> float:
        """rad, east of true north positive."""
        b = self.field_ned(lat_deg, lon_deg, height_m)
        return math.atan2(b[1], b[0])
