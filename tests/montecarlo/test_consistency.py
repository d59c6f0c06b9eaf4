"""Monte-Carlo consistency: the covariance tells the truth.

20 seeded independent runs of a simulated MEMS car drive. At every fix epoch the 15-state error
(truth minus estimate) and the filter's P give a NEES; its average over the runs must lie inside
the two-sided 99 % chi-square interval on >= 90 % of epochs, for all 15 states and for the six
bias states alone. The same test fails when Q or R is mis-scaled by 4x. With the optional
scale-factor states switched on (a 3000 ppm prior; the truth's scale factors are zero, which the
prior covers) the 21-state NEES must pass the same test.

Correlated errors: 12 drives whose fixes have a time-correlated error (60 % of the variance, 30 s) and
whose IMU has 1000 ppm scale factors and 3 mrad misalignment, with the true figures in the
config (as `ins-gnss simulate` writes them): the navigation and bias states' NEES passes the
same test (misalignment estimated, or as consider states), and fails when the filter ignores
the correlation or the misalignment; the 12 estimated misalignment states' own NEES at the end
of the runs is inside its chi-square interval, and outside it with a 3x too small prior.

The consumer robot: 12 runs with turns in place, 5000 ppm gyro scale factors and 3 mrad
misalignment: the attitude, yaw and 15-state NEES pass, and the attitude's fails when the
model leaves the scale factors and misalignment out.

[imu] gyro_arw_per_vibration: 12 drives whose gyro, for the last 100 s, vibrates (a rate that
alternates sign sample by sample, which the gyro reads and the vehicle does not do) and has
extra white noise in proportion: the NEES passes with the key at the truth's figure and fails
at 0.
"""
import math
from dataclasses import replace

import numpy as np
import pytest

from ins_gnss import consistency, simulate, smoother
from ins_gnss.initialization import find_start
from ins_gnss.navigator import Navigator
from ins_gnss.pipeline import observations
from ins_gnss.units import DEG, DEG_PER_ROOT_HOUR

from support.scenarios import as_inputs

RUNS = 20
SCENARIO = dict(profile="car", duration=240.0, imu_rate=50.0, gnss_rate=1.0, imu_errors="mems",
                gnss_sigma_h=1.5, gnss_sigma_v=1.5, gnss_sigma_vel=0.1, perturb_initial=True,
                align_gnss=True)


SCALE_FACTOR_PRIOR = 3000.0      # ppm: 1-sigma of the optional scale-factor states


def run_errors(result, q_scale=1.0, r_scale=1.0, scale_factor_std=0.0, configure=None,
               covariance_interval=1.0, smooth=False):
    """(times, dx (m, n), P (m, n, n)) at every fix after the start, Q and R scaled; n = 15,
    or 21 with scale-factor states of prior 1-sigma scale_factor_std (ppm; None: the
    scenario config's); configure(config) -> config changes the model further. With smooth,
    also the smoothed solution's (dx, P) there: (times, dx, P, dx_s, P_s)."""
    imu, gnss, config = as_inputs(result)
    figures, root_q = config.toml["imu"], math.sqrt(q_scale)      # Q x q_scale: sigmas x root_q
    sf = {} if scale_factor_std is None else dict(accel_scale_factor_std=scale_factor_std,
                                                 gyro_scale_factor_std=scale_factor_std)
    # P propagated once per fix interval by default: shown not to change accuracy
    # (test_navigation.py), and 10x cheaper
    config = config.with_values({"filter": {"covariance_interval": covariance_interval},
                                 "imu": dict({k: figures[k] * root_q for k in (
                                     "gyro_arw", "accel_vrw", "gyro_bias_instability",
                                     "accel_bias_instability")}, **sf)})
    if configure is not None:
        config = configure(config)
    start = find_start(config, imu, gnss)
    store = smoother.EpochStore() if smooth else None
    nav = Navigator(config, start.initial, frame=start.frame,
                    previous_imu_time=start.previous_imu_time, epoch_log=store)
    truth, states = result.truth, result.truth.states
    times, dxs, Ps, nominal, true = [], [], [], [], []
    first = start.first_imu
    for obs in observations(config, gnss, range(start.next_fix, len(gnss))):
        obs = replace(obs, sigma_ned=obs.sigma_ned * np.sqrt(r_scale),
                      sigma_velocity_ned=obs.sigma_velocity_ned * np.sqrt(r_scale))
        last = int(np.searchsorted(imu.time, obs.time + 1e-9))
        nav.push_gnss(obs)
        nav.push_imu_array(imu.time[first:last], imu.dtheta_b[first:last], imu.dv_b[first:last])
        nav.flush()
        first = last
        k = int(np.searchsorted(truth.time, nav.state.time - 1e-9))
        assert abs(truth.time[k] - nav.state.time) < 1e-6
        real = result.imu_realization
        true.append((states.C_b_t[k], states.v_tb_t[k], states.r_tb_t[k], truth.accel_bias[k],
                     truth.gyro_bias[k]))
        dx = consistency.error_state(*true[-1], nav.state, nav.n_states, np.diag(real.M_a),
                                     np.diag(real.M_g))
        times.append(nav.state.time)
        nominal.append(nav.state)
        dxs.append(dx)
        Ps.append(nav.covariance)
    forward = np.array(times), np.array(dxs), np.array(Ps)
    if not smooth:
        return forward
    with store:
        nav.finish()
        c = store.smoothed_commits()
    # the fix epochs' commit points: the last one at each fix time (after its update)
    k = np.searchsorted(c["time"], np.array(times) + 1e-9) - 1
    assert np.allclose(c["time"][k], times, rtol=0, atol=1e-9)
    dx_s = [consistency.error_state(*tr, state.corrected(c["dx_post"][i], nav.layout),
                                    nav.n_states, np.diag(real.M_a), np.diag(real.M_g))
            for tr, state, i in zip(true, nominal, k)]
    return forward + (np.array(dx_s), c["P"][k])


