"""evaluate: hand-made error cases with known answers, and an independent position computation."""
import argparse
import json
import math

import numpy as np
import pymap3d
import pytest

from ins_gnss import evaluate as ev
from ins_gnss import datafiles
from ins_gnss.errors import InputError

from support.scenarios import offset, straight_track, with_sigma

RTK_REFERENCE = "/work/shared/data/real/rtklibexplorer_drive/reference.csv"


def ecef(lat_deg, lon_deg, h):
    """WGS-84 geodetic -> ECEF, written out here independently of pymap3d."""
    a, f = 6378137.0, 1.0 / 298.257223563
    e2 = f * (2.0 - f)
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    N = a / np.sqrt(1.0 - e2 * np.sin(lat) ** 2)
    return np.stack([(N + h) * np.cos(lat) * np.cos(lon), (N + h) * np.cos(lat) * np.sin(lon),
                     (N * (1.0 - e2) + h) * np.sin(lat)], -1)


def test_constant_one_metre_north_offset():
    truth = straight_track()
    f = ev.evaluate(offset(truth, dn=1.0), truth)
    assert f["epochs_scored"] == truth["time"].size == f["epochs_solution"]
    for key in ("pos_n_mean", "pos_n_rms", "pos_n_p95", "pos_n_max", "horizontal_rms",
                "horizontal_max", "pos_3d_rms", "pos_3d_p95", "pos_3d_max"):
        assert f[key] == pytest.approx(1.0, abs=1e-6), key
    assert f["pos_e_rms"] < 1e-6 and f["pos_d_rms"] < 1e-6
    assert f["vel_3d_max"] == 0.0 and f["yaw_max"] == 0.0 and f["att_angle_max"] < 1e-6


def test_sign_is_solution_minus_truth():
    truth = straight_track()
    f = ev.evaluate(offset(truth, dn=-2.0, de=3.0, dd=-4.0), truth)
    assert f["pos_n_mean"] == pytest.approx(-2.0, abs=1e-6)
    assert f["pos_e_mean"] == pytest.approx(3.0, abs=1e-6)
    assert f["pos_d_mean"] == pytest.approx(-4.0, abs=1e-6)
    assert f["pos_3d_rms"] == pytest.approx(math.sqrt(29.0), abs=1e-6)


def test_position_error_agrees_with_independent_ecef_computation():
    rng = np.random.default_rng(1)
    truth = straight_track(duration=20.0)
    sol = {k: v.copy() for k, v in truth.items()}
    n = truth["time"].size
    sol["lat"] = truth["lat"] + rng.normal(0.0, 2e-4, n)       # ~ 20 m
    sol["lon"] = truth["lon"] + rng.normal(0.0, 2e-4, n)
    sol["height"] = truth["height"] + rng.normal(0.0, 30.0, n)
    al = ev.align(sol, truth)
    d = ecef(sol["lat"], sol["lon"], sol["height"]) - ecef(truth["lat"], truth["lon"],
                                                           truth["height"])
    lat, lon = np.radians(truth["lat"]), np.radians(truth["lon"])
    north = -np.sin(lat) * np.cos(lon) * d[:, 0] - np.sin(lat) * np.sin(lon) * d[:, 1] \
        + np.cos(lat) * d[:, 2]
    east = -np.sin(lon) * d[:, 0] + np.cos(lon) * d[:, 1]
    down = -np.cos(lat) * np.cos(lon) * d[:, 0] - np.cos(lat) * np.sin(lon) * d[:, 1] \
        - np.sin(lat) * d[:, 2]
    np.testing.assert_allclose(al.err["pos_n"], north, atol=1e-6)
    np.testing.assert_allclose(al.err["pos_e"], east, atol=1e-6)
    np.testing.assert_allclose(al.err["pos_d"], down, atol=1e-6)
    f = ev.evaluate(sol, truth)
    h = np.hypot(north, east)
    assert f["horizontal_rms"] == pytest.approx(np.sqrt(np.mean(h ** 2)), rel=1e-9)
    assert f["horizontal_p95"] == pytest.approx(np.sort(h)[int(0.95 * (n - 1))], rel=0.05)
    assert f["horizontal_max"] == pytest.approx(h.max(), rel=1e-9)
    assert f["pos_d_p95"] == pytest.approx(np.percentile(np.abs(down), 95), rel=1e-9)


