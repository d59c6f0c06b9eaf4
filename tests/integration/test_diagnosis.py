"""The two most common mistakes with real logs, named (plausibility.py): an [initial] attitude
yaw 180 deg off, and an IMU in forward-left-up axes (y and z negated, ROS's REP 103) where the
package expects forward-right-down. Each is built from a simulated drive and run through the
command line."""
import re
import shutil

import numpy as np
import pytest

from ins_gnss import cli, datafiles, pipeline, simulate
from ins_gnss import plausibility as pl
from ins_gnss.config import load_config


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """A 180 s simulated car drive (imu.csv, gnss.csv, config.toml with [initial] attitude)."""
    folder = tmp_path_factory.mktemp("drive")
    simulate.write_scenario(simulate.simulate("car", duration=180.0, seed=4), folder)
    return folder


def copy(drive, folder):
    folder.mkdir()
    for name in ("imu.csv", "gnss.csv", "config.toml"):
        shutil.copy(drive / name, folder / name)
    return folder


def with_yaw_turned(folder, degrees):
    text = (folder / "config.toml").read_text()
    m = re.search(r"^attitude = \[(.*), (.*), (.*)\]$", text, re.M)
    yaw = (float(m.group(3)) + degrees) % 360.0
    (folder / "config.toml").write_text(text.replace(
        m.group(0), f"attitude = [{m.group(1)}, {m.group(2)}, {yaw:g}]"))
    return float(m.group(3))


def in_flu_axes(folder):
    """The IMU file rewritten in forward-left-up axes: y and z negated."""
    imu = datafiles.read_table(folder / "imu.csv")
    for name in ("dtheta_y", "dtheta_z", "dvel_y", "dvel_z"):
        imu[name] = -imu[name]
    datafiles.write_table(folder / "imu.csv", imu,
                   {"time": "%.6f"} | {k: "%.12e" for k in imu if k != "time"})


def run(capsys, folder, *extra, config="config.toml"):
    code = cli.main(["run", str(folder / "imu.csv"), str(folder / "gnss.csv"), "-c",
                     str(folder / config), "-o", str(folder / "solution.csv"), *extra])
    return code, capsys.readouterr().err.strip()


def test_imu_in_forward_left_up_axes_is_named(drive, tmp_path, capsys):
    folder = copy(drive, tmp_path / "flu")
    in_flu_axes(folder)
    code, err = run(capsys, folder, "-q")
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert str(folder / "imu.csv") in err and "not identified" not in err, err
    assert "forward-left-up" in err and "y and z negated" in err, err
    assert "set [imu] mounting = [180, 0, 0]" in err, err
    assert not (folder / "solution.csv").exists() and not (folder / "solution.gnss.csv").exists()
    text = (folder / "config.toml").read_text().replace("[imu]\n", "[imu]\nmounting = [180, 0, 0]\n")
    (folder / "fixed.toml").write_text(text)
    code, err = run(capsys, folder, "-q", config="fixed.toml")
    assert code == 0, err                                  # the advice works


def test_imu_axes_with_a_mounting_already_set_are_named_in_its_terms(drive):
    """Forward-left-up data behind a configured mounting yaw of 90 deg (the IMU turned as
    well): the advice is the one mounting that undoes both."""
    from ins_gnss import frames
    true = datafiles.read_imu(drive / "imu.csv")
    C = np.diag([1.0, -1.0, -1.0])                                   # FRD -> FLU
    R = frames.euler_to_dcm(0.0, 0.0, np.pi / 2)                    # the configured mounting
    to_imu = (R.T @ C).T                   # x_imu = R^T C x_b: R x_imu is FLU, not FRD
    imu = datafiles.ImuData(true.path, true.time, true.dtheta_b @ to_imu, true.dv_b @ to_imu, true.form)
    config = load_config(drive / "config.toml").with_values({"imu": {"mounting": [0, 0, 90]}})
    findings = pl.check_inputs(config, imu, datafiles.read_gnss(drive / "gnss.csv"), R)
    roll, pitch, yaw = np.round(np.degrees(frames.dcm_to_euler(C @ R))).astype(int)
    assert (roll, pitch, yaw) == (180, 0, -90)
    assert any(f"set [imu] mounting = [{roll}, {pitch}, {yaw}]" in f.cause for f in findings), \
        findings


