"""The compiled kernels (ins_gnss/_navkernels*.c) against their Python implementation
(ins_gnss/kernels.py), which is the same algorithm statement for statement: the strapdown agrees
to the last bit or nearly (the same IEEE operations in the same order, the same libm), the
covariance and user-frame kernels to rounding (numpy's matrix products sum in another order).
Also: every buffer is checked (format 'd', size, shape, contiguity, writability), and the
kernel tests run clean under AddressSanitizer and UndefinedBehaviorSanitizer.
"""
import math
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

from ins_gnss import compiled, frames, kernels, solution
from ins_gnss import error_model as em
from ins_gnss import interval_model  # noqa: F401 (registers the Python twin of interval)
from ins_gnss import strapdown as sd

from support.error_model_oracles import noise_matrix, system_matrix
from support.helpers import random_rotation

KERNELS = compiled.load("_navkernels")
needs_kernels = pytest.mark.skipif(KERNELS is None, reason="ins_gnss._navkernels is not built "
                                   "(no C compiler at install) or INS_GNSS_NO_COMPILED is set")
REPO = Path(__file__).resolve().parents[2]


def _blas_bits_agree() -> bool:
    """Whether scipy's BLAS (the kernels' dgemm: scipy.linalg.cython_blas) and numpy's
    (ndarray.dot) give the same bits for the kernels' products here. They do for numpy's and
    scipy's pip wheels (two builds of OpenBLAS); two other libraries may round differently."""
    from scipy.linalg import blas
    rng = np.random.default_rng(0)
    for m, k in ((6, 18), (3, 3), (2, 15)):
        for _ in range(20):
            A, B = rng.normal(size=(m, k)), rng.normal(size=(k, k))
            if not np.array_equal(A.dot(B), blas.dgemm(1.0, A, B)):
                return False
    return True


BLAS_BITS_AGREE = _blas_bits_agree()


def _assert_blas_equal(actual, expected):
    """Equal to the bit where numpy's and scipy's BLAS agree (BLAS_BITS_AGREE), else to a few
    units in the last place (the same sums, rounded by another library)."""
    if BLAS_BITS_AGREE:
        np.testing.assert_array_equal(actual, expected)
    else:
        np.testing.assert_allclose(actual, expected, rtol=1e-12, atol=0)


def _random_chunk(rng, n, steady):
    dt = np.full(n, 0.005) if steady else rng.uniform(0.002, 0.02, n)
    time = 100.0 + np.cumsum(dt)
    omega = rng.normal(0.0, 0.5, (n, 3))                       # rad/s: a manoeuvring vehicle
    f = rng.normal(0.0, 3.0, (n, 3)) + [0.0, 0.0, -9.8]        # m/s^2
    return time, omega * dt[:, None], f * dt[:, None]


def _random_state(rng, scale_factors):
    s = (lambda: rng.normal(0.0, 3e-3, 3)) if scale_factors else (lambda: np.zeros(3))
    return sd.NavState(100.0, random_rotation(rng), rng.normal(0.0, 15.0, 3),
                       rng.normal(0.0, 2000.0, 3), rng.normal(0.0, 0.03, 3),
                       rng.normal(0.0, 1e-4, 3), s(), s())


def _mechanize_with(monkeypatch, implementation, frame, state, chunks, history):
    """Mechanize consecutive chunks with one implementation of kernels.mechanize."""
    with monkeypatch.context() as m:
        m.setattr(kernels, "mechanize", implementation)
        strap = sd.Strapdown(frame)
        previous = None if history is None else (history[0].copy(), history[1].copy())
        gravity = strap.gravity_linearization(state.r_tb_t)
        s, outs = state, []
        for time, dtheta, dv in chunks:
            out = strap.mechanize(s, time, dtheta, dv, gravity, previous)
            s = sd.end_state(s, out)
            previous = out.previous
            outs.append(out)
        return outs, previous[0], previous[1]


@needs_kernels
@pytest.mark.parametrize("steady, scale_factors, with_history",
                         [(True, False, False), (False, True, True), (True, True, True)])
def test_mechanize_matches_python(rng, frame, monkeypatch, steady, scale_factors, with_history):
    """Violent motion in chunks of 1, 333 and 866 samples (up to ~8 s): every output of every
    sample, and the coning/sculling memory handed to the next chunk, agree to 1e-15."""
    state = _random_state(rng, scale_factors)
    time, dtheta, dv = _random_chunk(rng, 1200, steady)
    chunks = [(time[a:b], dtheta[a:b], dv[a:b]) for a, b in ((0, 1), (1, 334), (334, 1200))]
    history = (rng.normal(0, 1e-3, 3), rng.normal(0, 0.05, 3)) if with_history else None
    ref, ref_th, ref_dv = _mechanize_with(monkeypatch, kernels.PYTHON["mechanize"], frame,
                                          state, chunks, history)
    got, got_th, got_dv = _mechanize_with(monkeypatch, KERNELS.mechanize, frame, state, chunks,
                                          history)
    for a, b in zip(ref, got):
        for key in ("C_b_t", "v_tb_t", "r_tb_t", "dv_t"):
            x, y = getattr(a, key), getattr(b, key)
            np.testing.assert_allclose(y, x, rtol=0, atol=1e-15 * np.abs(x).max(), err_msg=key)
        np.testing.assert_array_equal(b.omega_ib_b, a.omega_ib_b)
        np.testing.assert_array_equal(b.f_ib_b, a.f_ib_b)
    np.testing.assert_array_equal(got_th, ref_th)
    np.testing.assert_array_equal(got_dv, ref_dv)


def test_mechanize_comparison_can_fail(rng, frame, monkeypatch):
    """The comparison above can fail: a strapdown that skipped the Earth rotation of the
    attitude (a frame whose Earth rate is zero) is off by far more than rounding."""
    state = _random_state(rng, False)
    time, dtheta, dv = _random_chunk(rng, 400, True)
    ref = sd.Strapdown(frame).mechanize(state, time, dtheta, dv)
    strap = sd.Strapdown(frame)
    strap.omega_ie_t = np.zeros(3)
    wrong = strap.mechanize(state, time, dtheta, dv, sd.Strapdown(frame).gravity_linearization(state.r_tb_t))
    assert np.abs(wrong.C_b_t - ref.C_b_t).max() > 1e-7


