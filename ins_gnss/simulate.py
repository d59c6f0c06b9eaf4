"""Scenario simulator: exact truth, exact IMU (inverse mechanization), Eq. 15-16 errors, GNSS.

This module is the simulator's facade: `simulate()` builds a scenario from the rooms in
ins_gnss/simulation/ and every name of the simulator is importable from here
(`simulate.ImuErrorModel.preset`, `simulate.write_scenario`, `simulate.truth_states`, ...);
`ins_gnss.simulate(...)` is `simulate.simulate(...)` (callable_module.py). The rooms:

- simulation/truth.py: the truth path and kinematics, the exact increments (their equations)
- simulation/imu_errors.py: seed Eq. 15-16, the presets (ImuErrorModel, IMU_PRESETS)
- simulation/gnss_fixes.py: the fixes at the antenna, their white and correlated noise, outages
- simulation/odometer.py: simulate_odometer
- simulation/scenario_files.py: write_scenario, write_odometer, config_toml and the formats
- simulation/common.py: the argument checks, SEED_STREAMS, the progress stepper

The IMU, GNSS and odometer data are datafiles' classes: SimulatedImu, SimulatedGnss and
SimulatedOdometer (simulation/data.py) are datafiles.ImuData, datafiles.GnssData and datafiles.OdometerData with the
error-free values added, so a result goes to pipeline.navigate or the Navigator as it is. The
names ImuData, GnssData and OdometerData here are kept as deprecated aliases of them.

Time: IMU rows at t_k = t0 + k / imu_rate, k = 0..N (row k covers (t_{k-1}, t_k]); truth epochs
are IMU sample times; GNSS epochs at t0 + gnss_time_offset + j / gnss_rate, by default not on
IMU sample times. tau = t - t0 is the time since the start.
"""
from __future__ import annotations

import math

import numpy as np

from . import frames
from .errors import InputError
from .scenarios import PROFILES, Profile, make_profile
from .simulation.common import SEED_STREAMS, _finite, _stepper, _vector3  # noqa: F401
from .simulation.data import SIMULATED_PATH, SimulatedGnss, SimulatedImu, SimulatedOdometer
from .simulation.gnss_fixes import (GNSS_SIGMA_FLOOR, _gnss_fixes,  # noqa: F401
                                    gnss_error_model, gnss_position_noise)
from .simulation.imu_errors import (G_UNIT, IMU_PRESETS, MICRO_G, MILLIRAD, PPM,  # noqa: F401
                                    ImuErrorModel, ImuErrorRealization, apply_imu_errors,
                                    gauss_markov)
from .simulation.odometer import ODOMETER_STREAM, simulate_odometer  # noqa: F401
from .simulation.result import SimulationResult
from .simulation.scenario_files import (ANGLE_FORMAT, DATA_FORMAT, SCENARIO_FILES,  # noqa: F401
                                        TIME_FORMAT, WRITE_STAGES, _toml_value, config_toml,
                                        output_folder, write_odometer, write_scenario)
from .simulation.truth import (CHUNK, MAX_STEP, Kinematics, TruthData,  # noqa: F401
                               TruthPath, _fill_gaps, _gauss_legendre, _gravity_t_many,
                               _interval_sums, _merge_knots, _mtv, _mv, _velocity_n,
                               antenna_states, kinematics, solve_path, true_increments,
                               truth_states)
from .units import (DEG, DEG_PER_HOUR, DEG_PER_ROOT_HOUR, M_PER_S_PER_ROOT_HOUR,  # noqa: F401
                    MILLI_G)

# the simulator's data classes under their names before they joined datafiles' (deprecated aliases)
ImuData = SimulatedImu
GnssData = SimulatedGnss
OdometerData = SimulatedOdometer

DEFAULT_T0 = 345600.0                    # s, GPS seconds of week (Monday 00:00)
DEFAULT_ORIGIN = (35.0, 139.0, 40.0)     # deg, deg, m
DEFAULT_LEVER_ARM = (0.5, 0.2, -1.0)     # m, body FRD
DEFAULT_GNSS_TIME_OFFSET = 0.0037        # s, GNSS epochs between IMU samples
SIMULATE_STAGES = 5            # progress steps of simulate(); write_scenario adds WRITE_STAGES


