"""Real-log faults: outlier gating with recovery, IMU gaps, GNSS outside the IMU span,
IMU mounting, and a long log's covariance."""

import numpy as np
import pytest

from ins_gnss import frames, datafiles, simulate
from ins_gnss.pipeline import quality_path, run_files

from support.helpers import solution_errors

SCENARIO = dict(profile="car", duration=420.0, imu_rate=100.0, gnss_rate=1.0, imu_errors="mems",
                gnss_sigma_h=1.5, gnss_sigma_v=1.5, gnss_sigma_vel=0.1, perturb_initial=True,
                gnss_velocity=False, seed=11)


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    folder = tmp_path_factory.mktemp("faults")
    result = simulate.simulate(**SCENARIO)
    simulate.write_scenario(result, folder)
    return folder, result


def run(folder, gnss_table=None, imu_table=None, config_extra=""):
    gnss_path, imu_path = folder / "gnss.csv", folder / "imu.csv"
    if gnss_table is not None:
        gnss_path = folder / "gnss_edit.csv"
        datafiles.write_table(gnss_path, gnss_table, {"lat": "%.12f", "lon": "%.12f"})
    if imu_table is not None:
        imu_path = folder / "imu_edit.csv"
        datafiles.write_table(imu_path, imu_table, {"time": "%.9f"} | {k: "%.15e" for k in imu_table if k != "time"})
    config = folder / "config.toml"
    if config_extra:
        config = folder / "config_edit.toml"
        config.write_text((folder / "config.toml").read_text().replace("[gnss]", "[gnss]\n" + config_extra, 1))
    out = folder / "solution.csv"
    summary = run_files(imu_path, gnss_path, config, out, log=None)
    return datafiles.read_table(out), summary


def horizontal_rms(err):
    return float(np.sqrt(np.mean(np.sum(err["pos_ned"][:, :2] ** 2, axis=1))))


def shifted_north(table, rows, metres):
    """The GNSS table with `rows` moved `metres` north (converted with the meridian radius)."""
    out = {k: v.copy() for k, v in table.items()}
    out["lat"][rows] += np.degrees(metres / 6.36e6)
    return out


