"""Phi and Q_d of covariance intervals from their sums: the one entry point through which every
run path gets them (propagation.py: the intervals a chunk of samples closes, the open interval
closed at a measurement, gap or the end, and the covariance a read propagates on a copy).

An interval of length T (s) is given by the sums of propagation.OpenInterval: the specific-
force velocity increment in t dv_t (m/s), the attitude integral C_dt = sum C_b_t dt (s) and,
with scale-factor or misalignment states, the body-frame f_dt (m/s) and w_dt (rad). F of the
interval is that of error_model.py's equations at the means

    f_ib_t = dv_t / T,   C = orthonormal(C_dt / T)   (one polar correction step),
    f_ib_b = f_dt / T,   omega_ib_b = w_dt / T,

F = F0 (error_model.constant_part: Earth rate, the gravity gradient Gamma of the engine's
gravity linearization, r_dot = v, the augmented decays) with the motion blocks written by
error_model.system_matrices. F's time-varying blocks are written in two places only: in Python
by system_matrices (interval_system_matrices below, which the Python twin of the kernel,
interval_python below, calls too) and in C by the kernel `interval` (_navkernels_covariance.c), which
tests/unit/test_navkernels.py holds to the Python statement, and tests/unit/test_error_model.py
holds system_matrices to a numerical Jacobian of the mechanization.

The paths: one interval of a model without scale-factor or misalignment states (every
measurement epoch of the default model) goes to kernels.interval (F built from F0 and the sums,
G Q G^T diagonal); several intervals, or a motion-coupled model, build F in Python and go to
error_model.discretize_composed (kernels.discretize). The same interval gives the same Phi and
Q_d on either path to rounding (tests/unit/test_fix_path.py).

Gyro noise and vibration ([imu] gyro_arw_per_vibration, gain K): with vib_dt (m,) the gyro
white-noise PSD of each interval is q_g + K^2 vib_dt / T (error_model's module docstring).
"""
from __future__ import annotations

import numpy as np

from . import error_model as em
from . import kernels

_HALF_THREE_I = 1.5 * np.eye(3)


def interval_system_matrices(layout: em.StateLayout, F0, T, dv_t, C_dt, f_dt=None, w_dt=None,
                             state=None):
    """F (m, n, n) of m intervals from their sums (module docstring), and the mean attitudes C
    (m, 3, 3).

    Parameters
    ----------
    layout : error_model.StateLayout
    F0 : ndarray (n, n)
        error_model.constant_part for the gravity linearization.
    T : ndarray (m,)
        s.
    dv_t, C_dt : ndarray (m, 3), (m, 3, 3)
        m/s, s.
    f_dt, w_dt : ndarray (m, 3), optional
        m/s, rad: with scale-factor or misalignment states (layout.motion_coupled).
    state : strapdown.NavState, optional
        The estimates s_a, s_g, m_a, m_g (motion-coupled layouts).

    Returns
    -------
    (ndarray (m, n, n), ndarray (m, 3, 3))
    """
    inv_T = 1.0 / T
    f_ib_t = dv_t * inv_T[:, None]
    C = C_dt * inv_T[:, None, None]
    C = C @ (_HALF_THREE_I - 0.5 * np.swapaxes(C, 1, 2) @ C)     # orthonormalized mean
    if layout.motion_coupled:
        F = em.system_matrices(layout, C, f_ib_t, None, None, f_dt * inv_T[:, None],
                               w_dt * inv_T[:, None], state.s_a, state.s_g, constant=F0,
                               m_a=state.m_a, m_g=state.m_g)
    else:
        F = em.system_matrices(layout, C, f_ib_t, None, None, constant=F0)
    return F, C


