"""Barometric height with a Gauss-Markov bias state, a Measurement (measurements/base.py).

A barometer measures the pressure altitude of the IMU (its lever arm is neglected: a barometer
sits centimetres from the IMU and its noise is decimetres), offset from the ellipsoidal height
by a bias b that weather and the datum make slowly varying: first-order Gauss-Markov with
1-sigma `bias_std` (m) and correlation time `bias_corr_time` (s), the augmented state BARO_BIAS
(error_model.AugmentedState; its prior is its stationary sigma).

    z = h(r_tb_t) + b + noise,          dz = z - (h^ + b^)
    dh / d r_tb_t = -C_t^n[2, :]        (h = -down at the current position)
    dz / d b = 1

so H = [0 ... -C_t^n[2] ... 1] (docs/math.md, "Barometer"). Pressure p (Pa) becomes height
with the International Standard Atmosphere's troposphere (ICAO Doc 7488; U.S. Standard
Atmosphere 1976, below 11 km):

    h_p = (T_0 / L) (1 - (p / p_0)^(R* L / (g_0 M)))

T_0 = 288.15 K, L = 0.0065 K/m, p_0 = 101325 Pa, g_0 = 9.80665 m/s^2, M = 0.0289644 kg/mol,
R* = 8.3144598 J/(mol K). The datum of h_p is the standard atmosphere's, not the ellipsoid:
the bias state takes the difference, so any datum (or a height file) works.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..error_model import AugmentedState
from .base import finite_time, positive_sigma, widened
from .calibration import at_clock_offset

BARO_BIAS = "baro_bias"              # augmented state: barometer height bias b (m)

ISA_SEA_LEVEL_PRESSURE = 101325.0    # Pa, p_0
ISA_SEA_LEVEL_TEMPERATURE = 288.15   # K, T_0
ISA_LAPSE_RATE = 0.0065              # K/m, L (troposphere)
ISA_GRAVITY = 9.80665                # m/s^2, g_0
ISA_MOLAR_MASS = 0.0289644           # kg/mol, M (dry air)
ISA_GAS_CONSTANT = 8.3144598         # J/(mol K), R*
ISA_EXPONENT = ISA_GAS_CONSTANT * ISA_LAPSE_RATE / (ISA_GRAVITY * ISA_MOLAR_MASS)   # 0.190263
ISA_TROPOPAUSE = 11000.0             # m: the formula holds below it


def pressure_altitude(pressure_pa):
    """h_p (m) of pressure p (Pa) in the ISA troposphere (module docstring); arrays too."""
    p = np.asarray(pressure_pa, dtype=float)
    return (ISA_SEA_LEVEL_TEMPERATURE / ISA_LAPSE_RATE) * (
        1.0 - (p / ISA_SEA_LEVEL_PRESSURE) ** ISA_EXPONENT)


def barometer_state(bias_std, bias_corr_time) -> AugmentedState:
    """The BARO_BIAS block: 1 component, 1-sigma bias_std (m), correlation time (s)."""
    return AugmentedState(BARO_BIAS, 1, sigma=float(bias_std), tau=float(bias_corr_time))


@dataclass(frozen=True)
class BarometerHeight:
    """One barometer reading: time (s, IMU time base), height (m, any datum: the bias state
    takes it), sigma (m, 1-sigma of the reading's noise). Needs the BARO_BIAS state in the
    Navigator's layout (Navigator(states=(barometer_state(...),)))."""
    time: float
    height: float
    sigma: float
    index: int = -1
    kind = "barometer"
    informs_process_noise = False     # its errors move its own R's scale only (adaptive.py)

    def validate(self):
        finite_time("BarometerHeight", self.time)
        positive_sigma("BarometerHeight", "sigma", self.sigma, 1)
        if not np.isfinite(self.height):
            raise ValueError(f"BarometerHeight: height must be finite, got {self.height!r}")

    def innovation(self, state, imu):
        layout = imu.layout
        if BARO_BIAS not in layout:
            raise ValueError("BarometerHeight: the Navigator has no baro_bias state "
                             "(states=(barometer_state(...),))")
        lat, lon, h = imu.frame.to_geodetic(state.r_tb_t)
        bias = float(state.aux[BARO_BIAS][0])
        dz = np.array([self.height - (float(h) + bias)])
        H = np.zeros((1, layout.n))
        down_t = imu.frame.C_t_n(float(lat), float(lon))[2]
        H[0, layout["r"]] = -down_t
        H[0, layout[BARO_BIAS]] = 1.0
        dz, H = at_clock_offset(dz, H, state, layout,
                                lambda: np.array([-float(down_t @ state.v_tb_t)]))
        return dz, H, np.array([[float(self.sigma) ** 2]])

    def widen(self, P, dz, layout):
        """Gate recovery: a weather front or a datum step moved the bias; widen it by dz."""
        return widened(P, layout[BARO_BIAS], dz)
