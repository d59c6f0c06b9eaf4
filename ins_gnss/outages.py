"""GNSS outages: spans of time without fixes, as `evaluate`, `plot`, `batch` and `run` see them.

* An outage given by hand: 'START:END,...' (absolute times, s; parse_outages).
* The gaps of a GNSS file: consecutive fixes farther apart than gap_factor x the median fix
  interval (outages_from_gnss; the outage is the gap between the two fixes).
* The unaided tail: the fixes end before the solution (or the IMU log) does, longer than the same
  gap_factor x median interval (unaided_tail): from the last fix to the solution's end, the
  navigation runs on the IMU alone. `evaluate --gnss` counts it as an outage; `run` names it
  when it lasts NOTE_TAIL_S or more, with what the horizontal sigma grows to (UnaidedTail, a
  solution sink that watches the rows).

Numpy only (`run` imports this module; evaluate is not imported for it).
"""
from __future__ import annotations

import math

import numpy as np

from .errors import InputError

GAP_FACTOR = 3.0                 # default: an outage is longer than 3 median fix intervals
NOTE_TAIL_S = 10.0               # s: `run` names an unaided tail at least this long


def parse_outages(text, option: str = "--outages") -> list[tuple[float, float]]:
    """'START:END,START:END' or [(start, end), ...] (absolute times, s) -> sorted
    [(start, end)]; InputError naming option."""
    items = [p.strip() for p in text.split(",")] if isinstance(text, str) else list(text)
    spans = []
    for item in items:
        if isinstance(item, str) and not item:
            continue
        try:
            a, b = item.split(":") if isinstance(item, str) else item
            start, end = float(a), float(b)
        except (TypeError, ValueError):
            raise InputError(f"{option} {item!r}: expected START:END in seconds") from None
        if not (math.isfinite(start) and math.isfinite(end)) or end <= start:
            raise InputError(f"{option} {item!r}: END must be a number after START")
        spans.append((start, end))
    if not spans:
        raise InputError(f"{option} {text!r}: no START:END pair")
    return sorted(spans)


def outages_from_gnss(time, gap_factor: float = GAP_FACTOR,
                      end_time: float | None = None) -> list[tuple[float, float]]:
    """Gaps between GNSS fix times (s) longer than gap_factor x the median fix interval; with
    `end_time` (s, the solution's last epoch) also the unaided tail after the last fix, ending
    one double after end_time so that the last epoch is inside it (epochs strictly inside an
    outage are scored as in it)."""
    t = np.asarray(time, dtype=float)
    if t.size < 2:
        return []
    dt = np.diff(t)
    threshold = gap_factor * float(np.median(dt))
    spans = [(float(t[k]), float(t[k + 1])) for k in np.flatnonzero(dt > threshold)]
    tail = None if end_time is None else unaided_tail(t, end_time, gap_factor)
    if tail is None:
        return spans
    return spans + [(tail[0], float(np.nextafter(tail[1], math.inf)))]


def unaided_tail(time, end_time: float, gap_factor: float = GAP_FACTOR):
    """(last fix time, end_time) (s) when the fixes `time` end more than gap_factor x their
    median interval before `end_time` (the solution's or the IMU log's end), else None."""
    t = np.asarray(time, dtype=float)
    t = t[t <= end_time]
    if t.size < 2:
        return None
    if end_time - t[-1] > gap_factor * float(np.median(np.diff(t))):
        return float(t[-1]), float(end_time)
    return None


def horizontal_sigma(block: dict) -> np.ndarray:
    """sqrt(pos_std_n^2 + pos_std_e^2) (m) of solution rows {column: array}."""
    return np.hypot(np.asarray(block["pos_std_n"], float), np.asarray(block["pos_std_e"], float))


class UnaidedTail:
    """A solution sink for `run` that hands every block on to `sink` and watches for the
    unaided tail: the horizontal sigma (horizontal_sigma, m) of the first row at or after the
    last fix of `fix_times` (s) and of the last row. describe() names a tail of at least
    `min_seconds` (s; a few seconds at the end of a log are common and harmless), or None."""

    def __init__(self, sink, fix_times, gap_factor: float = GAP_FACTOR,
                 min_seconds: float = NOTE_TAIL_S):
        self.sink = sink
        self.fix_times = np.asarray(fix_times, dtype=float)
        self.gap_factor = gap_factor
        self.min_seconds = min_seconds
        self.last_fix = float(self.fix_times[-1]) if self.fix_times.size else math.inf
        self.at_last_fix = None          # (time s, horizontal sigma m) after the last fix
        self.end = None                  # (time s, horizontal sigma m) of the last row

    def __call__(self, block: dict):
        self.sink(block)
        time = np.asarray(block["time"], float)
        if not time.size or "pos_std_n" not in block:
            return
        if self.at_last_fix is None and time[-1] >= self.last_fix:
            k = int(np.searchsorted(time, self.last_fix))
            self.at_last_fix = (float(time[k]), float(horizontal_sigma(
                {n: block[n][k:k + 1] for n in ("pos_std_n", "pos_std_e")})[0]))
        self.end = (float(time[-1]), float(horizontal_sigma(
            {n: block[n][-1:] for n in ("pos_std_n", "pos_std_e")})[0]))

    def describe(self, gnss_path) -> str | None:
        """'GNSS: the fixes end T s before the IMU log ...: the horizontal sigma grows from a
        to b m', or None when there is no unaided tail (unaided_tail)."""
        if self.end is None or self.at_last_fix is None:
            return None
        tail = unaided_tail(self.fix_times, self.end[0], self.gap_factor)
        if tail is None or tail[1] - tail[0] < self.min_seconds:
            return None
        length = tail[1] - tail[0]
        return (f"{gnss_path}: the fixes end {length:.1f} s before the IMU log (last fix at "
                f"t={tail[0]:.3f} s, solution to t={tail[1]:.3f} s): the last {length:.1f} s "
                f"are unaided, and the horizontal sigma grows from {self.at_last_fix[1]:.3g} m "
                f"to {self.end[1]:.3g} m")
