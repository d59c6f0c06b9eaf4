"""Plausible mistakes: files that stay in range but contradict each other end with
exit 2, one stderr line naming the wrong file and the likely cause, no output and untouched
inputs; --force keeps the solution. The shipped real logs and clean simulations must pass,
with the margins stated here; `-o` naming an input is refused."""
import hashlib
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from ins_gnss import cli, datafiles, pipeline
from ins_gnss import plausibility as pl
from ins_gnss import simulate as sim
from ins_gnss.config import load_config

DATA = Path(__file__).resolve().parents[2] / "data" / "real"
REAL = ("psins_fog_mems", "rtklibexplorer_drive", "comma2k19_example1")


# ----------------------------------------------------------------------------- mistakes

def gyro_in_degrees(imu, gnss):
    return {k: np.degrees(v) if k.startswith(("dtheta_", "gyro_")) else v
            for k, v in imu.items()}, gnss


def gnss_in_radians(imu, gnss):
    return imu, dict(gnss, lat=np.radians(gnss["lat"]), lon=np.radians(gnss["lon"]))


def lat_lon_swapped(imu, gnss):
    """lat and lon exchanged; a log whose longitude is over 90 deg is first moved 100 deg
    west or east (an exact symmetry of the Earth model), so that both stay valid."""
    lon = gnss["lon"]
    if abs(lon[0]) > 90.0:
        lon = lon - 100.0 * np.sign(lon[0])
    return imu, dict(gnss, lat=lon, lon=gnss["lat"])


MISTAKES = {"gyro_deg": (gyro_in_degrees, "imu.csv", "degrees"),
            "gnss_rad": (gnss_in_radians, "gnss.csv", "radians"),
            "swapped": (lat_lon_swapped, "gnss.csv", "lat and lon swapped")}


def write_case(source: Path, folder: Path, mistake=None) -> Path:
    """Copy a log (imu.csv, gnss.csv, config.toml) into folder with `mistake` applied."""
    folder.mkdir(parents=True, exist_ok=True)
    imu, gnss = datafiles.read_table(source / "imu.csv"), datafiles.read_table(source / "gnss.csv")
    if mistake is not None:
        imu, gnss = mistake(imu, gnss)
    datafiles.write_table(folder / "imu.csv", imu, {"time": "%.6f"} | {k: "%.12e" for k in imu
                                                                 if k != "time"})
    datafiles.write_table(folder / "gnss.csv", gnss, {"time": "%.6f", "lat": "%.12f", "lon": "%.12f"})
    shutil.copy(source / "config.toml", folder / "config.toml")
    return folder


def digest(folder: Path):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def run_cli(capsys, folder: Path, *extra, output="solution.csv"):
    code = cli.main(["run", str(folder / "imu.csv"), str(folder / "gnss.csv"), "-c",
                     str(folder / "config.toml"), "-o", str(folder / output), "-q", *extra])
    return code, capsys.readouterr().err.strip()


def assert_refused(capsys, folder: Path, blamed: str, cause: str):
    before = digest(folder)
    code, err = run_cli(capsys, folder)
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith("ins-gnss: error: ") and "likely cause" in err, err
    assert str(folder / blamed) in err, err
    assert cause in err, err
    assert digest(folder) == before                  # no solution, no side file, inputs intact
    return err


# ----------------------------------------------------------------------------- fixtures

@pytest.fixture(scope="module")
def sim_logs(tmp_path_factory):
    """A 240 s MEMS car at (48.1, 11.5) (both valid as either coordinate), with GNSS velocity
    columns (increments) and without them (rates)."""
    root = tmp_path_factory.mktemp("plausibility_sim")
    out = {}
    for name, velocity, form in (("with_velocity", True, "increments"),
                                 ("positions_only", False, "rates")):
        result = sim.simulate("car", duration=240.0, imu_rate=100.0, seed=15,
                              origin=(48.1, 11.5, 500.0), gnss_velocity=velocity)
        sim.write_scenario(result, root / name, imu_form=form, include_origin=False)
        out[name] = root / name
    return out


# ----------------------------------------------------------------------------- hidden cases

@pytest.mark.parametrize("log, mistake", [("psins_fog_mems", m) for m in MISTAKES]
                         + [("comma2k19_example1", "gyro_deg"),
                            ("comma2k19_example1", "gnss_rad"),
                            ("comma2k19_example1", "swapped")])
def test_real_log_with_a_mistake_is_refused(capsys, tmp_path, log, mistake):
    change, blamed, cause = MISTAKES[mistake]
    folder = write_case(DATA / log, tmp_path / mistake, change)
    assert_refused(capsys, folder, blamed, cause)


