"""Plausibility of a run: mistakes that stay inside every range check (wrong units, swapped
columns) found by letting the files contradict each other, and named.

Two layers (pipeline.run_files uses both; `--force` turns their errors into warnings):

1. Before navigating, cheap tests that are decisive on their own (`check_inputs`):
   * `positions_vs_velocity` (plausibility_gnss.py, with the other checks of the GNSS file
     alone) -- the GNSS file's positions against its own velocity columns:
     displacement over spans of SPAN s from lat/lon against the integral of vel_n, vel_e.
     Positions in radians move 57.3x too little; swapped lat/lon mirror the track about the
     north-east diagonal. Each hypothesis is tried; the one that makes the file agree is named.
   * `specific_force_level` -- the median |f| is about 1 g for any vehicle on Earth (3.28 g:
     feet).
   * `radian_box` -- every fix within pi/2 of the equator and pi of the prime meridian (in
     degrees: open Atlantic south of Ghana, no land) is what lat/lon in radians look like.
   * `gyro_vs_accelerometers` -- over windows of GRAVITY_WINDOW s, the gyro-integrated rotation
     theta must turn the measured specific force: f(t1) = exp(-[theta x]) f(t0) (body axes;
     the change of the vehicle's own acceleration is the noise). Gyro in degrees predicts 57x
     the rotation that the accelerometers show.
   * `turns` -- in turns, the GNSS course change against the gyro yaw change about the
     vertical (ratio 1; 1/57 for gyro in degrees; negative for a mirrored track, i.e. swapped
     lat/lon), and the GNSS speed against the speed the IMU implies, v = f_lateral / omega_down
     (ratio 1; 1/57 for positions in radians, 57 for gyro in degrees).
   * `start_heading` -- the configured yaw carried by the gyros against the GNSS course (a
     course about 180 deg off it is named as a yaw 180 deg off: a hint, as a vehicle may start
     by reversing; the filter usually turns it around, so pipeline.run_files prints it as a
     note when the run passes).
   * `imu_axes` (imu_axes.py) -- the mean specific force of the first VERTICAL_WINDOW s
     against the gravity direction of the [initial] attitude roll/pitch: far off, the IMU's
     axes (forward-left-up, ROS's REP 103, above all) are named with the [imu] mounting that
     undoes them.
2. After the run, the universal test on the innovations (`check_innovations`): most fixes
   rejected, or a median NIS/dof orders of magnitude above 1, fails the run; the cause is
   named from the layer-1 evidence when there is any (suggestive findings count here), else
   the message says what the innovations show and nothing more.

The innovation test needs only a sequence of per-fix records with attributes `time` (s),
`nis` (-), `dof` (int) and `accepted` (bool); pipeline.update_records supplies them.
Every threshold below is stated with the margin it keeps against the shipped real logs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import alignment
from .errors import Finding, PlausibilityError  # noqa: F401 (API: plausibility.Finding, ...)
from .datafiles import GnssData, ImuData
from .frames import wrap_pi
from .plausibility_gnss import (  # noqa: F401 (API: plausibility.velocity_latency, ...)
    AGREE, DISAGREE, LATENCY_MARGIN, LATENCY_MIN_PAIRS, LATENCY_RESOLVED, MIN_DISPLACEMENT,
    MIN_SPANS, SPAN, LatencyEstimate, _displacement, _hypotheses, _spans, latency_note,
    positions_vs_velocity, radian_box, velocity_latency, velocity_misfits)
from .imu_blocks import (  # noqa: F401 (API: plausibility.BLOCK, ...)
    BLOCK, MIN_LATERAL, MIN_SPEED, MIN_TURN_RATE, MIN_TURNS, MIN_WINDOWS, TURN_SPAN,
    VERTICAL_WINDOW, _Blocks, _blocks, _vertical_rates)
from .units import DEG          # rad per degree (the factor every unit mistake here is)
from .units import RAD_TO_DEG   # 57.2958: the ratio the tests look for
from .units import STANDARD_GRAVITY as G_NOMINAL   # m/s^2

# gyro_vs_accelerometers
GRAVITY_WINDOW = 1.0       # s
MIN_TILT = 0.5             # m/s^2: a window counts when the gyros (as given) turn f this much
QUIET = 1.0                # m/s^2: and |f| stays within this of its median at both ends
QUIET_ACCEL = 0.5          # m/s^2: and the GNSS velocity changes less than this over
QUIET_SPAN = 2.0           # s either side (turns, coordinated ones above all, are left out)
ROTATION_MISFIT = 4.0      # as-given misfit over the degrees-hypothesis misfit (real logs: < 1)

# specific_force_level
GRAVITY_RANGE = (0.7, 1.5) # g: the median |f| of any log (real logs: 0.99-1.01)
FEET_PER_METRE = 1.0 / 0.3048

# turns
MAX_COURSE_STD = 5.0 * DEG
MIN_COURSE_CHANGE = 10.0 * DEG

# start_heading
HEADING_SPAN = 120.0       # s after the first IMU row
HEADING_OFF = 45.0 * DEG   # course this far from the yaw (and not reversing): wrong
HEADING_ON = 15.0 * DEG    # a hypothesis this close explains it
HEADING_COURSE_STD = 20.0 * DEG   # course epochs noisier than this are left out (a median of many)

# innovations (calibrated against data/real; see check_innovations)
MAX_REJECTED = 0.5
MAX_MEDIAN_NIS_PER_DOF = 100.0
MIN_FIXES = 10


# ----------------------------------------------------------------------------- IMU blocks

def _rotate(v, phi):
    """exp([phi x]) v for rows of v and phi (Rodrigues)."""
    angle = np.linalg.norm(phi, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(angle > 1e-12, phi / angle, 0.0)
    c, s = np.cos(angle), np.sin(angle)
    return v * c + np.cross(k, v) * s + k * np.sum(k * v, axis=1, keepdims=True) * (1.0 - c)


def _gnss_quiet(time, gnss: GnssData | None):
    """At each time (s): does the GNSS velocity (alignment.course_over_ground: the columns or
    position differences) change by less than QUIET_ACCEL over +-QUIET_SPAN s? Without a GNSS
    velocity near a time, False there; without `gnss`, True everywhere."""
    if gnss is None:
        return np.ones(len(time), bool)
    series = alignment.course_over_ground(gnss)
    if series.time.size < 2:
        return np.zeros(len(time), bool)
    v = series.speed[:, None] * np.column_stack((np.cos(series.course), np.sin(series.course)))

    def at(t):
        k = np.clip(np.searchsorted(series.time, t), 1, series.time.size - 1)
        near = np.minimum(np.abs(series.time[k] - t), np.abs(series.time[k - 1] - t)) < 1.5
        return np.column_stack([np.interp(t, series.time, v[:, c]) for c in (0, 1)]), near

    (v0, ok0), (v1, ok1) = at(time - QUIET_SPAN), at(time + QUIET_SPAN)
    return ok0 & ok1 & (np.linalg.norm(v1 - v0, axis=1) / (2 * QUIET_SPAN) < QUIET_ACCEL)


def rotation_misfits(b: _Blocks, gnss: GnssData | None = None):
    """(median misfit as given, median misfit read as degrees (m/s^2), windows), or None
    with fewer than MIN_WINDOWS windows.

    Window from block s to block e = s + GRAVITY_WINDOW/BLOCK: theta = gyro rotation between
    the two blocks' mid-times; prediction f_e = exp(-[k theta x]) f_s for k = 1 (as given) and
    k = pi/180 (the file in degrees); misfit |f_e - prediction|. Windows count where the
    as-given rotation turns f_s by > MIN_TILT and |f| is within QUIET of its median at both
    ends and the GNSS shows no acceleration (_gnss_quiet: in a coordinated turn the gravity
    tilt and the centripetal acceleration cancel in f; a car's centripetal acceleration turns
    with the body). The vehicle's remaining acceleration changes are the noise.
    """
    n = int(round(GRAVITY_WINDOW / BLOCK))
    if len(b.time) <= n + 1:
        return None
    f = b.f
    s = np.arange(0, len(f) - n, max(1, n // 2))
    e = s + n
    cum = np.concatenate((np.zeros((1, 3)), np.cumsum(b.dtheta, axis=0)))
    theta = cum[e] - cum[s + 1] + 0.5 * (b.dtheta[s] + b.dtheta[e])    # mid-block to mid-block
    norm = np.linalg.norm(f, axis=1)
    g = float(np.median(norm))
    quiet = ((np.abs(norm[s] - g) < QUIET) & (np.abs(norm[e] - g) < QUIET)
             & _gnss_quiet(0.5 * (b.time[s] + b.time[e]), gnss))
    given = _rotate(f[s], -theta)
    counts = quiet & (np.linalg.norm(given - f[s], axis=1) > MIN_TILT)
    if counts.sum() < MIN_WINDOWS:
        return None
    s, e, theta, given = s[counts], e[counts], theta[counts], given[counts]
    return (float(np.median(np.linalg.norm(f[e] - given, axis=1))),
            float(np.median(np.linalg.norm(f[e] - _rotate(f[s], -theta * DEG), axis=1))),
            int(counts.sum()))


def gyro_vs_accelerometers(imu: ImuData, gnss: GnssData | None = None,
                           blocks: _Blocks | None = None) -> Finding | None:
    """Does the gyro rotation (as given) turn the measured specific force as it changes?
    Decisive when the degrees reading fits ROTATION_MISFIT times better (rotation_misfits)."""
    measured = rotation_misfits(blocks if blocks is not None else _blocks(imu), gnss)
    if measured is None or measured[0] <= ROTATION_MISFIT * measured[1]:
        return None
    misfit_given, misfit_deg, windows = measured
    return Finding(str(imu.path), f"the gyros turn gravity in the body frame far more than the "
                   f"accelerometers show (median misfit {misfit_given:.3g} m/s^2 over "
                   f"{windows} windows of {GRAVITY_WINDOW:g} s; {misfit_deg:.3g} m/s^2 "
                   "with the gyros read as degrees)", _gyro_in_degrees(imu))


def _gyro_in_degrees(imu: ImuData) -> str:
    if imu.form == "increments":
        return "gyro increments in degrees (dtheta_x..z in deg instead of rad)"
    return "gyro rates in degrees (gyro_x..z in deg/s instead of rad/s)"


def specific_force_level(imu: ImuData, b: _Blocks) -> Finding | None:
    """The median |f| of the blocks is gravity (within GRAVITY_RANGE) for any vehicle on
    Earth; outside, the cause is named when a unit factor (FEET_PER_METRE) explains it."""
    if len(b.time) == 0:
        return None
    median = float(np.median(np.linalg.norm(b.f, axis=1)))
    low, high = GRAVITY_RANGE
    if low * G_NOMINAL <= median <= high * G_NOMINAL:
        return None
    cols = "dvel_x..z" if imu.form == "increments" else "accel_x..z"
    what = (f"the median specific force is {median:.4g} m/s^2 = {median / G_NOMINAL:.3g} g, "
            "where any vehicle on Earth shows about 1 g")
    if abs(median / (G_NOMINAL * FEET_PER_METRE) - 1.0) < 0.05:
        return Finding(str(imu.path), what, f"{cols} in feet instead of metres")
    return Finding(str(imu.path), what, f"{cols} in a wrong unit or scale")


# ----------------------------------------------------------------------------- IMU and GNSS

def _course(gnss: GnssData, lat, lon, use_velocity=True):
    """alignment.course_over_ground of the file with lat/lon replaced."""
    data = GnssData(gnss.path, gnss.time, lat, lon, gnss.height, gnss.sigma_ned,
                    gnss.vel_ned if use_velocity else None,
                    gnss.sigma_vel if use_velocity else None)
    return alignment.course_over_ground(data)


@dataclass(frozen=True)
class TurnEvidence:
    """Over turns: GNSS course change / gyro yaw change (heading_ratio, the least-squares
    slope over n_heading turns) and GNSS speed / IMU-implied speed (speed_ratio, the median
    over n_speed blocks); None where too few turns."""
    heading_ratio: float | None
    n_heading: int
    speed_ratio: float | None
    n_speed: int


def turn_evidence(b: _Blocks, gnss: GnssData, lat, lon, use_velocity=True) -> TurnEvidence:
    """See the module docstring (`turns`)."""
    yaw_rate, lateral = _vertical_rates(b)
    yaw = np.concatenate(([0.0], np.cumsum(yaw_rate)))
    t_yaw = np.concatenate(([b.time[0] - b.dt[0]], b.time))
    series = _course(gnss, lat, lon, use_velocity)
    t, chi, speed, std = series.time, series.course, series.speed, series.course_std
    inside = (t > t_yaw[0]) & (t < t_yaw[-1])
    t, chi, speed, std = t[inside], chi[inside], speed[inside], std[inside]
    heading, n_heading = None, 0
    if t.size > 1:
        q = np.searchsorted(t, t + TURN_SPAN - 1e-6)
        p = np.flatnonzero(q < t.size)
        q = q[p]
        good = ((t[q] - t[p] <= 1.5 * TURN_SPAN) & (speed[p] > MIN_SPEED)
                & (speed[q] > MIN_SPEED) & (std[p] < MAX_COURSE_STD) & (std[q] < MAX_COURSE_STD))
        d_chi = wrap_pi(chi[q] - chi[p])
        d_yaw = np.interp(t[q], t_yaw, yaw) - np.interp(t[p], t_yaw, yaw)
        turns = good & (np.abs(d_chi) > MIN_COURSE_CHANGE) & (np.abs(d_yaw) > 1e-6)
        n_heading = int(turns.sum())
        if n_heading >= MIN_TURNS:     # least-squares slope: robust to a few noisy courses
            heading = float(np.sum(d_chi[turns] * d_yaw[turns]) / np.sum(d_yaw[turns] ** 2))
    speed_ratio, n_speed = None, 0
    omega = yaw_rate / b.dt
    near = np.abs(np.interp(b.time, t, t) - b.time) < 1.0 if t.size else np.zeros(len(b.time), bool)
    windows = (near & (np.abs(omega) > MIN_TURN_RATE) & (np.abs(lateral) > MIN_LATERAL)
               & (lateral * omega > 0))
    n_speed = int(windows.sum())
    if n_speed >= MIN_TURNS:
        v_imu = lateral[windows] / omega[windows]
        v_gnss = np.interp(b.time[windows], t, speed)
        speed_ratio = float(np.median(v_gnss / v_imu))
    return TurnEvidence(heading, n_heading, speed_ratio, n_speed)


def _near(value, target, factor=2.0):
    return value is not None and target / factor < value < target * factor


def turns(imu: ImuData, gnss: GnssData, blocks: _Blocks | None = None) -> Finding | None:
    """Name a unit or axis mistake from the turns (module docstring); None when the turns
    agree or there are too few."""
    b = blocks if blocks is not None else _blocks(imu)
    if len(b.time) < 10:
        return None
    ev = turn_evidence(b, gnss, gnss.lat, gnss.lon)
    heading = (f"the GNSS course turns {ev.heading_ratio:.3g} x as much as the gyros "
               f"(over {ev.n_heading} turns of {TURN_SPAN:g} s)"
               if ev.heading_ratio is not None else None)
    speed = (f"the GNSS speed is {ev.speed_ratio:.3g} x what the IMU's turns imply "
             f"(lateral specific force / yaw rate, median over {ev.n_speed} blocks)"
             if ev.speed_ratio is not None else None)
    if _near(ev.heading_ratio, DEG) or (_near(ev.speed_ratio, RAD_TO_DEG)
                                        and not _near(ev.heading_ratio, 1.0)):
        return Finding(str(imu.path), "; ".join(x for x in (heading, speed) if x),
                       _gyro_in_degrees(imu))
    if _near(ev.speed_ratio, DEG):
        cause = ("lat/lon in radians instead of degrees" if "radians" in _hypotheses(gnss)
                 else "GNSS positions in the wrong unit")
        return Finding(str(gnss.path), speed, cause)
    if ev.heading_ratio is not None and ev.heading_ratio < -0.5:
        hyp = _hypotheses(gnss)
        if "swapped" in hyp:
            back = turn_evidence(b, gnss, *hyp["swapped"], use_velocity=False)
            if _near(back.heading_ratio, 1.0):
                return Finding(str(gnss.path), f"{heading}: the turns are reversed",
                               "lat and lon swapped (swapped back, course and gyros agree: "
                               f"ratio {back.heading_ratio:.2f})")
        return Finding(str(gnss.path), f"{heading}: the turns are reversed",
                       "a mirrored track (lat and lon swapped?) or an IMU z axis pointing up",
                       decisive=False)
    return None


def heading_offset(yaw0, b: _Blocks, gnss: GnssData, lat, lon, use_velocity=True):
    """Median wrap(course - yaw) (rad) over the first HEADING_SPAN s of motion, yaw = yaw0 (rad,
    at the first IMU row) plus the gyro yaw change; None with fewer than MIN_TURNS epochs."""
    yaw_rate, _ = _vertical_rates(b)
    yaw = yaw0 + np.concatenate(([0.0], np.cumsum(yaw_rate)))
    t_yaw = np.concatenate(([b.time[0] - b.dt[0]], b.time))
    series = _course(gnss, lat, lon, use_velocity)
    ok = ((series.time > t_yaw[0]) & (series.time < min(t_yaw[-1], t_yaw[0] + HEADING_SPAN))
          & (series.speed > MIN_SPEED) & (series.course_std < HEADING_COURSE_STD))
    if ok.sum() < MIN_TURNS:
        return None
    return float(np.median(wrap_pi(series.course[ok] - np.interp(series.time[ok], t_yaw, yaw))))


def start_heading(config, imu: ImuData, gnss: GnssData,
                  blocks: _Blocks | None = None) -> Finding | None:
    """The configured yaw ([initial] attitude) against the GNSS course (heading_offset): off by
    > HEADING_OFF (and not reversing) while swapped lat/lon agree within HEADING_ON is
    decisive; off without that explanation is a hint only (crab angles, a wrong yaw)."""
    if config.initial.attitude is None:
        return None
    b = blocks if blocks is not None else _blocks(imu)
    if len(b.time) < 10:
        return None
    yaw0 = float(config.initial.attitude[2])
    given = heading_offset(yaw0, b, gnss, gnss.lat, gnss.lon)
    if given is None or abs(given) < HEADING_OFF:
        return None
    what = (f"the GNSS course is {math.degrees(given):.0f} deg off the [initial] attitude yaw "
            f"carried by the gyros (median over the first {HEADING_SPAN:g} s of motion)")
    if abs(given) > math.pi - HEADING_ON:
        course = math.degrees(yaw0 + given) % 360.0
        return Finding(str(gnss.path), what, "[initial] attitude yaw looks 180 deg off: the "
                       f"GNSS course says about {course:.0f} deg (or the vehicle starts by "
                       "reversing)", decisive=False, note=True)
    if abs(given) > math.pi - HEADING_OFF:
        return None
    hyp = _hypotheses(gnss)
    if "swapped" in hyp:
        back = heading_offset(yaw0, b, gnss, *hyp["swapped"], use_velocity=False)
        if back is not None and abs(back) < HEADING_ON:
            return Finding(str(gnss.path), what, f"lat and lon swapped (swapped back, course "
                           f"and yaw agree to {abs(math.degrees(back)):.1f} deg)")
    return Finding(str(gnss.path), what, "a wrong [initial] attitude yaw or a mirrored GNSS "
                   "track", decisive=False)


# ----------------------------------------------------------------------------- layer 1

def check_inputs(config, imu: ImuData, gnss: GnssData, C_imu_b=None) -> list[Finding]:
    """Layer 1: every finding, most specific first (decisive ones stop the run). `imu` in its
    own axes; C_imu_b rotates them into the body frame ([imu] mounting)."""
    from . import imu_axes               # it builds on this module's blocks and Finding
    blocks = _blocks(imu, C_imu_b)
    findings = []
    for check in (lambda: specific_force_level(imu, blocks),
                  lambda: positions_vs_velocity(gnss),
                  lambda: turns(imu, gnss, blocks),
                  lambda: gyro_vs_accelerometers(imu, gnss, blocks),
                  lambda: imu_axes.imu_axes(config, imu, gnss, blocks, C_imu_b),
                  lambda: start_heading(config, imu, gnss, blocks),
                  lambda: radian_box(gnss)):
        found = check()
        if found is not None:
            findings.append(found)
    findings.sort(key=lambda f: not f.decisive)
    return findings


def notes(findings, warnings=()) -> list[str]:
    """The findings worth a note line after a run that passed (Finding.note: the filter turned
    the mistake around, but the solution before that is off), those already in `warnings`
    (the run's --force warnings) left out."""
    said = {w.cause for w in warnings}
    return [f"{f.message()} (the run passed: the filter corrected it, the solution before "
            "that is off)" for f in findings if f.note and f.cause not in said]


# ----------------------------------------------------------------------------- layer 2

@dataclass(frozen=True)
class InnovationSummary:
    fixes: int
    rejected_fraction: float
    median_nis_per_dof: float
    dof: tuple[int, ...]

    @property
    def fails(self) -> bool:
        return self.fixes >= MIN_FIXES and (self.rejected_fraction > MAX_REJECTED
                                            or self.median_nis_per_dof > MAX_MEDIAN_NIS_PER_DOF)

    def describe(self) -> str:
        dofs = "/".join(str(d) for d in self.dof)
        return (f"fixes and IMU disagree: {100 * self.rejected_fraction:.0f} % of {self.fixes} "
                f"fixes rejected, median NIS {self.median_nis_per_dof:.2g} x its dof "
                f"({dofs} dof)")


def summarize(records) -> InnovationSummary:
    """Innovation statistics of per-fix records (attributes time, nis, dof, accepted), or of
    their columns (pipeline.FixTable: the same attributes as arrays)."""
    if isinstance(getattr(records, "nis", None), np.ndarray):
        nis, dof, accepted = (np.asarray(records.nis, float), np.asarray(records.dof, int),
                              np.asarray(records.accepted, bool))
    else:
        nis = np.array([float(r.nis) for r in records])
        dof = np.array([int(r.dof) for r in records])
        accepted = np.array([bool(r.accepted) for r in records])
    if nis.size == 0:
        return InnovationSummary(0, 0.0, 0.0, ())
    return InnovationSummary(int(nis.size), float(1.0 - accepted.mean()),
                             float(np.median(nis / dof)), tuple(sorted(set(dof.tolist()))))


def check_innovations(records, findings, gnss_path, imu_path,
                      quality_csv="NAME.gnss.csv") -> Finding | None:
    """Layer 2: None when the innovations look like a working filter, else a Finding naming
    the cause from `findings` (layer 1's, decisive or not) or saying only what they show.

    Thresholds: > MAX_REJECTED of the fixes rejected, or median NIS/dof > MAX_MEDIAN_NIS_PER_DOF.
    The shipped logs give (see tests/integration/test_plausibility.py): psins_fog_mems 0 % / 0.84,
    comma2k19 0 % / 0.005, rtklibexplorer_drive (known optimistic filter) 4.8 % / 10 -- a
    margin of 10x on both against the worst of them. Mistakes measured: 1.9e2 to 7e4.
    """
    summary = summarize(records)
    if not summary.fails:
        return None
    if findings:
        f = findings[0]
        return Finding(f.path, f"{summary.describe()}; {f.problem}", f.cause)
    return Finding(f"{gnss_path}, {imu_path}", summary.describe(),
                   "not identified from the data (units or axes of either file, lat/lon "
                   "order, [gnss] lever_arm or [initial] values; --force writes the "
                   f"innovations to {quality_csv})")
