"""Strapdown mechanization in the tangential frame t (seed Eq. 1, 4, 8), discretized for increments.

Truth equations (MATH.md):
    Cdot_b_t = C_b_t [omega_ib_b x] - [omega_ie_t x] C_b_t                      (Eq. 1)
    vdot_tb_t = C_b_t f_ib_b + g_b_t(r) - 2 omega_ie_t x v_tb_t                 (Eq. 4)
    rdot_tb_t = v_tb_t                                                          (Eq. 8)

Discretization over an IMU interval (t_{k-1}, t_k] of length dt, with bias-corrected increments
dtheta_k = dtheta~_k - b_g dt and dv_k = dv~_k - b_a dt (Eq. 26-27), divided elementwise by
(1 + s_g) and (1 + s_a) when scale factors are estimated (increment form of
omega^ = (omega~ - b_g) / (1 + s_g), f^ = (f~ - b_a) / (1 + s_a)):
    phi_k  = dtheta_k + dtheta_{k-1} x dtheta_k / 12                       (two-sample coning)
    dv_b_k = dv_k + dtheta_k x dv_k / 2                                    (rotation of dv)
             + (dtheta_{k-1} x dv_k + dv_{k-1} x dtheta_k) / 12            (two-sample sculling)
    C_k    = exp(-[omega_ie_t x] dt) C_{k-1} exp([phi_k x])                (exact, Earth rate in t)
    dv_t_k = exp(-[omega_ie_t x] dt / 2) C_{k-1} dv_b_k                    (specific force in t)
    v_k    = v_{k-1} + dv_t_k + (g(r_mid) - 2 omega_ie_t x v_mid) dt
    r_k    = r_{k-1} + (v_{k-1} + v_k) dt / 2
Gravity is linearized about the chunk's first position, g(r) = g(r0) + Gamma (r - r0), Gamma the
exact gradient of the gravity model: over a chunk of a few seconds the neglected second-order term
is below 1e-9 m/s^2.

A chunk of samples is processed at once, never in a per-sample Python loop: by the compiled
kernel (_navkernels.mechanize, sample by sample in C, its implicit trapezoidal step solved by
three fixed-point passes per sample) where it is built, else with numpy: the body rotations
multiplied by a prefix (scan) product, and the linear, weakly coupled velocity/position
recursion solved by fixed-point passes over the whole chunk on its small Coriolis and
gravity-gradient terms (each pass gains a factor ~ 2 |omega_ie| T, i.e. 1e-3 for T = 10 s).
The two agree to rounding (tests/test_navkernels.py).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import compiled, frames

_KERNELS = compiled.load("_navkernels")     # None: the numpy implementation below

_FIXED_POINT_PASSES = 3
GRAVITY_RELINEARIZE_DISTANCE = 100.0   # m: beyond this from r_ref the quadratic term of the
                                       # gravity linearization would exceed ~1e-8 m/s^2


def _cross(a, b):
    """Row-wise a x b for (n, 3) arrays (or a (3,) vector against (n, 3)); np.cross is slow."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


