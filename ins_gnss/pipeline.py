"""A whole run on logged files: read, start, feed the Navigator in blocks, write the solution.

Memory stays bounded: the IMU arrays are fed in blocks, and each block's solution rows are
converted and written before the next is processed (the rows go to a temporary file that is
renamed only when the run succeeds).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np

from . import io
from .config import Config, load_config
from .initialization import describe, find_start, fix_sigmas
from .navigator import GnssObservation, Navigator

BLOCK_SAMPLES = 20000          # IMU samples fed (and solution rows written) per block
SOLUTION_FORMATS = {"time": "%.6f", "lat": "%.10f", "lon": "%.10f", "height": "%.4f",
                    "vel_n": "%.5f", "vel_e": "%.5f", "vel_d": "%.5f",
                    "roll": "%.6f", "pitch": "%.6f", "yaw": "%.6f"}


@dataclass
class RunSummary:
    """What a run did: epochs written, fixes used, and the start description."""
    epochs: int
    fixes_used: int
    start: str
    navigator: Navigator


def observations(config: Config, gnss: io.GnssData, indices):
    """GnssObservation objects for the given fix indices (sigmas from the file or defaults)."""
    for k in indices:
        sigma, vel, sigma_vel = fix_sigmas(config, gnss, k)
        yield GnssObservation(float(gnss.time[k]), float(gnss.lat[k]), float(gnss.lon[k]),
                              float(gnss.height[k]), sigma, vel, sigma_vel, int(gnss.rows[k]))


def navigate(config: Config, imu: io.ImuData, gnss: io.GnssData, sink=None) -> RunSummary:
    """Run the filter over whole files; `sink(columns)` receives each block's solution rows."""
    start = find_start(config, imu, gnss)
    nav = Navigator(config, start.initial, frame=start.frame,
                    previous_imu_time=start.previous_imu_time, record=sink is not None)
    fix_times = gnss.time
    next_fix = start.next_fix
    epochs = 0
    for lo in range(start.first_imu, len(imu), BLOCK_SAMPLES):
        hi = min(lo + BLOCK_SAMPLES, len(imu))
        last_fix = int(np.searchsorted(fix_times, imu.time[hi - 1], side="right"))
        for obs in observations(config, gnss, range(next_fix, last_fix)):
            nav.push_gnss(obs)
        next_fix = max(next_fix, last_fix)
        nav.push_imu_array(imu.time[lo:hi], imu.dtheta_b[lo:hi], imu.dv_b[lo:hi])
        nav.flush()
        if sink is not None:
            block = nav.take_solution()
            if block is not None:
                sink(block)
                epochs += len(block["time"])
    return RunSummary(epochs, len(nav.updates), describe(start), nav)


def run_files(imu_csv, gnss_csv, config_toml, solution_csv, log=sys.stderr) -> RunSummary:
    """`ins-gnss run`: read and validate everything first, then write the solution atomically."""
    config = load_config(config_toml)
    imu = io.read_imu(imu_csv)
    gnss = io.read_gnss(gnss_csv)
    with io.atomic_output(solution_csv) as fh:
        header_written = []

        def sink(block):
            names = list(block)
            if not header_written:
                fh.write(",".join(names) + "\n")
                header_written.append(True)
            data = np.column_stack([block[n] for n in names])
            np.savetxt(fh, data, delimiter=",",
                       fmt=[SOLUTION_FORMATS.get(n, "%.9g") for n in names])

        summary = navigate(config, imu, gnss, sink)
        if not header_written:
            raise io.InputError(f"{imu_csv}: no IMU epoch after the first GNSS fix: nothing to write")
    if log is not None:
        print(f"ins-gnss: {summary.start}; {summary.epochs} epochs, {summary.fixes_used} GNSS "
              f"updates -> {solution_csv}", file=log)
    return summary
