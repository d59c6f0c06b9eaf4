"""The aiding sensors' scoring protocol, shared by tests/integration/test_sensor_aiding.py and
scripts/sensor_figures.py (docs/validation.md, "Aiding sensors"): seeded simulations navigated
with and without each sensor through pipeline.navigate.

    heading_case(seed)        consumer-IMU robot (300 s, IMU 100 Hz, fixes 1 Hz): yaw RMS (deg)
                              without / with a 1 Hz dual-antenna heading (0.1 deg, 1 m baseline)
    barometer_case(seed, imu) car (400 s, GNSS withheld 60 s from 200 s): the vertical drift
                              max |e(t) - e(t0)| (m) of the height error inside the outage
                              without / with a 10 Hz barometer (ISA pressure, 0.3 m noise, 1 m
                              Gauss-Markov bias of 1 h, 30 m datum)
    magnetometer_case(seed)   the robot, fixes without velocity: yaw RMS (deg) without / with a
                              10 Hz magnetometer (0.2 uT, the WMM at MAGNETOMETER_DATE)
    wrong_baseline_case(seed) the heading with its baseline configured the wrong way round
    heading_clock_case(seed)  the heading with the IMU's stamps 50 ms early, the clock state on
    azimuth_case(seed)        a MEMS car's heading with its baseline configured 10 deg off,
                              with and without [heading] azimuth_std
    hard_iron_case(seed)      the same magnetometer with a 20 uT hard iron the config lacks:
                              as configured, and with [magnetometer] hard_iron_std

Each returns {"without", "with", "nees"}: nees the squared error over the solution's variance
(yaw_std^2 or pos_std_d^2) with the sensor, at one epoch every NEES_SPACING s after NEES_SKIP s.
"""
from __future__ import annotations

from copy import deepcopy

import numpy as np
from scipy import stats

from . import simulate
from .config import parse_config
from .protocols import solution_columns
from .simulation import aiding_sensors

NEES_SPACING = 10.0        # s between the epochs of the NEES mean
NEES_SKIP = 30.0           # s after the start left out (the initial yaw sigma of 5 deg)
MAGNETOMETER_DATE = "2026-06-01"
OUTAGE = (200.0, 60.0)     # s after the start, s
BARO_CONFIG_SIGMA = 0.5   # m, [barometer] sigma (the readings have 0.3 m)
# m, [barometer] bias_std: the 1 m bias and the start height's error (the first fix's 3 m
# vertical sigma), which the datum removed at the start carries (sensor_aiding.py)
BARO_CONFIG_BIAS_STD = float(np.hypot(1.0, 3.0))


def robot(seed, gnss_velocity=True):
    """The consumer-IMU robot: simulate profile robot, 300 s, IMU 100 Hz, fixes 1 Hz."""
    return simulate.simulate(profile="robot", duration=300, imu_rate=100, gnss_rate=1,
                             imu_errors="consumer", seed=seed, gnss_velocity=gnss_velocity)


def car(seed, imu):
    """The car with `imu` errors (a preset name): 400 s, IMU 100 Hz, fixes 1 Hz, OUTAGE."""
    return simulate.simulate(profile="car", duration=400, imu_rate=100, gnss_rate=1,
                             imu_errors=imu, seed=seed, outages=[OUTAGE])


def navigate(result, sections=None, imu=None, **sensors):
    """pipeline.navigate on a simulated result (its config with `sections` added; `imu` in
    place of result.imu, e.g. its stamps shifted); the solution as columns, time-aligned
    with result.truth (both at every IMU epoch; a row past the truth's end takes its last),
    and the run summary."""
    document = deepcopy(result.config)
    document.update(sections or {})
    sol, summary = solution_columns(parse_config(document, "sim"),
                                    result.imu if imu is None else imu, result.gnss, **sensors)
    rows = np.searchsorted(result.truth.time, sol["time"] - 1e-6).clip(
        0, result.truth.time.size - 1)
    return sol, rows, summary


def robot_heading(result):
    """The cases' dual-antenna heading of `result`: 1 Hz, 0.1 deg, baseline (1, 0, 0) m."""
    return aiding_sensors.simulate_heading(result, rate=1.0, baseline_b=(1.0, 0.0, 0.0),
                                           sigma_deg=0.1)


