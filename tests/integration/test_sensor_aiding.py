"""The aiding sensors end to end: dual-antenna heading, barometer and magnetometer fused by
pipeline.navigate (sensor_aiding.SensorAiding) on seeded simulations, their accuracy and their
sigmas (the mean NEES of yaw or height, at one epoch every 10 s, inside the two-sided 99 %
chi-square interval of that mean over seeds 5-7); and the command line: `ins-gnss simulate
--heading --barometer --magnetometer` then `ins-gnss run --heading --barometer --magnetometer`
(and --smooth), bad files, a missing [magnetometer] date or pygeomag, --true-lever-arm and
--true-time-offset. The cases are ins_gnss/sensor_protocols.py's, the protocol
scripts/sensor_figures.py prints (the README's and docs/validation.md's figures)."""
import re
import sys
import tomllib

import numpy as np
import pytest

from ins_gnss import cli, datafiles
from ins_gnss import sensor_protocols as figures

SEEDS = (5, 6, 7)


def assert_consistent(runs):
    """The pooled mean NEES of the runs inside the 99 % interval of its chi-square(n) / n."""
    nees = np.concatenate([r["nees"] for r in runs])
    low, high = figures.chi2_interval(nees.size, probability=0.99)
    assert low <= nees.mean() <= high, (nees.mean(), low, high)


CASES = {"heading": figures.heading_case,
         "barometer": lambda seed: figures.barometer_case(seed, "consumer"),
         "magnetometer": figures.magnetometer_case}


def check_case(kind, r):
    """Each sensor's figure: dual-antenna heading (1 Hz, 0.1 deg, 1 m baseline) on the
    consumer robot: yaw RMS 1.0-1.4 deg -> 0.03-0.04 deg, <= 0.2; barometer (10 Hz, 0.3 m
    noise, 1 m bias, 30 m datum) on the consumer car: the height drift over the 60 s outage
    8.6-10.2 m -> 0.3-0.45 m, at least halved; magnetometer (10 Hz, 0.2 uT) on the robot whose
    fixes have no velocity: yaw RMS 1.1-2.9 deg -> 0.2-0.35 deg, <= 2."""
    if kind == "heading":
        assert r["with"] <= 0.2 and r["without"] > 0.5, r   # the aid is what bounds it
    elif kind == "barometer":
        assert r["with"] <= 0.5 * r["without"] and r["with"] < 1.0, r
    else:
        assert r["with"] <= 2.0 and r["with"] < r["without"], r


@pytest.mark.parametrize("kind", sorted(CASES))
def test_each_sensor_bounds_its_error(kind):
    """Seed 5 (scripts/sensor_figures.py's table): the accuracy with and without."""
    if kind == "magnetometer":
        pytest.importorskip("pygeomag")
    check_case(kind, CASES[kind](5))


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(CASES))
def test_each_sensor_is_consistent_over_seeds(kind):
    """Seeds 5-7: the accuracy on each, and the pooled yaw / height NEES in its 99 % interval
    (heading 0.85, barometer ~1, magnetometer ~0.95 over 81-111 epochs)."""
    if kind == "magnetometer":
        pytest.importorskip("pygeomag")
    runs = [CASES[kind](seed) for seed in SEEDS]
    for r in runs:
        check_case(kind, r)
    assert_consistent(runs)


@pytest.mark.parametrize("configured", [(-1.0, 0.0, 0.0), (0.0, 1.0, 0.0)])
def test_a_heading_configured_the_wrong_way_is_refused_not_followed(configured):
    """The antennas' order swapped (180 deg) or the baseline configured across the body (90
    deg): while the fixes agree with the INS the heading's gate does not recover, so the yaw
    is the run's without the heading (1.39 deg; it went to the heading's 90 / 180 deg, the
    position 20 / 230 m off, when a lasting disagreement widened the attitude), and the
    summary names the disagreement."""
    r = figures.wrong_baseline_case(5, configured)
    assert r["recoveries"] == 0
    assert r["with"] == pytest.approx(r["without"], rel=0.1), r
    expected = 180.0 if configured[0] < 0 else 90.0
    angle = float(r["summary"].split("by a mean ")[1].split(" deg")[0])
    assert abs(abs(angle) - expected) < 5.0, r["summary"]
    assert "[heading] baseline" in r["summary"]