def test_python_strapdown_against_an_independent_rotation(rng, frame):
    """Constant body rate, no Earth rate: the attitude is C0 exp([omega x] t) exactly (coning
    vanishes for a fixed axis), independent of how the kernel composes the steps."""
    state = _random_state(rng, False)
    state.b_g = np.zeros(3)
    strap = sd.Strapdown(frame)
    strap.omega_ie_t = np.zeros(3)
    omega = np.array([0.3, -0.2, 0.5])
    n, dt = 200, 0.01
    time = state.time + dt * np.arange(1, n + 1)
    out = strap.mechanize(state, time, np.tile(omega * dt, (n, 1)), np.zeros((n, 3)),
                          sd.Strapdown(frame).gravity_linearization(state.r_tb_t))
    expected = state.C_b_t @ frames.rotation_matrix(omega * n * dt)
    np.testing.assert_allclose(out.C_b_t[-1], expected, atol=1e-13)


def _args_mechanize(n):
    return [np.arange(1.0, n + 1), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(28), np.zeros(7),
            np.zeros(18), np.empty((n, 3, 3))] + [np.empty((n, 3)) for _ in range(5)]


@needs_kernels
def test_mechanize_refuses_wrong_buffers():
    n = 10
    args = _args_mechanize(n)
    args[3][1:10] = np.eye(3).ravel()
    KERNELS.mechanize(*args)                    # the right buffers: accepted
    cases = {1: np.zeros((n - 1, 3)), 3: np.zeros(27), 6: np.empty((n, 3, 2)),
             2: np.zeros((n, 3), dtype=np.int64),          # same byte size, wrong format
             7: np.empty((n, 6), dtype=np.float32),        # same byte size, wrong format
             8: np.empty((3, n)),                           # the right count, wrong shape
             0: np.arange(1.0, n + 1).astype(np.float32)}
    for k, wrong in cases.items():
        bad = list(args)
        bad[k] = wrong
        with pytest.raises(ValueError):
            KERNELS.mechanize(*bad)
    bad = list(args)
    bad[6] = np.empty((n, 3, 3))[:, :, ::-1]    # not contiguous
    with pytest.raises((ValueError, BufferError)):
        KERNELS.mechanize(*bad)
    bad = list(args)
    bad[7] = np.empty((n, 3))
    bad[7].flags.writeable = False              # an output that cannot be written
    with pytest.raises((ValueError, BufferError)):
        KERNELS.mechanize(*bad)
    with pytest.raises(TypeError):
        KERNELS.mechanize(*args[:-1])
    with pytest.raises((TypeError, ValueError, BufferError)):
        KERNELS.mechanize(*(args[:1] + [[0.0] * 3 * n] + args[2:]))    # a list, no buffer


def _random_epochs(rng, m, n_states):
    C = np.stack([random_rotation(rng) for _ in range(m)])
    f = rng.normal(0.0, 3.0, (m, 3)) + [0.0, 0.0, -9.8]
    omega_ie = np.array([0.0, 5.9e-5, -4.2e-5])
    Gamma = np.diag([-1.5e-6, -1.5e-6, 3.1e-6])
    if n_states == em.N_STATES:
        F = em.system_matrices(em.StateLayout(), C, f, omega_ie, Gamma)
        G = em.noise_matrices(em.StateLayout(), C)
    elif n_states == em.N_STATES_SF:
        s_a, s_g = rng.normal(0, 1e-3, 3), rng.normal(0, 1e-3, 3)
        F = np.stack([system_matrix(C[k], C[k] @ f[k], omega_ie, Gamma, n_states,
                                       f[k], rng.normal(0, 0.3, 3), s_a, s_g) for k in range(m)])
        G = np.stack([noise_matrix(C[k], n_states, s_a, s_g) for k in range(m)])
    else:                     # a larger model: the 15 states and extra Gauss-Markov states
        extra = n_states - em.N_STATES
        F = np.zeros((m, n_states, n_states))
        G = np.zeros((m, n_states, em.N_NOISES + extra))
        F[:, :15, :15] = em.system_matrices(em.StateLayout(), C, f, omega_ie, Gamma)
        G[:, :15, :12] = em.noise_matrices(em.StateLayout(), C)
        F[:, 6:9, 15:18] = rng.normal(0, 0.1, (m, 3, 3))     # coupling into the extra states
        for j in range(15, n_states):
            F[:, j, j] = -1.0 / 50.0
            G[:, j, em.N_NOISES + j - 15] = 1.0
    q = rng.uniform(1e-12, 1e-4, G.shape[-1])
    return F, G, q


def _discretize_with(implementation, F, G, q, T):
    m, n, p = G.shape
    Phi, Q = np.empty((m, n, n)), np.empty((m, n, n))
    implementation(m, n, p, np.ascontiguousarray(F), np.ascontiguousarray(G), q,
                   np.asarray(T, float), Phi, Q)
    return Phi, Q


@needs_kernels
@pytest.mark.parametrize("n_states", [em.N_STATES, em.N_STATES_SF, 40])
def test_discretize_composed_matches_python(rng, n_states):
    """Intervals from 1 ms to 3 s (0 to 7 doublings of the Taylor step): Phi_0k and Q_0k of
    every epoch agree with the Python series to 1e-12 (Q relative to sqrt(Q_ii Q_jj)), for the
    15- and 21-state models and a 40-state one."""
    m = 12
    F, G, q = _random_epochs(rng, m, n_states)
    T = np.array([0.001, 0.005, 0.025, 0.0251, 0.05, 0.1, 0.1, 0.3, 0.1, 1.0, 3.0, 0.02])
    Phi_ref, Q_ref = _discretize_with(kernels.PYTHON["discretize"], F, G, q, T)
    Phi, Q = _discretize_with(KERNELS.discretize, F, G, q, T)
    np.testing.assert_allclose(Phi, Phi_ref, rtol=0, atol=1e-12 * np.abs(Phi_ref).max())
    scale = np.sqrt(np.einsum("kii,kjj->kij", Q_ref, Q_ref))
    assert (np.abs(Q - Q_ref) / scale).max() < 1e-12


