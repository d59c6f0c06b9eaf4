"""The hot loops of the engine, one algorithm each: the compiled extension `_navkernels` where it
is built (setup.py), else the Python code below, which is the same algorithm statement for
statement (the test oracle of the extension: tests/unit/test_navkernels.py compares the two).

    mechanize(time, dtheta_b, dv_b, state, history, gravity, C_b_t, v_tb_t, r_tb_t, dv_t,
              omega_ib_b, f_ib_b)         one chunk of the strapdown, sample by sample
    discretize(m, n, p, F, G, q_diag, T, Phi_0, Q_0)
                                          Phi, Q_d of m covariance epochs, composed
    interval(n, F0, dv_t, C_dt, T, q_diag, Phi, Q)
                                          Phi, Q_d of one covariance interval from its sums
                                          (bias-only model, G Q G^T diagonal: every fix's)
    user_frames(n, stride, lat, lon, C_t_e, C_b_t, v_tb_t, P_compact, out)
                                          solution rows in local NED / Euler / sigmas
    gnss_innovation(kind, C_b_t, x_tb_t, meas, lever_b, omega_ib_b, omega_ie_t, dz, H)
                                          a GNSS position (kind 0) or velocity (1) fix's
                                          innovation and H (measurements/gnss.py)
    all_finite(a, b, ...)                 whether every value of the arrays is finite
    symmetrize(n, P)                      P <- (P + P^T) / 2 in place
    correction(dx, v, r, b_a, b_g, C_b_t, C_out, out)
                                          the closed-loop correction exp([dpsi x]) C_b_t and
                                          corrected v, r, b_a, b_g (NavState.corrected)
    learn_scale(s, dz, S, nis, accepted, time, informs_process_noise, expected, alpha)
                                          one measurement's lesson for the noise scales
                                          (adaptive.py, where its twin lives)
    orthonormalize(C, out)                the nearest rotation to a 3 x 3 C, one polar step
    gate_statistics(P, H, nis, dz_1, R_1, scale_1, S_1, ...)
                                          an epoch's S = H P H^T + R and NIS per measurement
                                          (the gate's statistic, update_step.py), through
                                          scipy's BLAS and LAPACK

The twins of the correction and the polar step call frames.rotation_matrix and
frames.orthonormalize, the package's one statement of each. Every argument is a C-contiguous
float64 buffer of the documented size (the extension checks
format, size and contiguity and raises ValueError otherwise); outputs are written in place.
The equations are in the docstrings of strapdown.py, error_model.py and solution.py.
"""
from __future__ import annotations

import math

import numpy as np

from . import compiled, frames
from .units import RAD_TO_DEG as _DEG

EXTENSION = compiled.load("_navkernels")     # None: the Python implementation below

STATE_LEN, HISTORY_LEN, GRAVITY_LEN = 28, 7, 18
FIXED_POINT_PASSES = 3
TAYLOR_STEP = 0.125            # s: longest step of the Taylor series (then doubled up to T)
TAYLOR_ORDER = 7               # terms of the series (error_model.discretize: why 7)
DECAY_STEP = 0.1               # the step is also kept below this over the fastest decay |F_ii|


# ---------------------------------------------------------------------------- 3-vectors, 3x3
def _matmul3(A, B):
    return [A[3 * i] * B[j] + A[3 * i + 1] * B[3 + j] + A[3 * i + 2] * B[6 + j]
            for i in range(3) for j in range(3)]


def _rodrigues(phi):
    """exp([phi x]) = I + a K + b K^2, a = sin(t)/t, b = 2 sin^2(t/2)/t^2 (row-major 9)."""
    x, y, z = phi
    t2 = x * x + y * y + z * z
    if t2 < 1e-12:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        t = math.sqrt(t2)
        s = math.sin(0.5 * t)
        a, b = math.sin(t) / t, 2.0 * s * s / t2
    return [1.0 + b * (x * x - t2), -a * z + b * x * y, a * y + b * x * z,
            a * z + b * x * y, 1.0 + b * (y * y - t2), -a * x + b * y * z,
            -a * y + b * x * z, a * x + b * y * z, 1.0 + b * (z * z - t2)]


