"""`ins-gnss diagnose`: on a short simulated car (90 s, 100 Hz MEMS IMU, 2 Hz fixes with 0.3 m
and 0.03 m/s sigmas) it finds an IMU clock offset the log was written with, names IMU axes in
forward-left-up, reports no finding on the clean log, and refuses bad input with one line; on
rtklibexplorer_drive, with the config's time offset set to 0, it finds the shipped -0.08 s."""
from __future__ import annotations

import contextlib
import io as _io
import json
import re
import shutil
from pathlib import Path

import pytest

from ins_gnss import cli, diagnose_offset, simulate

REPO = Path(__file__).resolve().parents[2]
RTKLIB = REPO / "data" / "real" / "rtklibexplorer_drive"
CLOCK_OFFSET = 0.05      # s: the IMU's stamps written this much early: time_offset = +0.05


def _main(argv):
    """cli.main with stdout and stderr captured: (status, stdout, stderr)."""
    out, err = _io.StringIO(), _io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def _rewrite_imu(folder: Path, row):
    """Rewrite folder/imu.csv with row(values: dict) -> dict applied to every data row."""
    lines = (folder / "imu.csv").read_text().splitlines()
    names = lines[0].split(",")
    out = [lines[0]]
    for line in lines[1:]:
        values = row(dict(zip(names, (float(v) for v in line.split(",")))))
        out.append(",".join(repr(values[n]) for n in names))
    (folder / "imu.csv").write_text("\n".join(out) + "\n")


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    folder = tmp_path_factory.mktemp("diagnose") / "clean"
    result = simulate.simulate(profile="car", duration=90.0, imu_rate=100.0, gnss_rate=2.0,
                               imu_errors="mems", seed=31, gnss_sigma_h=0.3, gnss_sigma_v=0.6,
                               gnss_sigma_vel=0.03)
    simulate.write_scenario(result, folder)
    return folder


def _variant(clean, name, row):
    folder = clean.parent / name
    if not folder.exists():
        shutil.copytree(clean, folder)
        _rewrite_imu(folder, row)
    return folder


def _args(folder, *extra):
    return ["diagnose", folder / "imu.csv", folder / "gnss.csv", "-c", folder / "config.toml",
            "-q", *extra]


def test_a_clean_log_has_no_finding(clean):
    """Measured: peak +0.0017 +- 0.0039 s, 0.7 nats above the config's 0; median NIS/dof 0.87
    and 0.80 (chi-square 0.79)."""
    code, out, err = _main(_args(clean))
    assert code == 0, err
    assert "no finding: the log agrees with the config" in out
    assert "  finding:" not in out and "    config:" not in out
    assert "forward-right-down as configured" in out
    peak = float(re.search(r"peak ([-+]\d\.\d+) s \+- (\d\.\d+) s", out).group(1))
    assert abs(peak) < 0.005


def test_a_clean_logs_innovations_are_white(clean, tmp_path):
    """The simulator's fixes are white and the config its own: each kind's horizontal
    innovations' autocorrelation at one fix and 1, 5, 10 s stays within 3/sqrt(N) (measured
    |r| <= 0.08 over 179 fixes, where 3/sqrt(N) = 0.22)."""
    code, _, err = _main(_args(clean, "--json", tmp_path / "d.json"))
    assert code == 0, err
    noise = json.loads((tmp_path / "d.json").read_text())["noise"]
    for kind in ("position", "velocity"):
        lags = noise[kind]["autocorrelation"]
        assert [lag for lag, _ in lags] == [0.5, 1.0, 5.0, 10.0]
        for lag, r in lags:
            assert abs(r) < 3.0 / noise[kind]["fixes"] ** 0.5, (kind, lag, r)


def test_an_imu_clock_written_early_is_found_with_its_config_line(clean, tmp_path):
    """IMU time written 0.05 s early (IMU time + 0.05 = GNSS time): the peak is found within
    10 ms and the config line says time_offset = 0.05 within that (measured +0.0517 +- 0.0039
    s, 270 nats above the config's 0: `time_offset = 0.052`). The JSON file holds the same
    figures."""
    folder = _variant(clean, "early", lambda v: dict(v, time=v["time"] - CLOCK_OFFSET))
    out_json = tmp_path / "diagnosis.json"
    code, out, err = _main(_args(folder, "--json", out_json))
    assert code == 0, err
    line = re.search(r"config: \[imu\] time_offset = ([-+0-9.e]+)", out)
    assert line is not None, out
    assert abs(float(line.group(1)) - CLOCK_OFFSET) <= 0.01
    figures = json.loads(out_json.read_text())
    offset = figures["time_offset"]
    assert abs(offset["peak_s"] - CLOCK_OFFSET) <= 0.01
    assert offset["interval_s"][0] < offset["peak_s"] < offset["interval_s"][1]
    assert offset["half_width_s"] < 0.01
    assert offset["config_line"] == f"[imu] time_offset = {line.group(1)}"
    assert [f["check"] for f in figures["findings"]] == ["time_offset"]
    assert figures["imu"]["rate_hz"] == pytest.approx(100.0)
    assert figures["gnss"]["sigma_median"]["sigma_vn"] == pytest.approx(0.03)
    assert set(figures["noise"]) >= {"position", "velocity", "expected_median_nis_per_dof"}
    assert not list(tmp_path.glob(".*.tmp"))


