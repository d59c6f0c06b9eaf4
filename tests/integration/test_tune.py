"""`ins-gnss tune`: on a simulated MEMS car whose [imu] figures are all 10x
optimistic (mistune.spoil "imu_x0.1"), the fit of the fixes' own innovations moves the figures
the log shows back toward the simulator's, and a run of the tuned config is as accurate as one
with the true figures and consistent (>= 90 % of position and velocity epochs inside 3 sigma).
Also: the likelihood's terms, the config written back, [gnss] sigma_scale, and bad input."""
from __future__ import annotations

import contextlib
import io as _io
import math
import os
import sys

import numpy as np
import pytest

from ins_gnss import cli, evaluate, datafiles, mistune, pipeline, simulate, toml_edit, tune
from ins_gnss.config import load_config, parse_config

if sys.version_info >= (3, 11):
    import tomllib
else:                                            # pragma: no cover - Python 3.10
    import tomli as tomllib

TRUE_IMU = {"gyro_arw": 0.3, "accel_vrw": 0.1, "gyro_bias_std": 10.0, "accel_bias_std": 3.0}
SIGMA_LEVELS = ("pos_n", "pos_e", "pos_d", "vel_n", "vel_e", "vel_d")


def _main(argv):
    """cli.main with stdout and stderr captured: (status, stdout, stderr)."""
    out, err = _io.StringIO(), _io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def spoiled(tmp_path_factory):
    """A 180 s MEMS car (100 Hz IMU, 1 Hz fixes with sigma columns, seed 31): its files, the
    simulator's true config (config_true.toml) and the config with every [imu] figure x0.1."""
    folder = tmp_path_factory.mktemp("tune")
    result = simulate.simulate(profile="car", duration=180.0, imu_rate=100.0, gnss_rate=1.0,
                               imu_errors=simulate.ImuErrorModel.preset("mems"), seed=31)
    paths = simulate.write_scenario(result, folder)
    paths["config_true"] = folder / "config_true.toml"
    paths["config_true"].write_text(paths["config"].read_text())
    mistune.spoil(paths, "imu_x0.1", datafiles.read_table(paths["truth"]))
    return paths


def _scores(paths, config, name):
    """evaluate's figures of `ins-gnss run` with `config` against the truth."""
    solution = paths["imu"].parent / f"{name}.csv"
    code, _, err = _main(["run", paths["imu"], paths["gnss"], "-c", config, "-o", solution, "-q"])
    assert code == 0, err
    return evaluate.evaluate_files(solution, paths["truth"])


