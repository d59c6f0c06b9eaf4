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
from .solution import Recorder, compact_index
from .strapdown import NavState, Strapdown
from .update_log import UpdateLog, UpdateRecord
from .propagation import MAX_CHUNK_SAMPLES, OpenInterval, Propagation
from .state_reads import StateReads
from .replay import Checkpoint, Replay
from .update_step import UpdateStep

__all__ = ["Navigator", "InitialState", "GnssObservation", "UpdateRecord"]

UNIT_CHECK_SAMPLES = 200       # pushed samples whose median |f| the units check reads (1-2 s)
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


class Navigator(Replay, Propagation, UpdateStep, StateReads):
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
    `check_imu_units`: False when the samples come from datafiles.read_imu / datafiles.open_imu, whose unit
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
