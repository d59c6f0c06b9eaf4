"""The Navigator's replay room: measurements may be pushed up to [filter] max_latency late; the
engine keeps checkpoints (everything a re-run needs) and the raw IMU samples since, restores
the latest checkpoint before a late measurement and runs again, so that pushing late gives
the solution of pushing in time order. A mixin of navigator.Navigator.
"""
from __future__ import annotations

import bisect
import math

import numpy as np

from . import imu_stream
from .engine_state import Checkpoint
from .measurements.base import fingerprint


_TIME_EPS = 1e-9               # s: times closer than this are the same epoch


class Replay:
    """Checkpoints and re-runs (module docstring)."""

    def _checkpoint(self):
        """Keep a copy of the engine state (a checkpoint) at the state's time."""
        self._checkpoints.append(Checkpoint.of(self._engine))

    def _restore(self, c: Checkpoint):
        """Go back to checkpoint c: its engine state (a copy, the append-only logs cut back to
        its marks), the recorder's rows after it forgotten."""
        self._engine = c.restored()
        if self.recorder is not None:
            self.recorder.truncate_after(c.time)       # rows of samples mechanized after c
            self.recorder.unfill_after(c.state.t_cov)  # rows whose interval had not closed at c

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
        while self._engine.raw_index < stop:
            step = int(np.searchsorted(self._raw.times(self._engine.raw_index, stop),
                                       self._engine.nominal.time + self._checkpoint_spacing,
                                       side="right"))
            self._process(self._engine.raw_index + max(step, 1))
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
            self._raw.drop_before(oldest.state.raw_index - imu_stream.RATE_MEMORY - 1)
        if len(self._fingerprints) > 64:
            self._fingerprints = {k: v for k, v in self._fingerprints.items()
                                  if v >= oldest.time - self.max_latency - 1.0}

    # ---------------------------------------------------------------- the queue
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
        if t < self._engine.nominal.time - _TIME_EPS or (t <= self._engine.nominal.time + _TIME_EPS
                                                 and self._applied_at(self._engine.nominal.time)):
            self._rerun_from_before(t, entries)
            return True
        pending = self._pending
        for entry in entries:
            if not pending or (entry[0], entry[1]) >= (pending[-1][0], pending[-1][1]):
                pending.append(entry)     # after every queued one (where insort puts it too)
            else:
                bisect.insort(pending, entry, key=lambda e: (e[0], e[1]))
        if t <= self._latest_imu_time + _TIME_EPS:
            self._process(self._due_stop())
        return True

    def _due_stop(self):
        """The global index one past the sample that reaches the last pending measurement the
        pushed samples reach (self._engine.raw_index if none is due). Samples after it wait for what
        needs them: a measurement pushed late for them then needs no re-run."""
        k = bisect.bisect_right(self._pending, self._latest_imu_time + _TIME_EPS,
                                key=lambda e: e[0])
        return self._engine.raw_index if k == 0 else self._stop_after(self._pending[k - 1][0])

    def _stop_after(self, t):
        """The global index one past the first pushed sample at or after time t (s), or one
        past the last sample if none is."""
        times = self._raw.times(self._engine.raw_index, self._raw.end)
        j = int(np.searchsorted(times, t - _TIME_EPS, side="left"))
        return min(self._engine.raw_index + j + 1, self._raw.end)

    def _applied_at(self, t):
        """Whether a measurement at time t has been applied already (a late one then joins it)."""
        return bool(self._history) and abs(self._history[-1][0] - t) <= _TIME_EPS

    # ---------------------------------------------------------------- the epoch log
    def _log_event(self, t, event):
        """Queue an epoch-log event until it is final (a re-run reproduces the ones handed out
        already, which are not queued again)."""
        if t > self._log_done:
            self._engine.log.append((t, event))

    def _emit_log(self):
        """Hand the final epoch-log events to epoch_log, oldest first."""
        if self._epoch_log is None or not self._engine.log:
            return
        horizon = self._final_horizon()
        k = 0
        while k < len(self._engine.log) and self._engine.log[k][0] < horizon:
            self._epoch_log(self._engine.log[k][1])
            self._log_done = max(self._log_done, self._engine.log[k][0])
            k += 1
        self._engine.log.drop_front(k)

    def _final_horizon(self):
        """Rows and events earlier than this are final: no late measurement can change them."""
        return math.inf if self._finished else self._latest_imu_time - self.max_latency