@dataclass
class NavState:
    """The nominal (whole-value) navigation state at `time`.

    C_b_t: body-to-t rotation; v_tb_t (m/s), r_tb_t (m) in t; b_a (m/s^2), b_g (rad/s): the
    current bias estimates subtracted from the IMU (Eq. 26-27); s_a, s_g (dimensionless): the
    scale-factor estimates the bias-corrected readings are divided by (1 + s), zero without
    scale-factor states; aux: the nominal values of augmented states by block name
    (error_model.AugmentedState), empty without them.
    """
    time: float
    C_b_t: np.ndarray
    v_tb_t: np.ndarray
    r_tb_t: np.ndarray
    b_a: np.ndarray = field(default_factory=lambda: np.zeros(3))
    b_g: np.ndarray = field(default_factory=lambda: np.zeros(3))
    s_a: np.ndarray = field(default_factory=lambda: np.zeros(3))
    s_g: np.ndarray = field(default_factory=lambda: np.zeros(3))
    aux: dict = field(default_factory=dict)

    def copy(self) -> "NavState":
        return NavState(self.time, self.C_b_t.copy(), self.v_tb_t.copy(), self.r_tb_t.copy(),
                        self.b_a.copy(), self.b_g.copy(), self.s_a.copy(), self.s_g.copy(),
                        {k: v.copy() for k, v in self.aux.items()})

    def corrected(self, dx, layout=None) -> "NavState":
        """The closed-loop correction with an error estimate dx in the order of `layout`
        (error_model.StateLayout; None: [dpsi, dv, dr, db_a, db_g] (15) or [..., ds_a, ds_g] (21)):

        C_b_t <- exp([dpsi x]) C_b_t (Eq. 25, exact rotation so C stays orthonormal),
        v += dv, r += dr, b_a += db_a, b_g += db_g, s_a += ds_a, s_g += ds_g, aux[k] += dx[k]
        (errors are truth minus estimate).
        """
        dx = np.asarray(dx, dtype=float).ravel()
        scale_factors = dx.size >= 21 if layout is None else layout.scale_factors
        s_a, s_g = ((self.s_a + dx[15:18], self.s_g + dx[18:21]) if scale_factors
                    else (self.s_a.copy(), self.s_g.copy()))
        aux = {k: v.copy() for k, v in self.aux.items()}
        if layout is not None:
            for block in layout.augmented:
                aux[block.name] = aux.get(block.name, 0.0) + dx[layout[block.name]]
        return NavState(self.time, frames.rotation_matrix(dx[0:3]) @ self.C_b_t,
                        self.v_tb_t + dx[3:6], self.r_tb_t + dx[6:9],
                        self.b_a + dx[9:12], self.b_g + dx[12:15], s_a, s_g, aux)


@dataclass
class ChunkResult:
    """Per-sample outputs of a mechanized chunk (n samples) plus the previous-sample memory."""
    time: np.ndarray          # (n,) s
    C_b_t: np.ndarray         # (n, 3, 3) at the end of each interval
    v_tb_t: np.ndarray        # (n, 3)
    r_tb_t: np.ndarray        # (n, 3)
    dv_t: np.ndarray          # (n, 3) specific-force velocity increment in t, C f dt (m/s)
    omega_ib_b: np.ndarray    # (n, 3) corrected mean angular rate per interval (rad/s)
    f_ib_b: np.ndarray | None = None   # (n, 3) corrected mean specific force per interval (m/s^2)


