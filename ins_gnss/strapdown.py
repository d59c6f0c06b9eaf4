"""Strapdown mechanization in the tangential frame t (seed Eq. 1, 4, 8), discretized for increments.

Truth equations (docs/math.md, Eq. 11-13; the lecture's numbers beside them):
    Cdot_b_t = C_b_t [omega_ib_b x] - [omega_ie_t x] C_b_t                      (Eq. 1)
    vdot_tb_t = C_b_t f_ib_b + g_b_t(r) - 2 omega_ie_t x v_tb_t                 (Eq. 4)
    rdot_tb_t = v_tb_t                                                          (Eq. 8)

Discretization over an IMU interval (t_{k-1}, t_k] of length dt, with bias-corrected increments
dtheta_k = dtheta~_k - b_g dt and dv_k = dv~_k - b_a dt (Eq. 26-27), divided elementwise by
(1 + s_g) and (1 + s_a) when scale factors are estimated (increment form of
omega^ = (omega~ - b_g) / (1 + s_g), f^ = (f~ - b_a) / (1 + s_a)), or multiplied by
D = (I + diag(s) + M^)^-1 when misalignment M^ is estimated too (error_model.correction_matrix;
the kernel then gets D dtheta~, D b_g and s = 0, which is the same product):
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

A chunk of samples is processed sample by sample by kernels.mechanize (the compiled extension
where it is built, else the same algorithm in Python); the implicit trapezoidal velocity/position
step of each sample is solved by three fixed-point passes on its small Coriolis and
gravity-gradient terms (each pass gains a factor ~ |omega_ie| dt).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import error_model, frames, kernels


@dataclass
class NavState:
    """The nominal (whole-value) navigation state at `time`.

    C_b_t: body-to-t rotation; v_tb_t (m/s), r_tb_t (m) in t; b_a (m/s^2), b_g (rad/s): the
    current bias estimates subtracted from the IMU (Eq. 26-27); s_a, s_g (dimensionless): the
    scale-factor estimates the bias-corrected readings are divided by (1 + s), zero without
    scale-factor states; aux: the nominal values of augmented states by block name
    (error_model.AugmentedState), empty without them; m_a, m_g (6,, dimensionless ~ rad): the
    misalignment estimates (off-diagonal entries of M^, error_model.OFF_DIAGONAL order), zero
    unless misalignment states are estimated.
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
    m_a: np.ndarray = field(default_factory=lambda: np.zeros(6))
    m_g: np.ndarray = field(default_factory=lambda: np.zeros(6))

    def copy(self) -> "NavState":
        return NavState(self.time, self.C_b_t.copy(), self.v_tb_t.copy(), self.r_tb_t.copy(),
                        self.b_a.copy(), self.b_g.copy(), self.s_a.copy(), self.s_g.copy(),
                        {k: v.copy() for k, v in self.aux.items()}, self.m_a.copy(),
                        self.m_g.copy())

    def with_aux(self, aux) -> "NavState":
        """The same state with other augmented-state values (dataclasses.replace, at a fifth
        of its cost: it runs at every fix of the default model)."""
        return NavState(self.time, self.C_b_t, self.v_tb_t, self.r_tb_t, self.b_a, self.b_g,
                        self.s_a, self.s_g, aux, self.m_a, self.m_g)

    def corrected(self, dx, layout=None) -> "NavState":
        """The closed-loop correction with an error estimate dx in the order of `layout`
        (error_model.StateLayout; None: [dpsi, dv, dr, db_a, db_g] (15) or [..., ds_a, ds_g] (21)):

        C_b_t <- exp([dpsi x]) C_b_t (Eq. 25, exact rotation so C stays orthonormal),
        v += dv, r += dr, b_a += db_a, b_g += db_g, s_a += ds_a, s_g += ds_g, aux[k] += dx[k],
        and m_a += dm_a, m_g += dm_g when the layout estimates the misalignment (as consider
        states their nominal stays zero) (errors are truth minus estimate).
        """
        dx = np.asarray(dx, dtype=float).ravel()
        scale_factors = dx.size >= 21 if layout is None else layout.scale_factors
        # arrays that do not change are shared with self (no NavState array is modified in place)
        s_a, s_g = ((self.s_a + dx[15:18], self.s_g + dx[18:21]) if scale_factors
                    else (self.s_a, self.s_g))
        aux = dict(self.aux)
        m = {"m_a": self.m_a, "m_g": self.m_g}
        if layout is not None:
            for block in layout.augmented:
                aux[block.name] = aux.get(block.name, 0.0) + dx[layout[block.name]]
            if layout.estimate_misalignment:
                for block in layout.misalignment_blocks:
                    m[block] = m[block] + dx[layout[block]]
        # exp([dpsi x]) C_b_t (frames.rotation_matrix's Rodrigues, the product by scipy's BLAS
        # dgemm: ndarray.dot's bits with the pip wheels) and the four sums in one kernel call
        C, out = np.empty((3, 3)), np.empty(12)
        try:
            kernels.correction(dx, self.v_tb_t, self.r_tb_t, self.b_a, self.b_g, self.C_b_t, C,
                               out)
        except (BufferError, ValueError, TypeError, ImportError):   # the twin: not C-contiguous
            kernels.PYTHON["correction"](dx, self.v_tb_t, self.r_tb_t, self.b_a, self.b_g,
                                         self.C_b_t, C, out)
        return NavState(self.time, C, out[0:3], out[3:6], out[6:9], out[9:12],
                        s_a, s_g, aux, m["m_a"], m["m_g"])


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
    previous: tuple | None = None      # the last sample's corrected (dtheta_b (rad), dv_b (m/s)):
                                       # the next chunk's coning and sculling memory


