"""The real logs in data/real: accuracy against their references.

Figures measured with the shipped configs (see docs/validation.md, "Accuracy", real logs); the bounds
leave room for numerical noise across machines, not for a worse filter.
"""
from pathlib import Path

import numpy as np
import pytest

from ins_gnss import evaluate, datafiles, protocols

DATA = Path(__file__).resolve().parents[2] / "data" / "real"
DEG_PER_HOUR = np.pi / 180 / 3600
MILLI_G = 9.80665e-3
# rtklibexplorer_drive: the source's 11 outages of 15 s (from 40 s after 243258.5, every 45 s)
SOURCE_OUTAGES = protocols.RTKLIB_SOURCE_OUTAGES


def solve(name, **kwargs):
    """(solution columns, RunSummary) of a shipped log with its config (or `config`)."""
    return protocols.solve(DATA / name, **kwargs)


def withheld_drift(length, **kwargs):
    """rtklibexplorer_drive's withheld-window protocol (ins_gnss.protocols.withheld_drift)."""
    return protocols.withheld_drift(DATA / "rtklibexplorer_drive", length, **kwargs)


def test_psins_attitude_and_biases_against_the_fog_reference():
    """MEMS against a FOG-INS reference: attitude RMS 0.08/0.11/0.91 deg (roll/pitch/yaw),
    gyro biases within 3 deg/h (x, y) and 20 deg/h (z) of the source's reference eb0, accel
    biases within 0.3 mg (y, z) of db0."""
    sol, _ = solve("psins_fog_mems")
    fig = evaluate.evaluate(sol, datafiles.read_table(DATA / "psins_fog_mems" / "truth.csv"))
    assert fig["roll_rms"] < 0.12 and fig["pitch_rms"] < 0.15 and fig["yaw_rms"] < 1.2
    assert fig["horizontal_rms"] < 0.5
    eb0 = np.array([158.9, -213.6, -84.5])          # deg/h, the source's reference (FRD)
    db0 = np.array([-7.24, 2.89, 4.69])             # mg
    b_g = np.array([sol[f"gyro_bias_{a}"][-1] for a in "xyz"]) / DEG_PER_HOUR
    b_a = np.array([sol[f"accel_bias_{a}"][-1] for a in "xyz"]) / MILLI_G
    assert np.all(np.abs(b_g - eb0)[:2] < 3.0) and abs(b_g[2] - eb0[2]) < 20.0, b_g
    assert np.all(np.abs(b_a - db0)[1:] < 0.3), b_a


def test_comma2k19_attitude_against_the_fused_pose():
    """Phone IMU against comma's fused pose: roll/pitch RMS 0.28/0.21 deg, yaw 0.88 deg,
    horizontal 0.57 m (scripts/accuracy_real.py; the u-blox fixes are ~0.5 m off the pose per
    the dataset's README)."""
    sol, _ = solve("comma2k19_example1")
    fig = evaluate.evaluate(sol, datafiles.read_table(DATA / "comma2k19_example1" / "truth.csv"))
    assert fig["roll_rms"] < 0.3 and fig["pitch_rms"] < 0.3 and fig["yaw_rms"] < 1.6
    assert fig["horizontal_rms"] < 0.8


@pytest.mark.parametrize("length, median_max, worst_max, covered_min",
                         [(10.0, 3.6, 6.8, 0.8), (30.0, 31.0, 48.0, 0.85)])
@pytest.mark.slow
def test_rtklib_drift_in_withheld_windows(length, median_max, worst_max, covered_min):
    """GNSS withheld for 10 s or 30 s windows every 60 s: horizontal drift against the withheld
    RTK fixes, median / worst window, and the share of the withheld epochs inside 3 sigma.
    Measured with the shipped config (time_offset -0.08 s, gyro_arw_per_vibration 0.7,
    accel_vrw 1.0, fitted on the fixes' innovations): 1.64 / 4.5 m and 86 % for 10 s,
    21.5 / 33.6 m and 95 % for 30 s; with the config before that fit (0, 0, 1.6) 2.3 / 6.7 m,
    76 % and 22.9 / 50.6 m, 75 % (scripts/rtklib_protocols.py); with accel_vrw 0.824 and no
    velocity latency 2.5 / 6.2 and 25.4 / 51.0, 59-63 % covered; the datasheet noise gave
    2.3 / 6.8 and 20.4 / 70.6 with 5-7 % covered."""
    drift, covered = withheld_drift(length)
    assert np.median(drift) < median_max and max(drift) < worst_max, np.round(drift, 2)
    assert covered > covered_min, covered


@pytest.mark.slow
def test_rtklib_source_outages_meet_the_honest_sigma_criterion():
    """The honest-sigma criterion on the source's own 11 outages of 15 s (gnss_outages.csv's
    pattern): >= 80 % of the withheld epochs inside 3 sigma and the drift (largest horizontal
    error per window) no worse than before the correlated-error model: RMS 5.87 m, worst 12.8 m (74 %
    covered then). Measured: 91 %, RMS 5.86 m, worst 10.7 m (mean 4.97 m against 4.95 m then);
    with the config before the likelihood fit (time_offset 0, gyro_arw_per_vibration 0,
    accel_vrw 1.6) 90 % and worst 13.4 m, which fails here."""
    drift, covered = withheld_drift(15.0, starts=SOURCE_OUTAGES)
    drift = np.array(drift)
    assert covered >= 0.8, covered
    assert np.sqrt(np.mean(drift ** 2)) <= 5.87 and drift.max() <= 12.8, np.round(drift, 2)


@pytest.mark.slow
def test_rtklib_follows_the_rtk_fixes():
    """With every fix: horizontal RMS against the RTK reference 0.052 m, vertical 0.011 m."""
    sol, summary = solve("rtklibexplorer_drive")
    fig = evaluate.evaluate(sol, datafiles.read_table(DATA / "rtklibexplorer_drive" / "reference.csv"))
    assert fig["horizontal_rms"] < 0.2 and fig["pos_d_rms"] < 0.05
    assert summary.fixes_rejected < 0.05 * (summary.fixes_used + summary.fixes_rejected)