@needs_kernels
def test_discretize_refuses_wrong_buffers(rng):
    F, G, q = _random_epochs(rng, 3, em.N_STATES)
    T = np.full(3, 0.1)
    out = np.empty((3, 15, 15)), np.empty((3, 15, 15))
    KERNELS.discretize(3, 15, 12, F, G, q, T, *out)
    for args in ((3, 15, 12, F, G, q[:11], T, *out), (4, 15, 12, F, G, q, T, *out),
                 (3, 40, 12, F, G, q, T, *out), (0, 15, 12, F, G, q, T, *out),
                 (3, 15, 12, F.astype(np.float32), G, q, T, *out),
                 (3, 15, 12, F, G, q, T.astype(np.int64), *out),
                 (3, 15, 12, F.reshape(15, 3, 15), G, q, T, *out)):
        with pytest.raises(ValueError):
            KERNELS.discretize(*args)


def _interval_inputs(rng, n_states):
    """A constant part F0 (Earth rate, gravity gradient, r_dot = v, Gauss-Markov decays beyond
    the 15 core states), an interval's sums dv_t, C_dt for T = 0.05 s and a diagonal q."""
    extra = n_states - em.N_STATES
    layout = em.StateLayout(augmented=(em.AugmentedState("u", extra, 1.0, 30.0),) if extra
                            else ())
    F0 = em.constant_part(layout, np.array([0.0, 5.9e-5, -4.2e-5]),
                          np.diag([-1.5e-6, -1.5e-6, 3.1e-6]))
    T = 0.05
    C_dt = (random_rotation(rng) + 1e-4 * rng.normal(size=(3, 3))) * T   # slightly off
    dv_t = (np.array([1.2, -0.4, -9.8]) + rng.normal(size=3)) * T
    q = rng.uniform(1e-12, 1e-4, n_states)
    return F0, dv_t, C_dt, T, q


@needs_kernels
@pytest.mark.parametrize("n_states", [em.N_STATES, 18, 24])
@pytest.mark.parametrize("T", [0.001, 0.05, 0.3, 2.0])
def test_interval_matches_python(rng, n_states, T):
    """One covariance interval from its sums (every fix's): Phi and Q_d of the kernel agree with
    the Python implementation to 1e-12, for 15 states, the default 18 and 24 (0 to 5 step
    doublings); and both are the general path's F (system_matrices) discretized."""
    F0, dv_t, C_dt, _, q = _interval_inputs(rng, n_states)
    C_dt, dv_t = C_dt / 0.05 * T, dv_t / 0.05 * T
    out = {}
    for name, implementation in (("python", kernels.PYTHON["interval"]),
                                 ("kernel", KERNELS.interval)):
        Phi, Q = np.empty((n_states, n_states)), np.empty((n_states, n_states))
        implementation(n_states, F0, dv_t, C_dt, T, q, Phi, Q)
        out[name] = Phi, Q
    (Phi_ref, Q_ref), (Phi, Q) = out["python"], out["kernel"]
    np.testing.assert_allclose(Phi, Phi_ref, rtol=0, atol=1e-12 * np.abs(Phi_ref).max())
    scale = np.sqrt(np.outer(np.diag(Q_ref), np.diag(Q_ref)))
    assert (np.abs(Q - Q_ref) / scale).max() < 1e-12
    layout = em.StateLayout(augmented=(em.AugmentedState("u", n_states - 15, 1.0, 30.0),)
                            if n_states > 15 else ())
    F = em.system_matrices(layout, frames.orthonormalize(C_dt / T)[None], (dv_t / T)[None],
                           None, None, constant=F0)
    Phi_g, Q_g = em.discretize_composed(F, np.eye(n_states)[None], q, [T])
    np.testing.assert_allclose(Phi, Phi_g[0], rtol=0, atol=1e-12 * np.abs(Phi_g).max())
    assert (np.abs(Q - Q_g[0]) / scale).max() < 1e-12


@needs_kernels
def test_interval_refuses_wrong_buffers(rng):
    F0, dv_t, C_dt, T, q = _interval_inputs(rng, 15)
    out = np.empty((15, 15)), np.empty((15, 15))
    KERNELS.interval(15, F0, dv_t, C_dt, T, q, *out)
    for args in ((15, F0.astype(np.float32), dv_t, C_dt, T, q, *out),
                 (15, F0, dv_t[:2], C_dt, T, q, *out),
                 (15, F0, dv_t, C_dt.T, T, q, *out),                  # not contiguous
                 (15, F0, dv_t, C_dt, T, q[:14], *out),
                 (15, F0, dv_t, C_dt, T, q.astype(np.int64), *out),
                 (18, F0, dv_t, C_dt, T, q, *out),
                 (14, F0[:14, :14].copy(), dv_t, C_dt, T, q[:14], *out),
                 (15, F0, dv_t, C_dt, 0.0, q, *out),
                 (15, F0, dv_t, C_dt, float("nan"), q, *out)):
        with pytest.raises((ValueError, BufferError)):
            KERNELS.interval(*args)
    with pytest.raises((ValueError, BufferError)):        # a read-only output
        Phi = np.empty((15, 15))
        Phi.flags.writeable = False
        KERNELS.interval(15, F0, dv_t, C_dt, T, q, Phi, out[1])


def _random_solution(rng, n, frame):
    euler = np.stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-np.pi / 2, np.pi / 2, n),
                      rng.uniform(-np.pi, np.pi, n)])
    euler[1, :4] = [np.pi / 2, -np.pi / 2, np.pi / 2 - 1e-9, 0.0]    # gimbal lock and edges
    euler[2, 4:6] = [-1e-17, np.pi]                                  # yaw at the 0/360 seam
    C_t_n = frame.C_t_n(35.0, 139.0)
    C_b_t = C_t_n.T @ frames.euler_to_dcm_many(*euler)
    A = rng.normal(0.0, 1.0, (n, 15, 15))
    P = A @ A.transpose(0, 2, 1) * 1e-2
    P[:3, 6:9, 6:9] *= -1.0                                           # invalid: sigma nan
    data = {"time": np.arange(n) * 0.01, "C_b_t": C_b_t,
            "v_tb_t": rng.normal(0.0, 20.0, (n, 3)), "r_tb_t": rng.normal(0.0, 5e4, (n, 3)),
            "b_a": rng.normal(0.0, 1e-2, (n, 3)), "b_g": rng.normal(0.0, 1e-4, (n, 3)),
            "P_compact": np.stack([solution.compact_covariance(p) for p in P])}
    return data