def test_the_baseline_azimuth_state_takes_a_mounting_error():
    """The MEMS car's heading baseline configured 10 deg off ([1, 0.176, 0]). As configured the
    headings pass the gate and hold the yaw 10 deg off while the fixes' velocities drive Q's
    scale to the thousands (and the summary says so); with [heading] azimuth_std = 20 the state
    finds -9.89 +- 0.04 deg (true -9.98) and the yaw RMS after 100 s is 0.11 deg (0.13 without
    the heading), Q's scale 1."""
    r = figures.azimuth_case(3)
    assert r["configured"] > 5.0 and r["alpha_configured"] > 16.0, r
    assert "Q's noise scale grew" in r["summary"]
    assert abs(r["azimuth"] - r["truth"]) < 0.3 and r["azimuth_std"] < 0.2, r
    assert r["with"] <= 0.2 and r["alpha_with"] < 2.0, r


def test_the_heading_is_predicted_at_the_clock_offset():
    """The robot's IMU stamps 50 ms early, the heading and the fixes on the GNSS clock, [imu]
    time_offset_std = 0.1 s: the heading predicted at the engine's t - tau^ gives the clock
    offset (49.9 +- 0.6 ms) and the yaw RMS 0.105 deg; predicted at t (before) they were
    22 +- 24 ms and 0.27 deg (0.57 without the clock state)."""
    r = figures.heading_clock_case(5)
    assert abs(r["tau"] - 0.05) < 0.005 and abs(r["tau"] - 0.05) < 3.0 * r["tau_std"], r
    assert r["yaw"] <= 0.15, r


def test_a_soft_iron_the_config_lacks_is_fitted():
    """The magnetometer's x and y scaled 1.1 and 0.9 (a soft iron; the config says none) beside
    the 20 uT hard iron: the sphere fit's horizontal soft iron takes it out with the hard iron
    (the states alone, before, gave 3.5 deg): yaw RMS 0.37 deg for seed 7."""
    r = figures.hard_iron_case(7, soft_iron=np.diag([1.1, 0.9, 1.0]))
    assert r["with"] <= 0.5, r
    assert np.all(np.abs(r["error"][:2]) < 0.1), r["error"]
    # the summary: the soft iron's e and f, the hard iron used at the end (true 20, 0, 0 uT)
    found = re.search(r"e = ([-+.\d]+), f = ([-+.\d]+)", r["summary"])
    assert found and abs(float(found.group(1)) - 0.2) < 0.02, r["summary"]
    end = re.search(r"hard iron at the end \(([^)]*)\) \+- \(([^)]*)\) uT", r["summary"])
    h = np.array([float(v) for v in end.group(1).split(",")])
    np.testing.assert_allclose(h[:2], [20.0, 0.0], atol=0.1)


@pytest.mark.slow
def test_a_fitted_soft_iron_keeps_the_yaw_sigma_honest_over_seeds():
    """The same over seeds 5-7: yaw RMS 0.63, 0.39, 0.37 deg, and the pooled yaw NEES inside
    its 99 % interval (1.17, 0.83, 1.84 per seed: one seed's 27 epochs are too few alone)."""
    runs = [figures.hard_iron_case(seed, soft_iron=np.diag([1.1, 0.9, 1.0])) for seed in SEEDS]
    assert all(r["with"] <= 0.7 for r in runs), [r["with"] for r in runs]
    assert_consistent(runs)


def test_a_heading_some_degrees_off_is_named():
    """A baseline configured 10 deg off ([1, 0.176, 0]): the headings pass the gate and take the
    yaw 10 deg off; the fixes' velocities then push Q's scale to x19.6, and the summary says
    so and names diagnose --heading."""
    r = figures.wrong_baseline_case(5, (1.0, 0.176, 0.0))
    assert "Q's noise scale grew" in r["summary"] and "diagnose --heading" in r["summary"], r


@pytest.mark.slow
def test_an_unmodelled_hard_iron_costs_accuracy_not_the_track():
    """A 20 uT hard iron (the robot's horizontal field is 19 uT) the config lacks. As
    configured: the magnetometer moves only its own R's scale, Q's stays at 1 (it went to the
    1e4 bound when the magnetometer's correlated innovations could move it, yaw RMS 34.6 deg),
    and the yaw RMS is 7.5 deg (1.06 without the magnetometer; the track is kept, not the
    magnetometer's accuracy). With [magnetometer] hard_iron_std the sphere fit and the states
    take it out: yaw RMS 0.41 deg, the hard iron within 0.02 uT horizontally and 0.34 uT
    vertically (its sigma 0.67 uT: the start's floor for the field model's error), the yaw
    NEES in its interval."""
    r = figures.hard_iron_case(5)
    assert r["alpha"] < 2.0, r["alpha"]
    assert r["configured"] < 10.0, r["configured"]
    assert r["with"] <= 0.5 and r["with"] < r["without"] / 2, r
    assert np.all(np.abs(r["error"][:2]) < 0.1) and abs(r["error"][2]) < 1.0, r["error"]
    assert np.all(np.abs(r["error"]) < 4.0 * r["sigma"] + 0.01), (r["error"], r["sigma"])
    assert_consistent([r])


