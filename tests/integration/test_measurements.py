"""The measurement seam: a kind of measurement defined outside the package, with an
augmented state of its own, fused through Navigator.push_measurement without editing the engine.

The toy barometer measures the IMU's ellipsoidal height plus a constant bias b (a random
constant state, error_model.AugmentedState):  z = h(r_tb_t) + b + noise. With h = -d (down at the
current position), dh/dr_tb_t = -C_t^n[2, :] and dz/db = 1, so H = [..., -C_t^n[2], ..., 1].
"""
from dataclasses import dataclass

import numpy as np
import pytest

from ins_gnss import simulate
from ins_gnss.error_model import AugmentedState
from ins_gnss.initialization import find_start
from ins_gnss.measurements import ImuContext, Measurement
from ins_gnss.navigator import Navigator
from ins_gnss.pipeline import observations

from support.error_model_oracles import discretize_van_loan
from support.scenarios import as_inputs

BARO_BIAS = 3.0          # m, the barometer's true offset
BARO_SIGMA = 0.3         # m
BARO_RATE_DIVIDER = 20   # one barometer reading per 20 IMU samples (5 Hz at 100 Hz)


@dataclass(frozen=True)
class Barometer:
    """A user's measurement class: time (s), measured height (m), 1-sigma (m)."""
    time: float
    height: float
    sigma: float
    kind = "barometer"

    def innovation(self, state, imu: ImuContext):
        layout = imu.layout
        lat, lon, h = imu.frame.to_geodetic(state.r_tb_t)
        bias = state.aux["baro_bias"][0]
        dz = np.array([self.height - (float(h) + bias)])
        H = np.zeros((1, layout.n))
        H[0, layout["r"]] = -imu.frame.C_t_n(float(lat), float(lon))[2]
        H[0, layout["baro_bias"]] = 1.0
        return dz, H, np.array([[self.sigma ** 2]])


def test_the_toy_barometer_is_a_measurement(frame):
    """Its innovation is the measured height minus the estimate's height plus bias: zero for a
    reading of exactly that, -1 m for the estimate 1 m higher (1 m up in the tangential frame),
    -0.5 m for the bias 0.5 m larger; R is sigma^2. It satisfies the Measurement protocol that
    push_measurement takes, and a class without innovation() does not."""
    from ins_gnss.error_model import StateLayout
    from ins_gnss.strapdown import NavState
    layout = StateLayout(augmented=(AugmentedState("baro_bias", 1, sigma=5.0),))
    r = np.array([300.0, -200.0, -50.0])
    est = NavState(0.0, np.eye(3), np.zeros(3), r, aux={"baro_bias": np.array([1.2])})
    imu = ImuContext(0.0, est.C_b_t, np.zeros(3), np.zeros(3), frame.omega_ie_t, frame, layout)
    height = float(frame.to_geodetic(r)[2])
    assert height == pytest.approx(40.0 + 50.0, abs=0.05)      # 50 m above the frame's origin
    reading = Barometer(0.0, height + 1.2, 0.4)
    dz, H, R = reading.innovation(est, imu)
    assert dz.shape == (1,) and H.shape == (1, layout.n) and R.shape == (1, 1)
    assert dz[0] == pytest.approx(0.0, abs=1e-9) and R[0, 0] == pytest.approx(0.16)
    up = NavState(0.0, np.eye(3), np.zeros(3), r - np.array([0.0, 0.0, 1.0]),
                  aux={"baro_bias": np.array([1.2])})
    assert reading.innovation(up, imu)[0][0] == pytest.approx(-1.0, abs=1e-4)
    biased = NavState(0.0, np.eye(3), np.zeros(3), r, aux={"baro_bias": np.array([1.7])})
    assert reading.innovation(biased, imu)[0][0] == pytest.approx(-0.5, abs=1e-9)
    assert isinstance(reading, Measurement)

    @dataclass(frozen=True)
    class NoModel:
        time: float
        kind = "no_model"

    assert not isinstance(NoModel(0.0), Measurement)


