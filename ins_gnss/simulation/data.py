"""The simulator's data: datafiles' classes (datafiles.ImuData, datafiles.GnssData, datafiles.OdometerData, what the file
readers return) with the simulator's error-free values added.

A simulated result goes to pipeline.navigate, the Navigator or any reader of datafiles' classes as it
is (isinstance holds), and holds what reading back the files write_scenario writes would give:
the same columns (vel_ned None without GNSS velocity, sigma_ned and sigma_vel None without
sigmas), `path` SIMULATED_PATH. They are dataclasses (dataclasses.replace makes a changed copy)
compared by identity; part() and subset() give datafiles' plain classes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import datafiles

SIMULATED_PATH = "sim"          # the `path` of simulated data (there is no file)


@dataclass(eq=False, repr=False)
class SimulatedImu(datafiles.ImuData):
    """datafiles.ImuData of the simulator (form 'increments', rows at a constant interval dt s), with
    the error-free increments dtheta_true_b (N, 3) rad and dv_true_b (N, 3) m/s."""
    path: object
    time: np.ndarray
    dtheta_b: np.ndarray
    dv_b: np.ndarray
    form: str = "increments"
    dt: float = 0.0
    dtheta_true_b: np.ndarray | None = None
    dv_true_b: np.ndarray | None = None

    @property
    def gyro(self):
        """Mean measured angular rate over each interval, dtheta_b / dt (rad/s)."""
        return self.dtheta_b / self.dt

    @property
    def accel(self):
        """Mean measured specific force over each interval, dv_b / dt (m/s^2)."""
        return self.dv_b / self.dt


@dataclass(eq=False, repr=False)
class SimulatedGnss(datafiles.GnssData):
    """datafiles.GnssData of the simulator: the fixes at the antenna after the outages, as reported,
    with the true antenna position r_ta_t (M, 3) m and velocity v_ta_t (M, 3) m/s in t."""
    path: object
    time: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    height: np.ndarray
    sigma_ned: np.ndarray | None
    vel_ned: np.ndarray | None
    sigma_vel: np.ndarray | None
    rows: np.ndarray | None = None
    r_ta_t: np.ndarray | None = None
    v_ta_t: np.ndarray | None = None

    def __post_init__(self):
        if self.rows is None:                  # datafiles.GnssData's default: CSV lines from 2
            self.rows = np.arange(2, len(self.time) + 2)

    @property
    def has_velocity(self) -> bool:
        """Whether the fixes carry velocity (gnss.csv's vel_* columns)."""
        return self.vel_ned is not None

    @property
    def has_sigmas(self) -> bool:
        """Whether the fixes carry their sigmas (gnss.csv's sigma_* columns)."""
        return self.sigma_ned is not None

    @property
    def vel_n(self):
        """Deprecated alias of vel_ned (the simulator's name for it before it used datafiles' class)."""
        return self.vel_ned


@dataclass(eq=False, repr=False)
class SimulatedOdometer(datafiles.OdometerData):
    """datafiles.OdometerData of the simulator, with the true forward speed of the wheel point
    true_speed (k,) m/s and the scale error k (dimensionless: speed = (1 + k) true_speed +
    noise)."""
    path: object
    time: np.ndarray
    speed: np.ndarray
    rows: np.ndarray | None = None
    true_speed: np.ndarray | None = None
    scale_error: float = 0.0

    def __post_init__(self):
        if self.rows is None:                  # datafiles.OdometerData's default
            self.rows = np.arange(2, len(self.time) + 2)
