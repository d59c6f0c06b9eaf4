"""F and G against central finite differences of the nonlinear model (docs/math.md, Eq. 16-23; the lecture's Eq. 1-10)."""
import numpy as np
import pytest

from ins_gnss import error_model as em
from ins_gnss import frames
from ins_gnss.config import load_config
from ins_gnss.strapdown import NavState

from support.error_model_oracles import (discretize, discretize_van_loan, noise_matrix,
                                        system_matrix)
from support.helpers import random_rotation



def derivatives(state: NavState, frame, f_meas_b, omega_meas_b):
    """Truth-model derivatives (Eq. 1, 4, 8, random-walk biases (no drift: their noise is in G)
    and constant scale factors) of a
    whole-value state whose biases and scale factors are the ones the IMU suffers:
    f~ = (1 + s_a) f + b_a, i.e. f = (f~ - b_a) / (1 + s_a), and the same for omega."""
    C = state.C_b_t
    f_b = (f_meas_b - state.b_a) / (1.0 + state.s_a)
    omega_b = (omega_meas_b - state.b_g) / (1.0 + state.s_g)
    omega_ie_t = frame.omega_ie_t
    C_dot = C @ frames.skew(omega_b) - frames.skew(omega_ie_t) @ C
    v_dot = C @ f_b + frame.gravity_t(state.r_tb_t) - 2.0 * np.cross(omega_ie_t, state.v_tb_t)
    return (C_dot, v_dot, state.v_tb_t, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))


def error_derivative(est: NavState, dx, frame, f_meas_b, omega_meas_b):
    """d/dt of the error (truth minus estimate) for truth = est.corrected(dx) (15 or 21 states)."""
    truth = est.corrected(dx)
    Ct, vt, rt, bat, bgt, sat, sgt = derivatives(truth, frame, f_meas_b, omega_meas_b)
    Ce, ve, re, bae, bge, sae, sge = derivatives(est, frame, f_meas_b, omega_meas_b)
    # C C^T_hat = exp([dpsi x]); its derivative's skew part is [dpsi_dot x] to first order
    dpsi_dot = frames.unskew(Ct @ est.C_b_t.T + truth.C_b_t @ Ce.T)
    parts = [dpsi_dot, vt - ve, rt - re, bat - bae, bgt - bge]
    if len(dx) > 15:
        parts += [sat - sae, sgt - sge]
    return np.concatenate(parts)


def random_estimate(rng, frame, scale_factors=False):
    s_a, s_g = ((rng.normal(0, 5e-3, 3), rng.normal(0, 5e-3, 3)) if scale_factors
                else (np.zeros(3), np.zeros(3)))
    return NavState(0.0, random_rotation(rng), rng.normal(0, 20, 3),
                    rng.normal(0, 2000, 3) + np.array([0, 0, -500.0]),
                    rng.normal(0, 0.03, 3), rng.normal(0, 1e-4, 3), s_a, s_g)


FD_STEP = {"PSI": 1e-6, "VEL": 1e-4, "POS": 1e-1, "BA": 1e-5, "BG": 1e-8, "SA": 1e-6, "SG": 1e-7}


@pytest.mark.parametrize("trial", range(5))
@pytest.mark.parametrize("block, n_states", [(b, 15) for b in ("PSI", "VEL", "POS", "BA", "BG")]
                         + [(b, 21) for b in ("PSI", "VEL", "POS", "BA", "BG", "SA", "SG")])