def _earth_rotation(w, tau):
    """exp(-[w x] tau): I - sin(|w| tau) K + 2 sin^2(|w| tau / 2) K^2, K = [u x], u = w / |w|."""
    norm = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    E = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    if norm == 0.0:
        return E
    u = [w[0] / norm, w[1] / norm, w[2] / norm]
    s, h = math.sin(norm * tau), math.sin(0.5 * norm * tau)
    c = 2.0 * h * h
    K = [0.0, -u[2], u[1], u[2], 0.0, -u[0], -u[1], u[0], 0.0]
    K2 = _matmul3(K, K)
    return [E[i] + (-s * K[i] + c * K2[i]) for i in range(9)]


# ---------------------------------------------------------------------------- mechanize
def _mechanize_python(time, dtheta_b, dv_b, state, history, gravity, C_b_t, v_tb_t, r_tb_t,
                      dv_t, omega_ib_b, f_ib_b):
    """state: [t0, C_b_t (9), v (3), r (3), b_a (3), b_g (3), s_a (3), s_g (3)];
    history: [has_history, dtheta_prev (3), dv_prev (3)], read and updated;
    gravity: [omega_ie_t (3), r_ref (3), g_ref (3), Gamma (9)].

    Scalars rather than small arrays (numpy's per-call cost would dominate); the operations
    and their order are those of the C loop, so the results agree to the last bits."""
    n = len(time)
    if n < 1:
        raise ValueError("mechanize: no samples")
    st, grav = state.tolist(), gravity.tolist()
    ba0, ba1, ba2, bg0, bg1, bg2 = st[16:22]
    sa0, sa1, sa2, sg0, sg1, sg2 = st[22:28]
    w0, w1, w2, rr0, rr1, rr2, g0, g1, g2 = grav[0:9]
    G00, G01, G02, G10, G11, G12, G20, G21, G22 = grav[9:18]
    C = st[1:10]
    v0, v1, v2, r0, r1, r2 = st[10:16]
    t_prev = st[0]
    hist = history.tolist()
    has_history = hist[0] != 0.0
    p0, p1, p2, q0, q1, q2 = hist[1:7]                   # previous dtheta, dv
    times = time.tolist()
    th_in, dv_in = dtheta_b.reshape(-1).tolist(), dv_b.reshape(-1).tolist()
    C_out, state_out = [], []
    dt_cached = math.nan
    E = Eh = None
    for k in range(n):
        dt = times[k] - t_prev
        t_prev = times[k]
        if dt != dt_cached:                      # a steady IMU rate: computed once
            E, Eh, dt_cached = _earth_rotation(grav, dt), _earth_rotation(grav, 0.5 * dt), dt
        a0 = (th_in[3 * k] - dt * bg0) / (1.0 + sg0)              # Eq. 26-27
        a1 = (th_in[3 * k + 1] - dt * bg1) / (1.0 + sg1)
        a2 = (th_in[3 * k + 2] - dt * bg2) / (1.0 + sg2)
        d0 = (dv_in[3 * k] - dt * ba0) / (1.0 + sa0)
        d1 = (dv_in[3 * k + 1] - dt * ba1) / (1.0 + sa1)
        d2 = (dv_in[3 * k + 2] - dt * ba2) / (1.0 + sa2)
        if not has_history:                      # no previous sample: no coning or sculling
            p0, p1, p2, q0, q1, q2 = a0, a1, a2, d0, d1, d2
            has_history = True
        f0 = a0 + (p1 * a2 - p2 * a1) / 12.0                      # coning
        f1 = a1 + (p2 * a0 - p0 * a2) / 12.0
        f2 = a2 + (p0 * a1 - p1 * a0) / 12.0
        u0 = d0 + 0.5 * (a1 * d2 - a2 * d1) + ((p1 * d2 - p2 * d1) + (q1 * a2 - q2 * a1)) / 12.0
        u1 = d1 + 0.5 * (a2 * d0 - a0 * d2) + ((p2 * d0 - p0 * d2) + (q2 * a0 - q0 * a2)) / 12.0
        u2 = d2 + 0.5 * (a0 * d1 - a1 * d0) + ((p0 * d1 - p1 * d0) + (q0 * a1 - q1 * a0)) / 12.0
        EC = _matmul3(Eh, C)                     # attitude at the interval's start
        e0 = EC[0] * u0 + EC[1] * u1 + EC[2] * u2
        e1 = EC[3] * u0 + EC[4] * u1 + EC[5] * u2
        e2 = EC[6] * u0 + EC[7] * u1 + EC[8] * u2
        C = _matmul3(E, _matmul3(C, _rodrigues((f0, f1, f2))))
        n0, n1, n2 = v0 + e0 + g0 * dt, v1 + e1 + g1 * dt, v2 + e2 + g2 * dt
        m0, m1, m2 = r0 + (v0 + n0) * 0.5 * dt, r1 + (v1 + n1) * 0.5 * dt, r2 + (v2 + n2) * 0.5 * dt
        for _ in range(FIXED_POINT_PASSES):      # trapezoidal step, fixed point
            x0, x1, x2 = 0.5 * (r0 + m0) - rr0, 0.5 * (r1 + m1) - rr1, 0.5 * (r2 + m2) - rr2
            s0, s1, s2 = v0 + n0, v1 + n1, v2 + n2
            h0 = G00 * x0 + G01 * x1 + G02 * x2
            h1 = G10 * x0 + G11 * x1 + G12 * x2
            h2 = G20 * x0 + G21 * x1 + G22 * x2
            c0, c1, c2 = w1 * s2 - w2 * s1, w2 * s0 - w0 * s2, w0 * s1 - w1 * s0
            n0 = v0 + e0 + (g0 + h0 - c0) * dt
            n1 = v1 + e1 + (g1 + h1 - c1) * dt
            n2 = v2 + e2 + (g2 + h2 - c2) * dt
            m0, m1, m2 = (r0 + (v0 + n0) * 0.5 * dt, r1 + (v1 + n1) * 0.5 * dt,
                          r2 + (v2 + n2) * 0.5 * dt)
        v0, v1, v2, r0, r1, r2 = n0, n1, n2, m0, m1, m2
        C_out.append(C)
        state_out.append((v0, v1, v2, r0, r1, r2, e0, e1, e2, a0 / dt, a1 / dt, a2 / dt,
                          d0 / dt, d1 / dt, d2 / dt))
        p0, p1, p2, q0, q1, q2 = a0, a1, a2, d0, d1, d2
    C_b_t.reshape(n, 9)[:] = C_out
    rows = np.array(state_out)
    for out, lo in ((v_tb_t, 0), (r_tb_t, 3), (dv_t, 6), (omega_ib_b, 9), (f_ib_b, 12)):
        out.reshape(n, 3)[:] = rows[:, lo:lo + 3]
    history[:] = (1.0, p0, p1, p2, q0, q1, q2)