def test_two_degree_yaw_offset():
    truth = straight_track(yaw_deg=120.0)
    sol = {k: v.copy() for k, v in truth.items()}
    sol["yaw"] = truth["yaw"] + 2.0
    f = ev.evaluate(sol, truth)
    assert f["yaw_mean"] == pytest.approx(2.0, abs=1e-9)
    assert f["yaw_rms"] == pytest.approx(2.0, abs=1e-9)
    assert f["yaw_max"] == pytest.approx(2.0, abs=1e-9)
    assert f["att_angle_rms"] == pytest.approx(2.0, abs=1e-7)
    assert f["roll_rms"] == 0.0 and f["pitch_rms"] == 0.0


@pytest.mark.parametrize("sol_yaw, truth_yaw, expected", [(1.0, 359.0, 2.0), (359.0, 1.0, -2.0),
                                                          (0.5, 359.5, 1.0), (180.0, 0.0, 180.0)])
def test_yaw_wraps_at_north(sol_yaw, truth_yaw, expected):
    truth = straight_track(yaw_deg=truth_yaw)
    sol = {k: v.copy() for k, v in truth.items()}
    sol["yaw"][:] = sol_yaw
    f = ev.evaluate(sol, truth)
    assert f["yaw_mean"] == pytest.approx(expected, abs=1e-9)
    assert f["yaw_rms"] == pytest.approx(abs(expected), abs=1e-9)
    assert f["att_angle_max"] == pytest.approx(abs(expected), abs=1e-6)


def test_attitude_angle_with_roll_and_pitch():
    """Rotation angle of a combined error, checked against Rodrigues on one epoch."""
    truth = straight_track(duration=1.0)
    truth["roll"][:] = 10.0
    truth["pitch"][:] = -5.0
    sol = {k: v.copy() for k, v in truth.items()}
    sol["roll"] += 1.0
    sol["pitch"] += 1.0
    from ins_gnss.frames import euler_to_dcm, rotation_vector
    C_s = euler_to_dcm(*np.radians([11.0, -4.0, 45.0]))
    C_t = euler_to_dcm(*np.radians([10.0, -5.0, 45.0]))
    expected = math.degrees(np.linalg.norm(rotation_vector(C_s @ C_t.T)))
    assert ev.evaluate(sol, truth)["att_angle_max"] == pytest.approx(expected, rel=1e-9)


def test_wrap_deg():
    np.testing.assert_allclose(ev.wrap_deg([180.0, -180.0, 540.0, -190.0, 359.0, 0.0]),
                               [180.0, 180.0, 180.0, 170.0, -1.0, 0.0])


def test_interpolation_is_linear_with_unwrapped_yaw_and_drops_epochs_outside():
    """Truth at 1 Hz, yaw turning through north; solution at 10 Hz equal to the exact motion."""
    t0, rate = 500000.0, 2.0                                   # deg/s of yaw
    t_truth = t0 + np.arange(0.0, 21.0)
    t_sol = t0 - 1.0 + np.arange(0.0, 23.0, 0.1)               # starts 1 s early, ends 1 s late

    def motion(t):
        s = t - t0
        return {"time": t, "lat": 35.0 + 1e-5 * s, "lon": 139.0 - 2e-5 * s,
                "height": 50.0 + 0.3 * s,
                "vel_n": 1.0 + 0.1 * s, "vel_e": np.zeros_like(s), "vel_d": np.zeros_like(s),
                "roll": np.zeros_like(s), "pitch": np.zeros_like(s),
                "yaw": np.mod(350.0 + rate * s, 360.0)}
    truth, sol = motion(t_truth), motion(t_sol)
    f = ev.evaluate(sol, truth)
    inside = (t_sol >= t_truth[0]) & (t_sol <= t_truth[-1])
    assert f["epochs_scored"] == inside.sum() == 201
    assert f["epochs_outside_truth"] == t_sol.size - 201
    assert f["pos_3d_max"] < 1e-6
    assert f["vel_3d_max"] < 1e-9
    assert f["yaw_max"] < 1e-9                                # 359 -> 1 interpolated through 0
    # and an interpolation that went the long way round would give ~180 deg errors:
    truth_bad = dict(truth, yaw=np.mod(truth["yaw"], 360.0))
    assert ev.evaluate(sol, truth_bad)["yaw_max"] < 1e-9


