"""The lever-arm and clock-offset states end to end (measurements/calibration.py,
calibration_solution.py): what they find on the simulated car of calibration_protocol.py, the
solution columns and time shift they bring, the API against `ins-gnss run`, a Monte-Carlo NEES
and the rtklib drive's clock offset. The figures are docs/validation.md's
(scripts/calibration_figures.py prints them)."""
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from ins_gnss import calibration_protocol as cp
from ins_gnss import datafiles, protocols, simulate
from ins_gnss.config import load_config
from ins_gnss.pipeline import (fix_accelerations, push_fixes, run_files, start_from,
                               with_time_offset)

CAL_COLUMNS = ["lever_arm_x", "lever_arm_y", "lever_arm_z", "lever_arm_std_x",
               "lever_arm_std_y", "lever_arm_std_z", "time_offset", "time_offset_std"]


@pytest.fixture(scope="module")
def car():
    return cp.car_case(seed=1, duration=400.0)


@pytest.fixture(scope="module")
def right(car):
    return cp.run(car)


@pytest.fixture(scope="module")
def from_zero(car):
    return cp.run(car, lever_arm=(0.0, 0.0, 0.0), lever_arm_std=0.5)


@pytest.fixture(scope="module")
def late_clock(car):
    return cp.run(car, imu_shift=cp.TRUE_TIME_OFFSET, time_offset_std=0.1)


def test_lever_arm_found_from_zero(from_zero):
    """[gnss] lever_arm = 0 for a true (0.5, 0.2, -1.0) m, lever_arm_std 0.5 m: 400 s of the
    turning car with 2 cm fixes find it within 5 cm horizontally and 10 cm vertically, the
    error inside 3 sigma on every axis."""
    found = np.array([cp.final(from_zero, f"lever_arm_{a}") for a in "xyz"])
    sigma = np.array([cp.final(from_zero, f"lever_arm_std_{a}") for a in "xyz"])
    error = found - np.array(cp.LEVER_ARM_B)
    assert np.hypot(error[0], error[1]) < 0.05, error
    assert abs(error[2]) < 0.10, error
    assert np.all(np.abs(error) <= 3.0 * sigma), (error, sigma)
    assert from_zero["lever_arm_std_z"][0] == pytest.approx(0.5, rel=0.05)


def test_time_offset_found(late_clock):
    """The IMU's stamps 0.05 s early, [imu] time_offset 0, time_offset_std 0.1 s: the estimate
    ends within 5 ms of +0.05 s, inside 3 sigma."""
    error = cp.final(late_clock, "time_offset") - cp.TRUE_TIME_OFFSET
    assert abs(error) < 0.005
    assert abs(error) <= 3.0 * cp.final(late_clock, "time_offset_std")


def test_time_offset_run_as_accurate_as_the_right_clock(car, right, late_clock):
    """The shifted IMU with the clock-offset state: horizontal RMS (after 60 s, against the
    simulator's truth) within 1.1x of the run given the right clock."""
    ratio = cp.horizontal_rms(late_clock, car) / cp.horizontal_rms(right, car)
    assert ratio <= 1.1, ratio


@pytest.mark.xfail(strict=True, reason="measured 1.84 (after 60 s; 1.35 after 200 s): the "
                   "estimate's own 0.9 cm sigma (a perfect IMU gives 1.47) and an IMU error "
                   "it absorbs (1.8 cm in x, also when started at the truth): "
                   "docs/validation.md's known limit")
def test_lever_arm_run_as_accurate_as_the_right_lever_arm(car, right, from_zero):
    """The lever arm from zero: horizontal RMS within 1.1x of the run given the right one."""
    ratio = cp.horizontal_rms(from_zero, car) / cp.horizontal_rms(right, car)
    assert ratio <= 1.1, ratio