@pytest.mark.slow        # ~25 s of CPU: ~180 runs of the filter on a 180 s log, and 2 runs
def test_tune_finds_the_figures_the_log_shows_and_the_run_matches_the_true_figures(spoiled):
    """Measured (180 s, seed 31): gyro_arw 0.03 -> 0.346, accel_bias_std 0.3 -> 3.46,
    gyro_bias_std 1 -> 5.65, accel_vrw and the instabilities kept (the log cannot tell them);
    horizontal RMS 0.558 m against the true figures' 0.557 (0.671 with the x0.1 figures), every
    position and velocity axis >= 98.9 % inside 3 sigma."""
    tuned = spoiled["config"].parent / "tuned.toml"
    code, out, err = _main(["tune", spoiled["imu"], spoiled["gnss"], "-c", spoiled["config"],
                            "-o", tuned, "-q"])
    assert code == 0, err
    assert "[imu] gyro_arw" in out and str(tuned) in out
    document = tomllib.loads(tuned.read_text())
    imu = document["imu"]
    # the figures the innovations show come back from x0.1 to within x/1.6 of the truth
    for key in ("gyro_arw", "accel_bias_std"):
        assert TRUE_IMU[key] / 1.6 < imu[key] < TRUE_IMU[key] * 1.6, (key, imu[key])
    assert imu["gyro_bias_std"] > 3 * TRUE_IMU["gyro_bias_std"] * 0.1      # moved up, toward 10
    assert imu["accel_vrw"] >= TRUE_IMU["accel_vrw"] * 0.1                 # never further off
    # the receiver's sigmas were right: the scale stays near 1; the fixes are white
    assert 0.85 < document["gnss"]["sigma_scale"] < 1.15
    assert document["gnss"]["correlated_fraction"] <= 0.1
    assert abs(imu["time_offset"]) <= 0.01
    # every other key kept, each fitted key commented with its old value and its gain
    true_doc = tomllib.loads(spoiled["config_true"].read_text())
    for section in ("initial",):
        assert document[section] == true_doc[section]
    assert document["gnss"]["lever_arm"] == true_doc["gnss"]["lever_arm"]
    line = next(t for t in tuned.read_text().splitlines() if t.startswith("gyro_arw"))
    assert "ins-gnss tune: 0.03 ->" in line and "log L +" in line
    # the run of the tuned config: within 1.1x of the true figures' horizontal RMS, consistent
    truth_run = _scores(spoiled, spoiled["config_true"], "true")
    tuned_run = _scores(spoiled, tuned, "tuned")
    assert tuned_run["horizontal_rms"] <= 1.1 * truth_run["horizontal_rms"], (
        tuned_run["horizontal_rms"], truth_run["horizontal_rms"])
    for state in SIGMA_LEVELS:
        assert tuned_run[f"within_3sigma_{state}"] >= 0.9, state


def test_the_likelihood_terms_are_the_gaussian_log_density_of_the_gnss_rows():
    """A stacked position + velocity + other-aid update: the joint term is log N(dz; 0, S) of
    the GNSS rows' block of S = H P H^T + R; the other aid's row is left out."""
    from scipy.stats import multivariate_normal

    rng = np.random.default_rng(5)
    n = 15
    A = rng.normal(size=(n, n))
    P = A @ A.T + n * np.eye(n)
    H = np.zeros((7, n))
    H[:3, 6:9] = np.eye(3)
    H[:3, 0:3] = rng.normal(size=(3, 3))
    H[3:6, 3:6] = np.eye(3)
    H[6, 3:6] = [0.6, 0.8, 0.0]             # an NHC-like row: not a unit row
    R = np.diag([0.1, 0.2, 0.3, 0.01, 0.02, 0.03, 0.04])
    dz = rng.normal(size=7)
    hook = tune.InnovationTerms()
    hook({"type": "rows"})
    hook({"type": "update", "time": 12.0, "H": H, "P_prior": P, "R": R, "dz": dz})
    S = (H @ P @ H.T + R)[:6, :6]
    (t, term, rows), = hook.joint
    assert t == 12.0 and rows == 6
    assert term == pytest.approx(multivariate_normal(np.zeros(6), S).logpdf(dz[:6]), rel=1e-10)
    assert [len(hook.terms[k]) for k in ("position", "velocity")] == [1, 1]


def test_sigma_scale_multiplies_every_fix_sigma(tmp_path):
    """[gnss] sigma_scale = k gives the run of the file with its sigma columns times k."""
    result = simulate.simulate(profile="car", duration=60.0, imu_rate=100.0, gnss_rate=1.0,
                               imu_errors="mems", seed=3)
    paths = simulate.write_scenario(result, tmp_path)
    imu, gnss = datafiles.read_imu(paths["imu"]), datafiles.read_gnss(paths["gnss"])
    document = tomllib.loads(paths["config"].read_text())
    scaled = datafiles.GnssData(gnss.path, gnss.time, gnss.lat, gnss.lon, gnss.height,
                         gnss.sigma_ned * 2.5, gnss.vel_ned, gnss.sigma_vel * 2.5, gnss.rows)

    def latitudes(config, fixes):
        rows = []
        pipeline.navigate(config, imu, fixes, sink=lambda block: rows.append(block["lat"]))
        return np.concatenate(rows)

    with_key = dict(document, gnss=dict(document["gnss"], sigma_scale=2.5))
    assert np.array_equal(latitudes(parse_config(with_key), gnss),
                          latitudes(parse_config(document), scaled))
    assert load_config(None).gnss.sigma_scale == 1.0


