"""The IMU side of the engine: the raw sample store (kept for re-runs after late measurements),
the running estimate of the nominal sampling interval, and the bridging of gaps.

Everything here works sample by sample in effect, however the samples arrive (one at a time or
in arrays of any size), so the navigation never depends on how the user pushes data:

- RawImu keeps the pushed rows (time, dtheta_b, dv_b) in one growable array, indexed by the
  global sample count, and drops what no re-run can need.
- NominalInterval: the nominal interval of sample k (global index) is the median of the
  intervals of the previous block of BLOCK samples (k // BLOCK - 1); in the first block, the
  median of the intervals before k. A fixed block partition of the sample count makes the
  estimate independent of where arrays begin and end, and it follows a log whose rate changes.
- bridge_gaps splits an interval longer than GAP_FACTOR nominal ones into nominal sub-steps.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

BLOCK = 64                     # samples per block of the nominal-interval estimate
GAP_FACTOR = 5.0               # an IMU interval longer than this many nominal ones is a gap
HELD_RATE_FRACTION = 0.5       # |dv| below this share of g dt over a gap: a dropped-samples row
G_FOR_GAPS = 9.8               # m/s^2: the specific force a gap's velocity increment is held to
RATE_MEMORY = 100              # samples before a gap whose rate scatter sizes its uncertainty
ANGULAR_ACCEL_ALLOWANCE = 0.1  # rad/s^2: how fast a vehicle's angular rate may change over a gap
JERK_ALLOWANCE = 1.0           # m/s^3: how fast its specific force may change over a gap


class RawImu:
    """Pushed IMU rows [time, dtheta_x..z, dv_x..z] by global sample index (0 = first pushed)."""

    def __init__(self, capacity=4096):
        self.data = np.empty((capacity, 7))
        self.first = 0            # global index of data[0]
        self.count = 0            # rows held

    @property
    def end(self) -> int:
        """Global index one past the last pushed row."""
        return self.first + self.count

    @property
    def last_time(self):
        return self.data[self.count - 1, 0] if self.count else None

    def _room(self, extra):
        if self.count + extra > len(self.data):
            grown = np.empty((max(2 * len(self.data), self.count + extra), 7))
            grown[:self.count] = self.data[:self.count]
            self.data = grown

    def append(self, row):
        """One row (7 floats)."""
        if self.count == len(self.data):
            self._room(1)
        self.data[self.count] = row
        self.count += 1

    def extend(self, time, dtheta_b, dv_b):
        n = len(time)
        self._room(n)
        block = self.data[self.count:self.count + n]
        block[:, 0], block[:, 1:4], block[:, 4:7] = time, dtheta_b, dv_b
        self.count += n

    def rows(self, start, stop) -> np.ndarray:
        """A copy of the rows with global indices [start, stop)."""
        return self.data[start - self.first:stop - self.first].copy()

    def times(self, start, stop) -> np.ndarray:
        """The time stamps (s) of the rows with global indices [start, stop): a view."""
        return self.data[start - self.first:stop - self.first, 0]

    def drop_before(self, index):
        """Forget the rows before global `index` (moves data only when it frees half the store)."""
        k = index - self.first
        if k <= 0 or k < self.count // 2 and k < len(self.data) // 2:
            return
        k = min(k, self.count)
        self.data[:self.count - k] = self.data[k:self.count]
        self.count -= k
        self.first += k


@dataclass
class NominalInterval:
    """Block-median estimate of the nominal IMU interval (see the module docstring)."""
    previous_block: float | None = None      # median interval of the last complete block, s
    current: tuple = ()                      # intervals of the block being filled, s
    block_start: int = 0                     # global index of the current block's first sample

    def copy(self) -> "NominalInterval":
        return NominalInterval(self.previous_block, self.current, self.block_start)

    def nominal(self, dt, first_index) -> np.ndarray:
        """Nominal interval (s, nan where unknown) for samples first_index.. with intervals dt,
        and advance the estimate past them."""
        n = len(dt)
        out = np.empty(n)
        i = 0
        while i < n:
            g = first_index + i
            if g >= self.block_start + BLOCK:           # the block is complete: roll over
                self.previous_block = float(np.median(self.current))
                self.block_start += BLOCK
                self.current = ()
            take = min(n - i, self.block_start + BLOCK - g)
            if self.previous_block is not None:
                out[i:i + take] = self.previous_block
                self.current = self.current + tuple(dt[i:i + take].tolist())
                if i + take < n:
                    self._whole_blocks(dt[i + take:], out[i + take:])
                return out
            else:                                         # first block: median of those before
                for k in range(i, i + take):
                    out[k] = float(np.median(self.current)) if self.current else math.nan
                    self.current = self.current + (float(dt[k]),)
            i += take
        return out

    def _whole_blocks(self, dt, out):
        """nominal() for samples that begin a block, the block before them complete (in
        self.current): out[k] = the median of block k // BLOCK - 1 of the stream, the blocks'
        medians in one np.median over rows (the same two middle values averaged as np.median
        of each block: the same bits), and the state as the sample-by-sample roll-over leaves
        it (the last block, complete or not, in self.current)."""
        m = len(dt)
        blocks = -(-m // BLOCK)                           # begun here, the last maybe partial
        medians = np.empty(blocks)
        medians[0] = float(np.median(self.current))
        if blocks > 1:
            medians[1:] = np.median(dt[:BLOCK * (blocks - 1)].reshape(blocks - 1, BLOCK), axis=1)
        out[:] = np.repeat(medians, BLOCK)[:m]
        self.previous_block = float(medians[-1])
        self.block_start += BLOCK * blocks
        self.current = tuple(dt[BLOCK * (blocks - 1):].tolist())


@dataclass(frozen=True)
class Gap:
    """A bridged gap: (start, end) s, and the constant-rate uncertainty to add to P at its end:
    1-sigma angular rate (rad/s) and specific force (m/s^2) per body axis."""
    start: float
    end: float
    omega_std: np.ndarray
    f_std: np.ndarray

    @property
    def length(self) -> float:
        return self.end - self.start


def rate_scatter(dtheta_b, dv_b, dt):
    """(std of angular rate rad/s, std of specific force m/s^2) per axis over the samples before
    a gap, with floors (and defaults for an unknown history)."""
    if len(dt) < 3:
        return np.full(3, 0.05), np.full(3, 1.0)
    return (dtheta_b / dt[:, None]).std(axis=0) + 1e-3, (dv_b / dt[:, None]).std(axis=0) + 0.05


def bridge_gaps(time, dtheta_b, dv_b, dt, nominal, history):
    """Split intervals longer than GAP_FACTOR nominal intervals into nominal sub-steps.

    By the contract the increments of such an interval cover the whole gap; but a logger that
    drops samples leaves increments of one nominal interval. The two are told apart by the
    velocity increment: over a gap of dt it must be near g dt unless in free fall, so one below
    HELD_RATE_FRACTION g dt is taken as a nominal-interval sample whose rate is held over the gap.
    Either way the rate is constant over the gap.

    time, dtheta_b, dv_b: the samples; dt their intervals; nominal their nominal intervals (nan:
    unknown, never a gap); history(): (dtheta_b, dv_b, dt) of up to RATE_MEMORY samples before
    the first one (for the rate scatter; called only when there is a gap). Returns (time, dtheta, dv, keep, gaps, gap_ends): keep False
    on the inserted sub-steps (they are not IMU epochs), gaps the Gap list, gap_ends the index of
    each gap's last sub-step in the returned arrays.
    """
    with np.errstate(invalid="ignore"):
        found = np.flatnonzero(dt > GAP_FACTOR * nominal)
    keep = np.ones(len(time), bool)
    if found.size == 0:
        return time, dtheta_b, dv_b, keep, [], []
    pieces_t, pieces_th, pieces_v, pieces_k = [], [], [], []
    gaps, ends = [], []
    begin, out_len = 0, 0
    history = history()
    for g in found:
        before = slice(max(0, g - RATE_MEMORY), g)
        th_hist = np.concatenate((history[0], dtheta_b[before]))[-RATE_MEMORY:]
        v_hist = np.concatenate((history[1], dv_b[before]))[-RATE_MEMORY:]
        dt_hist = np.concatenate((history[2], dt[before]))[-RATE_MEMORY:]
        omega_std, f_std = rate_scatter(th_hist, v_hist, dt_hist)
        m = int(math.ceil(dt[g] / nominal[g]))
        t_start = time[g] - dt[g]
        held = np.linalg.norm(dv_b[g]) < HELD_RATE_FRACTION * G_FOR_GAPS * dt[g]
        share = (dt[g] / m) / nominal[g] if held else 1.0 / m
        gaps.append(Gap(float(t_start), float(time[g]), omega_std, f_std))
        sub_keep = np.zeros(m, bool)
        sub_keep[-1] = True
        pieces_t += [time[begin:g], t_start + dt[g] * np.arange(1, m + 1) / m]
        pieces_th += [dtheta_b[begin:g], np.repeat(dtheta_b[g:g + 1] * share, m, axis=0)]
        pieces_v += [dv_b[begin:g], np.repeat(dv_b[g:g + 1] * share, m, axis=0)]
        pieces_k += [keep[begin:g], sub_keep]
        out_len += (g - begin) + m
        ends.append(out_len - 1)
        begin = g + 1
    pieces_t.append(time[begin:])
    pieces_th.append(dtheta_b[begin:])
    pieces_v.append(dv_b[begin:])
    pieces_k.append(keep[begin:])
    return (np.concatenate(pieces_t), np.concatenate(pieces_th), np.concatenate(pieces_v),
            np.concatenate(pieces_k), gaps, ends)
