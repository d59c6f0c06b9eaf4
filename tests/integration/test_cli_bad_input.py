"""Bad input (docs/formats.md, "Command line"): exit status 2, one line naming the file/row/key, no traceback, and
no output file. One test per kind of bad input."""
import subprocess
import sys

import numpy as np
import pytest

from ins_gnss import cli, frames

T0 = 345600.0


@pytest.fixture
def good(tmp_path):
    """A 20 s stationary log at 100 Hz (exact increments) with 1 Hz fixes and a config."""
    frame = frames.TangentialFrame(35.0, 139.0, 40.0)
    C_b_t = frames.euler_to_dcm(0.01, -0.02, 0.5)
    n, dt = 2000, 0.01
    omega = C_b_t.T @ frame.omega_ie_t
    f = -C_b_t.T @ frame.gravity_t(np.zeros(3))
    time = T0 + dt * np.arange(n)
    imu = tmp_path / "imu.csv"
    rows = [f"{t:.4f},{omega[0]:.12e},{omega[1]:.12e},{omega[2]:.12e},{f[0]:.9e},{f[1]:.9e},{f[2]:.9e}"
            for t in time]
    imu.write_text("time,gyro_x,gyro_y,gyro_z,accel_x,accel_y,accel_z\n" + "\n".join(rows) + "\n")
    gnss = tmp_path / "gnss.csv"
    fixes = [f"{T0 + 0.5 + k:.3f},35.000000000,139.000000000,40.000,1.0,1.0,2.0" for k in range(19)]
    gnss.write_text("time,lat,lon,height,sigma_n,sigma_e,sigma_d\n" + "\n".join(fixes) + "\n")
    config = tmp_path / "config.toml"
    config.write_text("[imu]\ngyro_arw = 0.3\n\n[initial]\nattitude = [0.573, -1.146, 28.648]\n"
                      "velocity = [0.0, 0.0, 0.0]\n")
    return {"imu": imu, "gnss": gnss, "config": config, "out": tmp_path / "solution.csv",
            "dir": tmp_path}


def run(capsys, imu, gnss, config, out):
    code = cli.main(["run", str(imu), str(gnss), "-c", str(config), "-o", str(out), "-q"])
    err = capsys.readouterr().err.strip()
    return code, err


def assert_bad(capsys, good, must_name, imu=None, gnss=None, config=None, also=()):
    code, err = run(capsys, imu or good["imu"], gnss or good["gnss"], config or good["config"],
                    good["out"])
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    assert must_name in err, err
    for text in also:
        assert text in err, err
    assert not good["out"].exists()
    assert not list(good["dir"].glob(".solution.csv.*")), "temporary file left behind"


def edit(path, new_path, line_no, replace):
    lines = path.read_text().splitlines(keepends=True)
    lines[line_no - 1] = replace(lines[line_no - 1])
    new_path.write_text("".join(lines))
    return new_path


def test_good_input_runs(capsys, good):
    code, err = run(capsys, good["imu"], good["gnss"], good["config"], good["out"])
    assert code == 0, err
    assert good["out"].exists()


def test_missing_file(capsys, good):
    assert_bad(capsys, good, "nope.csv", imu=good["dir"] / "nope.csv", also=["not found"])


def test_missing_column(capsys, good):
    bad = edit(good["imu"], good["dir"] / "missing.csv", 1,
               lambda l: l.replace(",accel_z", ",accel_q"))
    assert_bad(capsys, good, "missing.csv", imu=bad, also=["accel_z"])


def test_misspelt_gnss_column(capsys, good):
    bad = edit(good["gnss"], good["dir"] / "gnss_typo.csv", 1, lambda l: l.replace("lat,", "latt,"))
    assert_bad(capsys, good, "gnss_typo.csv", gnss=bad, also=["'lat'"])


def test_non_numeric_value(capsys, good):
    bad = edit(good["imu"], good["dir"] / "text.csv", 8, lambda l: l.replace(",", ",abc,", 1)
               .replace(",abc,", ",abc", 1))
    assert_bad(capsys, good, "text.csv", imu=bad, also=["row 8"])


