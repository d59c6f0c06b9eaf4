"""`ins-gnss diagnose`: what a log shows before it is tuned, one check at a time, each with its
figure, its uncertainty where it has one, and the config line to write when the config disagrees.

1. IMU: rate, gaps (intervals over imu_stream.GAP_FACTOR median ones, and over `[imu] max_gap`),
   units (median |specific force| in g; the gyro rotation against the accelerometers' gravity,
   plausibility.rotation_misfits; in turns the GNSS course change over the gyro yaw change and
   the GNSS speed over the IMU's lateral force / yaw rate, plausibility.turn_evidence) and axes
   (imu_axes.imu_axes: forward-left-up, backward-right-up, a negated z; without an [initial]
   attitude against a level vehicle), with the [initial] attitude yaw against the GNSS course
   (plausibility.start_heading: 180 deg off).
2. GNSS: rate, gaps (outages.outages_from_gnss: over 3 median intervals), the sigma columns and
   their medians, and the velocity's latency against the positions with its standard error
   (plausibility_gnss.velocity_latency; a finding where latency_note makes one for `run`).
3. IMU-GNSS time offset: the log-likelihood of the fixes' innovations (tune.Fit, the terms of
   `ins-gnss tune`: log L = -1/2 sum_k (dz_k^T S_k^-1 dz_k + log det S_k + m_k log 2 pi), the
   figures as given, every fix used) over a sweep of `[imu] time_offset` (OFFSET_SWEEP or
   --offsets, with the config's own value), then refined around the sweep's best by two
   parabolas through three runs each: the first at a fifth of the sweep's spacing, the second at
   the spacing where the parabola drops TARGET_DROP nats. The peak is the parabola's vertex t*,
   its interval t* +- sqrt(1.92 / c) with log L = L* - c (t - t*)^2 (the likelihood-ratio
   test's 95 % interval of one figure, 1.92 nats down). A finding when the config's value is
   more than 1.92 nats below the peak and OFFSET_RESOLUTION away; a finding without a config
   line when the sweep's best run is one of its ends (the peak may lie beyond).
4. Noise figures: the median NIS/dof of the position and velocity innovations of the run with
   the config's figures (the same run), against chi-square's median/dof (0.79 for 3 dof);
   beyond a factor NIS_FAR either way, a hint to run `ins-gnss tune`.

Checks 3 and 4 run the filter; they are left out when check 1 or 2 found a decisive mistake,
the IMU's axes are wrong or the [initial] attitude yaw is 180 deg off (the runs, with the
figures as given and a 5-deg yaw sigma, would only measure that). Sign convention throughout: IMU
time + time_offset = GNSS time. The report is formatted by diagnose_report.py.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from . import imu_axes, imu_stream, outages, pipeline, plausibility, tune
from .config import _SCHEMA, parse_config
from .datafiles import GnssData, ImuData
from .errors import InputError
from .frames import euler_to_dcm
from .imu_blocks import BLOCK, VERTICAL_WINDOW, _blocks
from .units import STANDARD_GRAVITY

OFFSET_SWEEP = tuple(round(-0.2 + 0.05 * k, 3) for k in range(9))   # s: -0.2 .. 0.2
OFFSET_RESOLUTION = 0.001      # s: as `ins-gnss tune` writes the offset (its rounding)
LIKELIHOOD_INTERVAL = tune.MIN_GAIN   # nats: 1.92, chi-square(1) 0.95 quantile / 2
REFINE_DIVISOR = 5.0           # the first parabola's spacing: the sweep's spacing / this
TARGET_DROP = 6.0              # nats the second parabola drops at its outer points (log L
                               # wobbles by ~1 nat at sub-ms changes: rtklibexplorer_drive)
MIN_STEP = 0.0005              # s: the second parabola's spacing at least
MAX_MOVES = 4                  # times a parabola's centre may step to a better neighbour
NIS_FAR = 2.0                  # median NIS/dof this factor off chi-square's median: tune it
PARABOLA_RUNS = 7              # runs of the refinement at most without moves (the bar's total)


@dataclass(frozen=True)
class Finding:
    """Something the log shows that the config does not say: which check, what, and the config
    line that says it (None where no single line does)."""
    check: str
    text: str
    config_line: str | None = None


@dataclass
class Check:
    """One check's report: its title, its lines of figures, its findings, its figures for the
    JSON file (diagnose_report.report_json)."""
    name: str
    lines: list = field(default_factory=list)
    findings: list = field(default_factory=list)
    figures: dict = field(default_factory=dict)


def _set_line(cause: str) -> str | None:
    """'[imu] mounting = [180, 0, 0]' from a plausibility cause that says 'set [imu] ...'."""
    found = re.search(r"set (\[\w+\] \w+ = \[[^\]]*\])", cause)
    return found.group(1) if found else None


def _gaps(dt, threshold):
    """(count, longest s, index of the longest) of the intervals dt over threshold."""
    over = np.flatnonzero(dt > threshold)
    if over.size == 0:
        return 0, 0.0, None
    k = int(over[np.argmax(dt[over])])
    return int(over.size), float(dt[k]), k


def key_value(document, section, key):
    """A config key's value as the document gives it (datasheet units), its default if absent."""
    return document.get(section, {}).get(key, _SCHEMA[section][key])


