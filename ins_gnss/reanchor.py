"""A gate that cannot deadlock: when the fixes agree with each other but not with the INS, the
INS is wrong, and the run re-anchors on the fixes.

The fixes' own track. Consecutive GNSS fixes i, j (antenna positions p (m, t frame) with
covariance Rp, velocities v (m/s) with covariance Rv, dt = t_j - t_i) agree with each other,
with no INS in the test, when the trapezoid rule carries one to the other:

    e = p_j - p_i - (v_i + v_j) dt / 2,   C = Rp_i + Rp_j + dt^2 / 4 (Rv_i + Rv_j) + (A dt^2 / 4)^2 I
    agree  <=>  e^T C^-1 e <= chi2_3(PAIR_PROBABILITY)

with A = ACCEL_ALLOWANCE (m/s^2) for what the trapezoid misses (the acceleration's change,
latency). A fix without a velocity is carried by the previous pair's mean velocity (the
positions' difference quotient), with the allowance of a change of velocity A dt.

The decision (FixTrack.verdict), after each rejected fix:
- a run of >= RUN_LENGTH rejected fixes, each agreeing with the one before, that either
  continues the last accepted fix without a jump or began more than CONNECT_TIME after it (an
  outage, an IMU gap: no fix to compare with) -> REANCHOR: the INS drifted away from a track
  the fixes keep;
- a run whose first fix jumps away from the last accepted fix -> BREAK: the fixes stepped, the
  INS did not; the run is coasted through (gating.py's recovery follows a step that persists
  for gate_recovery_time), and its innovations teach the noise scales nothing (adaptive.py).

Re-anchoring is a Kalman update, so the smoother and every log see it as one: P is widened
(position and velocity by the squared innovation and the fix's own covariance, attitude and
biases to the prior figures of the configuration, at least), then the fix is applied, together
with an attitude pseudo-measurement where the fixes show it (`attitude_from_velocity_changes`).

The yaw. Over a run in which the INS ran free with a constant heading error psi about the
vertical, its velocity changes between fixes are those of the truth rotated by -psi (gravity,
Coriolis and the biases aside, which are the same or small): with u = (delta v) horizontal,

    psi = atan2(sum u_ins x u_fix, sum u_ins . u_fix),   sigma_psi = sigma_u / sqrt(sum |u|^2)

(the two-dimensional orthogonal Procrustes solution), sigma_u the velocity changes' noise;
attitude_from_velocity_changes solves the three-dimensional case, the tilt with it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .consistency import chi_square_quantile

RUN_LENGTH = 4                 # rejected fixes in a row, agreeing, before re-anchoring
CONNECT_TIME = 10.0            # s: a run starting later than this after the last accepted fix
                               # is not tested against it (an outage lies between)
PAIR_PROBABILITY = 0.9999      # of the pair test
ACCEL_ALLOWANCE = 2.0          # m/s^2, what the trapezoid rule misses over a fix interval
MAX_RUN = 64                   # fixes kept per run
MAX_YAW_STD = math.radians(15.0)   # rad: beyond this the fixes do not show the yaw
MIN_YAW_STD = math.radians(0.5)    # rad: floor of the yaw pseudo-measurement's sigma
MIN_WAHBA_PAIRS = 5            # velocity pairs before the attitude is solved from them
INS_CHANGE_STD = 0.3           # m/s: what the INS's own velocity change over a pair misses
                               # (residual tilt times g, accelerometer bias, latency)
COURSE_SPEED = 3.0             # m/s: above this a held fix's course gives the yaw a start
COURSE_YAW_STD = math.radians(10.0)    # rad: sideslip, crab, lever arm of that start
HOLD_SETTLE = 30.0             # s: a hold that has not shown the yaw by then ends without it
COURSE_SETTLE = 5.0            # s of held fixes after the course gave the yaw: the hold ends
HOLD_YAW_STD = math.radians(5.0)   # rad: a hold ends once the fixes show the yaw this well
MAX_ATTITUDE_STD = math.radians(45.0)   # rad: a re-anchor's attitude sigma at most (beyond,
                                        # the linear error model means nothing)
REANCHOR, BREAK, WAIT = "reanchor", "break", "wait"
_PAIR_LIMIT = chi_square_quantile(PAIR_PROBABILITY, 3)


@dataclass(slots=True)
class TrackFix:
    """One GNSS fix as the track test needs it: time (s), antenna position p (3,) m and its
    covariance Rp (3, 3) m^2 (None: velocity only), velocity v (3,) m/s and Rv (None: position
    only), and the INS's nominal velocity at the fix's time (m/s, t) before any update."""
    time: float
    p: np.ndarray | None = None
    Rp: np.ndarray | None = None
    v: np.ndarray | None = None
    Rv: np.ndarray | None = None
    v_ins: np.ndarray | None = None
    v_ins_post: np.ndarray | None = None    # the nominal velocity after the fix's update
    dz_p: np.ndarray | None = None          # the position innovation (m) at this fix
    index: int = -1                         # the source row


def pair_statistic(a: TrackFix, b: TrackFix, v_between=None) -> float:
    """e^T C^-1 e of the trapezoid test (module docstring) for consecutive fixes a, b; nan when
    neither fix nor v_between gives a velocity, or a fix has no position."""
    if a.p is None or b.p is None:
        return math.nan
    dt = b.time - a.time
    allowance = ACCEL_ALLOWANCE * dt * dt / 4.0
    if a.v is not None and b.v is not None:
        e = b.p - a.p - 0.5 * (a.v + b.v) * dt
        C = a.Rp + b.Rp + 0.25 * dt * dt * (a.Rv + b.Rv)
    elif v_between is not None:
        e = b.p - a.p - v_between * dt
        C = a.Rp + b.Rp + np.zeros((3, 3))
        allowance = ACCEL_ALLOWANCE * dt * dt
    else:
        return math.nan
    C = C + allowance ** 2 * np.eye(3)
    try:
        return float(e @ np.linalg.solve(C, e))
    except np.linalg.LinAlgError:
        return math.nan


def agree(a: TrackFix, b: TrackFix, v_between=None) -> bool:
    """Do fixes a, b agree with each other (nan: the test cannot tell, taken as agreeing)?"""
    stat = pair_statistic(a, b, v_between)
    return not stat > _PAIR_LIMIT


G_FOR_ATTITUDE = np.array([0.0, 0.0, 9.80])    # m/s^2 in t (NED axes): what the specific
                                               # force integral leaves of a velocity change


def attitude_from_velocity_changes(run):
    """(psi (3,) rad, sigma (3,) rad, observed (3,) bool): the INS's attitude error shown by
    the run's velocity changes, or None with fewer than three velocity pairs.

    Over a pair of fixes the specific force integral in t is u = dv - g dt (Coriolis aside).
    The fixes give the truth's, the INS's nominal velocities its own; a constant attitude error
    rotates the one into the other, u_fix = exp([psi x]) u_ins, found as Wahba's problem (the
    SVD of sum dt u_ins u_fix^T). Gravity fixes the tilt (sigma_tilt = sigma_u / (g sqrt(sum
    dt^2))), the horizontal velocity changes the yaw (sigma_yaw = sigma_u / sqrt(sum |u_h|^2));
    `observed[2]` is False where they do not show it within
    MAX_YAW_STD, and psi's yaw is then 0 (the tilt alone, from the rotation of the mean u)."""
    u_fix, u_ins, noise, dt = [], [], [], []
    with_velocity = [f for f in run if f.v is not None and f.v_ins is not None]
    for a, b in zip(with_velocity, with_velocity[1:]):
        step = b.time - a.time
        if step <= 0.0:
            continue
        gravity = G_FOR_ATTITUDE * step
        u_fix.append(b.v - a.v - gravity)
        u_ins.append(b.v_ins - (a.v_ins if a.v_ins_post is None else a.v_ins_post) - gravity)
        noise.append(0.5 * (np.trace(a.Rv) + np.trace(b.Rv)) / 3.0 * 2.0)
        dt.append(step)
    if len(u_fix) < MIN_WAHBA_PAIRS:
        return None
    u_fix, u_ins, w = np.array(u_fix), np.array(u_ins), np.array(dt)
    sigma_u = math.sqrt(float(np.mean(noise)) + INS_CHANGE_STD ** 2)
    sigma_tilt = sigma_u / (float(np.linalg.norm(G_FOR_ATTITUDE)) * math.sqrt(float(w @ w)))
    excitation = float(np.sum(u_fix[:, :2] ** 2))
    sigma_yaw = sigma_u / math.sqrt(excitation) if excitation > 0.0 else math.inf
    if sigma_yaw <= MAX_YAW_STD:
        B = (u_ins * w[:, None]).T @ u_fix
        U, _, Vt = np.linalg.svd(B)
        d = np.sign(np.linalg.det(Vt.T @ U.T))
        R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
        from .frames import rotation_vector
        psi = rotation_vector(R)
        observed = np.array([True, True, True])
    else:
        a, b = u_ins.sum(axis=0), u_fix.sum(axis=0)
        a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
        axis = np.cross(a, b)
        angle = math.atan2(float(np.linalg.norm(axis)), float(a @ b))
        psi = axis / max(float(np.linalg.norm(axis)), 1e-300) * angle
        psi[2] = 0.0
        observed = np.array([True, True, False])
    sigma = np.array([sigma_tilt, sigma_tilt, max(sigma_yaw, MIN_YAW_STD)])
    return psi, np.maximum(sigma, math.radians(0.05)), observed


