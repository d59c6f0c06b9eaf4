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
    time_offset_std = 0            s    prior 1-sigma of that offset: > 0 estimates it online, a
                                        random-constant state starting at time_offset (the
                                        solution's time_offset column; measurements/calibration.py);
                                        0: time_offset is taken as exact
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
    lever_arm_std                  m, body FRD: prior 1-sigma of each lever_arm component; given,
                                   the lever arm is estimated online (3 random-constant states
                                   starting at lever_arm: the solution's lever_arm_* columns);
                                   absent: lever_arm is taken as exact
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
    [heading]                           dual-antenna GNSS heading (`run --heading`)
    baseline = [1, 0, 0]           m, body FRD, primary to secondary antenna
    azimuth_std = 0                deg  prior 1-sigma of the baseline's azimuth in the body (its
                                        mounting error); > 0 adds a state that estimates it
    [barometer]                         barometric height (`run --barometer`)
    sigma = 0.5                    m    1-sigma of one reading (the mean of each 0.5 s is applied
                                        with sigma / sqrt(n))
    bias_std = 2.0                 m    1-sigma of the Gauss-Markov bias left once the datum
                                        offset is removed at the start (sensor_aiding.py)
    bias_corr_time = 3600          s    its correlation time (weather moves it over hours)
    [magnetometer]                      magnetic heading (`run --magnetometer`)
    sigma = 0.5                    uT   1-sigma of each calibrated field component
    hard_iron = [0, 0, 0]          uT, body FRD: the offset subtracted from each raw reading
                                   (each within 1000)
    hard_iron_std                  uT, body FRD: prior 1-sigma of each hard_iron component (each
                                   within 1000); given, three hard-iron states are estimated
    soft_iron                      3x3 matrix A applied after it: m = A (raw - hard_iron);
                                   absent: the identity
    date                           YYYY-MM-DD: the date of the World Magnetic Model's field
                                   (declination); needed with --magnetometer
"""
from __future__ import annotations

import copy
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from .config_values import validated
from .errors import InputError
from .limits import DEFAULT_QUALITY_POSITION_STD
from .units import (DEG, DEG_PER_HOUR, DEG_PER_ROOT_HOUR,
                    M_PER_S_PER_ROOT_HOUR, MICRO_TESLA, MILLI_G, PPM)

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
            "max_gap": 2.0, "time_offset_std": 0.0},
    "gnss": {"lever_arm": [0.0, 0.0, 0.0], "sigma_horizontal": 2.0, "sigma_vertical": 4.0,
             "sigma_velocity": 0.2, "sigma_scale": 1.0, "use_velocity": True,
             "gate_probability": 0.9999,
             "gate_max_rejections": 5, "gate_recovery_time": 90.0, "adaptive_noise": True,
             "correlation_time": 10.0, "correlated_fraction": 0.8,
             "velocity_latency": 0.0, "lever_arm_std": None},
    "initial": {"attitude": None, "attitude_std": [1.0, 1.0, 5.0], "velocity": None,
                "velocity_std": [0.1, 0.1, 0.1], "origin": None},
    "filter": {"covariance_interval": 0.1, "position_std": 0.0, "max_latency": 0.5,
               "quality_position_std": DEFAULT_QUALITY_POSITION_STD},
    "vehicle": {"non_holonomic": False, "nhc_std": 0.1, "nhc_lever_arm": [0.0, 0.0, 0.0],
                "nhc_mounting_std": 1.0, "zero_velocity": False, "odometer_std": 0.1,
                "odometer_lever_arm": [0.0, 0.0, 0.0], "odometer_scale_std": 10000.0},
    "heading": {"baseline": [1.0, 0.0, 0.0], "azimuth_std": 0.0},
    "barometer": {"sigma": 0.5, "bias_std": 2.0, "bias_corr_time": 3600.0},
    "magnetometer": {"sigma": 0.5, "hard_iron": [0.0, 0.0, 0.0], "hard_iron_std": None,
                     "soft_iron": None,
                     "date": None},
}
def markov_driving_psd(sigma, tau):
    """2 sigma^2 / tau: the white-noise PSD driving a first-order Gauss-Markov process of
    steady-state 1-sigma `sigma` and correlation time tau (s) (docs/math.md, Eq. 20 and 22)."""
    return 2.0 * sigma ** 2 / tau


# The sections of a Config are these dataclasses, one field per key of the section in SI. None of
# their fields has a default: the defaults live in _SCHEMA alone (datasheet units), and the
# dataclasses are built by parse_config only (Config.with_values for a changed copy). A field
# named as its key holds the key's value in SI; where SI or the frame gives it another name
# (lever_arm -> lever_arm_b, gyro_arw -> gyro_psd), _FIELDS below says which field a key fills
# and how its value becomes SI. The vectors are read-only arrays.

@dataclass(frozen=True, eq=False)
class ImuConfig:
    """[imu] in SI: the IMU's error model (white-noise PSDs, initial bias sigmas, Gauss-Markov
    parameters, scale-factor and misalignment priors), its axes and its clock.

    The error-model part is what error_model.layout_for / noise_psd, alignment and stationary
    take (`config.imu`).
    """
    mounting: np.ndarray           # rad roll, pitch, yaw of the IMU axes in the body frame
    gyro_psd: float                # rad^2/s     (ARW [rad/sqrt(s)])^2 (gyro_arw)
    accel_psd: float               # (m/s)^2/s   (VRW [m/s/sqrt(s)])^2 (accel_vrw)
    gyro_bias_std: float           # rad/s       initial 1-sigma gyro bias
    accel_bias_std: float          # m/s^2       initial 1-sigma accelerometer bias
    gyro_bias_markov_std: float    # rad/s       Gauss-Markov 1-sigma (gyro_bias_instability)
    accel_bias_markov_std: float   # m/s^2       Gauss-Markov 1-sigma (accel_bias_instability)
    bias_corr_time: float          # s           Gauss-Markov correlation time (both sensors)
    accel_scale_factor_std: float  # dimensionless (1e-6 per ppm), random-constant prior
    gyro_scale_factor_std: float   # dimensionless
    accel_misalignment_std: float  # rad (1e-6 per ppm), each off-diagonal entry of M_a
    gyro_misalignment_std: float   # rad, each off-diagonal entry of M_g
    estimate_misalignment: bool    # False: misalignment states are Schmidt-consider
    gyro_vibration_gain: float     # sqrt(s): extra angle random walk (rad/sqrt(s)) per rad/s of
                                   # vibration (gyro_arw_per_vibration)
    time_offset: float             # s added to the IMU file's time stamps
    max_gap: float                 # s: a longer IMU gap holds the fixes until a re-anchor
    time_offset_std: float         # s prior 1-sigma of the clock-offset state (0: none)

    @property
    def gyro_bias_psd(self):
        """Gauss-Markov driving PSD ((rad/s)^2/s) of the gyro bias."""
        return markov_driving_psd(self.gyro_bias_markov_std, self.bias_corr_time)

    @property
    def accel_bias_psd(self):
        """Gauss-Markov driving PSD ((m/s^2)^2/s) of the accelerometer bias."""
        return markov_driving_psd(self.accel_bias_markov_std, self.bias_corr_time)


@dataclass(frozen=True, eq=False)
class GnssConfig:
    """[gnss] in SI: the antenna's lever arm, the fixes' default sigmas and their scale, the gate
    and the GNSS error model."""
    lever_arm_b: np.ndarray        # m, body FRD, IMU to antenna (lever_arm)
    sigma_horizontal: float        # m    1-sigma of a fix without sigma columns (north, east)
    sigma_vertical: float          # m    (down)
    sigma_velocity: float          # m/s  1-sigma of a GNSS velocity without sigma columns
    sigma_scale: float             # factor on every fix's sigmas
    use_velocity: bool             # use the velocity columns when the file has them
    gate_probability: float        # chi-square gate on each fix's NIS (1 = no gating)
    gate_max_rejections: int       # rejections in a row, at least, before P is widened
    gate_recovery_time: float      # s rejecting before P is widened by hand (gating.py)
    adaptive_noise: bool           # learn scales of R and Q from the innovations (adaptive.py)
    correlation_time: float        # s of the fixes' Gauss-Markov position error (0: white)
    correlated_fraction: float     # share (0..1) of each fix's position variance that is
                                   # Gauss-Markov with correlation_time
    velocity_latency: float        # s; a fix's velocity is that of time - velocity_latency
    lever_arm_std: np.ndarray | None   # m prior 1-sigma of the lever-arm states (None: none)


@dataclass(frozen=True, eq=False)
class InitialConfig:
    """[initial] in SI: what is known of the start (None: absent from the file, found from the
    data)."""
    attitude: np.ndarray | None    # rad roll, pitch, yaw at the first IMU row
    attitude_std: np.ndarray       # rad
    velocity_n: np.ndarray | None  # m/s local NED (velocity)
    velocity_std: np.ndarray       # m/s
    origin: tuple | None           # (lat deg, lon deg, h m) of the tangent frame


@dataclass(frozen=True, eq=False)
class FilterConfig:
    """[filter] in SI: the covariance interval, the initial position sigma, the latency window
    and the quality flag's bound."""
    covariance_interval: float     # s covariance propagation interval
    position_std: float            # m initial position 1-sigma; 0 -> from the first fix
    max_latency: float             # s a measurement may be pushed behind the IMU data
    quality_position_std: float    # m: `quality` flags an epoch past it (horizontal 1-sigma)


