"""The pieces of the Monte-Carlo consistency tests (tests/montecarlo/test_consistency.py) that
need no Monte-Carlo: the chi-square quantile, the 15/21-state error of a truth against an
estimate, and the bias covariance without measurements."""
import numpy as np
import pytest

from ins_gnss import consistency

from support.error_model_oracles import discretize


def test_chi_square_quantile_against_tables():
    # scipy.stats.chi2.ppf values
    assert consistency.chi_square_quantile(0.995, 10) == pytest.approx(25.1882, rel=3e-3)
    assert consistency.chi_square_quantile(0.995, 120) == pytest.approx(163.6482, rel=3e-4)
    assert consistency.chi_square_quantile(0.005, 300) == pytest.approx(240.6634, rel=3e-4)


def test_error_state_round_trip(rng):
    from ins_gnss.strapdown import NavState
    from support.helpers import random_rotation
    est = NavState(0.0, random_rotation(rng), rng.normal(size=3), rng.normal(size=3),
                   rng.normal(size=3), rng.normal(size=3))
    dx = rng.normal(0, 1e-2, 15)
    truth = est.corrected(dx)
    np.testing.assert_allclose(consistency.error_state(truth.C_b_t, truth.v_tb_t, truth.r_tb_t,
                                                       truth.b_a, truth.b_g, est), dx, atol=1e-12)
    dx21 = rng.normal(0, 1e-2, 21)
    truth = est.corrected(dx21)
    np.testing.assert_allclose(consistency.error_state(truth.C_b_t, truth.v_tb_t, truth.r_tb_t,
                                                       truth.b_a, truth.b_g, est, 21,
                                                       truth.s_a, truth.s_g), dx21, atol=1e-12)


def test_bias_sigma_never_drops_below_its_turn_on_part():
    """Without measurements the bias variance only grows: the turn-on part is a constant the
    filter cannot forget (a Gauss-Markov state with the in-run sigma would have decayed to it:
    3 mg -> 0.25 mg in 3000 s)."""
    from ins_gnss import error_model as em
    from ins_gnss.config import load_config
    noise = load_config().imu
    layout = em.StateLayout()
    F = em.system_matrices(layout, np.eye(3)[None], np.array([[0.0, 0.0, -9.8]]),
                           np.zeros(3), np.zeros((3, 3)))[0]
    G = em.noise_matrices(layout, np.eye(3)[None])[0]
    Phi, Q = discretize(F, G, em.noise_psd(noise), 10.0)
    P = np.zeros((15, 15))
    P[em.BA, em.BA] = np.eye(3) * (noise.accel_bias_std ** 2 + noise.accel_bias_markov_std ** 2)
    P[em.BG, em.BG] = np.eye(3) * (noise.gyro_bias_std ** 2 + noise.gyro_bias_markov_std ** 2)
    sigmas = []
    for _ in range(300):                            # 3000 s
        P = Phi @ P @ Phi.T + Q
        sigmas.append(np.sqrt(np.diag(P)[9:15]))
    sigmas = np.array(sigmas)
    assert np.all(np.diff(sigmas, axis=0) >= 0)
    assert np.all(sigmas[-1, :3] >= noise.accel_bias_std)
    assert np.all(sigmas[-1, 3:] >= noise.gyro_bias_std)
