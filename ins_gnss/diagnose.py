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
3. IMU-GNSS time offset (diagnose_offset.py): where the log-likelihood of the fixes'
   innovations (the terms of `ins-gnss tune`) peaks over a sweep of `[imu] time_offset`,
   refined by two parabolas, with its 1.92-nat interval; a finding when the config's value is
   more than 1.92 nats below the peak and 1 ms away, or when the sweep's best run is one of its
   ends (the peak may lie beyond).
4. Noise figures: the median NIS/dof of the position and velocity innovations of the run with
   the config's figures (the same run), against chi-square's median/dof (0.79 for 3 dof);
   beyond a factor NIS_FAR either way, a hint to run `ins-gnss tune`. Beside it, the
   autocorrelation of each kind's horizontal innovations (mean of north and east, de-meaned) at
   one update and at ACF_LAGS: near 0 (within 2/sqrt(N)) for a filter whose model holds, the
   fixes' error correlation the model misses where it is not ([gnss] correlation_time,
   correlated_fraction, velocity_latency).

5-7. The aiding sensors' files, when given (--magnetometer, --barometer, --heading):
   diagnose_sensors.py, without a filter run.

Checks 3 and 4 run the filter; they are left out when check 1 or 2 found a decisive mistake,
the IMU's axes are wrong or the [initial] attitude yaw is 180 deg off (the runs, with the
figures as given and a 5-deg yaw sigma, would only measure that). Sign convention throughout:
IMU time + time_offset = GNSS time. The report is formatted by diagnose_report.py.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from . import imu_axes, imu_stream, outages, pipeline, plausibility, tune
from .config import _SCHEMA, parse_config
from .datafiles import GnssData, ImuData
from .frames import euler_to_dcm
from .imu_blocks import BLOCK, VERTICAL_WINDOW, _blocks
from .units import STANDARD_GRAVITY

NIS_FAR = 2.0                  # median NIS/dof this factor off chi-square's median: tune it
ACF_LAGS = (1.0, 5.0, 10.0)    # s: the innovations' autocorrelation, beside one update's lag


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


def autocorrelation(series, lags_s=ACF_LAGS):
    """(spacing s, [(lag s, ACF)]) of a kind's innovations [(time s, dz)] (tune.InnovationTerms
    .innovations): the lag-k autocorrelation sum(x_i x_i+k) / sum(x_i^2) of each de-meaned
    horizontal component (north, east), averaged, at k = 1 and at each lag of lags_s in updates
    of the median spacing; None with fewer than 20 updates."""
    if len(series) < 20:
        return None
    t = np.array([x for x, _ in series])
    dz = np.array([d[:2] for _, d in series])
    dz = dz - dz.mean(axis=0)
    spacing = float(np.median(np.diff(t)))
    out = []
    for k in sorted({1} | {max(1, int(round(lag / spacing))) for lag in lags_s}):
        if k >= len(t) // 2:
            continue
        r = np.sum(dz[:-k] * dz[k:], axis=0) / np.sum(dz * dz, axis=0)
        out.append((k * spacing, float(np.mean(r))))
    return spacing, out


def chi2_median_per_dof(dof: int) -> float:
    """The median of chi-square(dof) / dof (0.789 for 3)."""
    from scipy.stats import chi2
    return float(chi2.median(dof) / dof)


def noise_check(fit: tune.Fit, document, sweep, sigma_columns,
                offset_findings=()) -> Check:
    """Check 4 (module docstring): the run with the config's figures, and with a time-offset
    finding (offset_findings: check 3's; sweep its diagnose_offset.OffsetSweep, or None) the
    run at the found offset too."""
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
                               "ratio": ratio, "autocorrelation": None}
        acf = autocorrelation(fit.hook(fit.values).innovations[kind])
        if acf is not None:
            check.lines.append(
                f"  {kind} innovations' autocorrelation (north, east): " + ", ".join(
                    f"{lag:.3g} s {r:.2f}" for lag, r in acf[1])
                + f" (white: within +-{2.0 / math.sqrt(fixes):.2f})")
            check.figures[kind]["autocorrelation"] = [[lag, r] for lag, r in acf[1]]
        if not 1.0 / NIS_FAR <= ratio <= NIS_FAR:
            far.append(f"{kind} {ratio:.2f} x")
    if sweep is not None and sweep.peak is not None:
        best = sweep.rounded_peak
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