@dataclass(frozen=True, eq=False)
class VehicleConfig:
    """[vehicle] in SI: which aids are on, their 1-sigmas (m/s), lever arms (m, body FRD, from
    the IMU) and the priors of their states (rad, dimensionless)."""
    non_holonomic: bool
    nhc_std: float                 # m/s
    nhc_lever_arm_b: np.ndarray    # m, body FRD (nhc_lever_arm)
    nhc_mounting_std: float        # rad, pitch and yaw residual
    zero_velocity: bool
    odometer_std: float            # m/s
    odometer_lever_arm_b: np.ndarray   # m, body FRD (odometer_lever_arm)
    odometer_scale_std: float      # dimensionless (1e-6 per ppm)


@dataclass(frozen=True, eq=False)
class HeadingConfig:
    """[heading] in SI: the dual-antenna baseline and its azimuth's prior sigma."""
    baseline_b: np.ndarray         # m, body FRD, primary to secondary antenna (baseline)
    azimuth_std: float             # rad, prior 1-sigma of the baseline's azimuth (0: none)


@dataclass(frozen=True, eq=False)
class BarometerConfig:
    """[barometer] in SI: a reading's noise and its Gauss-Markov bias."""
    sigma: float                   # m
    bias_std: float                # m
    bias_corr_time: float          # s