@needs_kernels
def test_user_frames_match_python(rng, frame, monkeypatch):
    """Every solution column from the kernel equals the Python conversion to rounding: NED
    velocity, Euler angles (yaw in [0, 360) at the seam, pitch at +-90 deg) and sigmas (nan
    where P's block is not positive, as numpy's sqrt gives)."""
    data = _random_solution(rng, 500, frame)
    got = solution.to_user_frames(frame, data)
    monkeypatch.setattr(kernels, "user_frames", kernels.PYTHON["user_frames"])
    with np.errstate(invalid="ignore"):
        ref = solution.to_user_frames(frame, data)
    assert list(got) == list(ref)
    for key in ref:
        x, y = np.asarray(ref[key]), np.asarray(got[key])
        assert np.array_equal(np.isnan(x), np.isnan(y)), key
        ok = ~np.isnan(x)
        if key == "yaw":             # 359.99999... against 0.0 would be a seam error
            np.testing.assert_allclose(y[ok], x[ok], rtol=0, atol=1e-9, err_msg=key)
            assert ((y >= 0.0) & (y < 360.0)).all()
        else:
            np.testing.assert_allclose(y[ok], x[ok], rtol=1e-9, atol=1e-12, err_msg=key)
    assert np.isnan(got["pos_std_n"][:3]).all() and not np.isnan(got["pos_std_n"][3:]).any()


def test_user_frames_against_frames_module(rng, frame):
    """The kernel in use (compiled or Python) against frames.dcm_to_euler and C_t_n directly."""
    data = _random_solution(rng, 50, frame)
    with np.errstate(invalid="ignore"):
        got = solution.to_user_frames(frame, data)
    lat, lon, _ = frame.to_geodetic(data["r_tb_t"])
    for k in range(6, 50):
        C_t_n = frame.C_t_n(lat[k], lon[k])
        roll, pitch, yaw = frames.dcm_to_euler(C_t_n @ data["C_b_t"][k])
        np.testing.assert_allclose([got["roll"][k], got["pitch"][k]], np.degrees([roll, pitch]),
                                   atol=1e-9)
        assert abs((got["yaw"][k] - np.degrees(yaw) + 180.0) % 360.0 - 180.0) < 1e-9
        np.testing.assert_allclose([got["vel_n"][k], got["vel_e"][k], got["vel_d"][k]],
                                   C_t_n @ data["v_tb_t"][k], rtol=1e-12, atol=1e-12)


@needs_kernels
def test_user_frames_refuses_wrong_buffers(rng, frame):
    n = 4
    args = [np.zeros(n), np.zeros(n), np.eye(3), np.zeros((n, 3, 3)), np.zeros((n, 3)),
            np.zeros((n, 33)), np.empty((n, 15))]
    KERNELS.user_frames(n, 33, *args)
    with pytest.raises(ValueError):
        KERNELS.user_frames(n, 20, *args)          # a P row must hold the three 3x3 blocks
    with pytest.raises(ValueError):
        KERNELS.user_frames(n + 1, 33, *args)
    for k, wrong in ((6, np.empty((n, 14))), (0, np.zeros(n, dtype=np.int64)),
                     (5, np.zeros((33, n)))):
        bad = list(args)
        bad[k] = wrong
        with pytest.raises(ValueError):
            KERNELS.user_frames(n, 33, *bad)


def _gnss_inputs(rng):
    return (random_rotation(rng), rng.normal(0.0, 50.0, 3), rng.normal(0.0, 50.0, 3),
            rng.normal(0.0, 1.0, 3), rng.normal(0.0, 0.5, 3), rng.normal(0.0, 7.3e-5, 3))


@needs_kernels
@pytest.mark.parametrize("kind, ncols", [(0, 9), (0, 18), (1, 15), (1, 18), (1, 21)])
def test_gnss_innovation_matches_python(rng, kind, ncols):
    """The same IEEE operations in the same order: the C and the Python innovation and H agree
    to the bit (what keeps a run's outputs byte-identical with and without the extension), and
    both agree with the equations written with numpy (measurements/gnss.py's module doc)."""
    for _ in range(50):
        C, x, meas, lever, w, wie = _gnss_inputs(rng)
        out = [(np.full(3, np.nan), np.full((3, ncols), np.nan)) for _ in range(2)]
        KERNELS.gnss_innovation(kind, C, x, meas, lever, w, wie, *out[0])
        kernels.PYTHON["gnss_innovation"](kind, C, x, meas, lever, w, wie, *out[1])
        np.testing.assert_array_equal(out[0][0], out[1][0])
        np.testing.assert_array_equal(out[0][1], out[1][1])
        H_expected = np.zeros((3, ncols))
        if kind == 0:
            a = C @ lever
            dz_expected = meas - (x + a)
            H_expected[:, 0:3], H_expected[:, 6:9] = -frames.skew(a), np.eye(3)
        else:
            a = C @ np.cross(w - C.T @ wie, lever)
            dz_expected = meas - (x + a)
            H_expected[:, 0:3] = -frames.skew(a) + frames.skew(C @ lever) @ frames.skew(wie)
            H_expected[:, 3:6], H_expected[:, 12:15] = np.eye(3), C @ frames.skew(lever)
        np.testing.assert_allclose(out[0][0], dz_expected, rtol=0, atol=1e-12)
        np.testing.assert_allclose(out[0][1], H_expected, rtol=0, atol=1e-12)