def test_height_jacobian_against_finite_differences(frame):
    """H of the barometer equals central differences of its innovation (truth minus estimate)."""
    from ins_gnss.error_model import StateLayout
    from ins_gnss.strapdown import NavState
    layout = StateLayout(augmented=(AugmentedState("baro_bias", 1, sigma=5.0),))
    est = NavState(0.0, np.eye(3), np.zeros(3), np.array([300.0, -200.0, -50.0]),
                   aux={"baro_bias": np.array([1.2])})
    imu = ImuContext(0.0, est.C_b_t, np.zeros(3), np.zeros(3), frame.omega_ie_t, frame, layout)
    z = Barometer(0.0, 0.0, 1.0)
    _, H, _ = z.innovation(est, imu)
    for j, h in [(6, 1.0), (7, 1.0), (8, 1.0), (15, 0.1)]:
        dx = np.zeros(layout.n)
        dx[j] = h
        plus, minus = est.corrected(dx, layout), est.corrected(-dx, layout)
        # dz = z - h(x^): for truth x = x^ + dx the measurement z moves by H dx
        numeric = (z.innovation(minus, imu)[0] - z.innovation(plus, imu)[0]) / 2.0
        np.testing.assert_allclose(numeric, H @ dx, rtol=1e-6, atol=1e-9)


@pytest.fixture(scope="module")
def scenario():
    result = simulate.simulate(profile="car", duration=180.0, imu_rate=100.0, gnss_rate=1.0,
                               imu_errors="mems", gnss_sigma_h=1.5, gnss_sigma_v=8.0,
                               gnss_sigma_vel=0.1, perturb_initial=True, seed=41)
    return result


def run(result, with_barometer):
    imu, gnss, config = as_inputs(result)
    start = find_start(config, imu, gnss)
    states = (AugmentedState("baro_bias", 1, sigma=10.0),) if with_barometer else ()
    nav = Navigator(config, start.initial, frame=start.frame,
                    previous_imu_time=start.previous_imu_time, record=True, states=states)
    rng = np.random.default_rng(7)
    truth = result.truth
    for obs in observations(config, gnss, range(start.next_fix, len(gnss))):
        nav.push_gnss(obs)
    if with_barometer:
        for k in range(start.first_imu, len(truth.time), BARO_RATE_DIVIDER):
            h = truth.states.height[k] + BARO_BIAS + BARO_SIGMA * rng.standard_normal()
            nav.push_measurement(Barometer(float(truth.time[k]), float(h), BARO_SIGMA))
    j = start.first_imu
    nav.push_imu_array(imu.time[j:], imu.dtheta_b[j:], imu.dv_b[j:])
    nav.finish()
    sol = nav.take_solution()
    k = np.searchsorted(truth.time, sol["time"] - 1e-9)
    height_error = sol["height"] - truth.states.height[k]
    return nav, height_error


@pytest.mark.slow
def test_a_barometer_from_outside_the_package_is_fused(scenario):
    """Fixes with 8 m vertical noise, plus a 5 Hz barometer (0.3 m noise, 3 m unknown bias): the
    barometer readings are applied and gated like fixes, its bias state converges to the truth
    within 3 sigma, and the height error after 60 s is less than half that of GNSS alone."""
    nav_gnss, err_gnss = run(scenario, with_barometer=False)
    nav, err = run(scenario, with_barometer=True)
    baro = [u for u in nav.updates if u.kind == "barometer"]
    assert len(baro) > 800 and np.mean([u.accepted for u in baro]) > 0.99
    layout = nav.layout
    bias, sigma = nav.state.aux["baro_bias"][0], np.sqrt(nav.covariance[layout["baro_bias"], layout["baro_bias"]][0, 0])
    assert abs(bias - BARO_BIAS) < 3 * sigma and sigma < 2.0, (bias, sigma)
    late = slice(6000, None)
    rms = lambda e: float(np.sqrt(np.mean(e[late] ** 2)))
    assert rms(err) < 0.5 * rms(err_gnss), (rms(err), rms(err_gnss))


def test_an_augmented_gauss_markov_state_decays_between_updates(frame):
    """An augmented Gauss-Markov state's nominal value decays as exp(-dt/tau) and its variance
    relaxes to sigma^2 without measurements (the engine's F and Q for the block)."""
    from ins_gnss import error_model as em
    block = AugmentedState("drift", 2, sigma=(0.5, 2.0), tau=30.0)
    layout = em.StateLayout(augmented=(block,))
    assert layout.n == 17 and layout["drift"] == slice(15, 17)
    F = em.system_matrices(layout, np.eye(3)[None], np.array([[0, 0, -9.8]]), frame.omega_ie_t,
                           np.zeros((3, 3)))[0]
    G = em.noise_matrices(layout, np.eye(3)[None])[0]
    q = np.concatenate([np.zeros(12), block.psd])
    Phi, Q = discretize_van_loan(F, G, q, 300.0)
    sl = layout["drift"]
    np.testing.assert_allclose(np.diag(Phi[sl, sl]), np.exp(-10.0))
    np.testing.assert_allclose(np.diag(Q[sl, sl]), np.array([0.25, 4.0]) * (1 - np.exp(-20.0)),
                               rtol=1e-9)