def test_every_block_of_F_matches_finite_differences(rng, frame, trial, block, n_states):
    """Each column of F (15 states, or 21 with scale factors at a nonzero estimate s^) equals
    the central difference of the nonlinear error dynamics, relative 1e-5."""
    est = random_estimate(rng, frame, scale_factors=n_states == 21)
    f_meas = rng.normal(0, 3, 3) + np.array([0, 0, -9.8])
    omega_meas = rng.normal(0, 0.5, 3)
    f_b = (f_meas - est.b_a) / (1.0 + est.s_a)
    omega_b = (omega_meas - est.b_g) / (1.0 + est.s_g)
    f_ib_t = est.C_b_t @ f_b
    Gamma = frame.gravity_gradient_t(est.r_tb_t)
    if n_states == 15:
        F = system_matrix(est.C_b_t, f_ib_t, frame.omega_ie_t, Gamma)
    else:
        F = system_matrix(est.C_b_t, f_ib_t, frame.omega_ie_t, Gamma, n_states,
                             f_b, omega_b, est.s_a, est.s_g)
    assert F.shape == (n_states, n_states)
    columns = getattr(em, block)
    scale = FD_STEP[block]
    for j in range(columns.start, columns.stop):
        dx = np.zeros(n_states)
        dx[j] = scale
        numeric = (error_derivative(est, dx, frame, f_meas, omega_meas)
                   - error_derivative(est, -dx, frame, f_meas, omega_meas)) / 2.0
        analytic = F @ dx
        np.testing.assert_allclose(numeric, analytic, rtol=1e-5,
                                   atol=1e-5 * np.abs(analytic).max())


def test_gravity_block_is_eq7_radially_and_adds_horizontal_terms(frame):
    """Gamma's radial-radial part equals seed Eq. 7 (to the ellipsoidal/centrifugal share, < 1 %),
    its horizontal part is the -g/r Schuler term that Eq. 7 omits."""
    from ins_gnss import earth
    r_tb_t = np.zeros(3)
    r_e = frame.r_eb_e(r_tb_t)
    up = r_e / np.linalg.norm(r_e)
    full = earth.gravity_gradient_ecef(r_e)
    eq7 = earth.gravity_gradient_eq7(r_e, np.radians(frame.lat0_deg))
    assert up @ full @ up == pytest.approx(up @ eq7 @ up, rel=1e-2)
    east = np.cross([0, 0, 1.0], up)
    east /= np.linalg.norm(east)
    g_over_r = np.linalg.norm(earth.gravity_ecef(r_e)) / np.linalg.norm(r_e)
    assert east @ full @ east == pytest.approx(-g_over_r, rel=1e-2)
    assert abs(east @ eq7 @ east) < 1e-6 * g_over_r


def test_gravity_gradient_matches_finite_differences(frame):
    r = np.array([100.0, -300.0, -2000.0])
    G = frame.gravity_gradient_t(r)
    h = 1.0
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        numeric = (frame.gravity_t(r + e) - frame.gravity_t(r - e)) / (2 * h)
        np.testing.assert_allclose(numeric, G[:, j], rtol=0, atol=1e-14)   # entries ~3e-6 /s^2


@pytest.mark.parametrize("n_states", [15, 21])
def test_noise_matrix_maps_white_noise_like_biases(rng, n_states):
    C = random_rotation(rng)
    s_a, s_g = rng.normal(0, 5e-3, 3), rng.normal(0, 5e-3, 3)
    F = system_matrix(C, np.zeros(3), np.zeros(3), np.zeros((3, 3)), n_states,
                         np.ones(3), np.ones(3), s_a, s_g)
    G = noise_matrix(C, n_states, s_a, s_g)
    assert G.shape == (n_states, em.n_noises(n_states))
    # w_a enters delta_v exactly as delta_b_a does, w_g enters delta_psi as delta_b_g does
    np.testing.assert_array_equal(G[em.VEL, em.W_A], F[em.VEL, em.BA])
    np.testing.assert_array_equal(G[em.PSI, em.W_G], F[em.PSI, em.BG])
    if n_states == 21:
        np.testing.assert_array_equal(G[em.SA, em.W_SA], np.eye(3))
        np.testing.assert_array_equal(G[em.SG, em.W_SG], np.eye(3))


