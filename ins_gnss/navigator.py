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
- The covariance is propagated over intervals whose ends are fixed in absolute time: the first
  sample at or past each multiple of `covariance_interval` since the start, every measurement
  epoch and every bridged gap's end. F of an interval is built from its mean specific force and
  its middle sample's attitude (and with scale-factor states its mean body-frame specific force
  and angular rate). Gravity is linearized afresh every GRAVITY_RELINEARIZE_TIME s of absolute
  time, at a covariance epoch.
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
from dataclasses import dataclass, field, replace

import numpy as np

from . import frames
from . import error_model as em
from . import imu_stream
from .config import Config
from .filter import ClosedLoopFilter
from .gating import ACCEPT, RECOVER, REJECT, Gate
from .measurements.base import ImuContext, fingerprint, padded
from .measurements.gnss import GnssObservation, measurements_from
from .solution import Recorder, compact_covariance, compact_index, to_user_frames
from .strapdown import NavState, Strapdown, end_state

__all__ = ["Navigator", "InitialState", "GnssObservation", "UpdateRecord"]

MAX_CHUNK_SAMPLES = 4096       # samples mechanized per kernel call at most (bounds memory)
GRAVITY_RELINEARIZE_TIME = 5.0     # s: gravity linearized afresh this often (a covariance epoch)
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
    gyro_bias_std: np.ndarray | None = None     # rad/s; None -> [imu] turn-on + instability
    accel_bias_std: np.ndarray | None = None    # m/s^2; None -> [imu] turn-on + instability


@dataclass
class UpdateRecord:
    """What happened to one measurement: time, kind, source row, normalized innovation squared
    (with the R in use) and its degrees of freedom, the innovation (truth minus estimate in t)."""
    time: float
    index: int
    nis: float
    dof: int
    innovation: np.ndarray
    accepted: bool = True
    recovery: bool = False        # applied after rejections for gate_recovery_time, P widened
    noise_scale: float = 1.0      # R used = noise_scale * the measurement's R (adaptive noise)
    kind: str = ""


