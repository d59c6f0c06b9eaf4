"""End-to-end acceptance of the engine on simulated truth (what the engine must show: accuracy, consistency, outages)."""
import numpy as np
import pytest

from ins_gnss import datafiles, simulate, strapdown
from ins_gnss.pipeline import run_files

from support.helpers import solution_errors

PERFECT = dict(profile="car", duration=600.0, imu_rate=100.0, gnss_rate=1.0, imu_errors="perfect",
               seed=1, gnss_sigma_h=0.0, gnss_sigma_v=0.0, gnss_sigma_vel=0.0,
               outages=[(10.5, 1000.0)])
MEMS = dict(profile="car", duration=600.0, imu_rate=100.0, gnss_rate=1.0, imu_errors="mems",
            gnss_sigma_h=1.5, gnss_sigma_v=1.5, gnss_sigma_vel=0.1, perturb_initial=True)


def run_scenario(tmp_path, imu_form="increments", config_extra="", **kwargs):
    result = simulate.simulate(**kwargs)
    simulate.write_scenario(result, tmp_path, imu_form=imu_form)
    config = tmp_path / "config.toml"
    if config_extra:
        config.write_text(config.read_text() + "\n" + config_extra + "\n")
    out = tmp_path / "solution.csv"
    run_files(tmp_path / "imu.csv", tmp_path / "gnss.csv", config, out, log=None)
    return datafiles.read_table(out), datafiles.read_table(tmp_path / "truth.csv"), result


@pytest.mark.slow
@pytest.mark.parametrize("imu_form", ["increments", "rates"])
def test_perfect_imu_ten_minutes_free_inertial(tmp_path, imu_form):
    """10 min car drive with turns and hills, fixes only for the first 10 s: the mechanization
    alone must stay within 1 m and 0.01 deg (measured: ~1 cm and < 1e-4 deg)."""
    sol, truth, result = run_scenario(tmp_path, imu_form=imu_form, **PERFECT)
    turned = np.abs(np.diff(np.unwrap(np.radians(truth["yaw"])))).sum()
    assert np.degrees(turned) > 360 and np.ptp(truth["height"]) > 20    # turns and hills
    err = solution_errors(sol, truth)
    assert err["time"][-1] - err["time"][0] > 590
    assert np.linalg.norm(err["pos_ned"][-1]) < 1.0
    assert np.abs(err["att"]).max() < 0.01


@pytest.mark.slow
def test_perfect_imu_test_catches_a_missing_earth_rate(tmp_path, monkeypatch):
    """The same run with the Earth rate left out of the mechanization is off by > 100 m."""
    original = strapdown.Strapdown.__init__

    def without_earth_rate(self, frame):
        original(self, frame)
        self.omega_ie_t = np.zeros(3)

    monkeypatch.setattr(strapdown.Strapdown, "__init__", without_earth_rate)
    sol, truth, _ = run_scenario(tmp_path, **PERFECT)
    err = solution_errors(sol, truth)
    assert np.linalg.norm(err["pos_ned"][-1]) > 100.0


def fraction_inside(err, key, after_s=120.0):
    t = err["time"]
    sel = t >= t[0] + after_s
    return (np.abs(err[key][sel]) <= 3.0 * err[key.replace("_ned", "") + "_std"][sel]).mean(axis=0)


def check_mems_consistency(err):
    for key, std in (("pos_ned", "pos_std"), ("vel_ned", "vel_std"), ("att", "att_std")):
        t = err["time"]
        sel = t >= t[0] + 120.0
        inside = (np.abs(err[key][sel]) <= 3.0 * err[std][sel]).mean(axis=0)
        assert np.all(inside >= 0.95), (key, inside)
    for group in ("gyro_bias", "accel_bias"):
        ratio = np.abs(err[group][-1]) / err[f"{group}_std"][-1]
        assert np.all(ratio <= 3.0), (group, ratio)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
def test_mems_ten_minutes_consistent(tmp_path, seed):
    """MEMS grade (10 deg/h, 3 mg, 0.3 deg/sqrt h, 0.1 m/s/sqrt h), 1 Hz fixes with 1.5 m
    noise: biases within 3 sigma at the end; position, velocity and attitude errors inside
    their reported 3 sigma on >= 95 % of epochs after 2 min."""
    sol, truth, _ = run_scenario(tmp_path, seed=seed, **MEMS)
    err = solution_errors(sol, truth)
    check_mems_consistency(err)
    horizontal_rms = np.sqrt(np.mean(np.sum(err["pos_ned"][:, :2] ** 2, axis=1)))
    assert horizontal_rms < 1.0          # 1.5 m fixes, filtered (measured ~0.55 m)


@pytest.mark.slow
def test_mems_without_gnss_velocity_is_consistent_too(tmp_path):
    """Position-only fixes: still consistent, and the filter is still better than the fixes
    (velocity measurements add information, so the errors are larger than with them)."""
    sol, truth, _ = run_scenario(tmp_path, seed=1, gnss_velocity=False, **MEMS)
    err = solution_errors(sol, truth)
    check_mems_consistency(err)
    horizontal_rms = np.sqrt(np.mean(np.sum(err["pos_ned"][:, :2] ** 2, axis=1)))
    assert horizontal_rms < 1.5 * np.sqrt(2)          # better than the raw 1.5 m per axis fixes