def test_discretization_against_fine_integration(rng, frame):
    """Phi and Q_d over 1 s equal the product/sum of 1000 small steps (to 1e-6 relative)."""
    C = random_rotation(rng)
    F = system_matrix(C, C @ np.array([1.0, 0.5, -9.8]), frame.omega_ie_t,
                         frame.gravity_gradient_t(np.zeros(3)))
    G = noise_matrix(C)
    q = em.noise_psd(load_config().imu)
    Phi, Q_d = discretize_van_loan(F, G, q, 1.0)
    n = 1000
    dt = 1.0 / n
    Phi_fine = np.eye(15)
    Q_fine = np.zeros((15, 15))
    GQG = (G * q) @ G.T
    step = np.eye(15) + F * dt + F @ F * dt ** 2 / 2 + F @ F @ F * dt ** 3 / 6
    half = np.eye(15) + F * dt / 2 + F @ F * dt ** 2 / 8
    noise_step = half @ GQG @ half.T * dt          # midpoint rule: O(dt^2) per unit time
    for _ in range(n):
        Q_fine = step @ Q_fine @ step.T + noise_step
        Phi_fine = step @ Phi_fine
    np.testing.assert_allclose(Phi, Phi_fine, rtol=1e-5, atol=1e-9)
    d = np.sqrt(np.diag(Q_fine))
    np.testing.assert_allclose(Q_d / np.outer(d, d), Q_fine / np.outer(d, d), atol=1e-5)


@pytest.mark.parametrize("g_load", [1.0, 5.0])
@pytest.mark.parametrize("T", [0.005, 0.05, 0.1, 0.105, 0.37, 1.0, 2.0])
def test_fast_discretization_matches_van_loan(rng, frame, T, g_load):
    """To 1e-10 of each variance: the 4th-order series used before missed 2e-6 at 1 g and
    1e-4 at 5 g (the h^5..h^7 terms of the bias drive in the position, error_model.discretize)."""
    C = random_rotation(rng)
    F = system_matrix(C, C @ np.array([3.0, 2.0, -9.8]) * g_load, frame.omega_ie_t,
                         frame.gravity_gradient_t(np.zeros(3)))
    G = noise_matrix(C)
    q = em.noise_psd(load_config().imu)
    Phi, Q_d = discretize(F, G, q, T)
    Phi_ref, Q_ref = discretize_van_loan(F, G, q, T)
    np.testing.assert_allclose(Phi, Phi_ref, rtol=1e-9, atol=1e-12)
    d = np.sqrt(np.diag(Q_ref))
    np.testing.assert_allclose(Q_d / np.outer(d, d), Q_ref / np.outer(d, d), atol=1e-10)


@pytest.mark.parametrize("tau", [0.05, 0.5, 10.0])
def test_fast_discretization_with_a_fast_decaying_state(rng, frame, tau):
    """An augmented Gauss-Markov state with a short correlation time shortens the step
    (kernels.DECAY_STEP): still the Van Loan result to 1e-10."""
    layout = em.StateLayout(False, (em.AugmentedState("u", 3, 1.0, tau),))
    C = random_rotation(rng)
    F = em.system_matrices(layout, C[None], (C @ np.array([3.0, 2.0, -9.8]))[None],
                           frame.omega_ie_t, frame.gravity_gradient_t(np.zeros(3)))[0]
    G = em.noise_matrices(layout, C[None])[0]
    q = em.noise_psd_for(layout, load_config().imu)
    for T in (0.1, 1.0):
        Phi, Q_d = discretize(F, G, q, T)
        Phi_ref, Q_ref = discretize_van_loan(F, G, q, T)
        np.testing.assert_allclose(Phi, Phi_ref, rtol=1e-9, atol=1e-12)
        d = np.sqrt(np.diag(Q_ref))
        np.testing.assert_allclose(Q_d / np.outer(d, d), Q_ref / np.outer(d, d), atol=1e-10)


def test_scale_factor_states_from_config():
    """[imu] *_scale_factor_std (ppm) > 0 switch on 21 states: random constants, no drive."""
    from ins_gnss.config import parse_config
    assert em.n_states_for(load_config().imu) == 15
    noise = parse_config({"imu": {"gyro_scale_factor_std": 3000.0,
                                  "accel_scale_factor_std": 5000.0}}).imu
    assert em.n_states_for(noise) == 21
    assert noise.gyro_scale_factor_std == pytest.approx(3e-3)
    q = em.noise_psd(noise, 21)
    assert q.shape == (18,)
    assert np.all(q[em.W_SA] == 0.0) and np.all(q[em.W_SG] == 0.0)


