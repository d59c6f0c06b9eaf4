"""The IMU block sums every plausibility check on the IMU works on (plausibility.py,
imu_axes.py): sums over consecutive blocks of about BLOCK s in body axes, and the yaw rate about
the vertical and the lateral specific force from them, with the thresholds the turn checks share.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .datafiles import ImuData
from .units import DEG

BLOCK = 0.1                # s, block means of the IMU (all IMU tests work on these)
MIN_WINDOWS = 10
VERTICAL_WINDOW = 30.0     # s, the mean specific force taken as "up" (turns average out)
TURN_SPAN = 2.0            # s between course epochs
MIN_SPEED = 3.0            # m/s
MIN_TURN_RATE = 5.0 * DEG  # rad/s, and lateral specific force, for the speed test
MIN_LATERAL = 1.0          # m/s^2
MIN_TURNS = 5


@dataclass(frozen=True)
class _Blocks:
    """IMU sums over consecutive blocks of about BLOCK s, in body axes: end time (s), duration
    (s), angle increment (rad as given), velocity increment (m/s)."""
    time: np.ndarray
    dt: np.ndarray
    dtheta: np.ndarray
    dv: np.ndarray

    @property
    def f(self):                        # mean specific force, m/s^2
        return self.dv / self.dt[:, None]


def _blocks(imu: ImuData, C_imu_b=None) -> _Blocks:
    """Block sums (np.add.reduceat: no temporary the size of the log), rotated into the body
    frame with C_imu_b (sums rotate exactly)."""
    dt = np.diff(imu.time)
    step = max(1, int(round(BLOCK / float(np.median(dt))))) if dt.size else 1
    starts = np.arange(1, len(imu), step)       # row 0's interval start is unknown
    if starts.size < 2:
        return _Blocks(np.zeros(0), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))
    ends = np.append(starts[1:], len(imu)) - 1
    duration = imu.time[ends] - imu.time[starts - 1]
    dtheta = np.add.reduceat(imu.dtheta_b, starts, axis=0)
    dv = np.add.reduceat(imu.dv_b, starts, axis=0)
    if C_imu_b is not None:
        dtheta, dv = dtheta @ C_imu_b.T, dv @ C_imu_b.T
    return _Blocks(imu.time[ends], duration, dtheta, dv)


def _vertical_rates(b: _Blocks):
    """(yaw increment about the vertical per block (rad, as given), lateral specific force
    (m/s^2, positive to the right)): the vertical is the mean specific force over
    VERTICAL_WINDOW s (centripetal accelerations average out), down = -f_mean/|f_mean|,
    right = down x forward (body x)."""
    n = max(1, min(len(b.f), int(round(VERTICAL_WINDOW / BLOCK))))
    cum = np.concatenate((np.zeros((1, 3)), np.cumsum(b.dv, axis=0)))
    lo = np.clip(np.arange(len(b.f)) - n // 2, 0, len(b.f) - n)
    down = -(cum[lo + n] - cum[lo])
    down /= np.linalg.norm(down, axis=1, keepdims=True)
    right = np.cross(down, np.array([1.0, 0.0, 0.0]))
    right /= np.maximum(np.linalg.norm(right, axis=1, keepdims=True), 1e-9)
    return np.sum(b.dtheta * down, axis=1), np.sum(b.f * right, axis=1)