def test_forward_left_up_axes_are_named(clean):
    """y and z negated (ROS REP 103 axes): the axes finding with the mounting line, and the
    filter checks are left out (they would only measure the wrong axes)."""
    flipped = ("dtheta_y", "dtheta_z", "dvel_y", "dvel_z")
    folder = _variant(clean, "flu", lambda v: {k: -x if k in flipped else x
                                               for k, x in v.items()})
    code, out, err = _main(_args(folder))
    assert code == 0, err
    assert "IMU axes look forward-left-up" in out
    assert "config: [imu] mounting = [180, 0, 0]" in out
    assert "not run: the IMU axes above" in out


def test_a_yaw_180_deg_off_and_a_gnss_outage(clean, tmp_path):
    """The config's [initial] attitude yaw turned by 180 deg and 10 s of fixes deleted: the yaw
    finding with the attitude line to write (the GNSS course's), the outage counted, and the
    filter checks left out (with the figures as given the runs only measure the yaw)."""
    folder = tmp_path / "yaw"
    shutil.copytree(clean, folder)
    text = (folder / "config.toml").read_text()
    found = re.search(r"(?m)^attitude = \[([^\]]*)\]", text)
    roll, pitch, yaw = (float(v) for v in found.group(1).split(","))
    (folder / "config.toml").write_text(text.replace(
        found.group(0), f"attitude = [{roll}, {pitch}, {(yaw + 180.0) % 360.0}]"))
    lines = (folder / "gnss.csv").read_text().splitlines()
    (folder / "gnss.csv").write_text("\n".join(lines[:100] + lines[120:]) + "\n")
    code, out, err = _main(_args(folder, "--json", tmp_path / "d.json"))
    assert code == 0, err
    assert f"config: [initial] attitude = [{roll:g}, {pitch:g}, {yaw:g}]" in out
    figures = json.loads((tmp_path / "d.json").read_text())
    assert [f["check"] for f in figures["findings"]] == ["heading"]
    assert figures["gnss"]["gaps"]["count"] == 1
    assert 10.0 < figures["gnss"]["gaps"]["longest_s"] < 11.0
    assert figures["time_offset"] is None and figures["runs"] == 0
    assert "not run: the [initial] attitude yaw above" in out


def test_a_sweep_that_ends_before_the_peak_says_so(clean):
    """--offsets all below the true +0.05 s: log L is highest at the sweep's end (the config's
    own 0 s, always run); a finding without a config line, never "no finding"."""
    folder = _variant(clean, "early", lambda v: dict(v, time=v["time"] - CLOCK_OFFSET))
    code, out, err = _main(_args(folder, "--offsets=-0.3,-0.2,-0.1"))
    assert code == 0, err
    assert "finding: log L is highest at the sweep's end, 0 s" in out
    assert "config: [imu] time_offset" not in out and "no finding" not in out


def test_the_offset_sweep_parses_and_refuses(tmp_path, clean):
    assert diagnose_offset.parse_offsets("-0.1, 0,0.1") == [-0.1, 0.0, 0.1]
    for bad in ("0,0.1", "a,b,c", "0,1,20", "0,nan,1"):
        with pytest.raises(Exception) as info:
            diagnose_offset.parse_offsets(bad)
        assert "--offsets" in str(info.value)


@pytest.mark.parametrize("case", ["missing", "bad_value", "bad_key", "offsets", "json_input"])
def test_bad_input_exits_2_with_one_line(clean, tmp_path, case):
    imu, gnss, config = clean / "imu.csv", clean / "gnss.csv", clean / "config.toml"
    extra = []
    if case == "missing":
        imu = tmp_path / "nothing.csv"
    elif case == "bad_value":
        gnss = tmp_path / "gnss.csv"
        lines = (clean / "gnss.csv").read_text().splitlines()
        lines[5] = ",".join(["x"] + lines[5].split(",")[1:])
        gnss.write_text("\n".join(lines) + "\n")
    elif case == "bad_key":
        config = tmp_path / "config.toml"
        config.write_text((clean / "config.toml").read_text().replace(
            "[initial]", "[initial]\ntypo_key = 1", 1))
    elif case == "offsets":
        extra = ["--offsets", "0,0.1"]
    elif case == "json_input":
        extra = ["--json", gnss]
    before = gnss.read_bytes() if gnss.exists() else None
    code, out, err = _main(["diagnose", imu, gnss, "-c", config, "-q", *extra])
    assert code == 2, (out, err)
    assert out == ""
    assert len(err.strip().splitlines()) == 1 and err.startswith("ins-gnss: error: ")
    assert "Traceback" not in err
    if before is not None:
        assert gnss.read_bytes() == before


@pytest.mark.slow        # ~11 filter runs on the 549 s drive: ~25 s of CPU
def test_rtklib_drive_time_offset_is_found_from_zero(tmp_path):
    """The shipped config with [imu] time_offset = 0: diagnose finds the shipped -0.08 s
    within 10 ms and prints its config line (measured -0.0796 +- 0.0020 s: `time_offset =
    -0.08`; the same with the shipped config itself, default sweep)."""
    text = (RTKLIB / "config.toml").read_text()
    config = tmp_path / "config.toml"
    config.write_text(re.sub(r"(?m)^time_offset = -0\.08", "time_offset = 0.0", text))
    assert "time_offset = 0.0" in config.read_text()
    code, out, err = _main(["diagnose", RTKLIB / "imu.csv", RTKLIB / "gnss.csv", "-c", config,
                            "-q", "--offsets=-0.15,-0.1,-0.05,0,0.05"])
    assert code == 0, err
    line = re.search(r"config: \[imu\] time_offset = ([-+0-9.e]+)", out)
    assert line is not None, out
    assert abs(float(line.group(1)) - (-0.08)) <= 0.01