def test_fast_discretization_matches_van_loan_with_scale_factors(rng, frame):
    C = random_rotation(rng)
    from ins_gnss.config import parse_config
    noise = parse_config({"imu": {"gyro_scale_factor_std": 3000.0,
                                  "accel_scale_factor_std": 5000.0}}).imu
    F = system_matrix(C, C @ np.array([3.0, 2.0, -9.8]), frame.omega_ie_t,
                         frame.gravity_gradient_t(np.zeros(3)), 21,
                         np.array([3.0, 2.0, -9.8]), np.array([0.1, -0.2, 0.5]))
    G = noise_matrix(C, 21)
    q = em.noise_psd(noise, 21)
    Phi, Q_d = discretize(F, G, q, 0.37)
    Phi_ref, Q_ref = discretize_van_loan(F, G, q, 0.37)
    np.testing.assert_allclose(Phi, Phi_ref, rtol=1e-9, atol=1e-12)
    d = np.sqrt(np.diag(Q_ref))
    assert np.all(d[15:21] == 0.0) and np.all(Q_d[15:21] == 0.0)     # constants: no noise
    d[15:21] = 1.0
    np.testing.assert_allclose(Q_d / np.outer(d, d), Q_ref / np.outer(d, d), atol=1e-10)


def test_noise_psd_from_datasheet_units():
    noise = load_config().imu          # defaults: 0.3 deg/sqrt(h), 0.1 m/s/sqrt(h)
    q = em.noise_psd(noise)
    assert q[em.W_G][0] == pytest.approx((0.3 * np.pi / 180 / 60) ** 2)
    assert q[em.W_A][0] == pytest.approx((0.1 / 60) ** 2)
    assert q[em.W_BG][0] == pytest.approx(2 * (3.0 * np.pi / 180 / 3600) ** 2 / 1000.0)
    assert q[em.W_BA][0] == pytest.approx(2 * (0.2 * 9.80665e-3) ** 2 / 1000.0)


# ------------------------------------------------------------------ misalignment
def misaligned_derivative(est: NavState, dx, layout, frame, f_meas_b, omega_meas_b):
    """d/dt of the error for truth = est.corrected(dx) (its M = M^ + dm, the estimate's own
    M^ = est.m_a, est.m_g): seed Eq. 15-16, each state's rates from its own correction
    f = (I + diag(s_a) + M_a)^-1 (f~ - b_a) (the same for the gyro)."""
    truth = est.corrected(dx, layout)

    def rates(state):
        A_a = np.eye(3) + np.diag(state.s_a) + em.misalignment_matrix(state.m_a)
        A_g = np.eye(3) + np.diag(state.s_g) + em.misalignment_matrix(state.m_g)
        f = np.linalg.solve(A_a, f_meas_b - state.b_a)
        w = np.linalg.solve(A_g, omega_meas_b - state.b_g)
        C = state.C_b_t
        C_dot = C @ frames.skew(w) - frames.skew(frame.omega_ie_t) @ C
        v_dot = C @ f + frame.gravity_t(state.r_tb_t) - 2.0 * np.cross(frame.omega_ie_t, state.v_tb_t)
        return C_dot, v_dot, state.v_tb_t

    Ct, vt, rt = rates(truth)
    Ce, ve, re = rates(est)
    dpsi_dot = frames.unskew(Ct @ est.C_b_t.T + truth.C_b_t @ Ce.T)
    out = np.zeros(layout.n)
    out[em.PSI], out[em.VEL], out[em.POS] = dpsi_dot, vt - ve, rt - re
    return out