def mounting_dcm(document):
    """C_imu_b of the document's [imu] mounting (None for none)."""
    mounting = np.radians(np.asarray(key_value(document, "imu", "mounting"), float))
    return euler_to_dcm(*mounting) if np.any(mounting) else None


def imu_check(config, document, imu: ImuData, gnss: GnssData, findings) -> Check:
    """Check 1 (module docstring): `findings` are plausibility.check_inputs's on this log;
    config and document the same config (parsed, and as TOML data)."""
    check = Check("IMU")
    max_gap = float(key_value(document, "imu", "max_gap"))
    attitude = key_value(document, "initial", "attitude")
    part = imu.part(0, pipeline.PLAUSIBILITY_SAMPLES)
    dt = np.diff(imu.time)
    median = float(np.median(dt))
    count, longest, k = _gaps(dt, imu_stream.GAP_FACTOR * median)
    over_max = int(np.count_nonzero(dt > max_gap))
    check.lines.append(f"{len(imu)} samples ({imu.form}) over {imu.time[-1] - imu.time[0]:.1f} "
                       f"s: {1.0 / median:.1f} Hz")
    check.lines.append(
        f"gaps over {imu_stream.GAP_FACTOR:g} intervals ({imu_stream.GAP_FACTOR * median:.3g} s):"
        + (" none" if not count else f" {count}, longest {longest:.3f} s from "
           f"{imu.time[k]:.3f} s; {over_max} over [imu] max_gap = {max_gap:g} s"))
    C_imu_b = mounting_dcm(document)
    b = _blocks(part, C_imu_b)
    g = float(np.median(np.linalg.norm(b.f, axis=1))) if len(b.time) else math.nan
    misfits = plausibility.rotation_misfits(b, gnss)
    turns = plausibility.turn_evidence(b, gnss, gnss.lat, gnss.lon) if len(b.time) else None
    units = [f"median specific force {g:.3f} m/s^2 = {g / STANDARD_GRAVITY:.3f} g"]
    if misfits is not None:
        units.append(f"gyros against gravity: misfit {misfits[0]:.3g} m/s^2 as given, "
                     f"{misfits[1]:.3g} read as degrees ({misfits[2]} windows)")
    if turns is not None and turns.heading_ratio is not None:
        units.append(f"GNSS course change {turns.heading_ratio:.3f} x the gyro yaw change "
                     f"({turns.n_heading} turns)")
    if turns is not None and turns.speed_ratio is not None:
        units.append(f"GNSS speed {turns.speed_ratio:.3f} x lateral force / yaw rate "
                     f"({turns.n_speed} blocks)")
    check.lines.append("units: " + "; ".join(units))
    n = min(len(b.f), int(round(VERTICAL_WINDOW / BLOCK)))
    f_b = b.dv[:n].sum(axis=0) / b.dt[:n].sum() if n else np.full(3, math.nan)
    axes = [f for f in findings if f.path == str(imu.path)]
    assumed = ""
    if attitude is None:              # imu_axes needs a roll/pitch: a vehicle about level
        assumed = " (no [initial] attitude: against a level vehicle)"
        level_document = dict(document, initial=dict(document.get("initial", {}),
                                                     attitude=[0.0, 0.0, 0.0]))
        level = imu_axes.imu_axes(parse_config(level_document, "level"), part, gnss, b,
                                  C_imu_b)
        axes += [level] if level is not None else []
    check.lines.append(f"axes: mean specific force of the first {VERTICAL_WINDOW:g} s "
                       f"({f_b[0]:.2f}, {f_b[1]:.2f}, {f_b[2]:.2f}) m/s^2 in body axes"
                       + assumed + ("" if axes else ": forward-right-down as configured"))
    heading = [f for f in findings if "180 deg off" in f.cause]
    for f in axes + heading:
        line = _set_line(f.cause)
        if f in heading and attitude is not None:
            roll, pitch, yaw = (float(a) for a in attitude)
            line = f"[initial] attitude = [{roll:.6g}, {pitch:.6g}, {(yaw + 180.0) % 360.0:.6g}]"
        check.findings.append(Finding("imu" if f in axes else "heading",
                                      f"{f.problem}; likely cause: {f.cause}", line))
    check.figures = {
        "samples": len(imu), "form": imu.form, "duration_s": float(imu.time[-1] - imu.time[0]),
        "rate_hz": 1.0 / median,
        "gaps": {"threshold_s": imu_stream.GAP_FACTOR * median, "count": count,
                 "longest_s": longest, "longest_from": None if k is None else float(imu.time[k]),
                 "over_max_gap": over_max},
        "specific_force_g": g / STANDARD_GRAVITY,
        "rotation_misfit": None if misfits is None else {
            "as_given": misfits[0], "as_degrees": misfits[1], "windows": misfits[2]},
        "course_over_yaw": None if turns is None else turns.heading_ratio,
        "speed_ratio": None if turns is None else turns.speed_ratio,
        "mean_specific_force_b": [float(v) for v in f_b]}
    return check


