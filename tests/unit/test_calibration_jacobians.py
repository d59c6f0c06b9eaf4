"""The lever-arm and clock-offset states of the GNSS measurements: H against the numerical
Jacobian of the measurement model (the lever arm exactly; the clock offset on a track of constant
acceleration, where r(t - tau) is known in closed form), and a layout without them leaves the
innovation as it was."""
import numpy as np
import pytest

from ins_gnss import frames
from ins_gnss.error_model import StateLayout
from ins_gnss.measurements import ImuContext
from ins_gnss.measurements.calibration import LEVER_ARM, TIME_OFFSET, calibration_states
from ins_gnss.measurements.gnss import GnssPosition, GnssVelocity, antenna_velocity
from ins_gnss.strapdown import NavState

LEVER = np.array([0.8, -0.3, -1.2])            # m, the configured lever arm


def _setup(frame, aux_lever=(0.0, 0.0, 0.0), aux_tau=0.0, states=None):
    layout = StateLayout(augmented=states or calibration_states((0.1, 0.1, 0.1), 0.05))
    C = frames.euler_to_dcm(0.05, -0.03, 1.1)
    state = NavState(0.0, C, np.array([12.0, -4.0, 0.3]), np.array([100.0, 50.0, -10.0]),
                     aux={LEVER_ARM: np.array(aux_lever, float),
                          TIME_OFFSET: np.array([aux_tau])})
    f_ib_b = C.T @ np.array([0.8, 1.5, 0.0]) - C.T @ frame.gravity_t(state.r_tb_t)
    imu = ImuContext(0.0, C, np.array([0.01, -0.02, 0.3]), f_ib_b, frame.omega_ie_t, frame,
                     layout)
    return layout, state, imu


def _antenna(state, imu, lever):
    return (state.r_tb_t + state.C_b_t @ lever,
            antenna_velocity(state, lever, imu.omega_ib_b, imu.omega_ie_t))


def test_lever_arm_columns_are_the_jacobian(frame):
    layout, state, imu = _setup(frame, aux_lever=(0.02, -0.01, 0.03))
    dl = np.array([0.03, -0.05, 0.04])
    r_true, v_true = _antenna(state, imu, LEVER + state.aux[LEVER_ARM] + dl)
    dx = np.zeros(layout.n)
    dx[layout[LEVER_ARM]] = dl
    for m in (GnssPosition(0.0, r_true, np.eye(3), LEVER), GnssVelocity(0.0, v_true, np.eye(3), LEVER)):
        dz, H, _ = m.innovation(state, imu)
        np.testing.assert_allclose(dz, H[:, :layout.n] @ dx[:H.shape[1]], atol=1e-12, rtol=1e-9)


def test_clock_offset_column_on_a_track_of_constant_acceleration(frame):
    """The antenna at t - tau on r(t) = r0 + v0 t + a t^2 / 2, with a the model's a_tb_t: dz
    equals H dtau up to the second-order a tau^2 / 2 (2.5 mm at 0.05 s)."""
    tau_hat, tau_true = 0.01, 0.05
    layout, state, imu = _setup(frame, aux_tau=tau_hat)
    a = (state.C_b_t @ imu.f_ib_b + frame.gravity_t(state.r_tb_t)
         - 2.0 * np.cross(frame.omega_ie_t, state.v_tb_t))
    r0, v0 = _antenna(state, imu, LEVER)
    r_meas = r0 - v0 * tau_true + 0.5 * a * tau_true ** 2
    v_meas = v0 - a * tau_true
    dx = np.zeros(layout.n)
    dx[layout[TIME_OFFSET]] = tau_true - tau_hat
    dz, H, _ = GnssPosition(0.0, r_meas, np.eye(3), LEVER).innovation(state, imu)
    np.testing.assert_allclose(dz, H @ dx, atol=0.6 * np.abs(a).max() * tau_true ** 2)
    assert np.abs(dz).max() > 0.4                  # the 40 ms at 12.7 m/s is seen
    dz, H, _ = GnssVelocity(0.0, v_meas, np.eye(3), LEVER).innovation(state, imu)
    np.testing.assert_allclose(dz, H @ dx, atol=1e-9)


def test_without_calibration_states_nothing_changes(frame):
    _, state, imu = _setup(frame)
    plain = imu._replace(layout=StateLayout())
    r, v = _antenna(state, imu, LEVER)
    for m in (GnssPosition(0.0, r + 0.3, np.eye(3), LEVER), GnssVelocity(0.0, v + 0.1, np.eye(3), LEVER)):
        dz, H, _ = m.innovation(state, plain)
        assert H.shape[1] <= 15 and np.allclose(dz, 0.3 if m.kind == "gnss_position" else 0.1)


@pytest.mark.parametrize("lever_std, tau_std, names", [
    (None, None, []), ((0.1, 0.1, 0.0), None, [LEVER_ARM]), (None, 0.02, [TIME_OFFSET]),
    ((0.0, 0.0, 0.0), 0.0, [])])
def test_calibration_states_follow_the_config(lever_std, tau_std, names):
    assert [s.name for s in calibration_states(lever_std, tau_std)] == names


def test_velocity_rates_are_the_fixes_own_accelerations():
    """On v(t) = v0 + a t + j t^2 / 2 the central difference is exact for a and j = 0 and
    second order otherwise; an end or a gap past MAX_RATE_SPAN takes the one-sided slope; a
    fix with no neighbour within it is NaN; one fix gives None."""
    from ins_gnss.measurements.gnss import MAX_RATE_SPAN, velocity_rates
    a = np.array([0.5, -1.0, 0.2])
    t = np.array([0.0, 1.0, 2.0, 3.0, 3.0 + MAX_RATE_SPAN + 1.0, 20.0, 21.0])
    v = np.array([1.0, 2.0, 3.0]) + t[:, None] * a
    rates = velocity_rates(t, v)
    np.testing.assert_allclose(rates[[0, 1, 2, 3, 5, 6]], np.tile(a, (6, 1)), atol=1e-12)
    assert np.all(np.isnan(rates[4]))                   # 3.5 s and more from both neighbours
    jerk = np.array([0.0, 0.3, 0.0])
    v2 = v + 0.5 * t[:, None] ** 2 * jerk
    rates2 = velocity_rates(t, v2)
    np.testing.assert_allclose(rates2[1], a + jerk * t[1], atol=1e-12)   # central: exact
    assert abs(rates2[0][1] - (a[1] + jerk[1] * t[0])) > 0.1              # one-sided: lags
    assert velocity_rates(t[:1], v[:1]) is None