@pytest.fixture(scope="module")
def scenarios():
    return [simulate.simulate(seed=100 + k, **SCENARIO) for k in range(RUNS)]


def fraction_inside_bounds(scenarios, q_scale=1.0, r_scale=1.0, states=slice(0, 15),
                           scale_factor_std=0.0, configure=None, covariance_interval=1.0):
    return nees_inside_bounds([run_errors(result, q_scale, r_scale, scale_factor_std, configure,
                                          covariance_interval)[1:3] for result in scenarios],
                              states)


def nees_inside_bounds(runs, states=slice(0, 15)):
    """(fraction of epochs whose run-average NEES is inside the 99 % chi-square interval, the
    average NEES, the interval) of runs [(dx (m, n), P (m, n, n))], over the states given."""
    nees = []
    for dx, P in runs:
        d, Pb = dx[:, states], P[:, states, states]
        nees.append(np.einsum("ni,ni->n", d, np.linalg.solve(Pb, d[..., None])[..., 0]))
    dof = d.shape[1]
    average = np.mean(nees, axis=0)
    low, high = consistency.average_nees_bounds(dof, len(runs), 0.99)
    return np.mean((average >= low) & (average <= high)), average, (low, high)


@pytest.fixture(scope="module")
def smoothed_runs(scenarios):
    """Each scenario's forward and smoothed errors (one run each, shared by the tests)."""
    return [run_errors(result, smooth=True) for result in scenarios]


@pytest.mark.slow
def test_monte_carlo_nees_inside_chi_square_bounds(smoothed_runs):
    forward = [run[1:3] for run in smoothed_runs]
    inside, average, bounds = nees_inside_bounds(forward)
    assert inside >= 0.90, (inside, bounds, average.mean())
    inside_bias, avg_b, bounds_b = nees_inside_bounds(forward, states=slice(9, 15))
    assert inside_bias >= 0.90, (inside_bias, bounds_b, avg_b.mean())


@pytest.mark.parametrize("states", [slice(0, 15), slice(0, 3), slice(3, 6), slice(6, 9),
                                    slice(9, 15)], ids=["all", "psi", "v", "r", "biases"])
