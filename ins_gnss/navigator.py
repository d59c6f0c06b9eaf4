"""The public step-by-step engine: push IMU samples and measurements, read the state and covariance.

    nav = Navigator(config, InitialState(...))
    nav.push_imu(time, dtheta_b, dv_b)            # or push_imu_rates / push_imu_array
    nav.push_gnss(GnssObservation(time, lat, lon, height, sigma_ned, ...))
    nav.push_measurement(my_measurement)          # any measurements.Measurement
    nav.position, nav.velocity_ned, nav.attitude, nav.covariance, nav.std, nav.time

How a run is processed (the same whatever the order and size of the pushes):
- IMU samples are stored as pushed (imu_stream.RawImu) and mechanized in chunks
  (strapdown.Strapdown) when something needs them: a read, a measurement they reach, or a full
  buffer. Gaps are found sample by sample (imu_stream.NominalInterval) and bridged.
- The covariance is propagated over intervals that end at the first sample at or past
  `covariance_interval` after the previous interval's end, at every measurement epoch, at every
  bridged gap's end and at each gravity relinearization (every GRAVITY_RELINEARIZE_TIME s of
  absolute time). All of these follow from the data, not from when they were pushed or read.
  F of an interval is built from its mean specific force and mean attitude (and with
  scale-factor or misalignment states its mean body-frame specific force and angular rate); the
  intervals a chunk of samples closes are propagated in one composed filterpy predict.
- A measurement is applied at its own time: the IMU interval that contains it is split there
  (constant rate within the interval), the measurements of that epoch are gated one by one
  (gating.Gate) and the accepted ones applied in one filterpy update; the error estimate is fed
  back into the nominal state (closed loop) and the error state reset.
- Measurements may arrive up to `[filter] max_latency` s late (after IMU samples that pass them):
  the engine keeps checkpoints and the samples since, restores the latest checkpoint before the
  measurement and runs again. Pushing late gives the solution of pushing in time order.
- Reads never change the result: they mechanize what is pushed, and the covariance between
  covariance epochs is a propagated copy (nothing is committed early).
Solution rows (record=True) and epoch-log events are handed out once final: older than the
latest IMU sample by more than max_latency, or after finish().
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

from . import frames
from . import error_model as em
from . import imu_stream, kernels
from .config import Config
from .filter import ClosedLoopFilter, solve
from .gating import ACCEPT, RECOVER, REJECT, Gate, huber_limit
from .reanchor import (HOLD_SETTLE, HOLD_YAW_STD, REANCHOR, TrackFix,
                       attitude_from_velocity_changes, reanchor_covariance, tilt_part)
from .limits import MAX_PLAUSIBLE_RATE, specific_force_verdict
from .measurements.base import ImuContext, fingerprint, padded
from .measurements.gnss import (GnssObservation, check_fixes, correlated_error_states,
                                measurements_from, measurements_from_arrays)
from .solution import Recorder, compact_covariance, compact_index, to_user_frames
from .strapdown import NavState, Strapdown, end_state
from .update_log import UpdateLog, UpdateRecord

__all__ = ["Navigator", "InitialState", "GnssObservation", "UpdateRecord"]

MAX_CHUNK_SAMPLES = 4096       # samples mechanized per kernel call at most (bounds memory)
UNIT_CHECK_SAMPLES = 200       # pushed samples whose median |f| the units check reads (1-2 s)
GRAVITY_RELINEARIZE_TIME = 5.0     # s: gravity linearized afresh this often (a covariance epoch)
_TIME_EPS = 1e-9               # s: times closer than this are the same epoch
_HALF_THREE_I = 1.5 * np.eye(3)
_GNSS_KINDS = ("gnss_position", "gnss_velocity")


def _steps(first, x):
    """x - (first, x[0], x[1], ...): np.diff with a prepended value, without its overhead."""
    out = np.empty_like(x)
    out[0] = x[0] - first
    np.subtract(x[1:], x[:-1], out=out[1:])
    return out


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
    gyro_bias_std: np.ndarray | None = None     # rad/s; None -> [imu] turn-on + instability
    accel_bias_std: np.ndarray | None = None    # m/s^2; None -> [imu] turn-on + instability


class _OpenInterval:
    """Sums over the mechanized samples since the last covariance epoch t_start: the duration
    T (s), the specific-force velocity increment in t (m/s), the attitude integral C_b_t dt (s)
    and, with scale factors, the body-frame f_ib_b dt (m/s) and omega_ib_b dt (rad). What F of
    the interval is built from: the means f_ib_t = dv_t / T and C = orthonormal(C dt / T).
    With [imu] gyro_arw_per_vibration also vib_dt = sum of |omega_k - omega_(k-1)|^2 / 2 dt_k
    ((rad/s)^2 s), whose mean over T is the interval's squared vibration (Navigator._vibration)."""
    __slots__ = ("t_start", "T", "dv_t", "C_dt", "f_dt", "w_dt", "vib_dt")

    def __init__(self, t_start, T=0.0, dv_t=None, C_dt=None, f_dt=None, w_dt=None, vib_dt=0.0):
        self.t_start, self.T = t_start, T
        self.dv_t = np.zeros(3) if dv_t is None else dv_t
        self.C_dt = np.zeros((3, 3)) if C_dt is None else C_dt
        self.f_dt = np.zeros(3) if f_dt is None else f_dt
        self.w_dt = np.zeros(3) if w_dt is None else w_dt
        self.vib_dt = vib_dt

    def copy(self):
        return _OpenInterval(self.t_start, self.T, self.dv_t, self.C_dt, self.f_dt, self.w_dt,
                             self.vib_dt)


@dataclass
class _Checkpoint:
    """Everything a re-run from this point needs (see Navigator._restore)."""
    time: float
    initial: bool
    raw_index: int
    raw_prev_time: float
    state: NavState
    P: np.ndarray
    t_cov: float
    open: _OpenInterval
    prev_increments: tuple
    gravity: tuple
    relin_block: int
    output_slot: float
    intervals: imu_stream.NominalInterval
    gate: dict
    recoveries: int
    n_updates: int
    n_gaps: int
    pending_gaps: list
    aux_time: float
    rates: tuple
    n_log: int


