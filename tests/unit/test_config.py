"""The Config's shape: one frozen section per TOML table, one SI field per key, the defaults in
the schema alone; Config.with_values, the one way to a changed copy, checks as a file does."""
import dataclasses

import numpy as np
import pytest

from ins_gnss import config as C
from ins_gnss.errors import InputError
from ins_gnss.units import DEG, DEG_PER_ROOT_HOUR

SECTIONS = {"imu": C.ImuConfig, "gnss": C.GnssConfig, "initial": C.InitialConfig,
            "filter": C.FilterConfig, "vehicle": C.VehicleConfig, "heading": C.HeadingConfig,
            "barometer": C.BarometerConfig, "magnetometer": C.MagnetometerConfig}


def test_each_section_is_a_frozen_dataclass_of_its_keys_without_defaults():
    config = C.load_config()
    assert set(SECTIONS) == set(C._SCHEMA)
    for section, cls in SECTIONS.items():
        part = getattr(config, section)
        assert type(part) is cls
        fields = dataclasses.fields(cls)
        assert len(fields) == len(C._SCHEMA[section])          # one field per key
        for f in fields:                                        # the schema is the only default
            assert f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(part, fields[0].name, None)


def test_the_defaults_are_the_schema_in_si():
    config = C.load_config()
    assert config.gnss.correlation_time == 10.0 and config.gnss.correlated_fraction == 0.8
    assert config.imu.gyro_psd == (0.3 * DEG_PER_ROOT_HOUR) ** 2
    assert config.imu.max_gap == 2.0 and config.imu.time_offset == 0.0
    np.testing.assert_array_equal(config.initial.attitude_std, np.array([1.0, 1.0, 5.0]) * DEG)
    assert config.initial.attitude is None and config.initial.origin is None
    assert config.filter.max_latency == 0.5 and config.filter.position_std == 0.0
    assert config.vehicle.odometer_scale_std == pytest.approx(0.01)
    assert config.toml["gnss"]["correlation_time"] == 10.0
    assert config.toml["initial"]["origin"] is None


def test_vectors_are_read_only():
    config = C.parse_config({"gnss": {"lever_arm": [0.1, 0.2, 0.3]}})
    np.testing.assert_array_equal(config.gnss.lever_arm_b, [0.1, 0.2, 0.3])
    with pytest.raises(ValueError):
        config.gnss.lever_arm_b[0] = 1.0
    with pytest.raises(ValueError):
        config.imu.mounting[:] = 1.0


def test_with_values_is_parse_config_of_the_changed_document():
    base = C.parse_config({"imu": {"gyro_arw": 0.5}, "initial": {"attitude": [1, 2, 30]}})
    changed = base.with_values({"gnss": {"gate_probability": 1.0},
                                "imu": {"mounting": [0, 0, 90]}})
    direct = C.parse_config({"imu": {"gyro_arw": 0.5, "mounting": [0, 0, 90]},
                             "initial": {"attitude": [1, 2, 30]},
                             "gnss": {"gate_probability": 1.0}})
    for section in SECTIONS:
        for f in dataclasses.fields(SECTIONS[section]):
            a, b = getattr(getattr(changed, section), f.name), getattr(getattr(direct, section),
                                                                       f.name)
            np.testing.assert_array_equal(a, b, err_msg=f"{section}.{f.name}")
    assert changed.imu.mounting[2] == 90.0 * DEG and changed.imu.gyro_psd == base.imu.gyro_psd
    assert base.gnss.gate_probability == 0.9999 and not base.imu.mounting.any()   # unchanged
    assert base.with_values({"initial": {"attitude": None}}).initial.attitude is None


@pytest.mark.parametrize("changes, named", [
    ({"gnss": {"gate_probability": 2.0}}, "[gnss] gate_probability"),
    ({"gnss": {"gate_prob": 1.0}}, "gate_prob"),
    ({"imu": {"gyro_arw": 1e30}}, "beyond any sensor"),
    ({"filters": {"max_latency": 1.0}}, "[filters]"),
    ({"initial": {"velocity": [1.0, 2.0]}}, "[initial] velocity"),
])
def test_with_values_checks_as_a_file_does(changes, named):
    with pytest.raises(InputError, match=named.replace("[", r"\[").replace("]", r"\]")):
        C.load_config().with_values(changes)


def test_the_sensor_sections_in_si():
    config = C.parse_config({
        "gnss": {"lever_arm_std": [0.1, 0.1, 0.3]}, "imu": {"time_offset_std": 0.05},
        "heading": {"baseline": [0.0, 1.2, 0.0]},
        "magnetometer": {"sigma": 0.4, "hard_iron": [10.0, -5.0, 2.0],
                         "soft_iron": [[1.02, 0.01, 0.0], [0.01, 0.98, 0.0], [0.0, 0.0, 1.0]],
                         "date": "2026-06-01"}})
    np.testing.assert_allclose(config.gnss.lever_arm_std, [0.1, 0.1, 0.3])
    assert config.imu.time_offset_std == 0.05
    np.testing.assert_allclose(config.magnetometer.hard_iron_b, [10e-6, -5e-6, 2e-6])
    assert config.magnetometer.sigma == pytest.approx(0.4e-6)
    assert config.magnetometer.soft_iron[0, 0] == 1.02 and config.magnetometer.date == "2026-06-01"
    defaults = C.load_config()
    assert defaults.gnss.lever_arm_std is None and defaults.imu.time_offset_std == 0.0
    np.testing.assert_array_equal(defaults.magnetometer.soft_iron, np.eye(3))


@pytest.mark.parametrize("section, key, value, match", [
    ("gnss", "lever_arm_std", [0.1, 0.0, 0.1], "> 0"),
    ("heading", "baseline", [0.0, 0.0, 1.0], "x-y"),
    ("magnetometer", "soft_iron", [[1, 0], [0, 1]], "3x3"),
    ("magnetometer", "soft_iron", [[0, 0, 0], [0, 1, 0], [0, 0, 1]], "det"),
    ("magnetometer", "date", "25/12/2026", "YYYY-MM-DD"),
    ("imu", "time_offset_std", -0.1, ">= 0"),
    ("imu", "time_offset_std", 1.0, "first order"),
    ("magnetometer", "hard_iron", [2000.0, 0.0, 0.0], "hard-iron"),
    ("barometer", "sigma", 0.0, "> 0"),
])
def test_bad_sensor_keys_are_named(section, key, value, match):
    with pytest.raises(InputError, match=match) as info:
        C.parse_config({section: {key: value}}, "cfg.toml")
    assert f"[{section}] {key}" in str(info.value)
