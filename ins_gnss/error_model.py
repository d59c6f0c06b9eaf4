"""The error-state model: the state layout (one index map), F and G (seed Eq. 10 with bias
states, optional scale-factor states and measurement-only augmented states), Phi and Q_d.

State x = [delta_psi_tb_t, delta_v_tb_t, delta_r_tb_t, delta_b_a, delta_b_g], truth minus
estimate (docs/math.md, Eq. 1-2), optionally followed by [delta_s_a, delta_s_g] (scale factors) and by the
augmented blocks of measurements (StateLayout). Continuous-time dynamics, x_dot = F x + G w,
w = [w_a, w_g, w_ba, w_bg(, w_sa, w_sg)(, w_aug...)]:

    delta_psi_dot = -Omega_ie_t delta_psi                                   - C delta_b_g - C w_g
    delta_v_dot   = -[C f x] delta_psi - 2 Omega_ie_t delta_v + Gamma delta_r - C delta_b_a - C w_a
    delta_r_dot   = delta_v
    delta_b_a_dot = w_ba,      delta_b_g_dot = w_bg          (bias model: see below)

C = C^_b_t, f = f^_ib_b (bias corrected, so C f = f^_ib_t), Gamma = d g_b_t / d r_tb_t. The seed's
Eq. 7 gives Gamma's radial part 2 g0 / r_eS r r^T / |r|^2; we use the exact gradient of the gravity
model (frames.TangentialFrame.gravity_gradient_t), which adds the horizontal -g/r terms (Schuler).

Bias model. The sensor's bias is a random constant (turn-on, 1-sigma `*_bias_std`) plus a
first-order Gauss-Markov in-run part (1-sigma `*_bias_instability`, correlation time tau =
`bias_corr_time`). The filter carries one state per axis for the sum, as a random walk:
P0 = sigma_on^2 + sigma_gm^2 (the sum's variance at the start) and driving PSD q = 2 sigma_gm^2 / tau,
F = 0. Why this form: the sum is not a first-order Markov process, so one state per axis cannot
model it exactly (that takes a second state per axis, 6 more states); a Gauss-Markov state with
sigma_gm (what this model had before) forgets the turn-on part: without measurements its sigma
decays from sigma_on to sigma_gm (3 mg -> 0.25 mg in 3000 s), which is false. The random walk
keeps the turn-on part (its variance never decreases without measurements) and its increments
have variance 2 sigma_gm^2 dt / tau, exactly the Gauss-Markov part's for dt << tau and an upper
bound of the true 2 sigma_gm^2 (1 - exp(-dt / tau)) beyond: conservative, never optimistic.

Scale factors (optional, diagonal, dimensionless; docs/math.md, Eq. 7-10). Sensor model
f~ = (I + diag(s_a)) f + b_a + w_a, omega~ = (I + diag(s_g)) omega + b_g + w_g; the strapdown
corrects f^ = (f~ - b^_a) / (1 + s^_a) elementwise (same for the gyro). With delta s = s - s^,
to first order f - f^ = -D_a (delta_b_a + w_a) - D_a diag(f^) delta_s_a, D_a = diag(1 / (1 + s^_a)),
so the scale-factor layout's F gets, exactly for the estimate's s^ (tests/unit/test_error_model.py):

    delta_psi_dot += -C D_g diag(omega^) delta_s_g      (and -C D_g delta_b_g, -C D_g w_g)
    delta_v_dot   += -C D_a diag(f^) delta_s_a          (and -C D_a delta_b_a, -C D_a w_a)
    delta_s_dot    = 0                                  (a random constant: prior sigma
                                                         `*_scale_factor_std`, no driving noise)

A scale factor is a calibration constant: its in-run change is far below its turn-on spread, and
a Gauss-Markov model (what these states had before) re-inflated its variance by 2 sigma^2 dt / tau
after the motion had observed it, making the filter conservative by the end of a drive (Monte-
Carlo NEES of the 21 states below its chi-square bound from 3 minutes on).

f^, omega^ are the corrected body-frame specific force and angular rate (mean over the
covariance interval). With s^ = 0 (and 15 states) this is the bias-only model above.

Misalignment (optional; the off-diagonal entries of M in seed Eq. 15-16, dimensionless ~ rad).
Sensor model f~ = (I + diag(s_a) + M_a) f + b_a + w_a (same for the gyro), M_a with zero diagonal
and off-diagonal entries m_a = (M_xy, M_xz, M_yx, M_yz, M_zx, M_zy) (OFF_DIAGONAL order). To
first order f = (I + S + M)^-1 (f~ - b) = D (f~ - b) - D M D (f~ - b), so with f^ = D (f~ - b^):

    delta_v_dot   += -C D_a J(f^) m_a          J(u) = d(M u)/dm (3 x 6): row i holds u_j at the
    delta_psi_dot += -C D_g J(omega^) m_g      column of M_ij (misalignment_jacobian)
    m_dot = 0                                  (random constants, prior 1-sigma `*_misalignment_std`)

These 12 states are estimated and fed back by default: the nominal M^ (NavState.m_a, m_g) joins
s^ and b^ in the strapdown's correction f^ = D_a (f~ - b^_a), D_a = (I + diag(s^_a) + M^_a)^-1
(the same for the gyro; correction_matrix), and D replaces diag(1 / (1 + s^)) everywhere above.
`[imu] estimate_misalignment = false` makes them Schmidt-consider states instead
(StateLayout.consider: carried in P with their cross-covariances, never estimated, M^ stays
zero; filter.ClosedLoopFilter zeroes their gain rows and updates P with the Joseph form, the
exact covariance of that filter). Why estimated by default: a consider filter keeps each
state's own estimate unbiased, so b^_a and psi^ never absorb the part of M f that is constant
while the vehicle drives level (M_a g, and the tilt a turn leaves through M_g), and that part
then drifts the solution in an outage. Measured on twelve seeded 20-minute MEMS cars (1000 ppm,
1 mrad, a 60 s outage; scripts/misalignment_outage.py): largest outage error 11.7 m (mean)
estimated, 15.6 m with consider states (worse on 11 of 12 seeds), 12.5 m with M left out.

Augmented states (AugmentedState): blocks that only measurements see (a GNSS error, a
barometer bias, ...), each first-order Gauss-Markov, delta_a_dot = -delta_a / tau + w_a with
stationary 1-sigma sigma (prior sigma too), or a random constant (tau = inf). Their nominal
values live in NavState.aux and decay as exp(-dt / tau) between updates, as the mean of a
Gauss-Markov process does, so the error state stays zero-mean.
Gyro noise and vibration (optional, `[imu] gyro_arw_per_vibration` = K): the gyro white noise
w_g of a covariance interval has PSD q_g + K^2 v^2, v^2 the mean of |omega_k - omega_(k-1)|^2 / 2
over the interval's samples (the vibration the gyro reads; Navigator._vibration). Only Q moves;
F and the states are the same.
What the model still omits: g-sensitivity, non-linearity, a bias that follows the vibration.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import kernels
from .config import ImuConfig
from .frames import skew

PSI, VEL, POS, BA, BG = (slice(3 * i, 3 * i + 3) for i in range(5))
SA, SG = slice(15, 18), slice(18, 21)
N_STATES = 15                 # bias-only model (the default)
N_STATES_SF = 21              # with accelerometer and gyro scale factors
# noise vector w = [w_a, w_g, w_ba, w_bg(, w_sa, w_sg)]
W_A, W_G, W_BA, W_BG, W_SA, W_SG = (slice(3 * i, 3 * i + 3) for i in range(6))
N_NOISES = 12
CORE_BLOCKS = (("psi", 3), ("v", 3), ("r", 3), ("b_a", 3), ("b_g", 3))
SCALE_FACTOR_BLOCKS = (("s_a", 3), ("s_g", 3))
MISALIGNMENT_BLOCKS = (("m_a", 6), ("m_g", 6))
OFF_DIAGONAL = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))   # (row, column) of M per state
STATE_NAMES = tuple(f"{group}_{axis}" for group in ("psi", "v", "r", "b_a", "b_g", "s_a", "s_g")
                    for axis in ("x", "y", "z"))
_I3 = np.eye(3)


@dataclass(frozen=True)
class AugmentedState:
    """A measurement-only error-state block: `size` components, each first-order Gauss-Markov
    with correlation time `tau` (s; math.inf makes it a random constant) and 1-sigma `sigma`
    (its prior and stationary value, in the measurement's units; a number or one per component).
    Its nominal value starts at zero (NavState.aux[name])."""
    name: str
    size: int
    sigma: float | tuple = 1.0
    tau: float = math.inf

    def __post_init__(self):
        if not self.name.isidentifier() or self.name in dict(CORE_BLOCKS + SCALE_FACTOR_BLOCKS
                                                              + MISALIGNMENT_BLOCKS):
            raise ValueError(f"AugmentedState: name {self.name!r} must be a new identifier")
        if int(self.size) != self.size or self.size < 1:
            raise ValueError(f"AugmentedState {self.name}: size must be an integer >= 1")
        sigma = np.broadcast_to(np.asarray(self.sigma, float), (self.size,))
        if not np.all(np.isfinite(sigma)) or np.any(sigma <= 0):
            raise ValueError(f"AugmentedState {self.name}: sigma must be finite and > 0")
        if not self.tau > 0:
            raise ValueError(f"AugmentedState {self.name}: tau must be > 0 s (or inf)")
        object.__setattr__(self, "sigma", tuple(float(v) for v in sigma))

    @property
    def decay_rate(self):
        """1 / tau (1/s), 0 for a random constant."""
        return 0.0 if math.isinf(self.tau) else 1.0 / self.tau

    @property
    def psd(self):
        """Driving PSDs 2 sigma^2 / tau per component (0 for a random constant)."""
        return np.array(self.sigma) ** 2 * 2.0 * self.decay_rate


class StateLayout:
    """The one index map of the error state: the core [psi, v, r, b_a, b_g] (15), then the
    scale factors [s_a, s_g] when `scale_factors`, then the misalignment blocks m_a, m_g (6 each:
    estimated, or Schmidt-consider states when `estimate_misalignment` is false) whose prior
    1-sigma in `misalignment` = (accel, gyro) (rad) is > 0, then each AugmentedState in order.

    layout["r"] is a slice, "name" in layout tests presence, layout.n is the state count,
    layout.misalignment_blocks the names of the misalignment blocks it has ("m_a", "m_g"),
    layout.consider the indices of the consider states (never estimated).
    """

    def __init__(self, scale_factors=False, augmented=(), misalignment=(0.0, 0.0),
                 estimate_misalignment=True):
        self.scale_factors = bool(scale_factors)
        self.estimate_misalignment = bool(estimate_misalignment)
        self.augmented = tuple(augmented)
        self.misalignment_std = dict(zip(("m_a", "m_g"), (float(v) for v in misalignment)))
        blocks = CORE_BLOCKS + (SCALE_FACTOR_BLOCKS if scale_factors else ())
        blocks += tuple(b for b in MISALIGNMENT_BLOCKS if self.misalignment_std[b[0]] > 0)
        n_sensor = sum(size for _, size in blocks)
        blocks += tuple((a.name, a.size) for a in self.augmented)
        self.slices = {}
        start = 0
        for name, size in blocks:
            if name in self.slices:
                raise ValueError(f"StateLayout: two blocks named {name!r}")
            self.slices[name] = slice(start, start + size)
            start += size
        self.n = start
        self.n_sensor = n_sensor             # states F couples to the motion (core, s, m)
        self.misalignment_blocks = tuple(b for b, _ in MISALIGNMENT_BLOCKS if b in self.slices)
        self.consider = np.concatenate(
            [np.arange(self.slices[b].start, self.slices[b].stop)
             for b in self.misalignment_blocks if not self.estimate_misalignment]
            + [np.zeros(0, int)]).astype(int)

    def __getitem__(self, name) -> slice:
        return self.slices[name]

    def __contains__(self, name) -> bool:
        return name in self.slices

    def __repr__(self):
        return f"StateLayout({', '.join(f'{k}[{v.start}:{v.stop}]' for k, v in self.slices.items())})"

    @property
    def motion_coupled(self):
        """Whether F needs the body-frame specific force and rate (scale-factor or misalignment
        states)."""
        return self.n_sensor > N_STATES

    @property
    def n_noises(self):
        return N_NOISES + (6 if self.scale_factors else 0) + sum(a.size for a in self.augmented)

    def initial_covariance_augmented(self, P0):
        """Set the misalignment and augmented blocks' prior variances sigma^2 in P0 (n x n) in
        place."""
        for name, sigma in self.misalignment_std.items():
            if name in self.slices:
                sl = self.slices[name]
                P0[sl, sl] = np.eye(6) * sigma ** 2
        for a in self.augmented:
            sl = self.slices[a.name]
            P0[sl, sl] = np.diag(np.array(a.sigma) ** 2)
        return P0


def layout_for(noise: ImuConfig, augmented=()) -> StateLayout:
    """The layout a configuration asks for: scale-factor states when either prior is nonzero,
    a misalignment block per sensor whose prior is nonzero (estimated unless
    noise.estimate_misalignment is false)."""
    return StateLayout(n_states_for(noise) == N_STATES_SF, augmented,
                       (noise.accel_misalignment_std, noise.gyro_misalignment_std),
                       getattr(noise, "estimate_misalignment", True))


def n_states_for(noise: ImuConfig):
    """21 when either scale-factor prior is nonzero, else 15."""
    return N_STATES_SF if (noise.accel_scale_factor_std > 0 or noise.gyro_scale_factor_std > 0) \
        else N_STATES


def n_noises(n_states):
    return N_NOISES + (n_states - N_STATES)


def noise_psd(noise: ImuConfig, n_states=N_STATES):
    """Diagonal of Q (12,): [accel white, gyro white, accel-bias drive, gyro-bias drive] PSDs;
    (18,) with the scale factors' (zero: random constants) appended."""
    q = [noise.accel_psd, noise.gyro_psd, noise.accel_bias_psd, noise.gyro_bias_psd]
    if n_states == N_STATES_SF:
        q += [0.0, 0.0]
    return np.repeat(q, 3)


def noise_psd_for(layout: StateLayout, noise: ImuConfig):
    """Diagonal of Q for a layout: noise_psd, then each augmented block's drives (the
    misalignment states, random constants, have no driving noise)."""
    parts = ([noise_psd(noise, N_STATES_SF if layout.scale_factors else N_STATES)]
             + [a.psd for a in layout.augmented])
    return np.concatenate(parts)


def constant_part(layout: StateLayout, omega_ie_t, Gamma):
    """The part of F (n x n) that does not depend on the motion: Earth rate, gravity gradient
    Gamma (1/s^2), r_dot = v, the augmented blocks' decay (see system_matrices)."""
    F = np.zeros((layout.n, layout.n))
    Omega_ie = skew(omega_ie_t)
    F[PSI, PSI] = -Omega_ie
    F[VEL, VEL] = -2.0 * Omega_ie
    F[VEL, POS] = Gamma
    F[POS, VEL] = _I3
    for a in layout.augmented:
        sl = layout[a.name]
        F[sl, sl] = -np.eye(a.size) * a.decay_rate
    return F


def system_matrices(layout: StateLayout, C_b_t, f_ib_t, omega_ie_t, Gamma,
                    f_ib_b=None, omega_ib_b=None, s_a=None, s_g=None, constant=None,
                    m_a=None, m_g=None):
    """F for m epochs at once (m, n, n): C_b_t (m, 3, 3), f_ib_t (m, 3) (m/s^2); with scale
    factors or misalignment (layout.motion_coupled) also f_ib_b, omega_ib_b (m, 3) and the
    estimates s_a, s_g (3,) and m_a, m_g (6,; None or zero: M^ = 0). The equations are those
    of the module docstring. `constant`: constant_part(layout, omega_ie_t, Gamma), if the caller
    keeps it."""
    if constant is None:
        constant = constant_part(layout, omega_ie_t, Gamma)
    F = np.repeat(constant[None], len(C_b_t), axis=0)
    F[:, VEL, PSI] = -_skew_many(f_ib_t)
    if layout.motion_coupled:
        CD_a, CD_g = _scaled_rotations(C_b_t, s_a, s_g, m_a, m_g)
        F[:, PSI, BG] = -CD_g
        F[:, VEL, BA] = -CD_a
        f_ib_b, omega_ib_b = np.asarray(f_ib_b, float), np.asarray(omega_ib_b, float)
        if layout.scale_factors:
            F[:, VEL, SA] = -CD_a * f_ib_b[:, None, :]
            F[:, PSI, SG] = -CD_g * omega_ib_b[:, None, :]
        if "m_a" in layout:
            F[:, VEL, layout["m_a"]] = -CD_a @ misalignment_jacobian(f_ib_b)
        if "m_g" in layout:
            F[:, PSI, layout["m_g"]] = -CD_g @ misalignment_jacobian(omega_ib_b)
    else:
        minus_C = -np.asarray(C_b_t)
        F[:, PSI, BG] = minus_C
        F[:, VEL, BA] = minus_C
    return F


def noise_constant_part(layout: StateLayout):
    """The part of G (n x p) that does not depend on the attitude: the bias drives, and the
    identity blocks of the scale-factor and augmented noises (the misalignment states, random
    constants, have none)."""
    G = np.zeros((layout.n, layout.n_noises))
    G[BA, W_BA] = _I3
    G[BG, W_BG] = _I3
    if layout.scale_factors:
        G[SA, W_SA] = _I3
        G[SG, W_SG] = _I3
    column = N_NOISES + (6 if layout.scale_factors else 0)
    for a in layout.augmented:
        sl = layout[a.name]
        G[sl, column:column + a.size] = np.eye(a.size)
        column += a.size
    return G


def noise_matrices(layout: StateLayout, C_b_t, s_a=None, s_g=None, constant=None, m_a=None,
                   m_g=None):
    """G for m epochs at once (m, n, p), p = layout.n_noises; columns in noise_psd_for's order
    (the white sensor noise enters through D like the bias). `constant`:
    noise_constant_part(layout), if the caller keeps it."""
    if constant is None:
        constant = noise_constant_part(layout)
    G = np.repeat(constant[None], len(C_b_t), axis=0)
    if layout.motion_coupled:
        CD_a, CD_g = _scaled_rotations(C_b_t, s_a, s_g, m_a, m_g)
    else:
        CD_a = CD_g = np.asarray(C_b_t)
    G[:, PSI, W_G] = -CD_g
    G[:, VEL, W_A] = -CD_a
    return G


def misalignment_jacobian(u):
    """J(u) = d(M u)/dm for the off-diagonal entries m of M (OFF_DIAGONAL order): (..., 3, 6),
    J[i, k] = u_j for the state k of M_ij."""
    u = np.asarray(u, float)
    J = np.zeros(u.shape[:-1] + (3, 6))
    for k, (i, j) in enumerate(OFF_DIAGONAL):
        J[..., i, k] = u[..., j]
    return J


def misalignment_matrix(m):
    """M (3, 3) with zero diagonal from its off-diagonal entries m (6,) (OFF_DIAGONAL order)."""
    M = np.zeros((3, 3))
    for k, (i, j) in enumerate(OFF_DIAGONAL):
        M[i, j] = m[k]
    return M


def sensor_matrix(s, m):
    """I + diag(s) + M(m) (3, 3): the sensor model's factor on the true rate or specific force
    (seed Eq. 15-16), for scale factors s (3,) and misalignment m (6,) (None: zero)."""
    A = np.eye(3) if m is None else np.eye(3) + misalignment_matrix(m)
    if s is not None:
        A[np.diag_indices(3)] += np.asarray(s, float)
    return A


def correction_matrix(s, m):
    """D = (I + diag(s) + M(m))^-1 (3, 3): what the strapdown applies to a bias-removed reading
    (module docstring)."""
    return np.linalg.inv(sensor_matrix(s, m))


def times_correction(A, s, m=None):
    """A D (A (..., k, 3)): A / (1 + s) elementwise while M^ = 0 (m None or zero; A itself when
    s is None too), A @ correction_matrix(s, m) otherwise."""
    if m is not None and np.any(m):
        return np.asarray(A) @ correction_matrix(s, m)
    return A if s is None else A / (1.0 + np.asarray(s, float))


def _scaled_rotations(C_b_t, s_a, s_g, m_a=None, m_g=None):
    """C D for the accelerometer and the gyro (times_correction); C_b_t (..., 3, 3)."""
    return times_correction(C_b_t, s_a, m_a), times_correction(C_b_t, s_g, m_g)


TAYLOR_STEP = kernels.TAYLOR_STEP    # s: longest step of the series (then doubled up to T)
TAYLOR_ORDER = kernels.TAYLOR_ORDER  # terms of both series


# ------------------------------------------------------------------ stacked versions (m epochs)
def _skew_many(v):
    """[v x] for an (m, 3) array: (m, 3, 3)."""
    if len(v) == 1:                       # one epoch (a measurement's): cheaper from floats
        return skew(v[0])[None]
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    S[..., 1, 0], S[..., 2, 0], S[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return S




def discretize_composed(F, G, q_diag, T):
    """(Phi_0k, Q_0k) for m consecutive epochs, composed from the first one:
    Phi_0k = Phi_k ... Phi_1 Phi_0, Q_0k = Phi_k Q_0(k-1) Phi_k^T + Q_k. Shapes (m, n, n),
    (m, n, p), (p,), (m,), any n and p.

    (Phi_k, Q_k) over T[k] seconds: Phi = exp(F T), Q_d = int_0^T Phi(s) G Q G^T Phi(s)^T ds.

    For a step h <= TAYLOR_STEP (and h |F_ii| <= kernels.DECAY_STEP) both are Taylor series of
    order TAYLOR_ORDER in h: Phi = sum_k (F h)^k / k!, Q_d = sum_k A_k h^k / k! with
    A_1 = G Q G^T, A_(k+1) = F A_k + A_k F^T (the derivatives of Phi(s) GQG^T Phi(s)^T at 0).
    Why order 7: without Earth rate, gravity gradient and decays, F is nilpotent of index 4
    (the chain b_g -> psi -> v -> r, each block fed only by the one before), so Q_d's last
    nonzero term is F^3 GQG^T F^T^3 h^7 (the bias drive seen in the position) and Phi's is
    (F h)^3; the series are then exact but for those small terms. A 4th-order series at 0.025 s
    (before 2026-12-16) missed the h^5..h^7 terms: 1e-4 of a variance at 5 g, 2e-6 at 1 g.
    Longer intervals double the step: Phi(2h) = Phi(h)^2, Q_d(2h) = Phi(h) Q_d(h) Phi(h)^T +
    Q_d(h). Agrees with the exact Van Loan result to 1e-10 of each variance, for specific
    forces up to 5 g, scale-factor states and steps of 5 ms to 2 s (tests/unit/test_error_model.py,
    against tests/support/error_model_oracles.discretize_van_loan).

    kernels.discretize: the compiled extension (its matrix products skipping F's zeros) where
    it is built, else the same series and composition in Python.
    """
    F = np.ascontiguousarray(F, dtype=float)
    G = np.ascontiguousarray(G, dtype=float)
    m, n, p = G.shape
    Phi_0 = np.empty((m, n, n))
    Q_0 = np.empty((m, n, n))
    kernels.discretize(m, n, p, F, G, np.ascontiguousarray(q_diag, dtype=float),
                       np.ascontiguousarray(T, dtype=float), Phi_0, Q_0)
    return Phi_0, Q_0