# ---------------------------------------------------------------------------- discretize
def _discretize_python(m, n, p, F, G, q_diag, T, Phi_0, Q_0):
    """Per epoch k: the Taylor series of order TAYLOR_ORDER of Phi and Q_d at h = T / 2^d (d
    doublings to reach T from h <= TAYLOR_STEP, and h |F_ii| <= DECAY_STEP),
    Phi = sum_j (F h)^j / j!, Q_d = sum_j S_j with S_1 = G Q G^T h and
    S_(j+1) = (F h S_j + (F h S_j)^T) / (j + 1); Phi(2h) = Phi(h)^2,
    Q_d(2h) = Phi Q_d Phi^T + Q_d, Q_d symmetrized; composed Phi_0k = Phi_k Phi_0(k-1),
    Q_0k = Phi_k Q_0(k-1) Phi_k^T + Q_k."""
    F, G = F.reshape(m, n, n), G.reshape(m, n, p)
    Phi_0, Q_0 = Phi_0.reshape(m, n, n), Q_0.reshape(m, n, n)
    eye = np.eye(n)
    for k in range(m):
        Tk = float(T[k])
        step = TAYLOR_STEP
        for decay in np.abs(np.diag(F[k])).tolist():
            if decay * step > DECAY_STEP:
                step = DECAY_STEP / decay
        doublings = math.ceil(math.log2(Tk / step)) if Tk > step else 0
        h = Tk / 2.0 ** doublings
        Fh = F[k] * h
        Phi, term = eye + Fh, Fh
        for j in range(2, TAYLOR_ORDER + 1):
            term = (Fh @ term) / j
            Phi = Phi + term
        S = ((G[k] * q_diag) @ G[k].T) * h
        Qd = S
        for j in range(1, TAYLOR_ORDER):
            B = Fh @ S
            S = (B + B.T) / (j + 1)
            Qd = Qd + S
        for _ in range(doublings):
            Qd = Phi @ Qd @ Phi.T + Qd
            Phi = Phi @ Phi
        Qd = 0.5 * (Qd + Qd.T)
        if k == 0:
            Phi_0[0], Q_0[0] = Phi, Qd
        else:
            Phi_0[k] = Phi @ Phi_0[k - 1]
            Q_0[k] = Phi @ Q_0[k - 1] @ Phi.T + Qd


