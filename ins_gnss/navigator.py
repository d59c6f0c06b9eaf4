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
from . import imu_stream
from .config import Config
from .filter import ClosedLoopFilter
from .gating import Gate
from .limits import MAX_PLAUSIBLE_RATE, specific_force_verdict
from .measurements.base import fingerprint
from .measurements.gnss import (GnssObservation, check_fixes, correlated_error_states,
                                measurements_from, measurements_from_arrays)
from .solution import Recorder, compact_covariance, compact_index, to_user_frames
from .strapdown import NavState, Strapdown, end_state
from .update_log import UpdateLog, UpdateRecord
from .propagation import OpenInterval, Propagation, _steps
from .replay import Checkpoint, Replay
from .update_step import UpdateStep

__all__ = ["Navigator", "InitialState", "GnssObservation", "UpdateRecord"]

MAX_CHUNK_SAMPLES = 4096       # samples mechanized per kernel call at most (bounds memory)
UNIT_CHECK_SAMPLES = 200       # pushed samples whose median |f| the units check reads (1-2 s)
GRAVITY_RELINEARIZE_TIME = 5.0     # s: gravity linearized afresh this often (a covariance epoch)
_TIME_EPS = 1e-9               # s: times closer than this are the same epoch


@dataclass(frozen=True)
class InitialState:
    """Where the navigation starts: time (s), body position (deg, deg, m), local-NED velocity
    (m/s), roll/pitch/yaw (rad) and 1-sigma values (m north/east/down, m/s, rad).

    Parameters
    ----------
    time : float
        s, on the GNSS clock: the state holds here (the first pushed IMU sample ends after it).
    lat_deg, lon_deg, height : float
        The IMU's geodetic position: deg, deg, m above the WGS-84 ellipsoid.
    velocity_n : ndarray (3,)
        Local north-east-down velocity, m/s.
    attitude : ndarray (3,)
        Roll, pitch, yaw of the body (x forward, y right, z down) in local NED, rad.
    position_std, velocity_std, attitude_std : ndarray (3,)
        1-sigma: m north/east/down, m/s, rad roll/pitch/yaw.
    gyro_bias, accel_bias : ndarray (3,), optional
        Initial estimates, rad/s and m/s^2 (default 0).
    gyro_bias_std, accel_bias_std : ndarray (3,) or None, optional
        Their 1-sigma; None takes the [imu] turn-on and instability figures.

    Returns
    -------
    InitialState
        A frozen record for Navigator(config, initial).
    """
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


class Navigator(Replay, Propagation, UpdateStep):
    """Closed-loop loosely coupled INS/GNSS navigation in the tangential frame.

    Parameters
    ----------
    config : Config
        The validated configuration (config.load_config), SI inside.
    initial : InitialState
        Where and when the navigation starts, with its 1-sigma values.
    frame : frames.TangentialFrame, optional
        The t frame; default: at [initial] origin, else at the initial position.
    previous_imu_time : float, optional
        End time (s) of the IMU sample before the first one pushed (below).
    record : bool, optional
        Keep the solution rows for take_solution().
    output_interval : float, optional
        s between recorded rows (default: every IMU epoch).
    states : tuple of error_model.AugmentedState, optional
        Extra error states for your own measurements.
    epoch_log : callable, optional
        Called with every final event (below), e.g. a smoother.EpochStore.
    check_imu_units : bool, optional
        False for samples the IMU file reader has checked.
    apply_imu_config : bool, optional
        True to push the IMU's own samples and have [imu] time_offset and mounting applied.

    Returns
    -------
    Navigator
        The engine: push samples and measurements (push_imu, push_imu_rates,
        push_imu_array, push_gnss, push_gnss_array, push_measurement), read the state
        (position, velocity_ned, attitude, covariance, std, gyro_bias, accel_bias, time, state)
        and the final rows (take_solution), end with finish().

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
        self._open = OpenInterval(t0)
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
        self._checkpoints: list[Checkpoint] = []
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