def test_yaw_180_degrees_off_is_named(drive, tmp_path, capsys):
    """The filter turns a 180 deg yaw around within the first turns (the run passes), but the
    solution before that is wrong: a note names the key and the yaw the GNSS course gives."""
    folder = copy(drive, tmp_path / "yaw")
    right = with_yaw_turned(folder, 180.0)
    code, err = run(capsys, folder)
    assert code == 0, err
    notes = [line for line in err.splitlines() if line.startswith("ins-gnss: note: ")]
    assert len(notes) == 1, err
    assert "[initial] attitude yaw looks 180 deg off" in notes[0], notes
    said = float(re.search(r"the GNSS course says about (\d+) deg", notes[0]).group(1))
    assert abs((said - right + 180.0) % 360.0 - 180.0) < 10.0, notes


def test_yaw_180_degrees_off_names_the_cause_of_a_failed_run(drive, tmp_path):
    """When the innovations do fail a run, the cause named is the yaw, not 'not identified'."""
    folder = copy(drive, tmp_path / "yaw_failed")
    with_yaw_turned(folder, 180.0)
    config = load_config(folder / "config.toml")
    imu, gnss = datafiles.read_imu(folder / "imu.csv"), datafiles.read_gnss(folder / "gnss.csv")
    findings = pl.check_inputs(config, imu, gnss)
    assert not any(f.decisive for f in findings)           # a reversing start stays possible
    failed = [type("R", (), {"time": float(t), "nis": 500.0, "dof": 6, "accepted": False})()
              for t in gnss.time]
    found = pl.check_innovations(failed, findings, gnss.path, imu.path)
    assert "[initial] attitude yaw looks 180 deg off" in found.cause, found.message()


@pytest.mark.parametrize("turn", [0.0, 90.0])
def test_right_axes_and_yaw_give_no_axes_or_reversal_finding(drive, tmp_path, turn):
    folder = copy(drive, tmp_path / f"clean{turn:g}")
    with_yaw_turned(folder, turn)
    config = load_config(folder / "config.toml")
    imu, gnss = datafiles.read_imu(folder / "imu.csv"), datafiles.read_gnss(folder / "gnss.csv")
    for f in pl.check_inputs(config, imu, gnss):
        assert "180 deg off" not in f.cause and "mounting" not in f.cause, f.message()


@pytest.mark.parametrize("name", ["psins_fog_mems", "rtklibexplorer_drive", "comma2k19_example1"])
def test_real_logs_give_no_axes_or_reversal_finding(name):
    folder = pl.__file__.rsplit("/ins_gnss/", 1)[0] + f"/data/real/{name}"
    config = load_config(f"{folder}/config.toml")
    imu, gnss = datafiles.read_imu(f"{folder}/imu.csv"), datafiles.read_gnss(f"{folder}/gnss.csv")
    head, _ = datafiles.open_imu(f"{folder}/imu.csv").head(pipeline.PLAUSIBILITY_SAMPLES)
    for f in pl.check_inputs(config, head, gnss):
        assert "180 deg off" not in f.cause and "mounting" not in f.cause, f.message()
    assert len(imu)


def test_a_failed_run_without_evidence_says_not_identified_and_names_both_files():
    failed = [type("R", (), {"time": float(t), "nis": 500.0, "dof": 6, "accepted": False})()
              for t in range(20)]
    found = pl.check_innovations(failed, [], "g.csv", "i.csv", "s.gnss.csv")
    assert found.path == "g.csv, i.csv" and "not identified" in found.cause
    assert "s.gnss.csv" in found.cause


@pytest.mark.parametrize("axes, cause", [
    (np.diag([-1.0, 1.0, -1.0]), "IMU axes look backward-right-up: x and z negated; set [imu] "
                                 "mounting = [180, 0, 180]"),
    (np.diag([1.0, 1.0, -1.0]), "the IMU z axis alone looks negated"),
    (np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]),
     "does not show which way its x axis points")])
def test_other_axes_with_z_up_are_told_apart(drive, axes, cause):
    """z up with x backward (a proper rotation: mounting pitch 180 = roll 180 and yaw 180),
    z alone negated (left-handed: no mounting undoes it), x and y exchanged (the motion cannot
    tell x): the drive's along-track accelerations and turns tell them apart."""
    true = datafiles.read_imu(drive / "imu.csv")
    imu = datafiles.ImuData(true.path, true.time, true.dtheta_b @ axes.T, true.dv_b @ axes.T, true.form)
    config = load_config(drive / "config.toml")
    findings = pl.check_inputs(config, imu, datafiles.read_gnss(drive / "gnss.csv"))
    assert any(cause in f.cause for f in findings), findings