def test_monte_carlo_nees_of_the_smoothed_solution(smoothed_runs, states):
    """The smoother's covariance is honest too: the run-average NEES of the smoothed
    error state with the smoothed P lies inside the 99 % chi-square interval on >= 90 % of the
    fix epochs, for all 15 states and for each block; and the smoothed position is more accurate
    than the forward one (measured: 0.23 against 0.39 m RMS per horizontal axis)."""
    smoothed = [run[3:5] for run in smoothed_runs]
    inside, average, bounds = nees_inside_bounds(smoothed, states)
    assert inside >= 0.90, (inside, bounds, average.mean())
    rms = lambda k: np.sqrt(np.mean([np.mean(run[k][:, 6:8] ** 2) for run in smoothed_runs]))
    assert rms(3) < 0.75 * rms(1), (rms(3), rms(1))


@pytest.fixture(scope="module")
def scale_factor_scenarios():
    """The same drives with 3000 ppm scale factors drawn per axis (the 21-state prior)."""
    errors = simulate.ImuErrorModel.preset("mems", gyro_scale_factor=SCALE_FACTOR_PRIOR,
                                           accel_scale_factor=SCALE_FACTOR_PRIOR)
    return [simulate.simulate(seed=100 + k, **dict(SCENARIO, imu_errors=errors))
            for k in range(RUNS)]


@pytest.mark.slow
def test_monte_carlo_nees_with_scale_factor_states(scenarios, scale_factor_scenarios):
    """Scale-factor states on (21 states, prior 3000 ppm). With zero true scale factors (the
    default scenarios) the 15 navigation and bias states stay consistent, and the scale-factor
    states are not optimistic (their NEES is below chi-square: zero is well inside the prior);
    with true scale factors drawn from the prior all 21 states pass the chi-square test."""
    inside, average, bounds = fraction_inside_bounds(scenarios, states=slice(0, 15),
                                                     scale_factor_std=SCALE_FACTOR_PRIOR)
    assert inside >= 0.90, (inside, bounds, average.mean())
    _, avg_sf, bounds_sf = fraction_inside_bounds(scenarios, states=slice(15, 21),
                                                  scale_factor_std=SCALE_FACTOR_PRIOR)
    assert np.mean(avg_sf <= bounds_sf[1]) >= 0.99, (bounds_sf, avg_sf.mean())
    inside, average, bounds = fraction_inside_bounds(scale_factor_scenarios, states=slice(0, 21),
                                                     scale_factor_std=SCALE_FACTOR_PRIOR)
    assert inside >= 0.90, (inside, bounds, average.mean())
    inside, average, bounds = fraction_inside_bounds(scale_factor_scenarios, states=slice(15, 21),
                                                     scale_factor_std=SCALE_FACTOR_PRIOR)
    assert inside >= 0.90, (inside, bounds, average.mean())


@pytest.mark.slow
@pytest.mark.parametrize("q_scale, r_scale", [(4.0, 1.0), (1.0, 4.0), (0.25, 1.0), (1.0, 0.25)])
def test_monte_carlo_nees_catches_mis_scaled_noise(scenarios, q_scale, r_scale):
    """The NEES test's power: a filter given mis-scaled figures, and told to keep them
    ([gnss] adaptive_noise = false: the default learns the scales, which the fixes' sigma x4
    it does well enough to pass), fails it."""
    inside, average, bounds = fraction_inside_bounds(
        scenarios, q_scale, r_scale,
        configure=lambda c: c.with_values({"gnss": {"adaptive_noise": False}}))
    assert inside < 0.90, (inside, bounds, average.mean())


LONG_RUNS = 16
LONG_TAU = 60.0           # s: bias correlation time of the long Monte-Carlo runs


@pytest.fixture(scope="module")
def long_scenarios():
    """Drives longer than 3 bias correlation times (200 s > 3 x 60 s): the in-run bias part
    has decorrelated three times over, the turn-on part not at all."""
    errors = simulate.ImuErrorModel.preset("mems", bias_corr_time=LONG_TAU)
    return [simulate.simulate(seed=300 + k, **dict(SCENARIO, imu_errors=errors, duration=200.0,
                                                   imu_rate=25.0)) for k in range(LONG_RUNS)]


@pytest.mark.slow
def test_monte_carlo_nees_over_three_bias_correlation_times(long_scenarios):
    """At the default covariance_interval (0.1 s), over 3.3 bias correlation times: the average
    15-state NEES inside the 99 % bounds on >= 90 % of the fixes, and the biases' own NEES
    never above its upper bound (the random-walk bias model is never optimistic)."""
    from ins_gnss.config import load_config
    interval = load_config().filter.covariance_interval
    inside, average, bounds = fraction_inside_bounds(long_scenarios, covariance_interval=interval)
    assert inside >= 0.90, (inside, bounds, average.mean())
    _, avg_b, bounds_b = fraction_inside_bounds(long_scenarios, states=slice(9, 15),
                                                covariance_interval=interval)
    assert np.mean(avg_b <= bounds_b[1]) >= 0.99, (bounds_b, avg_b.mean())