@pytest.mark.parametrize("log", ["with_velocity", "positions_only"])
@pytest.mark.parametrize("mistake", list(MISTAKES))
def test_simulated_log_with_a_mistake_is_refused(capsys, tmp_path, sim_logs, log, mistake):
    change, blamed, cause = MISTAKES[mistake]
    folder = write_case(sim_logs[log], tmp_path / mistake, change)
    assert_refused(capsys, folder, blamed, cause)


def test_force_keeps_the_solution_and_still_warns(capsys, tmp_path):
    folder = write_case(DATA / "psins_fog_mems", tmp_path / "deg", gyro_in_degrees)
    code, err = run_cli(capsys, folder, "--force")
    assert code == 0, err
    warnings = [line for line in err.splitlines() if line.startswith("ins-gnss: warning: ")]
    assert len(warnings) == 2, err                   # before the run, and on its innovations
    assert all("imu.csv" in w and "degrees" in w for w in warnings), err
    assert "fixes and IMU disagree" in warnings[1]
    assert (folder / "solution.csv").exists() and (folder / "solution.gnss.csv").exists()


def test_disagreement_with_the_z_axis_up_but_x_unknown(capsys, tmp_path):
    """IMU x/y exchanged (z negated, still right-handed): the innovations fail the run
    (measured: 79 % rejected, median NIS/dof 1.4e2) and layer 1 sees gravity on +z against the
    [initial] roll/pitch; the steady 14 m/s drive without turns cannot show where x points, so
    the cause is hedged (forward-left-up is the usual reason), not a firm mounting. (Before
    plausibility.imu_axes: 'not identified'; that fallback: tests/integration/test_diagnosis.py.)"""
    def imu_axes_exchanged(imu, gnss):
        out = dict(imu, dtheta_x=imu["dtheta_y"], dtheta_y=imu["dtheta_x"],
                   dvel_x=imu["dvel_y"], dvel_y=imu["dvel_x"])
        return dict(out, dtheta_z=-imu["dtheta_z"], dvel_z=-imu["dvel_z"]), gnss
    folder = write_case(DATA / "psins_fog_mems", tmp_path / "xy", imu_axes_exchanged)
    err = assert_refused(capsys, folder, "imu.csv", "fixes and IMU disagree")
    assert "the IMU z axis points up" in err and "does not show which way its x axis" in err


def test_accelerometers_in_feet(capsys, tmp_path):
    def feet(imu, gnss):
        return {k: v / 0.3048 if k.startswith("dvel_") else v for k, v in imu.items()}, gnss
    folder = write_case(DATA / "psins_fog_mems", tmp_path / "ft", feet)
    assert_refused(capsys, folder, "imu.csv", "in feet")


# ----------------------------------------------------------------------------- real logs pass

@pytest.mark.slow
@pytest.mark.parametrize("log", REAL)
def test_real_logs_pass_with_margin(log):
    """Layer 1 finds nothing decisive on the shipped logs, with the margins measured here;
    layer 2: psins 0 % rejected / median NIS/dof 0.84, comma2k19 0 % / 0.005, rtklib (its
    filter is known optimistic) 4.8 % / 10 -- each at least 5x inside MAX_REJECTED (0.5) and
    MAX_MEDIAN_NIS_PER_DOF (100) (rtklib 10x)."""
    folder = DATA / log
    config = load_config(folder / "config.toml")
    imu, gnss = datafiles.read_imu(folder / "imu.csv"), datafiles.read_gnss(folder / "gnss.csv")
    findings = pl.check_inputs(config, imu, gnss)
    assert not [f for f in findings if f.decisive], findings
    b = pl._blocks(imu)
    velocity = pl.velocity_misfits(gnss)
    if velocity is not None:                       # measured 0.010 (psins), 0.009 (rtklib)
        assert velocity[0]["as given"] < pl.DISAGREE / 20
    rotation = pl.rotation_misfits(b, gnss)
    if rotation is not None:                       # psins: 0.49 as given, 1.12 as degrees
        assert rotation[0] < rotation[1] < pl.ROTATION_MISFIT * rotation[0]
    turns = pl.turn_evidence(b, gnss, gnss.lat, gnss.lon)
    if turns.heading_ratio is not None:            # rtklib: 1.001 over 532 turns
        assert abs(turns.heading_ratio - 1.0) < 0.1
    if turns.speed_ratio is not None:              # rtklib: 1.02 over 784 blocks
        assert abs(turns.speed_ratio - 1.0) < 0.1
    offset = pl.heading_offset(config.initial.attitude[2], b, gnss, gnss.lat, gnss.lon)
    assert abs(offset) < pl.HEADING_OFF / 3       # psins -3.4, rtklib 13.8, comma 2.2 deg
    summary = pipeline.navigate(config, imu, gnss)
    stats = pl.summarize(pipeline.update_records(summary.navigator))
    assert stats.rejected_fraction < pl.MAX_REJECTED / 5, stats
    assert stats.median_nis_per_dof < pl.MAX_MEDIAN_NIS_PER_DOF / 5, stats
    assert pl.check_innovations(pipeline.update_records(summary.navigator), findings,
                                gnss.path, imu.path) is None


