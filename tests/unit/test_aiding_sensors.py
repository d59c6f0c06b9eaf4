"""The barometer, dual-antenna heading and magnetometer measurements: each H against the
numerical Jacobian of its own measurement model (truth perturbed from the estimate by a small
error state, the measurement made from the truth, dz compared with H dx), the standard
atmosphere against the U.S. Standard Atmosphere 1976 table, and the magnetometer's disturbance
screen."""
import math

import numpy as np
import pytest

from ins_gnss import frames
from ins_gnss.error_model import StateLayout
from ins_gnss.measurements import ImuContext
from ins_gnss.measurements.barometer import (BARO_BIAS, BarometerHeight, barometer_state,
                                             pressure_altitude)
from ins_gnss.measurements.heading import DualAntennaHeading
from ins_gnss.measurements.magnetometer import (DISTURBED_VARIANCE_FACTOR, MAG_HARD_IRON,
                                                MagneticHeading, magnetometer_state)
from ins_gnss.strapdown import NavState
from ins_gnss.units import DEG, MICRO_TESLA

# the WMM field near 45 N, 75 W at the end of 2026 (magnetic_field.FieldModel), T, local NED
FIELD_N = np.array([18.48, -4.20, 49.44]) * MICRO_TESLA


def _layout(*augmented):
    return StateLayout(augmented=augmented)


def _state(frame, attitude_deg, r=(300.0, -200.0, -50.0), bias=0.0):
    lat, lon, _ = frame.to_geodetic(np.asarray(r, float))
    C_n_t = frame.C_t_n(float(lat), float(lon)).T
    C_b_t = C_n_t @ frames.euler_to_dcm(*(np.asarray(attitude_deg) * DEG))
    return NavState(0.0, C_b_t, np.zeros(3), np.asarray(r, float),
                    aux={BARO_BIAS: np.array([bias])})


def _context(frame, state, layout):
    return ImuContext(0.0, state.C_b_t, np.zeros(3), np.zeros(3), frame.omega_ie_t, frame, layout)


def _truth(state, layout, dx):
    """The state the error dx (truth minus estimate) makes of `state`."""
    C = frames.rotation_matrix(dx[layout["psi"]]) @ state.C_b_t
    aux = {name: state.aux[name] + dx[layout[name]] for name in state.aux if name in layout}
    return NavState(0.0, C, state.v_tb_t + dx[layout["v"]], state.r_tb_t + dx[layout["r"]],
                    aux=aux)


def _check_jacobian(make, estimate, layout, frame, dx, rel=2e-3):
    """dz of the measurement made from the truth, at the estimate, against H dx."""
    truth = _truth(estimate, layout, dx)
    measurement = make(truth)
    dz, H, R = measurement.innovation(estimate, _context(frame, estimate, layout))
    predicted = H @ dx
    assert np.all(np.linalg.eigvalsh(R) > 0)
    np.testing.assert_allclose(dz, predicted, rtol=rel, atol=1e-3 * np.abs(predicted).max())
    return dz, H


def test_pressure_altitude_is_the_standard_atmosphere():
    """U.S. Standard Atmosphere 1976 (geopotential altitude, Pa): 0 m 101325, 1000 m 89874.6,
    2000 m 79495.2, 5000 m 54019.9, 11000 m 22632.1."""
    table = {0.0: 101325.0, 1000.0: 89874.6, 2000.0: 79495.2, 5000.0: 54019.9,
             11000.0: 22632.1}
    for height, pressure in table.items():
        assert pressure_altitude(pressure) == pytest.approx(height, abs=1.0)


@pytest.mark.parametrize("attitude", [(0.0, 0.0, 30.0), (5.0, -8.0, 200.0)])
def test_barometer_jacobian(frame, rng, attitude):
    layout = _layout(barometer_state(5.0, 300.0))
    estimate = _state(frame, attitude, bias=1.5)
    dx = np.zeros(layout.n)
    dx[layout["r"]] = rng.normal(0.0, 2.0, 3)
    dx[layout[BARO_BIAS]] = 0.7
    dz, H = _check_jacobian(lambda t: BarometerHeight(
        0.0, float(frame.to_geodetic(t.r_tb_t)[2]) + float(t.aux[BARO_BIAS][0]), 0.5),
        estimate, layout, frame, dx, rel=1e-4)
    assert H[0, layout[BARO_BIAS]][0] == 1.0


def test_barometer_needs_its_state(frame):
    layout = _layout()
    estimate = _state(frame, (0, 0, 0))
    with pytest.raises(ValueError, match="baro_bias"):
        BarometerHeight(0.0, 10.0, 0.5).innovation(estimate, _context(frame, estimate, layout))