def _rodrigues_many(phi):
    """exp([phi x]) for an (n, 3) array of rotation vectors: (n, 3, 3)."""
    angle2 = np.einsum("ij,ij->i", phi, phi)
    angle = np.sqrt(angle2)
    small = angle2 < 1e-12
    safe = np.where(small, 1.0, angle)
    a = np.where(small, 1.0 - angle2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - angle2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    K = np.zeros((phi.shape[0], 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -phi[:, 2], phi[:, 1], -phi[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = phi[:, 2], -phi[:, 1], phi[:, 0]
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)


def _prefix_products(M):
    """Inclusive prefix products P_k = M_0 M_1 ... M_k for an (n, 3, 3) stack (Hillis-Steele scan)."""
    P = M.copy()
    shift = 1
    n = P.shape[0]
    while shift < n:
        P[shift:] = P[:-shift] @ P[shift:]
        shift *= 2
    return P


def _earth_rotations(omega_ie_t, tau):
    """exp(-[omega_ie_t x] tau) for an array of durations tau (s): (n, 3, 3).

    The axis is fixed, so Rodrigues' formula is I - sin(w tau) K + 2 sin^2(w tau / 2) K^2 with
    K = [u x], u = omega / w (the half-angle form keeps 1 - cos exact for tiny angles)."""
    w = np.sqrt(omega_ie_t @ omega_ie_t)
    tau = np.asarray(tau, dtype=float)
    if w == 0.0:
        return np.broadcast_to(np.eye(3), tau.shape + (3, 3)).copy()
    K = frames.skew(omega_ie_t / w)
    theta = w * tau
    s = np.sin(theta)
    c = 2.0 * np.sin(0.5 * theta) ** 2
    return np.eye(3) - s[:, None, None] * K + c[:, None, None] * (K @ K)


class Strapdown:
    """Mechanizes chunks of IMU increments in the t frame of `frame` (a frames.TangentialFrame).

    Keeps the previous bias-corrected increments for the coning and sculling terms across chunks.
    """

    def __init__(self, frame: frames.TangentialFrame):
        self.frame = frame
        self.omega_ie_t = frame.omega_ie_t
        self._Omega_ie_t = frames.skew(self.omega_ie_t)
        self.prev_dtheta_b = None
        self.prev_dv_b = None
        self._gravity = None

    def reset_history(self):
        """Forget the previous increments (after a gap, coning/sculling must not span it)."""
        self.prev_dtheta_b = None
        self.prev_dv_b = None

    def mechanize(self, state: NavState, time, dtheta_b, dv_b, gravity=None) -> ChunkResult:
        """Propagate `state` through n IMU intervals ending at `time` (n,), increments (n, 3).

        `gravity` = (r_ref, g_ref, Gamma) linearization; by default the cached one, renewed
        when the state is more than GRAVITY_RELINEARIZE_DISTANCE from its r_ref.
        Returns the per-sample states; `state` itself is not modified. Runs the compiled
        kernel (a sample-by-sample loop of the same equations) when it is built, else numpy.
        """
        if gravity is None:
            gravity = self.gravity_near(state.r_tb_t)
        if _KERNELS is not None:
            return self._mechanize_compiled(state, time, dtheta_b, dv_b, gravity)
        return self._mechanize_numpy(state, time, dtheta_b, dv_b, gravity)

    def _mechanize_compiled(self, state, time, dtheta_b, dv_b, gravity) -> ChunkResult:
        """_navkernels.mechanize: per sample, the equations of the module docstring; the
        implicit trapezoidal velocity/position step is solved by the same fixed-point passes."""
        time = np.ascontiguousarray(time, dtype=float)
        n = len(time)
        packed = np.empty(28)
        packed[0] = state.time
        packed[1:10] = state.C_b_t.ravel()
        packed[10:13], packed[13:16] = state.v_tb_t, state.r_tb_t
        packed[16:19], packed[19:22] = state.b_a, state.b_g
        packed[22:25], packed[25:28] = state.s_a, state.s_g
        history = np.zeros(7)
        if self.prev_dtheta_b is not None:
            history[0] = 1.0
            history[1:4], history[4:7] = self.prev_dtheta_b, self.prev_dv_b
        r_ref, g_ref, Gamma = gravity
        grav = np.concatenate((self.omega_ie_t, r_ref, g_ref, np.ravel(Gamma)))
        C_b_t = np.empty((n, 3, 3))
        v, r, dv_t, omega, f = (np.empty((n, 3)) for _ in range(5))
        _KERNELS.mechanize(time, np.ascontiguousarray(dtheta_b, dtype=float),
                           np.ascontiguousarray(dv_b, dtype=float), packed, history, grav,
                           C_b_t, v, r, dv_t, omega, f)
        self.prev_dtheta_b, self.prev_dv_b = history[1:4], history[4:7]
        return ChunkResult(time=time, C_b_t=C_b_t, v_tb_t=v, r_tb_t=r, dv_t=dv_t,
                           omega_ib_b=omega, f_ib_b=f)

    def _mechanize_numpy(self, state, time, dtheta_b, dv_b, gravity) -> ChunkResult:
        """The chunk at once with numpy: prefix products of the body rotations, fixed-point
        passes over the whole chunk for velocity and position (module docstring)."""
        time = np.asarray(time, dtype=float)
        dt = np.diff(np.concatenate(([state.time], time)))
        dtheta = np.asarray(dtheta_b, dtype=float) - np.outer(dt, state.b_g)
        dv = np.asarray(dv_b, dtype=float) - np.outer(dt, state.b_a)
        if state.s_g.any():
            dtheta = dtheta / (1.0 + state.s_g)
        if state.s_a.any():
            dv = dv / (1.0 + state.s_a)

        prev_dtheta = np.empty_like(dtheta)
        prev_dv = np.empty_like(dv)
        if self.prev_dtheta_b is None:
            prev_dtheta[0], prev_dv[0] = dtheta[0], dv[0]     # no history: no coning/sculling
        else:
            prev_dtheta[0], prev_dv[0] = self.prev_dtheta_b, self.prev_dv_b
        prev_dtheta[1:], prev_dv[1:] = dtheta[:-1], dv[:-1]

        phi = dtheta + _cross(prev_dtheta, dtheta) / 12.0
        dv_body = (dv + 0.5 * _cross(dtheta, dv)
                   + (_cross(prev_dtheta, dv) + _cross(prev_dv, dtheta)) / 12.0)

        # Attitude: C_k = E(t_k - t_0) C_0 B_k with B_k the prefix product of body rotations.
        B = _prefix_products(_rodrigues_many(phi))
        elapsed = time - state.time
        E_end = _earth_rotations(self.omega_ie_t, elapsed)
        C_end = E_end @ (state.C_b_t @ B)
        C_start = np.empty_like(C_end)
        C_start[0] = state.C_b_t
        C_start[1:] = C_end[:-1]
        if dt.min() == dt.max():                         # a steady IMU rate: one rotation
            E_half = _earth_rotations(self.omega_ie_t, dt[:1] * 0.5)[0]
        else:
            E_half = _earth_rotations(self.omega_ie_t, 0.5 * dt)
        dv_t = np.einsum("nij,nj->ni", E_half @ C_start, dv_body)

        # Velocity and position: fixed-point iteration on the Coriolis and gravity-gradient terms.
        r_ref, g_ref, Gamma = gravity
        v0, r0 = state.v_tb_t, state.r_tb_t
        half_dt = 0.5 * dt[:, None]
        # accel = g_ref + Gamma (r_mid - r_ref) - 2 omega x v_mid, as row vectors
        A_r, A_v = Gamma.T, -2.0 * frames.skew(self.omega_ie_t).T
        g0 = g_ref - r_ref @ Gamma.T
        v = v0 + np.cumsum(dv_t + np.outer(dt, g_ref), axis=0)
        v_prev = np.empty_like(v)
        r_prev = np.empty_like(v)
        v_prev[0], r_prev[0] = v0, r0
        for _ in range(_FIXED_POINT_PASSES):
            v_prev[1:] = v[:-1]
            v_sum = v_prev + v
            r = r0 + np.cumsum(v_sum * half_dt, axis=0)
            r_prev[1:] = r[:-1]
            accel = g0 + (0.5 * (r_prev + r)) @ A_r + (0.5 * v_sum) @ A_v
            v = v0 + np.cumsum(dv_t + accel * dt[:, None], axis=0)
        v_prev[1:] = v[:-1]
        r = r0 + np.cumsum((v_prev + v) * half_dt, axis=0)

        self.prev_dtheta_b, self.prev_dv_b = dtheta[-1].copy(), dv[-1].copy()
        return ChunkResult(time=time, C_b_t=C_end, v_tb_t=v, r_tb_t=r, dv_t=dv_t,
                           omega_ib_b=dtheta / dt[:, None], f_ib_b=dv / dt[:, None])

    def gravity_near(self, r_tb_t):
        """The cached gravity linearization, renewed if r_tb_t is far from its reference."""
        cached = self._gravity
        if cached is None or np.sum((r_tb_t - cached[0]) ** 2) > GRAVITY_RELINEARIZE_DISTANCE ** 2:
            cached = self._gravity = self.gravity_linearization(r_tb_t)
        return cached

    def gravity_linearization(self, r_tb_t):
        """(r_ref, g_b_t(r_ref), Gamma(r_ref)) for the chunk's gravity model (m, m/s^2, 1/s^2)."""
        r_ref = np.array(r_tb_t, dtype=float)
        return r_ref, self.frame.gravity_t(r_ref), self.frame.gravity_gradient_t(r_ref)


def end_state(state: NavState, chunk: ChunkResult) -> NavState:
    """The NavState at the last sample of a chunk (biases, scale factors and the augmented
    states' nominal values unchanged and shared with `state`: no NavState array is ever
    modified in place, corrections make new ones)."""
    return NavState(float(chunk.time[-1]), frames.orthonormalize(chunk.C_b_t[-1]),
                    chunk.v_tb_t[-1], chunk.r_tb_t[-1], state.b_a, state.b_g, state.s_a,
                    state.s_g, state.aux)
