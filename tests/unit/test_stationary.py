"""Stationary periods anywhere in a log (stationary.detect_stationary_periods): the
stops of a simulated car and robot are found, and a robot moving slowly and smoothly gives no
false stop where GNSS velocity is present; without GNSS, a straight stretch at constant speed is
rest to the IMU (a limit of any IMU detector), and the filter refuses the updates."""
import numpy as np
import pytest

from ins_gnss import simulate, stationary
from ins_gnss.config import parse_config

from support.scenarios import as_inputs

DURATION = 240.0


@pytest.fixture(scope="module")
def robot():
    return simulate.simulate(profile="cart", duration=DURATION, imu_errors="mems", seed=3)


def true_speed(result, start, end):
    t = result.truth
    inside = (t.time >= start) & (t.time <= end)
    return np.hypot(t.states.v_eb_n[inside, 0], t.states.v_eb_n[inside, 1])


def true_stops(result, min_length=4.0):
    """(start, end) of the truth's rest periods (speed < 1 mm/s) of at least min_length s."""
    t = result.truth
    rest = np.hypot(t.states.v_eb_n[:, 0], t.states.v_eb_n[:, 1]) < 1e-3
    edges = np.flatnonzero(np.diff(np.concatenate(([0], rest.astype(int), [0]))))
    spans = [(t.time[a], t.time[b - 1]) for a, b in zip(edges[::2], edges[1::2])]
    return [s for s in spans if s[1] - s[0] >= min_length]


def detect(result, with_gnss=True, **kw):
    imu, gnss, config = as_inputs(result)
    return stationary.detect_stationary_periods(imu.time, imu.dtheta_b, imu.dv_b, config.imu,
                                                gnss=gnss if with_gnss else None, **kw)


def test_robot_stops_found_and_no_false_stop_with_gnss(robot):
    """Robot at 0.5-1.2 m/s with gentle turns and straight stretches: every detected period is
    at rest in the truth (it may begin while the last 5 cm/s fade away, the smooth stop is
    invisible), and every stop of the truth is found."""
    periods = detect(robot)
    for p in periods:
        assert true_speed(robot, p.start_time, p.end_time).max() < 0.1, (p.start_time, p.end_time)
    stops = true_stops(robot)
    assert len(stops) == 3                # parked 20 s, then a 6 s stop every 75 s
    for a, b in stops:
        assert any(p.start_time <= a + 1.5 and p.end_time >= b - 1.5 for p in periods), (a, b)


def test_without_gnss_constant_velocity_is_rest_to_the_imu(robot):
    """The limit: without GNSS (or an odometer) the straight constant-speed stretches pass every
    IMU test; an odometer's speed vetoes them."""
    periods = detect(robot, with_gnss=False)
    moving = [p for p in periods if true_speed(robot, p.start_time, p.end_time).max() > 0.3]
    assert moving
    t = robot.truth
    speed = np.hypot(t.states.v_eb_n[:, 0], t.states.v_eb_n[:, 1])
    vetoed = detect(robot, with_gnss=False, odometer=(t.time[::10], speed[::10]))
    assert all(true_speed(robot, p.start_time, p.end_time).max() < 0.1 for p in vetoed)


def test_car_stops(tmp_path):
    """The car stops 8 s every 148 s after 20 s parked: 3 stops in 320 s, each found within the
    window conservatism, none elsewhere (GNSS present)."""
    car = simulate.simulate(profile="car", duration=320.0, imu_errors="mems", seed=5, imu_rate=50.0)
    periods = detect(car)
    stops = true_stops(car)
    assert len(stops) == 3 and len(periods) == 3
    for (a, b), p in zip(stops, periods):
        assert a - 0.5 <= p.start_time <= a + 1.0 and b - 1.5 <= p.end_time <= b + 0.1
        assert true_speed(car, p.start_time, p.end_time).max() < 0.1


def test_the_first_period_is_the_alignment_one(robot):
    """The initial period of detect_stationary (alignment) is the first of the general detector
    when the extra tests are off: one rule for both."""
    imu, _, config = as_inputs(robot)
    first = stationary.detect_stationary(imu.time, imu.dtheta_b, imu.dv_b, config.imu)
    general = detect(robot, with_gnss=False, gyro_level=False)[0]
    assert (first.start_index, first.end_index) == (general.start_index, general.end_index)
    assert first.start_index == 0 and first.duration > 19.0


def test_thresholds_scale_with_the_configured_noise(robot):
    """A noisy IMU config raises every threshold (K sigma of block means) above the floors."""
    quiet = parse_config({}).imu
    noisy = parse_config({"imu": {"gyro_arw": 30.0, "accel_vrw": 10.0}}).imu
    assert all(b > a for a, b in zip(stationary.stationary_thresholds(quiet),
                                     stationary.stationary_thresholds(noisy)))
    assert stationary.gyro_level_threshold(noisy) > stationary.gyro_level_threshold(quiet)


def test_gnss_rest_speed():
    np.testing.assert_allclose(stationary.gnss_rest_speed([[0.1, 0.1], [0.01, 0.01], [1, 1]]),
                               [0.4, 0.1, 0.5])
