"""`ins-gnss diagnose --magnetometer --barometer --heading` (ins_gnss/diagnose_sensors.py): on a
simulated car whose magnetometer has a 15 uT hard iron the config lacks and whose heading's
baseline the config gives the wrong way round, the two config lines to write; the same files
with the right config, no finding; axes swapped or z up, a barometer in feet, and a bad file."""
from __future__ import annotations

import contextlib
import io as _io
import json
import re
from copy import deepcopy

import numpy as np
import pytest

from ins_gnss import cli, simulate
from ins_gnss.config import parse_config
from ins_gnss.diagnose_sensors import sensor_checks
from ins_gnss.sensor_files import BarometerData, MagnetometerData
from ins_gnss.simulation import aiding_sensors

pytest.importorskip("pygeomag")
HARD_IRON_UT = (15.0, -5.0, 3.0)


def _main(argv):
    out, err = _io.StringIO(), _io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def car(tmp_path_factory):
    folder = tmp_path_factory.mktemp("diagnose_sensors") / "car"
    code, _, err = _main(["simulate", "-o", folder, "--profile", "car", "--duration", "200",
                          "--imu", "mems", "--seed", "3", "--heading", "--barometer",
                          "--magnetometer", "--magnetometer-hard-iron",
                          ",".join(f"{v:g}" for v in HARD_IRON_UT), "-q"])
    assert code == 0, err
    return folder


def _diagnose(folder, config_text, *extra):
    config = folder / "diag.toml"
    config.write_text(config_text)
    return _main(["diagnose", folder / "imu.csv", folder / "gnss.csv", "-c", config,
                  "--heading", folder / "heading.csv", "--barometer", folder / "barometer.csv",
                  "--magnetometer", folder / "magnetometer.csv", "-q", *extra])


@pytest.mark.slow
def test_the_config_lines_for_a_hard_iron_and_a_swapped_baseline(car):
    text = (car / "config.toml").read_text()
    assert "hard_iron = [15.0, -5.0, 3.0]" in text and "baseline = [1.0, 0.0, 0.0]" in text
    wrong = text.replace("hard_iron = [15.0, -5.0, 3.0]", "hard_iron = [0.0, 0.0, 0.0]") \
                .replace("baseline = [1.0, 0.0, 0.0]", "baseline = [-1.0, 0.0, 0.0]")
    code, out, err = _diagnose(car, wrong, "--json", car / "d.json")
    assert code == 0, err
    hard = re.search(r"config: \[magnetometer\] hard_iron = \[([^\]]*)\]", out)
    assert hard, out
    np.testing.assert_allclose([float(v) for v in hard.group(1).split(",")], HARD_IRON_UT,
                               atol=0.2)
    assert "config: [heading] baseline = [1.00, 0.00, 0.00]" in out, out
    assert "the antennas' order" in out
    report = json.loads((car / "d.json").read_text())
    assert report["magnetometer"]["handedness_slope"] == pytest.approx(1.0, abs=0.2)
    assert report["magnetometer"]["dip_deg"] == pytest.approx(
        report["magnetometer"]["model_dip_deg"], abs=2.0)
    assert report["barometer"]["scale"] == pytest.approx(1.0, abs=0.15)
    assert report["heading"]["heading_minus_course_deg"] == pytest.approx(0.0, abs=2.0)
    checks = {f["check"] for f in report["findings"]}
    assert {"magnetometer", "dual-antenna heading"} <= checks and "barometer" not in checks
    code, out, err = _diagnose(car, text)                      # the right config
    assert code == 0, err
    for block in ("magnetometer:", "barometer:", "dual-antenna heading:"):
        assert block in out
    assert "config: [magnetometer]" not in out and "config: [heading]" not in out, out


@pytest.fixture(scope="module")
def robot():
    result = simulate.simulate(profile="robot", duration=200, imu_rate=100, gnss_rate=1,
                               imu_errors="consumer", seed=5)
    document = deepcopy(result.config)
    document["magnetometer"] = {"date": "2026-06-01", "sigma": 0.2}
    mag = aiding_sensors.simulate_magnetometer(result, "2026-06-01", rate=10.0, sigma_ut=0.2)
    return result, parse_config(document, "robot"), mag