@pytest.mark.parametrize("nominal_m", [False, True])
@pytest.mark.parametrize("trial", range(3))
def test_misalignment_columns_of_F_match_finite_differences(rng, frame, trial, nominal_m):
    """With scale factors (nonzero s^) and both misalignment blocks, every column of F equals
    the central difference of the nonlinear error dynamics (the m columns: seed Eq. 15-16), at
    M^ = 0 and at a nonzero estimate M^ (estimated misalignment, D = (I + S^ + M^)^-1)."""
    layout = em.StateLayout(True, misalignment=(1e-3, 1e-3))
    assert layout.n == 33 and layout.consider.size == 0
    est = random_estimate(rng, frame, scale_factors=True)
    if nominal_m:
        est.m_a, est.m_g = rng.normal(0, 3e-3, 6), rng.normal(0, 3e-3, 6)
    f_meas = rng.normal(0, 3, 3) + np.array([0, 0, -9.8])
    omega_meas = rng.normal(0, 0.5, 3)
    f_b = em.correction_matrix(est.s_a, est.m_a) @ (f_meas - est.b_a)
    omega_b = em.correction_matrix(est.s_g, est.m_g) @ (omega_meas - est.b_g)
    F = em.system_matrices(layout, est.C_b_t[None], (est.C_b_t @ f_b)[None], frame.omega_ie_t,
                           frame.gravity_gradient_t(est.r_tb_t), f_b[None], omega_b[None],
                           est.s_a, est.s_g, m_a=est.m_a, m_g=est.m_g)[0]
    for j in range(layout.n):
        block = next(k for k, sl in layout.slices.items() if sl.start <= j < sl.stop)
        step = {"psi": 1e-6, "v": 1e-4, "r": 1e-1, "b_a": 1e-5, "b_g": 1e-8, "s_a": 1e-6,
                "s_g": 1e-7, "m_a": 1e-6, "m_g": 1e-7}[block]
        dx = np.zeros(layout.n)
        dx[j] = step
        numeric = (misaligned_derivative(est, dx, layout, frame, f_meas, omega_meas)
                   - misaligned_derivative(est, -dx, layout, frame, f_meas, omega_meas)) / 2.0
        analytic = F @ dx
        sl = slice(0, 9)      # the rows the nonlinear model above gives (psi, v, r)
        np.testing.assert_allclose(numeric[sl], analytic[sl], rtol=1e-5,
                                   atol=1e-5 * np.abs(analytic[sl]).max() + 1e-300)


def test_correction_matrix_inverts_the_sensor_model():
    """D = (I + diag(s) + M)^-1 recovers f from f~ = (I + diag(s) + M) f + b (seed Eq. 15-16);
    with m zero, times_correction() is the scale-factor-only division."""
    rng = np.random.default_rng(3)
    s, m, f = rng.normal(0, 1e-2, 3), rng.normal(0, 1e-2, 6), rng.normal(0, 5, 3)
    A = np.eye(3) + np.diag(s) + em.misalignment_matrix(m)
    np.testing.assert_allclose(em.correction_matrix(s, m) @ (A @ f), f, rtol=1e-13)
    C = random_rotation(rng)
    np.testing.assert_array_equal(em.times_correction(C, s, np.zeros(6)), C / (1.0 + s))
    np.testing.assert_allclose(em.times_correction(C, s, m), C @ np.linalg.inv(A), rtol=1e-13)


def test_misalignment_states_from_config():
    """[imu] *_misalignment_std (ppm) > 0 add 6 random-constant states per sensor (prior
    sigma^2 on the diagonal, no driving noise), estimated, or consider states with
    estimate_misalignment = false; both zero keep 15 states."""
    from ins_gnss.config import parse_config
    noise = parse_config({"imu": {"gyro_misalignment_std": 500.0}}).imu
    layout = em.layout_for(noise)
    assert layout.n == 21 and "m_g" in layout and "m_a" not in layout
    assert layout.consider.size == 0 and layout.estimate_misalignment
    consider = em.layout_for(parse_config({"imu": {"gyro_misalignment_std": 500.0,
                                                   "estimate_misalignment": False}}).imu)
    assert list(consider.consider) == list(range(15, 21))
    assert em.noise_psd_for(layout, noise).size == layout.n_noises == 12
    P0 = layout.initial_covariance_augmented(np.zeros((21, 21)))
    np.testing.assert_allclose(np.diag(P0)[15:], (500e-6) ** 2)
    assert em.layout_for(load_config().imu).n == 15
