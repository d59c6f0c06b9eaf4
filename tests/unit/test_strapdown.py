"""Mechanization against exact truth: stationary on the rotating Earth, chunking invariance."""
import numpy as np
import pytest

from ins_gnss import frames
from ins_gnss.strapdown import NavState, Strapdown, end_state

from support.helpers import random_rotation


def stationary_imu(frame, C_b_t, r_tb_t, n, dt):
    """Exact increments of an IMU at rest in t: omega = C_t_b omega_ie_t, f = -C_t_b g_t(r)."""
    omega_b = C_b_t.T @ frame.omega_ie_t
    f_b = -C_b_t.T @ frame.gravity_t(r_tb_t)
    return np.tile(omega_b * dt, (n, 1)), np.tile(f_b * dt, (n, 1))


@pytest.mark.parametrize("chunk", [1, 37, 4096])
def test_stationary_ten_minutes_stays_put(rng, frame, chunk):
    """Earth rate, Coriolis and gravity must cancel exactly: after 10 min at 100 Hz the
    position drifts < 1 mm, velocity < 1e-5 m/s and attitude < 1e-7 rad (a mechanization
    without Earth rate in the attitude update drifts by km)."""
    C0 = random_rotation(rng)
    r0 = np.array([10.0, -20.0, -30.0])
    n, dt = 60000 if chunk > 1 else 6000, 0.01
    dth, dv = stationary_imu(frame, C0, r0, n, dt)
    t0 = 345600.0
    time = t0 + dt * np.arange(1, n + 1)
    sd = Strapdown(frame)
    state = NavState(t0, C0.copy(), np.zeros(3), r0.copy())
    previous, gravity = None, sd.gravity_linearization(r0)
    for i in range(0, n, chunk):
        res = sd.mechanize(state, time[i:i + chunk], dth[i:i + chunk], dv[i:i + chunk], gravity,
                           previous)
        state, previous = end_state(state, res), res.previous
    assert np.linalg.norm(state.r_tb_t - r0) < 1e-3
    assert np.linalg.norm(state.v_tb_t) < 1e-5
    assert np.linalg.norm(frames.rotation_vector(state.C_b_t @ C0.T)) < 1e-7


def test_chunk_size_does_not_change_the_result(rng, frame):
    """The vectorized chunk (prefix products, fixed-point velocity) equals per-sample stepping."""
    n, dt = 500, 0.005
    dth = rng.normal(0, 0.01, (n, 3))
    dv = rng.normal(0, 0.05, (n, 3)) + np.array([0, 0, -9.8 * dt])
    time = 1000.0 + dt * np.arange(1, n + 1)
    results = []
    for chunk in (1, 7, n):
        sd = Strapdown(frame)
        state = NavState(1000.0, random_rotation(np.random.default_rng(1)), np.array([10.0, 0, 0]),
                         np.zeros(3), np.array([0.01, 0, 0]), np.array([0, 1e-4, 0]))
        previous = None
        for i in range(0, n, chunk):
            res = sd.mechanize(state, time[i:i + chunk], dth[i:i + chunk], dv[i:i + chunk],
                               gravity=sd.gravity_linearization(np.zeros(3)), previous=previous)
            state, previous = end_state(state, res), res.previous
        results.append(state)
    for other in results[1:]:
        np.testing.assert_allclose(other.r_tb_t, results[0].r_tb_t, atol=1e-9)
        np.testing.assert_allclose(other.v_tb_t, results[0].v_tb_t, atol=1e-10)
        np.testing.assert_allclose(other.C_b_t, results[0].C_b_t, atol=1e-12)


def test_bias_estimates_are_subtracted(frame):
    """Eq. 26-27: a bias that the IMU has and the state knows has no effect."""
    C0 = np.eye(3)
    n, dt = 1000, 0.01
    dth, dv = stationary_imu(frame, C0, np.zeros(3), n, dt)
    b_a, b_g = np.array([0.02, -0.01, 0.03]), np.array([1e-4, 2e-4, -3e-4])
    time = dt * np.arange(1, n + 1)
    clean = Strapdown(frame).mechanize(NavState(0.0, C0, np.zeros(3), np.zeros(3)), time, dth, dv)
    biased = Strapdown(frame).mechanize(NavState(0.0, C0, np.zeros(3), np.zeros(3), b_a, b_g),
                                        time, dth + b_g * dt, dv + b_a * dt)
    np.testing.assert_allclose(biased.r_tb_t, clean.r_tb_t, atol=1e-10)
    np.testing.assert_allclose(biased.C_b_t, clean.C_b_t, atol=1e-13)


def test_estimated_misalignment_is_corrected(frame):
    """A perfect IMU whose readings suffer scale factors and misalignment (seed Eq. 15-16,
    omega~ = (I + S + M) omega): a state that knows S and M (s_g, m_g, s_a, m_a; the strapdown's
    correction (I + diag(s) + M)^-1) follows the truth through 120 s of a car drive within
    1 cm (measured 1.5 mm); the same state knowing only S is off by 215 m."""
    from ins_gnss import error_model as em
    from ins_gnss import simulate
    M_g = np.array([[2e-3, 1e-3, -2e-3], [3e-3, -1e-3, 1.5e-3], [-1e-3, 2.5e-3, 1e-3]])
    M_a = np.array([[-1e-3, 2e-3, 3e-3], [-2e-3, 2e-3, -1e-3], [1e-3, -3e-3, -2e-3]])
    errors = simulate.ImuErrorModel.preset("perfect", explicit_M_g=M_g.tolist(),
                                           explicit_M_a=M_a.tolist())
    result = simulate.simulate(profile="car", duration=120.0, imu_rate=100.0, imu_errors=errors,
                               seed=2)
    imu, truth = result.imu, result.truth
    assert truth.time[0] == imu.time[0]
    k = truth.states
    off = [M[i, j] for M in (M_a, M_g) for i, j in em.OFF_DIAGONAL]
    final = []
    for m_a, m_g in ((off[:6], off[6:]), (np.zeros(6), np.zeros(6))):
        state = NavState(imu.time[0], k.C_b_t[0].copy(), k.v_tb_t[0].copy(), k.r_tb_t[0].copy(),
                         s_a=np.diag(M_a).copy(), s_g=np.diag(M_g).copy(),
                         m_a=np.array(m_a), m_g=np.array(m_g))
        sd = Strapdown(result.frame)
        previous = None
        for i in range(1, len(imu.time), 1000):
            sl = slice(i, min(i + 1000, len(imu.time)))
            res = sd.mechanize(state, imu.time[sl], imu.dtheta_b[sl], imu.dv_b[sl],
                               previous=previous)
            state, previous = end_state(state, res), res.previous
        final.append(np.linalg.norm(state.r_tb_t - k.r_tb_t[-1]))
    assert final[0] < 0.01, final
    assert final[1] > 1.0, final
