"""The aiding-sensor files: the simulator's heading, barometer and magnetometer readings match
the truth they were made from (noise within its sigma), they round-trip through the files of
docs/formats.md, and the readers refuse bad files in one line naming the file and the row."""
import math

import numpy as np
import pytest

from ins_gnss import frames, simulate, tables
from ins_gnss.errors import InputError
from ins_gnss.measurements.barometer import pressure_altitude
from ins_gnss.sensor_files import read_barometer, read_heading, read_magnetometer
from ins_gnss.simulation import aiding_sensors as sensors
from ins_gnss.units import DEG, MICRO_TESLA


@pytest.fixture(scope="module")
def car():
    return simulate.simulate(profile="car", duration=120.0, imu_rate=100.0, gnss_rate=1.0,
                             imu_errors="mems", seed=3)


def test_heading_is_the_baseline_azimuth(car, tmp_path):
    data = sensors.simulate_heading(car, rate=5.0, baseline_b=(1.0, 0.0, 0.0), sigma_deg=0.1,
                                    sigma_pitch_deg=0.2)
    yaw = car.truth.states.yaw[::20]
    error = (data.heading - yaw + math.pi) % (2 * math.pi) - math.pi
    assert np.std(error) / DEG == pytest.approx(0.1, rel=0.15)
    assert abs(np.mean(error)) / DEG < 0.03
    sensors.write_heading(tmp_path / "heading.csv", data)
    back = read_heading(tmp_path / "heading.csv")
    np.testing.assert_allclose(back.heading, data.heading, atol=1e-9)
    np.testing.assert_allclose(back.pitch, data.pitch, atol=1e-9)
    np.testing.assert_allclose(back.time, data.time, atol=1e-9)


@pytest.mark.parametrize("form", ["height", "pressure"])
def test_barometer_is_height_plus_a_markov_bias(car, tmp_path, form):
    data, bias = sensors.simulate_barometer(car, rate=10.0, sigma=0.3, bias_std=2.0,
                                            bias_corr_time=600.0, form=form)
    residual = data.height - car.truth.states.height[::10] - bias
    assert np.std(residual) == pytest.approx(0.3, rel=0.1)
    sensors.write_barometer(tmp_path / "barometer.csv", data)
    back = read_barometer(tmp_path / "barometer.csv")
    assert back.source == form
    np.testing.assert_allclose(back.height, data.height, atol=1e-3)


def test_isa_pressure_inverts_the_pressure_altitude():
    heights = np.array([-200.0, 0.0, 1500.0, 9000.0])
    np.testing.assert_allclose(pressure_altitude(sensors.isa_pressure(heights)), heights,
                               atol=1e-6)


def test_magnetometer_calibrated_reading_is_the_field_in_body_axes(car, tmp_path):
    pytest.importorskip("pygeomag")
    from ins_gnss.magnetic_field import FieldModel
    A = np.array([[1.05, 0.02, 0.0], [0.02, 0.97, 0.01], [0.0, 0.01, 1.01]])
    hard = (12.0, -30.0, 5.0)
    data = sensors.simulate_magnetometer(car, "2026-06-01", rate=10.0, sigma_ut=0.0,
                                         hard_iron_ut=hard, soft_iron=A)
    calibrated = (A @ (data.mag_b - np.array(hard) * MICRO_TESLA).T).T
    s = car.truth.states
    field = FieldModel("2026-06-01").field_ned(s.lat[0] / DEG, s.lon[0] / DEG, s.height[0])
    expected = np.einsum("ji,j->i", s.C_b_n[0], field)
    np.testing.assert_allclose(calibrated[0], expected, rtol=1e-6)
    sensors.write_magnetometer(tmp_path / "magnetometer.csv", data)
    back = read_magnetometer(tmp_path / "magnetometer.csv")
    np.testing.assert_allclose(back.mag_b, data.mag_b, atol=1e-12)


@pytest.mark.parametrize("text, match", [
    ("time,heading\n1,10\n", "sigma_heading"),
    ("time,heading,sigma_heading\n1,10,0.1\n2,400,0.1\n", r"row 3: heading 400"),
    ("time,heading,sigma_heading,pitch\n1,10,0.1,2\n", "pitch without sigma_pitch"),
    ("time,heading,sigma_heading\n1,10,0.1\n1,11,0.1\n", "row 3: time repeats"),
    ("time,heading,sigma_heading\n1,10,0\n", "row 2: sigma_heading 0"),
])
def test_bad_heading_files(tmp_path, text, match):
    path = tmp_path / "heading.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=match) as info:
        read_heading(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("text, match", [
    ("time,pressure\n1,1013.25\n", r"row 2: pressure 1013.25 Pa.*hPa"),
    ("time,pressure,height\n1,101325,0\n", "exactly one"),
    ("time,temperature\n1,20\n", "neither"),
    ("time,height\n1,nan\n", "row 2"),
])
def test_bad_barometer_files(tmp_path, text, match):
    path = tmp_path / "baro.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=match):
        read_barometer(path)


def test_bad_magnetometer_files(tmp_path):
    path = tmp_path / "mag.csv"
    path.write_text("time,mag_x,mag_y,mag_z\n1,20,5,40\n2,20000,5000,40000\n")
    with pytest.raises(InputError, match=r"row 3: \|mag\|.*nT / 1000"):
        read_magnetometer(path)
    path.write_text("time,mag_x,mag_y\n1,20,5\n")
    with pytest.raises(InputError, match="mag_z"):
        read_magnetometer(path)
