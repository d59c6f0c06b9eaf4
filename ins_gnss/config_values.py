"""The checks each config value passes before it is converted to SI (config.parse_config): its
type (number, 3-vector, 3x3 matrix, date, boolean), its sign, and bounds far beyond any sensor
or receiver, so that a unit slip is refused by name instead of overflowing the covariance.
config_docs.py reads the sets below to write docs/configuration.md's rules."""
from __future__ import annotations

import math

import numpy as np

from .errors import InputError

_VECTORS = {"mounting", "lever_arm", "attitude", "attitude_std", "velocity", "velocity_std", "origin",
            "nhc_lever_arm", "odometer_lever_arm", "lever_arm_std", "baseline", "hard_iron",
            "hard_iron_std"}
_NON_NEGATIVE = {"gyro_arw", "accel_vrw", "gyro_bias_std", "accel_bias_std",
                 "gyro_bias_instability", "accel_bias_instability", "position_std",
                 "accel_scale_factor_std", "gyro_scale_factor_std", "gate_recovery_time",
                 "max_latency", "accel_misalignment_std", "gyro_misalignment_std",
                 "correlation_time", "nhc_mounting_std", "odometer_scale_std",
                 "gyro_arw_per_vibration", "time_offset_std", "azimuth_std"}
# Upper bounds (config units) far beyond any inertial sensor or receiver, so that a value off by
# orders of magnitude (a unit slip, 1e30) is refused by name instead of overflowing the
# covariance: white noise 10 deg/s/sqrt(Hz) and 10 m/s^2/sqrt(Hz) (the worst MEMS: ~0.05 and
# ~0.003), biases 100 deg/s and 2 g, scale factors 100 %, misalignment 0.1 rad (5.7 deg).
_PLAUSIBLE_MAX = {
    "gyro_arw": (600.0, "deg/sqrt(h)"), "accel_vrw": (600.0, "m/s/sqrt(h)"),
    "gyro_bias_std": (360000.0, "deg/h"), "gyro_bias_instability": (360000.0, "deg/h"),
    "accel_bias_std": (2000.0, "mg"), "accel_bias_instability": (2000.0, "mg"),
    "gyro_scale_factor_std": (1.0e6, "ppm"), "accel_scale_factor_std": (1.0e6, "ppm"),
    "gyro_misalignment_std": (1.0e5, "ppm"), "accel_misalignment_std": (1.0e5, "ppm"),
    "gyro_arw_per_vibration": (100.0, "deg/sqrt(h) per deg/s"),
    "sigma_horizontal": (1.0e5, "m"), "sigma_vertical": (1.0e5, "m"),
    "sigma_velocity": (1000.0, "m/s"),
    "bias_std": (1.0e4, "m"), "sigma": (1.0e4, "m or uT"), "azimuth_std": (180.0, "deg"),
}
MAX_SIGMA_SCALE = 1000.0         # [gnss] sigma_scale: beyond this a unit slip, not a receiver
MAX_TIME_OFFSET_STD = 0.5        # s: [imu] time_offset_std (r(t - tau) ~ r - v tau holds to
                                 # a tau^2 / 2 of 0.1 m at 0.5 s and 0.8 m/s^2)
MAX_HARD_IRON = 1000.0           # uT: [magnetometer] hard_iron (sensor_files.MAX_FIELD)
_POSITIVE = {"quality_position_std", "max_gap", "gate_probability", "bias_corr_time", "sigma_horizontal", "sigma_vertical", "sigma_velocity",
             "sigma_scale", "covariance_interval", "nhc_std", "odometer_std", "sigma", "bias_std",
             "bias_corr_time"}