@dataclass(frozen=True, eq=False)
class MagnetometerConfig:
    """[magnetometer] in SI: noise, calibration (m_b = A (raw - h_b)) and the field's date."""
    sigma: float                   # T per component (sigma, uT in the file)
    hard_iron_b: np.ndarray        # T, body FRD (hard_iron)
    hard_iron_std_b: np.ndarray | None   # T prior 1-sigma of the hard-iron states (None: none)
    soft_iron: np.ndarray          # 3x3 A (identity when absent)
    date: str | None               # YYYY-MM-DD for the World Magnetic Model


@dataclass(frozen=True)
class Config:
    """A validated configuration, SI inside: one section dataclass per TOML table, each field
    a key of it (ImuConfig, GnssConfig, InitialConfig, FilterConfig, VehicleConfig: their
    fields say the units).

        config.gnss.gate_probability, config.imu.gyro_psd, config.initial.origin

    Built by parse_config / load_config only. A changed copy goes through the same checks, in
    the file's units: ``config.with_values({"gnss": {"gate_probability": 1.0}})``.
    `toml` is every key's value as the file gives it ({section: {key: value}}, datasheet
    units; the default where the file has none, None where the key is absent).
    """
    imu: ImuConfig
    gnss: GnssConfig
    initial: InitialConfig
    filter: FilterConfig
    vehicle: VehicleConfig
    heading: HeadingConfig
    barometer: BarometerConfig
    magnetometer: MagnetometerConfig
    toml: dict = field(repr=False)

    def __hash__(self):
        return id(self)

    def with_values(self, changes: dict) -> "Config":
        """This configuration with some keys changed, validated and converted as a file's.

        Parameters
        ----------
        changes : dict
            {section: {key: value}} in the TOML's keys and units (docs/configuration.md), e.g.
            ``{"gnss": {"gate_probability": 1.0}, "imu": {"gyro_arw": 0.5}}``; a value None
            makes the key absent (its default applies; [initial] attitude, velocity, origin:
            found from the data).

        Returns
        -------
        Config
            parse_config of this config's `toml` with the changes in it.

        Raises
        ------
        InputError
            An unknown section or key, or a value out of its bounds (named).
        """
        document = copy.deepcopy(self.toml)
        for section, table in changes.items():
            if not isinstance(table, dict):
                raise InputError(f"with_values: [{section}] must be a dict of keys, got "
                                 f"{table!r}")
            document.setdefault(section, {}).update(copy.deepcopy(table))
        return parse_config({section: {key: value for key, value in table.items()
                                       if value is not None}
                             for section, table in document.items()}, "with_values")


def _vector(value):
    """A validated 3-vector as a read-only float array."""
    vec = np.array(value, float)
    vec.setflags(write=False)
    return vec


def _degrees(value):
    """A 3-vector in deg as a read-only array in rad."""
    return _vector(np.asarray(value, float) * DEG)