RUNS_HONEST = 12
HONEST = dict(SCENARIO, duration=150.0, imu_rate=20.0, gnss_rate=2.0, gnss_correlation_time=30.0,
              gnss_correlated_fraction=0.6)


def seeded_runs(scenario, runs, first_seed, grade, **imu_terms):
    """`runs` simulations of scenario (seeds from first_seed), the IMU of that grade with the
    terms given (simulate.ImuErrorModel.preset)."""
    errors = simulate.ImuErrorModel.preset(grade, **imu_terms)
    return [simulate.simulate(seed=first_seed + k, **dict(scenario, imu_errors=errors))
            for k in range(runs)]


@pytest.fixture(scope="module")
def honest_scenarios():
    """Correlated GNSS error, scale factors and misalignment, the true figures in the config."""
    return seeded_runs(HONEST, RUNS_HONEST, 300, "mems", gyro_scale_factor=1000.0,
                       accel_scale_factor=1000.0, gyro_misalignment=3.0, accel_misalignment=3.0)


def ignore_correlation(config):
    return config.with_values({"gnss": {"correlation_time": 0.0, "correlated_fraction": 0.0}})


def ignore_misalignment(config):
    return config.with_values({"imu": {"accel_misalignment_std": 0.0,
                                       "gyro_misalignment_std": 0.0}})


def consider_misalignment(config):
    return config.with_values({"imu": {"estimate_misalignment": False}})


@pytest.mark.slow
@pytest.mark.parametrize("configure", [None, consider_misalignment])
def test_monte_carlo_nees_with_correlated_gnss_and_misalignment(honest_scenarios, configure):
    """With the true figures in the config, the 15 navigation and bias states' NEES is inside
    its 99 % chi-square interval on >= 90 % of epochs: misalignment estimated (the default) or
    as Schmidt-consider states."""
    config = as_inputs(honest_scenarios[0])[2]
    assert config.gnss.correlation_time == 30.0 and config.gnss.correlated_fraction == 0.6
    assert config.imu.gyro_misalignment_std == pytest.approx(3e-3)
    assert config.imu.estimate_misalignment
    inside, average, bounds = fraction_inside_bounds(honest_scenarios, scale_factor_std=None,
                                                     configure=configure)
    assert inside >= 0.90, (inside, bounds, average.mean())


def misalignment_nees(result, configure=None):
    """NEES of the 12 estimated misalignment states (truth M_a, M_g minus the nominal M^) at the
    end of one run, with their block of P."""
    from ins_gnss import error_model as em
    from ins_gnss.pipeline import navigate
    imu, gnss, config = as_inputs(result)
    if configure is not None:
        config = configure(config)
    nav = navigate(config, imu, gnss, sink=lambda block: None).navigator
    real = result.imu_realization
    truth = np.array([M[i, j] for M in (real.M_a, real.M_g) for i, j in em.OFF_DIAGONAL])
    state = nav.state
    error = truth - np.concatenate([state.m_a, state.m_g])
    block = np.r_[nav.layout["m_a"], nav.layout["m_g"]]
    return float(error @ np.linalg.solve(nav.filter.P[np.ix_(block, block)], error))


@pytest.mark.slow
def test_estimated_misalignment_states_are_consistent(honest_scenarios):
    """The misalignment states themselves: their average NEES over the runs (12 states, at the
    end of each run) is inside its 99 % chi-square interval [8.7, 16.0] with the true prior
    (measured 12.0), and outside it when the config's prior is 3x too small (measured 94)."""
    low, high = consistency.average_nees_bounds(12, len(honest_scenarios), 0.99)
    honest = np.mean([misalignment_nees(r) for r in honest_scenarios])
    assert low <= honest <= high, (honest, low, high)

    def tight_prior(config):
        return config.with_values({"imu": {"accel_misalignment_std": 1000.0,      # ppm
                                           "gyro_misalignment_std": 1000.0}})
    tight = np.mean([misalignment_nees(r, tight_prior) for r in honest_scenarios])
    assert tight > high, (tight, high)