@dataclass
class _Segment:
    """Mechanized samples waiting for their covariance interval to close: the chunk's per-sample
    outputs, which samples are solution epochs (keep) and which end an interval (boundary), and
    what was constant over them (gravity gradient, bias and scale-factor estimates)."""
    chunk: object                # strapdown.ChunkResult
    keep: np.ndarray
    boundary: np.ndarray
    dt: np.ndarray
    Gamma: np.ndarray
    state: NavState              # the state at the segment's start (its biases, scale factors)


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
    open: list
    prev_increments: tuple
    gravity: tuple
    relin_block: int
    prev_slot: float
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
    `epoch_log(event)`: called with every final event, in time order, for a smoother
    (ins_gnss.smoother.EpochStore is one):
      {"type": "propagate", "start", "times", "Phi", "Q", "P_start", "rows"}: P propagated from
        `start` (the previous commit point, where P was P_start) over intervals ending at
        times (m,); Phi, Q (m, n, n) composed from start; rows: the solution epochs in
        (start, times[-1]] (time, nominal C_b_t, v_tb_t, r_tb_t, b_a, b_g (, s_a, s_g)),
        before any update at times[-1];
      {"type": "widen", "time", "reason", "P"}: P set by hand to P (no dynamics), at an IMU
        gap's end ("imu_gap") or before a gate recovery's update ("gate_recovery", "kind");
      {"type": "update", "time", "P_prior", "P_post", "dx", "dz", "H", "R"}: the update
        applied at time (the accepted measurements stacked, R as used), dx fed back into the
        nominal state.
    """

    def __init__(self, config: Config, initial: InitialState, frame=None,
                 previous_imu_time=None, record=False, output_interval=None, states=(),
                 epoch_log=None):
        self.config = config
        if frame is None:
            origin = config.origin or (initial.lat_deg, initial.lon_deg, initial.height)
            frame = frames.TangentialFrame(*origin)
        self.frame = frame
        self.strapdown = Strapdown(frame)
        self.layout = em.layout_for(config.imu, augmented=tuple(states))
        self.n_states = self.layout.n
        self._q_diag = em.noise_psd_for(self.layout, config.imu)
        self.lever_arm_b = np.asarray(config.lever_arm_b, float)
        self.max_latency = float(config.max_latency)
        self._interval = float(config.covariance_interval)
        self._relin_every = max(1, int(round(GRAVITY_RELINEARIZE_TIME / self._interval)))

        t0 = float(initial.time)
        C_b_n = frames.euler_to_dcm(*initial.attitude)
        C_n_t = frame.C_t_n(initial.lat_deg, initial.lon_deg).T
        self._state = NavState(
            time=t0, C_b_t=C_n_t @ C_b_n,
            v_tb_t=C_n_t @ np.asarray(initial.velocity_n, float),
            r_tb_t=frame.from_geodetic(initial.lat_deg, initial.lon_deg, initial.height),
            b_a=np.array(initial.accel_bias, float), b_g=np.array(initial.gyro_bias, float),
            aux={a.name: np.zeros(a.size) for a in self.layout.augmented})
        self.filter = ClosedLoopFilter(self._initial_covariance(initial, C_n_t))
        self._t0 = t0
        self._t_cov = t0                      # the time P is committed at
        self._aux_time = t0                   # the time state.aux values hold at
        self._open: list[_Segment] = []
        self._rates = (np.zeros(3), np.zeros(3))      # corrected omega_ib_b, f_ib_b of the last sample
        self.strapdown._gravity = self.strapdown.gravity_linearization(self._state.r_tb_t)
        self._relin_block = 0
        self._prev_slot = 0.0
        self.output_interval = output_interval
        self._output_slot = -1.0

        self._raw = imu_stream.RawImu()
        self._next_raw = 0
        self._raw_prev_time = float(t0 if previous_imu_time is None else previous_imu_time)
        self._latest_imu_time = self._raw_prev_time
        self._intervals = imu_stream.NominalInterval()
        self.gaps: list[tuple[float, float]] = []
        self._pending_gaps: list[imu_stream.Gap] = []

        self.gate = Gate(config.gate_probability, config.gate_recovery_time,
                         config.gate_max_rejections, config.adaptive_noise)
        self.updates: list[UpdateRecord] = []
        self.recoveries = 0
        self.duplicates = 0
        self._pending: list[tuple[float, int, object]] = []     # (time, seq, measurement), sorted
        self._history: list[tuple[float, int, object]] = []     # applied, for re-runs
        self._fingerprints: dict = {}
        self._seq = 0
        self._checkpoints: list[_Checkpoint] = []
        self._finished = False

        self.recorder = Recorder() if record else None
        self._epoch_log = epoch_log
        self._log: list[tuple[float, dict]] = []
        self._log_done = -math.inf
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
        """One IMU sample: angle (rad) and velocity (m/s) increments over (previous time, time]."""
        a0, a1, a2 = dtheta_b
        b0, b1, b2 = dv_b
        row = (float(time), float(a0), float(a1), float(a2), float(b0), float(b1), float(b2))
        if not all(map(math.isfinite, row)):
            self._refuse_imu(np.array([row[0]]), np.array([row[1:4]]), np.array([row[4:7]]))
        if not row[0] > self._latest_imu_time:
            raise ValueError(f"IMU time must increase strictly (got {row[0]!r} after "
                             f"{self._latest_imu_time!r})")
        self._raw.append(row)
        self._latest_imu_time = row[0]
        self._after_imu()

    def push_imu_rates(self, time, omega_ib_b, f_ib_b):
        """One IMU sample as mean rates (rad/s, m/s^2) over (previous time, time]."""
        dt = float(time) - self._latest_imu_time
        self.push_imu(time, np.asarray(omega_ib_b, float) * dt, np.asarray(f_ib_b, float) * dt)

    def push_imu_array(self, time, dtheta_b, dv_b):
        """Many IMU samples: time (n,), increments (n, 3) (rad, m/s); strictly increasing times."""
        time = np.asarray(time, float).ravel()
        if time.size == 0:
            return
        dtheta_b = np.asarray(dtheta_b, float).reshape(time.size, 3)
        dv_b = np.asarray(dv_b, float).reshape(time.size, 3)
        if not (np.isfinite(time).all() and np.isfinite(dtheta_b).all() and np.isfinite(dv_b).all()):
            self._refuse_imu(time, dtheta_b, dv_b)
        if not time[0] > self._latest_imu_time or np.any(np.diff(time) <= 0):
            raise ValueError(f"IMU time must increase strictly (got {float(time[0])!r} after "
                             f"{self._latest_imu_time!r})")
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

    def _after_imu(self):
        if self._pending and self._pending[0][0] <= self._latest_imu_time + _TIME_EPS:
            self._process()
        elif self._raw.end - self._next_raw >= MAX_CHUNK_SAMPLES:
            self._process()

    def push_gnss(self, fix: GnssObservation):
        """A GNSS fix (position and/or velocity of the antenna, [gnss] lever_arm): its parts
        become a GnssPosition and a GnssVelocity measurement, gated and recorded separately. A fix
        pushed twice is ignored the second time and counted once in self.duplicates."""
        parts = measurements_from(fix, self.frame, self.lever_arm_b)
        for m in parts:
            self._check(m)
        if not any([self._push(m) for m in parts]):
            self.duplicates += 1

    def push_measurement(self, measurement):
        """Any measurement (measurements.base.Measurement), applied at measurement.time: now if
        the IMU data have reached it, else once they do; a measurement older than the IMU data
        (by up to max_latency s) makes the engine run again from before it. An exact duplicate of
        a measurement pushed before is ignored and counted (self.duplicates). ValueError for a
        measurement that is invalid (its validate()), too late, or before the start."""
        self._check(measurement)
        if not self._push(measurement):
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

    def _push(self, measurement) -> bool:
        """Queue (or re-run for) a checked measurement; False if it is an exact duplicate."""
        key = fingerprint(measurement)
        if key in self._fingerprints:
            return False
        t = float(measurement.time)
        self._fingerprints[key] = t
        self._seq += 1
        entry = (t, self._seq, measurement)
        if t < self._state.time - _TIME_EPS or (t <= self._state.time + _TIME_EPS
                                                 and self._applied_at(self._state.time)):
            self._rerun_from_before(t, entry)
            return True
        bisect.insort(self._pending, entry, key=lambda e: (e[0], e[1]))
        if t <= self._latest_imu_time + _TIME_EPS:
            self._process()
        return True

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
            t_cov=self._t_cov, open=list(self._open), prev_increments=prev, gravity=sd._gravity,
            relin_block=self._relin_block, prev_slot=self._prev_slot,
            output_slot=self._output_slot, intervals=self._intervals.copy(),
            gate=self.gate.snapshot(), recoveries=self.recoveries, n_updates=len(self.updates),
            n_gaps=len(self.gaps), pending_gaps=list(self._pending_gaps),
            aux_time=self._aux_time, rates=self._rates, n_log=len(self._log))

    def _restore(self, c: _Checkpoint):
        self._next_raw, self._raw_prev_time = c.raw_index, c.raw_prev_time
        self._state = c.state.copy()
        self.filter.P = c.P
        self._t_cov, self._open = c.t_cov, list(c.open)
        sd = self.strapdown
        sd.prev_dtheta_b, sd.prev_dv_b = (None if v is None else v.copy() for v in c.prev_increments)
        sd._gravity = c.gravity
        self._relin_block, self._prev_slot, self._output_slot = c.relin_block, c.prev_slot, c.output_slot
        self._intervals = c.intervals.copy()
        self.gate.restore(c.gate)
        self.recoveries = c.recoveries
        del self.updates[c.n_updates:]
        del self.gaps[c.n_gaps:]
        self._pending_gaps = list(c.pending_gaps)
        self._aux_time, self._rates = c.aux_time, c.rates
        del self._log[c.n_log:]
        if self.recorder is not None:
            self.recorder.truncate_after(c.t_cov)      # rows up to there were recorded before c

    def _rerun_from_before(self, t, entry):
        """Restore the latest checkpoint before t, queue every measurement applied since it
        again (with the new one) and process the IMU samples from there."""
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
        self._pending = sorted(self._pending + again + [entry], key=lambda e: (e[0], e[1]))
        self._process()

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
        if self._open:
            self._close(force=True)
        self._finished = True
        self._emit_log()

    def _process(self):
        if self._next_raw == self._raw.end:
            self._apply_due()
            return
        self._prune()
        self._checkpoints.append(self._snapshot())
        rows = self._raw.rows(self._next_raw, self._raw.end)
        history = self._raw.rows(max(self._raw.first, self._next_raw - imu_stream.RATE_MEMORY - 1),
                                 self._next_raw)
        first_index = self._next_raw
        self._next_raw = self._raw.end
        time, dtheta, dv = rows[:, 0], rows[:, 1:4], rows[:, 4:7]
        dt_raw = np.diff(np.concatenate(([self._raw_prev_time], time)))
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
        time, dtheta, dv, keep, gaps, gap_ends = imu_stream.bridge_gaps(
            time, dtheta, dv, dt_raw, nominal,
            (history[1:, 1:4], history[1:, 4:7], np.diff(history[:, 0])))
        for gap in gaps:
            self.gaps.append((gap.start, gap.end))
        self._pending_gaps.extend(gaps)
        keep &= self._output_mask(time)
        self._run(time, dtheta, dv, keep, gap_ends)
        self._emit_log()

    def _run(self, time, dtheta, dv, keep, gap_ends):
        """Mechanize samples (time (n,), increments (n, 3)) through every event among them, in
        time order: a measurement (at a sample, or inside one, which is split there), a bridged
        gap's end (P widened), a gravity relinearization, the chunk size limit."""
        self._apply_due()
        slots = self._slots(time)
        relin = np.floor(slots / self._relin_every)
        i, n, g = 0, len(time), 0
        while i < n:
            while g < len(gap_ends) and gap_ends[g] < i:
                g += 1
            end = min(n, i + MAX_CHUNK_SAMPLES)
            if g < len(gap_ends):
                end = min(end, gap_ends[g] + 1)
            above = np.flatnonzero(relin[i:end] > self._relin_block)
            if above.size:
                end = i + int(above[0]) + 1
            t_meas = self._pending[0][0] if self._pending else math.inf
            j = int(np.searchsorted(time, t_meas - _TIME_EPS, side="left"))
            if j < end:
                if abs(time[j] - t_meas) <= _TIME_EPS:
                    end = j + 1                 # the measurement is at a sample: run through it
                else:                           # inside sample j: split it at the measurement
                    if j > i:
                        self._mechanize(time[i:j], dtheta[i:j], dv[i:j], keep[i:j], slots[i:j])
                    prior = self._state.time
                    fraction = (t_meas - prior) / (time[j] - prior)
                    split = np.array([t_meas])
                    self._mechanize(split, dtheta[j:j + 1] * fraction, dv[j:j + 1] * fraction,
                                    np.zeros(1, bool), self._slots(split))
                    dtheta[j] *= 1.0 - fraction
                    dv[j] *= 1.0 - fraction
                    i = j
                    self._apply_due()
                    continue
            self._mechanize(time[i:end], dtheta[i:end], dv[i:end], keep[i:end], slots[i:end])
            i = end
            if g < len(gap_ends) and gap_ends[g] == end - 1:
                self._close(force=True)
                self._inflate_for_gap(self._pending_gaps.pop(0))
            if relin[end - 1] > self._relin_block:
                self._relin_block = int(relin[end - 1])
                self.strapdown._gravity = self.strapdown.gravity_linearization(self._state.r_tb_t)
            self._apply_due()

    def _slots(self, time):
        """Index of the covariance interval each time falls in (counted from the start)."""
        return np.floor((time - self._t0) / self._interval + 1e-9)

    def _mechanize(self, time, dtheta_b, dv_b, keep, slots):
        """Mechanize consecutive samples from the state, queue them for their covariance interval
        (closing every interval that ends among them)."""
        state = self._state
        chunk = self.strapdown.mechanize(state, time, dtheta_b, dv_b, self.strapdown._gravity)
        boundary = np.diff(np.concatenate(([self._prev_slot], slots))) > 0
        self._prev_slot = float(slots[-1])
        dt = np.diff(np.concatenate(([state.time], time)))
        self._open.append(_Segment(chunk, keep, boundary, dt, self.strapdown._gravity[2], state))
        self._state = end_state(state, chunk)
        self._rates = (chunk.omega_ib_b[-1], chunk.f_ib_b[-1])
        if boundary.any():
            self._close(force=False)

    def _open_arrays(self):
        """The open segments' per-sample arrays, concatenated."""
        segs = self._open
        if len(segs) == 1:
            s = segs[0]
            return (s.chunk, s.keep, s.boundary, s.dt,
                    np.zeros(len(s.dt), np.intp))
        cat = lambda f: np.concatenate([f(s) for s in segs])
        chunk = type(segs[0].chunk)(time=cat(lambda s: s.chunk.time), C_b_t=cat(lambda s: s.chunk.C_b_t),
                                    v_tb_t=cat(lambda s: s.chunk.v_tb_t), r_tb_t=cat(lambda s: s.chunk.r_tb_t),
                                    dv_t=cat(lambda s: s.chunk.dv_t), omega_ib_b=cat(lambda s: s.chunk.omega_ib_b),
                                    f_ib_b=cat(lambda s: s.chunk.f_ib_b))
        owner = np.concatenate([np.full(len(s.dt), k, np.intp) for k, s in enumerate(segs)])
        return chunk, cat(lambda s: s.keep), cat(lambda s: s.boundary), cat(lambda s: s.dt), owner

    def _interval_matrices(self, chunk, dt, owner, starts, ends):
        """(Phi_0k, Q_0k, T) composed over the intervals [starts[k], ends[k]] of the open samples."""
        t_prev = np.concatenate(([self._t_cov], chunk.time[ends[:-1]]))
        T = chunk.time[ends] - t_prev
        upto = slice(0, int(ends[-1]) + 1)      # reduceat's last sum runs to the array's end
        f_ib_t = np.add.reduceat(chunk.dv_t[upto], starts, axis=0) / T[:, None]
        mid = (starts + ends) // 2
        C_mean = chunk.C_b_t[mid]
        segs = self._open
        Gamma = segs[owner[starts[0]]].Gamma       # one linearization per interval (see _run)
        layout = self.layout
        if layout.scale_factors:
            seg_state = segs[owner[starts[0]]].state
            f_b = np.add.reduceat((chunk.f_ib_b * dt[:, None])[upto], starts, axis=0) / T[:, None]
            w_b = np.add.reduceat((chunk.omega_ib_b * dt[:, None])[upto], starts, axis=0) / T[:, None]
            F = em.system_matrices(layout, C_mean, f_ib_t, self.strapdown.omega_ie_t, Gamma,
                                   f_b, w_b, seg_state.s_a, seg_state.s_g)
            G = em.noise_matrices(layout, C_mean, seg_state.s_a, seg_state.s_g)
        else:
            F = em.system_matrices(layout, C_mean, f_ib_t, self.strapdown.omega_ie_t, Gamma)
            G = em.noise_matrices(layout, C_mean)
        Phi_0, Q_0 = em.discretize_composed(F, G, self._q_diag, T)
        return Phi_0, Q_0, T, t_prev

    def _close(self, force):
        """Propagate P over every open interval that has ended (and, with force, over the rest,
        ending at the state's time); record the solution rows of the closed samples."""
        chunk, keep, boundary, dt, owner = self._open_arrays()
        if force:
            boundary = boundary.copy()
            boundary[-1] = True
        ends = np.flatnonzero(boundary)
        if ends.size == 0:
            return
        starts = np.concatenate(([0], ends[:-1] + 1))
        Phi_0, Q_0, T, t_prev = self._interval_matrices(chunk, dt, owner, starts, ends)
        P0 = self.filter.P
        last = int(ends[-1])
        record = self.recorder is not None and keep[:last + 1].any()
        if record:
            P_k = Phi_0 @ P0 @ Phi_0.transpose(0, 2, 1) + Q_0
            P_k = 0.5 * (P_k + P_k.transpose(0, 2, 1))
            index = compact_index(self.n_states)
            compact = np.concatenate((P0.ravel()[index][None], P_k.reshape(len(T), -1)[:, index]))
            seg = np.repeat(np.arange(len(T)), ends - starts + 1)
            times = chunk.time[:last + 1]
            w = ((times - t_prev[seg]) / T[seg])[:, None]
            P_compact = (1.0 - w) * compact[seg] + w * compact[seg + 1]
            sel = np.flatnonzero(keep[:last + 1])
            for k in np.unique(owner[sel]):
                rows = sel[owner[sel] == k]
                s = self._open[k].state
                scales = (s.s_a, s.s_g) if self.layout.scale_factors else (None, None)
                self.recorder.add(times[rows], chunk.C_b_t[rows], chunk.v_tb_t[rows],
                                  chunk.r_tb_t[rows], s.b_a, s.b_g, P_compact[rows], *scales)
        if self._epoch_log is not None:
            self._log_event(float(chunk.time[last]), {
                "type": "propagate", "start": self._t_cov, "times": chunk.time[ends].copy(),
                "Phi": Phi_0, "Q": Q_0, "P_start": P0.copy(),
                "rows": self._log_rows(chunk, owner, np.flatnonzero(keep[:last + 1]))})
        self.filter.predict(Phi_0[-1], Q_0[-1])
        self._t_cov = float(chunk.time[last])
        self._drop_open(last + 1, owner)

    def _log_rows(self, chunk, owner, sel):
        """The solution epochs `sel` of the open samples for the epoch log: their time and
        nominal C_b_t, v_tb_t, r_tb_t (before any update at the interval's end) and the biases
        (and scale factors) they were mechanized with, per row."""
        rows = {"time": chunk.time[sel], "C_b_t": chunk.C_b_t[sel], "v_tb_t": chunk.v_tb_t[sel],
                "r_tb_t": chunk.r_tb_t[sel]}
        names = ("b_a", "b_g", "s_a", "s_g") if self.layout.scale_factors else ("b_a", "b_g")
        for name in names:
            per_owner = np.array([getattr(s.state, name) for s in self._open])
            rows[name] = per_owner[owner[sel]]
        return rows

    def _drop_open(self, count, owner):
        """Forget the first `count` open samples (their interval has closed)."""
        if count >= len(owner):
            self._open = []
            return
        k = int(owner[count])
        offset = count - int(np.searchsorted(owner, k))
        s = self._open[k]
        c = s.chunk
        cut = slice(offset, None)
        rest = type(c)(time=c.time[cut], C_b_t=c.C_b_t[cut], v_tb_t=c.v_tb_t[cut],
                       r_tb_t=c.r_tb_t[cut], dv_t=c.dv_t[cut], omega_ib_b=c.omega_ib_b[cut],
                       f_ib_b=c.f_ib_b[cut])
        self._open = [_Segment(rest, s.keep[cut], s.boundary[cut], s.dt[cut], s.Gamma, s.state)] \
            + self._open[k + 1:]

    def _covariance_now(self):
        """P at the state's time: the committed P propagated over the open interval (a copy)."""
        if not self._open:
            return self.filter.P.copy()
        chunk, _, _, dt, owner = self._open_arrays()
        ends = np.array([len(dt) - 1])
        Phi_0, Q_0, _, _ = self._interval_matrices(chunk, dt, owner, np.array([0]), ends)
        P = Phi_0[0] @ self.filter.P @ Phi_0[0].T + Q_0[0]
        return 0.5 * (P + P.T)

    def _inflate_for_gap(self, gap: imu_stream.Gap):
        """Add a bridged gap's constant-rate uncertainty to P at its end: psi by sigma_omega T,
        v by sigma_f T, r by sigma_f T^2 / 2 (body axes, rotated to t)."""
        T = gap.length
        omega_T, f_T = gap.omega_std * T, gap.f_std * T
        C = self._state.C_b_t
        P = self.filter.P.copy()
        P[em.PSI, em.PSI] += (C * omega_T ** 2) @ C.T
        P[em.VEL, em.VEL] += (C * f_T ** 2) @ C.T
        P[em.POS, em.POS] += (C * (f_T * T / 2.0) ** 2) @ C.T
        self.filter.P = P
        if self._epoch_log is not None:
            self._log_event(self._t_cov, {"type": "widen", "time": self._t_cov,
                                          "reason": "imu_gap", "P": P.copy()})

    def _output_mask(self, time):
        """Which epochs to record: all, or with output_interval the first epoch at or after
        each multiple of the interval (counted from the navigation's start)."""
        if self.output_interval is None:
            return np.ones(len(time), bool)
        slot = np.floor((time - self._t0) / self.output_interval + 1e-9)
        keep = np.diff(np.concatenate(([self._output_slot], slot))) > 0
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
        if self._open:
            self._close(force=True)
        self._update([e[2] for e in batch])
        self._history.extend(batch)
        if self.recorder is not None:
            self.recorder.replace_last(self._state, compact_covariance(self.filter.P))

    def _aux_now(self, t):
        """The augmented states' nominal values at t (Gauss-Markov means decay as exp(-dt/tau))."""
        aux = self._state.aux
        if not aux or t == self._aux_time:
            return aux
        dt = t - self._aux_time
        return {a.name: aux[a.name] * math.exp(-dt * a.decay_rate) for a in self.layout.augmented}

    def _update(self, measurements):
        """Gate each measurement of one epoch on its own NIS, apply the accepted ones together."""
        t = self._state.time
        state = replace(self._state, aux=self._aux_now(t))
        layout = self.layout
        ctx = ImuContext(t, state.C_b_t, self._rates[0], self._rates[1], self.strapdown.omega_ie_t,
                         self.frame, layout)
        P = self.filter.P
        used = []
        for m in measurements:
            dz, H, R = m.innovation(state, ctx)
            dz = np.asarray(dz, float).ravel()
            H = padded(H, layout.n)
            R = np.asarray(R, float).reshape(dz.size, dz.size)
            kind, dof = m.kind, dz.size
            scale = self.gate.noise_scale(kind)
            finite = np.isfinite(dz).all() and np.isfinite(H).all() and np.isfinite(R).all()
            if finite:
                S = H @ P @ H.T + R
                nis_file = float(dz @ np.linalg.solve(S, dz))
                nis = nis_file if scale == 1.0 else float(
                    dz @ np.linalg.solve(S + (scale - 1.0) * R, dz))
            else:
                nis_file = nis = math.nan
            decision = self.gate.decide(kind, t, nis, dof, nis_file, getattr(m, "gated", True),
                                        hasattr(m, "widen")) if finite else REJECT
            self.updates.append(UpdateRecord(t, getattr(m, "index", -1), nis, dof, dz,
                                             decision != REJECT, decision == RECOVER, scale, kind))
            if decision == RECOVER:
                P = m.widen(P, dz, layout)
                self.recoveries += 1
                if self._epoch_log is not None:
                    self._log_event(t, {"type": "widen", "time": t, "reason": "gate_recovery",
                                        "kind": kind, "P": np.array(P, float)})
            if decision != REJECT:
                used.append((dz, H, R * scale))
        if not used:
            return
        if P is not self.filter.P:
            self.filter.P = P
        dz = np.concatenate([u[0] for u in used])
        H = np.vstack([u[1] for u in used])
        R = np.zeros((dz.size, dz.size))
        k = 0
        for u in used:
            m = u[0].size
            R[k:k + m, k:k + m] = u[2]
            k += m
        P_prior = self.filter.P.copy() if self._epoch_log is not None else None
        dx = self.filter.update(dz, H, R)
        self._state = state.corrected(dx, layout)
        self._aux_time = t
        if self._epoch_log is not None:
            self._log_event(t, {"type": "update", "time": t, "P_prior": P_prior,
                                "P_post": self.filter.P.copy(), "dx": dx, "dz": dz, "H": H,
                                "R": R})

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
            self._log_done = self._log[k][0]
            k += 1
        del self._log[:k]
        for c in self._checkpoints:
            c.n_log = max(0, c.n_log - k)

    def _final_horizon(self):
        """Rows and events earlier than this are final: no late measurement can change them."""
        return math.inf if self._finished else self._latest_imu_time - self.max_latency

    # ---------------------------------------------------------------- output (reads)
    @property
    def state(self) -> NavState:
        """The nominal state at the latest pushed IMU time (a copy)."""
        self._process()
        return replace(self._state, aux=self._aux_now(self._state.time)).copy()

    @property
    def time(self):
        self._process()
        return self._state.time

    @property
    def covariance(self):
        """P (n x n) of the error state in self.layout's order, in t (SI), at self.time."""
        self._process()
        return self._covariance_now()

    @property
    def position(self):
        """(lat deg, lon deg, height m) of the IMU."""
        self._process()
        lat, lon, h = self.frame.to_geodetic(self._state.r_tb_t)
        return float(lat), float(lon), float(h)

    @property
    def velocity_ned(self):
        """Velocity in local NED at the current position (m/s)."""
        lat, lon, _ = self.position
        return self.frame.C_t_n(lat, lon) @ self._state.v_tb_t

    @property
    def attitude(self):
        """(roll, pitch, yaw) in degrees of the body relative to local NED, yaw in [0, 360)."""
        lat, lon, _ = self.position
        roll, pitch, yaw = frames.dcm_to_euler(self.frame.C_t_n(lat, lon) @ self._state.C_b_t)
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
        sol = to_user_frames(self.frame, data)
        return {k: sol[k][0] for k in sol if "std" in k}

    def take_solution(self):
        """The recorded epochs that are final (older than the latest IMU sample by more than
        max_latency, or all after finish()), in user frames (see solution.to_user_frames)."""
        if self.recorder is None:
            raise RuntimeError("Navigator(record=True) is needed to record a solution")
        self._process()
        data = self.recorder.take(self._final_horizon())
        return None if data is None else to_user_frames(self.frame, data)
