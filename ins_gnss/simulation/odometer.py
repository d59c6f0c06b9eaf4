"""The odometer on a simulated run: the wheel point's forward speed, scaled, with noise."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .data import SIMULATED_PATH, SimulatedOdometer
from ..errors import InputError
from .common import SEED_STREAMS, _finite, _vector3
from .imu_errors import PPM
from .truth import _mtv

if TYPE_CHECKING:                                   # pragma: no cover
    from .result import SimulationResult

ODOMETER_STREAM = len(SEED_STREAMS)     # the odometer's own child of SeedSequence(seed)


def simulate_odometer(result: SimulationResult, rate=10.0, lever_arm_b=(0.0, 0.0, 0.0),
                      scale_error=5000.0, sigma=0.05) -> SimulatedOdometer:
    """An odometer on a simulated run: the forward speed (body x) of the wheel point at
    lever_arm_b (m, body FRD from the IMU),

        u_x = [C_t_b v_tb_t + omega_tb_b x l_b]_x,     speed = (1 + k) u_x + sigma n

    at the truth epochs every 1/rate s (rate Hz must divide the truth rate), k = scale_error
    (ppm), white noise sigma (m/s) from the seed's own random stream (the other streams, and so
    the IMU and GNSS, are unchanged). The simulated vehicle's body point moves along its x axis
    (it does not slip: scenarios.py), like a rear axle, so lever_arm_b = 0 is that axle. A
    wheel at rest (|u_x| < 1 mm/s) reads 0 exactly, as an encoder without ticks does."""
    rate = _finite("odometer rate", rate, "--odometer-rate", 0.0, low_open=True)
    scale = _finite("odometer scale error", scale_error, "--odometer-scale", -1e5, 1e5) * PPM
    sigma = _finite("odometer sigma", sigma, "--odometer-sigma", 0.0, 100.0)
    lever = np.array(_vector3("odometer lever arm", lever_arm_b, "--odometer-lever-arm"))
    truth = result.truth
    truth_dt = float(np.median(np.diff(truth.time)))
    step = int(round(1.0 / (rate * truth_dt)))
    if step < 1 or abs(step * rate * truth_dt - 1.0) > 1e-6:
        raise InputError(f"odometer rate (--odometer-rate): {rate:g} Hz must divide the truth "
                         f"rate {1.0 / truth_dt:g} Hz")
    rows = np.arange(0, truth.time.size, step)
    s = truth.states
    u_b = _mtv(s.C_b_t[rows], s.v_tb_t[rows]) + np.cross(s.omega_tb_b[rows], lever)
    rng = np.random.default_rng(np.random.SeedSequence(result.seed).spawn(ODOMETER_STREAM + 1)[-1])
    noise = sigma * rng.standard_normal(rows.size) * (np.abs(u_b[:, 0]) >= 1e-3)
    speed = (1.0 + scale) * u_b[:, 0] + noise
    return SimulatedOdometer(SIMULATED_PATH, truth.time[rows], speed, true_speed=u_b[:, 0],
                             scale_error=scale)
