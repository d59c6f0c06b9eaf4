"""`ins-gnss diagnose`'s IMU-GNSS time offset (check 3 of diagnose.py): where the
log-likelihood of the fixes' innovations peaks over `[imu] time_offset` (IMU time + time_offset
= GNSS time).

log L = -1/2 sum_k (dz_k^T S_k^-1 dz_k + log det S_k + m_k log 2 pi) over the GNSS updates of a
run (tune.Fit: the terms of `ins-gnss tune`, the config's figures as given, every fix used, each
candidate scored on the fixes of the run with the config's own offset). The sweep is
OFFSET_SWEEP or --offsets with the config's value; around its best run two parabolas of three
runs each refine it: the first spaced a REFINE_DIVISOR-th of the sweep's spacing, the second
where the first predicts a drop of TARGET_DROP nats (at least MIN_STEP); a parabola whose middle
run is not the best of its three steps to the better side first (MAX_MOVES at most). With log L
= L* - c (t - t*)^2 through the last three, the peak is t* and its interval t* +- sqrt(1.92 / c):
the likelihood-ratio test's 95 % interval of one figure (1.92 nats = chi-square(1) 0.95 / 2).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import tune
from .diagnose import Check, Finding
from .errors import InputError

OFFSET_SWEEP = tuple(round(-0.2 + 0.05 * k, 3) for k in range(9))   # s: -0.2 .. 0.2
OFFSET_RESOLUTION = 0.001      # s: as `ins-gnss tune` writes the offset (its rounding)
LIKELIHOOD_INTERVAL = tune.MIN_GAIN   # nats: 1.92, chi-square(1) 0.95 quantile / 2
REFINE_DIVISOR = 5.0           # the first parabola's spacing: the sweep's spacing / this
TARGET_DROP = 6.0              # nats the second parabola drops at its outer points (log L
                               # wobbles by ~1 nat at sub-ms changes: rtklibexplorer_drive)
MIN_STEP = 0.0005              # s: the second parabola's spacing at least
MAX_MOVES = 4                  # times a parabola's centre may step to a better neighbour
PARABOLA_RUNS = 7              # runs of the refinement at most without moves (the bar's total)


def parse_offsets(text) -> list[float]:
    """--offsets: comma- or space-separated seconds, at least 3 distinct, each within
    [-10, 10] (the key's range); InputError naming the bad item."""
    values = []
    for item in str(text).replace(",", " ").split():
        try:
            value = float(item)
        except ValueError:
            raise InputError(f"--offsets: {item!r} is not a number of seconds") from None
        if not math.isfinite(value) or abs(value) > 10.0:
            raise InputError(f"--offsets: {item!r}: an offset in s within [-10, 10]")
        values.append(value)
    if len(set(values)) < 3:
        raise InputError(f"--offsets {text!r}: at least 3 different offsets (s), e.g. "
                         "-0.1,0,0.1")
    return sorted(set(values))


def _parabola(x, y):
    """(vertex, curvature c, peak value) of the parabola through 3 points, log L = peak -
    c (x - vertex)^2; c <= 0 (no peak): vertex the middle point, peak its value."""
    a, b, c0 = np.polyfit(np.asarray(x) - x[1], y, 2)
    if not a < 0.0:
        return float(x[1]), 0.0, float(y[1])
    vertex = -b / (2.0 * a)
    return float(x[1] + vertex), float(-a), float(c0 - b * b / (4.0 * a))


@dataclass
class OffsetSweep:
    """What the sweep of [imu] time_offset found (time_offset_check): every run (s, nats), the
    best of the sweep, the refined peak and its 1.92-nat half-width (None where the likelihood
    has no peak inside the sweep), log L at the peak and at the config's value."""
    runs: list
    configured: float
    best: float
    peak: float | None = None
    half_width: float | None = None
    peak_log_l: float | None = None
    configured_log_l: float = math.nan
    edge: bool = False

    @property
    def rounded_peak(self) -> float | None:
        """The peak as a config line writes it (a multiple of OFFSET_RESOLUTION), or None."""
        if self.peak is None:
            return None
        return float(f"{round(self.peak / OFFSET_RESOLUTION) * OFFSET_RESOLUTION:.6g}")


def sweep_offsets(fit: tune.Fit, configured: float, offsets) -> OffsetSweep:
    """Check 3's runs (module docstring) on a tune.Fit: the sweep, then the two parabolas."""
    def score(x):
        x = round(float(x), 6)
        return x, fit.log_likelihood(dict(fit.values, time_offset=x))

    first = score(configured)                        # the fixes every run is scored on
    runs = {first[0]: first[1]}
    for x in offsets:
        runs.setdefault(*score(x))
    grid = sorted(runs)
    k = int(np.argmax([runs[x] for x in grid]))
    out = OffsetSweep([], configured, grid[k], configured_log_l=first[1])
    if k in (0, len(grid) - 1) or not np.isfinite(runs[grid[k]]):
        out.edge = True
    else:
        lo, mid, hi = grid[k - 1], grid[k], grid[k + 1]
        centre = _parabola((lo, mid, hi), [runs[lo], runs[mid], runs[hi]])[0]
        step = max(round(min(mid - lo, hi - mid) / REFINE_DIVISOR, 4), MIN_STEP)
        for final in (False, True):
            for _ in range(MAX_MOVES + 1):
                centre = round(min(max(centre, lo), hi), 4)
                xs = (centre - step, centre, centre + step)
                ys = [runs.setdefault(*score(x)) for x in xs]
                if ys[1] >= max(ys[0], ys[2]):
                    break
                centre = xs[0] if ys[0] > ys[2] else xs[2]
            vertex, curvature, peak = _parabola(xs, ys)
            if curvature <= 0.0:
                break
            centre = min(max(vertex, xs[0]), xs[2])
            if not final:
                step = min(max(round(math.sqrt(TARGET_DROP / curvature), 4), MIN_STEP), step)
        if curvature > 0.0:
            out.peak, out.peak_log_l = centre, peak
            out.half_width = math.sqrt(LIKELIHOOD_INTERVAL / curvature)
    out.runs = sorted(runs.items())
    return out


def time_offset_check(sweep: OffsetSweep, fixes: int) -> Check:
    """Check 3's report from its sweep."""
    check = Check("IMU-GNSS time offset")
    best_log_l = max(v for _, v in sweep.runs)
    check.lines.append(
        f"log-likelihood of {fixes} GNSS updates' innovations over {len(sweep.runs)} runs of [imu] "
        f"time_offset from {sweep.runs[0][0]:g} to {sweep.runs[-1][0]:g} s (IMU time + "
        "time_offset = GNSS time; the config's figures as given, every fix used)")
    shown = ", ".join(f"{x:+.4g}: {v - best_log_l:.1f}" for x, v in sweep.runs)
    check.lines.append(f"log L below the best run (nats): {shown}")
    line = None
    if sweep.peak is not None:
        best = sweep.rounded_peak
        drop = max(sweep.peak_log_l, best_log_l) - sweep.configured_log_l
        check.lines.append(
            f"peak {sweep.peak:+.4f} s +- {sweep.half_width:.4f} s (1.92 nats down: "
            f"{sweep.peak - sweep.half_width:+.4f} .. {sweep.peak + sweep.half_width:+.4f} s); "
            f"the config's {sweep.configured:g} s is {drop:.1f} nats below it")
        if drop >= LIKELIHOOD_INTERVAL and abs(best - sweep.configured) >= OFFSET_RESOLUTION:
            line = f"[imu] time_offset = {best:.6g}"
            check.findings.append(Finding(
                "time_offset", f"the fixes' innovations are most likely with the IMU clock "
                f"{sweep.peak:+.4f} +- {sweep.half_width:.4f} s off, not {sweep.configured:g} "
                f"s ({drop:.1f} nats)", line))
    elif sweep.edge:
        text = (f"log L is highest at the sweep's end, {sweep.best:g} s, and may rise beyond "
                "it: widen the sweep (--offsets)")
        check.lines.append(text)
        check.findings.append(Finding("time_offset", text))
    else:
        check.lines.append("no peak: the likelihood is flat around the sweep's best, the log "
                           "cannot tell the offset")
    check.figures = {
        "configured_s": sweep.configured, "best_run_s": sweep.best, "peak_s": sweep.peak,
        "half_width_s": sweep.half_width,
        "interval_s": None if sweep.peak is None else [sweep.peak - sweep.half_width,
                                                       sweep.peak + sweep.half_width],
        "peak_log_l": sweep.peak_log_l, "configured_log_l": sweep.configured_log_l,
        "at_sweep_edge": sweep.edge, "fixes": fixes,
        "sweep": [[x, v] for x, v in sweep.runs], "config_line": line}
    return check