class Navigator:
    """Closed-loop loosely coupled INS/GNSS navigation in the tangential frame.

    `frame` defaults to a TangentialFrame at config.origin, else at the initial position.
    `previous_imu_time` is the end time of the IMU sample before the first one you will push,
    when that sample straddles the initial time (its increments are then cut to the part after
    the initial time); by default the first pushed sample's interval starts at initial.time.
    `states`: extra error_model.AugmentedState blocks for your own measurements.
    `check_imu_units`: False when the samples come from io.read_imu / io.open_imu, whose unit
    checks they passed (push_imu's rate bound and specific-force median are then skipped; a
    mounting rotation or a different first span could otherwise refuse what the reader took).
    `apply_imu_config`: True to push the IMU's own samples (its clock and axes, as in its
    file) and have [imu] time_offset and mounting applied here, as `ins-gnss run` applies them;
    `previous_imu_time` is then on the IMU's clock too.
    `epoch_log(event)`: called with every final event, in the order the engine made them,
    for a smoother (ins_gnss.smoother.EpochStore is one):
      {"type": "propagate", "start", "times", "Phi", "Q", "P_start"}: P propagated from
        `start` (the previous commit point, where P was P_start) over intervals ending at
        times (m,); Phi, Q (m, n, n) composed from start (after a re-run for a late
        measurement, one may start before the last one handed out, never after it);
      {"type": "rows", "time", "C_b_t", "v_tb_t", "r_tb_t", "b_a", "b_g" (, "s_a", "s_g")}:
        solution epochs (k,) and their nominal state before any update at their time, the
        bias (and scale-factor) estimates (3,) they were mechanized with (after a re-run, rows
        handed out already may come again, identical);
      {"type": "widen", "time", "reason", "P"}: P set by hand to P (no dynamics), at an IMU
        gap's end ("imu_gap") or before a gate recovery's update ("gate_recovery", "kind");
      {"type": "update", "time", "P_prior", "P_post", "dx", "dz", "H", "R"}: the update
        applied at time (the accepted measurements stacked, R as used), dx fed back into the
        nominal state.
    """

    def __init__(self, config: Config, initial: InitialState, frame=None,
                 previous_imu_time=None, record=False, output_interval=None, states=(),
                 epoch_log=None, check_imu_units=True, apply_imu_config=False):
        self.config = config
        # apply_imu_config: [imu] time_offset and mounting applied to every pushed sample (the
        # samples of the IMU's own clock and axes, as in its file), so that the API and
        # `ins-gnss run` give the same solution from the same config. False (the contract's
        # default, docs/formats.md): the samples are taken as given, already shifted and in
        # body axes (pipeline.navigate shifts and rotates them itself, to align on them first).
        apply = bool(apply_imu_config)
        self._time_offset = float(config.imu_time_offset) if apply else 0.0
        self._C_imu_b = (frames.euler_to_dcm(*config.mounting)
                         if apply and np.any(config.mounting) else None)
        if frame is None:
            origin = config.origin or (initial.lat_deg, initial.lon_deg, initial.height)
            frame = frames.TangentialFrame(*origin)
        self.frame = frame
        self.strapdown = Strapdown(frame)
        self.layout = em.layout_for(config.imu,
                                    augmented=correlated_error_states(config) + tuple(states))
        self.n_states = self.layout.n
        self._q_diag = em.noise_psd_for(self.layout, config.imu)
        self._vibration_gain2 = float(config.imu.gyro_vibration_gain) ** 2
        self.lever_arm_b = np.asarray(config.lever_arm_b, float)
        self.max_latency = float(config.max_latency)
        self._interval = float(config.covariance_interval)
        # a checkpoint at most every quarter of max_latency (a late measurement re-runs from
        # the last one before it): cheap streaming, short re-runs
        self._checkpoint_spacing = 0.25 * self.max_latency

        t0 = float(initial.time)
        C_b_n = frames.euler_to_dcm(*initial.attitude)
        C_n_t = frame.C_t_n(initial.lat_deg, initial.lon_deg).T
        self._state = NavState(
            time=t0, C_b_t=C_n_t @ C_b_n,
            v_tb_t=C_n_t @ np.asarray(initial.velocity_n, float),
            r_tb_t=frame.from_geodetic(initial.lat_deg, initial.lon_deg, initial.height),
            b_a=np.array(initial.accel_bias, float), b_g=np.array(initial.gyro_bias, float),
            aux={a.name: np.zeros(a.size) for a in self.layout.augmented})
        P0 = self._initial_covariance(initial, C_n_t)
        self._prior_variance = np.diag(P0).copy()   # what a re-anchor widens back to
        # the robust update's weights go with the gate: gate_probability = 1 uses every fix
        # with its R as given
        self._robust = config.gate_probability < 1.0
        self.filter = ClosedLoopFilter(P0, self.layout.consider)
        self._t0 = t0
        self._t_cov = t0                      # the time P is committed at
        self._aux_time = t0                   # the time state.aux values hold at
        self._open = _OpenInterval(t0)
        self._rates = (np.zeros(3), np.zeros(3))      # corrected omega_ib_b, f_ib_b of the last sample
        self.strapdown._gravity = self.strapdown.gravity_linearization(self._state.r_tb_t)
        self._relin_block = 0
        self.output_interval = output_interval
        self._output_slot = -1.0

        self._raw = imu_stream.RawImu()
        self._next_raw = 0
        self._raw_prev_time = float(t0 if previous_imu_time is None
                                    else previous_imu_time + self._time_offset)
        self._latest_imu_time = self._raw_prev_time
        self._check_imu_units = bool(check_imu_units)
        self._first_f = [] if check_imu_units else None   # |f_ib_b| (m/s^2) of the first
                                                           # UNIT_CHECK_SAMPLES
        self._intervals = imu_stream.NominalInterval()
        self.gaps: list[tuple[float, float]] = []
        self._pending_gaps: list[imu_stream.Gap] = []

        self.gate = Gate(config.gate_probability, config.gate_recovery_time,
                         config.gate_max_rejections, config.adaptive_noise)
        self.updates = UpdateLog()            # per measurement (update_log.UpdateRecord)
        self.recoveries = 0
        self.duplicates = 0
        self.numerical_refusals: list[tuple[float, str, str]] = []   # _update_safely
        self._pending: list[tuple[float, int, object]] = []     # (time, seq, measurement), sorted
        self._history: list[tuple[float, int, object]] = []     # applied, for re-runs
        self._fingerprints: dict = {}
        self._seq = 0
        self._checkpoints: list[_Checkpoint] = []
        self._finished = False

        self.recorder = (Recorder(len(compact_index(self.n_states)), self.layout.scale_factors,
                                  self.layout.misalignment_blocks)
                         if record else None)
        self._compact_index = compact_index(self.n_states)
        self._relinearized()
        self._epoch_log = epoch_log
        self._log: list[tuple[float, dict]] = []
        self._log_done = -math.inf
        self._geodetic = (None, None)         # (the state, its lat, lon, h): the reads' cache
        self._preview = None                  # _read_state's side mechanization
        self._checkpoints.append(self._snapshot(initial=True))

    def _initial_covariance(self, initial: InitialState, C_n_t):
        noise = self.config.imu
        E = frames.euler_error_jacobian(*initial.attitude)
        P0 = np.zeros((self.n_states, self.n_states))
        P_psi_n = E @ np.diag(np.asarray(initial.attitude_std) ** 2) @ E.T
        P0[em.PSI, em.PSI] = C_n_t @ P_psi_n @ C_n_t.T
        P0[em.VEL, em.VEL] = C_n_t @ np.diag(np.asarray(initial.velocity_std) ** 2) @ C_n_t.T
        P0[em.POS, em.POS] = C_n_t @ np.diag(np.asarray(initial.position_std) ** 2) @ C_n_t.T
        # the bias sums turn-on + in-run (error_model: random walk from that variance)
        ba_var = (np.full(3, noise.accel_bias_std ** 2 + noise.accel_bias_markov_std ** 2)
                  if initial.accel_bias_std is None else np.asarray(initial.accel_bias_std) ** 2)
        bg_var = (np.full(3, noise.gyro_bias_std ** 2 + noise.gyro_bias_markov_std ** 2)
                  if initial.gyro_bias_std is None else np.asarray(initial.gyro_bias_std) ** 2)
        P0[em.BA, em.BA] = np.diag(ba_var)
        P0[em.BG, em.BG] = np.diag(bg_var)
        if self.layout.scale_factors:
            P0[em.SA, em.SA] = np.eye(3) * noise.accel_scale_factor_std ** 2
            P0[em.SG, em.SG] = np.eye(3) * noise.gyro_scale_factor_std ** 2
        return self.layout.initial_covariance_augmented(P0)

    # ---------------------------------------------------------------- input
    def push_imu(self, time, dtheta_b, dv_b):
        """One IMU sample: angle (rad) and velocity (m/s) increments over (previous time, time]
        (the first one over (previous_imu_time, time]). ValueError for a value that is not
        finite, a time that does not increase, an angular rate beyond the file reader's bound
        (limits.MAX_PLAUSIBLE_RATE per axis), or a median specific force of the first
        UNIT_CHECK_SAMPLES far from 1 g (_check_units). Time and axes are the IMU's own:
        [imu] time_offset and mounting are applied here (apply_imu_config)."""
        if self._C_imu_b is not None:
            dtheta_b = self._C_imu_b @ np.asarray(dtheta_b, float)
            dv_b = self._C_imu_b @ np.asarray(dv_b, float)
        a0, a1, a2 = dtheta_b
        b0, b1, b2 = dv_b
        row = (float(time) + self._time_offset, float(a0), float(a1), float(a2), float(b0),
               float(b1), float(b2))
        if not math.isfinite(row[0] + a0 + a1 + a2 + b0 + b1 + b2):      # NaN and inf propagate
            self._refuse_imu(np.array([row[0]]), np.array([row[1:4]]), np.array([row[4:7]]))
        dt = row[0] - self._latest_imu_time
        if not dt > 0.0:
            raise ValueError(f"IMU time must increase strictly (got {row[0]!r} after "
                             f"{self._latest_imu_time!r})")
        if self._check_imu_units:
            bound = MAX_PLAUSIBLE_RATE * dt
            if not (-bound <= row[1] <= bound and -bound <= row[2] <= bound
                    and -bound <= row[3] <= bound):
                self._refuse_rate(np.array([row[0]]), np.array([row[1:4]]), np.array([dt]))
            if self._first_f is not None:
                self._check_units([math.sqrt(b0 * b0 + b1 * b1 + b2 * b2) / dt])
        self._raw.append(row)
        self._latest_imu_time = row[0]
        self._after_imu()

    def push_imu_rates(self, time, omega_ib_b, f_ib_b):
        """One IMU sample as mean rates (rad/s, m/s^2) over (previous time, time]."""
        dt = float(time) + self._time_offset - self._latest_imu_time
        self.push_imu(time, np.asarray(omega_ib_b, float) * dt, np.asarray(f_ib_b, float) * dt)

    def push_imu_array(self, time, dtheta_b, dv_b):
        """Many IMU samples: time (n,), increments (n, 3) (rad, m/s); strictly increasing times."""
        time = np.asarray(time, float).ravel()
        if time.size == 0:
            return
        dtheta_b = np.asarray(dtheta_b, float).reshape(time.size, 3)
        dv_b = np.asarray(dv_b, float).reshape(time.size, 3)
        if self._time_offset:
            time = time + self._time_offset
        if self._C_imu_b is not None:
            dtheta_b, dv_b = dtheta_b @ self._C_imu_b.T, dv_b @ self._C_imu_b.T
        if not (np.isfinite(time).all() and np.isfinite(dtheta_b).all() and np.isfinite(dv_b).all()):
            self._refuse_imu(time, dtheta_b, dv_b)
        if not time[0] > self._latest_imu_time or np.any(np.diff(time) <= 0):
            raise ValueError(f"IMU time must increase strictly (got {float(time[0])!r} after "
                             f"{self._latest_imu_time!r})")
        if self._check_imu_units:
            dt = np.diff(time, prepend=self._latest_imu_time)
            if np.count_nonzero(np.abs(dtheta_b).max(axis=1) > MAX_PLAUSIBLE_RATE * dt):
                self._refuse_rate(time, dtheta_b, dt)
            if self._first_f is not None:
                n = UNIT_CHECK_SAMPLES - len(self._first_f)
                self._check_units(np.sqrt(np.einsum("ij,ij->i", dv_b[:n], dv_b[:n])) / dt[:n])
        self._raw.extend(time, dtheta_b, dv_b)
        self._latest_imu_time = float(time[-1])
        self._after_imu()

    @staticmethod
    def _refuse_imu(time, dtheta_b, dv_b):
        for name, values in (("time", time), ("dtheta_b", dtheta_b), ("dv_b", dv_b)):
            bad = ~np.isfinite(values.reshape(len(time), -1)).all(axis=1)
            if bad.any():
                k = int(np.argmax(bad))
                raise ValueError(f"IMU sample {k} (time {float(time[k])!r}): {name} is not "
                                 f"finite ({np.asarray(values[k]).tolist()})")

    def _check_units(self, f_norm):
        """The IMU file reader's units check on the pushed samples: the median specific force of
        the first UNIT_CHECK_SAMPLES lies within limits.PLAUSIBLE_SPECIFIC_FORCE (about 1 g for
        any vehicle on Earth; limits.specific_force_verdict, as the reader's); ValueError (the
        samples not taken) otherwise."""
        first = self._first_f + [float(f) for f in f_norm]
        if len(first) < UNIT_CHECK_SAMPLES:
            self._first_f = first
            return
        median = float(np.median(first))
        verdict = specific_force_verdict(median)
        if verdict is not None:
            raise ValueError(f"IMU samples 0-{UNIT_CHECK_SAMPLES - 1}: median specific force "
                             f"{median:.4g} m/s^2 is {verdict[0]}, wrong dv_b (or f_ib_b) "
                             f"units{verdict[1]}")
        self._first_f = None

    @staticmethod
    def _refuse_rate(time, dtheta_b, dt):
        rate = np.abs(dtheta_b) / dt[:, None]
        k, axis = np.unravel_index(int(np.argmax(rate)), rate.shape)
        raise ValueError(f"IMU sample {k} (time {float(time[k])!r}): dtheta_b[{axis}] is "
                         f"{float(dtheta_b[k, axis]):.4g} rad over {float(dt[k]):.4g} s, an "
                         f"angular rate of {float(rate[k, axis]):.4g} rad/s beyond "
                         f"{MAX_PLAUSIBLE_RATE:g} rad/s (deg instead of rad, or rates given as "
                         "increments?)")

    def _after_imu(self):
        if self._pending and self._pending[0][0] <= self._latest_imu_time + _TIME_EPS:
            self._process(self._due_stop())
        elif self._raw.end - self._next_raw >= MAX_CHUNK_SAMPLES:
            self._process()

    def push_gnss(self, fix: GnssObservation):
        """A GNSS fix (position and/or velocity of the antenna, [gnss] lever_arm): its parts
        become a GnssPosition and a GnssVelocity measurement, gated and recorded separately. A fix
        pushed twice is ignored the second time and counted once in self.duplicates."""
        self._push_fix(measurements_from(fix, self.frame, self.lever_arm_b,
                                         self.config.gnss_correlated_fraction,
                                         self.config.gnss_velocity_latency))

    def push_gnss_array(self, time, lat_deg=None, lon_deg=None, height=None, sigma_ned=None,
                        velocity_n=None, sigma_velocity_ned=None, index=None):
        """Many GNSS fixes at once (what push_gnss does for each, with the conversions done for
        all of them together): time (m,) s; lat_deg, lon_deg (deg), height (m) (m,) and
        sigma_ned (m, 3) m, or None for velocity-only fixes; velocity_n, sigma_velocity_ned
        (m, 3) m/s or None; index (m,) source rows. ValueError naming the field and fix for a
        value that is not finite or beyond its bound (measurements.gnss.check_fixes: those of
        the file reader), or a sigma <= 0."""
        time = np.asarray(time, float).ravel()
        m = len(time)
        if m == 0:
            return
        checks = [("time", time)]
        position = velocity = None
        if lat_deg is not None:
            position = (np.asarray(lat_deg, float).reshape(m), np.asarray(lon_deg, float).reshape(m),
                        np.asarray(height, float).reshape(m),
                        np.asarray(sigma_ned, float).reshape(m, 3))
            checks += zip(("lat_deg", "lon_deg", "height", "sigma_ned"), position)
        if velocity_n is not None:
            velocity = (np.asarray(velocity_n, float).reshape(m, 3),
                        np.asarray(sigma_velocity_ned, float).reshape(m, 3))
            checks += zip(("velocity_n", "sigma_velocity_ned"), velocity)
        check_fixes(time, checks)
        for parts in measurements_from_arrays(time, position, velocity, self.frame,
                                              self.lever_arm_b, index,
                                              self.config.gnss_correlated_fraction,
                                              self.config.gnss_velocity_latency):
            self._push_fix(parts)

    def _push_fix(self, parts):
        """Check, then queue, one fix's parts (push_gnss, push_gnss_array): all of them are
        checked before any is queued, and a fix whose every part was pushed before counts once
        in self.duplicates. A velocity that [gnss] velocity_latency puts before the navigation's
        start is left out (the fix itself is not before it)."""
        if self.config.gnss_velocity_latency != 0.0:
            parts = [m for m in parts
                     if m.kind != "gnss_velocity" or m.time >= self._t0 - _TIME_EPS]
        for m in parts:
            self._check(m)
        if parts and not self._push(parts):
            self.duplicates += 1

    def push_measurement(self, measurement):
        """Any measurement (measurements.base.Measurement), applied at measurement.time: now if
        the IMU data have reached it, else once they do; a measurement older than the IMU data
        (by up to max_latency s) makes the engine run again from before it. An exact duplicate of
        a measurement pushed before is ignored and counted (self.duplicates). ValueError for a
        measurement that is invalid (its validate()), too late, or before the start."""
        self._check(measurement)
        if not self._push([measurement]):
            self.duplicates += 1

    def _check(self, measurement):
        """ValueError for an invalid, too late or too early measurement (nothing is changed)."""
        validate = getattr(measurement, "validate", None)
        if validate is not None:
            validate()
        t = float(measurement.time)
        if not math.isfinite(t):
            raise ValueError(f"{measurement.kind} measurement: time must be finite, got {t!r}")
        if t < self._t0 - _TIME_EPS:
            raise ValueError(f"{measurement.kind} measurement at {t!r} is before the "
                             f"navigation's start ({self._t0!r})")
        late = self._latest_imu_time - t
        if late > self.max_latency + _TIME_EPS and fingerprint(measurement) not in self._fingerprints:
            raise ValueError(f"{measurement.kind} measurement at {t!r} is {late:.3f} s older than "
                             f"the IMU data, more than [filter] max_latency = {self.max_latency} s")

    def _push(self, measurements) -> bool:
        """Queue checked measurements (one fix's parts together) and run once for them: a re-run
        from before the earliest if the state has passed it, else the samples up to them if
        the IMU data reach them. False if every one is an exact duplicate."""
        entries = []
        for measurement in measurements:
            key = fingerprint(measurement)
            if key in self._fingerprints:
                continue
            t = float(measurement.time)
            self._fingerprints[key] = t
            self._seq += 1
            entries.append((t, self._seq, measurement))
        if not entries:
            return False
        t = min(e[0] for e in entries)
        if t < self._state.time - _TIME_EPS or (t <= self._state.time + _TIME_EPS
                                                 and self._applied_at(self._state.time)):
            self._rerun_from_before(t, entries)
            return True
        for entry in entries:
            bisect.insort(self._pending, entry, key=lambda e: (e[0], e[1]))
        if t <= self._latest_imu_time + _TIME_EPS:
            self._process(self._due_stop())
        return True

    def _due_stop(self):
        """The global index one past the sample that reaches the last pending measurement the
        pushed samples reach (self._next_raw if none is due). Samples after it wait for what
        needs them: a measurement pushed late for them then needs no re-run."""
        k = bisect.bisect_right(self._pending, self._latest_imu_time + _TIME_EPS,
                                key=lambda e: e[0])
        return self._next_raw if k == 0 else self._stop_after(self._pending[k - 1][0])

    def _stop_after(self, t):
        """The global index one past the first pushed sample at or after time t (s), or one
        past the last sample if none is."""
        times = self._raw.times(self._next_raw, self._raw.end)
        j = int(np.searchsorted(times, t - _TIME_EPS, side="left"))
        return min(self._next_raw + j + 1, self._raw.end)

    def _applied_at(self, t):
        """Whether a measurement at time t has been applied already (a late one then joins it)."""
        return bool(self._history) and abs(self._history[-1][0] - t) <= _TIME_EPS

    # ---------------------------------------------------------------- checkpoints and re-runs
    def _snapshot(self, initial=False) -> _Checkpoint:
        sd = self.strapdown
        prev = (None if sd.prev_dtheta_b is None else sd.prev_dtheta_b.copy(),
                None if sd.prev_dv_b is None else sd.prev_dv_b.copy())
        return _Checkpoint(
            time=self._state.time, initial=initial, raw_index=self._next_raw,
            raw_prev_time=self._raw_prev_time, state=self._state.copy(), P=self.filter.P.copy(),
            t_cov=self._t_cov, open=self._open.copy(), prev_increments=prev, gravity=sd._gravity,
            relin_block=self._relin_block,
            output_slot=self._output_slot, intervals=self._intervals.copy(),
            gate=self.gate.snapshot(), recoveries=self.recoveries, n_updates=len(self.updates),
            n_gaps=len(self.gaps), pending_gaps=list(self._pending_gaps),
            aux_time=self._aux_time, rates=self._rates, n_log=len(self._log))

    def _restore(self, c: _Checkpoint):
        self._next_raw, self._raw_prev_time = c.raw_index, c.raw_prev_time
        self._state = c.state.copy()
        self.filter.P = c.P
        self._t_cov, self._open = c.t_cov, c.open.copy()
        sd = self.strapdown
        sd.prev_dtheta_b, sd.prev_dv_b = (None if v is None else v.copy() for v in c.prev_increments)
        sd._gravity = c.gravity
        self._relin_block, self._output_slot = c.relin_block, c.output_slot
        self._intervals = c.intervals.copy()
        self.gate.restore(c.gate)
        self.recoveries = c.recoveries
        del self.updates[c.n_updates:]
        self.numerical_refusals = [r for r in self.numerical_refusals if r[0] <= c.time]
        del self.gaps[c.n_gaps:]
        self._pending_gaps = list(c.pending_gaps)
        self._aux_time, self._rates = c.aux_time, c.rates
        del self._log[c.n_log:]
        if self.recorder is not None:
            self.recorder.truncate_after(c.time)       # rows of samples mechanized after c
            self.recorder.unfill_after(c.t_cov)        # rows whose interval had not closed at c
        self._relinearized()

    def _rerun_from_before(self, t, entries):
        """Restore the latest checkpoint before t, queue every measurement applied since it
        again (with the new entries) and process the IMU samples from there up to them."""
        k = len(self._checkpoints) - 1
        while k > 0 and not self._checkpoints[k].time < t - _TIME_EPS:
            k -= 1
        c = self._checkpoints[k]
        if not (c.time < t - _TIME_EPS or c.initial):
            raise ValueError(f"measurement at {t!r}: no saved state before it (too late)")
        del self._checkpoints[k + 1:]
        self._restore(c)
        # measurements the checkpoint has not applied: those after it (at the initial one,
        # also those at the start time itself, which are applied after it is taken)
        applied_until = c.time - _TIME_EPS if c.initial else c.time + _TIME_EPS
        again = [e for e in self._history if e[0] > applied_until]
        self._history = [e for e in self._history if e[0] <= applied_until]
        self._pending = sorted(self._pending + again + entries, key=lambda e: (e[0], e[1]))
        self._process_in_steps(self._due_stop())

    def _process_in_steps(self, stop):
        """_process the samples up to global index `stop` in steps of the checkpoint spacing,
        so that a re-run leaves checkpoints behind it as the first run did. In one step every
        checkpoint after the restored one would be gone, and the next late measurement would
        re-run from that one again, over a span that grows with every measurement."""
        while self._next_raw < stop:
            step = int(np.searchsorted(self._raw.times(self._next_raw, stop),
                                       self._state.time + self._checkpoint_spacing,
                                       side="right"))
            self._process(self._next_raw + max(step, 1))
        self._process(stop)

    def _prune(self):
        """Forget what no re-run can need: checkpoints, history and raw samples older than the
        latest checkpoint that is more than max_latency behind the IMU data."""
        horizon = self._latest_imu_time - self.max_latency - _TIME_EPS
        keep_from = 0
        for k, c in enumerate(self._checkpoints):
            if c.time <= horizon:
                keep_from = k
        if keep_from:
            del self._checkpoints[:keep_from]
        oldest = self._checkpoints[0]
        if not oldest.initial:
            cut = bisect.bisect_right(self._history, oldest.time + _TIME_EPS, key=lambda e: e[0])
            del self._history[:cut]
            self._raw.drop_before(oldest.raw_index - imu_stream.RATE_MEMORY - 1)
        if len(self._fingerprints) > 64:
            self._fingerprints = {k: v for k, v in self._fingerprints.items()
                                  if v >= oldest.time - self.max_latency - 1.0}

    # ---------------------------------------------------------------- processing
    def flush(self):
        """Process every pushed IMU sample (and the measurements they reach)."""
        self._process()

    def finish(self):
        """End of the input: process everything, close the last covariance interval at the
        state's time, and make every recorded row and log event final."""
        self._process()
        self._close_open()
        self._finished = True
        self._emit_log()

    def _process(self, stop=None):
        """Mechanize the pushed samples up to global index `stop` (all of them by default) and
        apply the measurements they reach; a checkpoint first, if the last is spacing old."""
        stop = self._raw.end if stop is None else stop
        if self._next_raw == stop:
            self._apply_due()
            return
        if self._state.time - self._checkpoints[-1].time >= self._checkpoint_spacing:
            self._prune()
            self._checkpoints.append(self._snapshot())
        rows = self._raw.rows(self._next_raw, stop)
        first_index = self._next_raw
        self._next_raw = stop
        time, dtheta, dv = rows[:, 0], rows[:, 1:4], rows[:, 4:7]
        dt_raw = _steps(self._raw_prev_time, time)
        self._raw_prev_time = float(time[-1])
        nominal = self._intervals.nominal(dt_raw, first_index)
        state_time = self._state.time
        if time[0] - dt_raw[0] < state_time - _TIME_EPS:
            # samples before the start are skipped; one straddling it is cut to its part after
            after = time > state_time + _TIME_EPS
            if not after.any():
                return
            k = int(np.argmax(after))
            fraction = (time[k] - state_time) / dt_raw[k]
            time, dtheta, dv = time[k:], dtheta[k:].copy(), dv[k:].copy()
            dtheta[0] *= fraction
            dv[0] *= fraction
            dt_raw, nominal = dt_raw[k:].copy(), nominal[k:].copy()
            nominal[0] = math.nan          # a cut interval is no gap
        def history():          # the samples before these, for a gap's rate scatter
            h = self._raw.rows(max(self._raw.first, first_index - imu_stream.RATE_MEMORY - 1),
                               first_index)
            return h[1:, 1:4], h[1:, 4:7], np.diff(h[:, 0])

        time, dtheta, dv, keep, gaps, gap_ends = imu_stream.bridge_gaps(
            time, dtheta, dv, dt_raw, nominal, history)
        for gap in gaps:
            self.gaps.append((gap.start, gap.end))
        self._pending_gaps.extend(gaps)
        keep &= self._output_mask(time)
        self._run(time, dtheta, dv, keep, gap_ends)
        self._emit_log()

    def _run(self, time, dtheta, dv, keep, gap_ends):
        """Mechanize samples (time (n,), increments (n, 3)) through every event among them, in
        time order: a measurement (at a sample, or inside one, which is split there), a bridged
        gap's end (P widened), a gravity relinearization, the chunk size limit. Every event but
        the chunk limit ends a covariance interval."""
        self._apply_due()
        relin = np.floor((time - self._t0) / GRAVITY_RELINEARIZE_TIME + 1e-9)
        relin_at = np.flatnonzero(_steps(self._relin_block, relin) > 0)    # first sample of each
        i, n, g, r = 0, len(time), 0, 0
        split_rate = None          # the rate before a sample split at a measurement (_vibration)
        while i < n:
            while g < len(gap_ends) and gap_ends[g] < i:
                g += 1
            while r < len(relin_at) and relin_at[r] < i:
                r += 1
            end = min(n, i + MAX_CHUNK_SAMPLES)
            if g < len(gap_ends):
                end = min(end, gap_ends[g] + 1)
            if r < len(relin_at):
                end = min(end, relin_at[r] + 1)
            event = ((g < len(gap_ends) and gap_ends[g] == end - 1)
                     or (r < len(relin_at) and relin_at[r] == end - 1))
            t_meas = self._pending[0][0] if self._pending else math.inf
            j = int(np.searchsorted(time, t_meas - _TIME_EPS, side="left"))
            if j < end:
                if abs(time[j] - t_meas) <= _TIME_EPS:
                    end, event = j + 1, True    # the measurement is at a sample: run through it
                else:                           # inside sample j: split it at the measurement
                    prior = time[j - 1] if j > i else self._state.time
                    fraction = (t_meas - prior) / (time[j] - prior)
                    rate_before = self._mechanize(
                        np.concatenate((time[i:j], [t_meas])),
                        np.concatenate((dtheta[i:j], dtheta[j:j + 1] * fraction)),
                        np.concatenate((dv[i:j], dv[j:j + 1] * fraction)),
                        np.concatenate((keep[i:j], [False])), close_at_end=True,
                        previous_rate=split_rate)
                    split_rate = rate_before
                    dtheta[j] *= 1.0 - fraction
                    dv[j] *= 1.0 - fraction
                    i = j
                    self._apply_due()
                    continue
            self._mechanize(time[i:end], dtheta[i:end], dv[i:end], keep[i:end],
                            close_at_end=event, previous_rate=split_rate)
            split_rate = None
            i = end
            if g < len(gap_ends) and gap_ends[g] == end - 1:
                self._inflate_for_gap(self._pending_gaps.pop(0))
            if relin[end - 1] > self._relin_block:
                self._relin_block = int(relin[end - 1])
                self.strapdown._gravity = self.strapdown.gravity_linearization(self._state.r_tb_t)
                self._relinearized()
            self._apply_due()

    def _interval_ends(self, time):
        """Indices of the samples that end a covariance interval: the first sample at or past
        covariance_interval after the previous interval's end (the open interval's start)."""
        ends, t_ref, lo = [], self._open.t_start, 0
        step = self._interval * (1.0 - 1e-9)
        if not time[-1] >= t_ref + step:          # no interval ends here (most fixes' chunks)
            return ends
        while True:
            k = lo + int(np.searchsorted(time[lo:], t_ref + step))
            if k >= len(time):
                return ends
            ends.append(k)
            t_ref, lo = time[k], k + 1

    def _relinearized(self):
        """Keep the constant parts of F and G for the current gravity linearization; without
        scale factors G Q G^T does not depend on the attitude (C q I C^T = q I, each sensor's
        white noise being the same on its three axes), so it is kept whole (_G_iso, _q_iso:
        G Q G^T = _G_iso diag(_q_iso) _G_iso^T)."""
        self._F0 = em.constant_part(self.layout, self.strapdown.omega_ie_t, self.strapdown._gravity[2])
        self._G0 = em.noise_constant_part(self.layout)
        if not self.layout.motion_coupled:
            G = em.noise_matrices(self.layout, np.eye(3)[None], constant=self._G0)[0]
            GQG = (G * self._q_diag) @ G.T
            assert np.count_nonzero(GQG - np.diag(np.diag(GQG))) == 0
            self._G_iso, self._q_iso = np.eye(self.layout.n), np.diag(GQG).copy()
            self._G_iso_kept = None

    def _mechanize(self, time, dtheta_b, dv_b, keep, close_at_end=False, previous_rate=None):
        """Mechanize consecutive samples from the state, record their rows, add them to the open
        covariance interval and propagate P over every interval that ends among them (with
        close_at_end, the last sample ends one too), in one composed step. Returns the rate of
        the sample before the last one (for a sample split at a measurement, whose second part
        takes it as `previous_rate`: its rate change is the whole sample's, _vibration)."""
        state = self._state
        chunk = self.strapdown.mechanize(state, time, dtheta_b, dv_b, self.strapdown._gravity)
        self._state = end_state(state, chunk)
        if previous_rate is None:
            previous_rate = self._rates[0]
        rate_before_last = chunk.omega_ib_b[-2] if len(time) > 1 else previous_rate
        self._rates = (chunk.omega_ib_b[-1], chunk.f_ib_b[-1])
        kept = np.count_nonzero(keep)      # (ndarray.any costs 3x as much: every fix passes here)
        if self.recorder is not None and kept:
            self.recorder.add(time[keep], chunk.C_b_t[keep], chunk.v_tb_t[keep],
                              chunk.r_tb_t[keep], state.b_a, state.b_g, state.s_a, state.s_g,
                              state.m_a, state.m_g, self.gate.hold_for_reanchor)
        if self._epoch_log is not None and kept:
            self._log_rows(time[keep], chunk.C_b_t[keep], chunk.v_tb_t[keep],
                           chunk.r_tb_t[keep], state)
        dt = _steps(state.time, time)
        vib = None
        if self._vibration_gain2:
            # the navigation's first sample has no sample before it: no rate change
            first = state.time == self._t0
            vib = self._vibration(chunk.omega_ib_b[0] if first else previous_rate,
                                  chunk.omega_ib_b, dt)
        ends = self._interval_ends(time)
        if close_at_end and (not ends or ends[-1] != len(time) - 1):
            ends.append(len(time) - 1)
        ends = np.array(ends, dtype=np.intp)
        op = self._open
        scale_factors = self.layout.motion_coupled          # F needs the body-frame f, omega
        if ends.size == 0 or (ends.size == 1 and ends[0] == len(time) - 1):
            # every sample joins the open interval; the last one may close it (a measurement
            # epoch), its length then taken from its ends like the intervals below
            op.T += float(time[-1] - state.time)
            op.dv_t = op.dv_t + chunk.dv_t.sum(axis=0)
            op.C_dt = op.C_dt + dt.dot(chunk.C_b_t.reshape(-1, 9)).reshape(3, 3)
            if scale_factors:
                op.f_dt, op.w_dt = op.f_dt + dt @ chunk.f_ib_b, op.w_dt + dt @ chunk.omega_ib_b
            if vib is not None:
                op.vib_dt += float(vib.sum())
            if ends.size:
                op.T = float(time[-1] - op.t_start)
                self._close_open()
            return rate_before_last
        C_dt = chunk.C_b_t * dt[:, None, None]
        f_dt = chunk.f_ib_b * dt[:, None] if scale_factors else None
        w_dt = chunk.omega_ib_b * dt[:, None] if scale_factors else None
        starts = np.concatenate(([0], ends[:-1] + 1))
        upto = int(ends[-1]) + 1
        dv_k = np.add.reduceat(chunk.dv_t[:upto], starts, axis=0)
        C_k = np.add.reduceat(C_dt[:upto], starts, axis=0)
        t_end = time[ends]
        T = _steps(op.t_start, t_end)
        dv_k[0] += op.dv_t
        C_k[0] += op.C_dt
        if scale_factors:
            f_k = np.add.reduceat(f_dt[:upto], starts, axis=0)
            w_k = np.add.reduceat(w_dt[:upto], starts, axis=0)
            f_k[0] += op.f_dt
            w_k[0] += op.w_dt
        else:
            f_k = w_k = None
        vib_k = None
        if vib is not None:
            vib_k = np.add.reduceat(vib[:upto], starts)
            vib_k[0] += op.vib_dt
        self._propagate(t_end, T, dv_k, C_k, f_k, w_k, state, vib_k)
        rest = slice(upto, None)
        self._open = _OpenInterval(
            float(t_end[-1]), float(time[-1] - t_end[-1]), chunk.dv_t[rest].sum(axis=0),
            C_dt[rest].sum(axis=0), None if f_dt is None else f_dt[rest].sum(axis=0),
            None if w_dt is None else w_dt[rest].sum(axis=0),
            0.0 if vib is None else float(vib[rest].sum()))
        return rate_before_last

    @staticmethod
    def _vibration(previous_rate, omega_ib_b, dt):
        """Each sample's |omega_k - omega_(k-1)|^2 / 2 dt_k ((rad/s)^2 s): omega_ib_b (n, 3) the
        corrected rates of the samples, previous_rate (3,) the one before them, dt (n,) s. Summed
        over an interval and divided by its length, the squared vibration v^2 (for white rate
        noise of 1-sigma sigma per axis, 3 sigma^2)."""
        step = np.diff(omega_ib_b, axis=0, prepend=np.asarray(previous_rate, float)[None])
        return 0.5 * np.einsum("ij,ij->i", step, step) * dt

    def _log_rows(self, time, C_b_t, v_tb_t, r_tb_t, state):
        """The solution epochs just mechanized, for the epoch log: their time and nominal
        C_b_t, v_tb_t, r_tb_t (before any update at their time) and the biases (and scale
        factors) they were mechanized with. Keyed by the last row's time, so that every event
        the log has handed out is at or before the latest key handed out (_emit_log)."""
        event = {"type": "rows", "time": time, "C_b_t": C_b_t, "v_tb_t": v_tb_t,
                 "r_tb_t": r_tb_t, "b_a": state.b_a.copy(), "b_g": state.b_g.copy()}
        if self.layout.scale_factors:
            event["s_a"], event["s_g"] = state.s_a.copy(), state.s_g.copy()
        for block in self.layout.misalignment_blocks:
            event[block] = getattr(state, block).copy()
        self._log_event(float(time[-1]), event)

    def _close_open(self):
        """End the open covariance interval at the state's time (a measurement epoch, a gap's
        end, the end of the input)."""
        op = self._open
        if op.T <= 0.0:
            return
        one = lambda v: v[None]
        self._propagate(np.array([self._state.time]), np.array([op.T]), one(op.dv_t),
                        one(op.C_dt), one(op.f_dt), one(op.w_dt), self._state,
                        self._open_vibration(op))
        self._open = _OpenInterval(self._state.time)

    def _open_vibration(self, op):
        """The open interval's vib_dt as the one-interval array _interval_matrices takes, or
        None without [imu] gyro_arw_per_vibration."""
        return np.array([op.vib_dt]) if self._vibration_gain2 else None

    def _interval_matrices(self, T, dv_t, C_dt, f_dt, w_dt, state, vib_dt=None):
        """(Phi_0k, Q_0k) composed over consecutive intervals of lengths T (m,) from the sums
        of _OpenInterval: F from the mean specific force and the mean attitude. With vib_dt (m,)
        ([imu] gyro_arw_per_vibration) the gyro white-noise PSD of each interval is
        q_g + gain^2 vib_dt / T: without scale factors or misalignment G Q G^T stays diagonal
        (_G_iso), the attitude rows' PSD that figure for one interval, or 1 with G's attitude
        diagonal its square root for several; otherwise the general G's gyro white-noise
        columns are scaled by that square root (their PSD 1)."""
        layout = self.layout
        q_gyro = (None if vib_dt is None
                  else self._q_diag[em.W_G][0] + self._vibration_gain2 * vib_dt * (1.0 / T))
        if not layout.motion_coupled:
            q_iso = self._q_iso
            if q_gyro is not None:
                q_iso = q_iso.copy()
                q_iso[em.PSI] = q_gyro[0] if len(T) == 1 else 1.0
        if len(T) == 1 and not layout.motion_coupled:
            # one interval (every measurement epoch): F from its constant part and the sums
            # (system_matrices' equations) and G Q G^T = diag(q_iso), in one kernel call
            n = layout.n
            Phi_0, Q_0 = np.empty((1, n, n)), np.empty((1, n, n))
            kernels.interval(n, self._F0, dv_t[0], C_dt[0], float(T[0]), q_iso, Phi_0[0],
                             Q_0[0])
            return Phi_0, Q_0
        inv_T = 1.0 / T
        f_ib_t = dv_t * inv_T[:, None]
        C = C_dt * inv_T[:, None, None]
        C = C @ (_HALF_THREE_I - 0.5 * np.swapaxes(C, 1, 2) @ C)     # orthonormalized mean
        if layout.motion_coupled:
            F = em.system_matrices(layout, C, f_ib_t, None, None, f_dt * inv_T[:, None],
                                   w_dt * inv_T[:, None], state.s_a, state.s_g, constant=self._F0,
                                   m_a=state.m_a, m_g=state.m_g)
            G = em.noise_matrices(layout, C, state.s_a, state.s_g, constant=self._G0,
                                  m_a=state.m_a, m_g=state.m_g)
            q = self._q_diag
            if q_gyro is not None:
                q = q.copy()
                q[em.W_G] = 1.0
                G[:, :, em.W_G] *= np.sqrt(q_gyro)[:, None, None]
            return em.discretize_composed(F, G, q, T)
        F = em.system_matrices(layout, C, f_ib_t, None, None, constant=self._F0)
        G = self._G_iso_stack(len(T))
        if q_gyro is not None:
            G = G.copy()
            root = np.sqrt(q_gyro)
            for i in range(3):
                G[:, i, i] = root
        return em.discretize_composed(F, G, q_iso, T)

    def _G_iso_stack(self, m):
        """_G_iso repeated m times (m, n, n), contiguous: a prefix of a kept stack, grown by
        doubling (discretize_composed would otherwise copy a broadcast G at every call)."""
        stack = self._G_iso_kept
        if stack is None or len(stack) < m:
            grown = max(m, 16 if stack is None else 2 * len(stack))
            stack = self._G_iso_kept = np.repeat(self._G_iso[None], grown, axis=0)
        return stack[:m]

    def _propagate(self, t_end, T, dv_t, C_dt, f_dt, w_dt, state, vib_dt=None):
        """P over consecutive complete intervals ending at t_end (m,): one composed predict, the
        covariance of the rows inside them, the log event."""
        Phi_0, Q_0 = self._interval_matrices(T, dv_t, C_dt, f_dt, w_dt, state, vib_dt)
        Q_0 = self._scaled_Q(Q_0)
        P0 = self.filter.P
        if self._epoch_log is not None:
            self._log_event(float(t_end[-1]), {
                "type": "propagate", "start": self._t_cov, "times": t_end.copy(), "Phi": Phi_0,
                "Q": Q_0, "P_start": P0.copy()})
        self.filter.predict(Phi_0[-1], Q_0[-1])
        if self.recorder is not None:
            index = self._compact_index
            ends = self.filter.P.ravel()[index][None]      # P at the last end: the filter's
            if len(T) > 1:                                 # at the others: Phi_0k P0 Phi_0k^T + Q_0k
                P_k = Phi_0[:-1] @ P0 @ np.swapaxes(Phi_0[:-1], 1, 2) + Q_0[:-1]
                P_k = 0.5 * (P_k + np.swapaxes(P_k, 1, 2))
                ends = np.vstack((P_k.reshape(len(T) - 1, -1)[:, index], ends))
            self.recorder.fill(self._t_cov, P0.ravel()[index], t_end, ends)
        self._t_cov = float(t_end[-1])

    def _covariance_now(self):
        """P at the state's time: the committed P propagated over the open interval (a copy)."""
        op = self._open
        if op.T <= 0.0:
            return self.filter.P.copy()
        one = lambda v: v[None]
        Phi_0, Q_0 = self._interval_matrices(np.array([op.T]), one(op.dv_t), one(op.C_dt),
                                             one(op.f_dt), one(op.w_dt), self._state,
                                             self._open_vibration(op))
        P = Phi_0[0] @ self.filter.P @ Phi_0[0].T + self._scaled_Q(Q_0)[0]
        return 0.5 * (P + P.T)

    def _scaled_Q(self, Q):
        """Q (m, n, n) with the IMU's states' block times the learnt process-noise scale
        (adaptive.py; the augmented states, e.g. the fixes' correlated error, keep theirs)."""
        alpha = self.gate.scales.alpha
        if alpha == 1.0:
            return Q
        Q = Q.copy()
        ns = self.layout.n_sensor
        Q[:, :ns, :ns] *= alpha
        return Q

    def _inflate_for_gap(self, gap: imu_stream.Gap):
        """Add a bridged gap's constant-rate uncertainty to P at its end: psi by sigma_omega T,
        v by sigma_f T, r by sigma_f T^2 / 2 (body axes, rotated to t)."""
        T = gap.length
        # the rate scatter before the gap, or at least the change the vehicle's dynamics allow
        # over it (the bridge holds one rate: its angle error grows as accel T^2 / 2)
        omega_T = np.maximum(gap.omega_std, imu_stream.ANGULAR_ACCEL_ALLOWANCE * T / 2.0) * T
        f_T = np.maximum(gap.f_std, imu_stream.JERK_ALLOWANCE * T / 2.0) * T
        C = self._state.C_b_t
        P = self.filter.P.copy()
        P[em.PSI, em.PSI] += (C * omega_T ** 2) @ C.T
        P[em.VEL, em.VEL] += (C * f_T ** 2) @ C.T
        P[em.POS, em.POS] += (C * (f_T * T / 2.0) ** 2) @ C.T
        self.filter.P = P
        if T > self.config.max_imu_gap:
            # past [imu] max_gap the bridge is not trusted: the fixes from here on are held
            # until they show where the INS is (a re-anchor, reanchor.py), the yaw with them;
            # those held inside the gap judged the bridge, not the INS, and are forgotten
            self.gate.hold_for_reanchor = True
            self.gate.track.restart()
        if self._epoch_log is not None:
            self._log_event(self._t_cov, {"type": "widen", "time": self._t_cov,
                                          "reason": "imu_gap", "P": P.copy()})

    def _output_mask(self, time):
        """Which epochs to record: all, or with output_interval the first epoch at or after
        each multiple of the interval (counted from the navigation's start)."""
        if self.output_interval is None:
            return np.ones(len(time), bool)
        slot = np.floor((time - self._t0) / self.output_interval + 1e-9)
        keep = _steps(self._output_slot, slot) > 0
        self._output_slot = max(self._output_slot, float(slot[-1]))
        return keep

    # ---------------------------------------------------------------- measurement updates
    def _apply_due(self):
        """Apply the pending measurements at the state's time (one epoch, one filter update)."""
        t_state = self._state.time
        if not self._pending or self._pending[0][0] > t_state + _TIME_EPS:
            return
        batch = []
        while self._pending and self._pending[0][0] <= t_state + _TIME_EPS:
            batch.append(self._pending.pop(0))
        self._close_open()
        self._update_safely([e[2] for e in batch])
        self._history.extend(batch)
        if self.recorder is not None:
            self.recorder.replace_last(self._state, self.filter.P.ravel()[self._compact_index],
                                       self.gate.hold_for_reanchor)

    def _update_safely(self, measurements):
        """_update, or where it fails numerically (a singular innovation covariance, a
        non-finite state or P after it) the state, P, the gate's memory and the logs as they
        were before it, each measurement recorded as refused (nis nan) and the reason kept in
        `numerical_refusals` (time, kind, reason): the run goes on without them."""
        saved = (self._state, self.filter.P.copy(), self.gate.snapshot(), len(self.updates),
                 len(self._log), self.recoveries, self._aux_time)
        try:
            self._update(measurements)
            s = self._state
            if not (np.isfinite(self.filter.P).all() and np.isfinite(s.C_b_t).all()
                    and np.isfinite(s.v_tb_t).all() and np.isfinite(s.r_tb_t).all()):
                raise np.linalg.LinAlgError("the update gave a non-finite state or covariance")
        except np.linalg.LinAlgError as error:
            (self._state, P, gate, n_updates, n_log, self.recoveries,
             self._aux_time) = saved
            self.filter.P = P
            self.gate.restore(gate)
            del self.updates[n_updates:]
            del self._log[n_log:]
            t = self._state.time
            for m in measurements:
                size = getattr(m, "size", 3)
                self.updates.append(t, getattr(m, "index", -1), math.nan, size,
                                    np.full(size, math.nan), False, False, 1.0,
                                    getattr(m, "kind", ""), self.gate.scales.alpha, 1.0)
                self.numerical_refusals.append((t, getattr(m, "kind", ""), str(error)))

    def _aux_now(self, t):
        """The augmented states' nominal values at t (Gauss-Markov means decay as exp(-dt/tau))."""
        aux = self._state.aux
        if not aux or t == self._aux_time:
            return aux
        dt = t - self._aux_time
        return {a.name: aux[a.name] * math.exp(-dt * a.decay_rate) for a in self.layout.augmented}

    def _update(self, measurements):
        """Gate each measurement of one epoch on its own NIS (all on the prior P, R scaled by
        the learnt noise scale), learn the scales from every innovation, accepted or not,
        down-weight the large accepted ones (robust update), re-anchor on the fixes when they
        agree with each other but not with the INS (reanchor.py), apply the accepted ones
        together in one filterpy update and feed the estimate back."""
        t = self._state.time
        state = self._state if not self._state.aux else self._state.with_aux(self._aux_now(t))
        layout = self.layout
        ctx = ImuContext(t, state.C_b_t, self._rates[0], self._rates[1], self.strapdown.omega_ie_t,
                         self.frame, layout)
        parts = []
        for m in measurements:
            dz, H, R = m.innovation(state, ctx)
            parts.append((m, np.asarray(dz, float).ravel(), padded(H, layout.n),
                          np.asarray(R, float)))
        H_all = parts[0][2] if len(parts) == 1 else np.concatenate([p[2] for p in parts])
        P = self.filter.P
        HPHt = H_all.dot(P).dot(H_all.T)
        gate = self.gate
        scales = gate.scales
        # inside a bridged IMU gap (its end not reached yet) the INS is the bridge: a fix there
        # teaches the noise scales nothing, and past [imu] max_gap it is held for the re-anchor
        in_gap = any(g.start < t <= g.end + _TIME_EPS for g in self._pending_gaps)
        if in_gap and any(g.length > self.config.max_imu_gap and g.start < t
                          for g in self._pending_gaps) and not gate.hold_for_reanchor:
            gate.hold_for_reanchor = True
            gate.track.restart()
        outcomes, row = [], 0
        for m, dz, H, R in parts:
            kind, dof = m.kind, dz.size
            S = HPHt[row:row + dof, row:row + dof] + R
            row += dof
            ratio = gate.ratio(kind)
            scale = gate.noise_scale(kind)
            if all(map(math.isfinite, dz.tolist())):       # (np.isfinite().all(): 4x)
                nis_file = float(dz.dot(solve(S, dz)))
                if scale != 1.0:
                    S = S + (scale - 1.0) * R
                nis = nis_file if scale == 1.0 else float(dz.dot(solve(S, dz)))
                if gate.hold_for_reanchor and kind in _GNSS_KINDS:
                    decision = REJECT                       # held until the re-anchor
                else:
                    decision = gate.decide(kind, t, nis, dof, nis_file, ratio,
                                           getattr(m, "gated", True), hasattr(m, "widen"))
            else:
                nis_file = nis = math.nan
                decision = REJECT
            outcomes.append([m, dz, H, R if scale == 1.0 else R * scale, S, nis, decision,
                             scale, 1.0])
        alpha_before = scales.alpha
        verdict, position = self._follow_track(outcomes, state)
        if verdict == REANCHOR and in_gap:
            verdict = None                  # the INS is still the bridge: no anchor yet
        for m, dz, H, R, S, nis, decision, scale, _ in outcomes:
            learnable = not in_gap and not (gate.hold_for_reanchor and m.kind in _GNSS_KINDS) \
                and not (m.kind == "gnss_position" and gate.track.broken)
            scales.learn(m.kind, t, dz, S, nis, decision != REJECT, learnable)
        if scales.alpha > alpha_before:
            # Q's scale grew: so does the IMU states' P at once, by the root of the factor (the
            # steady state's order), so that S answers now and the scale does not overshoot
            P = P.copy()
            ns = layout.n_sensor
            P[:ns, :ns] *= math.sqrt(scales.alpha / alpha_before)
            if self._epoch_log is not None:
                self._log_event(t, {"type": "widen", "time": t, "reason": "process_noise",
                                    "P": P.copy()})
        extra = []
        if verdict == REANCHOR:
            P = self._reanchor(P, outcomes, position, extra)
        for o in outcomes:
            m, dz, H, R, S, nis, decision, scale, _ = o
            if decision == ACCEPT and self._robust and nis > huber_limit(dz.size):
                o[8] = math.sqrt(huber_limit(dz.size) / nis)     # Huber: R / weight
            self.updates.append(t, getattr(m, "index", -1), nis, dz.size, dz,
                                decision != REJECT, decision == RECOVER, scale, m.kind,
                                scales.alpha, o[8])
            if decision == RECOVER and verdict != REANCHOR:
                P = m.widen(P, dz, layout)
                self.recoveries += 1
                if self._epoch_log is not None:
                    self._log_event(t, {"type": "widen", "time": t, "reason": "gate_recovery",
                                        "kind": m.kind, "P": np.array(P, float)})
        used = [(o[1], o[2], o[3] if o[8] == 1.0 else o[3] / o[8]) for o in outcomes
                if o[6] != REJECT] + extra
        if P is not self.filter.P:       # widened (Q's scale, a recovery, a re-anchor)
            self.filter.P = P
        if not used:
            return
        if len(used) == len(parts) and all(o[2] is p[2] for o, p in zip(outcomes, parts)):
            H = H_all
            dz = used[0][0] if len(used) == 1 else np.concatenate([u[0] for u in used])
        else:
            dz = np.concatenate([u[0] for u in used])
            H = np.concatenate([u[1] for u in used])
        if len(used) == 1:
            R = used[0][2]
        else:
            R = np.zeros((dz.size, dz.size))
            k = 0
            for u in used:
                size = u[0].size
                R[k:k + size, k:k + size] = u[2]
                k += size
        P_prior = self.filter.P.copy() if self._epoch_log is not None else None
        dx = self.filter.update(dz, H, R)
        self._state = state.corrected(dx, layout)
        self._aux_time = t
        if position is not None and position.v_ins is not None:
            position.v_ins_post = self._state.v_tb_t
        velocity = gate.track.last_velocity
        if velocity is not None and velocity.time == t:     # made by this epoch
            velocity.v_ins_post = self._state.v_tb_t
        if self._epoch_log is not None:
            self._log_event(t, {"type": "update", "time": t, "P_prior": P_prior,
                                "P_post": self.filter.P.copy(), "dx": dx, "dz": dz, "H": H,
                                "R": R})

    def _follow_track(self, outcomes, state):
        """Add this epoch's GNSS fix to the fixes' own track (reanchor.FixTrack): the position
        part with the velocity part of the same fix (kept from its own, earlier epoch when
        [gnss] velocity_latency applies it there). Returns (the track's verdict or None, the
        position part's TrackFix or None)."""
        track = self.gate.track
        position = None
        for m, dz, H, R, S, nis, decision, scale, _ in outcomes:
            if m.kind == "gnss_velocity":
                track.last_velocity = TrackFix(m.time, v=m.v_ta_t, Rv=R, v_ins=state.v_tb_t,
                                               index=m.index)
            elif m.kind == "gnss_position":
                position = (m, dz, R, decision)
        if position is None:
            return None, None
        m, dz, R, decision = position
        fix = TrackFix(m.time, p=m.r_ta_t, Rp=R if m.L_correlated is None
                       else R + m.L_correlated @ m.L_correlated.T, dz_p=dz, index=m.index)
        v = track.last_velocity
        if v is not None and (v.index == m.index if m.index >= 0
                              else abs(v.time + self.config.gnss_velocity_latency - m.time)
                              < 1e-6):
            fix.v, fix.Rv, fix.v_ins, fix.v_ins_post = v.v, v.Rv, v.v_ins, v.v_ins_post
        if decision != REJECT:
            track.accepted(fix)
            return None, fix
        return track.rejected(fix, self.gate.hold_for_reanchor), fix

    def _reanchor(self, P, outcomes, fix, extra):
        """The re-anchor (reanchor.py): P widened, the epoch's GNSS parts accepted (as
        recoveries), a yaw pseudo-measurement appended to `extra` where the run shows the yaw;
        the gate's memory of the run forgotten. Returns the widened P."""
        gate = self.gate
        velocity = next(((o[1], o[3]) for o in outcomes if o[0].kind == "gnss_velocity"), None)
        run = gate.track.run
        P = reanchor_covariance(P, self._prior_variance, fix, run, velocity)
        attitude = attitude_from_velocity_changes(run)
        shown = attitude is not None and attitude[2][2] and attitude[1][2] <= HOLD_YAW_STD
        holding = gate.hold_for_reanchor and not shown \
            and run[-1].time - run[0].time < HOLD_SETTLE
        if holding:
            # the attitude stays as it is while held: the fixes do not move it through the
            # lever arm's attitude terms, so the run's velocity changes see one attitude
            ps = em.PSI
            for o in outcomes:
                if o[0].kind in _GNSS_KINDS:
                    o[2] = o[2].copy()
                    o[2][:, ps] = 0.0
            if attitude is not None and attitude[2][2] and abs(attitude[0][2]) > 3.0 * \
                    attitude[1][2]:
                # the yaw shows, not yet to HOLD_YAW_STD: take it as far as it shows, and start
                # the run again from the attitude corrected
                psi, sigma, _ = attitude
                H = np.zeros((3, self.layout.n))
                H[np.arange(3), ps.start + np.arange(3)] = 1.0
                P[ps, ps] += np.diag(psi ** 2)
                extra.append((psi, H, np.diag(sigma ** 2)))
                gate.track.run = [fix]
            elif attitude is not None:
                # gravity shows the tilt long before the turns show the yaw: level the INS now
                # (the tilt part of the attitude error), and start the run again from here
                psi_t = tilt_part(attitude[0])
                sigma_t = attitude[1][:2]
                if np.any(np.abs(psi_t[:2]) > 3.0 * sigma_t):
                    H = np.zeros((2, self.layout.n))
                    H[[0, 1], [ps.start, ps.start + 1]] = 1.0
                    P[ps.start, ps.start] += psi_t[0] ** 2
                    P[ps.start + 1, ps.start + 1] += psi_t[1] ** 2
                    extra.append((psi_t[:2], H, np.diag(sigma_t ** 2)))
                    gate.track.run = [fix]
        elif attitude is not None:
            psi, sigma, observed = attitude
            rows = np.flatnonzero(observed)
            H = np.zeros((rows.size, self.layout.n))
            H[np.arange(rows.size), em.PSI.start + rows] = 1.0
            for r in rows:
                P[em.PSI.start + r, em.PSI.start + r] += psi[r] ** 2
            extra.append((psi[rows], H, np.diag(sigma[rows] ** 2)))
        for o in outcomes:
            if o[0].kind in _GNSS_KINDS:
                o[6] = RECOVER
        gate.scales.forget_pairs()
        gate.reset_kinds()
        if not holding:                  # (holding: the run goes on, to show the yaw)
            gate.track.forget()
            gate.hold_for_reanchor = False
        gate.reanchors += 1
        if self._epoch_log is not None:
            t = self._state.time
            self._log_event(t, {"type": "widen", "time": t, "reason": "reanchor",
                                "P": np.array(P, float)})
        return P

    def _log_event(self, t, event):
        """Queue an epoch-log event until it is final (a re-run reproduces the ones handed out
        already, which are not queued again)."""
        if t > self._log_done:
            self._log.append((t, event))

    def _emit_log(self):
        """Hand the final epoch-log events to epoch_log, oldest first."""
        if self._epoch_log is None or not self._log:
            return
        horizon = self._final_horizon()
        k = 0
        while k < len(self._log) and self._log[k][0] < horizon:
            self._epoch_log(self._log[k][1])
            self._log_done = max(self._log_done, self._log[k][0])
            k += 1
        del self._log[:k]
        for c in self._checkpoints:
            c.n_log = max(0, c.n_log - k)

    def _final_horizon(self):
        """Rows and events earlier than this are final: no late measurement can change them."""
        return math.inf if self._finished else self._latest_imu_time - self.max_latency

    # ---------------------------------------------------------------- output (reads)
    def _read_state(self) -> NavState:
        """The nominal state at the latest pushed IMU time, for a read of the state (not of P).

        The samples not yet processed are mechanized from the committed state on the side (a
        preview: nothing of the engine changes, the next read continues from it) when they
        reach no measurement, hold no gap (no interval over twice the nominal one) and start
        after the state's time; the engine processes them when a measurement, a read of P or
        MAX_CHUNK_SAMPLES come. Otherwise, or once the preview is stale (the committed state
        moved), they are processed. The preview uses the committed gravity linearization (a
        relinearization in between moves it by far less than a millimetre)."""
        end = self._raw.end
        if self._next_raw == end:
            self._process()
            return self._state
        preview = self._preview
        if preview is not None and preview[0] is self._state and preview[1] == end:
            return preview[2]
        nominal = self._intervals.previous_block
        if (nominal is None or self._raw_prev_time < self._state.time - _TIME_EPS
                or (self._pending and self._pending[0][0] <= self._latest_imu_time + _TIME_EPS)):
            self._process()
            return self._state
        sd = self.strapdown
        if preview is not None and preview[0] is self._state and preview[1] < end:
            _, start, state, prev_time, history = preview
        else:
            start, state, prev_time = self._next_raw, self._state, self._raw_prev_time
            history = (sd.prev_dtheta_b, sd.prev_dv_b)
        rows = self._raw.rows(start, end)
        time = rows[:, 0]
        if np.any(_steps(prev_time, time) > 2.0 * nominal):
            self._process()
            return self._state
        kept = sd.prev_dtheta_b, sd.prev_dv_b
        sd.prev_dtheta_b, sd.prev_dv_b = history
        try:
            chunk = sd.mechanize(state, time, rows[:, 1:4], rows[:, 4:7], sd._gravity)
            history = (sd.prev_dtheta_b, sd.prev_dv_b)
        finally:
            sd.prev_dtheta_b, sd.prev_dv_b = kept
        state = end_state(state, chunk)
        self._preview = (self._state, end, state, float(time[-1]), history)
        return state

    @property
    def state(self) -> NavState:
        """The nominal state at the latest pushed IMU time (a copy)."""
        state = self._read_state()
        return state.with_aux(self._aux_now(state.time)).copy()

    @property
    def time(self):
        return self._read_state().time

    @property
    def covariance(self):
        """P (n x n) of the error state in self.layout's order, in t (SI), at self.time."""
        self._process()
        return self._covariance_now()

    @property
    def position(self):
        """(lat deg, lon deg, height m) of the IMU."""
        state = self._read_state()
        if self._geodetic[0] is not state:
            self._geodetic = (state, self.frame.point_to_geodetic(state.r_tb_t))
        return self._geodetic[1]

    @property
    def velocity_ned(self):
        """Velocity in local NED at the current position (m/s)."""
        lat, lon, _ = self.position
        return self.frame.C_t_n(lat, lon) @ self._geodetic[0].v_tb_t

    @property
    def attitude(self):
        """(roll, pitch, yaw) in degrees of the body relative to local NED, yaw in [0, 360)."""
        lat, lon, _ = self.position
        roll, pitch, yaw = frames.dcm_to_euler(self.frame.C_t_n(lat, lon) @ self._geodetic[0].C_b_t)
        return (math.degrees(roll), math.degrees(pitch), math.degrees(yaw) % 360.0)

    @property
    def gyro_bias(self):
        """Current gyro bias estimate (rad/s), body axes."""
        self._process()
        return self._state.b_g.copy()

    @property
    def accel_bias(self):
        """Current accelerometer bias estimate (m/s^2), body axes."""
        self._process()
        return self._state.b_a.copy()

    @property
    def scale_factors(self):
        """Current (accelerometer, gyro) scale-factor estimates (dimensionless), body axes."""
        self._process()
        return self._state.s_a.copy(), self._state.s_g.copy()

    @property
    def misalignment(self):
        """Current (accelerometer, gyro) misalignment estimates M^_a, M^_g (3, 3, dimensionless
        ~ rad, zero diagonal): zero unless misalignment states are estimated."""
        self._process()
        return (em.misalignment_matrix(self._state.m_a), em.misalignment_matrix(self._state.m_g))

    @property
    def std(self):
        """1-sigma values in user frames: dict of arrays (m NED, m/s NED, deg roll/pitch/yaw,
        rad/s and m/s^2 for the biases)."""
        self._process()
        s = self._state
        data = {"time": np.array([s.time]), "C_b_t": s.C_b_t[None], "v_tb_t": s.v_tb_t[None],
                "r_tb_t": s.r_tb_t[None], "b_a": s.b_a[None], "b_g": s.b_g[None],
                "P_compact": compact_covariance(self._covariance_now())[None]}
        if self.layout.scale_factors:
            data["s_a"], data["s_g"] = s.s_a[None], s.s_g[None]
        for block in self.layout.misalignment_blocks:
            data[block] = getattr(s, block)[None]
        sol = to_user_frames(self.frame, data)
        return {k: sol[k][0] for k in sol if "std" in k}

    def take_solution(self):
        """The recorded epochs that are final (older than the latest IMU sample by more than
        max_latency, or all after finish()), in user frames (see solution.to_user_frames)."""
        if self.recorder is None:
            raise RuntimeError("Navigator(record=True) is needed to record a solution")
        horizon = self._final_horizon()
        # the samples up to the covariance interval that holds the horizon (its rows' sigma
        # is known once it closes), and no further: a fix pushed late then needs no re-run
        self._process(max(self._due_stop(), self._stop_after(horizon + self._interval)))
        data = self.recorder.take(horizon)
        return None if data is None else to_user_frames(self.frame, data,
                                                        self.config.quality_position_std)
