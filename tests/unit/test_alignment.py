"""Self-alignment: levelling, gyrocompassing, GNSS course, stationary detection, the chosen path.

Synthetic stationary IMUs come from the exact formulas (omega_ib^b = C_t^b omega_ie^t,
f_ib^b = -C_t^b g^t at the origin, where t = local NED) or from ins_gnss.simulate; real logs from
/work/shared/data/real (skipped when absent).
"""
import math
from pathlib import Path

import numpy as np
import pymap3d
import pytest

from ins_gnss import alignment as al
from ins_gnss import config, earth, frames, datafiles
from ins_gnss import simulate as sim
from ins_gnss.errors import InputError
from ins_gnss.scenarios import Event, Profile

DEG = math.pi / 180.0
DEG_H = config.DEG_PER_HOUR
REAL = Path("/work/shared/data/real")


def noise_si(gyro_arw=0.0, accel_vrw=0.0, gyro_bias=0.0, accel_bias=0.0):
    """The [imu] model (config.ImuConfig) of these datasheet figures (deg/sqrt(h), m/s/sqrt(h),
    deg/h, mg), no Gauss-Markov part."""
    return config.parse_config({"imu": {
        "gyro_arw": gyro_arw, "accel_vrw": accel_vrw, "gyro_bias_std": gyro_bias,
        "accel_bias_std": accel_bias, "gyro_bias_instability": 0.0,
        "accel_bias_instability": 0.0, "bias_corr_time": 1000.0}}).imu


def noise_of_model(model):
    """The config's [imu] model (config.ImuConfig) matching a simulator ImuErrorModel."""
    keys = ("gyro_arw", "accel_vrw", "gyro_bias_std", "accel_bias_std", "gyro_bias_instability",
            "accel_bias_instability", "bias_corr_time")
    return config.parse_config({"imu": {k: float(getattr(model, k)) for k in keys}}).imu


def static_imu(rng, roll, pitch, yaw, noise, duration=60.0, rate=100.0, lat=35.0, t0=1000.0):
    """Stationary IMU increments (exact + constant bias drawn from noise + white noise)."""
    frame = frames.TangentialFrame(lat, 139.0, 40.0)
    C_b_t = frames.euler_to_dcm(roll * DEG, pitch * DEG, yaw * DEG)
    omega = C_b_t.T @ frame.omega_ie_t
    f = -C_b_t.T @ frame.gravity_t(np.zeros(3))
    n = int(round(duration * rate))
    dt = 1.0 / rate
    time = t0 + dt * np.arange(1, n + 1)
    b_g = noise.gyro_bias_std * rng.standard_normal(3)
    b_a = noise.accel_bias_std * rng.standard_normal(3)
    dtheta = (omega + b_g) * dt + math.sqrt(noise.gyro_psd * dt) * rng.standard_normal((n, 3))
    dv = (f + b_a) * dt + math.sqrt(noise.accel_psd * dt) * rng.standard_normal((n, 3))
    return time, dtheta, dv


def yaw_error(a, b):
    """Wrapped difference a - b (rad) in [-pi, pi)."""
    return (a - b + math.pi) % (2.0 * math.pi) - math.pi


# ------------------------------------------------------------------------------------- levelling
@pytest.mark.parametrize("roll,pitch", [(0.0, 0.0), (10.0, -20.0), (-30.0, 45.0), (120.0, 5.0),
                                        (-2.0, -80.0)])
def test_level_inverts_the_gravity_model(roll, pitch):
    C_b_n = frames.euler_to_dcm(roll * DEG, pitch * DEG, 1.234)
    f = -C_b_n.T @ np.array([0.0, 0.0, 9.8])
    r, p = al.level(f)
    assert abs(r - roll * DEG) < 1e-12 and abs(p - pitch * DEG) < 1e-12


def test_level_signs_follow_frd():
    # nose up: gravity's reaction points forward-up -> f_x > 0, pitch > 0
    assert al.level([1.0, 0.0, -9.75])[1] > 0
    # right wing down (positive roll): the reaction tilts to the left -> f_y < 0
    assert al.level([0.0, -1.0, -9.75])[0] > 0
    # upside down: roll 180 deg
    assert abs(abs(al.level([0.0, 0.0, 9.8])[0]) - math.pi) < 1e-12