@pytest.mark.slow
def test_imu_forms_give_the_same_solution(tmp_path):
    """Increments and rates of the same IMU give the same solution (to CSV rounding)."""
    kwargs = dict(MEMS, duration=120.0, seed=3)
    a, _, _ = run_scenario(tmp_path / "inc", imu_form="increments", **kwargs)
    b, _, _ = run_scenario(tmp_path / "rate", imu_form="rates", **kwargs)
    for key in ("lat", "lon", "height", "vel_n", "roll", "yaw", "pos_std_n", "gyro_bias_z"):
        np.testing.assert_allclose(a[key], b[key], rtol=1e-6, atol=1e-6 * np.abs(a[key]).max())


@pytest.mark.slow
def test_covariance_interval_does_not_change_accuracy(tmp_path):
    """Propagating P at the IMU rate or every 0.1 s gives the same solution to < 1 mm."""
    kwargs = dict(MEMS, duration=120.0, seed=4)
    fine, truth, _ = run_scenario(tmp_path / "fine", config_extra="[filter]\ncovariance_interval = 0.01", **kwargs)
    coarse, _, _ = run_scenario(tmp_path / "coarse", **kwargs)
    e_fine, e_coarse = solution_errors(fine, truth), solution_errors(coarse, truth)
    assert np.abs(e_fine["pos_ned"] - e_coarse["pos_ned"]).max() < 1e-3
    assert np.abs(e_fine["att"] - e_coarse["att"]).max() < 1e-3
    np.testing.assert_allclose(coarse["pos_std_n"], fine["pos_std_n"], rtol=2e-3)



@pytest.mark.parametrize("scale_factor_ppm", [0.0, 100.0])
def test_gyro_vibration_noise_adds_gain_squared_v_squared_t_to_the_attitude_variance(
        scale_factor_ppm):
    """[imu] gyro_arw_per_vibration: over 20 s of a perfect stationary IMU whose gyro reads a
    vibration (+A, -A, -A, +A rad/s, repeating, on every axis: |omega_k - omega_(k-1)|^2 / 2
    averages v^2 = 3 A^2), the attitude covariance grows by gain^2 v^2 T I more than without
    the key (the extra white noise, Navigator._vibration), to 1e-6 of that; the vibration
    itself integrates to nothing (the attitude is that of the run without it to 1e-9 rad).
    With scale-factor states (the covariance's general path) as without (its diagonal one)."""
    from ins_gnss.initialization import find_start
    from ins_gnss.navigator import Navigator
    from ins_gnss.units import DEG, DEG_PER_ROOT_HOUR
    from support.scenarios import as_inputs
    result = simulate.simulate(profile="stationary", duration=30.0, imu_rate=100.0,
                               gnss_rate=1.0, imu_errors="perfect", seed=3)
    imu, gnss, config = as_inputs(result)
    config = config.with_values({"imu": {"gyro_scale_factor_std": scale_factor_ppm}})
    A, gain = 0.01, 2e-3                    # rad/s, sqrt(s)
    dt = float(np.median(np.diff(imu.time)))
    start = find_start(config, imu, gnss)   # the alignment on the data without the vibration
    k = start.first_imu                     # (its sample may be cut at the start: not vibrated)
    stop = k + 1 + 2000                     # then 20 s of the pattern: whole periods
    sign = np.zeros(len(imu.time))
    sign[k + 1:] = np.array([1.0, -1.0, -1.0, 1.0])[np.arange(len(imu.time) - k - 1) % 4]
    vibrated = imu.dtheta_b + (sign * A * dt)[:, None]

    def run(g, increments):
        cfg = config.with_values(         # g sqrt(s) as deg/sqrt(h) per deg/s
            {"imu": {"gyro_arw_per_vibration": g * DEG / DEG_PER_ROOT_HOUR}})
        nav = Navigator(cfg, start.initial, frame=start.frame,
                        previous_imu_time=start.previous_imu_time)
        nav.push_imu_array(imu.time[k:stop], increments[k:stop], imu.dv_b[k:stop])
        return nav

    P_off = run(0.0, vibrated).covariance[0:3, 0:3]
    on = run(gain, vibrated)
    step = np.diff(sign[k:stop]) * A                  # each sample's rate change per axis
    expected = gain ** 2 * np.sum(3.0 * step ** 2 / 2.0) * dt
    assert abs(expected / (gain ** 2 * 3.0 * A ** 2 * 20.0) - 1.0) < 1e-3      # v^2 = 3 A^2
    np.testing.assert_allclose(on.covariance[0:3, 0:3] - P_off, expected * np.eye(3), rtol=0,
                               atol=1e-6 * expected)
    still = run(gain, imu.dtheta_b)
    assert np.abs(on.state.C_b_t @ still.state.C_b_t.T - np.eye(3)).max() < 1e-9
