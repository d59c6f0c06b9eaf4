"""The Navigator's propagation room: the IMU samples mechanized (strapdown.Strapdown), summed
into the open covariance interval, and P propagated over each interval that closes (Phi and
Q_d from the interval's sums: interval_model.IntervalModel, the one entry point), Q scaled by
the learnt process-noise scale, P widened over a bridged IMU gap. A mixin of navigator.Navigator, with the open interval's sums (OpenInterval).
"""
from __future__ import annotations

import math

import numpy as np

from . import error_model as em
from . import calibration_solution, imu_stream
from .events import PropagateEvent, RowsEvent, WidenEvent
from .strapdown import end_state


MAX_CHUNK_SAMPLES = 4096       # samples mechanized per kernel call at most (bounds memory)
GRAVITY_RELINEARIZE_TIME = 5.0     # s: gravity linearized afresh this often (a covariance epoch)
_TIME_EPS = 1e-9               # s: times closer than this are the same epoch


def _steps(first, x):
    """x - (first, x[0], x[1], ...): np.diff with a prepended value, without its overhead."""
    out = np.empty_like(x)
    out[0] = x[0] - first
    np.subtract(x[1:], x[:-1], out=out[1:])
    return out


def _kept_rows(keep, kept, time, chunk):
    """Copies of the kept rows' time, C_b_t, v_tb_t, r_tb_t (copies: the recorder writes into its
    rows, the state shares the chunk's last one): every row, or all but the first part of a
    split sample, by a slice's copy (a third of a boolean mask's cost), else by the mask;
    `kept` = np.count_nonzero(keep) > 0."""
    n = len(keep)
    if kept == n or (kept == n - 1 and not keep[-1]):
        rows = slice(None) if kept == n else slice(None, -1)
        return (time[rows].copy(), chunk.C_b_t[rows].copy(), chunk.v_tb_t[rows].copy(),
                chunk.r_tb_t[rows].copy())
    return time[keep], chunk.C_b_t[keep], chunk.v_tb_t[keep], chunk.r_tb_t[keep]


class OpenInterval:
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
        return OpenInterval(self.t_start, self.T, self.dv_t, self.C_dt, self.f_dt, self.w_dt,
                             self.vib_dt)