def test_nan_value(capsys, good):
    bad = edit(good["gnss"], good["dir"] / "nan.csv", 4,
               lambda l: ",".join(["nan" if i == 2 else v for i, v in enumerate(l.split(","))]))
    assert_bad(capsys, good, "nan.csv", gnss=bad, also=["row 4", "'lon'"])


def test_time_going_backwards(capsys, good):
    lines = good["imu"].read_text().splitlines(keepends=True)
    t5 = float(lines[5].split(",")[0])
    bad = good["dir"] / "back.csv"
    lines[6] = f"{t5 - 1.0:.4f}," + lines[6].split(",", 1)[1]
    bad.write_text("".join(lines))
    assert_bad(capsys, good, "back.csv", imu=bad, also=["row 7", "backwards"])


def test_time_repeating(capsys, good):
    lines = good["gnss"].read_text().splitlines(keepends=True)
    lines[3] = lines[2]
    bad = good["dir"] / "repeat.csv"
    bad.write_text("".join(lines))
    assert_bad(capsys, good, "repeat.csv", gnss=bad, also=["row 4", "repeats"])


def test_time_ranges_do_not_overlap(capsys, good):
    lines = good["gnss"].read_text().splitlines(keepends=True)
    shifted = [lines[0]] + [f"{float(l.split(',')[0]) + 1000:.3f}," + l.split(",", 1)[1]
                            for l in lines[1:]]
    bad = good["dir"] / "later.csv"
    bad.write_text("".join(shifted))
    assert_bad(capsys, good, "later.csv", gnss=bad, also=["overlap"])


def test_accelerometer_in_g(capsys, good):
    lines = good["imu"].read_text().splitlines(keepends=True)
    out = [lines[0]]
    for l in lines[1:]:
        v = l.strip().split(",")
        out.append(",".join(v[:4] + [f"{float(x) / 9.80665:.9e}" for x in v[4:]]) + "\n")
    bad = good["dir"] / "in_g.csv"
    bad.write_text("".join(out))
    assert_bad(capsys, good, "in_g.csv", imu=bad, also=["in g instead of m/s^2"])


def test_gyro_in_deg_per_s(capsys, good):
    lines = good["imu"].read_text().splitlines(keepends=True)
    v = lines[100].strip().split(",")
    v[3] = f"{45.0:.6e}"                     # a 45 deg/s yaw rate written as 45 "rad/s"
    lines[100] = ",".join(v) + "\n"
    bad = good["dir"] / "deg.csv"
    bad.write_text("".join(lines))
    assert_bad(capsys, good, "deg.csv", imu=bad, also=["row 101", "gyro_z", "deg/s"])


def test_unknown_config_key(capsys, good):
    cfg = good["dir"] / "typo.toml"
    cfg.write_text(good["config"].read_text().replace("gyro_arw", "gyro_arv"))
    assert_bad(capsys, good, "gyro_arv", config=cfg, also=["typo.toml"])


def test_unknown_config_section(capsys, good):
    cfg = good["dir"] / "section.toml"
    cfg.write_text(good["config"].read_text() + "\n[imuu]\nx = 1\n")
    assert_bad(capsys, good, "[imuu]", config=cfg)


def test_config_value_of_wrong_type(capsys, good):
    cfg = good["dir"] / "type.toml"
    cfg.write_text(good["config"].read_text().replace("gyro_arw = 0.3", 'gyro_arw = "0.3"'))
    assert_bad(capsys, good, "gyro_arw", config=cfg, also=["type.toml"])


@pytest.mark.parametrize("section, key, value", [("imu", "gyro_arw", "1e30"),
                                                ("imu", "accel_bias_std", "5000.0"),
                                                ("imu", "gyro_misalignment_std", "2e5"),
                                                ("gnss", "sigma_horizontal", "1e9")])
