"""Tests of the simulator: the truth proves itself, independently of any navigation code.

- truth self-consistency: position vs velocity (integral and finite differences), velocity vs
  acceleration, attitude vs omega_tb_b;
- the exact IMU: an independent RK4 of the t-frame truth equations (seed Eq. 1, 4, 8) driven by
  the analytic omega_ib_b, f_ib_b reproduces the truth; the increments match a finer quadrature;
- seeded statistics of every Eq. 15-16 term; GNSS lever-arm geometry, noise, outages, timing;
- the files follow docs/formats.md (read back with datafiles), the config parses, the CLI hook.
"""
from __future__ import annotations

import argparse
import math
import tomllib

import numpy as np
import pymap3d
import pytest

from ins_gnss import frames, datafiles, scenarios
from ins_gnss import simulate as sim
from ins_gnss.errors import InputError
from ins_gnss.frames import skew

FRAME = frames.TangentialFrame(35.0, 139.0, 40.0)
ALLOWED_KEYS = {
    "imu": {"gyro_arw", "accel_vrw", "gyro_bias_std", "accel_bias_std", "gyro_bias_instability",
            "accel_bias_instability", "bias_corr_time", "accel_scale_factor_std",
            "gyro_scale_factor_std", "accel_misalignment_std", "gyro_misalignment_std"},
    "gnss": {"lever_arm", "correlation_time", "correlated_fraction"},
    "initial": {"attitude", "attitude_std", "velocity", "velocity_std", "origin"},
}


@pytest.fixture(scope="module", params=["car", "aircraft"])
def profile(request):
    return scenarios.make_profile(request.param, 600.0)


@pytest.fixture(scope="module")
def car_mems():
    return sim.simulate("car", duration=120.0, imu_errors="mems", seed=7,
                        outages=[(30.0, 12.5), (80.2, 5.0)])


def fd5(x, h):
    """Five-point central difference at the middle sample of x (..., 5, 3)."""
    return (x[:, 0] - 8.0 * x[:, 1] + 8.0 * x[:, 3] - x[:, 4]) / (12.0 * h)


# --------------------------------------------------------------------------------- truth ------

def test_profiles_cover_the_required_motion():
    car = sim.truth_states(scenarios.make_profile("car", 600.0), FRAME, np.arange(0, 600, 0.1))
    speed = np.linalg.norm(car.v_eb_n, axis=1)
    assert np.all(speed[car.tau < 20.0] == 0.0)                 # stationary start
    assert 24.0 < speed.max() <= 25.0 + 1e-9
    yaw_rate = car.omega_tb_b[:, 2]
    assert yaw_rate.max() > 0.2 and yaw_rate.min() < -0.2        # right and left turns
    assert car.pitch.max() > 0.05 and car.pitch.min() < -0.03    # climbs and descents
    assert np.abs(car.roll).max() < 3 * frames.DEG               # car roll small
    air = sim.truth_states(scenarios.make_profile("aircraft", 600.0), FRAME, np.arange(0, 600, 0.1))
    speed = np.linalg.norm(air.v_eb_n, axis=1)
    assert speed.max() > 90.0 and speed[air.tau > 60].min() > 60.0
    assert air.roll.max() > 30 * frames.DEG and air.roll.min() < -30 * frames.DEG
    # coordinated turn: roll = atan(v yaw_rate / g)
    prof = scenarios.make_profile("aircraft", 600.0).evaluate(air.tau)
    np.testing.assert_allclose(np.tan(air.roll), prof.speed * prof.heading_dot / scenarios.G_REF,
                               atol=1e-12)


def test_position_is_the_integral_of_velocity(profile):
    """r_tb^t from the geodetic solution on the 100 Hz grid vs an independent 6-node quadrature
    of v_tb^t = C_n^t v^n on a 20 Hz grid, over 10 minutes."""
    coarse = sim.solve_path(profile, FRAME, np.arange(-1, 60001) / 100.0)
    fine = sim.solve_path(profile, FRAME, np.arange(0, 12001) * 0.05, n_nodes=6, max_step=0.05)
    k = sim.kinematics(profile, FRAME, fine.nodes.ravel(), fine.geo_nodes.reshape(-1, 3))
    h = np.diff(fine.knots)
    inc = (k.v_tb_t.reshape(fine.nodes.shape + (3,)) * (h[:, None] * fine.weights)[..., None]).sum(1)
    cumulative = np.concatenate([np.zeros((1, 3)), np.cumsum(inc, axis=0)])
    seconds = np.arange(0.0, 601.0)
    r_integral = cumulative[fine.index(seconds)] - cumulative[fine.index(np.array([0.0]))]
    r_truth = coarse.states(seconds).r_tb_t
    assert np.abs(r_truth[0]).max() == 0.0                      # the origin at the first row
    assert np.abs(r_truth - r_integral).max() < 1e-6            # m, over 600 s (1e-9 achieved)