@needs_kernels
def test_gnss_innovation_refuses_wrong_buffers(rng):
    C, x, meas, lever, w, wie = _gnss_inputs(rng)
    args = [C, x, meas, lever, w, wie, np.empty(3), np.empty((3, 15))]
    KERNELS.gnss_innovation(1, *args)
    for kind, H in ((1, np.empty((3, 14))), (0, np.empty((3, 8))), (0, np.empty(28)),
                    (2, np.empty((3, 15)))):
        with pytest.raises(ValueError):
            KERNELS.gnss_innovation(kind, *args[:7], H)
    for k, wrong in ((0, np.eye(4)), (6, np.empty(4)), (3, np.zeros(3, dtype=np.int64))):
        bad = list(args)
        bad[k] = wrong
        with pytest.raises(ValueError):
            KERNELS.gnss_innovation(1, *bad)
    with pytest.raises((ValueError, BufferError)):  # an output must be C-contiguous
        KERNELS.gnss_innovation(1, *args[:7], np.empty((15, 3)).T)
    readonly = np.empty(3)
    readonly.flags.writeable = False
    with pytest.raises((ValueError, BufferError)):
        KERNELS.gnss_innovation(1, *args[:6], readonly, args[7])


@needs_kernels
def test_epilogue_kernels_match_python(rng):
    """all_finite, symmetrize and correction (the update's epilogue) against their twins, to the
    bit, and against what they replace: np.isfinite, P += P.T.copy(); P *= 0.5 (what the
    filter did before), frames.rotation_matrix and numpy's sums (so a run's outputs stay
    byte-identical)."""
    for _ in range(50):
        arrays = [rng.normal(size=size) for size in (324, 9, 3, 3)]
        assert KERNELS.all_finite(*arrays) and kernels.PYTHON["all_finite"](*arrays)
        for bad in (np.inf, -np.inf, np.nan):
            k = rng.integers(4)
            i = rng.integers(arrays[k].size)
            spoiled = [a.copy() for a in arrays]
            spoiled[k][i] = bad
            assert not KERNELS.all_finite(*spoiled)
            assert not kernels.PYTHON["all_finite"](*spoiled)
        A = rng.normal(size=(18, 18))
        P = [A.copy(), A.copy(), A.copy()]
        KERNELS.symmetrize(18, P[0])
        kernels.PYTHON["symmetrize"](18, P[1])
        P[2] += P[2].T.copy()
        P[2] *= 0.5
        np.testing.assert_array_equal(P[0], P[1])
        np.testing.assert_array_equal(P[0], P[2])
        for scale in (1.0, 1e-3, 1e-9):                 # 1e-9: below the series threshold
            dx = rng.normal(size=18) * scale
            v, r, b_a, b_g = (rng.normal(size=3) for _ in range(4))
            C_b_t = random_rotation(rng)
            out = [(np.full((3, 3), np.nan), np.full(12, np.nan)) for _ in range(2)]
            KERNELS.correction(dx, v, r, b_a, b_g, C_b_t, *out[0])
            kernels.PYTHON["correction"](dx, v, r, b_a, b_g, C_b_t, *out[1])
            _assert_blas_equal(out[0][0], out[1][0])
            np.testing.assert_array_equal(out[0][1], out[1][1])
            _assert_blas_equal(out[0][0], frames.rotation_matrix(dx[0:3]).dot(C_b_t))
            np.testing.assert_array_equal(
                out[0][1], np.concatenate((v + dx[3:6], r + dx[6:9], b_a + dx[9:12],
                                           b_g + dx[12:15])))


@needs_kernels
def test_epilogue_kernels_refuse_wrong_buffers(rng):
    with pytest.raises(ValueError):
        KERNELS.all_finite(np.zeros(3, dtype=np.int64))
    with pytest.raises((ValueError, BufferError)):
        KERNELS.all_finite(np.eye(3).T[:, :2])            # not C-contiguous
    with pytest.raises(ValueError):
        KERNELS.symmetrize(4, np.eye(3))
    with pytest.raises(ValueError):
        KERNELS.symmetrize(-1, np.eye(3))
    readonly = np.eye(3)
    readonly.flags.writeable = False
    with pytest.raises((ValueError, BufferError)):
        KERNELS.symmetrize(3, readonly)
    args = [rng.normal(size=15)] + [rng.normal(size=3) for _ in range(4)] + [
        np.eye(3), np.empty(9), np.empty(12)]
    KERNELS.correction(*args)
    for k, wrong in ((0, np.empty(14)), (1, np.empty(4)), (5, np.empty(8)), (6, np.empty(8)),
                     (7, np.empty(13))):
        bad = list(args)
        bad[k] = wrong
        with pytest.raises(ValueError):
            KERNELS.correction(*bad)
    with pytest.raises((ValueError, BufferError)):
        KERNELS.correction(*args[:6], readonly, args[7])   # C_out read-only
    with pytest.raises((ValueError, BufferError)):
        KERNELS.correction(*args[:5], np.eye(3).T[:, ::-1], *args[6:])   # not C-contiguous


def _gate_inputs(rng, n, sizes, nan_rate=0.05):
    """P (n, n), H stacked (m, n) and per measurement (dz, R, scale): a mix of scales of 1
    and not, an occasional dz with a NaN."""
    A = rng.normal(size=(n, n)) * 10.0 ** rng.uniform(-3, 3, n)
    P = A @ A.T
    H = rng.normal(size=(sum(sizes), n)) * (rng.random((sum(sizes), n)) < 0.5)
    parts = []
    for d in sizes:
        dz = rng.normal(size=d)
        if rng.random() < nan_rate:
            dz[rng.integers(d)] = np.nan
        B = rng.normal(size=(d, d))
        scale = 1.0 if rng.random() < 0.3 else float(rng.uniform(0.1, 10.0))
        parts.append((dz, B @ B.T + 0.1 * np.eye(d), scale))
    return P, H, parts


def _gate_with(implementation, P, H, parts):
    nis = np.full(2 * len(parts), -1.0)
    args = [P, H, nis]
    for dz, R, scale in parts:
        args += (dz, R, scale, np.full((dz.size, dz.size), -1.0))
    return implementation(*args), nis, args[6::4]


@needs_kernels
@pytest.mark.parametrize("n, sizes", [(15, [3, 3]), (18, [3]), (21, [1, 2, 3]), (24, [6]),
                                      (18, [12]), (15, [2, 1, 1]), (18, [15])])