def test_levelling_perfect_simulated_imu():
    r = sim.simulate("stationary", duration=20.0, imu_errors="perfect", seed=1)
    noise = noise_si()
    period = al.detect_stationary(r.imu.time, r.imu.dtheta_b, r.imu.dv_b, noise)
    assert period is not None and period.end_index == len(r.imu.time)
    roll, pitch = al.level(period.f_mean_b)
    assert abs(roll - r.truth.states.roll[0]) < 0.01 * DEG
    assert abs(pitch - r.truth.states.pitch[0]) < 0.01 * DEG


def test_leveling_std_is_bias_over_g():
    noise = noise_si(accel_vrw=0.1, accel_bias=3.0)
    expected = math.sqrt((3.0 * config.MILLI_G) ** 2 + (0.1 / 60) ** 2 / 30.0) / 9.80665
    assert al.leveling_std(noise, 30.0) == pytest.approx(expected, rel=1e-12)
    assert al.leveling_std(noise, 30.0) == pytest.approx(3.0e-3, rel=0.01)   # sigma_ba / g


def test_levelling_with_biases_within_three_sigma(rng):
    noise = noise_si(gyro_arw=0.3, accel_vrw=0.1, gyro_bias=10.0, accel_bias=3.0)
    worst = 0.0
    for trial in range(5):
        roll, pitch = rng.uniform(-10, 10, 2)
        time, dth, dv = static_imu(rng, roll, pitch, rng.uniform(0, 360), noise, duration=20.0)
        period = al.detect_stationary(time, dth, dv, noise)
        assert period is not None and period.duration == pytest.approx(20.0, abs=1e-6)
        est = np.array(al.level(period.f_mean_b))
        sigma = al.leveling_std(noise, period.duration)
        err = np.abs(est - np.array([roll, pitch]) * DEG) / sigma
        assert np.all(err < 3.0)
        worst = max(worst, err.max())
    assert worst > 0.1          # the biases are really there


def test_leveling_std_is_consistent_monte_carlo(rng):
    # 400 draws of the mean specific force at rest: bias + white noise averaged over T
    noise = noise_si(accel_vrw=0.5, accel_bias=2.0)
    T, roll, pitch = 10.0, 4.0 * DEG, -7.0 * DEG
    f_true = -frames.euler_to_dcm(roll, pitch, 0.3).T @ np.array([0.0, 0.0, 9.80665])
    sigma = al.leveling_std(noise, T)
    errors = []
    for _ in range(400):
        f = (f_true + noise.accel_bias_std * rng.standard_normal(3)
             + math.sqrt(noise.accel_psd / T) * rng.standard_normal(3))
        errors.append(np.array(al.level(f)) - [roll, pitch])
    rms = np.sqrt(np.mean(np.square(errors), axis=0)) / sigma
    assert np.all((rms > 0.85) & (rms < 1.15)), rms


# -------------------------------------------------------------------------------- gyrocompassing
NAV_GRADE = dict(gyro_arw=0.005, accel_vrw=0.01, gyro_bias=0.01, accel_bias=0.05)


@pytest.mark.parametrize("yaw", [0.0, 0.3, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0, 359.0,
                                 359.8])
def test_gyrocompass_headings_navigation_grade(rng, yaw):
    noise = noise_si(**NAV_GRADE)
    time, dth, dv = static_imu(rng, 2.0, -3.0, yaw, noise, duration=120.0, rate=50.0)
    period = al.detect_stationary(time, dth, dv, noise)
    roll, pitch = al.level(period.f_mean_b)
    est = al.gyrocompass(period.omega_mean_b, roll, pitch, 35.0 * DEG)
    assert 0.0 <= est < 2.0 * math.pi
    assert abs(yaw_error(est, yaw * DEG)) < 0.5 * DEG
    assert al.can_gyrocompass(noise, period.duration, 35.0 * DEG)