def test_finite_differences_of_the_truth(profile):
    """dr/dt = v_tb^t, dv/dt = a_tb^t, dC_b^t/dt C_b^t^T = [C_b^t omega_tb^b x], in turns,
    climbs and accelerations."""
    centres = np.array([30.5, 47.3, 66.1, 90.2, 130.7, 200.3, 350.1, 420.6, 540.2])
    h = 0.01
    st = sim.truth_states(profile, FRAME, (centres[:, None] + np.arange(-2, 3) * h).ravel())
    shape = (centres.size, 5, 3)
    r, v, a = (x.reshape(shape) for x in (st.r_tb_t, st.v_tb_t, st.a_tb_t))
    assert np.abs(fd5(r, h) - v[:, 2]).max() < 1e-6             # m/s (rounding of r ~1e-9 m)
    assert np.abs(fd5(v, h) - a[:, 2]).max() < 1e-7             # m/s^2
    C = st.C_b_t.reshape(centres.size, 5, 3, 3)
    w = st.omega_tb_b.reshape(shape)
    for i in range(centres.size):
        phi = np.array([frames.rotation_vector(C[i, j] @ C[i, 2].T) for j in range(5)])
        omega_tb_t = fd5(phi[None], h)[0]
        assert np.abs(omega_tb_t - C[i, 2] @ w[i, 2]).max() < 1e-9   # rad/s
    # Euler angles are relative to local NED: C_b^n = C_t^n(position) C_b^t
    C_t_n = FRAME.C_t_n_many(st.lat / frames.DEG, st.lon / frames.DEG)
    roll, pitch, yaw = frames.dcm_to_euler(C_t_n @ st.C_b_t)
    np.testing.assert_allclose(roll, st.roll, atol=1e-12)
    np.testing.assert_allclose(pitch, st.pitch, atol=1e-12)
    np.testing.assert_allclose(np.cos(yaw - st.yaw), 1.0, atol=1e-15)
    np.testing.assert_allclose(np.einsum("nji,nj->ni", C_t_n, st.v_eb_n), st.v_tb_t, atol=1e-12)


def test_integrated_gyro_rate_reproduces_the_attitude_change(profile):
    """RK4 of Cdot_b^t = C_b^t [omega_ib^b x] - [omega_ie^t x] C_b^t (seed Eq. 1) over single
    10 ms IMU intervals, 16 steps, from the analytic omega_ib^b: the truth at the end to 1e-12."""
    dt, m = 0.01, 16
    starts = np.array([14.0, 33.21, 67.5, 92.05, 105.3, 120.77, 160.0, 230.4, 300.12, 455.55])
    fine = sim.truth_states(profile, FRAME,
                            (starts[:, None] + np.arange(2 * m + 1) * (dt / (2 * m))).ravel())
    omega = fine.omega_ib_b.reshape(starts.size, 2 * m + 1, 3)
    C_truth = fine.C_b_t.reshape(starts.size, 2 * m + 1, 3, 3)
    W = skew(FRAME.omega_ie_t)

    def rate(C, w):
        return C @ skew(w) - W @ C

    h = dt / m
    for i in range(starts.size):
        C = C_truth[i, 0].copy()
        for j in range(m):
            w0, w1, w2 = omega[i, 2 * j], omega[i, 2 * j + 1], omega[i, 2 * j + 2]
            k1 = rate(C, w0)
            k2 = rate(C + 0.5 * h * k1, w1)
            k3 = rate(C + 0.5 * h * k2, w1)
            k4 = rate(C + h * k3, w2)
            C = C + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        assert np.linalg.norm(frames.rotation_vector(C_truth[i, -1] @ C.T)) < 1e-12