def test_the_config_is_written_back_with_its_layout_and_comments():
    text = ("# mine\n[imu]\ngyro_arw = 0.03   # datasheet\nlever = [1,\n  2, 3]\n\n"
            "[gnss]\nlever_arm = [0.5, 0.2, -1.0]\nsigma_scale = 1.0\n")
    changes = {("imu", "gyro_arw"): (0.31, "tuned"), ("imu", "time_offset"): (-0.04, "new"),
               ("gnss", "sigma_scale"): (1.0, "kept"), ("filter", "position_std"): (1.5, "x")}
    new, kept = toml_edit.written(text, changes, "header")
    assert kept
    assert new.splitlines()[:3] == ["# header", "# mine", "[imu]"]
    assert "gyro_arw = 0.31  # tuned (datasheet)" in new
    assert "sigma_scale = 1.0  # kept" in new                   # a kept value keeps its text
    assert new.index("time_offset = -0.04") > new.index("2, 3]")  # after the section's keys
    assert tomllib.loads(new) == toml_edit.changed_document(tomllib.loads(text), changes)
    # a layout the editor does not follow (a dotted key): the document is written out whole
    new, kept = toml_edit.written("imu.gyro_arw = 0.3\n", {("imu", "gyro_arw"): (0.5, "c")})
    assert not kept and tomllib.loads(new) == {"imu": {"gyro_arw": 0.5}}


@pytest.fixture(scope="module")
def short_log(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tune_bad")
    result = simulate.simulate(profile="car", duration=30.0, imu_rate=100.0, gnss_rate=1.0,
                               imu_errors="mems", seed=1)
    return simulate.write_scenario(result, folder)


@pytest.mark.parametrize("case", ["folder", "the config", "missing folder", "unknown key",
                                  "bad config", "passes"])
def test_bad_input_exits_2_with_one_line_before_any_work(short_log, case, tmp_path):
    imu, gnss, config = short_log["imu"], short_log["gnss"], short_log["config"]
    out = tmp_path / "tuned.toml"
    extra = []
    if case == "folder":
        out = tmp_path
    elif case == "the config":
        out = config
    elif case == "missing folder":
        out = tmp_path / "nowhere" / "tuned.toml"
    elif case == "unknown key":
        extra = ["--keys", "gyro_arw,bias_corr_time"]
    elif case == "bad config":
        config = tmp_path / "bad.toml"
        config.write_text("[imu]\ngyro_arww = 0.3\n")
    elif case == "passes":
        extra = ["--passes", "0"]
    before = config.read_text()
    code, stdout, err = _main(["tune", imu, gnss, "-c", config, "-o", out, "-q"] + extra)
    assert code == 2 and stdout == ""
    assert len(err.strip().splitlines()) == 1 and err.startswith("ins-gnss: error: ")
    named = {"folder": str(tmp_path), "the config": "overwrite", "missing folder": "nowhere",
             "unknown key": "bias_corr_time", "bad config": "gyro_arww", "passes": "--passes"}
    assert named[case] in err
    assert config.read_text() == before
    assert not (tmp_path / "tuned.toml").exists()
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


def test_keys_are_named_in_any_form_and_fitted_in_order():
    assert tune.parse_keys(["imu.accel_vrw", "[gnss] sigma_scale"]) == ["sigma_scale", "accel_vrw"]
    assert tune.parse_keys(None) == list(tune.DEFAULT_KEYS)
    with pytest.raises(Exception, match="gnss.gyro_arw"):
        tune.parse_keys(["gnss.gyro_arw"])
    assert math.isclose(tune.rounded(tune.FIGURES["gyro_arw"], 0.31234), 0.312)
    assert tune.rounded(tune.FIGURES["time_offset"], -0.04049) == -0.04