def tilt_part(psi):
    """The rotation vector (x, y, 0) of the tilt part of the attitude error exp([psi x]): the
    least rotation R_t about a horizontal axis with R_t^T z = R^T z (z the t frame's down), so
    that R = R_yaw R_t with R_yaw about z."""
    from .frames import rotation_matrix
    R = rotation_matrix(np.asarray(psi, float))
    v = R.T @ np.array([0.0, 0.0, 1.0])             # where the INS's down truly points
    axis = np.cross(v, [0.0, 0.0, 1.0])
    angle = math.atan2(float(np.linalg.norm(axis)), float(v[2]))
    norm = float(np.linalg.norm(axis))
    return np.zeros(3) if norm < 1e-12 else axis / norm * angle


@dataclass
class FixTrack:
    """The GNSS fixes since the last accepted one, and the last accepted one (module
    docstring). `run`: the rejected fixes in a row; `broken`: the run jumped away from the
    last accepted fix."""
    last_accepted: TrackFix | None = None
    run: list = field(default_factory=list)
    broken: bool = False
    last_velocity: TrackFix | None = None   # the latest velocity part, for its fix's position
    before_accepted: TrackFix | None = None  # the accepted fix before last_accepted
    course_applied: bool = False            # a hold has taken the course as its first yaw
    scales_before: object = None            # the noise scales when the run began (a copy)
    hold_since: float = math.nan            # s: when the fixes began to be held (restart)
    course_since: float = math.nan          # s: when a hold took the course as its yaw

    def copy(self) -> "FixTrack":
        return FixTrack(self.last_accepted, list(self.run), self.broken, self.last_velocity,
                        self.before_accepted, self.course_applied, self.scales_before,
                        self.hold_since, self.course_since)

    def restart(self, time=math.nan):
        """Forget the track (after an IMU gap the INS is not to be compared with it); `time`
        (s): when the hold that follows began."""
        self.last_accepted = self.before_accepted = None
        self.run = []
        self.broken = False
        self.course_applied = False
        self.hold_since = time
        self.course_since = math.nan

    def hold_over(self, time) -> bool:
        """Has a hold lasted HOLD_SETTLE s?"""
        return time - self.hold_since >= HOLD_SETTLE

    def course_settled(self, time) -> bool:
        """Has the course given the yaw its start COURSE_SETTLE s ago? (A straight drive shows
        no better yaw; once the tilt is confirmed too, the linear filter takes it from a yaw
        within COURSE_YAW_STD.)"""
        return time - self.course_since >= COURSE_SETTLE

    def accepted(self, fix: TrackFix):
        self.before_accepted = self.last_accepted
        self.last_accepted = fix
        self.run = []
        self.broken = False

    def forget(self):
        """After a re-anchor: the run is used up."""
        self.run = []
        self.broken = False

    def rejected(self, fix: TrackFix, holding=False, scales=None) -> str:
        """Add a rejected fix; REANCHOR, BREAK or WAIT (module docstring). `holding`: the
        fixes are held after a long IMU gap, whose end the INS left in the bridge's state:
        every fix re-anchors the position and velocity, and the run goes on until it shows the
        yaw (Navigator._reanchor). `scales`: the noise scales now (adaptive.NoiseScales), kept
        when this fix begins a run: a run that ends in a re-anchor was the INS's error, and
        what the scales learnt from it is undone there."""
        run = self.run
        if run and not self._continues(run[-1], fix, run[-2] if len(run) > 1 else None):
            # the run itself broke: start a new one from this fix (the previous ones were the
            # odd ones out, or this one is)
            run.clear()
            self.broken = False
        run.append(fix)
        if len(run) == 1 and scales is not None:
            self.scales_before = scales.copy()
        if len(run) > MAX_RUN:
            del run[0]
        if len(run) == 1 and self.last_accepted is not None and fix.p is not None:
            gap = fix.time - self.last_accepted.time
            # (a test that cannot tell, position-only fixes without an accepted one before,
            # proves nothing against the INS: the run is coasted through as a fault would be)
            if gap <= CONNECT_TIME and not self._continues(self.last_accepted, fix,
                                                           self.before_accepted, strict=True):
                self.broken = True
        if self.broken:
            return BREAK
        if holding or len(run) >= RUN_LENGTH:
            return REANCHOR
        return WAIT

    @staticmethod
    def _continues(a: TrackFix, b: TrackFix, before: TrackFix | None, strict=False) -> bool:
        """Does b continue a (before: the fix before a, for a velocity from positions)?
        Untestable pairs agree, or with `strict` do not."""
        v_between = None
        if (a.v is None or b.v is None) and before is not None and before.p is not None \
                and a.p is not None and a.time > before.time:
            v_between = (a.p - before.p) / (a.time - before.time)
        stat = pair_statistic(a, b, v_between)
        if stat != stat:
            return not strict
        return stat <= _PAIR_LIMIT