@pytest.mark.parametrize("name, start", [("car", 15.0), ("aircraft", 95.0)])
def test_reference_integrator_reproduces_the_truth(name, start):
    """Independent RK4 (20 ms) of the truth equations in t (seed Eq. 1, 4, 8, gravity_t)
    driven by the analytic omega_ib^b and f_ib^b over 60 s of manoeuvres: tests gravity,
    Coriolis and Earth rate in the inverse mechanization."""
    profile = scenarios.make_profile(name, 600.0)
    h, n = 0.02, 3000
    st = sim.truth_states(profile, FRAME, start + np.arange(2 * n + 1) * (h / 2))
    omega, f = st.omega_ib_b, st.f_ib_b
    W, omega_ie_t = skew(FRAME.omega_ie_t), FRAME.omega_ie_t

    def deriv(C, v, r, i):
        return (C @ skew(omega[i]) - W @ C,
                C @ f[i] + FRAME.gravity_t(r) - 2.0 * np.cross(omega_ie_t, v), v)

    C, v, r = st.C_b_t[0].copy(), st.v_tb_t[0].copy(), st.r_tb_t[0].copy()
    for j in range(n):
        k1 = deriv(C, v, r, 2 * j)
        k2 = deriv(C + 0.5 * h * k1[0], v + 0.5 * h * k1[1], r + 0.5 * h * k1[2], 2 * j + 1)
        k3 = deriv(C + 0.5 * h * k2[0], v + 0.5 * h * k2[1], r + 0.5 * h * k2[2], 2 * j + 1)
        k4 = deriv(C + h * k3[0], v + h * k3[1], r + h * k3[2], 2 * j + 2)
        C, v, r = (x + h / 6.0 * (a + 2 * b + 2 * c + d)
                   for x, a, b, c, d in zip((C, v, r), k1, k2, k3, k4))
    assert np.linalg.norm(st.r_tb_t[-1] - st.r_tb_t[0]) > 500.0    # it did move
    assert np.abs(r - st.r_tb_t[-1]).max() < 1e-5                  # m   (~1e-6 achieved)
    assert np.abs(v - st.v_tb_t[-1]).max() < 1e-7                  # m/s
    assert np.linalg.norm(frames.rotation_vector(st.C_b_t[-1] @ C.T)) < 1e-10   # rad


def test_increments_match_a_finer_quadrature(profile):
    """4 Gauss nodes per 10 ms interval vs 7 nodes on each quarter interval, 40 s in turns."""
    tau = 100.0 + np.arange(4001) / 100.0
    dtheta, dv = sim.true_increments(profile, FRAME, tau)
    dtheta_fine, dv_fine = sim.true_increments(profile, FRAME, tau, n_nodes=7, subdivide=4)
    assert np.abs(dtheta).max() > 5e-4                           # there is rotation
    assert np.abs(dtheta - dtheta_fine).max() < 1e-12            # rad
    assert np.abs(dv - dv_fine).max() < 1e-12                    # m/s


def test_increments_split_at_breakpoints_off_the_sample_grid():
    """Short, sharp steps whose breakpoints (where the 4th derivative jumps) fall inside IMU
    intervals: the quadrature split there matches a 16x finer one to rounding (without the
    split, 4 nodes across the kink are off by ~1e-10 rad, 1e-9 m/s)."""
    profile = scenarios.Profile("jerk", {"heading": 0.3}, (
        scenarios.Event("speed", 0.0, 5.0, 10.0),
        scenarios.Event("heading", 10.0033, 0.4, 0.02),
        scenarios.Event("gamma", 10.0071, 0.3, 0.002)))
    tau = 9.98 + np.arange(48) / 100.0
    a = sim.true_increments(profile, FRAME, tau)
    b = sim.true_increments(profile, FRAME, tau, n_nodes=6, subdivide=16)
    np.testing.assert_allclose(a[0][:, 2].sum(), 0.02, rtol=1e-3)   # the step is in there
    assert np.abs(a[0] - b[0]).max() < 1e-15                         # rad
    assert np.abs(a[1] - b[1]).max() < 1e-14                         # m/s
    # the breakpoints are honoured: a heading step inside one interval only
    c = sim.true_increments(profile, FRAME, np.array([10.0, 10.02]))
    np.testing.assert_allclose(c[0][0], a[0][2:4].sum(axis=0), rtol=0, atol=1e-15)


def test_stationary_imu_senses_gravity_and_earth_rate():
    result = sim.simulate("stationary", duration=20.0, imu_errors="perfect")
    C_b_t = result.truth.states.C_b_t[0]
    g_t = FRAME.gravity_t(np.zeros(3))
    dt = result.imu.dt
    # relative 1e-12: the sub-interval lengths tau_k - tau_{k-1} carry rounding ulp(tau) / dt
    np.testing.assert_allclose(result.imu.accel, np.tile(-C_b_t.T @ g_t, (2001, 1)), rtol=1e-12)
    np.testing.assert_allclose(result.imu.dtheta_b, np.tile(C_b_t.T @ FRAME.omega_ie_t * dt,
                                                            (2001, 1)), rtol=1e-12)
    assert np.abs(result.truth.states.r_tb_t).max() == 0.0
    np.testing.assert_allclose(result.truth.euler_deg[0], [0.3, 0.5, 30.7], atol=1e-12)
    assert np.all(result.imu.dtheta_b == result.imu.dtheta_true_b)   # perfect is bit-exact


# ------------------------------------------------------------------------------ IMU errors ----