@pytest.mark.parametrize("yaw", [0.0, 90.0, 200.0, 359.0])
def test_gyrocompass_perfect_is_exact(yaw):
    for lat in (-60.0, 0.0, 35.0, 80.0):
        C_b_n = frames.euler_to_dcm(5 * DEG, -8 * DEG, yaw * DEG)
        omega_n = earth.OMEGA_IE * np.array([math.cos(lat * DEG), 0.0, -math.sin(lat * DEG)])
        est = al.gyrocompass(C_b_n.T @ omega_n, 5 * DEG, -8 * DEG, lat * DEG)
        assert abs(yaw_error(est, yaw * DEG)) < 1e-9


def test_gyrocompass_rejects_the_pole():
    with pytest.raises(ValueError, match="pole"):
        al.gyrocompass([0.0, 0.0, -earth.OMEGA_IE], 0.0, 0.0, 90.0 * DEG)


def test_gyrocompass_std_and_decision():
    mems = noise_si(gyro_arw=0.3, accel_vrw=0.1, gyro_bias=10.0, accel_bias=3.0)
    s = al.gyrocompass_std(mems, 60.0, 35.0 * DEG)
    arw = 0.3 / 60 * 3600 / math.sqrt(60.0)                                     # deg/h over 60 s
    horizontal = 15.041 * math.cos(35 * DEG)                                     # deg/h
    tilt = 3e-3 * math.tan(35 * DEG)                                             # rad
    assert s == pytest.approx(math.hypot(math.hypot(10.0, arw) / horizontal, tilt), rel=1e-3)
    assert al.gyrocompass_std(mems, 1e6, 35.0 * DEG) == pytest.approx(
        10.0 / horizontal, rel=0.01)                                             # ~0.81 rad
    assert not al.can_gyrocompass(mems, 600.0, 35.0 * DEG)
    tactical = noise_of_model(sim.ImuErrorModel.preset("tactical"))               # 1 deg/h
    assert not al.can_gyrocompass(tactical, 120.0, 35.0 * DEG)
    nav = noise_si(**NAV_GRADE)
    assert al.can_gyrocompass(nav, 120.0, 35.0 * DEG)
    assert not al.can_gyrocompass(nav, 120.0, 89.9 * DEG)                          # near the pole
    assert al.gyrocompass_std(nav, 120.0, 80.0 * DEG) > al.gyrocompass_std(nav, 120.0, 35.0 * DEG)


def test_gyrocompass_std_is_consistent_monte_carlo(rng):
    noise = noise_si(gyro_arw=0.02, accel_vrw=0.02, gyro_bias=0.05, accel_bias=0.1)
    T, lat, roll, pitch = 300.0, 50.0 * DEG, 1.0 * DEG, 2.0 * DEG
    omega_n = earth.OMEGA_IE * np.array([math.cos(lat), 0.0, -math.sin(lat)])
    g_n = np.array([0.0, 0.0, 9.81])
    sigma = al.gyrocompass_std(noise, T, lat)
    errors = []
    for _ in range(400):
        yaw = rng.uniform(0, 2 * math.pi)
        C_b_n = frames.euler_to_dcm(roll, pitch, yaw)
        w = (C_b_n.T @ omega_n + noise.gyro_bias_std * rng.standard_normal(3)
             + math.sqrt(noise.gyro_psd / T) * rng.standard_normal(3))
        f = (-C_b_n.T @ g_n + noise.accel_bias_std * rng.standard_normal(3)
             + math.sqrt(noise.accel_psd / T) * rng.standard_normal(3))
        r, p = al.level(f)
        errors.append(yaw_error(al.gyrocompass(w, r, p, lat), yaw))
    rms = math.sqrt(np.mean(np.square(errors))) / sigma
    assert 0.85 < rms < 1.15, rms


