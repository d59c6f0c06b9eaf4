"""A log without [initial] attitude aligns itself."""
import re

import numpy as np
import pytest

from ins_gnss import datafiles, simulate
from ins_gnss.pipeline import run_files

from support.helpers import solution_errors


def without_attitude(config_text):
    return re.sub(r"^attitude = .*\n|^attitude_std = .*\n|^velocity = .*\n|^velocity_std = .*\n", "",
                  config_text, flags=re.M)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [21, 22])
def test_car_log_aligns_itself(tmp_path, seed):
    """Stationary start, MEMS gyro (cannot gyrocompass): levelling, then GNSS-course yaw carried
    back to the start. Yaw within 1 deg of the truth two minutes after the car starts moving;
    roll and pitch at the start, from levelling, within the physical limit of levelling (the horizontal
    accelerometer bias over g, 0.17 deg for this IMU's 3 mg) + 0.05 deg, within 0.2 deg two
    minutes into the drive (turns separate bias from tilt), and inside 3 sigma on >= 95 % of epochs."""
    result = simulate.simulate(profile="car", duration=400.0, imu_errors="mems", seed=seed,
                               gnss_sigma_h=1.5, gnss_sigma_v=1.5, gnss_sigma_vel=0.1)
    simulate.write_scenario(result, tmp_path)
    config = tmp_path / "config.toml"
    config.write_text(without_attitude(config.read_text()))
    summary = run_files(tmp_path / "imu.csv", tmp_path / "gnss.csv", config, tmp_path / "s.csv", log=None)
    text = summary.describe()
    assert "levelling" in text and "GNSS course" in text
    sol, truth = datafiles.read_table(tmp_path / "s.csv"), datafiles.read_table(tmp_path / "truth.csv")
    speed = np.hypot(truth["vel_n"], truth["vel_e"])
    t_move = truth["time"][np.argmax(speed > 0.5)]
    err = solution_errors(sol, truth)
    later = err["time"] >= t_move + 120.0
    assert np.abs(err["att"][later, 2]).max() < 1.0
    b_x, b_y = truth["accel_bias_x"][0], truth["accel_bias_y"][0]
    limit = np.degrees(np.array([abs(b_y), abs(b_x)]) / 9.8) + 0.05       # roll <- b_y, pitch <- b_x
    assert np.all(np.abs(err["att"][0, :2]) < limit)                      # the levelled start
    assert np.abs(err["att"][later, :2]).max() < 0.2
    inside = np.mean(np.abs(err["att"]) <= 3.0 * err["att_std"], axis=0)
    assert np.all(inside >= 0.95), inside


@pytest.mark.slow
def test_real_parked_car_aligns_itself(tmp_path):
    """rtklibexplorer_drive without its [initial] attitude: 33.5 s of levelling, GNSS course yaw;
    the self-aligned run ends within 1 deg of the run started from the README's attitude."""
    from pathlib import Path
    data = Path(__file__).resolve().parents[2] / "data" / "real" / "rtklibexplorer_drive"
    config = tmp_path / "config.toml"
    config.write_text(without_attitude((data / "config.toml").read_text()))
    summary = run_files(data / "imu.csv", data / "gnss.csv", config, tmp_path / "self.csv", log=None)
    assert "levelling 33" in summary.describe()
    run_files(data / "imu.csv", data / "gnss.csv", data / "config.toml", tmp_path / "given.csv", log=None)
    a, b = datafiles.read_table(tmp_path / "self.csv"), datafiles.read_table(tmp_path / "given.csv")
    n = min(len(a["time"]), len(b["time"]))
    dyaw = (a["yaw"][-n:] - b["yaw"][-n:] + 180) % 360 - 180
    assert abs(dyaw[-1]) < 1.0 and abs(a["roll"][-1] - b["roll"][-1]) < 0.2