def imu_error(result):
    """Measured minus true, as mean rates (rad/s, m/s^2)."""
    imu = result.imu
    return (imu.dtheta_b - imu.dtheta_true_b) / imu.dt, (imu.dv_b - imu.dv_true_b) / imu.dt


def test_white_noise_matches_arw_and_vrw():
    model = sim.ImuErrorModel(gyro_arw=0.3, accel_vrw=0.1)
    result = sim.simulate("stationary", duration=200.0, imu_errors=model, seed=3)
    dt = result.imu.dt
    n_g = result.imu.dtheta_b - result.imu.dtheta_true_b
    n_a = result.imu.dv_b - result.imu.dv_true_b
    arw = 0.3 * math.pi / 180.0 / 60.0                           # rad/sqrt(s)
    vrw = 0.1 / 60.0                                             # m/s/sqrt(s)
    np.testing.assert_allclose(n_g.std(axis=0), arw * math.sqrt(dt), rtol=0.02)
    np.testing.assert_allclose(n_a.std(axis=0), vrw * math.sqrt(dt), rtol=0.02)
    # rates form: std ARW / sqrt(dt); no bias, noise independent between samples
    np.testing.assert_allclose((n_g / dt).std(axis=0), arw / math.sqrt(dt), rtol=0.02)
    assert np.abs(n_g.mean(axis=0)).max() < 5 * arw * math.sqrt(dt) / math.sqrt(n_g.shape[0])
    lag1 = np.mean(n_a[1:] * n_a[:-1], axis=0) / n_a.var(axis=0)
    assert np.abs(lag1).max() < 0.03
    assert np.all(result.truth.gyro_bias == 0.0)


def test_turn_on_bias_is_constant_and_reported():
    model = sim.ImuErrorModel(gyro_bias_std=10.0, accel_bias_std=3.0)
    result = sim.simulate("car", duration=30.0, imu_errors=model, seed=11)
    e_g, e_a = imu_error(result)
    b_g, b_a = result.imu_realization.gyro_bias, result.imu_realization.accel_bias
    assert np.abs(e_g - b_g).max() < 1e-15 and np.abs(e_a - b_a).max() < 1e-12
    assert np.all(result.truth.gyro_bias == b_g) and np.all(result.truth.accel_bias == b_a)
    assert np.all(np.abs(b_g) > 0)
    # over many draws: N(0, sigma^2) per axis
    rng = np.random.default_rng(5)
    draws = np.array([np.concatenate([r.gyro_bias, r.accel_bias])
                      for r in (model.realize(rng) for _ in range(3000))])
    np.testing.assert_allclose(draws[:, :3].std(axis=0), 10.0 * sim.DEG_PER_HOUR, rtol=0.06)
    np.testing.assert_allclose(draws[:, 3:].std(axis=0), 3.0 * 9.80665e-3, rtol=0.06)


def test_gauss_markov_statistics_and_exact_recursion():
    rng = np.random.default_rng(2)
    sigma, tau, dt = 2.0, 1.0, 0.01
    normals = rng.standard_normal((201, 20000))
    b = sim.gauss_markov(normals, dt, sigma, tau)
    np.testing.assert_allclose(b[0].std(), sigma, rtol=0.03)       # stationary from the start
    np.testing.assert_allclose(b[-1].std(), sigma, rtol=0.03)
    corr = np.mean(b[0] * b[100]) / sigma ** 2                     # lag tau: exp(-1)
    assert abs(corr - math.exp(-1.0)) < 0.02
    # the blocked vectorized form equals the recursion (several blocks: tau/dt small)
    z = rng.standard_normal((1000, 3))
    b = sim.gauss_markov(z, dt, sigma, 0.05)
    phi = math.exp(-dt / 0.05)
    ref = np.empty_like(z)
    ref[0] = sigma * z[0]
    for k in range(1, z.shape[0]):
        ref[k] = phi * ref[k - 1] + math.sqrt(1 - phi ** 2) * sigma * z[k]
    assert np.abs(b - ref).max() < 1e-12


def test_bias_instability_path_is_the_reported_truth():
    model = sim.ImuErrorModel(gyro_bias_instability=3.0, accel_bias_instability=0.2,
                              bias_corr_time=5.0)
    result = sim.simulate("car", duration=60.0, imu_errors=model, seed=4)
    e_g, e_a = imu_error(result)
    assert np.abs(e_g - result.truth.gyro_bias).max() < 1e-15
    assert np.abs(e_a - result.truth.accel_bias).max() < 1e-12
    b = result.truth.gyro_bias
    assert np.abs(b[-1] - b[0]).max() > 0.1 * 3.0 * sim.DEG_PER_HOUR   # it wanders
    steps = np.diff(b, axis=0)                                     # sqrt(1-phi^2) sigma per step
    q = math.sqrt(-math.expm1(-2 * 0.01 / 5.0)) * 3.0 * sim.DEG_PER_HOUR
    np.testing.assert_allclose(steps.std(), q, rtol=0.03)