@pytest.mark.parametrize("log", ["with_velocity", "positions_only"])
def test_clean_simulations_pass(capsys, tmp_path, sim_logs, log):
    folder = write_case(sim_logs[log], tmp_path / "clean")
    code, err = run_cli(capsys, folder)
    assert code == 0 and err == "", err


def test_aircraft_coordinated_turns_are_not_mistaken_for_degrees():
    """In a coordinated turn the gravity tilt and the centripetal force cancel in f: the
    windows where the GNSS shows acceleration are left out of the rotation test."""
    r = sim.simulate("aircraft", duration=300.0, imu_rate=100.0, seed=5)
    imu, gnss = r.imu, r.gnss
    config = load_config()                      # no [initial] attitude
    assert not [f for f in pl.check_inputs(config, imu, gnss) if f.decisive]
    assert pl.gyro_vs_accelerometers(imu, gnss) is None


# ----------------------------------------------------------------------------- layer 2 alone

def records(n, nis_per_dof, dof=6, rejected=0.0):
    k = int(round(rejected * n))
    return [SimpleNamespace(time=float(i), nis=nis_per_dof * dof, dof=dof, accepted=i >= k)
            for i in range(n)]


def test_innovation_thresholds():
    assert pl.check_innovations(records(100, 10.0, rejected=0.05), [], "g", "i") is None
    assert pl.check_innovations(records(100, 99.0, dof=3), [], "g", "i") is None
    bad = pl.check_innovations(records(100, 150.0), [], "g.csv", "i.csv")
    assert bad is not None and "median NIS 1.5e+02 x its dof (6 dof)" in bad.problem
    assert bad.path == "g.csv, i.csv"
    bad = pl.check_innovations(records(100, 1.0, rejected=0.6), [], "g", "i")
    assert bad is not None and "60 % of 100 fixes rejected" in bad.problem
    assert pl.check_innovations(records(5, 1e6), [], "g", "i") is None     # too few fixes
    mixed = records(50, 1e3, dof=3) + records(50, 1e3, dof=6)
    assert "(3/6 dof)" in pl.check_innovations(mixed, [], "g", "i").problem


def test_innovation_failure_names_the_cause_from_layer_one():
    hint = pl.Finding("gnss.csv", "the turns are reversed", "a mirrored track", decisive=False)
    bad = pl.check_innovations(records(100, 1e4), [hint], "gnss.csv", "imu.csv")
    assert bad.path == "gnss.csv" and bad.cause == "a mirrored track"
    assert bad.problem.startswith("fixes and IMU disagree") and "reversed" in bad.problem


# ----------------------------------------------------------------------------- -o and inputs

@pytest.mark.parametrize("target, what", [("imu.csv", "IMU"), ("gnss.csv", "GNSS"),
                                          ("config.toml", "config")])
def test_output_naming_an_input_is_refused(capsys, tmp_path, target, what):
    folder = write_case(DATA / "psins_fog_mems", tmp_path / "o")
    before = digest(folder)
    code, err = run_cli(capsys, folder, output=target)
    assert code == 2 and len(err.splitlines()) == 1, err
    assert f"would overwrite the {what} input" in err and target in err, err
    assert digest(folder) == before


def test_side_file_or_link_naming_an_input_is_refused(capsys, tmp_path):
    folder = write_case(DATA / "psins_fog_mems", tmp_path / "o")
    (folder / "gnss.csv").rename(folder / "sol.gnss.csv")
    (folder / "link.csv").symlink_to(folder / "imu.csv")
    before = digest(folder)
    for output, text in (("sol.csv", "GNSS quality file"), ("link.csv", "IMU input")):
        code = cli.main(["run", str(folder / "imu.csv"), str(folder / "sol.gnss.csv"), "-c",
                         str(folder / "config.toml"), "-o", str(folder / output), "-q"])
        err = capsys.readouterr().err.strip()
        assert code == 2 and text in err and len(err.splitlines()) == 1, err
    assert digest(folder) == before


