"""The Navigator's engine state: every mutable quantity a re-run from a checkpoint needs, in one
dataclass whose copy is the checkpoint (replay.py).

The engine (navigator.Navigator and its rooms propagation, update_step, replay, state_reads)
reads and writes these fields as `self._engine.<field>`; nothing else of the Navigator changes
what a re-run computes (tests/unit/test_engine_state.py checks both: every field round-trips a
checkpoint, and a run sets no other attribute but the input side's, Navigator.INPUT_SIDE).

A field is copied by EngineState.copy() by its value's own rule: a value with a copy() method
(OpenInterval, NominalInterval, Gate, ClosedLoopFilter: P copied, filterpy's KalmanFilter
kept) is copied by it, an ndarray is copied, a list shallowly (its items are immutable);
numbers, None and tuples (the rates, the previous increments, the gravity linearization:
replaced whole, their arrays never written into) are shared, and so is a field marked SHARED
(the nominal NavState: the engine replaces it, no NavState is ever changed in place). A field
marked APPEND_ONLY (a log the run only appends to: the update records, the gaps, the epoch-log
queue, the numerical refusals) is shared, not copied: a checkpoint records its length (marks())
and a restore truncates it back (truncate()). A value of any other kind is refused (TypeError):
a new field states how it is copied.
Adding a field here is all it takes for it to be checkpointed and restored.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .filter import ClosedLoopFilter
from .gating import Gate
from .imu_stream import NominalInterval
from .propagation import OpenInterval
from .strapdown import NavState
from .update_log import UpdateLog

APPEND_ONLY = {"copy": "append_only"}
SHARED = {"copy": "shared"}
_IMMUTABLE = (int, float, bool, str, tuple, type(None))


def _copied(value):
    """A value's copy by the rule of the module docstring."""
    if isinstance(value, _IMMUTABLE):
        return value
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, list):
        return list(value)
    copy = getattr(value, "copy", None)
    if copy is None:
        raise TypeError(f"EngineState: no copy rule for a {type(value).__name__}")
    return copy()


class EventQueue(list):
    """The epoch-log events not yet final, (time, event) oldest first: appended by the run,
    handed out from the front (drop_front). Its marks count from the first event ever queued,
    so that a checkpoint's mark stays valid when events before it have been handed out."""

    def __init__(self):
        super().__init__()
        self.dropped = 0           # events handed out (removed from the front) so far

    def mark(self) -> int:
        return self.dropped + len(self)

    def truncate(self, mark: int):
        del self[max(0, mark - self.dropped):]

    def drop_front(self, k: int):
        del self[:k]
        self.dropped += k


def _mark(log) -> int:
    mark = getattr(log, "mark", None)
    return len(log) if mark is None else mark()


def _truncate(log, mark: int):
    truncate = getattr(log, "truncate", None)
    if truncate is None:
        del log[mark:]
    else:
        truncate(mark)


@dataclass
class EngineState:
    """What a re-run from a checkpoint needs (module docstring). Times in s, on the IMU clock."""
    nominal: NavState = field(metadata=SHARED)   # the nominal state at the last sample
    filter: ClosedLoopFilter           # filterpy's KalmanFilter: P, committed at t_cov
    t_cov: float                       # the time P is committed at
    open: OpenInterval                 # the sums of the open covariance interval
    previous_increments: tuple | None  # the last sample's corrected (dtheta_b, dv_b): coning,
                                       # sculling (strapdown.ChunkResult.previous)
    gravity: tuple                     # (r_ref, g_ref, Gamma): the strapdown's and F's
    relin_block: int                   # GRAVITY_RELINEARIZE_TIME blocks since the start
    output_slot: float                 # the last output_interval slot recorded
    intervals: NominalInterval         # the nominal IMU interval's estimate
    gate: Gate                         # kinds' runs, noise scales, fix track, re-anchor hold
    recoveries: int                    # gate recoveries so far
    aux_time: float                    # the time nominal.aux values hold at
    rates: tuple                       # corrected (omega_ib_b, f_ib_b) of the last sample
    pending_gaps: list                 # bridged gaps whose end P has not been widened at
    raw_index: int                     # global index of the next raw sample to mechanize
    raw_prev_time: float               # end time of the sample before it
    updates: UpdateLog = field(default_factory=UpdateLog, metadata=APPEND_ONLY)
    gaps: list = field(default_factory=list, metadata=APPEND_ONLY)     # (start, end) bridged
    log: EventQueue = field(default_factory=EventQueue, metadata=APPEND_ONLY)
    numerical_refusals: list = field(default_factory=list, metadata=APPEND_ONLY)

    @classmethod
    def at_start(cls, nominal: NavState, filter: ClosedLoopFilter, gravity: tuple, gate: Gate,
                 raw_prev_time: float) -> "EngineState":
        """The state at the navigation's start nominal.time: P0 in `filter`, no sample
        mechanized yet (the one before the first ends at raw_prev_time), empty logs."""
        t0 = nominal.time
        return cls(nominal=nominal, filter=filter, t_cov=t0, open=OpenInterval(t0),
                   previous_increments=None, gravity=gravity, relin_block=0, output_slot=-1.0,
                   intervals=NominalInterval(), gate=gate, recoveries=0, aux_time=t0,
                   rates=(np.zeros(3), np.zeros(3)), pending_gaps=[], raw_index=0,
                   raw_prev_time=raw_prev_time)

    def copy(self) -> "EngineState":
        """A copy sharing nothing that the run changes in place but the append-only logs."""
        values = dict(self.__dict__)
        for name in _COPIED:
            values[name] = _copied(values[name])
        new = object.__new__(EngineState)          # (the dataclass's __init__: 10x the cost)
        new.__dict__ = values
        return new

    def marks(self) -> dict:
        """{name: length} of the append-only logs (what truncate() cuts them back to)."""
        return {name: _mark(self.__dict__[name]) for name in _APPEND_ONLY}

    def truncate(self, marks: dict):
        """Cut the append-only logs back to the lengths of marks()."""
        for name, mark in marks.items():
            _truncate(self.__dict__[name], mark)


_FIELDS = dataclasses.fields(EngineState)
_APPEND_ONLY = tuple(f.name for f in _FIELDS if f.metadata.get("copy") == "append_only")
_KEPT = tuple(f.name for f in _FIELDS if f.metadata.get("copy") in ("append_only", "shared"))
_COPIED = tuple(f.name for f in _FIELDS if f.name not in _KEPT)


@dataclass
class Checkpoint:
    """The engine state at `time` (a copy) and its logs' lengths; `initial`: the one taken at
    the navigation's start, before the measurements at the start time are applied."""
    time: float
    initial: bool
    state: EngineState
    marks: dict

    @classmethod
    def of(cls, engine: EngineState, initial=False) -> "Checkpoint":
        return cls(engine.nominal.time, initial, engine.copy(), engine.marks())

    def restored(self) -> EngineState:
        """The engine state to run on from here: a copy of the saved one, its logs cut back."""
        engine = self.state.copy()
        engine.truncate(self.marks)
        return engine