# ---------------------------------------------------------------------------- user frames
def _user_frames_python(n, stride, lat, lon, C_t_e, C_b_t, v_tb_t, P_compact, out):
    """Per row: C_t^n = C_e^n(lat, lon) C_t^e; v_n = C_t^n v; roll, pitch, yaw (deg, yaw in
    [0, 360)) of C_t^n C_b_t; pos/vel sigma sqrt(diag(C P C^T)); Euler sigma (deg)
    sqrt(diag(E^-1 C P_psi C^T E^-T)), |cos pitch| kept >= 1e-6. out rows: v_n (3), roll,
    pitch, yaw, pos_std (3), vel_std (3), att_std (3)."""
    out = out.reshape(n, 15)
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    z = np.zeros(n)
    C_e_n = np.stack([np.stack([-sl * co, -sl * so, cl], -1), np.stack([-so, co, z], -1),
                      np.stack([-cl * co, -cl * so, -sl], -1)], -2)
    C = C_e_n @ C_t_e.reshape(3, 3)                               # C_t^n per row
    out[:, 0:3] = np.einsum("nij,nj->ni", C, v_tb_t.reshape(n, 3))
    Cbn = C @ C_b_t.reshape(n, 3, 3)
    roll = np.arctan2(Cbn[:, 2, 1], Cbn[:, 2, 2])
    pitch = -np.arcsin(np.clip(Cbn[:, 2, 0], -1.0, 1.0))
    yaw = np.arctan2(Cbn[:, 1, 0], Cbn[:, 0, 0])
    yaw_deg = np.fmod(yaw * _DEG, 360.0)
    yaw_deg = np.where(yaw_deg < 0.0, yaw_deg + 360.0, yaw_deg)
    out[:, 3], out[:, 4] = roll * _DEG, pitch * _DEG
    out[:, 5] = np.where(yaw_deg >= 360.0, 0.0, yaw_deg)
    P = P_compact.reshape(n, stride)

    def diag_congruence(A, X):                                   # diag(A X A^T)
        return ((A @ X) * A).sum(axis=-1)

    out[:, 6:9] = np.sqrt(diag_congruence(C, P[:, 18:27].reshape(n, 3, 3)))
    out[:, 9:12] = np.sqrt(diag_congruence(C, P[:, 9:18].reshape(n, 3, 3)))
    Pn = C @ P[:, 0:9].reshape(n, 3, 3) @ np.swapaxes(C, 1, 2)
    cp, sp, cy, sy = np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    cp = np.where(np.abs(cp) < 1e-6, 1e-6, cp)
    Ei = np.stack([np.stack([cy / cp, sy / cp, z], -1), np.stack([-sy, cy, z], -1),
                   np.stack([sp * cy / cp, sp * sy / cp, np.ones(n)], -1)], -2)
    d = diag_congruence(Ei, Pn)
    out[:, 12:15] = np.sqrt(np.maximum(d, 0.0)) * _DEG