def test_scale_factor_misalignment_g_sensitivity_nonlinearity():
    M_g = [[300e-6, 1e-3, -2e-3], [0.5e-3, -200e-6, 1.5e-3], [-1e-3, 2e-3, 100e-6]]
    M_a = [[-400e-6, 2e-3, 1e-3], [-1e-3, 250e-6, -0.5e-3], [1.2e-3, -0.8e-3, 600e-6]]
    G_g = [[1.0, -2.0, 0.5], [0.3, 1.5, -1.0], [2.0, 0.2, -0.7]]      # deg/h/g
    K2 = [50.0, -30.0, 80.0]                                          # ug/g^2
    model = sim.ImuErrorModel(explicit_M_g=M_g, explicit_M_a=M_a, explicit_G_g=G_g,
                              explicit_K2_a=K2)
    result = sim.simulate("aircraft", duration=60.0, imu_errors=model)
    imu = result.imu
    omega, f = imu.dtheta_true_b / imu.dt, imu.dv_true_b / imu.dt
    G_si = np.asarray(G_g) * sim.DEG_PER_HOUR / 9.80665               # rad/s per m/s^2
    K2_si = np.asarray(K2) * 9.80665e-6 / 9.80665 ** 2               # per m/s^2
    expect_g = omega + omega @ np.asarray(M_g).T + f @ G_si.T
    expect_a = f + f @ np.asarray(M_a).T + K2_si * f ** 2
    np.testing.assert_allclose(imu.gyro, expect_g, rtol=0, atol=1e-15)
    np.testing.assert_allclose(imu.accel, expect_a, rtol=0, atol=1e-12)
    assert np.abs(imu.accel - f).max() > 1e-3                        # the terms are there
    # random draws have the stated sigmas: diagonal ppm, off-diagonal mrad, every G element
    model = sim.ImuErrorModel(gyro_scale_factor=500.0, gyro_misalignment=1.0,
                              accel_nonlinearity=20.0, gyro_g_sensitivity=2.0)
    rng = np.random.default_rng(9)
    r = [model.realize(rng) for _ in range(2000)]
    M = np.array([x.M_g for x in r])
    np.testing.assert_allclose(M[:, np.eye(3, dtype=bool)].std(), 500e-6, rtol=0.05)
    np.testing.assert_allclose(M[:, ~np.eye(3, dtype=bool)].std(), 1e-3, rtol=0.05)
    np.testing.assert_allclose(np.array([x.G_g for x in r]).std(),
                               2.0 * sim.DEG_PER_HOUR / 9.80665, rtol=0.05)
    np.testing.assert_allclose(np.array([x.K2_a for x in r]).std(),
                               20.0 * 9.80665e-6 / 9.80665 ** 2, rtol=0.05)
    assert np.all(np.array([x.M_a for x in r]) == 0.0)


def test_presets_and_overrides():
    mems = sim.ImuErrorModel.preset("mems")
    assert (mems.gyro_bias_std, mems.accel_bias_std, mems.gyro_arw, mems.accel_vrw,
            mems.gyro_bias_instability, mems.accel_bias_instability, mems.bias_corr_time) == \
        (10.0, 3.0, 0.3, 0.1, 3.0, 0.2, 1000.0)
    assert mems.unmodelled_terms() == {}
    assert sim.ImuErrorModel.preset("tactical").gyro_bias_std == 1.0
    assert sim.ImuErrorModel.preset("consumer").accel_bias_std == 10.0
    perfect = sim.IMU_PRESETS["perfect"]
    assert all(getattr(perfect, f) in (0.0, None) for f in perfect.__dataclass_fields__
               if f != "bias_corr_time")
    tuned = sim.ImuErrorModel.preset("mems", gyro_scale_factor=300.0)
    assert tuned.gyro_scale_factor == 300.0
    assert tuned.unmodelled_terms() == {}          # a config key now ([imu] gyro_scale_factor_std)
    assert sim.ImuErrorModel.preset("mems", gyro_g_sensitivity=2.0).unmodelled_terms() == \
        {"gyro_g_sensitivity": 2.0}
    with pytest.raises(InputError, match="gyro_arm"):
        sim.ImuErrorModel.preset("mems", gyro_arm=1.0)
    with pytest.raises(InputError, match="--imu"):
        sim.ImuErrorModel.preset("navigation")
    with pytest.raises(InputError, match="gyro_arw"):
        sim.simulate("car", duration=5.0, imu_errors=sim.ImuErrorModel(gyro_arw=-1.0))


# ------------------------------------------------------------------------------------ GNSS ----