def test_gate_statistics_matches_python(rng, n, sizes):
    """The gate's statistic (S and both NIS of each measurement of an epoch) against its twin
    to the bit, and against what update_step computed before it: H.dot(P).dot(H.T), each
    block + R, NIS by filter.solve (np.linalg.solve's dgesv) with the file's R and with R
    scaled, NaN for a dz that is not finite; so a run's outputs stay byte-identical."""
    import math
    from ins_gnss.filter import solve
    for _ in range(60):
        P, H, parts = _gate_inputs(rng, n, sizes)
        status_c, nis_c, S_c = _gate_with(KERNELS.gate_statistics, P, H, parts)
        status_p, nis_p, S_p = _gate_with(kernels.PYTHON["gate_statistics"], P, H, parts)
        assert status_c == status_p == 0
        _assert_blas_equal(nis_c, nis_p)
        HPHt, row = H.dot(P).dot(H.T), 0
        for j, (dz, R, scale) in enumerate(parts):
            _assert_blas_equal(S_c[j], S_p[j])
            S = HPHt[row:row + dz.size, row:row + dz.size] + R
            row += dz.size
            if all(map(math.isfinite, dz.tolist())):
                nis_file = float(dz.dot(solve(S, dz)))
                if scale != 1.0:
                    S = S + (scale - 1.0) * R
                nis = nis_file if scale == 1.0 else float(dz.dot(solve(S, dz)))
            else:
                nis_file = nis = math.nan
            _assert_blas_equal(S_c[j], S)
            _assert_blas_equal(nis_c[2 * j:2 * j + 2], [nis_file, nis])


@needs_kernels
@pytest.mark.parametrize("n, sizes", [(15, [1]), (18, [1]), (21, [1]), (18, [16]), (18, [3, 20])])
def test_gate_statistics_leaves_numpys_other_paths_to_the_twin(rng, n, sizes):
    """numpy takes a one-row H to dgemv and ddot, and sums a dot product of 16 values or more
    with its vectorized ddot: the kernel refuses both (its dgemm and its running sum would
    round differently) and update_step's call takes the twin, which is numpy's statement and
    gives the bits the update computed before the kernel (a barometer's, a magnetometer's
    one-row epoch)."""
    import math
    from ins_gnss import update_step
    from ins_gnss.filter import solve
    for _ in range(40):
        P, H, parts = _gate_inputs(rng, n, sizes, nan_rate=0.0)
        if H.shape[0] == 1:
            H[0, rng.integers(n, size=3)] = rng.normal(size=3)    # a few nonzeros, as a sensor's
        with pytest.raises(ValueError):
            _gate_with(KERNELS.gate_statistics, P, H, parts)
        status, nis, S_out = _gate_with(lambda *a: update_step._gate_statistics(list(a)), P, H,
                                        parts)
        assert status == 0
        HPHt, row = H.dot(P).dot(H.T), 0
        for j, (dz, R, scale) in enumerate(parts):
            S = HPHt[row:row + dz.size, row:row + dz.size] + R
            row += dz.size
            nis_file = float(dz.dot(solve(S, dz)))
            if scale != 1.0:
                S = S + (scale - 1.0) * R
            expected = nis_file if scale == 1.0 else float(dz.dot(solve(S, dz)))
            assert math.isfinite(expected)
            np.testing.assert_array_equal(S_out[j], S)
            np.testing.assert_array_equal(nis[2 * j:2 * j + 2], [nis_file, expected])


@needs_kernels
def test_gate_statistics_reports_a_singular_s_and_refuses_wrong_buffers(rng):
    """A singular S is reported by its measurement's 1-based index (the twin's too); buffers
    of the wrong size, dtype or layout are refused (update_step then takes the twin)."""
    P, H, parts = _gate_inputs(rng, 15, [3, 3], nan_rate=0.0)
    H[3:] = 0.0
    parts[1] = (parts[1][0], np.zeros((3, 3)), 1.0)
    assert _gate_with(KERNELS.gate_statistics, P, H, parts)[0] == 2
    assert _gate_with(kernels.PYTHON["gate_statistics"], P, H, parts)[0] == 2
    P, H, parts = _gate_inputs(rng, 15, [3], nan_rate=0.0)
    dz, R, scale = parts[0]
    good = [P, H, np.empty(2), dz, R, scale, np.empty((3, 3))]
    assert KERNELS.gate_statistics(*good) == 0
    for k, wrong in ((0, np.eye(14)), (1, np.ones((3, 14))), (2, np.empty(3)), (3, np.ones(4)),
                     (4, np.eye(2)), (6, np.empty((2, 2))), (4, np.eye(3, dtype=np.float32)),
                     (4, np.eye(3).T[:, ::-1])):
        bad = list(good)
        bad[k] = wrong
        with pytest.raises((ValueError, BufferError)):
            KERNELS.gate_statistics(*bad)
    with pytest.raises(TypeError):
        KERNELS.gate_statistics(*good[:6])
    with pytest.raises(TypeError):
        KERNELS.gate_statistics(*good[:5], "1.0", good[6])
    readonly = np.empty((3, 3))
    readonly.flags.writeable = False
    with pytest.raises((ValueError, BufferError)):
        KERNELS.gate_statistics(*good[:6], readonly)


