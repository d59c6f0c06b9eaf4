"""The checks of the Navigator's push input: IMU values that are not finite, angular rates
beyond the file reader's bound (limits.MAX_PLAUSIBLE_RATE), the specific-force units check
of the first UNIT_CHECK_SAMPLES samples (the reader's, limits.specific_force_verdict), and a
measurement that is invalid, before the start or too late. Each raises ValueError with one
line naming the sample (or measurement), its time and the field; nothing is stored.
"""
from __future__ import annotations

import math

import numpy as np

from .limits import MAX_PLAUSIBLE_RATE, specific_force_verdict
from .measurements.base import fingerprint

UNIT_CHECK_SAMPLES = 200       # pushed samples whose median |f| the units check reads (1-2 s)
_TIME_EPS = 1e-9               # s: times closer than this are the same epoch


def refuse_imu(time, dtheta_b, dv_b):
    """ValueError naming the first sample with a value that is not finite.

    Parameters
    ----------
    time : ndarray (n,)
        s.
    dtheta_b, dv_b : ndarray (n, 3)
        rad, m/s.
    """
    for name, values in (("time", time), ("dtheta_b", dtheta_b), ("dv_b", dv_b)):
        bad = ~np.isfinite(values.reshape(len(time), -1)).all(axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            raise ValueError(f"IMU sample {k} (time {float(time[k])!r}): {name} is not "
                             f"finite ({np.asarray(values[k]).tolist()})")


def refuse_rate(time, dtheta_b, dt):
    """ValueError naming the sample and axis of the largest angular rate |dtheta_b| / dt
    (rad/s), the one beyond limits.MAX_PLAUSIBLE_RATE.

    Parameters
    ----------
    time, dt : ndarray (n,)
        s: the samples' end times and lengths.
    dtheta_b : ndarray (n, 3)
        rad.
    """
    rate = np.abs(dtheta_b) / dt[:, None]
    k, axis = np.unravel_index(int(np.argmax(rate)), rate.shape)
    raise ValueError(f"IMU sample {k} (time {float(time[k])!r}): dtheta_b[{axis}] is "
                     f"{float(dtheta_b[k, axis]):.4g} rad over {float(dt[k]):.4g} s, an "
                     f"angular rate of {float(rate[k, axis]):.4g} rad/s beyond "
                     f"{MAX_PLAUSIBLE_RATE:g} rad/s (deg instead of rad, or rates given as "
                     "increments?)")


class UnitCheck:
    """The IMU file reader's units check on pushed samples: the median specific force |f_ib_b|
    (m/s^2) of the first UNIT_CHECK_SAMPLES lies within limits.PLAUSIBLE_SPECIFIC_FORCE (about
    1 g for any vehicle on Earth). `pending` is False once the check has passed."""

    def __init__(self):
        self.first = []                # |f_ib_b| (m/s^2) of the samples seen so far

    @property
    def pending(self) -> bool:
        return self.first is not None

    @property
    def wanted(self) -> int:
        """How many more samples the check reads."""
        return UNIT_CHECK_SAMPLES - len(self.first)

    def add(self, f_norm):
        """The next samples' |f_ib_b| (m/s^2); ValueError (the samples not taken) when their
        median is far from 1 g once UNIT_CHECK_SAMPLES are in."""
        first = self.first + [float(f) for f in f_norm]
        if len(first) < UNIT_CHECK_SAMPLES:
            self.first = first
            return
        median = float(np.median(first))
        verdict = specific_force_verdict(median)
        if verdict is not None:
            raise ValueError(f"IMU samples 0-{UNIT_CHECK_SAMPLES - 1}: median specific force "
                             f"{median:.4g} m/s^2 is {verdict[0]}, wrong dv_b (or f_ib_b) "
                             f"units{verdict[1]}")
        self.first = None


def check_measurement(measurement, t0, latest_imu_time, max_latency, seen):
    """ValueError for a measurement that is invalid (its own validate()), whose time is not
    finite, before the navigation's start t0, or older than the IMU data by more than
    max_latency (s) unless it is a duplicate of one pushed before.

    Parameters
    ----------
    measurement : measurements.base.Measurement
    t0, latest_imu_time, max_latency : float
        s: the start, the latest pushed IMU time, [filter] max_latency.
    seen : container
        Fingerprints (measurements.base.fingerprint) of the measurements pushed so far.
    """
    validate = getattr(measurement, "validate", None)
    if validate is not None:
        validate()
    t = float(measurement.time)
    if not math.isfinite(t):
        raise ValueError(f"{measurement.kind} measurement: time must be finite, got {t!r}")
    if t < t0 - _TIME_EPS:
        raise ValueError(f"{measurement.kind} measurement at {t!r} is before the "
                         f"navigation's start ({t0!r})")
    late = latest_imu_time - t
    if late > max_latency + _TIME_EPS and fingerprint(measurement) not in seen:
        raise ValueError(f"{measurement.kind} measurement at {t!r} is {late:.3f} s older than "
                         f"the IMU data, more than [filter] max_latency = {max_latency} s")