def test_gnss_lever_arm_geometry():
    lever = np.array([0.8, -0.4, -1.5])
    result = sim.simulate("aircraft", duration=200.0, gnss_sigma_h=0.0, gnss_sigma_v=0.0,
                          gnss_sigma_vel=0.0, lever_arm_b=lever, gnss_rate=5.0)
    g = result.gnss
    r_ta_t = FRAME.from_geodetic(g.lat, g.lon, g.height)
    body = sim.truth_states(result.profile, FRAME, g.time - result.t0)
    np.testing.assert_allclose(np.linalg.norm(r_ta_t - body.r_tb_t, axis=1), np.linalg.norm(lever),
                               atol=1e-6)
    np.testing.assert_allclose(r_ta_t, body.r_tb_t + body.C_b_t @ lever, atol=1e-6)
    # antenna velocity = d/dt of the antenna position (finite differences), in local NED there
    h = 0.005
    tau = g.time[::50] - result.t0
    st = sim.truth_states(result.profile, FRAME, (tau[:, None] + np.arange(-2, 3) * h).ravel())
    r_a, _ = sim.antenna_states(st, lever)
    v_fd_t = fd5(r_a.reshape(tau.size, 5, 3), h)
    C_t_n = FRAME.C_t_n_many(g.lat[::50], g.lon[::50])
    np.testing.assert_allclose(g.vel_n[::50], np.einsum("nij,nj->ni", C_t_n, v_fd_t), atol=1e-5)
    omega_part = g.vel_n - np.einsum("nij,nj->ni", FRAME.C_t_n_many(g.lat, g.lon), body.v_tb_t)
    assert np.abs(omega_part).max() > 0.05                       # the rotation term matters


def test_gnss_noise_statistics():
    result = sim.simulate("stationary", duration=300.0, gnss_rate=10.0, gnss_sigma_h=1.5,
                          gnss_sigma_v=3.0, gnss_sigma_vel=0.1, seed=8, imu_errors="perfect")
    g = result.gnss
    lat_a, lon_a, h_a = FRAME.to_geodetic(g.r_ta_t)
    ned = np.column_stack(pymap3d.geodetic2ned(g.lat, g.lon, g.height, lat_a, lon_a, h_a))
    np.testing.assert_allclose(ned.std(axis=0), [1.5, 1.5, 3.0], rtol=0.06)
    assert np.abs(ned.mean(axis=0)).max() < 5 * 3.0 / math.sqrt(g.time.size)
    np.testing.assert_allclose(g.vel_n.std(axis=0), 0.1, rtol=0.06)
    assert np.all(g.sigma_ned == [1.5, 1.5, 3.0]) and np.all(g.sigma_vel == 0.1)


def test_gnss_times_and_outages(car_mems):
    r = car_mems
    tau = r.gnss.time - r.t0
    frac = np.mod(tau * 100.0, 1.0)
    assert np.all(np.abs(frac - 0.37) < 1e-6)                    # between IMU samples
    for start, length in [(30.0, 12.5), (80.2, 5.0)]:
        assert not np.any((tau >= start) & (tau <= start + length))
    assert np.any(np.abs(tau - 29.0037) < 1e-9) and np.any(np.abs(tau - 43.0037) < 1e-9)
    assert tau.size == 120 - 13 - 5                               # 0.0037 ... 119.0037 s
    full = sim.simulate("car", duration=120.0, imu_errors="mems", seed=7)
    keep = np.isin(np.round(full.gnss.time, 6), np.round(r.gnss.time, 6))
    assert np.all(full.gnss.lat[keep] == r.gnss.lat)             # an outage changes no other fix
    aligned = sim.simulate("car", duration=10.0, align_gnss=True, imu_errors="perfect")
    assert np.all(aligned.gnss.time == aligned.t0 + np.arange(11))
    assert np.all(np.isin(aligned.gnss.time, aligned.imu.time))


def test_reproducible_and_separate_streams(car_mems):
    again = sim.simulate("car", duration=120.0, imu_errors="mems", seed=7,
                         outages=[(30.0, 12.5), (80.2, 5.0)])
    for name in ("imu.dtheta_b", "imu.dv_b", "gnss.lat", "gnss.vel_n", "truth.accel_bias"):
        part, attr = name.split(".")
        assert np.array_equal(getattr(getattr(car_mems, part), attr),
                              getattr(getattr(again, part), attr)), name
    other = sim.simulate("car", duration=120.0, imu_errors="mems", seed=8)
    assert not np.array_equal(other.imu.dv_b, car_mems.imu.dv_b)
    louder = sim.simulate("car", duration=120.0, imu_errors="mems", seed=7, gnss_sigma_h=5.0,
                          outages=[(30.0, 12.5), (80.2, 5.0)])
    assert np.array_equal(louder.imu.dv_b, car_mems.imu.dv_b)        # GNSS noise apart from IMU
    assert not np.array_equal(louder.gnss.lat, car_mems.gnss.lat)
    noisier = sim.simulate("car", duration=120.0, seed=7, outages=[(30.0, 12.5), (80.2, 5.0)],
                           imu_errors=sim.ImuErrorModel.preset("mems", gyro_arw=1.0))
    assert np.array_equal(noisier.truth.gyro_bias, car_mems.truth.gyro_bias)
    assert np.array_equal(noisier.gnss.lat, car_mems.gnss.lat)