def test_solution_columns_and_time_shift():
    """The columns come only with their states, before `quality` (last); the smoothed
    solution has the same columns; the solution's time is the engine's plus the estimate
    of the clock-offset state (the smoothed estimate in the smoothed solution)."""
    case = cp.car_case(seed=2, duration=60.0)
    plain = cp.run(case)
    assert not set(CAL_COLUMNS) & set(plain)
    lever = cp.run(case, lever_arm_std=0.2)
    assert [c for c in lever if c.startswith("lever_arm")] == CAL_COLUMNS[:6]
    assert "time_offset" not in lever and list(lever)[-1] == "quality"
    np.testing.assert_array_equal(lever["time"], plain["time"])
    for smooth in (False, True):
        both = cp.run(case, lever_arm_std=0.2, time_offset_std=0.05, imu_shift=0.02,
                      smooth=smooth)
        names = list(both)
        assert names[-9:] == CAL_COLUMNS + ["quality"]
        assert names[:-9] == list(plain)[:-1]
        assert np.all(np.diff(both["time"]) > 0)
        # time - estimate = the engine's epochs: the IMU's (stamps 0.02 s early) epochs
        engine = both["time"] - both["time_offset"]
        assert np.all(np.isin(np.round(engine + 0.02, 6), np.round(plain["time"], 6)))
    # smoothed: one estimate of a constant everywhere
    assert np.ptp(both["time_offset"]) < 1e-6
    assert np.ptp(both["lever_arm_x"]) < 1e-6


