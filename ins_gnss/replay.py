"""The Navigator's replay room: measurements may be pushed up to [filter] max_latency late; the
engine keeps checkpoints (everything a re-run needs) and the raw IMU samples since, restores
the latest checkpoint before a late measurement and runs again, so that pushing late gives
the solution of pushing in time order. A mixin of navigator.Navigator.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np

from . import imu_stream
from .propagation import OpenInterval
from .strapdown import NavState


_TIME_EPS = 1e-9               # s: times closer than this are the same epoch


@dataclass
class Checkpoint:
    """Everything a re-run from this point needs (see Navigator._restore)."""
    time: float
    initial: bool
    raw_index: int
    raw_prev_time: float
    state: NavState
    P: np.ndarray
    t_cov: float
    open: OpenInterval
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


class Replay:
    """Checkpoints and re-runs (module docstring)."""

    def _snapshot(self, initial=False) -> Checkpoint:
        sd = self.strapdown
        prev = (None if sd.prev_dtheta_b is None else sd.prev_dtheta_b.copy(),
                None if sd.prev_dv_b is None else sd.prev_dv_b.copy())
        return Checkpoint(
            time=self._state.time, initial=initial, raw_index=self._next_raw,
            raw_prev_time=self._raw_prev_time, state=self._state.copy(), P=self.filter.P.copy(),
            t_cov=self._t_cov, open=self._open.copy(), prev_increments=prev, gravity=sd._gravity,
            relin_block=self._relin_block,
            output_slot=self._output_slot, intervals=self._intervals.copy(),
            gate=self.gate.snapshot(), recoveries=self.recoveries, n_updates=len(self.updates),
            n_gaps=len(self.gaps), pending_gaps=list(self._pending_gaps),
            aux_time=self._aux_time, rates=self._rates, n_log=len(self._log))

    def _restore(self, c: Checkpoint):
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