@pytest.mark.slow
@pytest.mark.parametrize("ignore", [ignore_correlation, ignore_misalignment])
def test_monte_carlo_nees_fails_when_the_model_ignores_them(honest_scenarios, ignore):
    inside, average, bounds = fraction_inside_bounds(honest_scenarios, scale_factor_std=None,
                                                     configure=ignore)
    assert inside < 0.90, (inside, bounds, average.mean())


RUNS_ROBOT = 12
ROBOT = dict(profile="robot", duration=260.0, imu_rate=50.0, gnss_rate=1.0, gnss_sigma_h=0.5,
             gnss_sigma_v=1.0, gnss_sigma_vel=0.05, gnss_correlation_time=30.0,
             gnss_correlated_fraction=0.5, perturb_initial=True, align_gnss=True)


@pytest.fixture(scope="module")
def robot_scenarios():
    """The consumer robot (scripts/consistency_table.py robot_consumer, shorter): turns
    in place at 55 deg/s, 5000 / 3000 ppm scale factors, 3 mrad misalignment, correlated GNSS."""
    return seeded_runs(ROBOT, RUNS_ROBOT, 400, "consumer", gyro_scale_factor=5000.0,
                       accel_scale_factor=3000.0, gyro_misalignment=3.0, accel_misalignment=3.0)


def ignore_scale_and_misalignment(config):
    return config.with_values({"imu": {"accel_scale_factor_std": 0.0,
                                       "gyro_scale_factor_std": 0.0,
                                       "accel_misalignment_std": 0.0,
                                       "gyro_misalignment_std": 0.0}})


@pytest.mark.slow
def test_monte_carlo_attitude_nees_of_the_consumer_robot(robot_scenarios):
    """The robot's attitude sigma is honest with the true figures in the config: the run-average
    NEES of the attitude (3 states), of the yaw alone and of the 15 states is inside its 99 %
    interval on >= 90 % of the fixes (measured 100 %, 100 %, 97 %); with the scale factors and
    misalignment left out of the model the attitude's is on 13 % (NEES 50 against 3), while the
    yaw's stays inside: they are not what limits the robot's yaw (docs/validation.md, "Honest σ")."""
    honest = [run_errors(r, scale_factor_std=None)[1:3] for r in robot_scenarios]
    for states in (slice(0, 3), slice(2, 3), slice(0, 15)):
        inside, average, bounds = nees_inside_bounds(honest, states)
        assert inside >= 0.90, (states, inside, bounds, average.mean())
    ignored = [run_errors(r, scale_factor_std=None, configure=ignore_scale_and_misalignment)[1:3]
               for r in robot_scenarios]
    inside, average, bounds = nees_inside_bounds(ignored, slice(0, 3))
    assert inside < 0.90, (inside, bounds, average.mean())
    assert nees_inside_bounds(ignored, slice(2, 3))[0] >= 0.90


RUNS_LATENCY = 12
LATENCY = 0.3                  # s
LATENCY_SCENARIO = dict(SCENARIO, duration=150.0, imu_rate=20.0, gnss_rate=2.0)


def lagged_velocities(result, latency):
    """The scenario with every fix's velocity replaced by the antenna velocity `latency` s
    earlier (the truth's, interpolated from its 20 Hz epochs, plus the fix's own noise)."""
    truth = result.truth
    _, v_ta_t = simulate.antenna_states(truth.states, result.lever_arm_b)
    g = result.gnss
    then, now = (np.column_stack([np.interp(g.time - dt, truth.time, v_ta_t[:, j])
                                  for j in range(3)]) for dt in (latency, 0.0))
    lat, lon, _ = result.frame.to_geodetic(g.r_ta_t)
    C_t_n = result.frame.C_t_n_many(lat, lon)
    shift_n = np.einsum("kij,kj->ki", C_t_n, then - now)
    return replace(result, gnss=replace(g, vel_ned=g.vel_ned + shift_n))


@pytest.fixture(scope="module")
def lagged_scenarios():
    return [lagged_velocities(simulate.simulate(seed=500 + k, **LATENCY_SCENARIO), LATENCY)
            for k in range(RUNS_LATENCY)]


