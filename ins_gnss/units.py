"""Units: one definition of each conversion factor the package uses. SI inside the package.

Each constant is the SI value of one of the named unit, so that ``x * DEG_PER_HOUR`` turns a
figure in deg/h into rad/s and ``x / MILLI_G`` turns m/s^2 into mg. The expressions are the
ones the modules used before they imported them from here: the values are the same floats, bit
for bit (``180.0 / np.pi * 60.0`` is not ``1.0 / DEG_PER_ROOT_HOUR`` to the last bit, so
RAD_TO_DEG_PER_ROOT_HOUR keeps its own expression).
"""
from __future__ import annotations

import math

# angles and angular rates
DEG = math.pi / 180.0                            # rad per deg
RAD_TO_DEG = 1.0 / DEG                           # deg per rad (57.2958)
DEG_PER_S = DEG                                  # rad/s per deg/s
DEG_PER_HOUR = math.pi / 180.0 / 3600.0          # rad/s per deg/h
DEG_PER_ROOT_HOUR = math.pi / 180.0 / 60.0       # rad/sqrt(s) per deg/sqrt(h)
RAD_TO_DEG_PER_ROOT_HOUR = 180.0 / math.pi * 60.0    # deg/sqrt(h) per rad/sqrt(s)

# gravity and specific force
STANDARD_GRAVITY = 9.80665                       # m/s^2 per g (standard gravity, g_n)
MILLI_G = 9.80665e-3                             # m/s^2 per mg
MICRO_G = 9.80665e-6                             # m/s^2 per ug

# velocity random walk, speed
M_PER_S_PER_ROOT_HOUR = 1.0 / 60.0               # m/s/sqrt(s) per m/s/sqrt(h)
KNOT = 1852.0 / 3600.0                           # m/s per knot (international nautical mile / h)

# ratios
PPM = 1e-6                                       # dimensionless per ppm

# magnetic flux density
MICRO_TESLA = 1e-6                               # T per uT (magnetometer files)
NANO_TESLA = 1e-9                                # T per nT (the World Magnetic Model's unit)
