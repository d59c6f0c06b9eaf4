"""The protocol of the calibration states' figures (docs/validation.md, scripts/
calibration_figures.py, tests/integration/test_calibration_states.py): a simulated turning MEMS
car with RTK-grade fixes whose config starts from a wrong lever arm or IMU clock, run with the
lever-arm and clock-offset states, against the same run given the right values.

    case = car_case(seed)                    # the simulator's scenario (true lever arm LEVER_ARM_B)
    wrong = run(case, lever_arm=(0, 0, 0), lever_arm_std=0.5)        # lever arm from zero
    late = run(case, imu_shift=TRUE_TIME_OFFSET, time_offset_std=0.1)
    right = run(case)                        # the right values, no calibration state
    horizontal_rms(wrong, case) / horizontal_rms(right, case)

The clock case shifts the IMU's stamps: IMU time = GNSS time - imu_shift, so the true
[imu] time_offset is +imu_shift (IMU time + offset = GNSS time) and the config says 0.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import datafiles, evaluate, pipeline, simulate
from .config import parse_config
from .measurements.calibration import LEVER_ARM, TIME_OFFSET

# the car of the prototype measurements: 1 Hz RTK-grade fixes (2 cm, 4 cm, 2 cm/s)
CAR = dict(profile="car", imu_rate=100.0, gnss_rate=1.0, imu_errors="mems",
           gnss_sigma_h=0.02, gnss_sigma_v=0.04, gnss_sigma_vel=0.02)
LEVER_ARM_B = (0.5, 0.2, -1.0)      # m, body FRD: the simulator's true lever arm
TRUE_TIME_OFFSET = 0.05             # s: the IMU's stamps read this much early
SKIP = 60.0                         # s: convergence left out of the RMS


@dataclass
class Case:
    """A simulated scenario: the simulator's result and its truth table (truth.csv's columns)."""
    result: object
    truth: dict


def car_case(seed=1, duration=400.0, imu_errors="mems") -> Case:
    """The turning car (CAR; its IMU `imu_errors`, a preset name) over `duration` s with the
    true lever arm LEVER_ARM_B."""
    result = simulate.simulate(duration=duration, seed=seed, lever_arm_b=LEVER_ARM_B,
                               **dict(CAR, imu_errors=imu_errors))
    return Case(result, truth_table(result))


def truth_table(result) -> dict:
    """The truth columns write_scenario's truth.csv holds (time, lat, lon, height, vel_n..d,
    roll, pitch, yaw deg), from a simulate.simulate result, in memory."""
    t = result.truth
    s = t.states
    euler = t.euler_deg
    return {"time": t.time, "lat": t.lat_deg, "lon": t.lon_deg, "height": s.height,
            "vel_n": s.v_eb_n[:, 0], "vel_e": s.v_eb_n[:, 1], "vel_d": s.v_eb_n[:, 2],
            "roll": euler[:, 0], "pitch": euler[:, 1], "yaw": euler[:, 2]}


def config_document(case: Case, lever_arm=None, lever_arm_std=None, time_offset_std=0.0) -> dict:
    """The simulator's config document with [gnss] lever_arm replaced (None: the true one) and
    the calibration keys set (None / 0: no such state)."""
    doc = {k: dict(v) if isinstance(v, dict) else v for k, v in case.result.config.items()}
    if lever_arm is not None:
        doc["gnss"]["lever_arm"] = [float(x) for x in lever_arm]
    if lever_arm_std is not None:
        doc["gnss"]["lever_arm_std"] = [float(x) for x in np.broadcast_to(lever_arm_std, 3)]
    if time_offset_std:
        doc["imu"]["time_offset_std"] = float(time_offset_std)
    return doc


def solve(case: Case, lever_arm=None, lever_arm_std=None, time_offset_std=0.0, imu_shift=0.0,
          smooth=False):
    """(solution columns, RunSummary) of pipeline.navigate (smooth: smooth_navigate's) on the
    case's data, the config from config_document, the IMU's stamps moved back by imu_shift s
    (summary.navigator: the Navigator at the end, its covariance the filter's last P)."""
    config = parse_config(config_document(case, lever_arm, lever_arm_std, time_offset_std),
                          "calibration case")
    imu = case.result.imu
    if imu_shift:
        imu = datafiles.ImuData(imu.path, imu.time - imu_shift, imu.dtheta_b, imu.dv_b, imu.form)
    blocks = []
    if smooth:
        summary = pipeline.smooth_navigate(config, imu, case.result.gnss, blocks.append)
    else:
        summary = pipeline.navigate(config, imu, case.result.gnss, sink=blocks.append)
    return {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}, summary


def run(case: Case, **kwargs) -> dict:
    """The solution columns of solve(case, **kwargs)."""
    return solve(case, **kwargs)[0]


def calibration_nees(nav, true_lever_arm_b, true_time_offset) -> float:
    """e^T P^-1 e of the lever-arm and clock-offset states at the navigator's end (4 dof): e the
    truth minus the estimate (nav.lever_arm, nav.time_offset), P their block of the filter's
    covariance (nav.covariance)."""
    index = np.r_[nav.layout[LEVER_ARM], nav.layout[TIME_OFFSET]]
    P = nav.covariance[np.ix_(index, index)]
    e = np.concatenate((np.asarray(true_lever_arm_b, float) - nav.lever_arm,
                        [float(true_time_offset) - nav.time_offset]))
    return float(e @ np.linalg.solve(P, e))


def horizontal_rms(solution: dict, case: Case, skip=SKIP) -> float:
    """RMS (m) of the horizontal error against the truth after `skip` s (evaluate.align)."""
    sol, _ = evaluate.select_epochs(solution, skip)
    h = evaluate.align(sol, case.truth).mag["horizontal"]
    return float(np.sqrt(np.mean(h ** 2)))


def final(solution: dict, name: str) -> float:
    """The last row's value of a column."""
    return float(solution[name][-1])