def _baseline_angles(state, frame, baseline_b):
    lat, lon, _ = frame.to_geodetic(state.r_tb_t)
    b_n = frame.C_t_n(float(lat), float(lon)) @ state.C_b_t @ baseline_b
    return (math.atan2(b_n[1], b_n[0]),
            math.atan2(-b_n[2], math.hypot(b_n[0], b_n[1])))


@pytest.mark.parametrize("attitude, baseline", [((0, 0, 45), (1.0, 0.0, 0.0)),
                                                ((10, -5, 179.9), (0.3, 1.2, -0.1)),
                                                ((-3, 20, -90), (-1.0, 0.2, 0.05))])
def test_heading_jacobian(frame, rng, attitude, baseline):
    layout = _layout()
    estimate = _state(frame, attitude)
    baseline_b = np.array(baseline)
    dx = np.zeros(layout.n)
    dx[layout["psi"]] = rng.normal(0.0, 1e-3, 3)

    def make(truth):
        heading, pitch = _baseline_angles(truth, frame, baseline_b)
        return DualAntennaHeading(0.0, heading, 0.1 * DEG, baseline_b, pitch, 0.2 * DEG)

    dz, H = _check_jacobian(make, estimate, layout, frame, dx)
    assert dz.shape == (2,) and np.all(np.abs(dz) < 0.01)


@pytest.mark.parametrize("attitude, baseline", [((0, 0, 45), (1.0, 0.0, 0.0)),
                                                ((10, -5, 179.9), (0.3, 1.2, -0.1)),
                                                ((-3, 20, -90), (-1.0, 0.2, 0.05))])
def test_heading_jacobian_with_the_azimuth_state(frame, rng, attitude, baseline):
    """The baseline's azimuth error a (HEADING_AZIMUTH): the antennas' true baseline is the
    configured one turned by a about the body's z axis; H's azimuth column, with the tilt,
    matches the numerical Jacobian (level: d heading / da = 1)."""
    from ins_gnss.measurements.heading import HEADING_AZIMUTH, _rotated_z, heading_state
    layout = _layout(heading_state(5.0 * DEG))
    estimate = _state(frame, attitude)
    estimate.aux[HEADING_AZIMUTH] = np.array([3.0 * DEG])
    baseline_b = np.array(baseline)
    dx = np.zeros(layout.n)
    dx[layout["psi"]] = rng.normal(0.0, 1e-3, 3)
    dx[layout[HEADING_AZIMUTH]] = 2e-3

    def make(truth):
        true_b = _rotated_z(baseline_b, float(truth.aux[HEADING_AZIMUTH][0]))
        heading, pitch = _baseline_angles(truth, frame, true_b)
        return DualAntennaHeading(0.0, heading, 0.1 * DEG, baseline_b, pitch, 0.2 * DEG)

    dz, H = _check_jacobian(make, estimate, layout, frame, dx)
    if attitude[:2] == (0, 0):
        assert H[0, layout[HEADING_AZIMUTH]][0] == pytest.approx(1.0)
    dx[layout["psi"]] = 0.0                    # the azimuth alone moves dz by its column
    dz, H = _check_jacobian(make, estimate, layout, frame, dx)
    assert abs(dz[0]) > 1e-3


def test_heading_wraps_across_north(frame):
    """A baseline 0.1 deg west of north measured 0.1 deg east of it: dz = +0.2 deg, not -359.8."""
    layout = _layout()
    estimate = _state(frame, (0.0, 0.0, -0.1))
    reading = DualAntennaHeading(0.0, 0.1 * DEG, 0.1 * DEG)
    reading.validate()
    dz, _, _ = reading.innovation(estimate, _context(frame, estimate, layout))
    assert dz[0] == pytest.approx(0.2 * DEG, abs=2e-5)


def test_heading_refuses_a_vertical_baseline():
    with pytest.raises(ValueError, match="baseline_b"):
        DualAntennaHeading(0.0, 0.0, 0.01, np.array([0.0, 0.01, 1.0])).validate()
    with pytest.raises(ValueError, match="sigma_pitch"):
        DualAntennaHeading(0.0, 0.0, 0.01, np.array([1.0, 0.0, 0.0]), pitch=0.1).validate()


def _field_b(state, frame):
    lat, lon, _ = frame.to_geodetic(state.r_tb_t)
    C_b_n = frame.C_t_n(float(lat), float(lon)) @ state.C_b_t
    return C_b_n.T @ FIELD_N


@pytest.mark.parametrize("attitude", [(0.0, 0.0, 10.0), (15.0, -10.0, 130.0),
                                      (-20.0, 25.0, -170.0)])