def test_config_value_orders_of_magnitude_off(capsys, good, section, key, value):
    """A figure beyond any sensor (a unit slip, 1e30) is refused by name, not navigated with."""
    cfg = good["dir"] / "huge.toml"
    text = good["config"].read_text().replace("gyro_arw = 0.3\n", "")
    cfg.write_text(text.replace(f"[{section}]\n", f"[{section}]\n{key} = {value}\n")
                   if f"[{section}]" in text else text + f"\n[{section}]\n{key} = {value}\n")
    assert_bad(capsys, good, key, config=cfg, also=["huge.toml", "beyond any sensor"])


def test_config_figures_of_real_sensors_pass():
    """The bounds leave every real grade room: the worst shipped or typical figures parse."""
    from ins_gnss.config import parse_config
    parse_config({"imu": {"gyro_arw": 60.0, "accel_vrw": 60.0, "gyro_bias_std": 36000.0,
                          "accel_bias_std": 1000.0, "gyro_scale_factor_std": 1.0e5,
                          "gyro_misalignment_std": 3.0e4, "gyro_arw_per_vibration": 5.0},
                  "gnss": {"sigma_horizontal": 1000.0, "sigma_velocity": 50.0}})


def test_config_not_toml(capsys, good):
    cfg = good["dir"] / "broken.toml"
    cfg.write_text("[imu\ngyro_arw = 0.3\n")
    assert_bad(capsys, good, "broken.toml", config=cfg, also=["TOML"])


def test_empty_file(capsys, good):
    empty = good["dir"] / "empty.csv"
    empty.write_text("")
    assert_bad(capsys, good, "empty.csv", imu=empty)


def test_ragged_row(capsys, good):
    bad = edit(good["imu"], good["dir"] / "ragged.csv", 10, lambda l: l.rstrip("\n") + ",1.0\n")
    assert_bad(capsys, good, "ragged.csv", imu=bad, also=["row 10"])


def test_negative_sigma(capsys, good):
    bad = edit(good["gnss"], good["dir"] / "sigma.csv", 3, lambda l: l.replace(",1.0,1.0,", ",-1.0,1.0,"))
    assert_bad(capsys, good, "sigma.csv", gnss=bad, also=["row 3", "sigma_n"])


def test_latitude_out_of_range(capsys, good):
    bad = edit(good["gnss"], good["dir"] / "rad.csv", 5, lambda l: l.replace("35.000000000", "135.0"))
    assert_bad(capsys, good, "rad.csv", gnss=bad, also=["row 5", "lat"])


def test_output_folder_missing(capsys, good):
    code, err = run(capsys, good["imu"], good["gnss"], good["config"], good["dir"] / "no" / "s.csv")
    assert code == 2 and "does not exist" in err and len(err.splitlines()) == 1


def test_console_entry_point_in_a_subprocess(good):
    """The real process: exit 2, one line, no traceback, no output file."""
    p = subprocess.run([sys.executable, "-m", "ins_gnss.cli", "run", str(good["dir"] / "x.csv"),
                        str(good["gnss"]), "-c", str(good["config"]), "-o", str(good["out"])],
                       capture_output=True, text=True)
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1 and "x.csv" in p.stderr
    assert "Traceback" not in p.stderr and not good["out"].exists()


def test_velocity_latency_out_of_range(capsys, good):
    cfg = good["dir"] / "latency.toml"
    cfg.write_text(good["config"].read_text() + "\n[gnss]\nvelocity_latency = 126.0\n")
    assert_bad(capsys, good, "velocity_latency", config=cfg, also=["latency.toml", "[-1, 1]"])


def test_imu_time_offset_out_of_range(capsys, good):
    cfg = good["dir"] / "offset.toml"
    cfg.write_text(good["config"].read_text().replace("[imu]\n", "[imu]\ntime_offset = 3600.0\n"))
    assert_bad(capsys, good, "time_offset", config=cfg, also=["offset.toml", "[-10, 10]"])