def test_align_gyrocompasses_a_simulated_navigation_grade_imu():
    model = sim.ImuErrorModel(gyro_arw=0.005, accel_vrw=0.01, gyro_bias_std=0.01,
                              accel_bias_std=0.05)
    r = sim.simulate("stationary", duration=120.0, imu_rate=50.0, imu_errors=model, seed=3)
    res = al.align(r.imu, r.gnss, noise_of_model(model))
    assert "gyrocompassing" in res.method
    assert res.roll_pitch_time == res.yaw_time == r.imu.time[0]
    truth = np.array([r.truth.states.roll[0], r.truth.states.pitch[0], r.truth.states.yaw[0]])
    err = np.array([res.attitude[0] - truth[0], res.attitude[1] - truth[1],
                    yaw_error(res.attitude[2], truth[2])])
    assert abs(err[2]) < 0.5 * DEG
    assert np.all(np.abs(err) < 3 * res.attitude_std)
    assert res.gyro_bias_b is None                  # horizontal bias is inside the yaw


# ------------------------------------------------------------------------------ motion levelling
def rolling_body(roll0, pitch, roll_rate, a_n=np.zeros(3), yaw=0.0, duration=2.0, rate=100.0,
                 g=9.8):
    """Exact increments of a body rolling at roll_rate (rad/s) with fixed pitch/yaw while the
    vehicle accelerates at a_n (local NED, m/s^2); Earth rate neglected. Returns time, dth, dv."""
    n = int(round(duration * rate))
    time = np.arange(n + 1) / rate
    dth = np.tile([roll_rate / rate, 0.0, 0.0], (n + 1, 1))
    u = np.asarray(a_n) - [0.0, 0.0, g]                   # f^n = a - g^n
    dv = np.zeros((n + 1, 3))
    nodes, weights = np.polynomial.legendre.leggauss(6)
    for k in range(1, n + 1):
        for x, w in zip(nodes, weights):
            tk = time[k - 1] + 0.5 * (x + 1) / rate
            C = frames.euler_to_dcm(roll0 + roll_rate * tk, pitch, yaw)
            dv[k] += 0.5 * w / rate * (C.T @ u)
    return time, dth, dv


def test_motion_level_removes_the_rotation_during_the_span():
    time, dth, dv = rolling_body(5 * DEG, -3 * DEG, 15 * DEG)      # rolls 5 -> 35 deg in 2 s
    roll, pitch = al.motion_level(time, dth, dv, 0, len(time))
    assert abs(roll - 5 * DEG) < 0.01 * DEG and abs(pitch + 3 * DEG) < 0.01 * DEG
    plain = al.level(dv[1:].sum(axis=0))                          # the plain mean: ~20 deg
    assert abs(plain[0] - 20 * DEG) < 1 * DEG


def test_motion_level_removes_the_acceleration():
    a_n = np.array([1.5, -0.8, 0.1])
    yaw = 230 * DEG
    time, dth, dv = rolling_body(2 * DEG, 4 * DEG, 0.0, a_n, yaw)
    roll, pitch = al.motion_level(time, dth, dv, 0, len(time), a_n, yaw)
    assert abs(roll - 2 * DEG) < 1e-3 * DEG and abs(pitch - 4 * DEG) < 1e-3 * DEG
    unc = al.motion_level(time, dth, dv, 0, len(time))
    assert max(abs(unc[0] - 2 * DEG), abs(unc[1] - 4 * DEG)) > 5 * DEG


# ----------------------------------------------------------------------------------- GNSS course
def synthetic_gnss(rng, heading_deg, rate=4.0, duration=10.0, v_max=10.0, velocity=True,
                   sigma_v=0.05, sigma_p=0.02):
    """A straight-line start: speed v(t) = v_max t / duration along heading, from 40 N 105 W."""
    t = np.arange(0, duration + 1e-9, 1.0 / rate)
    speed = v_max * t / duration
    dist = 0.5 * v_max * t ** 2 / duration
    h = heading_deg * DEG
    north, east = dist * math.cos(h), dist * math.sin(h)
    north = north + sigma_p * rng.standard_normal(t.size)
    east = east + sigma_p * rng.standard_normal(t.size)
    lat, lon, hgt = pymap3d.ned2geodetic(north, east, 0.0 * t, 40.0, -105.0, 1500.0)
    vel = np.column_stack([speed * math.cos(h), speed * math.sin(h), 0 * t])
    vel = vel + sigma_v * rng.standard_normal(vel.shape)
    n = t.size
    return datafiles.GnssData("synthetic", 5000.0 + t, np.asarray(lat), np.asarray(lon),
                       np.asarray(hgt), np.full((n, 3), sigma_p),
                       vel if velocity else None, np.full((n, 3), sigma_v) if velocity else None)


