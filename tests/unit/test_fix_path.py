"""The per-fix shortcuts compute what the general code computes: the direct path of
one covariance interval (kernels.interval) against interval_system_matrices +
discretize_composed (interval_model.IntervalModel's two paths), LAPACK's dgesv against
np.linalg, and the float-arithmetic GNSS innovations against the same equations in numpy."""
import numpy as np
import pytest

from ins_gnss import error_model as em
from ins_gnss import frames, simulate
from ins_gnss.filter import inverse, solve
from ins_gnss.initialization import find_start
from ins_gnss.interval_model import IntervalModel, interval_system_matrices
from ins_gnss.measurements import gnss
from ins_gnss.navigator import Navigator
from ins_gnss.strapdown import NavState, Strapdown

from support.scenarios import as_inputs


@pytest.fixture(scope="module")
def navigator():
    result = simulate.simulate(profile="car", duration=30.0, imu_rate=100.0, gnss_rate=1.0,
                               imu_errors="mems", seed=5)
    imu, gnss_data, config = as_inputs(result)
    start = find_start(config, imu, gnss_data)
    return Navigator(config, start.initial, frame=start.frame)


def test_one_interval_path_equals_the_composed_one(navigator, rng):
    """IntervalModel.matrices of one interval (the kernel `interval`, F built in C from the
    sums) against the same interval's F built in Python (interval_system_matrices) and
    discretized by discretize_composed, as several intervals are."""
    nav = navigator
    model = IntervalModel(nav.layout, em.noise_psd_for(nav.layout, nav.config.imu),
                          nav.frame.omega_ie_t)
    gravity = Strapdown(nav.frame).gravity_linearization(nav.state.r_tb_t)
    for T in (0.004, 0.05, 0.1, 0.37):
        C = frames.rotation_matrix(rng.normal(size=3))
        C_dt = (C + 1e-4 * rng.normal(size=(3, 3))) * T      # a mean attitude, slightly off
        dv_t = np.array([1.2, -0.4, -9.8]) * T + 0.01 * rng.normal(size=3)
        Phi, Q = model.matrices(gravity, np.array([T]), dv_t[None], C_dt[None], None, None,
                                nav.state)
        F, _ = interval_system_matrices(nav.layout, model.constant_part(gravity), np.array([T]),
                                        dv_t[None], C_dt[None])
        Phi_ref, Q_ref = em.discretize_composed(F, model.G_iso[None], model.q_iso, [T])
        np.testing.assert_allclose(Phi[0], Phi_ref[0], rtol=0, atol=1e-14)
        # Q to 1e-13 of sqrt(Q_ii Q_jj): the kernel (kernels.interval) sums in another order
        # than numpy, so the cross terms that cancel to ~1e-24 differ in their own digits
        scale = np.sqrt(np.outer(np.diag(Q_ref[0]), np.diag(Q_ref[0])))
        assert (np.abs(Q[0] - Q_ref[0]) / scale).max() < 1e-13
        # two intervals composed (the Python path) end where the two one-interval steps do
        Phi_2, Q_2 = model.matrices(gravity, np.array([T, T]), np.stack([dv_t, dv_t]),
                                    np.stack([C_dt, C_dt]), None, None, nav.state)
        np.testing.assert_allclose(Phi_2[1], Phi[0] @ Phi[0], rtol=0, atol=1e-13)
        np.testing.assert_allclose(Q_2[1], Phi[0] @ Q[0] @ Phi[0].T + Q[0], rtol=0,
                                   atol=1e-12 * np.abs(Q_2[1]).max())


def test_lapack_solve_and_inverse_match_numpy(rng):
    for m in (1, 3, 6, 9):
        A = rng.normal(size=(m, m))
        S = A @ A.T + m * np.eye(m)
        b = rng.normal(size=m)
        np.testing.assert_allclose(solve(S, b), np.linalg.solve(S, b), rtol=1e-13, atol=0)
        np.testing.assert_allclose(inverse(S), np.linalg.inv(S), rtol=1e-12, atol=1e-15)
    with pytest.raises(np.linalg.LinAlgError):
        solve(np.zeros((3, 3)), np.ones(3))


def test_float_innovations_match_the_numpy_equations(rng):
    skew = frames.skew
    for _ in range(20):
        C = frames.rotation_matrix(rng.normal(size=3))
        state = NavState(0.0, C, rng.normal(size=3), 100.0 * rng.normal(size=3))
        lever, omega = rng.normal(size=3), 0.3 * rng.normal(size=3)
        omega_ie = np.array([5.97e-5, 0.0, -4.18e-5])
        r_meas, v_meas = rng.normal(size=3), rng.normal(size=3)
        dz, H = gnss.position_innovation(state, r_meas, lever)
        np.testing.assert_allclose(dz, r_meas - (state.r_tb_t + C @ lever), atol=1e-12)
        np.testing.assert_allclose(H[:, em.PSI], -skew(C @ lever), atol=1e-15)
        np.testing.assert_array_equal(H[:, em.POS], np.eye(3))
        assert not H[:, 3:6].any() and not H[:, 9:].any()
        dz, H = gnss.velocity_innovation(state, v_meas, lever, omega, omega_ie)
        a = C @ np.cross(omega - C.T @ omega_ie, lever)
        np.testing.assert_allclose(dz, v_meas - (state.v_tb_t + a), atol=1e-12)
        np.testing.assert_allclose(H[:, em.PSI], -skew(a) + skew(C @ lever) @ skew(omega_ie),
                                   atol=1e-15)
        np.testing.assert_allclose(H[:, em.BG], C @ skew(lever), atol=1e-15)
        np.testing.assert_array_equal(H[:, em.VEL], np.eye(3))