@pytest.mark.slow
@pytest.mark.parametrize("latency, passes", [(LATENCY, True), (0.0, False)])
def test_monte_carlo_nees_with_gnss_velocity_latency(lagged_scenarios, latency, passes):
    """Velocities 0.3 s old: with velocity_latency = 0.3 the 15-state NEES is inside its 99 %
    chi-square interval on >= 90 % of epochs (measured 100 %, mean 16.1 in [11.2, 19.4]); with
    the key at 0 (the lag ignored) it is not (15 %, mean 102)."""
    inside, average, bounds = fraction_inside_bounds(
        lagged_scenarios,
        configure=lambda c: c.with_values({"gnss": {"velocity_latency": latency}}))
    assert (inside >= 0.90) == passes, (inside, bounds, average.mean())


VIBRATION_SCENARIO = dict(SCENARIO, duration=150.0)
VIBRATION_START = 50.0        # s after the start: the gyro vibrates from here to the end
VIBRATION_RATE = 0.005        # rad/s, the alternating rate's amplitude on each axis
VIBRATION_ARW_RATIO = 5.0     # the vibration's extra ARW over the preset's gyro_arw
RUNS_VIBRATION = 12


def vibrating(result, seed):
    """The scenario with the gyro vibrating after VIBRATION_START: every increment gets
    (-1)^k A dt on all three axes (the same axis each sample, so the increments commute and sum
    to zero over two samples) plus white noise of PSD (gain v)^2, v = sqrt(6) A the vibration
    Navigator measures (|omega_k - omega_(k-1)|^2 / 2 = 6 A^2). Returns (result, gain sqrt(s))."""
    imu = result.imu
    arw = result.config["imu"]["gyro_arw"] * math.pi / 180.0 / 60.0      # rad/sqrt(s)
    v = math.sqrt(3.0) * VIBRATION_RATE
    gain = VIBRATION_ARW_RATIO * arw / v
    dt = np.diff(imu.time, prepend=imu.time[0] - (imu.time[1] - imu.time[0]))
    on = imu.time - imu.time[0] >= VIBRATION_START
    sign = np.array([1.0, -1.0, -1.0, 1.0])[np.arange(len(dt)) % 4]
    rng = np.random.default_rng(seed)
    extra = (sign * VIBRATION_RATE * dt)[:, None] + rng.standard_normal((len(dt), 3)) * (
        gain * v * np.sqrt(dt))[:, None]
    dtheta_b = imu.dtheta_b + np.where(on[:, None], extra, 0.0)
    return replace(result, imu=replace(imu, dtheta_b=dtheta_b)), gain


@pytest.fixture(scope="module")
def vibrating_scenarios():
    return [vibrating(simulate.simulate(seed=700 + k, **VIBRATION_SCENARIO), 900 + k)
            for k in range(RUNS_VIBRATION)]


@pytest.mark.slow
@pytest.mark.parametrize("modelled", [True, False])
def test_monte_carlo_nees_with_gyro_vibration_noise(vibrating_scenarios, modelled):
    """A gyro whose white noise grows with its vibration: with [imu] gyro_arw_per_vibration at
    the truth's figure the 15-state NEES is inside its 99 % chi-square interval on >= 90 % of
    the epochs, and on >= 90 % of those of the vibrating part (measured 93 % and 92 %, mean 12.5
    in [11.2, 19.4]); at 0 it is not (34 % and 1 %, mean 94.7)."""
    runs = []
    for result, gain in vibrating_scenarios:
        per_vibration = gain * DEG / DEG_PER_ROOT_HOUR     # sqrt(s) -> deg/sqrt(h) per deg/s
        configure = (lambda c, g=per_vibration: c.with_values(
            {"imu": {"gyro_arw_per_vibration": g}})) if modelled else None
        runs.append(run_errors(result, configure=configure))
    times = runs[0][0]
    inside, average, (low, high) = nees_inside_bounds([r[1:3] for r in runs])
    later = times - times[0] >= VIBRATION_START
    inside_later = np.mean((average[later] >= low) & (average[later] <= high))
    assert ((inside >= 0.90) and (inside_later >= 0.90)) == modelled, (
        inside, inside_later, average[later].mean(), (low, high))