def _rms(x):
    return float(np.sqrt(np.mean(np.asarray(x) ** 2)))


def yaw_errors(result, sol, rows):
    """(time s, yaw error deg wrapped to +-180, yaw_std deg)."""
    truth_yaw = result.truth.euler_deg[rows, 2]
    err = (sol["yaw"] - truth_yaw + 180.0) % 360.0 - 180.0
    return sol["time"], err, sol["yaw_std"]


def nees_samples(time, err, std, t_start):
    """(err / std)^2 at one epoch every NEES_SPACING s from NEES_SKIP s after t_start."""
    picks = np.searchsorted(time, np.arange(t_start + NEES_SKIP, time[-1], NEES_SPACING))
    picks = picks[picks < time.size]
    return (err[picks] / std[picks]) ** 2


def chi2_interval(n, dof=1, probability=0.95):
    """The two-sided interval of the mean of n chi-square(dof) / dof draws."""
    tail = (1.0 - probability) / 2.0
    return (stats.chi2.ppf(tail, n * dof) / n, stats.chi2.ppf(1.0 - tail, n * dof) / n)


def _yaw_without_and_with(result, sensors, sections):
    """Yaw RMS (deg) of the run without and with `sensors` (navigate's keywords; `sections` the
    config sections they need), and the yaw NEES samples with them."""
    out = {}
    for name, given, config in (("without", {}, {}), ("with", sensors, sections)):
        sol, rows, _ = navigate(result, config, **given)
        t, err, std = yaw_errors(result, sol, rows)
        out[name] = _rms(err)
        if name == "with":
            out["nees"] = nees_samples(t, err, std, result.t0)
    return out


def heading_case(seed):
    """The robot without and with the dual-antenna heading.

    Parameters
    ----------
    seed : int
        The simulation's seed.

    Returns
    -------
    dict
        "without", "with": yaw RMS (deg); "nees": the yaw NEES samples with the heading.
    """
    result = robot(seed)
    heading = robot_heading(result)
    return _yaw_without_and_with(result, {"heading": heading},
                                 {"heading": {"baseline": [1.0, 0.0, 0.0]}})


def magnetometer_case(seed):
    """The robot (fixes without velocity) without and with the magnetometer.

    Parameters
    ----------
    seed : int
        The simulation's seed.

    Returns
    -------
    dict
        "without", "with": yaw RMS (deg); "nees": the yaw NEES samples with the magnetometer.
    """
    result = robot(seed, gnss_velocity=False)
    mag = aiding_sensors.simulate_magnetometer(result, MAGNETOMETER_DATE, rate=10.0,
                                               sigma_ut=0.2)
    return _yaw_without_and_with(result, {"magnetometer": mag},
                                 {"magnetometer": {"date": MAGNETOMETER_DATE, "sigma": 0.2}})


def wrong_baseline_case(seed, configured=(-1.0, 0.0, 0.0)):
    """The robot of heading_case with [heading] baseline = `configured` while the antennas'
    baseline is (1, 0, 0) m (the default configured: the antennas' order swapped).

    Parameters
    ----------
    seed : int
        The simulation's seed.
    configured : 3 floats
        The [heading] baseline the config gives (m, body FRD).

    Returns
    -------
    dict
        "without", "with": yaw RMS (deg); "recoveries": the run's gate recoveries with the
        heading; "summary": its sensor part of the summary line.
    """
    result = robot(seed)
    heading = robot_heading(result)
    out = {}
    for name, sensors, sections in (("without", {}, {}),
                                    ("with", {"heading": heading},
                                     {"heading": {"baseline": [float(v) for v in configured]}})):
        sol, rows, summary = navigate(result, sections, **sensors)
        out[name] = _rms(yaw_errors(result, sol, rows)[1])
    out["recoveries"] = summary.navigator.recoveries
    out["summary"] = summary.sensors.describe(summary.navigator.updates)
    return out


AZIMUTH_ERROR_BASELINE = (1.0, 0.176, 0.0)   # m: configured 10 deg off the antennas' (1, 0, 0)