def test_the_api_and_run_give_the_same_solution(tmp_path):
    """A config with lever_arm_std and time_offset_std (lever arm 0, IMU stamps 0.05 s early,
    [imu] time_offset 0): `ins-gnss run` (run_files) and the IMU file's rows pushed into
    Navigator(apply_imu_config=True) with the fixes pushed as one array give the same
    solution, calibration columns included; the Navigator's reads give the last row's
    estimates."""
    from ins_gnss.navigator import Navigator
    result = simulate.simulate(duration=90.0, seed=3, lever_arm_b=cp.LEVER_ARM_B, **cp.CAR)
    simulate.write_scenario(result, tmp_path, imu_time_offset=cp.TRUE_TIME_OFFSET)
    text = (tmp_path / "config.toml").read_text()
    text, n = re.subn(r"(?m)^lever_arm\s*=.*$", "lever_arm = [0.0, 0.0, 0.0]\n"
                      "lever_arm_std = [0.5, 0.5, 0.5]", text)
    assert n == 1
    text = text.replace("[imu]", "[imu]\ntime_offset_std = 0.1", 1)
    cfg = tmp_path / "calibrate.toml"
    cfg.write_text(text)
    run_files(tmp_path / "imu.csv", tmp_path / "gnss.csv", cfg, tmp_path / "run.csv", log=None)
    ran = datafiles.read_table(tmp_path / "run.csv")
    config = load_config(cfg)
    raw = datafiles.read_imu(tmp_path / "imu.csv")
    gnss = datafiles.read_gnss(tmp_path / "gnss.csv")
    start = start_from(config, with_time_offset(raw, config.imu.time_offset), gnss)
    nav = Navigator(config, start.initial, frame=start.frame, record=True,
                    previous_imu_time=start.previous_imu_time - config.imu.time_offset,
                    apply_imu_config=True)
    # as an array with the whole file's accelerations, as the run pushes them (the clock
    # column of a velocity fix; a fix pushed alone takes the IMU's acceleration)
    push_fixes(nav, config, gnss, slice(start.next_fix, len(gnss)),
               fix_accelerations(config, gnss))
    k = start.first_imu
    nav.push_imu_array(raw.time[k:], raw.dtheta_b[k:], raw.dv_b[k:])
    nav.finish()
    pushed = nav.take_solution()
    assert list(pushed) == list(ran)
    assert len(pushed["time"]) == len(ran["time"])
    np.testing.assert_allclose(pushed["time"], ran["time"], atol=1e-6)
    for key in ("lat", "lon"):
        np.testing.assert_allclose(pushed[key], ran[key], atol=1e-9)
    for key in ("height", "yaw"):                       # the CSV's 0.1 mm, 1e-6 deg
        np.testing.assert_allclose(pushed[key], ran[key], atol=1e-4)
    for key in CAL_COLUMNS:                             # 9 significant digits
        np.testing.assert_allclose(pushed[key], ran[key], rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(nav.lever_arm, [pushed[f"lever_arm_{a}"][-1] for a in "xyz"])
    assert nav.time_offset == pytest.approx(pushed["time_offset"][-1])
    assert nav.std["time_offset_std"] == pytest.approx(pushed["time_offset_std"][-1], rel=1e-3)
    assert nav.std["lever_arm_std_z"] == pytest.approx(pushed["lever_arm_std_z"][-1], rel=1e-3)


def test_no_states_without_the_keys(car):
    """Without the keys the layout has no calibration state and the reads give the config's
    values."""
    _, summary = cp.solve(car)
    nav = summary.navigator
    assert "lever_arm" not in nav.layout and "time_offset" not in nav.layout
    np.testing.assert_array_equal(nav.lever_arm, cp.LEVER_ARM_B)
    assert nav.time_offset == 0.0


MC_SEEDS = range(11, 19)
MC_LEVER_STD, MC_CLOCK_STD = 0.1, 0.02     # m, s: the priors the errors are drawn from


@pytest.mark.slow
def test_calibration_states_nees_monte_carlo():
    """8 runs of 300 s (seeds 11-18), each with the config's lever arm and the IMU clock off
    by a draw from the priors (0.1 m per axis, 0.02 s): the sum of the final 4-dof NEES of
    the two states lies inside the two-sided 95 % chi-square interval of 32 dof."""
    nees = []
    for seed in MC_SEEDS:
        rng = np.random.default_rng(seed)
        offset, shift = rng.normal(0.0, MC_LEVER_STD, 3), rng.normal(0.0, MC_CLOCK_STD)
        case = cp.car_case(seed=seed, duration=300.0)
        _, summary = cp.solve(case, lever_arm=np.array(cp.LEVER_ARM_B) - offset,
                              lever_arm_std=MC_LEVER_STD, time_offset_std=MC_CLOCK_STD,
                              imu_shift=shift)
        nees.append(cp.calibration_nees(summary.navigator, cp.LEVER_ARM_B, shift))
    low, high = chi2.ppf([0.025, 0.975], 4 * len(nees))
    assert low <= sum(nees) <= high, nees


@pytest.mark.slow
def test_rtklib_drive_finds_its_clock_offset():
    """rtklibexplorer_drive with its config but [imu] time_offset = 0 and time_offset_std =
    0.1 s instead of the fitted -0.08 s: the estimate ends within 10 ms of it."""
    folder = Path(__file__).resolve().parents[2] / "data" / "real" / "rtklibexplorer_drive"
    config = load_config(folder / "config.toml").with_values(
        {"imu": {"time_offset": 0.0, "time_offset_std": 0.1}})
    solution, _ = protocols.solve(folder, config=config)
    assert abs(solution["time_offset"][-1] - (-0.08)) < 0.010, solution["time_offset"][-1]


def test_the_clock_state_does_not_depend_on_where_the_blocks_cut_the_fixes(car, monkeypatch):
    """The fixes' accelerations (the clock column of a velocity fix) are differenced over the
    whole file once (pipeline.fix_accelerations): with IMU blocks of 20,000 or of 1,500 samples
    the solution is the same. Before, a fix at a block's edge took a one-sided difference."""
    from ins_gnss import pipeline
    first = cp.run(car, imu_shift=cp.TRUE_TIME_OFFSET, time_offset_std=0.1)
    monkeypatch.setattr(pipeline, "BLOCK_SAMPLES", 1500)
    again = cp.run(car, imu_shift=cp.TRUE_TIME_OFFSET, time_offset_std=0.1)
    assert len(first["time"]) == len(again["time"])
    for name in ("time", "lat", "lon", "time_offset"):
        np.testing.assert_allclose(again[name], first[name], rtol=0, atol=1e-9, err_msg=name)