@pytest.mark.parametrize("heading", [300.0, 0.2, 359.7, 90.0])
def test_yaw_from_gnss_velocity(rng, heading):
    g = synthetic_gnss(rng, heading)
    t, yaw, std = al.yaw_from_gnss(g)
    speed = np.hypot(g.vel_ned[:, 0], g.vel_ned[:, 1])
    k = int(np.flatnonzero(speed > 3.0)[0])
    assert t == g.time[k]
    assert 0.0 <= yaw < 2 * math.pi
    assert abs(yaw_error(yaw, heading * DEG)) < 3 * math.sqrt((0.05 / speed[k]) ** 2)
    assert std == pytest.approx(math.hypot(0.05 / speed[k], 2.0 * DEG), rel=0.02)
    later = al.yaw_from_gnss(g, after=g.time[k] + 2.0)
    assert later[0] >= g.time[k] + 2.0
    assert al.yaw_from_gnss(g, speed_threshold=20.0) is None


@pytest.mark.parametrize("heading", [120.0, 359.5])
def test_yaw_from_gnss_positions(rng, heading):
    g = synthetic_gnss(rng, heading, rate=10.0, velocity=False)
    t, yaw, std = al.yaw_from_gnss(g, sideslip_std=0.0, timing_std=0.0)
    assert abs(yaw_error(yaw, heading * DEG)) < max(3 * std, 1e-3)
    assert abs(yaw_error(yaw, heading * DEG)) < 1.0 * DEG
    # the epoch is the midpoint of a pair ~1 s apart whose mean speed passes 3 m/s
    assert (t - 5000.0) * 1.0 == pytest.approx(3.0, abs=0.11)
    series = al.course_over_ground(g)
    assert series.source == "positions"
    tc, course, speed, _ = al.course_at(g, t)
    assert tc == t and course == yaw and speed > 3.0


def test_yaw_from_simulated_car_course():
    r = sim.simulate("car", duration=40.0, imu_errors="mems", seed=2)
    t, yaw, std = al.yaw_from_gnss(r.gnss)
    k = int(np.argmin(np.abs(r.truth.time - t)))
    assert abs(yaw_error(yaw, r.truth.states.yaw[k])) < 3 * std
    assert 22.0 < t - r.t0 < 25.0                 # speed 12 S((tau - 20)/8) passes 3 m/s at ~23.3 s


# -------------------------------------------------------------------------- stationary detection
@pytest.mark.parametrize("grade", ["perfect", "mems", "consumer"])
def test_detect_stationary_simulated_car(grade):
    r = sim.simulate("car", duration=40.0, imu_errors=grade, seed=4)     # 20 s at rest, then off
    noise = noise_of_model(r.imu_errors)
    period = al.detect_stationary(r.imu.time, r.imu.dtheta_b, r.imu.dv_b, noise)
    assert period is not None
    assert period.duration == pytest.approx(20.0, abs=1.0)
    assert period.start_index == 0 and period.start_time == r.imu.time[0]
    assert period.end_time == r.imu.time[period.end_index - 1]


def test_detect_stationary_whole_log_and_too_short():
    r = sim.simulate("stationary", duration=15.0, imu_errors="mems", seed=5)
    noise = noise_of_model(r.imu_errors)
    period = al.detect_stationary(r.imu.time, r.imu.dtheta_b, r.imu.dv_b, noise)
    assert period.end_index == len(r.imu.time)
    assert period.duration == pytest.approx(15.01, abs=1e-6)
    n = 150                                                  # 1.5 s < min_duration
    assert al.detect_stationary(r.imu.time[:n], r.imu.dtheta_b[:n], r.imu.dv_b[:n], noise) is None


