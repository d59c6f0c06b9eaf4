"""The 15-state error model: index map, F and G (seed Eq. 10 plus bias states), Phi and Q_d.

State x = [delta_psi_tb_t, delta_v_tb_t, delta_r_tb_t, delta_b_a, delta_b_g], truth minus
estimate (MATH.md). Continuous-time dynamics, x_dot = F x + G w with w = [w_a, w_g, w_ba, w_bg]:

    delta_psi_dot = -Omega_ie_t delta_psi                                   - C delta_b_g - C w_g
    delta_v_dot   = -[C f x] delta_psi - 2 Omega_ie_t delta_v + Gamma delta_r - C delta_b_a - C w_a
    delta_r_dot   = delta_v
    delta_b_a_dot = -delta_b_a / tau + w_ba,      delta_b_g_dot = -delta_b_g / tau + w_bg

C = C^_b_t, f = f^_ib_b (bias corrected, so C f = f^_ib_t), Gamma = d g_b_t / d r_tb_t. The seed's
Eq. 7 gives Gamma's radial part 2 g0 / r_eS r r^T / |r|^2; we use the exact gradient of the gravity
model (frames.TangentialFrame.gravity_gradient_t), which adds the horizontal -g/r terms (Schuler).
"""
from __future__ import annotations

import numpy as np

from .config import ImuNoise
from .frames import skew

PSI, VEL, POS, BA, BG = (slice(3 * i, 3 * i + 3) for i in range(5))
N_STATES = 15
# noise vector w = [w_a, w_g, w_ba, w_bg]
W_A, W_G, W_BA, W_BG = (slice(3 * i, 3 * i + 3) for i in range(4))
N_NOISES = 12
STATE_NAMES = tuple(f"{group}_{axis}" for group in ("psi", "v", "r", "b_a", "b_g")
                    for axis in ("x", "y", "z"))
_I3 = np.eye(3)


def system_matrix(C_b_t, f_ib_t, omega_ie_t, Gamma, tau_bias):
    """F (15 x 15, SI) at the estimate: C_b_t, f_ib_t = C^ f^ (m/s^2), omega_ie_t (rad/s),
    Gamma (1/s^2), bias correlation time tau_bias (s)."""
    Omega_ie = skew(omega_ie_t)
    F = np.zeros((N_STATES, N_STATES))
    F[PSI, PSI] = -Omega_ie
    F[PSI, BG] = -C_b_t
    F[VEL, PSI] = -skew(f_ib_t)
    F[VEL, VEL] = -2.0 * Omega_ie
    F[VEL, POS] = Gamma
    F[VEL, BA] = -C_b_t
    F[POS, VEL] = _I3
    F[BA, BA] = -_I3 / tau_bias
    F[BG, BG] = -_I3 / tau_bias
    return F


def noise_matrix(C_b_t):
    """G (15 x 12): maps w = [w_a, w_g, w_ba, w_bg] into the error-state derivative."""
    G = np.zeros((N_STATES, N_NOISES))
    G[PSI, W_G] = -C_b_t
    G[VEL, W_A] = -C_b_t
    G[BA, W_BA] = _I3
    G[BG, W_BG] = _I3
    return G


def noise_psd(noise: ImuNoise):
    """Diagonal of Q (12,): [accel white, gyro white, accel-bias drive, gyro-bias drive] PSDs."""
    return np.repeat([noise.accel_psd, noise.gyro_psd, noise.accel_bias_psd, noise.gyro_bias_psd], 3)


def expm(A):
    """Matrix exponential by scaling and squaring with a 12-term Taylor series (|A| / 2^s < 0.5,
    so the truncation error is below 1e-16 relative)."""
    norm = np.abs(A).sum(axis=0).max()
    squarings = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0.5 else 0
    A = A / 2.0 ** squarings
    result = np.eye(A.shape[0]) + A
    term = A
    for k in range(2, 13):
        term = term @ A / k
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


def discretize_van_loan(F, G, q_diag, T):
    """(Phi, Q_d) over T seconds, exactly for constant F, G, Q (Van Loan, 1978):
    exp([[-F, G Q G^T], [0, F^T]] T) = [[., Phi^-1 Q_d], [0, Phi^T]]. The reference for
    `discretize`; ~10x slower."""
    n = F.shape[0]
    GQG = (G * q_diag) @ G.T
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -F * T
    M[:n, n:] = GQG * T
    M[n:, n:] = F.T * T
    E = expm(M)
    Phi = E[n:, n:].T
    Q_d = Phi @ E[:n, n:]
    return Phi, 0.5 * (Q_d + Q_d.T)


TAYLOR_STEP = 0.025    # s: longest step of the series in `discretize` (then doubled up to T)


def discretize(F, G, q_diag, T):
    """(Phi, Q_d) over T seconds: Phi = exp(F T), Q_d = int_0^T Phi(s) G Q G^T Phi(s)^T ds.

    For a step h <= TAYLOR_STEP both are 4th-order Taylor series in h (Q_d's terms are
    h^k/k! sum_j binom(k-1, j) F^j GQG F^T^(k-1-j)); longer intervals double the step:
    Phi(2h) = Phi(h)^2, Q_d(2h) = Phi(h) Q_d(h) Phi(h)^T + Q_d(h). Agrees with the exact Van
    Loan result to 1e-5 of each variance (tests/test_error_model.py).
    """
    doublings = max(0, int(np.ceil(np.log2(T / TAYLOR_STEP)))) if T > TAYLOR_STEP else 0
    h = T / 2.0 ** doublings
    GQG = (G * q_diag) @ G.T
    Fh = F * h
    Fh2 = Fh @ Fh
    Fh3 = Fh2 @ Fh
    Phi = np.eye(F.shape[0]) + Fh + Fh2 / 2.0 + Fh3 / 6.0 + Fh2 @ Fh2 / 24.0
    FQ = Fh @ GQG                     # F Q h
    FFQ = Fh @ FQ                     # F^2 Q h^2
    FQF = FQ @ Fh.T                   # F Q F^T h^2
    FFFQ = Fh @ FFQ
    FFQF = Fh @ FQF
    Q_d = h * (GQG + (FQ + FQ.T) / 2.0 + (FFQ + FFQ.T + 2.0 * FQF) / 6.0
               + (FFFQ + FFFQ.T + 3.0 * (FFQF + FFQF.T)) / 24.0)
    for _ in range(doublings):
        Q_d = Phi @ Q_d @ Phi.T + Q_d
        Phi = Phi @ Phi
    return Phi, 0.5 * (Q_d + Q_d.T)
