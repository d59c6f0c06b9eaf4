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

import math

import numpy as np

from . import frames
from . import error_model as em
from . import imu_stream
from .config import Config
from .engine_state import Checkpoint, EngineState
from .filter import ClosedLoopFilter
from .gating import Gate
from .initial_state import InitialState, initial_covariance, initial_nominal_state
from .interval_model import IntervalModel
from .limits import MAX_PLAUSIBLE_RATE
from . import calibration_solution
from .measurements.calibration import calibration_states
from .measurements.gnss import (GnssObservation, check_fixes, correlated_error_states,
                                measurements_from, measurements_from_arrays)
from .push_checks import (UNIT_CHECK_SAMPLES, UnitCheck, check_measurement,  # noqa: F401
                          refuse_imu, refuse_rate)
from .solution import Recorder, compact_index
from .strapdown import Strapdown
from .update_log import UpdateRecord
from .propagation import MAX_CHUNK_SAMPLES, Propagation
from .state_reads import StateReads
from .replay import Replay
from .update_step import UpdateStep

__all__ = ["Navigator", "InitialState", "GnssObservation", "UpdateRecord"]

_TIME_EPS = 1e-9               # s: times closer than this are the same epoch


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

    `frame` defaults to a TangentialFrame at config.initial.origin, else at the initial position.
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
    `epoch_log(event)`: called with every final event, in the order the engine made them, for
    a smoother (smoother.EpochStore is one): the typed events of events.py (PropagateEvent,
    RowsEvent, WidenEvent, UpdateEvent; each also reads as the mapping event["type"], ...).
    After a re-run for a late measurement a "propagate" event may start before the last one
    handed out (never after it), and "rows" handed out already may come again, identical.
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
        self._time_offset = float(config.imu.time_offset) if apply else 0.0
        self._C_imu_b = (frames.euler_to_dcm(*config.imu.mounting)
                         if apply and np.any(config.imu.mounting) else None)
        if frame is None:
            origin = config.initial.origin or (initial.lat_deg, initial.lon_deg, initial.height)
            frame = frames.TangentialFrame(*origin)
        self.frame = frame
        self.strapdown = Strapdown(frame)
        # the calibration states the config asks for ([gnss] lever_arm_std, [imu]
        # time_offset_std; measurements/calibration.py), unless `states` holds them already
        own = {a.name for a in states}
        calibration = tuple(a for a in calibration_states(config.gnss.lever_arm_std,
                                                          config.imu.time_offset_std)
                            if a.name not in own)
        self.layout = em.layout_for(config.imu, augmented=correlated_error_states(config)
                                    + calibration + tuple(states))
        self.n_states = self.layout.n
        self._q_diag = em.noise_psd_for(self.layout, config.imu)
        self._vibration_gain2 = float(config.imu.gyro_vibration_gain) ** 2
        self.lever_arm_b = np.asarray(config.gnss.lever_arm_b, float)
        self.max_latency = float(config.filter.max_latency)
        self._interval = float(config.filter.covariance_interval)
        # a checkpoint at most every quarter of max_latency (a late measurement re-runs from
        # the last one before it): cheap streaming, short re-runs
        self._checkpoint_spacing = 0.25 * self.max_latency

        state, C_n_t = initial_nominal_state(initial, frame, self.layout)
        P0 = initial_covariance(initial, self.layout, config.imu, C_n_t)
        self._prior_variance = np.diag(P0).copy()   # what a re-anchor widens back to
        # the robust update's weights go with the gate: gate_probability = 1 uses every fix
        # with its R as given
        self._robust = config.gnss.gate_probability < 1.0
        t0 = self._t0 = state.time
        raw_prev_time = float(t0 if previous_imu_time is None
                              else previous_imu_time + self._time_offset)
        # everything a re-run changes (engine_state.py): a checkpoint is its copy
        self._engine = EngineState.at_start(
            state, ClosedLoopFilter(P0, self.layout.consider),
            self.strapdown.gravity_linearization(state.r_tb_t),
            Gate(config.gnss.gate_probability, config.gnss.gate_recovery_time,
                 config.gnss.gate_max_rejections, config.gnss.adaptive_noise), raw_prev_time)
        self.output_interval = output_interval

        # the input side (INPUT_SIDE): what was pushed, what a re-run applies again
        self._raw = imu_stream.RawImu()
        self._latest_imu_time = raw_prev_time
        self._check_imu_units = bool(check_imu_units)
        self._units = UnitCheck() if check_imu_units else None
        self.duplicates = 0
        self._pending: list[tuple[float, int, object]] = []     # (time, seq, measurement), sorted
        self._history: list[tuple[float, int, object]] = []     # applied, for re-runs
        self._fingerprints: dict = {}
        self._seq = 0
        self._finished = False
        self._calibration_fields = tuple(
            name for name, _ in calibration_solution.fields_for(self.layout))
        self.recorder = (Recorder(len(compact_index(self.n_states)), self.layout.scale_factors,
                                  self.layout.misalignment_blocks, self._calibration_fields,
                                  self._calibration_values)
                         if record else None)
        self._compact_index = compact_index(self.n_states)
        # Phi and Q_d of the covariance intervals (its constant part of F follows the engine
        # state's gravity linearization)
        self._interval_model = IntervalModel(self.layout, self._q_diag,
                                             self.strapdown.omega_ie_t, self._vibration_gain2)
        self._epoch_log = epoch_log
        self._log_done = -math.inf
        self._geodetic = (None, None)         # (the state, its lat, lon, h): the reads' cache
        self._preview = None                  # _read_state's side mechanization
        self._checkpoints = [Checkpoint.of(self._engine, initial=True)]

    # what the run changes outside self._engine: the pushed input, the queue of measurements
    # and what was applied (a re-run applies it again), the checkpoints, the handed-out log's
    # horizon and the reads' caches; tests/unit/test_engine_state.py holds a run to it
    INPUT_SIDE = frozenset({
        "_engine", "_latest_imu_time", "_units", "duplicates", "_pending", "_history",
        "_fingerprints", "_seq", "_checkpoints", "_finished", "_log_done", "_geodetic",
        "_preview"})

    updates = property(lambda self: self._engine.updates,
                       doc="update_log.UpdateLog: one UpdateRecord per measurement.")
    gaps = property(lambda self: self._engine.gaps,
                    doc="(start, end) s of every bridged IMU gap.")
    recoveries = property(lambda self: self._engine.recoveries, doc="Gate recoveries so far.")
    numerical_refusals = property(lambda self: self._engine.numerical_refusals,
                                  doc="(time, kind, reason) of the updates refused as they "
                                      "failed numerically (_update_safely).")
    gate = property(lambda self: self._engine.gate, doc="gating.Gate: the gate's memory.")
    filter = property(lambda self: self._engine.filter,
                      doc="filter.ClosedLoopFilter: filterpy's KalmanFilter, P.")

    # ---------------------------------------------------------------- input
    def push_imu(self, time, dtheta_b, dv_b):
        """One IMU sample: angle (rad) and velocity (m/s) increments over (previous time, time]
        (the first one over (previous_imu_time, time]). ValueError for a value that is not
        finite, a time that does not increase, an angular rate beyond the file reader's bound
        (limits.MAX_PLAUSIBLE_RATE per axis), or a median specific force of the first
        UNIT_CHECK_SAMPLES far from 1 g (push_checks). Time and axes are the IMU's own:
        [imu] time_offset and mounting are applied here (apply_imu_config)."""
        if self._C_imu_b is not None:
            dtheta_b = self._C_imu_b @ np.asarray(dtheta_b, float)
            dv_b = self._C_imu_b @ np.asarray(dv_b, float)
        a0, a1, a2 = dtheta_b
        b0, b1, b2 = dv_b
        row = (float(time) + self._time_offset, float(a0), float(a1), float(a2), float(b0),
               float(b1), float(b2))
        if not math.isfinite(row[0] + a0 + a1 + a2 + b0 + b1 + b2):      # NaN and inf propagate
            refuse_imu(np.array([row[0]]), np.array([row[1:4]]), np.array([row[4:7]]))
        dt = row[0] - self._latest_imu_time
        if not dt > 0.0:
            raise ValueError(f"IMU time must increase strictly (got {row[0]!r} after "
                             f"{self._latest_imu_time!r})")
        if self._check_imu_units:
            bound = MAX_PLAUSIBLE_RATE * dt
            if not (-bound <= row[1] <= bound and -bound <= row[2] <= bound
                    and -bound <= row[3] <= bound):
                refuse_rate(np.array([row[0]]), np.array([row[1:4]]), np.array([dt]))
            if self._units.pending:
                self._units.add([math.sqrt(b0 * b0 + b1 * b1 + b2 * b2) / dt])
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
            refuse_imu(time, dtheta_b, dv_b)
        if not time[0] > self._latest_imu_time or np.any(np.diff(time) <= 0):
            raise ValueError(f"IMU time must increase strictly (got {float(time[0])!r} after "
                             f"{self._latest_imu_time!r})")
        if self._check_imu_units:
            dt = np.diff(time, prepend=self._latest_imu_time)
            if np.count_nonzero(np.abs(dtheta_b).max(axis=1) > MAX_PLAUSIBLE_RATE * dt):
                refuse_rate(time, dtheta_b, dt)
            if self._units.pending:
                n = self._units.wanted
                self._units.add(np.sqrt(np.einsum("ij,ij->i", dv_b[:n], dv_b[:n])) / dt[:n])
        self._raw.extend(time, dtheta_b, dv_b)
        self._latest_imu_time = float(time[-1])
        self._after_imu()

    def _after_imu(self):
        if self._pending and self._pending[0][0] <= self._latest_imu_time + _TIME_EPS:
            self._process(self._due_stop())
        elif self._raw.end - self._engine.raw_index >= MAX_CHUNK_SAMPLES:
            self._process()

    def push_gnss(self, fix: GnssObservation):
        """A GNSS fix (position and/or velocity of the antenna, [gnss] lever_arm): its parts
        become a GnssPosition and a GnssVelocity measurement, gated and recorded separately. A fix
        pushed twice is ignored the second time and counted once in self.duplicates."""
        self._push_fix(measurements_from(fix, self.frame, self.lever_arm_b,
                                         self.config.gnss.correlated_fraction,
                                         self.config.gnss.velocity_latency))

    def push_gnss_array(self, time, lat_deg=None, lon_deg=None, height=None, sigma_ned=None,
                        velocity_n=None, sigma_velocity_ned=None, index=None, acceleration_n=None):
        """Many GNSS fixes at once (what push_gnss does for each, with the conversions done for
        all of them together): time (m,) s; lat_deg, lon_deg (deg), height (m) (m,) and
        sigma_ned (m, 3) m, or None for velocity-only fixes; velocity_n, sigma_velocity_ned
        (m, 3) m/s or None; index (m,) source rows; acceleration_n (m, 3) m/s^2 or None: the
        antenna's acceleration (local NED) for the clock-offset state's velocity column
        (measurements.gnss.velocity_rates of the whole file; None: of these fixes, NaN: the
        IMU's). ValueError naming the field and fix for a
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
                                              self.config.gnss.correlated_fraction,
                                              self.config.gnss.velocity_latency,
                                              None if acceleration_n is None else
                                              np.asarray(acceleration_n, float).reshape(m, 3)):
            self._push_fix(parts)

    def _push_fix(self, parts):
        """Check, then queue, one fix's parts (push_gnss, push_gnss_array): all of them are
        checked before any is queued, and a fix whose every part was pushed before counts once
        in self.duplicates. A velocity that [gnss] velocity_latency puts before the navigation's
        start is left out (the fix itself is not before it)."""
        if self.config.gnss.velocity_latency != 0.0:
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
        check_measurement(measurement, self._t0, self._latest_imu_time, self.max_latency,
                          self._fingerprints)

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

