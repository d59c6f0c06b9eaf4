"""The closed-loop error-state filter: filterpy's KalmanFilter on the 15- (or 21-) state error model.

Between updates the error state is zero (it has been fed back), so only the covariance moves:
P <- Phi P Phi^T + Q_d. At an update, x^ = K dz; the caller feeds x^ back into the nominal state
(NavState.corrected: attitude by Eq. 25, velocity, position, biases, Eq. 26-27) and the error
state is reset to zero, as the closed loop requires.

Schmidt-consider states (`consider`, e.g. the IMU misalignment with `[imu] estimate_misalignment
= false`, error_model): carried in P with their cross-covariances but never estimated. Their gain
rows are zeroed, K_c = 0, and P is updated with the Joseph form
P+ = (I - K H) P (I - K H)^T + K R K^T, which is the exact error covariance for any gain
(Schmidt 1966; Simon, "Optimal State Estimation", 2006, sec. 7.3).
filterpy has no consider update, so that one is written out here; without consider states the
update is filterpy's.

Small solves go straight to LAPACK's dgesv (`solve`, `inverse`): the routine np.linalg.solve and
np.linalg.inv call, without their ~15 us of Python wrapping per call (the 3 x 3 and 6 x 6 systems
of every fix; scripts/benchmarks/fixes.py). filterpy takes the inverse through its documented
`KalmanFilter.inv` hook.
"""
from __future__ import annotations

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy.linalg.lapack import dgesv

from . import kernels

_IDENTITY = {}


def solve(A, b):
    """x with A x = b (A (m, m), b (m,) or (m, k)): np.linalg.solve's LU with partial pivoting
    (LAPACK dgesv); LinAlgError when A is singular."""
    x, info = dgesv(A, b)[2:]
    if info > 0:
        raise np.linalg.LinAlgError("Singular matrix")
    return x


def inverse(A):
    """A^-1 (m, m) by the same dgesv against the identity (what np.linalg.inv does)."""
    m = A.shape[0]
    eye = _IDENTITY.get(m)
    if eye is None:
        eye = _IDENTITY[m] = np.eye(m)
    return solve(A, eye)


class ClosedLoopFilter:
    """filterpy KalmanFilter holding P; x is kept at zero outside `update`. The state count
    (15, or 21 with scale factors) is P0's dimension."""

    def __init__(self, P0, consider=()):
        self.n = np.shape(P0)[0]
        self.consider = np.asarray(consider, dtype=int).ravel()
        self.kf = KalmanFilter(dim_x=self.n, dim_z=3)
        self.kf.inv = inverse
        self._x_zero = np.zeros((self.n, 1))    # filterpy replaces x, never writes into it
        self.kf.x = self._x_zero
        self.kf.P = np.array(P0, dtype=float)

    def copy(self) -> "ClosedLoopFilter":
        """The same filter with a copy of P (filterpy's KalmanFilter copied shallowly: it
        replaces its arrays, never writes into them; x stays the zero vector)."""
        new = object.__new__(ClosedLoopFilter)         # copy.copy's result at a fifth of its cost
        new.__dict__.update(self.__dict__)
        kf = new.kf = object.__new__(type(self.kf))
        kf.__dict__.update(self.kf.__dict__)
        kf.P = self.kf.P.copy()
        return new

    @property
    def P(self):
        return self.kf.P

    @P.setter
    def P(self, value):
        self.kf.P = np.array(value, dtype=float)

    def predict(self, Phi, Q_d):
        """P <- Phi P Phi^T + Q_d (x stays zero); symmetrized against rounding drift."""
        self.kf.predict(F=Phi, Q=Q_d)
        _symmetrize(self.kf.P)

    def update(self, dz, H, R):
        """One measurement update; returns the error estimate x^ (n,) and resets x to zero.

        filterpy does not reshape z when H is passed, so z must be a column like x
        (otherwise x silently broadcasts to (15, m)).
        """
        if self.consider.size:
            return self._consider_update(np.asarray(dz, float).ravel(), np.asarray(H, float),
                                         np.asarray(R, float))
        dz = np.asarray(dz, dtype=float).reshape(-1, 1)
        self.kf.dim_z = dz.shape[0]
        self.kf.update(dz, R=np.asarray(R, dtype=float), H=np.asarray(H, dtype=float))
        dx = self.kf.x.ravel()                  # filterpy's new array, ours from here
        self.kf.x = self._x_zero
        _symmetrize(self.kf.P)
        return dx

    def _consider_update(self, dz, H, R):
        """Schmidt-Kalman update (module doc): K = P H^T S^-1 with the consider rows zeroed."""
        P = self.kf.P
        PHt = P @ H.T
        S = H @ PHt + R
        K = solve(S, PHt.T).T
        K[self.consider] = 0.0
        dx = K @ dz
        IKH = np.eye(self.n) - K @ H
        self.kf.P = IKH @ P @ IKH.T + K @ R @ K.T
        _symmetrize(self.kf.P)
        return dx


def _symmetrize(P):
    """P <- (P + P^T) / 2 in place (P is filterpy's freshly computed array, shared with nobody),
    by the compiled kernel (its Python twin: P += P.T.copy(); P *= 0.5, the same values)."""
    try:
        kernels.symmetrize(P.shape[0], P)
    except (BufferError, ValueError, TypeError):        # not C-contiguous float64: the twin
        kernels.PYTHON["symmetrize"](P.shape[0], P)