@pytest.mark.slow
def test_barometer_halves_the_mems_car_drift_too():
    """MEMS car (its drift without: 0.8-3.7 m) over six seeds; height NEES near 1."""
    runs = [figures.barometer_case(seed, "mems") for seed in range(5, 11)]
    for r in runs:
        assert r["with"] <= 0.5 * r["without"], r
    assert_consistent(runs)


# ---------------------------------------------------------------- command line

def _cli(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    return code, capsys.readouterr().err.strip()


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    """`ins-gnss simulate` of a 120 s consumer robot with the three sensors."""
    pytest.importorskip("pygeomag")
    out = tmp_path_factory.mktemp("sensors")
    assert cli.main(["simulate", "-o", str(out), "--profile", "robot", "--duration", "120",
                     "--imu", "consumer", "--seed", "5", "--heading", "--barometer",
                     "--magnetometer", "-q"]) == 0
    return out


def test_simulate_writes_the_sensor_files_and_their_config(scenario):
    for name in ("heading.csv", "barometer.csv", "magnetometer.csv"):
        assert (scenario / name).is_file(), name
    config = tomllib.loads((scenario / "config.toml").read_text())
    assert config["heading"]["baseline"] == [1.0, 0.0, 0.0]
    assert config["barometer"]["sigma"] == 0.3
    assert config["barometer"]["bias_std"] == pytest.approx(np.hypot(1.0, 3.0))
    assert config["magnetometer"]["date"] == "2026-06-01"
    assert (scenario / "barometer.csv").read_text().startswith("time,pressure\n")


def _yaw_rms(solution, truth):
    sol, ref = datafiles.read_table(solution), datafiles.read_table(truth)
    rows = np.searchsorted(ref["time"], sol["time"] - 1e-6)
    err = (sol["yaw"] - ref["yaw"][rows] + 180.0) % 360.0 - 180.0
    return float(np.sqrt(np.mean(err ** 2)))


@pytest.mark.parametrize("smooth", [False, True])
def test_run_fuses_the_three_files(scenario, capsys, tmp_path, smooth):
    out = tmp_path / "solution.csv"
    code, err = _cli(capsys, "run", scenario / "imu.csv", scenario / "gnss.csv", "-c",
                     scenario / "config.toml", "-o", out, "--heading", scenario / "heading.csv",
                     "--barometer", scenario / "barometer.csv", "--magnetometer",
                     scenario / "magnetometer.csv", *(["--smooth"] if smooth else []))
    assert code == 0, err
    assert "sensor updates: heading 120 applied (0 rejected), barometer 240 applied" in err, err
    assert "magnetometer 240 applied" in err, err
    assert _yaw_rms(out, scenario / "truth.csv") < 0.2
    plain = tmp_path / "plain.csv"
    assert _cli(capsys, "run", scenario / "imu.csv", scenario / "gnss.csv", "-c",
                scenario / "config.toml", "-o", plain, "-q")[0] == 0
    assert _yaw_rms(plain, scenario / "truth.csv") > 2 * _yaw_rms(out, scenario / "truth.csv")


@pytest.mark.parametrize("kind", ["heading", "barometer", "magnetometer"])
def test_smooth_with_each_sensor_alone(scenario, capsys, tmp_path, kind):
    out = tmp_path / "solution.csv"
    code, err = _cli(capsys, "run", scenario / "imu.csv", scenario / "gnss.csv", "-c",
                     scenario / "config.toml", "-o", out, f"--{kind}", scenario / f"{kind}.csv",
                     "--smooth")
    assert code == 0, err
    assert f"sensor updates: {kind} " in err and "smoothed" in err, err
    assert datafiles.read_table(out)["time"].size > 1000


BAD = {"heading": ("time,heading,sigma_heading\n345600.5,10.0,0.1\n345601.5,10.0,-1\n",
                   "row 3"),
       "barometer": ("time,pressure\n345600.5,1013.2\n", "row 2"),
       "magnetometer": ("time,mag_x,mag_y,mag_z\n345600.5,20000,0,40000\n", "row 2")}


@pytest.mark.parametrize("kind", sorted(BAD))
def test_a_bad_sensor_file_exits_2_in_one_line(scenario, capsys, tmp_path, kind):
    text, row = BAD[kind]
    bad = tmp_path / f"{kind}.csv"
    bad.write_text(text)
    out = tmp_path / "solution.csv"
    code, err = _cli(capsys, "run", scenario / "imu.csv", scenario / "gnss.csv", "-c",
                     scenario / "config.toml", "-o", out, f"--{kind}", bad, "-q")
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert str(bad) in err and row in err, err
    assert not out.exists()


def test_magnetometer_without_a_date_names_the_key(scenario, capsys, tmp_path):
    config = tmp_path / "config.toml"
    config.write_text((scenario / "config.toml").read_text()
                      .replace('date = "2026-06-01"\n', ""))
    code, err = _cli(capsys, "run", scenario / "imu.csv", scenario / "gnss.csv", "-c", config,
                     "-o", tmp_path / "s.csv", "--magnetometer", scenario / "magnetometer.csv")
    assert code == 2 and len(err.splitlines()) == 1, err
    assert "[magnetometer] date" in err, err


@pytest.mark.parametrize("command", ["run", "simulate"])
def test_missing_pygeomag_names_the_extra(scenario, capsys, tmp_path, monkeypatch, command):
    monkeypatch.setitem(sys.modules, "pygeomag", None)         # import pygeomag -> ImportError
    if command == "run":
        argv = ("run", scenario / "imu.csv", scenario / "gnss.csv", "-c",
                scenario / "config.toml", "-o", tmp_path / "s.csv", "--magnetometer",
                scenario / "magnetometer.csv")
    else:
        argv = ("simulate", "-o", tmp_path / "sim", "--duration", "10", "--magnetometer", "-q")
    code, err = _cli(capsys, *argv)
    assert code == 2 and len(err.splitlines()) == 1, err
    assert 'ins_gnss[magnetometer]' in err and "pygeomag" in err, err
    assert not (tmp_path / "s.csv").exists() and not (tmp_path / "sim" / "imu.csv").exists()


def test_help_names_the_flags(capsys):
    for command, flags in (("run", ("--heading", "--barometer", "--magnetometer")),
                           ("simulate", ("--heading", "--heading-rate", "--heading-sigma",
                                         "--heading-baseline", "--barometer", "--barometer-rate",
                                         "--barometer-sigma", "--magnetometer",
                                         "--magnetometer-date", "--true-lever-arm",
                                         "--true-time-offset"))):
        with pytest.raises(SystemExit):
            cli.main([command, "--help"])
        text = capsys.readouterr().out
        for flag in flags:
            assert flag in text, (command, flag)


def test_true_lever_arm_and_time_offset_differ_from_the_config(capsys, tmp_path):
    """--true-lever-arm moves the fixes, not the config's lever arm; --true-time-offset S
    writes the IMU stamps S early (IMU time + S = GNSS time) with no [imu] time_offset."""
    common = ["simulate", "--duration", "20", "--seed", "3", "--lever-arm", "0.5,0.2,-1.0", "-q"]
    base, moved = tmp_path / "base", tmp_path / "moved"
    assert _cli(capsys, *common, "-o", base)[0] == 0
    assert _cli(capsys, *common, "-o", moved, "--true-lever-arm", "1.5,0.2,-1.0",
                "--true-time-offset", "0.02")[0] == 0
    config = tomllib.loads((moved / "config.toml").read_text())
    assert config["gnss"]["lever_arm"] == [0.5, 0.2, -1.0]
    assert "time_offset" not in config["imu"]
    assert (moved / "truth.csv").read_bytes() == (base / "truth.csv").read_bytes()
    imu_base, imu_moved = (datafiles.read_table(d / "imu.csv") for d in (base, moved))
    np.testing.assert_allclose(imu_moved["time"], imu_base["time"] - 0.02, atol=1e-9)
    assert np.array_equal(imu_moved["dtheta_x"], imu_base["dtheta_x"])
    g_base, g_moved = (datafiles.read_table(d / "gnss.csv") for d in (base, moved))
    assert not np.array_equal(g_base["lat"], g_moved["lat"])   # the antenna 1 m further ahead