def test_interpolation_error_between_samples():
    """A quadratic truth sampled at 1 Hz: linear interpolation of the truth errs by a t(1-t)/2."""
    t = np.arange(0.0, 11.0)
    truth = {"time": t, "lat": np.full(t.size, 35.0), "lon": np.full(t.size, 139.0),
             "height": np.zeros(t.size), "vel_n": t ** 2}
    ts = np.array([2.5, 7.25])
    sol = {"time": ts, "lat": np.full(2, 35.0), "lon": np.full(2, 139.0), "height": np.zeros(2),
           "vel_n": ts ** 2}
    al = ev.align(sol, truth)
    # the chord of t^2 over [k, k+1] lies 0.25 above the parabola at mid-interval
    np.testing.assert_allclose(al.err["vel_n"], [-0.25, -0.1875], atol=1e-12)


def test_epochs_in_truth_gaps_are_dropped():
    truth = straight_track(duration=30.0, rate=1.0)
    keep = (truth["time"] - truth["time"][0] < 10.0) | (truth["time"] - truth["time"][0] > 15.0)
    gappy = {k: v[keep] for k, v in truth.items()}           # a 7 s gap in a 1 Hz reference
    sol = offset(straight_track(duration=30.0, rate=10.0), dn=1.0)
    f = ev.evaluate(sol, gappy)
    assert f["epochs_in_truth_gaps"] == 69                     # strictly inside (t0+9, t0+16)
    assert f["epochs_scored"] == sol["time"].size - 69
    assert f["pos_n_rms"] == pytest.approx(1.0, abs=1e-6)
    assert ev.evaluate(sol, gappy, max_truth_gap=10.0)["epochs_in_truth_gaps"] == 0