def simulate(profile="car", duration=600.0, imu_rate=100.0, gnss_rate=1.0, imu_errors="mems",
             seed=0, origin=DEFAULT_ORIGIN, lever_arm_b=DEFAULT_LEVER_ARM, gnss_sigma_h=1.5,
             gnss_sigma_v=3.0, gnss_sigma_vel=0.1, outages=(), gnss_velocity=True,
             gnss_sigmas=True, t0=DEFAULT_T0, truth_rate=None,
             gnss_time_offset=DEFAULT_GNSS_TIME_OFFSET, align_gnss=False,
             attitude_std=(1.0, 1.0, 5.0), velocity_std=(0.1, 0.1, 0.1),
             perturb_initial=False, n_nodes=4, gnss_correlation_time=0.0,
             gnss_correlated_fraction=0.0, *, progress=None) -> SimulationResult:
    """Simulate a scenario (see the module docstring for the equations).

    profile: 'car', 'aircraft', 'robot', 'cart', 'stationary' or a scenarios.Profile; duration (s); imu_rate,
    gnss_rate, truth_rate (Hz; truth_rate must divide imu_rate, None = imu_rate); imu_errors: a
    preset name or an ImuErrorModel; origin (lat deg, lon deg, h m) of t, where the IMU is at the
    first row; lever_arm_b (m, body FRD); gnss_sigma_h / gnss_sigma_v (m, 1-sigma north-east /
    down), gnss_sigma_vel (m/s); outages: (start s after t0, duration s) windows without fixes;
    gnss_velocity / gnss_sigmas: write those column blocks; t0 (s): time of the first IMU row;
    gnss_time_offset (s): GNSS epochs at t0 + offset + j / gnss_rate (align_gnss: offset 0);
    attitude_std (deg), velocity_std (m/s): the initial uncertainty written to the config,
    whose initial attitude/velocity are the truth (perturbed by those sigmas if perturb_initial).
    gnss_correlation_time (s) and gnss_correlated_fraction (0..1): the time-correlated share of
    the position noise (module docstring), written into the config as [gnss] correlation_time
    and correlated_fraction.
    Random streams (numpy SeedSequence(seed).spawn) are separate per use: SEED_STREAMS.
    progress: a progress.Bar (or None), given SIMULATE_STAGES steps.

    Parameters
    ----------
    profile : str or scenarios.Profile, optional
        The trajectory: 'car', 'aircraft', 'robot', 'cart', 'stationary' or a Profile.
    duration, imu_rate, gnss_rate, truth_rate : float, optional
        Seconds; Hz (truth_rate must divide imu_rate; None: imu_rate).
    imu_errors : str or ImuErrorModel, optional
        An IMU_PRESETS name or an ImuErrorModel (datasheet units).
    seed : int, optional
        The seed of every random stream (>= 0).
    origin, lever_arm_b : sequence of 3 float, optional
        (lat deg, lon deg, h m) of the first IMU row; IMU to antenna (m, body FRD).
    gnss_sigma_h, gnss_sigma_v, gnss_sigma_vel : float, optional
        1-sigma of the fixes (m north-east, m down, m/s).
    outages : sequence of (float, float), optional
        (start s after t0, duration s) windows without fixes.
    gnss_velocity, gnss_sigmas, align_gnss, perturb_initial : bool, optional
        As above.
    t0, gnss_time_offset : float, optional
        Time of the first IMU row (s); GNSS epochs at t0 + offset + j / gnss_rate.
    attitude_std, velocity_std : sequence of 3 float, optional
        The initial 1-sigma written to the config (deg, m/s).
    n_nodes : int, optional
        Gauss-Legendre nodes per interval of the exact increments.
    gnss_correlation_time, gnss_correlated_fraction : float, optional
        The time-correlated part of the position noise (s; share 0..1).
    progress : progress.Bar or None, optional
        Given SIMULATE_STAGES steps.

    Returns
    -------
    SimulationResult
        The IMU, GNSS and truth data, the frame, the error model and its draw, and the
        config document; write_scenario writes them as imu.csv, gnss.csv, truth.csv and
        config.toml.
    """
    step = _stepper(progress)
    if isinstance(profile, str):
        if profile not in PROFILES:
            raise InputError(f"profile (--profile): unknown profile {profile!r} "
                             f"(known: {', '.join(PROFILES)})")
    elif not isinstance(profile, Profile):
        raise InputError(f"profile (--profile): expected a name or a Profile, got {profile!r}")
    duration = _finite("duration", duration, "--duration", 0.0, 30 * 86400.0, low_open=True)
    imu_rate = _finite("imu_rate", imu_rate, "--imu-rate", 0.0, 10000.0, low_open=True)
    gnss_rate = _finite("gnss_rate", gnss_rate, "--gnss-rate", 0.0, imu_rate, low_open=True)
    t0 = _finite("t0", t0, "--t0", -1e9, 1e9)
    if isinstance(imu_errors, str):
        imu_errors = ImuErrorModel.preset(imu_errors)
    elif not isinstance(imu_errors, ImuErrorModel):
        raise InputError(f"imu_errors (--imu): expected a preset name or an ImuErrorModel, "
                         f"got {imu_errors!r}")
    imu_errors.validate()
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed (--seed): expected an integer >= 0, got {seed!r}")
    lat0, lon0, h0 = _vector3("origin", origin, "--origin")
    _finite("origin latitude", lat0, "--origin", -89.0, 89.0)
    _finite("origin longitude", lon0, "--origin", -180.0, 360.0)
    _finite("origin height", h0, "--origin", -1000.0, 50000.0)
    lever = np.array(_vector3("lever_arm_b", lever_arm_b, "--lever-arm"))
    if np.linalg.norm(lever) > 100.0:
        raise InputError(f"lever_arm_b (--lever-arm): {lever.tolist()} m is implausibly long")
    sigma_h = _finite("gnss_sigma_h", gnss_sigma_h, "--gnss-sigma", 0.0, 1e4)
    sigma_v = _finite("gnss_sigma_v", gnss_sigma_v, "--gnss-sigma-v", 0.0, 1e4)
    sigma_vel = _finite("gnss_sigma_vel", gnss_sigma_vel, "--gnss-sigma-vel", 0.0, 1e3)
    offset = 0.0 if align_gnss else _finite("gnss_time_offset", gnss_time_offset,
                                            "--gnss-time-offset", 0.0, 1.0 / gnss_rate)
    windows = []
    for window in outages:
        try:
            start, length = (float(v) for v in window)
        except (TypeError, ValueError):
            raise InputError(f"outages (--outage): expected (start, duration) pairs, "
                             f"got {window!r}") from None
        _finite("outage start", start, "--outage")
        _finite("outage duration", length, "--outage", 0.0, low_open=True)
        windows.append((start, length))
    decimation = 1
    if truth_rate is not None:
        truth_rate = _finite("truth_rate", truth_rate, "--truth-rate", 0.0, imu_rate, low_open=True)
        decimation = int(round(imu_rate / truth_rate))
        if abs(decimation * truth_rate - imu_rate) > 1e-9 * imu_rate:
            raise InputError(f"truth_rate (--truth-rate): {truth_rate:g} Hz must divide the IMU "
                             f"rate {imu_rate:g} Hz")
    attitude_std = _vector3("attitude_std", attitude_std, "--attitude-std")
    velocity_std = _vector3("velocity_std", velocity_std, "--velocity-std")
    if min(attitude_std) <= 0 or min(velocity_std) <= 0:
        raise InputError("attitude_std / velocity_std: standard deviations must be > 0")
    if not 2 <= int(n_nodes) <= 12:
        raise InputError(f"n_nodes: expected 2..12 Gauss nodes, got {n_nodes!r}")
    gnss_error = gnss_error_model(gnss_correlation_time, gnss_correlated_fraction)

    streams = dict(zip(SEED_STREAMS,
                       (np.random.default_rng(s) for s in
                        np.random.SeedSequence(int(seed)).spawn(len(SEED_STREAMS)))))
    frame = frames.TangentialFrame(lat0, lon0, h0)
    if isinstance(profile, str):
        profile = make_profile(profile, duration)

    n_rows = int(math.floor(duration * imu_rate + 1e-9)) + 1
    dt = 1.0 / imu_rate
    tau_samples = np.arange(-1, n_rows) / imu_rate       # row k covers (tau_{k-1}, tau_k]
    n_fix = int(math.floor((duration - offset) * gnss_rate + 1e-9)) + 1
    tau_gnss = offset + np.arange(max(n_fix, 0)) / gnss_rate
    if tau_gnss.size == 0:
        raise InputError(f"duration (--duration): {duration:g} s holds no GNSS epoch")

    step("trajectory")
    path = solve_path(profile, frame, np.concatenate([tau_samples, tau_gnss]), n_nodes)
    step("IMU increments")
    dtheta_true, dv_true = _interval_sums(path, tau_samples)
    step("IMU errors")
    realization = imu_errors.realize(streams["imu_constants"])
    dtheta_m, dv_m, b_g, b_a = apply_imu_errors(dtheta_true, dv_true, dt, realization, streams)
    step("truth")
    imu = SimulatedImu(SIMULATED_PATH, t0 + tau_samples[1:], dtheta_m, dv_m, "increments", dt=dt,
                       dtheta_true_b=dtheta_true, dv_true_b=dv_true)

    truth_rows = np.arange(0, n_rows, decimation)
    truth = TruthData(time=imu.time[truth_rows], states=path.states(tau_samples[1:][truth_rows]),
                      gyro_bias=b_g[truth_rows], accel_bias=b_a[truth_rows])

    step("GNSS")
    gnss = _gnss_fixes(path, tau_gnss, t0, lever, (sigma_h, sigma_v, sigma_vel), windows,
                       streams, gnss_velocity, gnss_sigmas, gnss_error)
    step(None)
    config = _config_document(imu_errors, lever, truth, attitude_std, velocity_std,
                              perturb_initial, streams["initial"], (lat0, lon0, h0))
    add_error_model_keys(config, imu_errors, gnss_error)
    return SimulationResult(profile=profile, frame=frame, t0=t0, imu=imu, gnss=gnss, truth=truth,
                            imu_errors=imu_errors, imu_realization=realization,
                            lever_arm_b=lever, config=config, seed=int(seed))


