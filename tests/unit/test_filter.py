"""The closed-loop filter's Schmidt-consider update against a Monte-Carlo of the same estimator."""
import numpy as np

from ins_gnss.filter import ClosedLoopFilter


def test_consider_update_gives_the_true_error_covariance(rng):
    """Consider states get no correction, and P+ is the covariance of x - K z for x ~ N(0, P),
    z = H x + v (200k samples), which the optimal-gain formula (I - K H) P would not give."""
    n, m = 5, 2
    A = rng.normal(size=(n, n))
    P = A @ A.T + np.eye(n)
    H = rng.normal(size=(m, n))
    R = np.diag([0.5, 2.0])
    kf = ClosedLoopFilter(P, consider=[3, 4])
    dz = np.array([1.0, -2.0])
    dx = kf.update(dz, H, R)
    assert np.all(dx[3:] == 0.0)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    K[3:] = 0.0
    np.testing.assert_allclose(dx, K @ dz, rtol=1e-12)
    x = rng.multivariate_normal(np.zeros(n), P, 200000)
    z = x @ H.T + rng.multivariate_normal(np.zeros(m), R, len(x))
    err = x - z @ K.T
    sample = err.T @ err / len(x)
    np.testing.assert_allclose(kf.P, sample, atol=0.03 * np.abs(sample).max())
    optimal = (np.eye(n) - K @ H) @ P
    assert np.abs(optimal - sample).max() > 0.1 * np.abs(sample).max()


def test_without_consider_states_the_update_is_filterpys(rng):
    A = rng.normal(size=(4, 4))
    P = A @ A.T + np.eye(4)
    H, R, dz = rng.normal(size=(2, 4)), np.eye(2), np.array([0.3, 0.1])
    a, b = ClosedLoopFilter(P), ClosedLoopFilter(P, consider=[])
    np.testing.assert_allclose(a.update(dz, H, R), b.update(dz, H, R))
    np.testing.assert_allclose(a.P, b.P)