class IntervalModel:
    """Phi and Q_d of covariance intervals (module docstring) for one state layout.

    Parameters
    ----------
    layout : error_model.StateLayout
    q_diag : ndarray (p,)
        The noise PSDs (error_model.noise_psd_for).
    omega_ie_t : ndarray (3,)
        Earth rate in t, rad/s.
    vibration_gain2 : float, optional
        K^2 ([imu] gyro_arw_per_vibration squared, s), 0 without.

    The constant part F0 is kept for the last gravity linearization it was asked for (by
    identity: the engine state's gravity tuple, replaced at each relinearization), a cache that
    changes no result. Without scale factors or misalignment G Q G^T does not depend on the
    attitude (C q I C^T = q I, each sensor's white noise the same on its three axes), so it is
    kept whole: G Q G^T = G_iso diag(q_iso) G_iso^T.
    """

    def __init__(self, layout: em.StateLayout, q_diag, omega_ie_t, vibration_gain2=0.0):
        self.layout = layout
        self.q_diag = np.asarray(q_diag, float)
        self.omega_ie_t = omega_ie_t
        self.vibration_gain2 = float(vibration_gain2)
        self.G0 = em.noise_constant_part(layout)
        self._gravity, self._F0 = None, None
        self._G_iso_kept = None
        if not layout.motion_coupled:
            G = em.noise_matrices(layout, np.eye(3)[None], constant=self.G0)[0]
            GQG = (G * self.q_diag) @ G.T
            assert np.count_nonzero(GQG - np.diag(np.diag(GQG))) == 0
            self.G_iso, self.q_iso = np.eye(layout.n), np.diag(GQG).copy()

    def constant_part(self, gravity):
        """F0 (n, n) for the gravity linearization (r_ref, g_ref, Gamma)."""
        if gravity is not self._gravity:
            self._F0 = em.constant_part(self.layout, self.omega_ie_t, gravity[2])
            self._gravity = gravity
        return self._F0

    def matrices(self, gravity, T, dv_t, C_dt, f_dt, w_dt, state, vib_dt=None):
        """(Phi_0k, Q_0k) (m, n, n) composed over consecutive intervals of lengths T (m,) s from
        their sums (module docstring), for the gravity linearization `gravity` and the
        estimates of `state` (strapdown.NavState). With vib_dt (m,) the gyro white-noise PSD of
        each interval is q_g + gain^2 vib_dt / T: without scale factors or misalignment G Q G^T
        stays diagonal (G_iso), the attitude rows' PSD that figure for one interval, or 1 with
        G's attitude diagonal its square root for several; otherwise the general G's gyro
        white-noise columns are scaled by that square root (their PSD 1)."""
        layout = self.layout
        F0 = self.constant_part(gravity)
        q_gyro = (None if vib_dt is None
                  else self.q_diag[em.W_G][0] + self.vibration_gain2 * vib_dt * (1.0 / T))
        if not layout.motion_coupled:
            q_iso = self.q_iso
            if q_gyro is not None:
                q_iso = q_iso.copy()
                q_iso[em.PSI] = q_gyro[0] if len(T) == 1 else 1.0
        if len(T) == 1 and not layout.motion_coupled:
            # one interval (every measurement epoch): F from its constant part and the sums
            # (system_matrices' equations) and G Q G^T = diag(q_iso), in one kernel call
            n = layout.n
            Phi_0, Q_0 = np.empty((1, n, n)), np.empty((1, n, n))
            kernels.interval(n, F0, dv_t[0], C_dt[0], float(T[0]), q_iso, Phi_0[0], Q_0[0])
            return Phi_0, Q_0
        F, C = interval_system_matrices(layout, F0, T, dv_t, C_dt, f_dt, w_dt, state)
        if layout.motion_coupled:
            G = em.noise_matrices(layout, C, state.s_a, state.s_g, constant=self.G0,
                                  m_a=state.m_a, m_g=state.m_g)
            q = self.q_diag
            if q_gyro is not None:
                q = q.copy()
                q[em.W_G] = 1.0
                G[:, :, em.W_G] *= np.sqrt(q_gyro)[:, None, None]
            return em.discretize_composed(F, G, q, T)
        G = self._G_iso_stack(len(T))
        if q_gyro is not None:
            G = G.copy()
            root = np.sqrt(q_gyro)
            for i in range(3):
                G[:, i, i] = root
        return em.discretize_composed(F, G, q_iso, T)

    def _G_iso_stack(self, m):
        """G_iso repeated m times (m, n, n), contiguous: a prefix of a kept stack, grown by
        doubling (discretize_composed would otherwise copy a broadcast G at every call)."""
        stack = self._G_iso_kept
        if stack is None or len(stack) < m:
            grown = max(m, 16 if stack is None else 2 * len(stack))
            stack = self._G_iso_kept = np.repeat(self.G_iso[None], grown, axis=0)
        return stack[:m]


def interval_python(n, F0, dv_t, C_dt, T, q_diag, Phi, Q):
    """The Python twin of the C kernel `interval`: Phi, Q_d of one covariance interval of length
    T (s), F = F0 with the motion blocks of the mean specific force f = dv_t / T and the mean
    attitude C = orthonormal(C_dt / T), written by interval_system_matrices
    (error_model.system_matrices: the one Python statement of F's time-varying blocks, which the
    C kernel writes again), G Q G^T = diag(q_diag); written into Phi, Q (n, n)."""
    F, _ = interval_system_matrices(em.StateLayout(), np.array(F0, dtype=float).reshape(n, n),
                                    np.array([float(T)]),
                                    np.asarray(dv_t, dtype=float).reshape(1, 3),
                                    np.asarray(C_dt, dtype=float).reshape(1, 3, 3))
    kernels.PYTHON["discretize"](1, n, n, F, np.eye(n), q_diag, np.array([T]), Phi, Q)


kernels.PYTHON["interval"] = interval_python          # the kernels' table of twins (tests)
if kernels.interval is None:                         # no compiled extension: the twin runs
    kernels.interval = interval_python
