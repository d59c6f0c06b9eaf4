"""Aiding measurements: the protocol every kind implements (base.py) and the kinds the package
ships (gnss.py; vehicle.py: NHC, zero velocity and angular rate, odometer). A user's own kind
needs only the protocol (see base.py)."""
from .base import ImuContext, Measurement
from .gnss import GnssObservation, GnssPosition, GnssVelocity, measurements_from
from .vehicle import NonHolonomic, Odometer, ZeroAngularRate, ZeroVelocity, vehicle_states

__all__ = ["ImuContext", "Measurement", "GnssObservation", "GnssPosition", "GnssVelocity",
           "measurements_from", "NonHolonomic", "Odometer", "ZeroAngularRate", "ZeroVelocity",
           "vehicle_states"]