def gnss_check(config, document, gnss: GnssData, findings) -> Check:
    """Check 2 (module docstring); config and document as for imu_check."""
    check = Check("GNSS")
    gnss_key = lambda key: float(key_value(document, "gnss", key))      # noqa: E731
    dt = np.diff(gnss.time)
    median = float(np.median(dt)) if dt.size else math.nan
    gaps = outages.outages_from_gnss(gnss.time)
    longest = max((e - s for s, e in gaps), default=0.0)
    check.lines.append(f"{len(gnss)} fixes over {gnss.time[-1] - gnss.time[0]:.1f} s: "
                       f"{1.0 / median:.2f} Hz")
    check.lines.append(f"gaps over {outages.GAP_FACTOR:g} intervals: "
                       + ("none" if not gaps else f"{len(gaps)}, longest {longest:.2f} s, "
                          f"{sum(e - s for s, e in gaps):.1f} s in all"))
    sigmas = {}
    for name, block in (("sigma_n,sigma_e,sigma_d", gnss.sigma_ned),
                        ("sigma_vn,sigma_ve,sigma_vd", gnss.sigma_vel)):
        if block is not None:
            sigmas.update(zip(name.split(","), (float(v) for v in np.median(block, axis=0))))
    if sigmas:
        check.lines.append("sigma columns, medians: " + ", ".join(
            f"{k} {v:.3g}" for k, v in sigmas.items()) + " (m, m/s)")
    else:
        check.lines.append(f"no sigma columns: the config's [gnss] sigma_horizontal "
                           f"{gnss_key('sigma_horizontal'):g} m, sigma_vertical "
                           f"{gnss_key('sigma_vertical'):g} m, sigma_velocity "
                           f"{gnss_key('sigma_velocity'):g} m/s")
    latency = plausibility.velocity_latency(gnss)
    if gnss.vel_ned is None:
        check.lines.append("velocity latency: no velocity columns")
    elif latency is None:
        check.lines.append(f"velocity latency: fewer than {plausibility.LATENCY_MIN_PAIRS} "
                           "consecutive fixes at the usual spacing")
    else:
        resolved = latency.standard_error < plausibility.LATENCY_RESOLVED
        check.lines.append(
            f"velocity latency {latency.latency:.3f} +- {latency.standard_error:.3f} s over "
            f"{latency.pairs} pairs of fixes (configured [gnss] velocity_latency = "
            f"{gnss_key('velocity_latency'):g} s)" + ("" if resolved else
                                                       ": not resolved (positions not RTK-grade)"))
        if plausibility.latency_note(config, gnss) is not None:
            check.findings.append(Finding(
                "velocity_latency", f"the velocity columns lag the positions by "
                f"{latency.latency:.3f} +- {latency.standard_error:.3f} s",
                f"[gnss] velocity_latency = {latency.latency:.3f}"))
    for f in findings:
        if f.path == str(gnss.path) and "180 deg off" not in f.cause:
            check.findings.append(Finding("gnss", f"{f.problem}; likely cause: {f.cause}",
                                          _set_line(f.cause)))
    check.figures = {
        "fixes": len(gnss), "duration_s": float(gnss.time[-1] - gnss.time[0]),
        "rate_hz": 1.0 / median,
        "gaps": {"count": len(gaps), "longest_s": longest,
                 "spans": [[s, e] for s, e in gaps]},
        "sigma_columns": bool(sigmas), "sigma_median": sigmas,
        "velocity_columns": gnss.vel_ned is not None,
        "velocity_latency": None if latency is None else {
            "estimate_s": latency.latency, "standard_error_s": latency.standard_error,
            "pairs": latency.pairs, "configured_s": gnss_key("velocity_latency")}}
    return check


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
        best = round(sweep.peak / OFFSET_RESOLUTION) * OFFSET_RESOLUTION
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


