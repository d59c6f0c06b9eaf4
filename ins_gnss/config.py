"""The TOML configuration: defaults, validation and the one place datasheet units become SI.

Keys of docs/formats.md, and their defaults (datasheet units, as in the file):

    [imu]
    mounting = [0, 0, 0]           deg roll, pitch, yaw of the IMU axes in the body frame (ours)
    gyro_arw = 0.3                 deg/sqrt(h)   angle random walk
    accel_vrw = 0.1                m/s/sqrt(h)   velocity random walk
    gyro_bias_std = 10.0           deg/h         initial 1-sigma gyro bias
    accel_bias_std = 3.0           mg            initial 1-sigma accelerometer bias
    gyro_bias_instability = 3.0    deg/h         first-order Gauss-Markov 1-sigma
    accel_bias_instability = 0.2   mg            first-order Gauss-Markov 1-sigma
    bias_corr_time = 1000.0        s             Gauss-Markov correlation time (both sensors)
    [gnss]
    lever_arm = [0, 0, 0]          m, body FRD, IMU to antenna
    [initial]
    attitude                       deg roll, pitch, yaw at the first IMU row; absent -> aligns
    attitude_std = [1.0, 1.0, 5.0] deg
    velocity                       m/s local NED; absent -> from the GNSS fixes
    velocity_std = [0.1, 0.1, 0.1] m/s (used only with velocity)
    origin                         deg, deg, m; absent -> the first GNSS fix

Extensions (ours):

    [imu]
    accel_scale_factor_std = 0     ppm  initial 1-sigma accelerometer scale factor (per axis); with
    gyro_scale_factor_std = 0      ppm  the gyro one: > 0 adds 6 scale-factor states (21 in all),
                                        random constants of these prior sigmas;
                                        0 (both) keeps the 15-state bias-only filter exactly
    accel_misalignment_std = 0     ppm (~urad) 1-sigma of each off-diagonal entry of M_a (seed
    gyro_misalignment_std = 0      ppm         Eq. 15-16; M_g for the gyro): > 0 adds 6
                                        random-constant states per sensor of this prior sigma
    estimate_misalignment = true   true: those states are estimated and fed back into the
                                   strapdown's correction (I + diag(s) + M)^-1; false: Schmidt-
                                   consider states (carried in P, never estimated: sigma covers
                                   what M does, the solution is not corrected for it)
    gyro_arw_per_vibration = 0     deg/sqrt(h) per deg/s: gyro white noise that grows with the
                                        mount's vibration v (the RMS of the gyro's sample-to-sample
                                        rate change / sqrt(2) over each covariance interval): the
                                        filter's angle random walk there is
                                        sqrt(gyro_arw^2 + (gyro_arw_per_vibration v)^2); 0: none
    max_gap = 2                    s    an IMU gap longer than this is not trusted to the bridge:
                                        the fixes after it are held until they agree with each
                                        other, and the run re-anchors on them (position, velocity
                                        and the yaw their velocity changes show; reanchor.py)
    time_offset = 0                s    added to the IMU file's time stamps where a run reads them
                                        (pipeline.navigate): IMU time + time_offset = GNSS time,
                                        for an IMU clock that runs behind (< 0: ahead of) the fixes
    [gnss]
    sigma_horizontal = 2.0         m    1-sigma of a fix without sigma columns (north, east)
    sigma_vertical = 4.0           m    1-sigma of a fix without sigma columns (down)
    sigma_velocity = 0.2           m/s  1-sigma of a GNSS velocity without sigma columns
    sigma_scale = 1                factor on every fix's sigmas, the file's columns or the
                                   sigma_* above (position and velocity): R = (k sigma)^2 where
                                   a run reads the fixes (initialization.fix_sigmas); `ins-gnss
                                   tune` fits it (tune.py); 0 < k <= 1000
    use_velocity = true            use the velocity columns when the file has them
    gate_probability = 0.9999      chi-square gate on each fix's NIS (1 = accept every fix)
    gate_max_rejections = 5        rejections in a row, at least, before P is widened by hand
    gate_recovery_time = 90        s    time spent rejecting a kind of measurement before P is
                                        widened by hand (until then P grows by the model, as in an
                                        outage, and readmits fixes that fit it): longer faults are
                                        followed, shorter ones coasted through
    adaptive_noise = true          learn a scale of each kind of fix's R (the receiver's sigma)
                                   and one of Q (the [imu] figures) from every innovation,
                                   rejected ones too (adaptive.py); false: the figures as given,
                                   with the gate widened by the recent median NIS/dof when it
                                   exceeds 1.5
    correlation_time = 10          s    correlation time of the time-correlated part of the fixes'
                                        position error (0: the fixes' error is white)
    correlated_fraction = 0.8      share (0..1) of each fix's position variance (sigma from the
                                   file or sigma_*) that is first-order Gauss-Markov with
                                   correlation_time; the rest is white. Both > 0 add 3 states
                                   (measurements.gnss.correlated_error_states). The defaults
                                   are what the shipped real receivers' errors show
                                   (docs/validation.md, "GNSS error model"); 0 gives white fixes
    velocity_latency = 0           s    the file's velocity is the antenna's velocity this long
                                        before the fix's time stamp (a receiver whose velocity
                                        lags its position, docs/validation.md "GNSS velocity
                                        latency"): the velocity part is applied at time -
                                        velocity_latency
    [filter]
    covariance_interval = 0.1      s    covariance propagation interval (IMU samples accumulated)
    position_std = 0 (unset)       m    initial position 1-sigma; unset -> the first fix's sigma
    max_latency = 0.5              s    how late (behind the IMU data) a measurement may be pushed
    quality_position_std = 50      m    a solution epoch whose horizontal 1-sigma exceeds this is
                                        flagged in the solution's `quality` column (bit 1; bit 2:
                                        mechanized from an IMU gap past [imu] max_gap before the
                                        fixes re-anchored the run)
    [vehicle]                           vehicle aiding (measurements/vehicle.py); all off by default
    non_holonomic = false          zero lateral and vertical velocity at nhc_lever_arm (cars, robots;
                                   never an aircraft or a pedestrian)
    nhc_std = 0.1                  m/s  1-sigma of each of the two NHC components
    nhc_lever_arm = [0, 0, 0]      m, body FRD, IMU to the point that does not slip (rear axle)
    nhc_mounting_std = 1.0         deg  prior 1-sigma of the vehicle-to-body pitch and yaw residual,
                                        estimated as two random-constant states (0: assumed zero)
    zero_velocity = false          zero-velocity and zero-angular-rate updates while stationary
    odometer_std = 0.1             m/s  1-sigma of one odometer speed as applied
    odometer_lever_arm = [0, 0, 0] m, body FRD, IMU to the wheel (axle centre) the odometer measures
    odometer_scale_std = 10000     ppm  prior 1-sigma of the odometer scale factor (a random
                                        constant state; 0: the scale is taken as exact)
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError
from .limits import DEFAULT_QUALITY_POSITION_STD
from .units import (DEG, DEG_PER_HOUR, DEG_PER_ROOT_HOUR,
                    M_PER_S_PER_ROOT_HOUR, MILLI_G, PPM)

if sys.version_info >= (3, 11):
    import tomllib
else:                                            # pragma: no cover - Python 3.10
    import tomli as tomllib


_SCHEMA = {
    "imu": {"mounting": [0.0, 0.0, 0.0], "gyro_arw": 0.3, "accel_vrw": 0.1, "gyro_bias_std": 10.0, "accel_bias_std": 3.0,
            "gyro_bias_instability": 3.0, "accel_bias_instability": 0.2,
            "bias_corr_time": 1000.0, "accel_scale_factor_std": 0.0, "gyro_scale_factor_std": 0.0,
            "accel_misalignment_std": 0.0, "gyro_misalignment_std": 0.0,
            "estimate_misalignment": True, "gyro_arw_per_vibration": 0.0, "time_offset": 0.0,
            "max_gap": 2.0},
    "gnss": {"lever_arm": [0.0, 0.0, 0.0], "sigma_horizontal": 2.0, "sigma_vertical": 4.0,
             "sigma_velocity": 0.2, "sigma_scale": 1.0, "use_velocity": True,
             "gate_probability": 0.9999,
             "gate_max_rejections": 5, "gate_recovery_time": 90.0, "adaptive_noise": True,
             "correlation_time": 10.0, "correlated_fraction": 0.8,
             "velocity_latency": 0.0},
    "initial": {"attitude": None, "attitude_std": [1.0, 1.0, 5.0], "velocity": None,
                "velocity_std": [0.1, 0.1, 0.1], "origin": None},
    "filter": {"covariance_interval": 0.1, "position_std": 0.0, "max_latency": 0.5,
               "quality_position_std": DEFAULT_QUALITY_POSITION_STD},
    "vehicle": {"non_holonomic": False, "nhc_std": 0.1, "nhc_lever_arm": [0.0, 0.0, 0.0],
                "nhc_mounting_std": 1.0, "zero_velocity": False, "odometer_std": 0.1,
                "odometer_lever_arm": [0.0, 0.0, 0.0], "odometer_scale_std": 10000.0},
}
_VECTORS = {"mounting", "lever_arm", "attitude", "attitude_std", "velocity", "velocity_std", "origin",
            "nhc_lever_arm", "odometer_lever_arm"}
_NON_NEGATIVE = {"gyro_arw", "accel_vrw", "gyro_bias_std", "accel_bias_std",
                 "gyro_bias_instability", "accel_bias_instability", "position_std",
                 "accel_scale_factor_std", "gyro_scale_factor_std", "gate_recovery_time",
                 "max_latency", "accel_misalignment_std", "gyro_misalignment_std",
                 "correlation_time", "nhc_mounting_std", "odometer_scale_std",
                 "gyro_arw_per_vibration"}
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
}
MAX_SIGMA_SCALE = 1000.0         # [gnss] sigma_scale: beyond this a unit slip, not a receiver
_POSITIVE = {"quality_position_std", "max_gap", "gate_probability", "bias_corr_time", "sigma_horizontal", "sigma_vertical", "sigma_velocity",
             "sigma_scale", "covariance_interval", "nhc_std", "odometer_std"}


@dataclass(frozen=True)
class ImuNoise:
    """IMU error model in SI: white-noise PSDs, initial bias sigmas, Gauss-Markov parameters."""
    gyro_psd: float            # rad^2/s     (ARW [rad/sqrt(s)])^2
    accel_psd: float           # (m/s)^2/s   (VRW [m/s/sqrt(s)])^2
    gyro_bias_std: float       # rad/s
    accel_bias_std: float      # m/s^2
    gyro_bias_markov_std: float    # rad/s
    accel_bias_markov_std: float   # m/s^2
    bias_corr_time: float      # s
    accel_scale_factor_std: float = 0.0   # dimensionless (1e-6 per ppm), random-constant prior
    gyro_scale_factor_std: float = 0.0    # dimensionless
    accel_misalignment_std: float = 0.0   # rad (1e-6 per ppm), each off-diagonal entry of M_a
    gyro_misalignment_std: float = 0.0    # rad, each off-diagonal entry of M_g
    estimate_misalignment: bool = True    # False: misalignment states are Schmidt-consider
    gyro_vibration_gain: float = 0.0      # sqrt(s): extra angle random walk (rad/sqrt(s)) per
                                          # rad/s of vibration ([imu] gyro_arw_per_vibration)

    @property
    def gyro_bias_psd(self):
        """Gauss-Markov driving PSD ((rad/s)^2/s) of the gyro bias."""
        return markov_driving_psd(self.gyro_bias_markov_std, self.bias_corr_time)

    @property
    def accel_bias_psd(self):
        """Gauss-Markov driving PSD ((m/s^2)^2/s) of the accelerometer bias."""
        return markov_driving_psd(self.accel_bias_markov_std, self.bias_corr_time)


def markov_driving_psd(sigma, tau):
    """2 sigma^2 / tau: the white-noise PSD driving a first-order Gauss-Markov process of
    steady-state 1-sigma `sigma` and correlation time tau (s) (docs/math.md, Eq. 20 and 22)."""
    return 2.0 * sigma ** 2 / tau


@dataclass(frozen=True, eq=False)
class VehicleConfig:
    """[vehicle] in SI: which aids are on, their 1-sigmas (m/s), lever arms (m, body FRD, from
    the IMU) and the priors of their states (rad, dimensionless)."""
    non_holonomic: bool = False
    nhc_std: float = 0.1                          # m/s
    nhc_lever_arm_b: np.ndarray = field(default_factory=lambda: np.zeros(3))
    nhc_mounting_std: float = 1.0 * DEG           # rad, pitch and yaw residual
    zero_velocity: bool = False
    odometer_std: float = 0.1                     # m/s
    odometer_lever_arm_b: np.ndarray = field(default_factory=lambda: np.zeros(3))
    odometer_scale_std: float = 10000.0 * PPM     # dimensionless


@dataclass(frozen=True)
class Config:
    """A validated configuration, SI inside. Angles in rad, positions of the origin in deg/m."""
    imu: ImuNoise
    lever_arm_b: np.ndarray            # m, body FRD
    sigma_horizontal: float            # m
    sigma_vertical: float              # m
    sigma_velocity: float              # m/s
    use_gnss_velocity: bool
    gate_probability: float            # chi-square gate on each fix's NIS (1 = no gating)
    gate_max_rejections: int           # rejections in a row, at least, before P is widened
    gate_recovery_time: float          # s rejecting before P is widened by hand (gating.py)
    adaptive_noise: bool               # scale R by the recent median NIS when fixes prove optimistic
    mounting: np.ndarray               # rad roll, pitch, yaw of the IMU axes in the body frame
    attitude: np.ndarray | None        # rad roll, pitch, yaw
    attitude_std: np.ndarray           # rad
    velocity_n: np.ndarray | None      # m/s local NED
    velocity_std: np.ndarray           # m/s
    origin: tuple | None               # (lat deg, lon deg, h m)
    covariance_interval: float         # s
    position_std: float                # m; 0 -> from the first fix
    max_latency: float = 0.5           # s a measurement may be pushed behind the IMU data
    gnss_correlation_time: float = 0.0     # s; 0: white fix errors (parse_config: default 10)
    gnss_correlated_fraction: float = 0.0  # (parse_config: default 0.8) share of each fix's position variance that is
                                           # Gauss-Markov with gnss_correlation_time
    gnss_velocity_latency: float = 0.0     # s; a fix's velocity is that of time - latency
    imu_time_offset: float = 0.0           # s added to the IMU file's time stamps
    gnss_sigma_scale: float = 1.0          # factor on every fix's sigmas ([gnss] sigma_scale)
    max_imu_gap: float = 2.0               # s: a longer IMU gap holds the fixes until a re-anchor
    quality_position_std: float = DEFAULT_QUALITY_POSITION_STD   # m: `quality` flags past it
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)     # [vehicle] aiding

    def __hash__(self):
        return id(self)


def _number(value, where):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _validate(section: str, key: str, value, where: str):
    default = _SCHEMA[section][key]
    if key in _VECTORS:
        if not isinstance(value, list) or len(value) != 3:
            raise InputError(f"{where}: expected a list of 3 numbers, got {value!r}")
        vec = np.array([_number(v, where) for v in value])
        if key.endswith("_std") and np.any(vec <= 0):
            raise InputError(f"{where}: standard deviations must be > 0, got {value!r}")
        if key == "origin" and not (-90.0 <= vec[0] <= 90.0 and -180.0 <= vec[1] <= 360.0):
            raise InputError(f"{where}: latitude/longitude out of range (degrees?), got {value!r}")
        return vec
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise InputError(f"{where}: expected true or false, got {value!r}")
        return value
    number = _number(value, where)
    if key == "correlated_fraction" and not 0.0 <= number <= 1.0:
        raise InputError(f"{where}: a share of the variance in [0, 1], got {value!r}")
    if key == "time_offset" and abs(number) > 10.0:
        raise InputError(f"{where}: an IMU clock offset in s within [-10, 10], got {value!r}")
    if key == "velocity_latency" and abs(number) > 1.0:
        raise InputError(f"{where}: a latency in s within [-1, 1], got {value!r}")
    if key == "sigma_scale" and number > MAX_SIGMA_SCALE:
        raise InputError(f"{where}: a factor on the fixes' sigmas in (0, {MAX_SIGMA_SCALE:g}], "
                         f"got {value!r}")
    if key == "gate_probability" and number > 1.0:
        raise InputError(f"{where}: a probability in (0, 1], got {value!r}")
    if key == "gate_max_rejections":
        if number != int(number) or number < 0:
            raise InputError(f"{where}: a whole number >= 0, got {value!r}")
        return int(number)
    if key in _NON_NEGATIVE and number < 0:
        raise InputError(f"{where}: must be >= 0, got {value!r}")
    if key in _POSITIVE and number <= 0:
        raise InputError(f"{where}: must be > 0, got {value!r}")
    if key in _PLAUSIBLE_MAX and number > _PLAUSIBLE_MAX[key][0]:
        limit, unit = _PLAUSIBLE_MAX[key]
        raise InputError(f"{where}: {value!r} {unit} is beyond any sensor (at most {limit:g} "
                         f"{unit}); check the units")
    return number


def parse_config(document: dict, source: str = "config") -> Config:
    """Validate a parsed TOML document (unknown sections/keys are errors) and convert to SI."""
    values = {s: dict(keys) for s, keys in _SCHEMA.items()}
    for section, table in document.items():
        if section not in _SCHEMA:
            raise InputError(f"{source}: unknown section [{section}] "
                             f"(known: {', '.join('[' + s + ']' for s in _SCHEMA)})")
        if not isinstance(table, dict):
            raise InputError(f"{source}: {section} must be a table [{section}]")
        for key, value in table.items():
            if key not in _SCHEMA[section]:
                raise InputError(f"{source}: unknown key {key!r} in [{section}] "
                                 f"(known: {', '.join(_SCHEMA[section])})")
            values[section][key] = _validate(section, key, value, f"{source}: [{section}] {key}")
    imu, gnss, initial, filt = values["imu"], values["gnss"], values["initial"], values["filter"]
    car = values["vehicle"]
    noise = ImuNoise(
        gyro_psd=(imu["gyro_arw"] * DEG_PER_ROOT_HOUR) ** 2,
        accel_psd=(imu["accel_vrw"] * M_PER_S_PER_ROOT_HOUR) ** 2,
        gyro_bias_std=imu["gyro_bias_std"] * DEG_PER_HOUR,
        accel_bias_std=imu["accel_bias_std"] * MILLI_G,
        gyro_bias_markov_std=imu["gyro_bias_instability"] * DEG_PER_HOUR,
        accel_bias_markov_std=imu["accel_bias_instability"] * MILLI_G,
        bias_corr_time=imu["bias_corr_time"],
        accel_scale_factor_std=imu["accel_scale_factor_std"] * PPM,
        gyro_scale_factor_std=imu["gyro_scale_factor_std"] * PPM,
        accel_misalignment_std=imu["accel_misalignment_std"] * PPM,
        gyro_misalignment_std=imu["gyro_misalignment_std"] * PPM,
        estimate_misalignment=imu["estimate_misalignment"],
        gyro_vibration_gain=imu["gyro_arw_per_vibration"] * DEG_PER_ROOT_HOUR / DEG)
    attitude = initial["attitude"]
    velocity = initial["velocity"]
    origin = initial["origin"]
    return Config(
        imu=noise,
        lever_arm_b=np.asarray(gnss["lever_arm"], float),
        sigma_horizontal=gnss["sigma_horizontal"], sigma_vertical=gnss["sigma_vertical"],
        sigma_velocity=gnss["sigma_velocity"], use_gnss_velocity=gnss["use_velocity"],
        gate_probability=gnss["gate_probability"],
        gate_max_rejections=gnss["gate_max_rejections"],
        gate_recovery_time=gnss["gate_recovery_time"],
        adaptive_noise=gnss["adaptive_noise"],
        mounting=np.asarray(imu["mounting"], float) * DEG,
        attitude=None if attitude is None else np.asarray(attitude, float) * DEG,
        attitude_std=np.asarray(initial["attitude_std"], float) * DEG,
        velocity_n=None if velocity is None else np.asarray(velocity, float),
        velocity_std=np.asarray(initial["velocity_std"], float),
        origin=None if origin is None else tuple(float(v) for v in origin),
        covariance_interval=filt["covariance_interval"],
        position_std=filt["position_std"],
        max_latency=filt["max_latency"],
        gnss_correlation_time=gnss["correlation_time"],
        gnss_correlated_fraction=gnss["correlated_fraction"],
        gnss_velocity_latency=gnss["velocity_latency"],
        imu_time_offset=imu["time_offset"],
        gnss_sigma_scale=gnss["sigma_scale"],
        max_imu_gap=imu["max_gap"],
        quality_position_std=filt["quality_position_std"],
        vehicle=VehicleConfig(
            non_holonomic=car["non_holonomic"], nhc_std=car["nhc_std"],
            nhc_lever_arm_b=np.asarray(car["nhc_lever_arm"], float),
            nhc_mounting_std=car["nhc_mounting_std"] * DEG, zero_velocity=car["zero_velocity"],
            odometer_std=car["odometer_std"],
            odometer_lever_arm_b=np.asarray(car["odometer_lever_arm"], float),
            odometer_scale_std=car["odometer_scale_std"] * PPM))


def load_config(path=None) -> Config:
    """Read and validate a TOML file; None gives the documented defaults.

    Parameters
    ----------
    path : str or pathlib.Path, optional
        The TOML file (datasheet units, docs/configuration.md); None for the defaults.

    Returns
    -------
    Config
        The validated configuration, SI inside.

    Raises
    ------
    InputError
        The file is missing or unreadable, not TOML, or has an unknown section or key or a
        value out of its bounds (the message names the file and the key).
    """
    if path is None:
        return parse_config({}, "defaults")
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: config file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot be read ({exc.__class__.__name__})") from None
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML ({exc})".replace("\n", " ")) from None
    return parse_config(document, str(path))