def test_detect_stationary_none_when_turning_from_the_start():
    prof = Profile("turning", {"speed": 8.0, "heading": 0.4},
                   (Event("heading", 0.2, 6.0, 1.0), Event("speed", 3.0, 5.0, 4.0)), k_roll=-0.05)
    r = sim.simulate(prof, duration=20.0, imu_errors="mems", seed=6)
    noise = noise_of_model(r.imu_errors)
    assert al.detect_stationary(r.imu.time, r.imu.dtheta_b, r.imu.dv_b, noise) is None


def test_align_uses_gnss_speed_against_constant_velocity():
    # 10 s of constant velocity on a smooth road look like rest to an IMU; GNSS says otherwise
    prof = Profile("cruise", {"speed": 10.0, "heading": 1.0},
                   (Event("heading", 10.0, 6.0, 0.5),), k_roll=-0.05)
    r = sim.simulate(prof, duration=20.0, imu_errors="mems", seed=7)
    noise = noise_of_model(r.imu_errors)
    assert al.detect_stationary(r.imu.time, r.imu.dtheta_b, r.imu.dv_b, noise) is not None
    res = al.align(r.imu, r.gnss, noise)
    assert res.stationary is None and res.method.startswith("in motion")
    k = int(np.searchsorted(r.truth.time, res.roll_pitch_time))
    truth = r.truth.states
    assert abs(res.attitude[0] - truth.roll[k]) < 3 * res.attitude_std[0]
    assert abs(res.attitude[1] - truth.pitch[k]) < 3 * res.attitude_std[1]
    ky = int(np.argmin(np.abs(r.truth.time - res.yaw_time)))
    assert abs(yaw_error(res.attitude[2], truth.yaw[ky])) < 3 * res.attitude_std[2]


# ------------------------------------------------------------------------------ align (simulated)
def test_align_simulated_mems_car_levels_and_takes_the_course():
    r = sim.simulate("car", duration=40.0, imu_errors="mems", seed=8)
    noise = noise_of_model(r.imu_errors)
    res = al.align(r.imu, r.gnss, noise)
    assert res.method.startswith("levelling") and "GNSS course" in res.method
    assert res.stationary.duration == pytest.approx(20.0, abs=1.0)
    assert res.roll_pitch_time == r.imu.time[0] and res.yaw_time > res.stationary.end_time
    s = r.truth.states
    assert abs(res.attitude[0] - s.roll[0]) < 3 * res.attitude_std[0]
    assert abs(res.attitude[1] - s.pitch[0]) < 3 * res.attitude_std[1]
    k = int(np.argmin(np.abs(r.truth.time - res.yaw_time)))
    assert abs(yaw_error(res.attitude[2], s.yaw[k])) < 3 * res.attitude_std[2]
    assert res.attitude_std[2] >= al.MIN_COURSE_YAW_STD
    # by-products: the gyro bias (to the Earth-rate horizontal sigma) and vertical accel bias
    b_g, b_a = r.truth.gyro_bias[0], r.truth.accel_bias[0]
    assert np.all(np.abs(res.gyro_bias_b - b_g) < 3 * res.gyro_bias_std)
    C_b_n = frames.euler_to_dcm(s.roll[0], s.pitch[0], s.yaw[0])
    assert abs((C_b_n @ (res.accel_bias_b - b_a))[2]) < 3e-3             # m/s^2, vertical


def test_align_fails_cleanly_without_any_heading_source():
    r = sim.simulate("stationary", duration=20.0, imu_errors="mems", seed=9)
    with pytest.raises(InputError, match="attitude"):
        al.align(r.imu, r.gnss, noise_of_model(r.imu_errors))


# ------------------------------------------------------------------------------------ real logs
def load(name):
    base = REAL / name
    if not (base / "imu.csv").exists():
        pytest.skip(f"{base} not available")
    return (datafiles.read_imu(base / "imu.csv"), datafiles.read_gnss(base / "gnss.csv"),
            config.load_config(base / "config.toml"))


@pytest.fixture(scope="module")
def rtklib():
    return load("rtklibexplorer_drive")