def test_bad_arguments_name_the_option():
    cases = [(dict(duration=-1.0), "--duration"), (dict(imu_rate=0.0), "--imu-rate"),
             (dict(gnss_rate=1000.0), "--gnss-rate"), (dict(origin=(95.0, 0.0, 0.0)), "--origin"),
             (dict(origin=(1.0, 2.0)), "--origin"), (dict(lever_arm_b=(1, 2, "x")), "--lever-arm"),
             (dict(outages=[(5.0, -1.0)]), "--outage"), (dict(truth_rate=30.0), "--truth-rate"),
             (dict(profile="boat"), "--profile"), (dict(imu_errors="best"), "--imu"),
             (dict(seed=-3), "--seed"), (dict(gnss_sigma_h=float("nan")), "--gnss-sigma")]
    for kwargs, option in cases:
        with pytest.raises(InputError, match=option):
            sim.simulate(**{"duration": 5.0, **kwargs})


# ----------------------------------------------------------------------------------- files ----

@pytest.mark.parametrize("form", ["increments", "rates"])
def test_files_follow_the_interface(car_mems, tmp_path, form):
    paths = sim.write_scenario(car_mems, tmp_path / "out", imu_form=form)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == \
        ["config.toml", "gnss.csv", "imu.csv", "truth.csv"]
    cols = datafiles.IMU_INCREMENT_COLUMNS if form == "increments" else datafiles.IMU_RATE_COLUMNS
    imu = datafiles.read_table(paths["imu"], cols)
    assert tuple(imu) == cols
    assert imu["time"][0] == 345600.0 and np.all(np.diff(imu["time"]) > 0)
    np.testing.assert_allclose(imu["time"], car_mems.imu.time, rtol=0, atol=1e-9)
    stored = np.column_stack([imu[c] for c in cols[1:]])
    expect = np.column_stack([car_mems.imu.dtheta_b, car_mems.imu.dv_b] if form == "increments"
                             else [car_mems.imu.gyro, car_mems.imu.accel])
    np.testing.assert_allclose(stored, expect, rtol=1e-15, atol=0)
    read = datafiles.read_imu(paths["imu"])                              # the package's own reader
    # rates x diff(time): the time column's float64 resolution at 3.5e5 s (6e-11 s) limits
    # the recovered increments to ~1e-8 relative in the rates form
    np.testing.assert_allclose(read.dv_b[1:], car_mems.imu.dv_b[1:],
                               rtol=1e-14 if form == "increments" else 3e-8)

    gnss = datafiles.read_table(paths["gnss"], datafiles.GNSS_POSITION_COLUMNS)
    assert tuple(gnss) == (datafiles.GNSS_POSITION_COLUMNS + datafiles.GNSS_SIGMA_COLUMNS +
                           datafiles.GNSS_VELOCITY_COLUMNS + datafiles.GNSS_VELOCITY_SIGMA_COLUMNS)
    r_file = FRAME.from_geodetic(gnss["lat"], gnss["lon"], gnss["height"])
    r_mem = FRAME.from_geodetic(car_mems.gnss.lat, car_mems.gnss.lon, car_mems.gnss.height)
    assert np.abs(r_file - r_mem).max() < 1e-5                   # m: %.12f deg, %.6f m
    datafiles.read_gnss(paths["gnss"])

    truth = datafiles.read_table(paths["truth"], datafiles.TRUTH_COLUMNS)
    assert tuple(truth)[:10] == datafiles.TRUTH_COLUMNS
    assert tuple(truth)[10:] == ("gyro_bias_x", "gyro_bias_y", "gyro_bias_z",
                                 "accel_bias_x", "accel_bias_y", "accel_bias_z")
    assert np.array_equal(truth["time"], imu["time"]) if form == "increments" else True
    assert np.all((truth["yaw"] >= 0.0) & (truth["yaw"] < 360.0))
    np.testing.assert_allclose(truth["accel_bias_y"], car_mems.truth.accel_bias[:, 1], rtol=1e-14)
    np.testing.assert_allclose(truth["vel_e"], car_mems.truth.states.v_eb_n[:, 1], atol=1e-12)

    text = paths["config"].read_text()
    assert "non-linearity" in text
    doc = tomllib.loads(text)
    assert set(doc) == set(ALLOWED_KEYS)
    for section, table in doc.items():
        assert set(table) <= ALLOWED_KEYS[section]
    np.testing.assert_allclose(doc["initial"]["attitude"],
                               [truth["roll"][0], truth["pitch"][0], truth["yaw"][0]], atol=1e-9)
    assert doc["imu"]["gyro_arw"] == 0.3 and doc["gnss"]["lever_arm"] == [0.5, 0.2, -1.0]
    assert doc["initial"]["origin"] == [35.0, 139.0, 40.0]
    from ins_gnss import config                                   # the package accepts it
    config.parse_config(doc, str(paths["config"]))