def reanchor_covariance(P, prior_variance, fix: TrackFix, run, velocity=None):
    """P widened for a re-anchor (module docstring): the position block by the squared
    innovation and the fix's covariance; the velocity block by the velocity part's squared
    innovation and covariance (velocity = (dz_v, Rv)), else by the square of the position
    innovation's rate over the run; every other state's variance raised to its prior
    (prior_variance (n,): the diagonal of the initial covariance) where it is below."""
    from .error_model import POS, VEL
    P = P.copy()
    P[POS, POS] += np.diag(fix.dz_p ** 2) + fix.Rp
    if velocity is not None:
        dz_v, Rv = velocity
        P[VEL, VEL] += np.diag(dz_v ** 2) + Rv
    else:
        first = next((f for f in run if f.dz_p is not None), fix)
        span = fix.time - first.time
        rate = (fix.dz_p - first.dz_p) / span if span > 0.5 else np.full(3, 1.0)
        P[VEL, VEL] += np.diag(rate ** 2 + 0.01)
    others = np.r_[0:3, 9:len(prior_variance)]
    d = np.diagonal(P)[others]
    raise_to = np.maximum(d, prior_variance[others])
    P[others, others] += raise_to - d
    attitude = np.diagonal(P)[0:3]
    if attitude.max() > MAX_ATTITUDE_STD ** 2:      # (after a long IMU gap's widening)
        keep = np.sqrt(np.minimum(attitude, MAX_ATTITUDE_STD ** 2) / attitude)
        P[0:3, :] *= keep[:, None]
        P[:, 0:3] *= keep[None, :]
    return P