def test_sigma_fractions_with_constructed_errors():
    truth = straight_track(duration=39.9)                      # 400 epochs
    n = truth["time"].size
    assert n == 400
    ratios = np.tile([0.5, 1.5, 2.5, 3.5], n // 4)             # |e| / sigma
    sign = np.tile([1.0, -1.0], n // 2)
    sol = with_sigma(offset(truth, dn=0.8 * ratios * sign), pos=0.8, vel=0.1, att=0.5)
    sol["vel_e"] = truth["vel_e"] + 0.1 * ratios[::-1] * sign
    sol["yaw"] = np.mod(truth["yaw"] + 0.5 * ratios * sign, 360.0)
    f = ev.evaluate(sol, truth)
    for state in ("pos_n", "vel_e", "yaw"):
        assert f[f"within_1sigma_{state}"] == pytest.approx(0.25), state
        assert f[f"within_2sigma_{state}"] == pytest.approx(0.50), state
        assert f[f"within_3sigma_{state}"] == pytest.approx(0.75), state
    for state in ("pos_e", "pos_d", "vel_n", "vel_d", "roll", "pitch"):
        assert f[f"within_1sigma_{state}"] == 1.0, state
    assert "within_1sigma_gyro_bias_x" not in f               # the truth has no biases
    sol["vel_d"] = truth["vel_d"] + 0.25                        # truth vel_d = 0: exact
    sol["vel_std_d"][:] = 0.25
    f = ev.evaluate(sol, truth)
    assert f["within_1sigma_vel_d"] == 1.0                      # |e| = 1 sigma counts as inside
    assert f["within_2sigma_vel_d"] == 1.0


def test_nees_with_known_sigma():
    truth = straight_track(duration=9.9)
    sol = with_sigma(offset(truth, dn=3.0), pos=1.0, vel=1.0, att=1.0)
    sol["vel_std_d"][:] = 2.0
    sol["vel_n"] = truth["vel_n"] + 1.0
    sol["vel_e"] = truth["vel_e"] + 2.0
    sol["vel_d"] = truth["vel_d"] + 2.0
    f = ev.evaluate(sol, truth)
    assert f["nees_pos_mean"] == pytest.approx(9.0, abs=1e-5)
    assert f["nees_vel_mean"] == pytest.approx(1.0 + 4.0 + 1.0)
    assert f["nees_att_mean"] == 0.0
    assert f["nees_pos_expected"] == f["nees_vel_expected"] == f["nees_att_expected"] == 3


def test_zero_sigma_epochs_are_left_out_of_consistency():
    truth = straight_track(duration=9.9)
    sol = with_sigma(offset(truth, dn=0.5), pos=1.0)
    sol["pos_std_n"][:50] = 0.0
    f = ev.evaluate(sol, truth)
    assert f["within_1sigma_pos_n"] == 1.0
    assert f["nees_pos_mean"] == pytest.approx(0.25, abs=1e-6)


def test_bias_errors_in_datasheet_units_and_their_consistency():
    truth = straight_track(duration=9.9)
    n = truth["time"].size
    dph, mg = math.pi / 180.0 / 3600.0, 9.80665e-3
    for a in "xyz":
        truth[f"gyro_bias_{a}"] = np.full(n, 1.0 * dph)
        truth[f"accel_bias_{a}"] = np.full(n, -2.0 * mg)
    sol = {k: v.copy() for k, v in truth.items()}
    sol["gyro_bias_x"] = np.full(n, 3.0 * dph)                # +2 deg/h
    sol["accel_bias_z"] = np.full(n, -1.0 * mg)               # +1 mg
    for a in "xyz":
        sol[f"gyro_bias_std_{a}"] = np.full(n, 0.8 * dph)     # errors of 2.5 sigma
        sol[f"accel_bias_std_{a}"] = np.full(n, 0.4 * mg)
    f = ev.evaluate(sol, truth)
    assert f["gyro_bias_x_mean"] == pytest.approx(2.0)
    assert f["gyro_bias_y_rms"] == 0.0
    assert f["accel_bias_z_mean"] == pytest.approx(1.0)
    assert f["within_3sigma_gyro_bias_x"] == 1.0 and f["within_2sigma_gyro_bias_x"] == 0.0
    assert f["within_3sigma_accel_bias_z"] == 1.0 and f["within_2sigma_accel_bias_z"] == 0.0
    assert f["within_1sigma_gyro_bias_y"] == 1.0
    assert f["nees_gyro_bias_mean"] == pytest.approx(6.25)
    assert f["nees_accel_bias_mean"] == pytest.approx(6.25)
    assert ev.unit_of("gyro_bias_x_rms") == "deg/h" and ev.unit_of("accel_bias_z_max") == "mg"


def test_reference_without_attitude_scores_what_it_has():
    truth = straight_track()
    for k in ("roll", "pitch", "yaw", "vel_n", "vel_e", "vel_d"):
        del truth[k]
    sol = with_sigma(offset(straight_track(), de=0.5))
    f = ev.evaluate(sol, truth)
    assert f["horizontal_rms"] == pytest.approx(0.5, abs=1e-6)
    assert not any(k.startswith(("roll", "pitch", "yaw", "att_", "vel_", "nees_att", "nees_vel"))
                   for k in f)
    assert "within_1sigma_pos_e" in f
    with pytest.raises(InputError, match="yaw_rms: not computed"):
        ev.check_thresholds(f, {"yaw_rms": 1.0})
    assert "yaw" not in ev.format_table(f)


def test_real_rtk_reference_without_attitude(tmp_path):
    ref = datafiles.read_table(RTK_REFERENCE)
    sol = with_sigma(offset(ref, de=0.5))
    del sol["vel_n"]
    path = tmp_path / "solution.csv"
    datafiles.write_table(path, sol, fmt={"lat": "%.10f", "lon": "%.10f"})
    f = ev.evaluate_files(path, RTK_REFERENCE)
    assert f["epochs_scored"] == ref["time"].size          # epochs on truth samples all count
    assert f["pos_e_mean"] == pytest.approx(0.5, abs=2e-3)  # file rounding 1e-10 deg ~ 1 cm
    assert "vel_e_rms" in f and "vel_n_rms" not in f and "yaw_rms" not in f


def outage_case(a=0.02, durations=(10.0, 20.0, 40.0)):
    """Truth + solution whose north error grows as a/2 (t - start)^2 inside each outage."""
    truth = straight_track(duration=200.0)
    t, t0 = truth["time"], truth["time"][0]
    fixes = t0 + np.arange(0.0, 201.0)
    dn = np.zeros(t.size)
    spans, start = [], t0 + 20.0
    for T in durations:
        spans.append((start, start + T))
        inside = (t > start) & (t < start + T)
        dn[inside] = 0.5 * a * (t[inside] - start) ** 2
        fixes = fixes[(fixes <= start) | (fixes >= start + T)]
        start += T + 30.0
    return truth, offset(truth, dn=dn), fixes, spans


def test_outage_drift_per_outage_and_growth():
    a = 0.02
    truth, sol, fixes, spans = outage_case(a)
    found = ev.outages_from_gnss(fixes)
    np.testing.assert_allclose(found, spans)
    f = ev.evaluate(sol, truth, outages=found)
    assert f["outage_count"] == 3 and f["outage_total_s"] == pytest.approx(70.0)
    assert f["outage_epochs"] == 99 + 199 + 399
    maxima = []
    for row, (s, e) in zip(f["outages"], spans):
        last = round((e - s) * 10.0 - 1.0) / 10.0                # last 10 Hz epoch before e
        expected = 0.5 * a * last ** 2
        maxima.append(expected)
        assert row["duration"] == pytest.approx(e - s)
        assert row["max_horizontal"] == pytest.approx(expected, abs=1e-6)
        assert row["end_horizontal"] == pytest.approx(expected, abs=1e-6)
    T, m = np.array([10.0, 20.0, 40.0]), np.array(maxima)
    assert f["outage_growth_linear"] == pytest.approx(np.sum(T * m) / np.sum(T * T), rel=1e-6)
    assert f["outage_growth_quadratic"] == pytest.approx(a / 2, rel=0.02)
    assert f["outage_horizontal_max"] == pytest.approx(max(maxima), abs=1e-6)
    assert f["horizontal_max"] == f["outage_horizontal_max"]
    assert f["outage_horizontal_rms"] > f["horizontal_rms"]      # errors only inside outages


def test_outages_option_and_gnss_file(tmp_path):
    truth, sol, fixes, spans = outage_case()
    for name, table in (("truth.csv", truth), ("solution.csv", sol)):
        datafiles.write_table(tmp_path / name, table, fmt={"lat": "%.11f", "lon": "%.11f"})
    gnss = {"time": fixes, "lat": np.full(fixes.size, 35.0), "lon": np.full(fixes.size, 139.0),
            "height": np.zeros(fixes.size)}
    datafiles.write_table(tmp_path / "gnss.csv", gnss)
    text = ",".join(f"{s}:{e}" for s, e in spans)
    by_text = ev.evaluate_files(tmp_path / "solution.csv", tmp_path / "truth.csv", outages=text)
    by_gnss = ev.evaluate_files(tmp_path / "solution.csv", tmp_path / "truth.csv",
                                gnss_csv=tmp_path / "gnss.csv")
    assert [r["max_horizontal"] for r in by_text["outages"]] == pytest.approx(
        [r["max_horizontal"] for r in by_gnss["outages"]])
    assert by_gnss["outage_count"] == 3


def test_skip_and_window_leave_epochs_out_of_every_figure(tmp_path, capsys):
    """A 5 m north error in the first 10 s (convergence), 1 m after: --skip 10 scores 1 m only,
    --window scores the span asked for; counts say how many were left out; the same through
    evaluate_files and the command line."""
    truth = straight_track(duration=60.0)
    sol = offset(truth, dn=1.0)
    early = sol["time"] < truth["time"][0] + 10.0 - 1e-9
    first = offset(truth, dn=5.0)
    for k in ("lat", "lon", "height"):
        sol[k][early] = first[k][early]
    whole = ev.evaluate(sol, truth)
    assert whole["pos_n_max"] == pytest.approx(5.0, abs=1e-6) and whole["epochs_left_out"] == 0
    skipped = ev.evaluate(sol, truth, skip=10.0)
    assert skipped["pos_n_max"] == pytest.approx(1.0, abs=1e-6)
    assert skipped["pos_n_rms"] == pytest.approx(1.0, abs=1e-6)
    assert skipped["epochs_left_out"] == int(early.sum()) == 100
    assert skipped["epochs_scored"] + 100 == skipped["epochs_solution"] == sol["time"].size
    t0 = float(truth["time"][0])
    inside = ev.evaluate(sol, truth, window=(t0 + 2.0, t0 + 4.0))
    assert inside["epochs_scored"] == 21 and inside["pos_n_max"] == pytest.approx(5.0, abs=1e-6)
    assert inside["scored_span_s"] == pytest.approx(2.0)
    with pytest.raises(InputError, match="no solution epoch left"):
        ev.evaluate(sol, truth, skip=100.0)
    with pytest.raises(InputError, match="--skip"):
        ev.evaluate(sol, truth, skip=-1.0)
    for name, table in (("truth.csv", truth), ("solution.csv", sol)):
        datafiles.write_table(tmp_path / name, table, fmt={"lat": "%.11f", "lon": "%.11f"})
    by_files = ev.evaluate_files(tmp_path / "solution.csv", tmp_path / "truth.csv",
                                 window=f"{t0 + 2.0}:{t0 + 4.0}")
    assert by_files["epochs_scored"] == 21
    from ins_gnss import cli
    code = cli.main(["evaluate", str(tmp_path / "solution.csv"), str(tmp_path / "truth.csv"),
                     "--skip", "10", "--json", "--max", "pos_n_max=1.01"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["epochs_left_out"] == 100
    code = cli.main(["evaluate", str(tmp_path / "solution.csv"), str(tmp_path / "truth.csv"),
                     "--window", "5:1"])
    assert code == 2 and "--window" in capsys.readouterr().err


@pytest.mark.parametrize("text", ["10", "10:5", "a:b", ",", "1:2:3", "5:nan"])
def test_bad_outages_option(text):
    with pytest.raises(InputError, match="--outages"):
        ev.parse_outages(text)


def test_thresholds_parse_and_check():
    truth = straight_track()
    f = ev.evaluate(with_sigma(offset(truth, dn=0.9)), truth)
    maxima = ev.parse_thresholds(["horizontal_rms=1.5", "yaw_rms=0.1"], "--max")
    assert ev.check_thresholds(f, maxima) == []
    bad = ev.check_thresholds(f, ev.parse_thresholds(["horizontal_rms=0.5"]),
                              ev.parse_thresholds(["within_1sigma_pos_n=1.0"], "--min"))
    assert len(bad) == 1 and bad[0].startswith("horizontal_rms = 0.9 m > 0.5")
    bad = ev.check_thresholds(f, {}, {"within_1sigma_pos_n": 1.01})
    assert bad and "within_1sigma_pos_n" in bad[0]
    with pytest.raises(InputError, match=r"horizantal_rms: unknown figure \(did you mean "
                                         r"horizontal_rms.*valid names: epochs_solution"):
        ev.parse_thresholds(["horizantal_rms=1"])
    with pytest.raises(InputError, match="expected NAME=VALUE"):
        ev.parse_thresholds(["horizontal_rms"])
    with pytest.raises(InputError, match="not a number"):
        ev.parse_thresholds(["horizontal_rms=big"])


def test_every_figure_key_is_documented_and_json_clean():
    truth, sol, fixes, spans = outage_case()
    for t in (truth,):
        n = t["time"].size
        for a in "xyz":
            t[f"gyro_bias_{a}"] = np.zeros(n)
            t[f"accel_bias_{a}"] = np.zeros(n)
    sol = with_sigma(sol)
    for a in "xyz":
        sol[f"gyro_bias_{a}"] = np.full(sol["time"].size, 1e-6)
        sol[f"accel_bias_{a}"] = np.full(sol["time"].size, 1e-3)
        sol[f"gyro_bias_std_{a}"] = np.full(sol["time"].size, 1e-6)
        sol[f"accel_bias_std_{a}"] = np.full(sol["time"].size, 1e-3)
    f = ev.evaluate(sol, truth, outages=spans)
    numeric = [k for k in f if k not in ("outages", "info")]
    assert set(numeric) <= set(ev.figure_names())
    assert set(ev.figure_names()) - set(numeric) == set()      # this case produces every key
    doc = ev.__doc__
    for stem in ("horizontal", "pos_3d", "att_angle", "within_1sigma_", "nees_", "outage_growth"):
        assert stem in doc
    json.loads(ev.to_json(f))
    text = ev.format_table(f)
    assert "GNSS outages: 3" in text and "NEES" in text and "gyro bias x" in text


def parse(argv):
    parser = argparse.ArgumentParser(prog="ins-gnss")
    from ins_gnss.cli import evaluate as command
    command.add_subcommand(parser.add_subparsers(dest="command"))
    return parser.parse_args(argv)


def test_command_exit_codes_json_and_output(tmp_path, capsys):
    truth = straight_track()
    datafiles.write_table(tmp_path / "truth.csv", truth, fmt={"lat": "%.11f", "lon": "%.11f"})
    datafiles.write_table(tmp_path / "sol.csv", with_sigma(offset(truth, dn=1.0)),
                   fmt={"lat": "%.11f", "lon": "%.11f"})
    sol, tru, out = str(tmp_path / "sol.csv"), str(tmp_path / "truth.csv"), tmp_path / "f.json"
    args = parse(["evaluate", sol, tru, "--json", "-o", str(out), "--max", "horizontal_rms=1.5"])
    assert args.func(args) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads(out.read_text())
    assert printed["horizontal_rms"] == pytest.approx(1.0, abs=1e-5)
    args = parse(["evaluate", sol, tru, "--max", "horizontal_rms=0.9", "--min",
                  "within_3sigma_pos_n=0.5"])
    assert args.func(args) == 1
    captured = capsys.readouterr()
    assert "threshold violated: horizontal_rms" in captured.err
    assert "horizontal" in captured.out and "error = solution - truth" in captured.out
    args = parse(["evaluate", sol, tru, "--max", "yaw_rms=0.1"])
    assert args.func(args) == 0


def test_command_bad_input_names_the_file(tmp_path):
    truth = straight_track()
    datafiles.write_table(tmp_path / "truth.csv", {k: truth[k] for k in ("time", "lat", "lon")})
    datafiles.write_table(tmp_path / "sol.csv", truth)
    args = parse(["evaluate", str(tmp_path / "sol.csv"), str(tmp_path / "truth.csv")])
    with pytest.raises(InputError, match=r"truth.csv: missing column 'height'"):
        args.func(args)
    args = parse(["evaluate", str(tmp_path / "nope.csv"), str(tmp_path / "truth.csv")])
    with pytest.raises(InputError, match="nope.csv: file not found"):
        args.func(args)
    late = dict(truth, time=truth["time"] + 1000.0)
    datafiles.write_table(tmp_path / "late.csv", late)
    datafiles.write_table(tmp_path / "truth.csv", truth)
    args = parse(["evaluate", str(tmp_path / "late.csv"), str(tmp_path / "truth.csv"),
                  "-o", str(tmp_path / "f.json")])
    with pytest.raises(InputError, match="no solution epoch inside the truth time span"):
        args.func(args)
    assert not (tmp_path / "f.json").exists()