def azimuth_case(seed, configured=AZIMUTH_ERROR_BASELINE, azimuth_std_deg=20.0):
    """The MEMS car (400 s, fixes 1 Hz with velocity) with a 1 Hz dual-antenna heading (0.1
    deg) whose baseline the config gives `configured` (10 deg off the antennas' (1, 0, 0)):
    without the heading, with it as configured, and with [heading] azimuth_std.

    Parameters
    ----------
    seed : int
        The simulation's seed.
    configured : 3 floats
        The [heading] baseline of the config (m, body FRD).
    azimuth_std_deg : float
        [heading] azimuth_std of the third run (deg).

    Returns
    -------
    dict
        "without", "configured", "with": yaw RMS after 100 s (deg); "alpha_configured",
        "alpha_with": Q's learnt scale; "azimuth", "azimuth_std": the third run's estimate of
        the azimuth error and its 1-sigma (deg); "truth": the true azimuth error (deg).
    """
    from .measurements.heading import HEADING_AZIMUTH

    result = simulate.simulate(profile="car", duration=400, imu_rate=100, gnss_rate=1,
                               imu_errors="mems", seed=seed)
    heading = robot_heading(result)
    baseline = [float(v) for v in configured]
    out = {"truth": -float(np.degrees(np.arctan2(baseline[1], baseline[0])))}
    for name, sensors, section in (
            ("without", {}, {}),
            ("configured", {"heading": heading}, {"heading": {"baseline": baseline}}),
            ("with", {"heading": heading}, {"heading": {"baseline": baseline,
                                                        "azimuth_std": azimuth_std_deg}})):
        sol, rows, summary = navigate(result, section, **sensors)
        t, err, _ = yaw_errors(result, sol, rows)
        late = t > t[0] + 100.0
        out[name] = _rms(err[late])
        nav = summary.navigator
        out[f"alpha_{name}"] = nav.gate.scales.alpha
        if name == "configured":
            out["summary"] = summary.sensors.describe(nav.updates)
        if name == "with":
            i = nav.layout[HEADING_AZIMUTH]
            out["azimuth"] = float(np.degrees(nav.state.aux[HEADING_AZIMUTH][0]))
            out["azimuth_std"] = float(np.degrees(np.sqrt(nav.covariance[i, i][0, 0])))
    return out


def heading_clock_case(seed, imu_shift=0.05, time_offset_std=0.1):
    """The robot of heading_case, its IMU stamps `imu_shift` s early (the heading and the fixes
    on the GNSS clock), navigated with [imu] time_offset_std: the heading predicted at the
    engine's t - tau^ (measurements/calibration.at_clock_offset).

    Parameters
    ----------
    seed : int
        The simulation's seed.
    imu_shift : float
        s: how early the IMU's stamps read.
    time_offset_std : float
        s: [imu] time_offset_std.

    Returns
    -------
    dict
        "yaw": yaw RMS (deg); "tau", "tau_std": the clock offset's last estimate and 1-sigma (s).
    """
    from .datafiles import ImuData

    result = robot(seed)
    imu = result.imu
    sol, rows, _ = navigate(
        result, {"heading": {"baseline": [1.0, 0.0, 0.0]},
                 "imu": dict(result.config["imu"], time_offset_std=float(time_offset_std))},
        imu=ImuData(imu.path, imu.time - imu_shift, imu.dtheta_b, imu.dv_b, imu.form),
        heading=robot_heading(result))
    return {"yaw": _rms(yaw_errors(result, sol, rows)[1]), "tau": float(sol["time_offset"][-1]),
            "tau_std": float(sol["time_offset_std"][-1])}


HARD_IRON_UT = (20.0, 0.0, 0.0)      # uT: about the robot's horizontal field (19 uT)
HARD_IRON_STD_UT = 30.0              # uT: [magnetometer] hard_iron_std of the user who
                                     # does not know the magnetometer's calibration