def test_magnetometer_jacobian_carries_the_tilt(frame, rng, attitude):
    """The measured heading is levelled with the estimate's tilt: a tilt error moves dz, and H
    says by how much (its roll and pitch columns are not zero for a tilted body)."""
    layout = _layout()
    estimate = _state(frame, attitude)
    dx = np.zeros(layout.n)
    dx[layout["psi"]] = rng.normal(0.0, 1e-3, 3)
    dz, H = _check_jacobian(lambda t: MagneticHeading(0.0, _field_b(t, frame), 0.1e-6, FIELD_N),
                            estimate, layout, frame, dx)
    lat, lon, _ = frame.to_geodetic(estimate.r_tb_t)
    C_t_n = frame.C_t_n(float(lat), float(lon))
    roll, pitch, yaw = frames.dcm_to_euler(C_t_n @ estimate.C_b_t)
    E = frames.euler_error_jacobian(float(roll), float(pitch), float(yaw))
    H_euler = H[0, layout["psi"]] @ C_t_n.T @ E            # back to (d roll, d pitch, d yaw)
    assert H_euler[2] == pytest.approx(1.0)
    yaw_only = np.linalg.solve(E, C_t_n @ dx[layout["psi"]])[2]
    assert abs(dz[0] - yaw_only) > 0.1 * abs(dz[0] - H[0] @ dx) + 1e-5, \
        "the tilt error does not move dz: the test would not see a yaw-only H"


@pytest.mark.parametrize("attitude", [(0.0, 0.0, 10.0), (15.0, -10.0, 130.0),
                                      (-20.0, 25.0, -170.0)])
def test_magnetometer_jacobian_with_hard_iron_states(frame, rng, attitude):
    """With the MAG_HARD_IRON block the reading is the true field plus A h (h the state's true
    value, A a soft iron): H's hard-iron columns, with the tilt, match the numerical Jacobian;
    a level body's heading does not see the vertical hard iron."""
    layout = _layout(magnetometer_state(np.full(3, 20.0 * MICRO_TESLA)))
    A = np.eye(3) + rng.normal(0.0, 0.05, (3, 3))
    estimate = _state(frame, attitude)
    estimate.aux[MAG_HARD_IRON] = np.array([8.0, -5.0, 3.0]) * MICRO_TESLA
    dx = np.zeros(layout.n)
    dx[layout["psi"]] = rng.normal(0.0, 1e-3, 3)
    dx[layout[MAG_HARD_IRON]] = rng.normal(0.0, 0.02, 3) * MICRO_TESLA

    def make(truth):
        return MagneticHeading(0.0, _field_b(truth, frame) + A @ truth.aux[MAG_HARD_IRON],
                               0.1e-6, FIELD_N, soft_iron=A)

    dz, H = _check_jacobian(make, estimate, layout, frame, dx)
    columns = H[0, layout[MAG_HARD_IRON]]
    assert np.abs(columns[:2] @ np.linalg.inv(A)[:2, :2]).max() > 1e3, "no hard-iron columns"
    if attitude[:2] == (0.0, 0.0):
        assert abs((columns @ np.linalg.inv(A))[2]) < 1e-9 * np.abs(columns).max()
    # the hard iron alone moves dz by H's columns (the attitude exact)
    dx[layout["psi"]] = 0.0
    dz, H = _check_jacobian(make, estimate, layout, frame, dx)
    assert abs(dz[0]) > 1e-4


def test_magnetometer_true_heading_uses_the_declination(frame):
    """With the exact field of a body at yaw 60 deg the innovation is zero; the declination
    (-12.8 deg here) is not mistaken for a heading error."""
    layout = _layout()
    estimate = _state(frame, (0.0, 0.0, 60.0))
    reading = MagneticHeading(0.0, _field_b(estimate, frame), 0.1e-6, FIELD_N)
    dz, _, R = reading.innovation(estimate, _context(frame, estimate, layout))
    assert abs(dz[0]) < 1e-9
    assert math.sqrt(R[0, 0]) == pytest.approx(0.1e-6 / np.hypot(*FIELD_N[:2]), rel=1e-6)