@pytest.mark.slow
def test_spikes_on_five_percent_of_fixes_are_rejected(scenario):
    """30 m spikes on 5 % of the fixes: rejected and counted, and the error statistics stay
    within 10 % of the clean run (measured: within 3 %)."""
    folder, _ = scenario
    truth = datafiles.read_table(folder / "truth.csv")
    clean, _ = run(folder)
    table = datafiles.read_table(folder / "gnss.csv")
    rng = np.random.default_rng(5)
    rows = rng.choice(np.arange(5, len(table["time"])), size=len(table["time"]) // 20, replace=False)
    spiked = {k: v.copy() for k, v in table.items()}
    direction = rng.uniform(0, 2 * np.pi, rows.size)
    spiked["lat"][rows] += np.degrees(30.0 * np.cos(direction) / 6.36e6)
    spiked["lon"][rows] += np.degrees(30.0 * np.sin(direction) / (6.36e6 * np.cos(np.radians(35.0))))
    sol, summary = run(folder, gnss_table=spiked)
    assert summary.fixes_rejected >= 0.9 * rows.size
    rms_clean = horizontal_rms(solution_errors(clean, truth))
    rms_spiked = horizontal_rms(solution_errors(sol, truth))
    assert rms_spiked <= 1.10 * rms_clean, (rms_spiked, rms_clean)
    quality = datafiles.read_table(quality_path(folder / "solution.csv"))
    rejected_rows = set(quality["row"][quality["accepted"] == 0].astype(int))
    assert len(rejected_rows & set(rows + 2)) >= 0.9 * rows.size      # file lines = index + 2


@pytest.mark.slow
def test_without_gating_the_spikes_do_harm(scenario):
    """The same spikes with the gate off: the error grows by far more than 10 % (the gate test
    above can fail)."""
    folder, _ = scenario
    truth = datafiles.read_table(folder / "truth.csv")
    clean, _ = run(folder)
    table = datafiles.read_table(folder / "gnss.csv")
    rows = np.arange(10, len(table["time"]), 20)
    sol, _ = run(folder, gnss_table=shifted_north(table, rows, 30.0), config_extra="gate_probability = 1.0")
    assert horizontal_rms(solution_errors(sol, truth)) > 1.5 * horizontal_rms(solution_errors(clean, truth))


def test_persistent_step_is_followed_when_it_fits_the_grown_covariance(scenario):
    """Position-only fixes with a 20 m step that persists from t0 + 200 s: the stepped fixes are
    rejected while P grows by the model (free-inertial, as in an outage), readmitted once they fit
    it (no hand-widening needed), and followed: within 3 m of them from 60 s after the step.
    (3 are rejected: since the robust update the next ones, past the chi-square 0.99 quantile
    but inside the gate, are applied with a weight below 1 instead; 5 were rejected before.)"""
    folder, result = scenario
    truth = datafiles.read_table(folder / "truth.csv")
    table = datafiles.read_table(folder / "gnss.csv")
    t_step = result.t0 + 200.0
    sol, summary = run(folder, gnss_table=shifted_north(table, table["time"] >= t_step, 20.0))
    assert summary.fixes_rejected >= 3 and summary.navigator.recoveries == 0
    assert summary.navigator.gate.reanchors == 0        # a step in the fixes is no INS drift
    err = solution_errors(sol, truth)
    north = err["pos_ned"][err["time"] >= t_step + 60.0, 0]
    assert np.all(np.abs(north - 20.0) < 3.0), (north.min(), north.max())


@pytest.fixture(scope="module")
def velocity_scenario(tmp_path_factory):
    """A MEMS car with GNSS velocity (the usual receiver output), 1 Hz, 480 s."""
    folder = tmp_path_factory.mktemp("faults_velocity")
    result = simulate.simulate(**dict(SCENARIO, gnss_velocity=True, duration=480.0, seed=12))
    simulate.write_scenario(result, folder)
    return folder, result


@pytest.mark.slow
def test_a_sixty_second_fault_is_coasted_through(velocity_scenario):
    """A 20 m multipath-like offset on the positions for 60 s (velocity unaffected): the
    positions are rejected for the whole fault (it is shorter than gate_recovery_time), the
    velocity keeps aiding, the error stays < 10 m during it (measured: 1.0 m) and the horizontal
    RMS from 40 s after it is <= 0.8 m (0.60 m). Ungated, the same fault drags the solution
    > 10 m (19.5 m)."""
    folder, result = velocity_scenario
    truth = datafiles.read_table(folder / "truth.csv")
    table = datafiles.read_table(folder / "gnss.csv")
    t0, t1 = result.t0 + 150.0, result.t0 + 210.0
    faulty = shifted_north(table, (table["time"] >= t0) & (table["time"] < t1), 20.0)
    sol, summary = run(folder, gnss_table=faulty)
    err = solution_errors(sol, truth)
    horizontal = np.hypot(err["pos_ned"][:, 0], err["pos_ned"][:, 1])
    during = (err["time"] >= t0) & (err["time"] < t1)
    after = err["time"] >= t1 + 40.0
    assert horizontal[during].max() < 10.0, horizontal[during].max()
    assert np.sqrt(np.mean(horizontal[after] ** 2)) <= 0.8
    assert summary.navigator.recoveries == 0
    quality = datafiles.read_table(quality_path(folder / "solution.csv"))
    in_fault = (quality["time"] >= t0) & (quality["time"] < t1)
    assert np.all(quality["accepted_pos"][in_fault] == 0)
    assert np.mean(quality["accepted_vel"][in_fault]) > 0.95
    ungated, _ = run(folder, gnss_table=faulty, config_extra="gate_probability = 1.0")
    e = solution_errors(ungated, truth)
    assert np.hypot(e["pos_ned"][:, 0], e["pos_ned"][:, 1])[during].max() > 10.0


@pytest.mark.slow
def test_a_permanent_step_is_followed_after_the_recovery_time(velocity_scenario):
    """A 20 m step from t0 + 150 s to the end, with good velocity: the positions are rejected
    (velocity-aided P grows too slowly to readmit them) until gate_recovery_time (90 s), then P
    is widened and the step is followed: the run ends within 2 m of the stepped fixes."""
    folder, result = velocity_scenario
    truth = datafiles.read_table(folder / "truth.csv")
    table = datafiles.read_table(folder / "gnss.csv")
    t_step = result.t0 + 150.0
    sol, summary = run(folder, gnss_table=shifted_north(table, table["time"] >= t_step, 20.0))
    assert summary.navigator.recoveries >= 1
    recovered = [u.time for u in summary.navigator.updates if u.recovery]
    assert recovered[0] - t_step == pytest.approx(90.0, abs=1.5)
    err = solution_errors(sol, truth)
    end = err["time"] >= err["time"][-1] - 30.0
    north = err["pos_ned"][end, 0]
    assert np.all(np.abs(north - 20.0) < 2.0), (north.min(), north.max())


@pytest.mark.slow
def test_a_slow_outlier_is_gated(tmp_path):
    """Fixes at 0.2 Hz (one every 5 s) with one 200 m outlier: it is rejected (the gate applies
    at every rate; nothing is let in ungated because of the interval between fixes)."""
    result = simulate.simulate(**dict(SCENARIO, duration=200.0, gnss_rate=0.2, seed=13))
    simulate.write_scenario(result, tmp_path)
    table = datafiles.read_table(tmp_path / "gnss.csv")
    row = 20
    sol, summary = run(tmp_path, gnss_table=shifted_north(table, [row], 200.0))
    assert summary.fixes_rejected == 1
    quality = datafiles.read_table(quality_path(tmp_path / "solution.csv"))
    assert quality["accepted"][quality["row"] == row + 2][0] == 0


@pytest.mark.slow
def test_imu_gap_is_bridged_and_reported(scenario):
    """A 2 s hole in the IMU rows: reported with its length, split into nominal steps (no
    output rows inside it), and the navigation carries on consistently."""
    folder, result = scenario
    truth = datafiles.read_table(folder / "truth.csv")
    table = datafiles.read_table(folder / "imu.csv")
    t = table["time"]
    hole = (t > result.t0 + 150.0) & (t <= result.t0 + 152.0)
    # increments over the hole are lost by the logger; the next row's covers only its own 10 ms
    kept = {k: v[~hole] for k, v in table.items()}
    sol, summary = run(folder, imu_table=kept)
    gaps = summary.navigator.gaps
    assert len(gaps) == 1 and gaps[0][1] - gaps[0][0] == pytest.approx(2.01, abs=1e-6)
    assert "1 IMU gaps bridged" in summary.describe()
    inside = (sol["time"] > gaps[0][0] + 1e-6) & (sol["time"] < gaps[0][1] - 1e-6)
    assert not inside.any()
    err = solution_errors(sol, truth, after=result.t0 + 170.0)
    inside_3sigma = np.mean(np.abs(err["pos_ned"]) <= 3 * err["pos_std"], axis=0)
    assert np.all(inside_3sigma >= 0.95), inside_3sigma


@pytest.mark.slow
def test_gnss_outside_the_imu_span_is_skipped(scenario):
    """A GNSS file that starts before and ends after the IMU: those fixes are skipped and
    counted, the run uses the rest."""
    folder, _ = scenario
    imu = datafiles.read_table(folder / "imu.csv")
    inner = (imu["time"] > imu["time"][0] + 20.0) & (imu["time"] < imu["time"][-1] - 20.0)
    sol, summary = run(folder, imu_table={k: v[inner] for k, v in imu.items()})
    assert summary.fixes_skipped >= 39
    assert sol["time"][0] >= imu["time"][inner][0] and sol["time"][-1] <= imu["time"][inner][-1]


@pytest.mark.slow
def test_imu_mounting_rotation(tmp_path):
    """An IMU mounted rotated (roll 180, yaw 90) with [imu] mounting set gives the same solution
    as the FRD-mounted one."""
    result = simulate.simulate(**dict(SCENARIO, duration=120.0, imu_errors="perfect",
                                      gnss_sigma_h=0.01, gnss_sigma_v=0.01))
    simulate.write_scenario(result, tmp_path)
    mounting_deg = np.array([180.0, 0.0, 90.0])
    C_imu_b = frames.euler_to_dcm(*np.radians(mounting_deg))
    imu = datafiles.read_table(tmp_path / "imu.csv")
    rotated = dict(imu)
    for kind in ("dtheta", "dvel"):
        v = np.column_stack([imu[f"{kind}_{a}"] for a in "xyz"]) @ C_imu_b    # x_imu = C_b_imu x_b
        for k, a in enumerate("xyz"):
            rotated[f"{kind}_{a}"] = v[:, k]
    datafiles.write_table(tmp_path / "imu_rot.csv", rotated, {"time": "%.9f"} | {k: "%.15e" for k in imu if k != "time"})
    cfg = tmp_path / "config_rot.toml"
    cfg.write_text((tmp_path / "config.toml").read_text().replace(
        "[imu]", f"[imu]\nmounting = [{mounting_deg[0]}, {mounting_deg[1]}, {mounting_deg[2]}]", 1))
    run_files(tmp_path / "imu.csv", tmp_path / "gnss.csv", tmp_path / "config.toml", tmp_path / "a.csv", log=None)
    run_files(tmp_path / "imu_rot.csv", tmp_path / "gnss.csv", cfg, tmp_path / "b.csv", log=None)
    a, b = datafiles.read_table(tmp_path / "a.csv"), datafiles.read_table(tmp_path / "b.csv")
    for key in ("lat", "lon", "height", "roll", "pitch", "yaw"):
        np.testing.assert_allclose(a[key], b[key], atol=1e-7)


@pytest.mark.slow
def test_ten_hour_log_keeps_the_covariance_positive_definite_and_honest():
    """10 hours (here at 10 Hz with P propagated every 1 s to keep the suite short;
    scripts/benchmarks/speed.py runs 200 Hz): at
    every one of the 7200 fixes the prior and posterior P are positive definite (a Cholesky
    factorization succeeds), and the position, velocity and attitude errors at the fixes are
    inside 3 sigma on >= 99 % of them, per component (99.73 % for a Gaussian)."""
    from ins_gnss import consistency
    from ins_gnss.initialization import find_start
    from ins_gnss.navigator import Navigator
    from ins_gnss.pipeline import observations
    from support.scenarios import as_inputs
    result = simulate.simulate(profile="car", duration=36000.0, imu_rate=10.0, gnss_rate=0.2,
                               imu_errors="mems", seed=3, gnss_sigma_h=1.5, gnss_sigma_v=1.5,
                               gnss_velocity=False, perturb_initial=True, truth_rate=0.2,
                               align_gnss=True)
    imu, gnss, config = as_inputs(result)
    # P propagated every 1 s instead of 0.1 s (36,000 covariance intervals, not 360,000): the
    # test is about P over hours, and the propagation cost is most of its run time
    config = config.with_values({"filter": {"covariance_interval": 1.0}})
    start = find_start(config, imu, gnss)
    events = []
    nav = Navigator(config, start.initial, frame=start.frame,
                    previous_imu_time=start.previous_imu_time, epoch_log=events.append)
    truth, states = result.truth, result.truth.states
    inside, fixes = [], 0
    first = start.first_imu
    for obs in observations(config, gnss, range(start.next_fix, len(gnss))):
        last = int(np.searchsorted(imu.time, obs.time + 1e-9))
        nav.push_gnss(obs)
        nav.push_imu_array(imu.time[first:last], imu.dtheta_b[first:last], imu.dv_b[first:last])
        first = last
        k = int(np.searchsorted(truth.time, obs.time - 1e-6))
        state = nav.state
        assert abs(truth.time[k] - state.time) < 1e-6
        dx = consistency.error_state(states.C_b_t[k], states.v_tb_t[k], states.r_tb_t[k],
                                     truth.accel_bias[k], truth.gyro_bias[k], state)
        sigma = np.sqrt(np.diag(nav.covariance))
        inside.append(np.abs(dx[:9]) <= 3.0 * sigma[:9])
        fixes += 1
    nav.finish()
    updates = [e for e in events if e["type"] == "update"]
    assert len(updates) >= fixes - len([u for u in nav.updates if not u.accepted]) - 1
    for e in updates:
        np.linalg.cholesky(e["P_prior"])
        np.linalg.cholesky(e["P_post"])
    assert fixes > 7000 and nav.state.time == pytest.approx(imu.time[-1])
    assert np.all(np.mean(inside, axis=0) >= 0.99), np.mean(inside, axis=0)
    assert sum(not u.accepted for u in nav.updates) <= 0.01 * fixes


def test_the_push_api_with_apply_imu_config_gives_the_run_solution(tmp_path):
    """The same files and config (an IMU mounted roll 180 / yaw 90 whose clock runs 0.05 s
    ahead: [imu] mounting and time_offset = -0.05): `ins-gnss run`, and the IMU file's own rows
    pushed into Navigator(apply_imu_config=True) started where the run starts, give the same
    solution. Before, the Navigator took the rows as body-frame GNSS-time samples and only
    pipeline.navigate applied the two keys."""
    from ins_gnss.navigator import Navigator
    from ins_gnss.config import load_config
    from ins_gnss.pipeline import observations, start_from, with_time_offset
    result = simulate.simulate(**dict(SCENARIO, duration=90.0))
    simulate.write_scenario(result, tmp_path)
    mounting_deg = np.array([180.0, 0.0, 90.0])
    C_imu_b = frames.euler_to_dcm(*np.radians(mounting_deg))
    imu = datafiles.read_table(tmp_path / "imu.csv")
    sensor = dict(imu, time=imu["time"] + 0.05)            # the IMU's clock: 0.05 s ahead
    for kind in ("dtheta", "dvel"):
        v = np.column_stack([imu[f"{kind}_{a}"] for a in "xyz"]) @ C_imu_b
        for k, a in enumerate("xyz"):
            sensor[f"{kind}_{a}"] = v[:, k]
    datafiles.write_table(tmp_path / "imu_sensor.csv", sensor,
                   {"time": "%.9f"} | {k: "%.15e" for k in imu if k != "time"})
    cfg = tmp_path / "config_sensor.toml"
    cfg.write_text((tmp_path / "config.toml").read_text().replace(
        "[imu]", "[imu]\nmounting = [180.0, 0.0, 90.0]\ntime_offset = -0.05", 1))
    run_files(tmp_path / "imu_sensor.csv", tmp_path / "gnss.csv", cfg, tmp_path / "run.csv",
              log=None)
    config = load_config(cfg)
    raw = datafiles.read_imu(tmp_path / "imu_sensor.csv")
    gnss = datafiles.read_gnss(tmp_path / "gnss.csv")
    start = start_from(config, with_time_offset(raw, config.imu.time_offset), gnss)
    nav = Navigator(config, start.initial, frame=start.frame, record=True,
                    previous_imu_time=start.previous_imu_time - config.imu.time_offset,
                    apply_imu_config=True)
    for fix in observations(config, gnss, range(start.next_fix, len(gnss))):
        nav.push_gnss(fix)
    k = start.first_imu
    nav.push_imu_array(raw.time[k:], raw.dtheta_b[k:], raw.dv_b[k:])
    nav.finish()
    pushed = nav.take_solution()
    ran = datafiles.read_table(tmp_path / "run.csv")
    assert len(pushed["time"]) == len(ran["time"])
    np.testing.assert_allclose(pushed["time"], ran["time"], atol=1e-6)
    for key in ("lat", "lon"):
        np.testing.assert_allclose(pushed[key], ran[key], atol=1e-9)
    for key in ("height", "roll", "pitch", "yaw", "vel_n"):
        np.testing.assert_allclose(pushed[key], ran[key], atol=1e-4)