# ---------------------------------------------------------------------------- GNSS innovations
def _gnss_innovation_python(kind, C_b_t, x_tb_t, meas, lever_b, omega_ib_b, omega_ie_t, dz, H):
    """The innovation dz (3,) and H (3, ncols), H zeroed first, of a GNSS fix (measurements/
    gnss.py, Eq. 38-42). kind 0, position (x = r_tb_t, ncols >= 9): a = C l_b,
    dz = meas - (r + a), H_psi = -[a x], H_r = I. kind 1, velocity (x = v_tb_t, ncols >= 15):
    omega_tb_b = omega_ib_b - C^T omega_ie_t, a = C (omega_tb_b x l_b), b = C l_b,
    dz = meas - (v + a), H_psi = -[a x] + omega_ie_t b^T - (b . omega_ie_t) I, H_v = I,
    H_bg = C [l_b x] (the bias-only model's). Python floats: 3-vector algebra in them is
    several times cheaper than numpy calls on (3,) arrays."""
    if kind not in (0, 1):
        raise ValueError("gnss_innovation: kind must be 0 (position) or 1 (velocity)")
    H = H.reshape(3, -1)
    if H.shape[1] < (9 if kind == 0 else 15):
        raise ValueError(f"gnss_innovation: H must be (3, >= {9 if kind == 0 else 15})")
    C = np.asarray(C_b_t, float).reshape(3, 3).tolist()
    x, m = np.asarray(x_tb_t, float).tolist(), np.asarray(meas, float).tolist()
    l = np.asarray(lever_b, float).tolist()
    H[:] = 0.0
    if kind == 0:
        a = _matvec3(C, l)
        dz[:] = (m[0] - (x[0] + a[0]), m[1] - (x[1] + a[1]), m[2] - (x[2] + a[2]))
        H[:, :9] = ((0.0, a[2], -a[1], 0.0, 0.0, 0.0, 1.0, 0.0, 0.0),     # [-[a x], 0, I]
                    (-a[2], 0.0, a[0], 0.0, 0.0, 0.0, 0.0, 1.0, 0.0),
                    (a[1], -a[0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0))
        return
    w, wie = np.asarray(omega_ib_b, float).tolist(), np.asarray(omega_ie_t, float).tolist()
    Ct_wie = [C[0][i] * wie[0] + C[1][i] * wie[1] + C[2][i] * wie[2] for i in range(3)]
    o = [w[0] - Ct_wie[0], w[1] - Ct_wie[1], w[2] - Ct_wie[2]]
    a = _matvec3(C, [o[1] * l[2] - o[2] * l[1], o[2] * l[0] - o[0] * l[2],
                     o[0] * l[1] - o[1] * l[0]])           # C (omega_tb_b x l_b)
    dz[:] = (m[0] - (x[0] + a[0]), m[1] - (x[1] + a[1]), m[2] - (x[2] + a[2]))
    b = _matvec3(C, l)
    bw = b[0] * wie[0] + b[1] * wie[1] + b[2] * wie[2]
    # -[a x] + [b x][omega_ie_t x], and [b x][w x] = w b^T - (b . w) I
    H_psi = [[wie[i] * b[j] - (bw if i == j else 0.0) for j in range(3)] for i in range(3)]
    H_psi[0][1] += a[2]
    H_psi[0][2] -= a[1]
    H_psi[1][0] -= a[2]
    H_psi[1][2] += a[0]
    H_psi[2][0] += a[1]
    H_psi[2][1] -= a[0]
    H[:, 0:3] = H_psi
    H[:, 3:6] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    H[:, 12:15] = [[C[i][1] * l[2] - C[i][2] * l[1], C[i][2] * l[0] - C[i][0] * l[2],
                    C[i][0] * l[1] - C[i][1] * l[0]] for i in range(3)]     # C [l_b x]


def _matvec3(C, x):
    """C x for C (3 x 3) and x (3,) given as float lists."""
    return [C[0][0] * x[0] + C[0][1] * x[1] + C[0][2] * x[2],
            C[1][0] * x[0] + C[1][1] * x[1] + C[1][2] * x[2],
            C[2][0] * x[0] + C[2][1] * x[1] + C[2][2] * x[2]]


# ---------------------------------------------------------------------------- the update's epilogue
def _all_finite_python(*arrays):
    """Whether every value of every array is finite (np.isfinite: silent on inf and NaN)."""
    for a in arrays:
        if not np.isfinite(a).all():
            return False
    return True


def _symmetrize_python(n, P):
    """P <- (P + P^T) / 2 in place, P (n, n) C-contiguous."""
    P = P.reshape(n, n)
    P += P.T.copy()
    P *= 0.5


def _correction_python(dx, v, r, b_a, b_g, C_b_t, C_out, out):
    """The closed-loop correction's rotation and sums (strapdown.NavState.corrected):
    C_out (3, 3) = exp([dpsi x]) C_b_t, dpsi = dx[0:3], by frames.rotation_matrix and
    ndarray.dot, out (12,) = (v + dx[3:6], r + dx[6:9], b_a + dx[9:12], b_g + dx[12:15])."""
    dx = np.asarray(dx, float).reshape(-1)
    if dx.size < 15:
        raise ValueError("correction: dx must have at least 15 values")
    C_out.reshape(3, 3)[:] = frames.rotation_matrix(dx[0:3]).dot(
        np.asarray(C_b_t, float).reshape(3, 3))
    out = out.reshape(12)
    for k, base in enumerate((v, r, b_a, b_g)):
        out[3 * k:3 * k + 3] = np.asarray(base, float).reshape(3) + dx[3 + 3 * k:6 + 3 * k]


def _gate_statistics_python(P, H, nis, *parts):
    """The innovation gate's statistics of one epoch's measurements, stacked in H (m, n):
    HPH^T = H P H^T; per measurement j, parts[4j:4j+4] = (dz_j (d,), R_j (d, d), scale_j,
    S_j (d, d) written): S_j = HPH^T[j, j] + R_j, nis[2j] = dz_j^T S_j^-1 dz_j (LAPACK dgesv,
    what np.linalg.solve calls); with scale_j != 1 then S_j <- S_j + (scale_j - 1) R_j and
    nis[2j + 1] the same form with it (else nis[2j]). A dz_j with a value that is not finite
    gives NaN for both, S_j unscaled. Returns 0, or j + 1 when S_j is singular."""
    from scipy.linalg.lapack import dgesv      # (scipy: imported by filterpy already)
    if not parts or len(parts) % 4:
        raise TypeError("gate_statistics(P, H, nis, dz_1, R_1, scale_1, S_1, ...): one "
                        "(dz, R, scale, S) per measurement")
    HPHt = H.dot(P).dot(H.T)
    row = 0
    for j in range(len(parts) // 4):
        dz, R, scale, S = parts[4 * j:4 * j + 4]
        d = dz.size
        S[...] = HPHt[row:row + d, row:row + d] + R
        row += d
        if not all(map(math.isfinite, dz.tolist())):
            nis[2 * j] = nis[2 * j + 1] = math.nan
            continue
        x, info = dgesv(S, dz)[2:]
        if info > 0:
            return j + 1
        nis[2 * j] = float(dz.dot(x))
        if scale == 1.0:
            nis[2 * j + 1] = nis[2 * j]
            continue
        S[...] = S + (scale - 1.0) * R
        x, info = dgesv(S, dz)[2:]
        if info > 0:
            return j + 1
        nis[2 * j + 1] = float(dz.dot(x))
    return 0


def _orthonormalize_python(C, out):
    """out = frames.orthonormalize(C): the nearest rotation to a 3 x 3 C by one polar step."""
    out.reshape(3, 3)[:] = frames.orthonormalize(np.asarray(C, float).reshape(3, 3))


# The Python twin of `interval` writes F with error_model.system_matrices, so it lives above
# this module, in interval_model.py, which registers it here when it is imported (as
# PYTHON["interval"], and as `interval` itself without the extension): this module imports
# nothing of the model.
PYTHON = {"mechanize": _mechanize_python, "discretize": _discretize_python,
          "user_frames": _user_frames_python, "gnss_innovation": _gnss_innovation_python,
          "all_finite": _all_finite_python, "symmetrize": _symmetrize_python,
          "correction": _correction_python, "gate_statistics": _gate_statistics_python,
          "orthonormalize": _orthonormalize_python}
mechanize = EXTENSION.mechanize if EXTENSION is not None else _mechanize_python
discretize = EXTENSION.discretize if EXTENSION is not None else _discretize_python
interval = EXTENSION.interval if EXTENSION is not None else None    # interval_model sets it
user_frames = EXTENSION.user_frames if EXTENSION is not None else _user_frames_python
# (an extension built before this kernel existed has no gnss_innovation: the twin then)
gnss_innovation = getattr(EXTENSION, "gnss_innovation", _gnss_innovation_python)
all_finite = getattr(EXTENSION, "all_finite", _all_finite_python)
symmetrize = getattr(EXTENSION, "symmetrize", _symmetrize_python)
correction = getattr(EXTENSION, "correction", _correction_python)
gate_statistics = getattr(EXTENSION, "gate_statistics", _gate_statistics_python)
orthonormalize = getattr(EXTENSION, "orthonormalize", _orthonormalize_python)
if EXTENSION is not None and hasattr(EXTENSION, "learn_scale"):
    learn_scale = EXTENSION.learn_scale     # (its twin lives in adaptive.py, which registers it)