def test_same_file_by_another_spelling(tmp_path):
    (tmp_path / "a.csv").write_text("x")
    assert pipeline._same_file(tmp_path / "a.csv", tmp_path / "." / "b" / ".." / "a.csv")
    assert not pipeline._same_file(tmp_path / "a.csv", tmp_path / "c.csv")


def _rtk_car(latency, seed=7):
    """A 5 Hz RTK-grade car (2 cm, 0.02 m/s) whose velocities are those of `latency` s before
    their time stamps (the truth's, plus the file's own noise)."""
    from support.scenarios import as_inputs
    result = sim.simulate(profile="car", duration=120.0, imu_rate=100.0, gnss_rate=5.0,
                               imu_errors="mems", gnss_sigma_h=0.02, gnss_sigma_v=0.02,
                               gnss_sigma_vel=0.02, seed=seed)
    imu, gnss, config = as_inputs(result)
    truth = result.truth
    shift = [np.interp(gnss.time - latency, truth.time, truth.states.v_eb_n[:, j])
             - np.interp(gnss.time, truth.time, truth.states.v_eb_n[:, j]) for j in range(3)]
    lagged = type(gnss)("gnss.csv", gnss.time, gnss.lat, gnss.lon, gnss.height, gnss.sigma_ned,
                        gnss.vel_ned + np.column_stack(shift), gnss.sigma_vel)
    return imu, lagged, config


def test_velocity_latency_is_measured_from_the_fixes():
    """pl.velocity_latency finds a 0.2 s lag of RTK-grade velocities (measured 0.197 +- 0.004 s:
    within 4 standard errors plus 0.01 s for the attenuation the noise of the finite-difference
    acceleration gives the fit) and none in timely ones (|estimate| < 0.01 s); latency_note asks for it only when the config's
    velocity_latency is off by more than the margin, and not for 0.5 m fixes, whose estimate
    is not resolved."""
    _, lagged, config = _rtk_car(0.2)
    found = pl.velocity_latency(lagged)
    assert abs(found.latency - 0.2) < 4.0 * found.standard_error + 0.01, found
    assert found.standard_error < 0.005, found
    note = pl.latency_note(config, lagged)
    assert note is not None and "velocity_latency" in note and "gnss.csv" in note
    assert pl.latency_note(config.with_values({"gnss": {"velocity_latency": found.latency}}),
                           lagged) is None
    assert pl.latency_note(config.with_values({"gnss": {"use_velocity": False}}),
                           lagged) is None
    _, timely, config = _rtk_car(0.0)
    found = pl.velocity_latency(timely)
    assert abs(found.latency) < 0.01, found
    assert pl.latency_note(config, timely) is None
    coarse = type(lagged)("gnss.csv", lagged.time,
                          lagged.lat + np.random.default_rng(1).normal(0, 0.5 / 111e3, len(lagged)),
                          lagged.lon, lagged.height, lagged.sigma_ned, lagged.vel_ned,
                          lagged.sigma_vel)
    assert pl.velocity_latency(coarse).standard_error > 0.01
    assert pl.latency_note(config, coarse) is None


@pytest.mark.slow
def test_run_notes_a_velocity_latency_the_config_misses(tmp_path):
    """rtklibexplorer_drive: with its config (velocity_latency = 0.126 s) no note; with the key
    at 0, `ins-gnss run` prints one line naming the file and the 0.126 s to set."""
    import io as text_io
    real = DATA / "rtklibexplorer_drive"
    text = (real / "config.toml").read_text()
    assert "velocity_latency = 0.126" in text
    zero = tmp_path / "config.toml"
    zero.write_text(text.replace("velocity_latency = 0.126", "velocity_latency = 0.0"))
    gnss = datafiles.read_gnss(real / "gnss.csv")
    assert pl.latency_note(load_config(real / "config.toml"), gnss) is None
    assert pl.latency_note(load_config(zero), gnss) is not None
    log = text_io.StringIO()
    pipeline.run_files(real / "imu.csv", real / "gnss.csv", zero, tmp_path / "s.csv", log=log)
    notes = [line for line in log.getvalue().splitlines() if line.startswith("ins-gnss: note")]
    assert len(notes) == 1, log.getvalue()
    assert "gnss.csv" in notes[0] and "velocity_latency = 0.126" in notes[0]