class Propagation:
    """Mechanization and covariance propagation (module docstring)."""

    def _process(self, stop=None):
        """Mechanize the pushed samples up to global index `stop` (all of them by default) and
        apply the measurements they reach; a checkpoint first, if the last is spacing old."""
        stop = self._raw.end if stop is None else stop
        if self._engine.raw_index == stop:
            self._apply_due()
            return
        if self._engine.nominal.time - self._checkpoints[-1].time >= self._checkpoint_spacing:
            self._prune()
            self._checkpoint()
        rows = self._raw.rows(self._engine.raw_index, stop)
        first_index = self._engine.raw_index
        self._engine.raw_index = stop
        time, dtheta, dv = rows[:, 0], rows[:, 1:4], rows[:, 4:7]
        dt_raw = _steps(self._engine.raw_prev_time, time)
        self._engine.raw_prev_time = float(time[-1])
        nominal = self._engine.intervals.nominal(dt_raw, first_index)
        state_time = self._engine.nominal.time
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
            self._engine.gaps.append((gap.start, gap.end))
        self._engine.pending_gaps.extend(gaps)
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
        # the first sample of each new relinearization block
        relin_at = np.flatnonzero(_steps(self._engine.relin_block, relin) > 0)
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
            j = int(time.searchsorted(t_meas - _TIME_EPS))   # (side left; the method: no dispatch)
            if j < end:
                if abs(time[j] - t_meas) <= _TIME_EPS:
                    end, event = j + 1, True    # the measurement is at a sample: run through it
                else:                           # inside sample j: split it at the measurement
                    prior = time[j - 1] if j > i else self._engine.nominal.time
                    fraction = (t_meas - prior) / (time[j] - prior)
                    # samples i..j, the last one cut at the measurement (copies: a slice's
                    # copy and one row written cost a third of np.concatenate)
                    part_time, part_keep = time[i:j + 1].copy(), keep[i:j + 1].copy()
                    part_dtheta, part_dv = dtheta[i:j + 1].copy(), dv[i:j + 1].copy()
                    part_time[-1], part_keep[-1] = t_meas, False
                    part_dtheta[-1] *= fraction
                    part_dv[-1] *= fraction
                    rate_before = self._mechanize(part_time, part_dtheta, part_dv, part_keep,
                                                  close_at_end=True, previous_rate=split_rate)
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
                self._inflate_for_gap(self._engine.pending_gaps.pop(0))
            if relin[end - 1] > self._engine.relin_block:
                self._engine.relin_block = int(relin[end - 1])
                self._engine.gravity = self.strapdown.gravity_linearization(
                    self._engine.nominal.r_tb_t)
            self._apply_due()

    def _output_mask(self, time):
        """Which epochs to record: all, or with output_interval the first epoch at or after
        each multiple of the interval (counted from the navigation's start)."""
        if self.output_interval is None:
            return np.ones(len(time), bool)
        slot = np.floor((time - self._t0) / self.output_interval + 1e-9)
        keep = _steps(self._engine.output_slot, slot) > 0
        self._engine.output_slot = max(self._engine.output_slot, float(slot[-1]))
        return keep

    # ---------------------------------------------------------------- measurement updates

    def _interval_ends(self, time):
        """Indices of the samples that end a covariance interval: the first sample at or past
        covariance_interval after the previous interval's end (the open interval's start)."""
        ends, t_ref, lo = [], self._engine.open.t_start, 0
        step = self._interval * (1.0 - 1e-9)
        if not time[-1] >= t_ref + step:          # no interval ends here (most fixes' chunks)
            return ends
        while True:
            k = lo + int(np.searchsorted(time[lo:], t_ref + step))
            if k >= len(time):
                return ends
            ends.append(k)
            t_ref, lo = time[k], k + 1

    def _mechanize(self, time, dtheta_b, dv_b, keep, close_at_end=False, previous_rate=None):
        """Mechanize consecutive samples from the state, record their rows, add them to the open
        covariance interval and propagate P over every interval that ends among them (with
        close_at_end, the last sample ends one too), in one composed step. Returns the rate of
        the sample before the last one (for a sample split at a measurement, whose second part
        takes it as `previous_rate`: its rate change is the whole sample's, _vibration)."""
        state = self._engine.nominal
        engine = self._engine
        chunk = self.strapdown.mechanize(state, time, dtheta_b, dv_b, engine.gravity,
                                         engine.previous_increments)
        engine.previous_increments = chunk.previous
        self._engine.nominal = end_state(state, chunk)
        if previous_rate is None:
            previous_rate = self._engine.rates[0]
        rate_before_last = chunk.omega_ib_b[-2] if len(time) > 1 else previous_rate
        self._engine.rates = (chunk.omega_ib_b[-1], chunk.f_ib_b[-1])
        kept = np.count_nonzero(keep)      # (ndarray.any costs 3x as much: every fix passes here)
        if self.recorder is not None and kept:
            self.recorder.add(*_kept_rows(keep, kept, time, chunk), state.b_a, state.b_g,
                              state.s_a, state.s_g, state.m_a, state.m_g,
                              self._engine.gate.hold_for_reanchor, self._calibration_values(state))
        if self._epoch_log is not None and kept:
            # copies of their own: the recorder writes the update into its last row, the log
            # keeps the rows as mechanized
            self._log_rows(*_kept_rows(keep, kept, time, chunk), state)
        dt = _steps(state.time, time)
        vib = None
        if self._vibration_gain2:
            # the navigation's first sample has no sample before it: no rate change
            first = state.time == self._t0
            vib = self._vibration(chunk.omega_ib_b[0] if first else previous_rate,
                                  chunk.omega_ib_b, dt)
        ends = self._interval_ends(time)
        last = len(time) - 1
        if close_at_end and (not ends or ends[-1] != last):
            ends.append(last)
        op = self._engine.open
        scale_factors = self.layout.motion_coupled          # F needs the body-frame f, omega
        if not ends or (len(ends) == 1 and ends[0] == last):
            # every sample joins the open interval; the last one may close it (a measurement
            # epoch), its length then taken from its ends like the intervals below
            op.T += float(time[-1] - state.time)
            op.dv_t = op.dv_t + chunk.dv_t.sum(axis=0)
            op.C_dt = op.C_dt + dt.dot(chunk.C_b_t.reshape(-1, 9)).reshape(3, 3)
            if scale_factors:
                op.f_dt, op.w_dt = op.f_dt + dt @ chunk.f_ib_b, op.w_dt + dt @ chunk.omega_ib_b
            if vib is not None:
                op.vib_dt += float(vib.sum())
            if ends:
                op.T = float(time[-1] - op.t_start)
                self._close_open()
            return rate_before_last
        ends = np.array(ends, dtype=np.intp)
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
        self._engine.open = OpenInterval(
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
        extra = {}
        if self.layout.scale_factors:
            extra["s_a"], extra["s_g"] = state.s_a.copy(), state.s_g.copy()
        for block in self.layout.misalignment_blocks:
            extra[block] = getattr(state, block).copy()
        extra.update(self._calibration_values(state) or {})
        self._log_event(float(time[-1]), RowsEvent(time, C_b_t, v_tb_t, r_tb_t, state.b_a.copy(),
                                                   state.b_g.copy(), **extra))

    def _calibration_values(self, state):
        """The calibration values of rows mechanized from `state` (calibration_solution: the
        lever arm used, the clock offset estimate and the time shift), None without those
        states."""
        if not self._calibration_fields:
            return None
        return calibration_solution.row_values(state.aux, self.layout, self.lever_arm_b,
                                               self.config.imu.time_offset)

    def _close_open(self):
        """End the open covariance interval at the state's time (a measurement epoch, a gap's
        end, the end of the input)."""
        op = self._engine.open
        if op.T <= 0.0:
            return
        self._propagate(np.array([self._engine.nominal.time]), np.array([op.T]), op.dv_t[None],
                        op.C_dt[None], op.f_dt[None], op.w_dt[None], self._engine.nominal,
                        self._open_vibration(op))
        self._engine.open = OpenInterval(self._engine.nominal.time)

    def _open_vibration(self, op):
        """The open interval's vib_dt as the one-interval array IntervalModel.matrices takes, or
        None without [imu] gyro_arw_per_vibration."""
        return np.array([op.vib_dt]) if self._vibration_gain2 else None

    def _propagate(self, t_end, T, dv_t, C_dt, f_dt, w_dt, state, vib_dt=None):
        """P over consecutive complete intervals ending at t_end (m,): one composed predict, the
        covariance of the rows inside them, the log event."""
        Phi_0, Q_0 = self._interval_model.matrices(self._engine.gravity, T, dv_t, C_dt, f_dt, w_dt,
                                              state, vib_dt)
        Q_0 = self._scaled_Q(Q_0)
        P0 = self._engine.filter.P
        if self._epoch_log is not None:
            self._log_event(float(t_end[-1]), PropagateEvent(self._engine.t_cov, t_end.copy(),
                                                             Phi_0, Q_0, P0.copy()))
        self._engine.filter.predict(Phi_0[-1], Q_0[-1])
        if self.recorder is not None:
            index = self._compact_index
            # P at the last end: the filter's; at the others: Phi_0k P0 Phi_0k^T + Q_0k
            ends = self._engine.filter.P.ravel()[index][None]
            if len(T) > 1:
                P_k = Phi_0[:-1] @ P0 @ np.swapaxes(Phi_0[:-1], 1, 2) + Q_0[:-1]
                P_k = 0.5 * (P_k + np.swapaxes(P_k, 1, 2))
                ends = np.vstack((P_k.reshape(len(T) - 1, -1)[:, index], ends))
            self.recorder.fill(self._engine.t_cov, P0.ravel()[index], t_end, ends)
        self._engine.t_cov = float(t_end[-1])

    def _covariance_now(self):
        """P at the state's time: the committed P propagated over the open interval (a copy)."""
        op = self._engine.open
        if op.T <= 0.0:
            return self._engine.filter.P.copy()
        one = lambda v: v[None]
        Phi_0, Q_0 = self._interval_model.matrices(self._engine.gravity, np.array([op.T]),
                                              one(op.dv_t), one(op.C_dt),
                                             one(op.f_dt), one(op.w_dt), self._engine.nominal,
                                             self._open_vibration(op))
        P = Phi_0[0] @ self._engine.filter.P @ Phi_0[0].T + self._scaled_Q(Q_0)[0]
        return 0.5 * (P + P.T)

    def _scaled_Q(self, Q):
        """Q (m, n, n) with the IMU's states' block times the learnt process-noise scale
        (adaptive.py; the augmented states, e.g. the fixes' correlated error, keep theirs), in
        place: Q is IntervalModel.matrices' own new array."""
        alpha = self._engine.gate.scales.alpha
        if alpha == 1.0:
            return Q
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
        C = self._engine.nominal.C_b_t
        P = self._engine.filter.P.copy()
        P[em.PSI, em.PSI] += (C * omega_T ** 2) @ C.T
        P[em.VEL, em.VEL] += (C * f_T ** 2) @ C.T
        P[em.POS, em.POS] += (C * (f_T * T / 2.0) ** 2) @ C.T
        self._engine.filter.P = P
        if T > self.config.imu.max_gap:
            # past [imu] max_gap the bridge is not trusted: the fixes from here on are held
            # until they show where the INS is (a re-anchor, reanchor.py), the yaw with them;
            # those held inside the gap judged the bridge, not the INS, and are forgotten
            self._engine.gate.hold_for_reanchor = True
            self._engine.gate.track.restart(self._engine.nominal.time)
        if self._epoch_log is not None:
            self._log_event(self._engine.t_cov, WidenEvent(self._engine.t_cov, "imu_gap", P.copy()))