class Strapdown:
    """Mechanizes chunks of IMU increments in the t frame of `frame` (a frames.TangentialFrame).

    Stateless but for the frame's constants: what carries from one chunk to the next (the
    previous sample's increments for the coning and sculling terms, the gravity linearization)
    goes in with each call and comes out in its ChunkResult; the Navigator keeps both in its
    engine state (engine_state.EngineState), so that a checkpoint copies them with the rest.
    """

    def __init__(self, frame: frames.TangentialFrame):
        self.frame = frame
        self.omega_ie_t = frame.omega_ie_t
        # the kernel's gravity buffer for the last linearization asked for (by identity: the
        # engine's gravity tuple, replaced whole at a relinearization), a cache of no effect
        self._gravity, self._gravity_packed = None, None

    def mechanize(self, state: NavState, time, dtheta_b, dv_b, gravity=None,
                  previous=None) -> ChunkResult:
        """Propagate `state` through n IMU intervals ending at `time` (n,), increments (n, 3).

        `gravity` = (r_ref, g_ref, Gamma) linearization (gravity_linearization); by default the
        one at the state's position. `previous`: the corrected increments (dtheta_b, dv_b) of
        the sample before the first (the last chunk's ChunkResult.previous), or None (the first
        sample has no coning or sculling term). Returns the per-sample states and the memory
        for the next chunk; `state` itself is not modified (kernels.mechanize: the equations of
        the module docstring, sample by sample).
        """
        if gravity is None:
            gravity = self.gravity_linearization(state.r_tb_t)
        time = np.ascontiguousarray(time, dtype=float)
        n = len(time)
        packed = np.concatenate(((state.time,), state.C_b_t.ravel(), state.v_tb_t,
                                 state.r_tb_t, state.b_a, state.b_g, state.s_a, state.s_g))
        if np.count_nonzero(state.m_a) or np.count_nonzero(state.m_g):   # (ndarray.any: 3x)
            # D (x - b dt) = D x - (D b) dt: corrected increments and biases, s = 0
            D_a = error_model.correction_matrix(state.s_a, state.m_a)
            D_g = error_model.correction_matrix(state.s_g, state.m_g)
            dtheta_b, dv_b = np.asarray(dtheta_b, float) @ D_g.T, np.asarray(dv_b, float) @ D_a.T
            packed[16:19], packed[19:22] = D_a @ state.b_a, D_g @ state.b_g
            packed[22:28] = 0.0
        history = (np.zeros(kernels.HISTORY_LEN) if previous is None else
                   np.concatenate(((1.0,), previous[0], previous[1])))
        if gravity is not self._gravity:
            r_ref, g_ref, Gamma = gravity
            self._gravity_packed = np.concatenate((self.omega_ie_t, r_ref, g_ref,
                                                   np.ravel(Gamma)))
            self._gravity = gravity
        grav = self._gravity_packed
        C_b_t = np.empty((n, 3, 3))
        v, r, dv_t, omega, f = np.empty((5, n, 3))     # (one allocation, five contiguous rows)
        kernels.mechanize(time, np.ascontiguousarray(dtheta_b, dtype=float),
                          np.ascontiguousarray(dv_b, dtype=float), packed, history, grav,
                          C_b_t, v, r, dv_t, omega, f)
        return ChunkResult(time=time, C_b_t=C_b_t, v_tb_t=v, r_tb_t=r, dv_t=dv_t,
                           omega_ib_b=omega, f_ib_b=f, previous=(history[1:4], history[4:7]))

    def gravity_linearization(self, r_tb_t):
        """(r_ref, g_b_t(r_ref), Gamma(r_ref)) for the chunk's gravity model (m, m/s^2, 1/s^2)."""
        r_ref = np.array(r_tb_t, dtype=float)
        return r_ref, self.frame.gravity_t(r_ref), self.frame.gravity_gradient_t(r_ref)


def end_state(state: NavState, chunk: ChunkResult) -> NavState:
    """The NavState at the last sample of a chunk (biases, scale factors and the augmented
    states' nominal values unchanged and shared with `state`: no NavState array is ever
    modified in place, corrections make new ones)."""
    # frames.orthonormalize by its compiled twin (the same bits), or itself where the kernel
    # does not take the array
    C_b_t = np.empty((3, 3))
    try:
        kernels.orthonormalize(chunk.C_b_t[-1], C_b_t)
    except (BufferError, ValueError, TypeError, ImportError):
        C_b_t = frames.orthonormalize(chunk.C_b_t[-1])
    return NavState(float(chunk.time[-1]), C_b_t, chunk.v_tb_t[-1], chunk.r_tb_t[-1],
                    state.b_a, state.b_g, state.s_a, state.s_g, state.aux, state.m_a,
                    state.m_g)