def test_rtklibexplorer_stationary_and_levelling(rtklib):
    imu, gnss, cfg = rtklib
    period = al.detect_stationary(imu.time, imu.dtheta_b, imu.dv_b, cfg.imu)
    # parked with the engine running; GNSS speed leaves 0 at +34.3 s (measured: 33.5 s)
    assert period is not None and 30.0 < period.duration < 34.5
    roll, pitch = al.level(period.f_mean_b)
    assert abs(roll - (-1.165 * DEG)) < 0.05 * DEG and abs(pitch - (-0.038 * DEG)) < 0.05 * DEG
    # the README's exact method: levelling the first 30 s
    first = imu.time < imu.time[0] + 30.0
    dt = np.diff(imu.time, prepend=2 * imu.time[0] - imu.time[1])
    roll30, pitch30 = al.level(imu.dv_b[first].sum(axis=0) / dt[first].sum())
    assert abs(roll30 - (-1.165 * DEG)) < 0.001 * DEG and abs(pitch30 - (-0.038 * DEG)) < 0.001 * DEG
    # parked gyro mean [83, -237, -624] deg/h (README; its averaging span is not stated)
    w = period.omega_mean_b / DEG_H
    assert abs(w[0] - 83) < 5 and abs(w[1] + 237) < 25 and abs(w[2] + 624) < 5


def test_rtklibexplorer_align_course_and_readme_yaw(rtklib):
    imu, gnss, cfg = rtklib
    res = al.align(imu, gnss, cfg.imu)
    assert "GNSS course" in res.method           # 720 deg/h gyro: no gyrocompassing
    # README: u-blox course 341.92 deg at the first epoch above 3 m/s (243300.75)
    assert res.yaw_time == pytest.approx(243300.75, abs=0.002)
    assert res.attitude[2] == pytest.approx(341.92 * DEG, abs=0.01 * DEG)
    # README: yaw 355.28 deg at the first IMU epoch = course minus the gyro yaw change since
    # then, with the parked gyro mean removed; check the hand-over by the same propagation
    t, dt = imu.time, np.diff(imu.time, prepend=2 * imu.time[0] - imu.time[1])
    C = frames.euler_to_dcm(res.attitude[0], res.attitude[1], 0.0)
    bias = res.stationary.omega_mean_b
    for k in range(1, int(np.searchsorted(t, res.yaw_time)) + 1):
        part = min(1.0, (res.yaw_time - t[k - 1]) / dt[k])
        C = C @ frames.rotation_matrix((imu.dtheta_b[k] - bias * dt[k]) * part)
    yaw0 = (res.attitude[2] - frames.dcm_to_euler(C)[2]) % (2 * math.pi)
    assert abs(yaw_error(yaw0, 355.282 * DEG)) < 0.1 * DEG
    assert np.all(np.abs(res.gyro_bias_b - bias) < 15 * DEG_H)       # Earth rate <= 15 deg/h
    assert res.accel_bias_b[2] == pytest.approx(-0.137, abs=0.01)    # reads 1.4 % high at rest


@pytest.mark.parametrize("name", ["psins_fog_mems", "comma2k19_example1"])
def test_real_logs_starting_in_motion(name):
    imu, gnss, cfg = load(name)
    assert al.detect_stationary(imu.time, imu.dtheta_b, imu.dv_b, cfg.imu) is None
    res = al.align(imu, gnss, cfg.imu)
    assert res.stationary is None and res.method.startswith("in motion")
    truth = datafiles.read_table(REAL / name / "truth.csv")
    rp = np.array([np.interp(res.roll_pitch_time, truth["time"], truth[c]) for c in ("roll", "pitch")])
    err = np.abs(np.degrees(res.attitude[:2]) - rp)
    assert np.all(err < 1.0) and np.all(err < 3 * np.degrees(res.attitude_std[:2]))   # measured <= 0.33
    yaw_true = np.interp(res.yaw_time, truth["time"], np.unwrap(truth["yaw"] * DEG))
    assert abs(yaw_error(res.attitude[2], yaw_true)) < 3 * res.attitude_std[2]
