"""Test oracles of the error model (error_model.py): one-epoch F and G built through the
package's stacked builders, the one-epoch discretization, and the exact Van Loan (1978)
discretization with its matrix exponential, which the package's Taylor series is held to.
Nothing in the package uses these; the tests import them from here."""
import numpy as np

from ins_gnss.error_model import (N_STATES, N_STATES_SF, StateLayout, discretize_composed,
                                  noise_matrices, system_matrices)


def system_matrix(C_b_t, f_ib_t, omega_ie_t, Gamma, n_states=N_STATES,
                  f_ib_b=None, omega_ib_b=None, s_a=None, s_g=None):
    """F (n x n, SI) of the bias (and scale-factor) model at the estimate: C_b_t, f_ib_t = C^ f^
    (m/s^2), omega_ie_t (rad/s), Gamma (1/s^2). With n_states = N_STATES_SF: f_ib_b, omega_ib_b
    the corrected body-frame specific force (m/s^2) and angular rate (rad/s), s_a, s_g the current
    scale-factor estimates (default 0). One epoch of system_matrices."""
    layout = StateLayout(n_states == N_STATES_SF)
    one = lambda v: None if v is None else np.asarray(v, float)[None]
    return system_matrices(layout, np.asarray(C_b_t)[None], np.asarray(f_ib_t)[None], omega_ie_t,
                           Gamma, one(f_ib_b), one(omega_ib_b), s_a, s_g)[0]


def noise_matrix(C_b_t, n_states=N_STATES, s_a=None, s_g=None):
    """G (n x (n - 3)) for one epoch: maps w = [w_a, w_g, w_ba, w_bg(, w_sa, w_sg)] into the
    error-state derivative (the white sensor noise is scaled by 1 / (1 + s^) as the bias is)."""
    layout = StateLayout(n_states == N_STATES_SF)
    return noise_matrices(layout, np.asarray(C_b_t)[None], s_a, s_g)[0]


def discretize(F, G, q_diag, T):
    """(Phi, Q_d) over T seconds, one epoch of error_model.discretize_composed (its docstring:
    the series and why order 7)."""
    Phi, Q_d = discretize_composed(np.asarray(F, float)[None], np.asarray(G, float)[None],
                                   q_diag, [T])
    return Phi[0], Q_d[0]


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
    `discretize`."""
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
