"""The closed-loop filter's update against filterpy's, and its Schmidt-consider update against a
Monte-Carlo of the same estimator."""
import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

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


def _filterpy_update(P, dz, H, R):
    """The textbook update done by filterpy itself (its own inverse, Joseph form), from x = 0."""
    kf = KalmanFilter(dim_x=P.shape[0], dim_z=dz.size)
    kf.x, kf.P = np.zeros((P.shape[0], 1)), P.copy()
    kf.update(dz.reshape(-1, 1), R=R, H=H)
    return kf.x.ravel(), kf.P


@pytest.mark.parametrize("n, m", [(15, 1), (15, 3), (15, 6), (21, 3), (21, 7)])
def test_without_consider_states_the_update_is_filterpys(rng, n, m):
    """Random P, H, R and dz: the engine's update (its dgesv inverse, x reset to zero) gives
    filterpy's K dz and Joseph-form P+, and so does its Schmidt update with nothing considered;
    a second update starts again from x = 0 (closed loop) with the first one's P+."""
    A = rng.normal(size=(n, n))
    P = A @ A.T / n + 1e-3 * np.eye(n)
    kf = ClosedLoopFilter(P)
    for _ in range(2):
        H = rng.normal(size=(m, n))
        B = rng.normal(size=(m, m))
        R = B @ B.T + 0.1 * np.eye(m)
        dz = rng.normal(size=m)
        x_ref, P_ref = _filterpy_update(kf.P, dz, H, R)
        schmidt = ClosedLoopFilter(kf.P)
        dx = kf.update(dz, H, R)
        np.testing.assert_allclose(dx, x_ref, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(kf.P, P_ref, rtol=1e-9, atol=1e-12 * np.abs(P_ref).max())
        np.testing.assert_array_equal(kf.P, kf.P.T)
        assert not np.any(kf.kf.x)
        np.testing.assert_allclose(schmidt._consider_update(dz, H, R), x_ref, rtol=1e-9,
                                   atol=1e-12)
        np.testing.assert_allclose(schmidt.P, P_ref, rtol=1e-9, atol=1e-12 * np.abs(P_ref).max())