def chi2_median_per_dof(dof: int) -> float:
    """The median of chi-square(dof) / dof (0.789 for 3)."""
    from scipy.stats import chi2
    return float(chi2.median(dof) / dof)


def noise_check(fit: tune.Fit, document, sweep: OffsetSweep | None, sigma_columns,
                offset_findings=()) -> Check:
    """Check 4 (module docstring): the run with the config's figures, and with a time-offset
    finding (offset_findings: check 3's) the run at the found offset too."""
    check = Check("noise figures")
    expected = chi2_median_per_dof(3)
    names = ["gyro_arw", "accel_vrw", "gyro_bias_std", "accel_bias_std", "sigma_scale"]
    given = ", ".join(f"{tune.FIGURES[k].name} {tune.figure_value(document, tune.FIGURES[k]):g} "
                      f"{tune.FIGURES[k].unit}" for k in names)
    check.lines.append(f"the config's figures: {given}"
                       + ("" if sigma_columns else " (times [gnss] sigma_*: no sigma columns)"))
    kinds = fit.kinds(fit.values)
    check.figures = {"expected_median_nis_per_dof": expected}
    far = []
    for kind, (fixes, log_l, median, _) in kinds.items():
        ratio = median / expected
        check.lines.append(f"{kind}: median NIS/dof {median:.3f} over {fixes} fixes "
                           f"(chi-square: {expected:.3f}, ratio {ratio:.2f}); log L {log_l:.1f}")
        check.figures[kind] = {"fixes": fixes, "median_nis_per_dof": median, "log_l": log_l,
                               "ratio": ratio}
        if not 1.0 / NIS_FAR <= ratio <= NIS_FAR:
            far.append(f"{kind} {ratio:.2f} x")
    if sweep is not None and sweep.peak is not None:
        best = round(sweep.peak / OFFSET_RESOLUTION) * OFFSET_RESOLUTION
        if any(f.check == "time_offset" for f in offset_findings):
            at = fit.kinds(dict(fit.values, time_offset=round(best, 6)))
            check.lines.append(f"with time_offset = {best:.6g}: " + ", ".join(
                f"{k} {m:.3f}" for k, (_, _, m, _) in at.items()))
            check.figures["at_peak_offset"] = {k: m for k, (_, _, m, _) in at.items()}
    if far:
        check.findings.append(Finding(
            "noise", f"the innovations' median NIS/dof is {', '.join(far)} what the config's "
            "figures predict: run `ins-gnss tune IMU_CSV GNSS_CSV -c CONFIG -o TUNED_TOML`"))
    return check