def add_error_model_keys(config, model: "ImuErrorModel", gnss_error):
    """Write the true figures of the error terms the filter can model into the config document:
    [gnss] correlation_time (s) and correlated_fraction (always, so the scenario does not depend on
    the defaults), and [imu] *_scale_factor_std (ppm) and *_misalignment_std (ppm = urad; the
    model's mrad times 1000) where nonzero."""
    config["gnss"]["correlation_time"] = float(gnss_error[0])
    config["gnss"]["correlated_fraction"] = float(gnss_error[1])
    for key, value in (("accel_scale_factor_std", model.accel_scale_factor),
                       ("gyro_scale_factor_std", model.gyro_scale_factor),
                       ("accel_misalignment_std", model.accel_misalignment * MILLIRAD / PPM),
                       ("gyro_misalignment_std", model.gyro_misalignment * MILLIRAD / PPM)):
        if value > 0:
            config["imu"][key] = float(value)


def _config_document(model, lever, truth, attitude_std, velocity_std, perturb, rng, origin):
    """The docs/formats.md config (datasheet units) for the filter; initial values at the first row."""
    attitude = truth.euler_deg[0].copy()
    velocity = truth.states.v_eb_n[0].copy()
    z_att, z_vel = rng.standard_normal(3), rng.standard_normal(3)
    if perturb:
        attitude = attitude + z_att * np.asarray(attitude_std)
        attitude[2] = np.mod(attitude[2], 360.0)
        velocity = velocity + z_vel * np.asarray(velocity_std)
    return {
        "imu": {"gyro_arw": model.gyro_arw, "accel_vrw": model.accel_vrw,
                "gyro_bias_std": model.gyro_bias_std, "accel_bias_std": model.accel_bias_std,
                "gyro_bias_instability": model.gyro_bias_instability,
                "accel_bias_instability": model.accel_bias_instability,
                "bias_corr_time": model.bias_corr_time},
        "gnss": {"lever_arm": [float(v) for v in lever]},
        "initial": {"attitude": [float(v) for v in attitude],
                    "attitude_std": [float(v) for v in attitude_std],
                    "velocity": [float(v) for v in velocity],
                    "velocity_std": [float(v) for v in velocity_std],
                    "origin": [float(v) for v in origin]},
    }


# ins_gnss.simulate(...) is simulate(...) (callable_module.py)
from .callable_module import make_callable  # noqa: E402

make_callable(__name__)
