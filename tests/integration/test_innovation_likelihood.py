"""scripts/innovation_likelihood.py, the criterion that sets rtklibexplorer_drive's time offset,
vibration gain and accelerometer noise: run as a user runs it, on a simulated log it finds the
IMU clock offset that the log was written with. (Its per-kind terms, ins_gnss.tune's
InnovationTerms, are checked against the Gaussian log density in tests/test_tune.py; the
script is run, not imported: tests and scripts do not import each other.)"""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from ins_gnss import datafiles, simulate

REPO = Path(__file__).resolve().parents[2]

CLOCK_OFFSET = 0.04      # s: the simulated IMU's stamps read this much more than GNSS time


@pytest.fixture(scope="module")
def log_folder(tmp_path_factory):
    """A 300 s MEMS car with 1 Hz position and velocity fixes, its IMU time stamps written
    CLOCK_OFFSET late (so [imu] time_offset = -CLOCK_OFFSET is the truth)."""
    folder = tmp_path_factory.mktemp("likelihood")
    result = simulate.simulate(profile="car", duration=300.0, imu_rate=100.0, gnss_rate=1.0,
                               imu_errors="mems", seed=31, gnss_sigma_h=0.3, gnss_sigma_v=0.6,
                               gnss_sigma_vel=0.03)
    simulate.write_scenario(result, folder)
    table = datafiles.read_table(folder / "imu.csv")
    lines = (folder / "imu.csv").read_text().splitlines()
    header, rows = lines[0], lines[1:]
    assert header.split(",")[0] == "time" and len(rows) == len(table["time"])
    shifted = [f"{float(r.split(',', 1)[0]) + CLOCK_OFFSET:.6f},{r.split(',', 1)[1]}" for r in rows]
    (folder / "imu.csv").write_text("\n".join([header] + shifted) + "\n")
    return folder


@pytest.mark.slow
def test_the_likelihood_peaks_at_the_true_imu_clock_offset(log_folder):
    """Both kinds of innovation are most likely at the offset the IMU file was written with
    (-0.04 s), against 0 and -0.08 s on either side. Measured log L (nats), 0 / -0.04 / -0.08 s:
    velocity 1167.6 / 1749.8 / 1253.4, position -462.0 / -456.1 / -470.9 (the 0.3 m position
    fixes see the clock far less than the 0.03 m/s velocities)."""
    offsets = (0.0, -CLOCK_OFFSET, -2 * CLOCK_OFFSET)
    p = subprocess.run([sys.executable, str(REPO / "scripts" / "innovation_likelihood.py"),
                        str(log_folder), "--sweep",
                        "imu.time_offset=" + ",".join(str(o) for o in offsets)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    results = {}
    for o in offsets:
        line, = (x for x in p.stdout.splitlines() if x.strip().startswith(f"imu.time_offset = {o} "))
        results[o] = {kind: float(log_l) for kind, log_l in
                      re.findall(r"(position|velocity)\s+(-?\d+\.\d)\s+\(", line)}
    fixes = dict(re.findall(r"(position|velocity) (\d+)", p.stdout.split("fixes:")[1]))
    for kind in ("position", "velocity"):
        log_l = {o: results[o][kind] for o in offsets}
        assert int(fixes[kind]) >= 290
        assert log_l[-CLOCK_OFFSET] > max(log_l[0.0], log_l[-2 * CLOCK_OFFSET]), (kind, log_l)