@needs_kernels
def test_learn_scale_matches_python(rng):
    """The noise scales' lesson (adaptive.NoiseScales.learn) compiled and its Python twin, to
    the bit over long random sequences that take every branch: accepted and rejected, pairs
    over and beyond MAX_PAIR_GAP, levels inside and outside the dead band, positively and
    negatively correlated innovations (alpha moved), a variance of zero, the bounds reached;
    and the kernel's constants are adaptive.py's."""
    from ins_gnss import adaptive
    constants = KERNELS.LEARN_CONSTANTS
    for name, value in constants.items():
        assert getattr(adaptive, name) == value, name
    branches = set()
    for trial in range(40):
        scales = [adaptive.KindScale(), adaptive.KindScale()]
        alphas = [1.0, 1.0]
        lag = rng.uniform(-0.9, 0.9)            # the innovations' correlation
        size = float(10.0 ** rng.uniform(-2, 2))  # NIS level: the scale must move
        dof = int(rng.choice([1, 2, 3, 6]))
        previous = rng.normal(size=dof)
        time = 0.0
        for k in range(150):
            time += float(rng.choice([0.05, 1.0, 6.0], p=[0.45, 0.5, 0.05]))
            dz = lag * previous + math.sqrt(1 - lag * lag) * rng.normal(size=dof)
            previous = dz
            dz = dz * math.sqrt(size)
            S = np.diag(rng.uniform(0.5, 2.0, dof))
            if rng.random() < 0.05:
                S[0, 0] = 0.0
            nis = float(max(1e-15, dz.dot(dz / np.maximum(np.diag(S), 1e-9))))
            accepted = bool(rng.random() < 0.9)
            informs = bool(trial % 4)
            expected = adaptive._EXPECTED[dof]
            for j, implementation in enumerate((KERNELS.learn_scale, adaptive._learn_scale)):
                alphas[j] = implementation(scales[j], dz, S, nis, accepted, time, informs,
                                           expected, alphas[j])
            a, b = scales
            assert alphas[0] == alphas[1]
            assert (a.beta, a.level, a.rho, a.last_time, a.count, a.pairs, a.rejected) == \
                   (b.beta, b.level, b.rho, b.last_time, b.count, b.pairs, b.rejected)
            assert a.last_w == b.last_w
            branches.add((alphas[0] != 1.0, a.beta != 1.0, a.pairs >= adaptive.MIN_PAIRS))
    assert {(True, True, True), (False, True, False)} <= branches


@needs_kernels
def test_learn_scale_refuses_wrong_buffers(rng):
    from ins_gnss import adaptive
    s = adaptive.KindScale()
    good = [s, np.ones(3), np.eye(3), 2.0, True, 1.0, True, 1.0, 1.0]
    assert KERNELS.learn_scale(*good) == 1.0 and s.count == 1
    for k, wrong in ((1, np.ones(0)), (2, np.eye(2)), (1, np.ones(3, np.float32)),
                     (2, np.eye(3).T[:, ::-1])):
        bad = list(good)
        bad[k] = wrong
        with pytest.raises((ValueError, BufferError)):
            KERNELS.learn_scale(*bad)
    with pytest.raises(AttributeError):
        KERNELS.learn_scale(object(), *good[1:])


@needs_kernels
def test_orthonormalize_matches_python(rng):
    """The polar step C (3/2 I - 1/2 C^T C) compiled (BLAS products), its twin and
    frames.orthonormalize's numpy statement, to the bit, for near-rotations and any 3 x 3."""
    half = 1.5 * np.eye(3)
    for k in range(3000):
        C = random_rotation(rng) + rng.normal(size=(3, 3)) * 10.0 ** rng.uniform(-12, -2)
        if k % 50 == 0:
            C = rng.normal(size=(3, 3))
        out = [np.full((3, 3), np.nan), np.full((3, 3), np.nan)]
        KERNELS.orthonormalize(C, out[0])
        kernels.PYTHON["orthonormalize"](C, out[1])
        expected = C.dot(half - 0.5 * C.T.dot(C))
        _assert_blas_equal(out[0], expected)
        np.testing.assert_array_equal(out[1], expected)
        _assert_blas_equal(frames.orthonormalize(C), expected)
    C = random_rotation(rng)
    np.testing.assert_array_equal(frames.orthonormalize(C.T), C.T.dot(half - 0.5 * C.dot(C.T)))
    for wrong in (np.eye(2), np.eye(3, dtype=np.float32)):
        with pytest.raises(ValueError):
            KERNELS.orthonormalize(wrong, np.empty((3, 3)))
    with pytest.raises((ValueError, BufferError)):
        KERNELS.orthonormalize(np.eye(3).T[:, ::-1], np.empty((3, 3)))


def test_disabled_means_python(monkeypatch):
    """INS_GNSS_NO_COMPILED=1 turns the extension off."""
    monkeypatch.setattr(compiled, "DISABLED", True)
    assert compiled.load("_navkernels") is None
    assert not any(compiled.status().values())


def test_whole_run_is_the_same_with_and_without_the_extension(tmp_path, monkeypatch):
    """`ins-gnss run` on a 40 s simulated MEMS drive, with the compiled kernels and with the
    Python ones: the same solution, value by value, to 1e-9 of each column's range."""
    from ins_gnss import datafiles, simulate
    from ins_gnss.pipeline import run_files
    result = simulate.simulate(profile="car", duration=40.0, imu_rate=100.0, gnss_rate=1.0,
                               imu_errors="mems", gnss_sigma_h=1.5, gnss_sigma_v=1.5,
                               gnss_sigma_vel=0.1, perturb_initial=True, seed=5)
    simulate.write_scenario(result, tmp_path)
    args = (tmp_path / "imu.csv", tmp_path / "gnss.csv", tmp_path / "config.toml")
    run_files(*args, tmp_path / "default.parquet", log=None)
    with monkeypatch.context() as m:
        for name, implementation in kernels.PYTHON.items():
            m.setattr(kernels, name, implementation)
        run_files(*args, tmp_path / "python.parquet", log=None)
    a = datafiles.read_table(tmp_path / "python.parquet")
    b = datafiles.read_table(tmp_path / "default.parquet")
    assert list(a) == list(b) and len(a["time"]) == len(b["time"]) > 3000
    for key in a:
        span = np.ptp(a[key]) or 1.0
        np.testing.assert_allclose(b[key], a[key], rtol=0, atol=1e-9 * span + 1e-12, err_msg=key)


def _compiler():
    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    return shutil.which(cc)


def test_kernels_are_built_where_a_compiler_exists():
    """pip install -e . (the README's developer install) builds the kernels when a C compiler
    is on PATH; a suite that silently ran only the Python code would not test them."""
    if compiled.DISABLED:
        pytest.skip("INS_GNSS_NO_COMPILED is set")
    if _compiler() is None:
        pytest.skip("no C compiler on PATH: the Python kernels run")
    missing = [name for name, ok in compiled.status().items() if not ok]
    assert not missing, (f"{missing} not built although a compiler exists: install with "
                         "`pip install -e .` or run `python setup.py build_ext --inplace`")