def _matrix(value):
    """A validated 3x3 matrix as a read-only float array."""
    m = np.array(value, float).reshape(3, 3)
    m.setflags(write=False)
    return m


def _optional(convert):
    return lambda value: None if value is None else convert(value)


# How each key that is not stored as is becomes its field: (field name, TOML value -> SI).
# A key not listed fills the field of its name with its value unchanged (already SI).
_FIELDS = {
    "imu": {
        "mounting": ("mounting", _degrees),
        "gyro_arw": ("gyro_psd", lambda v: (v * DEG_PER_ROOT_HOUR) ** 2),
        "accel_vrw": ("accel_psd", lambda v: (v * M_PER_S_PER_ROOT_HOUR) ** 2),
        "gyro_bias_std": ("gyro_bias_std", lambda v: v * DEG_PER_HOUR),
        "accel_bias_std": ("accel_bias_std", lambda v: v * MILLI_G),
        "gyro_bias_instability": ("gyro_bias_markov_std", lambda v: v * DEG_PER_HOUR),
        "accel_bias_instability": ("accel_bias_markov_std", lambda v: v * MILLI_G),
        "accel_scale_factor_std": ("accel_scale_factor_std", lambda v: v * PPM),
        "gyro_scale_factor_std": ("gyro_scale_factor_std", lambda v: v * PPM),
        "accel_misalignment_std": ("accel_misalignment_std", lambda v: v * PPM),
        "gyro_misalignment_std": ("gyro_misalignment_std", lambda v: v * PPM),
        "gyro_arw_per_vibration": ("gyro_vibration_gain",
                                   lambda v: v * DEG_PER_ROOT_HOUR / DEG),
    },
    "gnss": {"lever_arm": ("lever_arm_b", _vector), "lever_arm_std": ("lever_arm_std", _optional(_vector))},
    "initial": {
        "attitude": ("attitude", _optional(_degrees)),
        "attitude_std": ("attitude_std", _degrees),
        "velocity": ("velocity_n", _optional(_vector)),
        "velocity_std": ("velocity_std", _vector),
        "origin": ("origin", _optional(lambda v: tuple(float(x) for x in v))),
    },
    "filter": {},
    "vehicle": {
        "nhc_lever_arm": ("nhc_lever_arm_b", _vector),
        "nhc_mounting_std": ("nhc_mounting_std", lambda v: v * DEG),
        "odometer_lever_arm": ("odometer_lever_arm_b", _vector),
        "odometer_scale_std": ("odometer_scale_std", lambda v: v * PPM),
    },
    "heading": {"baseline": ("baseline_b", _vector), "azimuth_std": ("azimuth_std", lambda v: v * DEG)},
    "barometer": {},
    "magnetometer": {
        "sigma": ("sigma", lambda v: v * MICRO_TESLA),
        "hard_iron": ("hard_iron_b", lambda v: _vector(np.asarray(v, float) * MICRO_TESLA)),
        "hard_iron_std": ("hard_iron_std_b",
                          _optional(lambda v: _vector(np.asarray(v, float) * MICRO_TESLA))),
        "soft_iron": ("soft_iron", lambda v: _matrix(np.eye(3) if v is None else v)),
        "date": ("date", _optional(str)),
    },
}
_SECTIONS = {"imu": ImuConfig, "gnss": GnssConfig, "initial": InitialConfig,
             "filter": FilterConfig, "vehicle": VehicleConfig, "heading": HeadingConfig,
             "barometer": BarometerConfig, "magnetometer": MagnetometerConfig}


def _field_of(section: str, key: str) -> str:
    return _FIELDS[section].get(key, (key,))[0]


# Each section's dataclass has exactly one field per key of the schema, and no other.
for _section, _cls in _SECTIONS.items():
    if [f.name for f in fields(_cls)] != [_field_of(_section, k) for k in _SCHEMA[_section]]:
        raise RuntimeError(f"config.py: {_cls.__name__}'s fields are not [{_section}]'s keys")
del _section, _cls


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
            values[section][key] = validated(key, value, _SCHEMA[section][key],
                                             f"{source}: [{section}] {key}")
    sections = {}
    for section, cls in _SECTIONS.items():
        converted = {}
        for key, value in values[section].items():
            name, convert = _FIELDS[section].get(key, (key, None))
            converted[name] = value if convert is None else convert(value)
        sections[section] = cls(**converted)
    toml = {section: {key: copy.deepcopy(document.get(section, {}).get(key, default))
                      for key, default in keys.items()} for section, keys in _SCHEMA.items()}
    return Config(**sections, toml=toml)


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
