"""The Navigator's epoch-log events, typed: what the engine hands to `epoch_log(event)` (a
smoother.EpochStore, ins-gnss tune's likelihood, your own hook), in the order it made them.

    PropagateEvent  P propagated from `start` (where P was P_start) over intervals ending at
                    `times` (m,); Phi, Q (m, n, n) composed from start
    RowsEvent       solution epochs (k,) and their nominal state before any update at their
                    time, with the bias (scale-factor, misalignment, calibration) estimates
                    they used
    WidenEvent      P set by hand to P (no dynamics) at `time`, for `reason`: "imu_gap",
                    "gate_recovery" (with its measurement `kind`), "process_noise" (the learnt
                    Q scale grew), "reanchor"
    UpdateEvent     the update applied at `time`: the accepted measurements stacked (dz, H, R
                    as used), P before and after, dx fed back into the nominal state

Each is a frozen dataclass that also reads as the mapping the log used to hand out
(event["type"], event["P"], event.get("H"), "s_a" in event), so hooks written for dicts, and
dict events made by hand (the smoother's tests), keep working. A field left None is absent.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np


class _Event:
    """Mapping access to a dataclass event's fields (a None field is absent) and its type."""
    __slots__ = ()
    type: ClassVar[str]

    def __getitem__(self, key):
        if key == "type":
            return self.type
        value = getattr(self, key, None) if isinstance(key, str) else None
        if value is None:
            raise KeyError(key)
        return value

    def get(self, key, default=None):
        try:
            return self[key]
        except KeyError:
            return default

    def __contains__(self, key):
        return key == "type" or (isinstance(key, str) and getattr(self, key, None) is not None)

    def keys(self):
        return ["type"] + [f.name for f in fields(self) if getattr(self, f.name) is not None]


@dataclass(frozen=True, eq=False)
class PropagateEvent(_Event):
    """P propagated from `start` (s; P_start there, (n, n)) over intervals ending at `times`
    (m,) s: Phi (m, n, n) and Q (m, n, n) composed from start."""
    start: float
    times: np.ndarray
    Phi: np.ndarray
    Q: np.ndarray
    P_start: np.ndarray
    type: ClassVar[str] = "propagate"


@dataclass(frozen=True, eq=False)
class RowsEvent(_Event):
    """Solution epochs `time` (k,) s and their nominal C_b_t (k, 3, 3), v_tb_t (k, 3) m/s,
    r_tb_t (k, 3) m before any update at their time; b_a (m/s^2), b_g (rad/s) (3,) and, with
    those states, s_a, s_g (3,) and m_a, m_g (6,), the estimates they were mechanized with;
    with calibration states lever_arm (3,) m, time_offset and time_shift (1,) s
    (calibration_solution.row_values)."""
    time: np.ndarray
    C_b_t: np.ndarray
    v_tb_t: np.ndarray
    r_tb_t: np.ndarray
    b_a: np.ndarray
    b_g: np.ndarray
    s_a: Any = None
    s_g: Any = None
    m_a: Any = None
    m_g: Any = None
    lever_arm: Any = None
    time_offset: Any = None
    time_shift: Any = None
    type: ClassVar[str] = "rows"


@dataclass(frozen=True, eq=False)
class WidenEvent(_Event):
    """P set by hand to P (n, n) at `time` s, for `reason` (module docstring); `kind`: the
    measurement kind of a gate recovery."""
    time: float
    reason: str
    P: np.ndarray
    kind: Any = None
    type: ClassVar[str] = "widen"


@dataclass(frozen=True, eq=False)
class UpdateEvent(_Event):
    """The update at `time` s: P_prior, P_post (n, n), dx (n,) fed back, and the stacked
    dz (m,), H (m, n), R (m, m) as used."""
    time: float
    P_prior: np.ndarray
    P_post: np.ndarray
    dx: np.ndarray
    dz: np.ndarray
    H: np.ndarray
    R: np.ndarray
    type: ClassVar[str] = "update"
