"""A whole run on logged files: read, start, feed the Navigator in blocks, write the solution.

Memory stays bounded: the IMU arrays are fed in blocks, and each block's solution rows are
converted and written before the next is processed (the rows go to a temporary file that is
renamed only when the run succeeds).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import frames, io
from .aiding import VehicleAiding, check_odometer
from .config import Config, load_config
from .initialization import describe, find_start, fix_sigmas
from .measurements.vehicle import vehicle_states
from .navigator import GnssObservation, Navigator

BLOCK_SAMPLES = 20000          # IMU samples fed (and solution rows written) per block
SOLUTION_FORMATS = {"time": "%.6f", "lat": "%.10f", "lon": "%.10f", "height": "%.4f",
                    "vel_n": "%.5f", "vel_e": "%.5f", "vel_d": "%.5f",
                    "roll": "%.6f", "pitch": "%.6f", "yaw": "%.6f"}
OTHER_FORMAT = "%.8e"          # sigmas and biases: 9 significant digits, as '%.9g' gave


class SolutionWriter:
    """The solution CSV sink: header from the first block's columns, then each block's rows
    (io.CsvWriter: SOLUTION_FORMATS, OTHER_FORMAT for the other columns)."""

    def __init__(self, fh):
        self.fh = fh
        self.writer = None

    @property
    def rows(self) -> int:
        return 0 if self.writer is None else self.writer.rows

    def __call__(self, block):
        if self.writer is None:
            self.writer = io.CsvWriter(self.fh, {n: SOLUTION_FORMATS.get(n, OTHER_FORMAT)
                                                 for n in block})
        self.writer.write(block)


@dataclass
class RunSummary:
    """What a run did: epochs written, fixes used and rejected, IMU gaps bridged, the start."""
    epochs: int
    fixes_used: int
    start: str
    navigator: Navigator
    fixes_rejected: int = 0
    fixes_skipped: int = 0          # outside the IMU time range, or before the start fix
    aiding: VehicleAiding | None = None

    def describe(self) -> str:
        nav = self.navigator
        gaps = nav.gaps
        text = (f"{self.start}; {self.epochs} epochs, {self.fixes_used} GNSS fixes used, "
                f"{self.fixes_rejected} rejected by the innovation gate "
                f"({nav.recoveries} recoveries), {self.fixes_skipped} outside the run")
        scales = [u.noise_scale for u in nav.updates]
        if scales and max(scales) > 1.0:
            text += (f"; fix sigmas scaled by the adaptive noise estimate on "
                     f"{np.mean(np.array(scales) > 1.0) * 100:.0f} % of fixes (median "
                     f"{np.median(scales):.2f}, max {max(scales):.1f})")
        if gaps:
            longest = max(gaps, key=lambda g: g[1] - g[0])
            text += (f"; {len(gaps)} IMU gaps bridged, {sum(b - a for a, b in gaps):.3f} s in "
                     f"all, longest {longest[1] - longest[0]:.3f} s at t={longest[0]:.3f}")
        if self.aiding is not None:
            text += self.aiding.describe(nav.updates)
        return text


def mounted(imu: io.ImuData, mounting) -> io.ImuData:
    """IMU samples rotated from the IMU axes into the body frame: x_b = C_imu_b x_imu with
    C_imu_b = Rz(yaw) Ry(pitch) Rx(roll) of `mounting` (rad). Exact for increments (coning and
    sculling cross products rotate with them)."""
    if not np.any(mounting):
        return imu
    C_imu_b = frames.euler_to_dcm(*mounting)
    return io.ImuData(imu.path, imu.time, imu.dtheta_b @ C_imu_b.T, imu.dv_b @ C_imu_b.T, imu.form)


GNSS_KINDS = {"gnss_position": 0, "gnss_velocity": 1}     # part of a fix -> its column group


def gnss_fix_records(nav: Navigator) -> list[list]:
    """The navigator's GNSS records grouped by fix: [[position record, velocity record]] with
    None for a part the fix does not have, in time order."""
    fixes, where = [], {}
    for rec in nav.updates:
        part = GNSS_KINDS.get(rec.kind)
        if part is None:
            continue
        key = (rec.time, rec.index)
        if key not in where:
            where[key] = len(fixes)
            fixes.append([None, None])
        fixes[where[key]][part] = rec
    return fixes


def gnss_quality(nav: Navigator) -> dict:
    """Per-fix quality columns: time, row (file line), accepted (1/0: every part of the fix was
    accepted), recovery (1/0), nis and dof (sums over the fix's parts), the position and velocity
    parts' own accepted_pos/accepted_vel and nis_pos/nis_vel, noise_scale, and the innovation
    (measured minus predicted) in t, NED at the origin (m, m/s)."""
    fixes = gnss_fix_records(nav)
    n = len(fixes)
    innovation = np.full((n, 6), np.nan)
    part_nis = np.full((n, 2), np.nan)
    part_ok = np.full((n, 2), np.nan)
    out = {k: np.zeros(n) for k in ("time", "row", "accepted", "recovery", "nis", "dof",
                                    "noise_scale")}
    for i, parts in enumerate(fixes):
        recs = [r for r in parts if r is not None]
        out["time"][i], out["row"][i] = recs[0].time, recs[0].index
        out["accepted"][i] = all(r.accepted for r in recs)
        out["recovery"][i] = any(r.recovery for r in recs)
        out["nis"][i] = sum(r.nis for r in recs)
        out["dof"][i] = sum(r.dof for r in recs)
        out["noise_scale"][i] = max(r.noise_scale for r in recs)
        for p, r in enumerate(parts):
            if r is not None:
                innovation[i, 3 * p:3 * p + 3] = r.innovation
                part_nis[i, p], part_ok[i, p] = r.nis, r.accepted
    for k, name in enumerate(("innov_n", "innov_e", "innov_d", "innov_vn", "innov_ve", "innov_vd")):
        if np.isfinite(innovation[:, k]).any():
            out[name] = innovation[:, k]
    for p, suffix in enumerate(("pos", "vel")):
        if np.isfinite(part_nis[:, p]).any():
            out[f"accepted_{suffix}"] = part_ok[:, p]
            out[f"nis_{suffix}"] = part_nis[:, p]
    return out


def quality_path(solution_csv, kind="gnss") -> Path:
    """Where a side file goes: beside the solution, `NAME.gnss.csv` (per-fix quality) or
    `NAME.events.csv` (kind 'events': detected periods)."""
    path = Path(solution_csv)
    return path.with_name(f"{path.stem}.{kind}.csv")


def write_events(path, events) -> None:
    """NAME.events.csv: `start,end,kind` (s, s, text), one row per aiding.Event."""
    with io.atomic_output(path) as fh:
        fh.write("start,end,kind\n")
        for e in events:
            fh.write(f"{e.start:.6f},{e.end:.6f},{e.kind}\n")


def observations(config: Config, gnss: io.GnssData, indices):
    """GnssObservation objects for the given fix indices (sigmas from the file or defaults)."""
    for k in indices:
        sigma, vel, sigma_vel = fix_sigmas(config, gnss, k)
        yield GnssObservation(float(gnss.time[k]), float(gnss.lat[k]), float(gnss.lon[k]),
                              float(gnss.height[k]), sigma, vel, sigma_vel, int(gnss.rows[k]))


def navigate(config: Config, imu: io.ImuData, gnss: io.GnssData, sink=None,
             output_interval=None, odometer: io.OdometerData | None = None) -> RunSummary:
    """Run the filter over whole files; `sink(columns)` receives each block's solution rows:
    every IMU epoch, or with `output_interval` (s) the first IMU epoch at or after each
    multiple of it from the start (Navigator's output_interval). The [vehicle] aids and the
    odometer's speeds are pushed block by block with the fixes (aiding.VehicleAiding)."""
    imu = mounted(imu, config.mounting)
    start = find_start(config, imu, gnss)
    if odometer is not None:
        check_odometer(odometer, imu, gnss)
    nav = Navigator(config, start.initial, frame=start.frame,
                    previous_imu_time=start.previous_imu_time, record=sink is not None,
                    output_interval=output_interval,
                    states=vehicle_states(config.vehicle, odometer is not None))
    vehicle = config.vehicle
    aiding = (VehicleAiding(config, imu, gnss, odometer, start.initial.time)
              if vehicle.non_holonomic or vehicle.zero_velocity or odometer is not None else None)
    fix_times = gnss.time
    next_fix = start.next_fix
    epochs = 0
    for lo in range(start.first_imu, len(imu), BLOCK_SAMPLES):
        hi = min(lo + BLOCK_SAMPLES, len(imu))
        last_fix = int(np.searchsorted(fix_times, imu.time[hi - 1], side="right"))
        for obs in observations(config, gnss, range(next_fix, last_fix)):
            nav.push_gnss(obs)
        next_fix = max(next_fix, last_fix)
        if aiding is not None:
            for m in aiding.until(imu.time[hi - 1]):
                nav.push_measurement(m)
        nav.push_imu_array(imu.time[lo:hi], imu.dtheta_b[lo:hi], imu.dv_b[lo:hi])
        nav.flush()
        if sink is not None:
            epochs += _drain(nav, sink)
    nav.finish()
    if sink is not None:
        epochs += _drain(nav, sink)
    if aiding is not None:
        aiding.close(nav.updates)
    fixes = gnss_fix_records(nav)
    rejected = sum(not all(r.accepted for r in parts if r is not None) for parts in fixes)
    return RunSummary(epochs, len(fixes) - rejected, describe(start), nav, rejected,
                      len(gnss) - len(fixes) - 1, aiding)


def _drain(nav: Navigator, sink) -> int:
    """Hand the navigator's final solution rows to sink; the number of rows."""
    block = nav.take_solution()
    if block is None:
        return 0
    sink(block)
    return len(block["time"])


def run_files(imu_csv, gnss_csv, config_toml, solution_csv, log=sys.stderr,
              output_rate=None, odometer_csv=None) -> RunSummary:
    """`ins-gnss run`: read and validate everything first, then write the solution atomically.
    `output_rate` (Hz): write the first IMU epoch at or after each 1/output_rate s from the
    start instead of every IMU epoch. `odometer_csv`: `time,speed` (m/s) for the odometer aid.
    With [vehicle] zero_velocity, the detected stationary periods go to NAME.events.csv."""
    config = load_config(config_toml)
    imu = io.read_imu(imu_csv)
    gnss = io.read_gnss(gnss_csv)
    odometer = None if odometer_csv is None else io.read_odometer(odometer_csv)
    interval = None if output_rate is None else 1.0 / float(output_rate)
    with io.atomic_output(solution_csv) as fh:
        sink = SolutionWriter(fh)
        summary = navigate(config, imu, gnss, sink, output_interval=interval, odometer=odometer)
        if sink.writer is None:
            raise io.InputError(f"{imu_csv}: no IMU epoch after the first GNSS fix: nothing to write")
        quality = gnss_quality(summary.navigator)
        io.write_table(quality_path(solution_csv), quality,
                       {"time": "%.6f", "row": "%d", "accepted": "%d", "recovery": "%d", "dof": "%d",
                        "accepted_pos": "%.0f", "accepted_vel": "%.0f"})
        if summary.aiding is not None:
            write_events(quality_path(solution_csv, "events"), summary.aiding.events)
    if log is not None:
        print(f"ins-gnss: {summary.describe()} -> {solution_csv}", file=log)
    return summary