def test_a_disturbed_field_is_down_weighted(frame):
    """Near steel: the magnitude 30 % high, or the dip 10 deg off: the variance grows by
    DISTURBED_VARIANCE_FACTOR, so the reading passes the gate and moves nothing."""
    layout = _layout()
    estimate = _state(frame, (2.0, 1.0, 60.0))
    clean = _field_b(estimate, frame)
    ctx = _context(frame, estimate, layout)
    base = MagneticHeading(0.0, clean, 0.1e-6, FIELD_N).innovation(estimate, ctx)[2][0, 0]
    strong = MagneticHeading(0.0, 1.3 * clean, 0.1e-6, FIELD_N)
    horizontal = np.hypot(*FIELD_N[:2])
    dip = math.atan2(FIELD_N[2], horizontal) - 10.0 * DEG
    steeper_n = np.linalg.norm(FIELD_N) * np.append(FIELD_N[:2] / horizontal * math.cos(dip),
                                                    math.sin(dip))
    lat, lon, _ = frame.to_geodetic(estimate.r_tb_t)
    C_b_n = frame.C_t_n(float(lat), float(lon)) @ estimate.C_b_t
    tilted = MagneticHeading(0.0, C_b_n.T @ steeper_n, 0.1e-6, FIELD_N)
    for reading in (strong, tilted):
        assert reading.disturbed(2.0 * DEG, 1.0 * DEG)
        assert reading.innovation(estimate, ctx)[2][0, 0] > 0.1 * DISTURBED_VARIANCE_FACTOR * base
    assert not MagneticHeading(0.0, clean, 0.1e-6, FIELD_N).disturbed(2.0 * DEG, 1.0 * DEG)


def _clock_case(frame, attitude, make):
    """The estimate (turning: omega_ib_b, moving: v_tb_t) with a TIME_OFFSET state at tau^,
    and the reading `make(state)` of the truth a clock offset tau later: the state
    propagated back by tau (C_b_t exp(-[omega_tb_b x] tau), r - v tau)."""
    from ins_gnss.measurements.calibration import calibration_states
    layout = _layout(barometer_state(2.0, 3600.0), magnetometer_state(np.full(3, 1e-6)),
                     *calibration_states(time_offset_std=0.1))
    estimate = _state(frame, attitude)
    estimate.v_tb_t[:] = (4.0, -3.0, 0.8)
    estimate.aux[MAG_HARD_IRON] = np.zeros(3)
    omega_ib_b = np.array([0.1, -0.2, 0.5])
    ctx = ImuContext(0.0, estimate.C_b_t, omega_ib_b, np.zeros(3), frame.omega_ie_t, frame,
                     layout)
    omega_tb_b = omega_ib_b - estimate.C_b_t.T @ frame.omega_ie_t

    def reading(tau):
        back = NavState(0.0, estimate.C_b_t @ frames.rotation_matrix(-omega_tb_b * tau),
                        estimate.v_tb_t.copy(), estimate.r_tb_t - estimate.v_tb_t * tau,
                        aux=estimate.aux)
        return make(back)

    return layout, estimate, ctx, reading


@pytest.mark.parametrize("kind", ["heading", "barometer", "magnetometer"])
def test_the_clock_offset_column_of_each_sensor(frame, kind):
    """A reading stamped on the GNSS clock was made at the engine's t - tau: with tau^ = 0
    and a true tau of 1 ms, dz = H_tau tau (a rate times -tau, against the reading made from
    the state propagated back); with tau^ = 20 ms and the reading made 20 ms back, dz ~ 0."""
    from ins_gnss.measurements.calibration import TIME_OFFSET

    def make(state):
        if kind == "heading":
            b_n = _ned(frame, state) @ np.array([1.0, 0.0, 0.0])
            return DualAntennaHeading(0.0, math.atan2(b_n[1], b_n[0]), 0.001 * DEG,
                                      np.array([1.0, 0.0, 0.0]),
                                      pitch=math.atan2(-b_n[2], math.hypot(*b_n[:2])),
                                      sigma_pitch=0.001 * DEG)
        if kind == "barometer":
            return BarometerHeight(0.0, float(frame.to_geodetic(state.r_tb_t)[2]), 0.01)
        return MagneticHeading(0.0, _field_b(state, frame), 0.1e-6, FIELD_N)

    layout, estimate, ctx, reading = _clock_case(frame, (5.0, -3.0, 40.0), make)
    estimate.aux[BARO_BIAS] = np.zeros(1)
    estimate.aux[TIME_OFFSET] = np.zeros(1)
    tau = 1e-3
    dz, H, _ = reading(tau).innovation(estimate, ctx)
    H_tau = H[:, layout[TIME_OFFSET]][:, 0]
    assert np.all(np.abs(H_tau) > 1e-3), H_tau                     # the rates are not zero
    np.testing.assert_allclose(dz, H_tau * tau, rtol=2e-2, atol=1e-9)
    estimate.aux[TIME_OFFSET] = np.array([0.02])
    dz, _, _ = reading(0.02).innovation(estimate, ctx)
    dz_plain, _, _ = reading(0.02).innovation(
        estimate, ctx._replace(layout=_layout(barometer_state(2.0, 3600.0))))
    assert np.abs(dz).max() < 0.05 * np.abs(dz_plain).max(), (dz, dz_plain)


def _ned(frame, state):
    lat, lon, _ = frame.to_geodetic(state.r_tb_t)
    return frame.C_t_n(float(lat), float(lon)) @ state.C_b_t