def number(value, where):
    """A finite int or float (not a bool) as a float, else InputError naming `where`."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def validated(key: str, value, default, where: str):
    """A config key's TOML value checked and returned (vectors as arrays, matrices as lists of
    rows, a whole-number key as int, the rest as float), its schema default telling a boolean
    key; InputError with `where` (the file and key) and what is wrong otherwise."""
    if key == "soft_iron":
        rows = value if isinstance(value, list) and len(value) == 3 else None
        if rows is None or not all(isinstance(r, list) and len(r) == 3 for r in rows):
            raise InputError(f"{where}: expected a 3x3 matrix [[a, b, c], [d, e, f], [g, h, i]], "
                             f"got {value!r}")
        matrix = np.array([[number(v, where) for v in r] for r in rows])
        if not np.linalg.det(matrix) > 0.1:
            raise InputError(f"{where}: a calibration matrix near the identity (det > 0.1), "
                             f"got det {np.linalg.det(matrix):.3g}")
        return [list(map(float, r)) for r in matrix]
    if key == "date":
        text = value.isoformat() if hasattr(value, "isoformat") else value
        try:
            import datetime
            datetime.date.fromisoformat(str(text))
        except ValueError:
            raise InputError(f"{where}: a date YYYY-MM-DD, got {value!r}") from None
        return str(text)
    if key in _VECTORS:
        if not isinstance(value, list) or len(value) != 3:
            raise InputError(f"{where}: expected a list of 3 numbers, got {value!r}")
        vec = np.array([number(v, where) for v in value])
        if key.endswith("_std") and np.any(vec <= 0):
            raise InputError(f"{where}: standard deviations must be > 0, got {value!r}")
        if key.startswith("hard_iron") and np.max(np.abs(vec)) > MAX_HARD_IRON:
            what = "a hard-iron sigma" if key.endswith("_std") else "a hard-iron offset"
            raise InputError(f"{where}: {what} within {MAX_HARD_IRON:g} uT (the readings are "
                             f"bounded there: nT / 1000?), got {value!r}")
        if key == "baseline" and np.hypot(vec[0], vec[1]) < 0.05:
            raise InputError(f"{where}: a baseline with at least 0.05 m across the body's x-y "
                             f"plane (m, body FRD), got {value!r}")
        if key == "origin" and not (-90.0 <= vec[0] <= 90.0 and -180.0 <= vec[1] <= 360.0):
            raise InputError(f"{where}: latitude/longitude out of range (degrees?), got {value!r}")
        return vec
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise InputError(f"{where}: expected true or false, got {value!r}")
        return value
    x = number(value, where)
    if key == "correlated_fraction" and not 0.0 <= x <= 1.0:
        raise InputError(f"{where}: a share of the variance in [0, 1], got {value!r}")
    if key == "time_offset_std" and x > MAX_TIME_OFFSET_STD:
        raise InputError(f"{where}: a clock-offset prior within {MAX_TIME_OFFSET_STD:g} s (the "
                         f"state's model is first order in the offset: measure a larger one "
                         f"with ins-gnss diagnose and give it as time_offset), got {value!r}")
    if key == "time_offset" and abs(x) > 10.0:
        raise InputError(f"{where}: an IMU clock offset in s within [-10, 10], got {value!r}")
    if key == "velocity_latency" and abs(x) > 1.0:
        raise InputError(f"{where}: a latency in s within [-1, 1], got {value!r}")
    if key == "sigma_scale" and x > MAX_SIGMA_SCALE:
        raise InputError(f"{where}: a factor on the fixes' sigmas in (0, {MAX_SIGMA_SCALE:g}], "
                         f"got {value!r}")
    if key == "gate_probability" and x > 1.0:
        raise InputError(f"{where}: a probability in (0, 1], got {value!r}")
    if key == "gate_max_rejections":
        if x != int(x) or x < 0:
            raise InputError(f"{where}: a whole number >= 0, got {value!r}")
        return int(x)
    if key in _NON_NEGATIVE and x < 0:
        raise InputError(f"{where}: must be >= 0, got {value!r}")
    if key in _POSITIVE and x <= 0:
        raise InputError(f"{where}: must be > 0, got {value!r}")
    if key in _PLAUSIBLE_MAX and x > _PLAUSIBLE_MAX[key][0]:
        limit, unit = _PLAUSIBLE_MAX[key]
        raise InputError(f"{where}: {value!r} {unit} is beyond any sensor (at most {limit:g} "
                         f"{unit}); check the units")
    return x
