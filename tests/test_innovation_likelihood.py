"""scripts/innovation_likelihood.py, the criterion that sets rtklibexplorer_drive's time offset,
vibration gain and accelerometer noise: its per-kind terms are those of the gate, and on a
simulated log it finds the IMU clock offset that the log was written with."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "scripts"))

import innovation_likelihood as il  # noqa: E402  (a script of the repository)
from ins_gnss import io, simulate  # noqa: E402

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
    table = io.read_table(folder / "imu.csv")
    lines = (folder / "imu.csv").read_text().splitlines()
    header, rows = lines[0], lines[1:]
    assert header.split(",")[0] == "time" and len(rows) == len(table["time"])
    shifted = [f"{float(r.split(',', 1)[0]) + CLOCK_OFFSET:.6f},{r.split(',', 1)[1]}" for r in rows]
    (folder / "imu.csv").write_text("\n".join([header] + shifted) + "\n")
    return folder


def test_update_terms_split_the_stacked_innovation_by_kind():
    """A stacked position + velocity update: each kind's NIS and log det S come from its own
    block of S = H P H^T + R, as the gate computes them."""
    rng = np.random.default_rng(3)
    n = 15
    A = rng.normal(size=(n, n))
    P = A @ A.T + n * np.eye(n)
    H = np.zeros((6, n))
    H[:3, 6:9] = np.eye(3)                  # position rows: I in the position columns
    H[:3, 0:3] = rng.normal(size=(3, 3))    # and a lever-arm attitude part
    H[3:, 3:6] = np.eye(3)                  # velocity rows: I in the velocity columns
    H[3:, 0:3] = rng.normal(size=(3, 3))
    R = np.diag([0.1, 0.2, 0.3, 0.01, 0.02, 0.03])
    dz = rng.normal(size=6)
    hook = il.UpdateTerms()
    hook({"type": "rows"})
    hook({"type": "update", "H": H, "P_prior": P, "R": R, "dz": dz})
    S = H @ P @ H.T + R
    for kind, rows in (("position", slice(0, 3)), ("velocity", slice(3, 6))):
        (nis, logdet, dof), = hook.terms[kind]
        S_k = S[rows, rows]
        assert dof == 3
        assert nis == pytest.approx(float(dz[rows] @ np.linalg.solve(S_k, dz[rows])), rel=1e-12)
        assert logdet == pytest.approx(math.log(np.linalg.det(S_k)), rel=1e-12)


def test_the_likelihood_peaks_at_the_true_imu_clock_offset(log_folder):
    """Both kinds of innovation are most likely at the offset the IMU file was written with
    (-0.04 s), against 0 and -0.08 s on either side. Measured log L (nats), 0 / -0.04 / -0.08 s:
    velocity 1167.6 / 1749.8 / 1253.4, position -462.0 / -456.1 / -470.9 (the 0.3 m position
    fixes see the clock far less than the 0.03 m/s velocities)."""
    offsets = (0.0, -CLOCK_OFFSET, -2 * CLOCK_OFFSET)
    results = {o: il.likelihood(log_folder, [f"imu.time_offset={o}"]) for o in offsets}
    for kind in ("position", "velocity"):
        log_l = {o: results[o][kind][1] for o in offsets}
        assert results[0.0][kind][0] >= 290
        assert log_l[-CLOCK_OFFSET] > max(log_l[0.0], log_l[-2 * CLOCK_OFFSET]), (kind, log_l)