def test_optional_gnss_columns_and_truth_rate(tmp_path):
    result = sim.simulate("car", duration=20.0, imu_errors="perfect", gnss_velocity=False,
                          gnss_sigmas=False, truth_rate=10.0, gnss_sigma_h=0.0)
    paths = sim.write_scenario(result, tmp_path, include_origin=False)
    assert tuple(datafiles.read_table(paths["gnss"])) == datafiles.GNSS_POSITION_COLUMNS
    truth = datafiles.read_table(paths["truth"])
    np.testing.assert_allclose(np.diff(truth["time"]), 0.1, atol=1e-9)
    assert truth["time"][0] == result.imu.time[0] and truth["time"].size == 201
    assert "origin" not in tomllib.loads(paths["config"].read_text())["initial"]


# ------------------------------------------------------------------------------------- CLI ----

def parser():
    p = argparse.ArgumentParser(prog="ins-gnss")
    from ins_gnss.cli import simulate as command
    command.add_subcommand(p.add_subparsers(dest="command"))
    return p


def test_cli_writes_a_scenario(tmp_path):
    args = parser().parse_args(["simulate", "-o", str(tmp_path / "s"), "--profile", "aircraft",
                                "--duration", "12", "--imu-rate", "50", "--gnss-rate", "2",
                                "--imu", "tactical", "--form", "rates", "--seed", "3",
                                "--origin", "45.5,-73.6,30", "--lever-arm", "1,0,-0.5",
                                "--gnss-sigma", "2.5", "--outage", "3:2", "--outage", "8:1.5",
                                "--no-gnss-velocity", "--t0", "500000",
                                "--imu-param", "gyro_scale_factor=200",
                                "--imu-param", "accel_misalignment=0.5",
                                "--gnss-correlation-time", "60",
                                "--gnss-correlated-fraction", "0.7"])
    assert args.func(args) == 0
    imu = datafiles.read_table(tmp_path / "s" / "imu.csv", datafiles.IMU_RATE_COLUMNS)
    assert imu["time"][0] == 500000.0 and imu["time"].size == 601
    gnss = datafiles.read_table(tmp_path / "s" / "gnss.csv")
    assert "vel_n" not in gnss and abs(gnss["lat"][0] - 45.5) < 1e-3
    tau = gnss["time"] - 500000.0
    assert not np.any((tau >= 3) & (tau <= 5)) and not np.any((tau >= 8) & (tau <= 9.5))
    doc = tomllib.loads((tmp_path / "s" / "config.toml").read_text())
    assert doc["gnss"]["lever_arm"] == [1.0, 0.0, -0.5] and doc["imu"]["gyro_bias_std"] == 1.0
    # the true figures of the terms the filter models, in its keys' units (ppm; mrad -> ppm)
    assert doc["imu"]["gyro_scale_factor_std"] == 200.0
    assert doc["imu"]["accel_misalignment_std"] == pytest.approx(500.0)
    assert "gyro_misalignment_std" not in doc["imu"]
    assert doc["gnss"]["correlation_time"] == 60.0 and doc["gnss"]["correlated_fraction"] == 0.7


@pytest.mark.parametrize("option, value", [
    ("--duration", "ten"), ("--imu-rate", "-100"), ("--origin", "35,139"),
    ("--lever-arm", "a,b,c"), ("--outage", "30"), ("--imu", "navigation"), ("--form", "csv"),
    ("--profile", "boat"), ("--seed", "1.5"), ("--gnss-sigma", "nan"), ("--t0", "x"),
    ("--imu-param", "gyro_arm=1"), ("--gnss-rate", "0")])
def test_cli_bad_values_raise_one_line_input_error(tmp_path, option, value):
    args = parser().parse_args(["simulate", "-o", str(tmp_path / "bad"), "--duration", "5",
                                option, value])
    with pytest.raises(InputError) as info:
        args.func(args)
    message = str(info.value)
    assert option in message and "\n" not in message
    assert not (tmp_path / "bad").exists()