SANITIZED_TESTS = ("test_mechanize_matches_python or test_mechanize_refuses or "
                   "test_discretize or test_interval or test_user_frames_match or "
                   "test_user_frames_refuses or test_gnss_innovation or "
                   "test_epilogue_kernels or test_gate_statistics or test_learn_scale or "
                   "test_orthonormalize")


@pytest.mark.slow
def test_kernels_clean_under_address_and_undefined_behaviour_sanitizers(tmp_path):
    """Build the extension's sources (ins_gnss/_navkernels*.c) with -fsanitize=address,undefined
    (every UB report fatal) and run the
    kernel tests above in a subprocess against that build (the ASan runtime preloaded, since
    the Python interpreter itself is not instrumented). Skipped where there is no compiler or
    its sanitizer runtimes are missing."""
    cc = _compiler()
    if cc is None or sys.platform != "linux":
        pytest.skip("needs a C compiler with sanitizers on Linux")
    runtimes = []
    for lib in ("libasan.so", "libubsan.so"):
        found = subprocess.run([cc, f"-print-file-name={lib}"], capture_output=True, text=True)
        path = found.stdout.strip()
        if not os.path.isabs(path) or not os.path.exists(path):
            pytest.skip(f"{cc} has no {lib}")
        runtimes.append(path)
    package = tmp_path / "ins_gnss"
    package.mkdir()
    for source in (REPO / "ins_gnss").glob("*.py"):
        shutil.copy(source, package / source.name)
    (tmp_path / "tests" / "unit").mkdir(parents=True)
    shutil.copy(REPO / "tests" / "conftest.py", tmp_path / "tests" / "conftest.py")
    shutil.copytree(REPO / "tests" / "support", tmp_path / "tests" / "support",
                    ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(Path(__file__), tmp_path / "tests" / "unit" / "test_navkernels.py")
    target = package / ("_navkernels" + sysconfig.get_config_var("EXT_SUFFIX"))
    build = subprocess.run(
        [cc, "-shared", "-fPIC", "-O1", "-g", "-fno-omit-frame-pointer", "-ffp-contract=off",
         "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
         f"-I{sysconfig.get_paths()['include']}",
         *(str(p) for p in sorted((REPO / "ins_gnss").glob("_navkernels*.c"))),
         "-o", str(target), "-lm"], capture_output=True, text=True)
    if build.returncode != 0:
        pytest.skip(f"the sanitizer build failed (no sanitizer support?): {build.stderr[-500:]}")
    env = dict(os.environ, LD_PRELOAD=":".join(runtimes), PYTHONPATH=str(tmp_path),
               ASAN_OPTIONS="detect_leaks=0:abort_on_error=0:exitcode=99",
               UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1:exitcode=98")
    env.pop("INS_GNSS_NO_COMPILED", None)
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                          "tests/unit/test_navkernels.py", "-k", SANITIZED_TESTS],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    report = run.stdout[-3000:] + run.stderr[-3000:]
    assert run.returncode == 0, report
    summary = run.stdout.strip().splitlines()[-1]
    assert "passed" in summary and "skipped" not in summary, report
    assert "ERROR: AddressSanitizer" not in run.stderr and "runtime error" not in run.stderr


def _kernel_call_in_a_child(call: str) -> str:
    """Run `call` (Python code with K the compiled kernels, np numpy) in a fresh interpreter, so
    that a kernel that reads past a buffer crashes the child and not this test session (under
    the sanitizer run the child inherits its build and runtimes); its stdout: the exception's
    type and message."""
    code = ("import numpy as np\nfrom ins_gnss import compiled\n"
            "K = compiled.load('_navkernels')\n"
            f"try:\n    {call}\nexcept Exception as exc:\n"
            "    print(type(exc).__name__ + ': ' + str(exc))\nelse:\n    print('no error')\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=REPO, timeout=120)
    assert run.returncode == 0, f"the kernel crashed (status {run.returncode}): {run.stderr[-2000:]}"
    return run.stdout.strip()


@needs_kernels
@pytest.mark.parametrize("n, stride", [(16, 2 ** 60 + 33),       # 16 stride wraps to 16 x 33
                                       (4, 2 ** 62 + 33),        # so does 4 stride
                                       (2 ** 61, 33),            # 15 n and 9 n wrap
                                       (3, 2 ** 63 // 3 + 1)])   # 3 stride just past the top
def test_user_frames_refuses_overflowing_sizes(n, stride):
    """Sizes whose product wraps (stride x n, 15 n) are refused before they are multiplied:
    with a (16, 33) P_compact and stride 2^60 + 33, 16 x stride wraps to the buffer's 528
    values and the second row would be read 2^63 bytes away."""
    rows = n if n < 100 else 4
    got = _kernel_call_in_a_child(
        f"K.user_frames({n}, {stride}, np.zeros({rows}), np.zeros({rows}), np.eye(3), "
        f"np.zeros(({rows}, 3, 3)), np.zeros(({rows}, 3)), np.zeros(({rows}, 33)), "
        f"np.empty(({rows}, 15)))")
    assert got.startswith("ValueError: user_frames:") and "overflow" in got, got
    with pytest.raises(ValueError):                        # the Python kernel refuses it too
        kernels._user_frames_python(n, stride, np.zeros(rows), np.zeros(rows), np.eye(3),
                                    np.zeros((rows, 3, 3)), np.zeros((rows, 3)),
                                    np.zeros((rows, 33)), np.empty((rows, 15)))


@needs_kernels
@pytest.mark.parametrize("m", [2 ** 56 + 3, 2 ** 62])
def test_discretize_refuses_overflowing_sizes(m):
    """m x n^2 and m x n x p are checked against PY_SSIZE_T_MAX before they are formed."""
    got = _kernel_call_in_a_child(
        f"K.discretize({m}, 16, 16, np.zeros((3, 16, 16)), np.zeros((3, 16, 16)), np.ones(16), "
        "np.full(3, 0.1), np.empty((3, 16, 16)), np.empty((3, 16, 16)))")
    assert got.startswith("ValueError: discretize:") and "overflow" in got, got