def hard_iron_case(seed, hard_iron_ut=HARD_IRON_UT, soft_iron=None):
    """The robot (fixes without velocity) with a magnetometer whose hard iron the config
    lacks ([magnetometer] hard_iron = 0): without the magnetometer, with it as configured, and
    with [magnetometer] hard_iron_std = HARD_IRON_STD_UT (the states, from the sphere fit).

    Parameters
    ----------
    seed : int
        The simulation's seed.
    hard_iron_ut : 3 floats
        The magnetometer's true hard iron (uT, body FRD).
    soft_iron : (3, 3) array or None
        The magnetometer's true soft iron A (the config's is the identity).

    Returns
    -------
    dict
        "without", "configured", "with": yaw RMS (deg); "alpha": Q's learnt scale in the
        configured run; "nees": the yaw NEES samples with the states; "error", "sigma": the
        estimated hard iron (fit + states) minus the truth, and its 1-sigma (uT, 3 each);
        "summary": the sensors' part of the summary line with the states.
    """
    from .measurements.magnetometer import MAG_HARD_IRON
    from .units import MICRO_TESLA

    result = robot(seed, gnss_velocity=False)
    mag = aiding_sensors.simulate_magnetometer(result, MAGNETOMETER_DATE, rate=10.0,
                                               sigma_ut=0.2, hard_iron_ut=hard_iron_ut,
                                               soft_iron=soft_iron)
    section = {"date": MAGNETOMETER_DATE, "sigma": 0.2}
    out = {}
    for name, sensors, sections in (
            ("without", {}, {}),
            ("configured", {"magnetometer": mag}, {"magnetometer": section}),
            ("with", {"magnetometer": mag},
             {"magnetometer": dict(section, hard_iron_std=[HARD_IRON_STD_UT] * 3)})):
        sol, rows, summary = navigate(result, sections, **sensors)
        t, err, std = yaw_errors(result, sol, rows)
        out[name] = _rms(err)
        nav = summary.navigator
        if name == "configured":
            out["alpha"] = nav.gate.scales.alpha
        if name == "with":
            out["nees"] = nees_samples(t, err, std, result.t0)
            out["summary"] = summary.sensors.describe(nav.updates, nav)
            fit = summary.sensors.hard_iron_fit_b
            h = nav.state.aux[MAG_HARD_IRON] + (0.0 if fit is None else fit)
            out["error"] = h / MICRO_TESLA - np.asarray(hard_iron_ut, float)
            out["sigma"] = np.sqrt(np.diag(nav.covariance)[nav.layout[MAG_HARD_IRON]]) / MICRO_TESLA
    return out


def vertical_drift(result, sol, rows):
    """max |e(t) - e(t_start)| of the height error (m) inside the outage, and the height
    errors and their sigmas (m) over the run."""
    err = sol["height"] - result.truth.states.height[rows]
    start = result.t0 + OUTAGE[0]
    inside = (sol["time"] >= start) & (sol["time"] <= start + OUTAGE[1])
    first = np.flatnonzero(inside)[0]
    return float(np.max(np.abs(err[inside] - err[first]))), err, sol["pos_std_d"]


def barometer_case(seed, imu):
    """The car without and with the barometer.

    Parameters
    ----------
    seed : int
        The simulation's seed.
    imu : str
        The IMU preset ("consumer", "mems", ...).

    Returns
    -------
    dict
        "without", "with": the vertical drift in the outage (m); "nees": the height NEES
        samples with the barometer.
    """
    result = car(seed, imu)
    baro, _ = aiding_sensors.simulate_barometer(result, rate=10.0, sigma=0.3, bias_std=1.0,
                                                bias_corr_time=3600.0, form="pressure",
                                                datum=30.0)
    out = {}
    for name, sensors, sections in (("without", {}, {}),
                                    ("with", {"barometer": baro},
                                     {"barometer": {"sigma": BARO_CONFIG_SIGMA,
                                                    "bias_std": BARO_CONFIG_BIAS_STD,
                                                    "bias_corr_time": 3600.0}})):
        sol, rows, _ = navigate(result, sections, **sensors)
        out[name], err, std = vertical_drift(result, sol, rows)
        if name == "with":
            out["nees"] = nees_samples(sol["time"], err, std, result.t0)
    return out