@pytest.mark.parametrize("axes, expected", [
    ((1, 0, 2, 1, 1, 1), ["turns against the gyro"]),                     # x and y swapped
    ((0, 1, 2, 1, -1, 1), ["turns against the gyro"]),                    # y negated
    ((1, 0, 2, 1, 1, -1), ["z axis points up", "turns against the gyro"]),  # ENU
    ((0, 1, 2, 1, 1, 1), []),                                             # body FRD
])
def test_magnetometer_axes(robot, axes, expected):
    result, config, mag = robot
    m = mag.mag_b[:, list(axes[:3])] * np.array(axes[3:], float)
    check, = sensor_checks(config, result.imu, None, result.gnss,
                           magnetometer=MagnetometerData(mag.path, mag.time, m))
    texts = " ".join(f.text for f in check.findings)
    for phrase in expected:
        assert phrase in texts, texts
    if not expected:
        assert not check.findings, texts
        assert check.figures["handedness_slope"] == pytest.approx(1.0, abs=0.1)


def test_a_barometer_in_feet():
    result = simulate.simulate(profile="car", duration=200, imu_rate=100, gnss_rate=1,
                               imu_errors="mems", seed=3)
    baro, _ = aiding_sensors.simulate_barometer(result, rate=10.0, sigma=0.3, bias_std=1.0,
                                                bias_corr_time=3600.0, form="height",
                                                datum=30.0)
    config = parse_config(deepcopy(result.config), "car")
    feet = BarometerData(baro.path, baro.time, baro.height / 0.3048, "height")
    check, = sensor_checks(config, result.imu, None, result.gnss, barometer=feet)
    assert check.figures["scale"] == pytest.approx(3.28, rel=0.1)
    assert "feet" in check.findings[0].text
    check, = sensor_checks(config, result.imu, None, result.gnss, barometer=baro)
    assert not check.findings and check.figures["scale"] == pytest.approx(1.0, abs=0.15)


@pytest.mark.slow
def test_a_bad_sensor_file_exits_2_in_one_line(car, tmp_path):
    bad = tmp_path / "mag.csv"
    bad.write_text("time,mag_x,mag_y,mag_z\n1,2,3\n")
    code, out, err = _main(["diagnose", car / "imu.csv", car / "gnss.csv", "-c",
                            car / "config.toml", "--magnetometer", bad, "-q"])
    assert code == 2 and err.count("\n") == 1 and "mag.csv" in err, err


def test_a_vertical_hard_iron_beyond_the_field_is_not_a_z_axis_up(robot):
    """-60 uT vertical (beyond -B_d, 35 uT): the dip as calibrated has the wrong sign, as a z
    axis up would give, but the magnitude is far off: the fit's hard_iron line, no z finding."""
    result, config, _ = robot
    mag = aiding_sensors.simulate_magnetometer(result, "2026-06-01", rate=10.0, sigma_ut=0.2,
                                               hard_iron_ut=(5.0, 0.0, -60.0))
    check, = sensor_checks(config, result.imu, None, result.gnss, magnetometer=mag)
    lines = [f.config_line for f in check.findings]
    assert lines == ["[magnetometer] hard_iron = [5.0, 0.0, -60.0]"], lines


def test_a_soft_iron_gets_its_config_line(robot):
    """x and y of the readings scaled by 1/1.05 and 1/0.95: the `soft_iron` line to write is
    diag(1 + e/2, 1 - e/2, 1), e = 0.1 (the config's A being the identity)."""
    result, config, mag = robot
    squeezed = MagnetometerData(mag.path, mag.time, mag.mag_b / [1.05, 0.95, 1.0])
    check, = sensor_checks(config, result.imu, None, result.gnss, magnetometer=squeezed)
    assert check.figures["ellipticity"] == pytest.approx(0.1, abs=0.01)
    line = next(f.config_line for f in check.findings if "soft_iron" in (f.config_line or ""))
    rows = json.loads(line.split(" = ", 1)[1])
    np.testing.assert_allclose(rows, np.diag([1.05, 0.95, 1.0]), atol=0.005)


def test_a_z_axis_up_with_a_large_hard_iron_is_still_z_up(robot):
    """z negated beside a [30, -10, 0] uT hard iron: the magnitude is far off (no small-misfit
    z-up), and a vertical hard iron of -2 B_d fits it level; the body's tilt tells them apart:
    a z-up finding, and no hard_iron line (it was [30.7, -10.3, -98.8])."""
    result, config, _ = robot
    mag = aiding_sensors.simulate_magnetometer(result, "2026-06-01", rate=10.0, sigma_ut=0.2,
                                               hard_iron_ut=(30.0, -10.0, 0.0))
    flipped = MagnetometerData(mag.path, mag.time, mag.mag_b * [1.0, 1.0, -1.0])
    check, = sensor_checks(config, result.imu, None, result.gnss, magnetometer=flipped)
    texts = " ".join(f.text for f in check.findings)
    assert "z axis points up" in texts, texts
    assert not any("hard_iron" in (f.config_line or "") for f in check.findings)
