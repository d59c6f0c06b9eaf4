"""The public step-by-step engine: push IMU samples and GNSS fixes, read the state and covariance.

    nav = Navigator(config, InitialState(...))
    nav.push_imu(time, dtheta_b, dv_b)            # or push_imu_rates / push_imu_array
    nav.push_gnss(GnssObservation(time, lat, lon, height, ...))
    nav.position, nav.velocity_ned, nav.attitude, nav.covariance, nav.std

IMU samples are buffered and mechanized in chunks (strapdown.Strapdown) up to the next GNSS fix,
so pushing one sample at a time stays cheap unless the state is read after every sample. A fix is
applied at its own time: the IMU interval that contains it is split in two (constant rate within
the interval assumed). The covariance is propagated every `config.covariance_interval` seconds of
IMU time and at every fix, with F built from the interval's mean specific force and attitude.
After each update the error estimate is fed back (NavState.corrected) and reset (filter.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import error_model as em
from . import frames, gnss
from .config import Config
from .filter import ClosedLoopFilter
from .strapdown import NavState, Strapdown, end_state

MAX_CHUNK_SAMPLES = 4096       # bounds memory and the span of one gravity linearization
_TIME_EPS = 1e-9               # s: times closer than this are the same epoch


@dataclass(frozen=True)
class InitialState:
    """Where the navigation starts: time (s), body position (deg, deg, m), local-NED velocity
    (m/s), roll/pitch/yaw (rad) and 1-sigma values (m north/east/down, m/s, rad)."""
    time: float
    lat_deg: float
    lon_deg: float
    height: float
    velocity_n: np.ndarray
    attitude: np.ndarray
    position_std: np.ndarray
    velocity_std: np.ndarray
    attitude_std: np.ndarray
    gyro_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))     # rad/s
    accel_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))    # m/s^2


@dataclass(frozen=True)
class GnssObservation:
    """A GNSS fix of the antenna as a user gives it: geodetic position (deg, deg, m), 1-sigma
    north/east/down (m), optional local-NED velocity (m/s) and its 1-sigma (m/s)."""
    time: float
    lat_deg: float
    lon_deg: float
    height: float
    sigma_ned: np.ndarray
    velocity_n: np.ndarray | None = None
    sigma_velocity_ned: np.ndarray | None = None
    index: int = -1


@dataclass
class UpdateRecord:
    """What happened at one fix: time, row, normalized innovation squared, and the innovation."""
    time: float
    index: int
    nis: float
    dof: int
    innovation: np.ndarray
    accepted: bool = True


def _compact_covariance(P):
    """The parts of P the solution reports: the psi, v, r 3x3 blocks and the bias variances."""
    return np.concatenate((P[em.PSI, em.PSI].ravel(), P[em.VEL, em.VEL].ravel(),
                           P[em.POS, em.POS].ravel(), np.diag(P)[9:15]))


class Recorder:
    """Collects per-sample solution arrays chunk by chunk (t-frame quantities, compact P)."""

    def __init__(self):
        self.chunks = []

    def add(self, time, C_b_t, v_tb_t, r_tb_t, b_a, b_g, P_compact):
        n = len(time)
        self.chunks.append((np.asarray(time), C_b_t, v_tb_t, r_tb_t,
                            np.broadcast_to(b_a, (n, 3)).copy(),
                            np.broadcast_to(b_g, (n, 3)).copy(), P_compact))

    def replace_last(self, state: NavState, P_compact):
        """Overwrite the last recorded epoch (a fix applied exactly at an IMU epoch)."""
        time, C, v, r, ba, bg, Pc = self.chunks[-1]
        C[-1], v[-1], r[-1], ba[-1], bg[-1], Pc[-1] = (state.C_b_t, state.v_tb_t, state.r_tb_t,
                                                        state.b_a, state.b_g, P_compact)

    def take(self):
        """All recorded epochs as arrays (and forget them): dict of t-frame quantities."""
        if not self.chunks:
            return None
        parts = list(zip(*self.chunks))
        self.chunks = []
        keys = ("time", "C_b_t", "v_tb_t", "r_tb_t", "b_a", "b_g", "P_compact")
        return {k: np.concatenate(p) for k, p in zip(keys, parts)}


class Navigator:
    """Closed-loop loosely coupled INS/GNSS navigation in the tangential frame.

    `frame` defaults to a TangentialFrame at config.origin, else at the initial position.
    `previous_imu_time` is the end time of the IMU sample before the first one you will push,
    when that sample straddles the initial time (its increments are then cut to the part after
    the initial time); by default the first pushed sample's interval starts at initial.time.
    """

    def __init__(self, config: Config, initial: InitialState, frame=None,
                 previous_imu_time=None, record=False):
        self.config = config
        if frame is None:
            origin = config.origin or (initial.lat_deg, initial.lon_deg, initial.height)
            frame = frames.TangentialFrame(*origin)
        self.frame = frame
        self.strapdown = Strapdown(frame)
        self._q_diag = em.noise_psd(config.imu)
        self._tau = config.imu.bias_corr_time
        self.lever_arm_b = np.asarray(config.lever_arm_b, float)

        C_b_n = frames.euler_to_dcm(*initial.attitude)
        C_n_t = frame.C_t_n(initial.lat_deg, initial.lon_deg).T
        self.state = NavState(
            time=float(initial.time), C_b_t=C_n_t @ C_b_n,
            v_tb_t=C_n_t @ np.asarray(initial.velocity_n, float),
            r_tb_t=frame.from_geodetic(initial.lat_deg, initial.lon_deg, initial.height),
            b_a=np.array(initial.accel_bias, float), b_g=np.array(initial.gyro_bias, float))
        self.filter = ClosedLoopFilter(self._initial_covariance(initial, C_n_t))
        self._last_imu_time = float(initial.time if previous_imu_time is None else previous_imu_time)
        self._omega_ib_b = np.zeros(3)
        self._buffer = []
        self._pending_fixes = []
        self.recorder = Recorder() if record else None
        self.updates: list[UpdateRecord] = []

    def _initial_covariance(self, initial: InitialState, C_n_t):
        noise = self.config.imu
        E = frames.euler_error_jacobian(*initial.attitude)
        P0 = np.zeros((em.N_STATES, em.N_STATES))
        P_psi_n = E @ np.diag(np.asarray(initial.attitude_std) ** 2) @ E.T
        P0[em.PSI, em.PSI] = C_n_t @ P_psi_n @ C_n_t.T
        P0[em.VEL, em.VEL] = C_n_t @ np.diag(np.asarray(initial.velocity_std) ** 2) @ C_n_t.T
        P0[em.POS, em.POS] = C_n_t @ np.diag(np.asarray(initial.position_std) ** 2) @ C_n_t.T
        P0[em.BA, em.BA] = np.eye(3) * noise.accel_bias_std ** 2
        P0[em.BG, em.BG] = np.eye(3) * noise.gyro_bias_std ** 2
        return P0

    # ---------------------------------------------------------------- input
    def push_imu(self, time, dtheta_b, dv_b):
        """One IMU sample: angle (rad) and velocity (m/s) increments over (previous time, time]."""
        self.push_imu_array(np.array([time], float), np.reshape(dtheta_b, (1, 3)),
                            np.reshape(dv_b, (1, 3)))

    def push_imu_rates(self, time, omega_ib_b, f_ib_b):
        """One IMU sample as mean rates (rad/s, m/s^2) over (previous time, time]."""
        last = self._buffer[-1][0][-1] if self._buffer else self._last_imu_time
        dt = float(time) - last
        self.push_imu(time, np.asarray(omega_ib_b, float) * dt, np.asarray(f_ib_b, float) * dt)

    def push_imu_array(self, time, dtheta_b, dv_b):
        """Many IMU samples: time (n,), increments (n, 3); strictly increasing times."""
        time = np.asarray(time, float)
        if time.size == 0:
            return
        last = self._buffer[-1][0][-1] if self._buffer else self._last_imu_time
        if time[0] <= last or np.any(np.diff(time) <= 0):
            raise ValueError(f"IMU time must increase strictly (got {time[0]!r} after {last!r})")
        self._buffer.append((time, np.asarray(dtheta_b, float), np.asarray(dv_b, float)))
        if sum(len(b[0]) for b in self._buffer) >= MAX_CHUNK_SAMPLES or self._due_fixes():
            self._flush()

    def push_gnss(self, fix: GnssObservation):
        """A GNSS fix; applied once the IMU data reach its time (immediately if they have)."""
        if fix.time < self.state.time - _TIME_EPS:
            raise ValueError(f"GNSS fix at {fix.time!r} is older than the navigation state "
                             f"({self.state.time!r}); push fixes before the IMU samples that pass them")
        self._pending_fixes.append(self._to_t_frame(fix))
        self._pending_fixes.sort(key=lambda f: f.time)
        if self._due_fixes():
            self._flush()

    def _due_fixes(self):
        if not self._pending_fixes:
            return False
        last = self._buffer[-1][0][-1] if self._buffer else self.state.time
        return self._pending_fixes[0].time <= last + _TIME_EPS

    def _to_t_frame(self, fix: GnssObservation) -> gnss.GnssFix:
        r_ta_t = self.frame.from_geodetic(fix.lat_deg, fix.lon_deg, fix.height)
        C_n_t = self.frame.C_t_n(fix.lat_deg, fix.lon_deg).T
        R_r = C_n_t @ np.diag(np.asarray(fix.sigma_ned, float) ** 2) @ C_n_t.T
        v_ta_t = R_v = None
        if fix.velocity_n is not None:
            v_ta_t = C_n_t @ np.asarray(fix.velocity_n, float)
            R_v = C_n_t @ np.diag(np.asarray(fix.sigma_velocity_ned, float) ** 2) @ C_n_t.T
        return gnss.GnssFix(float(fix.time), r_ta_t, R_r, v_ta_t, R_v, fix.index)

    # ---------------------------------------------------------------- processing
    def flush(self):
        """Process every buffered IMU sample (and the fixes they reach)."""
        self._flush()

    def _flush(self):
        if not self._buffer:
            self._apply_fixes_at_current_time()
            return
        time = np.concatenate([b[0] for b in self._buffer])
        dtheta = np.concatenate([b[1] for b in self._buffer])
        dv = np.concatenate([b[2] for b in self._buffer])
        self._buffer = []
        # A first interval that begins before the state's time is cut to the part after it.
        start = self._last_imu_time
        if start < self.state.time - _TIME_EPS:
            keep = time > self.state.time + _TIME_EPS
            if not keep.any():
                self._last_imu_time = float(time[-1])
                return
            k = int(np.argmax(keep))
            prior = start if k == 0 else time[k - 1]
            fraction = (time[k] - self.state.time) / (time[k] - prior)
            time, dtheta, dv = time[k:], dtheta[k:].copy(), dv[k:].copy()
            dtheta[0] *= fraction
            dv[0] *= fraction
        self._last_imu_time = float(time[-1])
        self._apply_fixes_at_current_time()
        i, n = 0, len(time)
        while i < n:
            t_fix = self._pending_fixes[0].time if self._pending_fixes else math.inf
            end = min(int(np.searchsorted(time, t_fix - _TIME_EPS, side="left")),
                      i + MAX_CHUNK_SAMPLES, n)
            if end > i:
                self._advance(time[i:end], dtheta[i:end], dv[i:end], record=True)
                i = end
                continue
            # time[i] >= t_fix - eps: the fix lies in (state.time, time[i]]
            if abs(time[i] - t_fix) <= _TIME_EPS:
                self._advance(time[i:i + 1], dtheta[i:i + 1], dv[i:i + 1], record=True)
                i += 1
                self._apply_fixes_at_current_time(replace_recorded=True)
            else:
                fraction = (t_fix - self.state.time) / (time[i] - self.state.time)
                self._advance(np.array([t_fix]), dtheta[i:i + 1] * fraction,
                              dv[i:i + 1] * fraction, record=False)
                dtheta[i] *= 1.0 - fraction
                dv[i] *= 1.0 - fraction
                self._apply_fixes_at_current_time()
        self._apply_fixes_at_current_time()

    def _advance(self, time, dtheta_b, dv_b, record):
        """Mechanize one chunk, propagate P at the covariance epochs inside it, record outputs."""
        state = self.state
        chunk = self.strapdown.mechanize(state, time, dtheta_b, dv_b)
        Gamma = self.strapdown.gravity_near(state.r_tb_t)[2]
        interval = self.config.covariance_interval
        # covariance epochs: the first sample at or past each multiple of the interval, and the
        # chunk's end (P is always brought to the state's time, so a fix sees the right prior)
        completed = np.floor((time - state.time) / interval + 1e-9)
        epoch_ends = list(np.flatnonzero(np.diff(np.concatenate(([0.0], completed))) > 0))
        if not epoch_ends or epoch_ends[-1] != len(time) - 1:
            epoch_ends.append(len(time) - 1)
        P_compact = np.empty((len(time), 33)) if record and self.recorder is not None else None
        t_prev = state.time
        compact_prev = _compact_covariance(self.filter.P)
        first = 0
        for last in epoch_ends:
            T = time[last] - t_prev
            sl = slice(first, last + 1)
            f_ib_t = chunk.dv_t[sl].sum(axis=0) / T
            C_mean = chunk.C_b_t[(first + last) // 2]
            F = em.system_matrix(C_mean, f_ib_t, self.strapdown.omega_ie_t, Gamma, self._tau)
            Phi, Q_d = em.discretize(F, em.noise_matrix(C_mean), self._q_diag, T)
            self.filter.predict(Phi, Q_d)
            compact_now = _compact_covariance(self.filter.P)
            if P_compact is not None:
                w = ((time[sl] - t_prev) / T)[:, None]
                P_compact[sl] = (1.0 - w) * compact_prev + w * compact_now
            compact_prev, t_prev, first = compact_now, time[last], last + 1
        self.state = end_state(state, chunk)
        self._omega_ib_b = chunk.omega_ib_b[-1]
        if P_compact is not None:
            self.recorder.add(time, chunk.C_b_t, chunk.v_tb_t, chunk.r_tb_t,
                              state.b_a, state.b_g, P_compact)

    def _apply_fixes_at_current_time(self, replace_recorded=False):
        applied = False
        while self._pending_fixes and self._pending_fixes[0].time <= self.state.time + _TIME_EPS:
            fix = self._pending_fixes.pop(0)
            self._update(fix)
            applied = True
        if applied and replace_recorded and self.recorder is not None and self.recorder.chunks:
            self.recorder.replace_last(self.state, _compact_covariance(self.filter.P))

    def _update(self, fix: gnss.GnssFix):
        dz, H = gnss.position_innovation(self.state, fix.r_ta_t, self.lever_arm_b)
        R = fix.R_r
        if fix.v_ta_t is not None:
            dz_v, H_v = gnss.velocity_innovation(self.state, fix.v_ta_t, self.lever_arm_b,
                                                 self._omega_ib_b, self.strapdown.omega_ie_t)
            dz, H = np.concatenate((dz, dz_v)), np.vstack((H, H_v))
            R = np.block([[R, np.zeros((3, 3))], [np.zeros((3, 3)), fix.R_v]])
        nis = gnss.normalized_innovation_squared(dz, H, self.filter.P, R)
        dx = self.filter.update(dz, H, R)
        self.state = self.state.corrected(dx)
        self.updates.append(UpdateRecord(fix.time, fix.index, nis, len(dz), dz))

    # ---------------------------------------------------------------- output
    @property
    def time(self):
        self._flush()
        return self.state.time

    @property
    def covariance(self):
        """P (15 x 15) of the error state [psi, v, r, b_a, b_g] in t (SI)."""
        self._flush()
        return self.filter.P.copy()

    @property
    def position(self):
        """(lat deg, lon deg, height m) of the IMU."""
        self._flush()
        lat, lon, h = self.frame.to_geodetic(self.state.r_tb_t)
        return float(lat), float(lon), float(h)

    @property
    def velocity_ned(self):
        """Velocity in local NED at the current position (m/s)."""
        lat, lon, _ = self.position
        return self.frame.C_t_n(lat, lon) @ self.state.v_tb_t

    @property
    def attitude(self):
        """(roll, pitch, yaw) in degrees of the body relative to local NED, yaw in [0, 360)."""
        lat, lon, _ = self.position
        roll, pitch, yaw = frames.dcm_to_euler(self.frame.C_t_n(lat, lon) @ self.state.C_b_t)
        return (math.degrees(roll), math.degrees(pitch), math.degrees(yaw) % 360.0)

    @property
    def gyro_bias(self):
        """Current gyro bias estimate (rad/s), body axes."""
        self._flush()
        return self.state.b_g.copy()

    @property
    def accel_bias(self):
        """Current accelerometer bias estimate (m/s^2), body axes."""
        self._flush()
        return self.state.b_a.copy()

    @property
    def std(self):
        """1-sigma values in user frames: dict of arrays (m NED, m/s NED, deg roll/pitch/yaw,
        rad/s and m/s^2 for the biases)."""
        self._flush()
        sol = to_user_frames(self.frame, {
            "time": np.array([self.state.time]), "C_b_t": self.state.C_b_t[None],
            "v_tb_t": self.state.v_tb_t[None], "r_tb_t": self.state.r_tb_t[None],
            "b_a": self.state.b_a[None], "b_g": self.state.b_g[None],
            "P_compact": _compact_covariance(self.filter.P)[None]})
        return {k: sol[k][0] for k in sol if "std" in k}

    def take_solution(self):
        """The recorded epochs since the last call, in user frames (see to_user_frames)."""
        self._flush()
        if self.recorder is None:
            raise RuntimeError("Navigator(record=True) is needed to record a solution")
        data = self.recorder.take()
        return None if data is None else to_user_frames(self.frame, data)


def to_user_frames(frame: frames.TangentialFrame, data):
    """Convert recorded t-frame arrays into the solution columns of INTERFACE.md.

    Position -> geodetic (deg, m); v_tb_t -> local NED (m/s); C_b_t -> roll/pitch/yaw of C_b^n
    (deg, yaw in [0, 360)); sigmas: C_t^n P C_n^t for position/velocity, E^-1 C_t^n P_psi C_n^t
    E^-T for the Euler angles (E from frames.euler_error_jacobian), biases' sqrt of the diagonal.
    """
    lat, lon, h = frame.to_geodetic(data["r_tb_t"])
    C_t_n = frame.C_t_n_many(lat, lon)
    v_n = np.einsum("nij,nj->ni", C_t_n, data["v_tb_t"])
    C_b_n = C_t_n @ data["C_b_t"]
    roll, pitch, yaw = frames.dcm_to_euler(C_b_n)
    Pc = data["P_compact"]
    P_psi = Pc[:, 0:9].reshape(-1, 3, 3)
    P_v = Pc[:, 9:18].reshape(-1, 3, 3)
    P_r = Pc[:, 18:27].reshape(-1, 3, 3)
    C_n_t = np.swapaxes(C_t_n, 1, 2)

    def rotated_diag(P):
        return np.sqrt(np.einsum("nij,njk,nik->ni", C_t_n, P, C_t_n))

    # Euler-angle covariance: E^-1 P_psi^n E^-T, E singular only at pitch = +-90 deg
    cp = np.cos(pitch)
    cp = np.where(np.abs(cp) < 1e-6, 1e-6, cp)
    sp, cy, sy = np.sin(pitch), np.cos(yaw), np.sin(yaw)
    z = np.zeros_like(cp)
    E_inv = np.stack([np.stack([cy / cp, sy / cp, z], -1),
                      np.stack([-sy, cy, z], -1),
                      np.stack([sp * cy / cp, sp * sy / cp, np.ones_like(cp)], -1)], -2)
    P_psi_n = C_t_n @ P_psi @ C_n_t
    euler_var = np.einsum("nij,njk,nik->ni", E_inv, P_psi_n, E_inv)
    ba_var, bg_var = Pc[:, 27:30], Pc[:, 30:33]
    deg = 180.0 / math.pi
    pos_std, vel_std = rotated_diag(P_r), rotated_diag(P_v)
    att_std = np.sqrt(np.maximum(euler_var, 0.0)) * deg
    out = {"time": data["time"], "lat": lat, "lon": lon, "height": h,
           "vel_n": v_n[:, 0], "vel_e": v_n[:, 1], "vel_d": v_n[:, 2],
           "roll": roll * deg, "pitch": pitch * deg, "yaw": (yaw * deg) % 360.0,
           "pos_std_n": pos_std[:, 0], "pos_std_e": pos_std[:, 1], "pos_std_d": pos_std[:, 2],
           "vel_std_n": vel_std[:, 0], "vel_std_e": vel_std[:, 1], "vel_std_d": vel_std[:, 2],
           "roll_std": att_std[:, 0], "pitch_std": att_std[:, 1], "yaw_std": att_std[:, 2],
           "gyro_bias_x": data["b_g"][:, 0], "gyro_bias_y": data["b_g"][:, 1],
           "gyro_bias_z": data["b_g"][:, 2],
           "accel_bias_x": data["b_a"][:, 0], "accel_bias_y": data["b_a"][:, 1],
           "accel_bias_z": data["b_a"][:, 2]}
    for axis, k in zip("xyz", range(3)):
        out[f"gyro_bias_std_{axis}"] = np.sqrt(bg_var[:, k])
    for axis, k in zip("xyz", range(3)):
        out[f"accel_bias_std_{axis}"] = np.sqrt(ba_var[:, k])
    yaw_out = out["yaw"]
    out["yaw"] = np.where(yaw_out >= 360.0, 0.0, yaw_out)
    return out
