"""Vehicle aiding: the measurement models against finite differences, the
[vehicle] config, the odometer file, and what the aids do on simulated drives.

Jacobians: for truth x = x^ + dx (NavState.corrected, every block of the layout, augmented states
included), the measurement value moves by H dx, so the innovation (z - h(x^), z fixed) of the
estimate minus that of the truth equals H dx; checked with central differences, as
tests/unit/test_gnss.py does for the GNSS models. The truth's angular rate is its own bias-corrected
reading of the same raw gyro sample: omega = (omega~ - b_g) / (1 + s_g).
"""
import math

import numpy as np
import pytest

from ins_gnss import error_model as em
from ins_gnss import datafiles, pipeline, simulate
from ins_gnss.config import load_config, parse_config
from ins_gnss.errors import InputError
from ins_gnss.measurements import ImuContext, Measurement
from ins_gnss.measurements import vehicle as veh
from ins_gnss.strapdown import NavState

from support.helpers import random_rotation

NHC_LEVER = np.array([-1.2, 0.3, 1.4])       # m: IMU on the roof, ahead of the rear axle
ODO_LEVER = np.array([-1.2, -0.8, 1.6])      # m: a rear wheel
OMEGA_RAW = np.array([0.02, -0.05, 0.35])    # rad/s: a turn
SCALES = {"psi": 1e-6, "v": 1e-4, "r": 1e-2, "b_a": 1e-5, "b_g": 1e-7, "s_a": 1e-6,
          "s_g": 1e-6, "m_a": 1e-6, "m_g": 1e-6, veh.MOUNTING: 1e-6, veh.ODOMETER_SCALE: 1e-6}


def layout_with(scale_factors, mounting=True, odometer=True):
    """scale_factors: False, True, or "misalignment" (scale factors and both estimated
    misalignment blocks, at a nonzero M^ in random_state)."""
    states = []
    if mounting:
        states.append(em.AugmentedState(veh.MOUNTING, 2, sigma=0.02))
    if odometer:
        states.append(em.AugmentedState(veh.ODOMETER_SCALE, 1, sigma=0.01))
    misalignment = (1e-3, 1e-3) if scale_factors == "misalignment" else (0.0, 0.0)
    return em.StateLayout(bool(scale_factors), tuple(states), misalignment)


def random_state(rng, layout):
    v_b = np.array([14.0, 0.3, -0.2])                       # forward, a little off the axis
    C = random_rotation(rng)
    aux = {}
    if veh.MOUNTING in layout:
        aux[veh.MOUNTING] = np.radians([0.4, -0.7])
    if veh.ODOMETER_SCALE in layout:
        aux[veh.ODOMETER_SCALE] = np.array([0.012])
    s_a, s_g = (rng.normal(0, 2e-3, 3), rng.normal(0, 2e-3, 3)) if layout.scale_factors \
        else (np.zeros(3), np.zeros(3))
    state = NavState(0.0, C, C @ v_b, rng.normal(0, 500, 3), rng.normal(0, 0.03, 3),
                     rng.normal(0, 1e-3, 3), s_a, s_g, aux)
    if "m_g" in layout:
        state.m_a, state.m_g = rng.normal(0, 3e-3, 6), rng.normal(0, 3e-3, 6)
    return state


def context(state, layout, frame):
    """The ImuContext the engine gives for `state`: its own correction of the raw gyro sample."""
    omega = veh.corrected_rate(state, OMEGA_RAW)
    return ImuContext(0.0, state.C_b_t, omega, np.array([0.5, 2.0, -9.8]), frame.omega_ie_t,
                      frame, layout)


def check_jacobian(measurement, state, layout, frame):
    dz0, H, R = measurement.innovation(state, context(state, layout, frame))
    H = np.asarray(H)
    full = np.zeros((H.shape[0], layout.n))
    full[:, :H.shape[1]] = H
    for name, sl in layout.slices.items():
        for j in range(sl.start, sl.stop):
            dx = np.zeros(layout.n)
            dx[j] = SCALES[name]
            plus, minus = state.corrected(dx, layout), state.corrected(-dx, layout)
            numeric = (measurement.innovation(minus, context(minus, layout, frame))[0]
                       - measurement.innovation(plus, context(plus, layout, frame))[0]) / 2.0
            np.testing.assert_allclose(numeric, full @ dx, rtol=1e-5,
                                       atol=1e-13 + 1e-5 * np.abs(full @ dx).max(),
                                       err_msg=f"column {j} ({name})")
    return dz0, full, R


@pytest.mark.parametrize("scale_factors", [False, True])
@pytest.mark.parametrize("trial", range(3))
def test_nhc_jacobian(rng, frame, scale_factors, trial):
    layout = layout_with(scale_factors, odometer=False)
    state = random_state(rng, layout)
    for raw in (None, OMEGA_RAW + 0.01):            # the engine's rate, or the measurement's own
        m = veh.NonHolonomic(0.0, 0.1, NHC_LEVER, raw)
        dz, H, R = check_jacobian(m, state, layout, frame)
        assert dz.shape == (2,) and np.allclose(R, 0.01 * np.eye(2))
    pitch, yaw = range(layout[veh.MOUNTING].start, layout[veh.MOUNTING].stop)
    assert abs(H[0, yaw]) > 10.0 and abs(H[1, pitch]) > 10.0    # ~ the speed: yaw -> lateral,
    assert abs(H[0, pitch]) < 1e-9                              # pitch -> vertical
    assert np.abs(H[:, layout["b_g"]]).max() > 0.5      # and the gyro bias through the lever arm


@pytest.mark.parametrize("scale_factors", [False, True, "misalignment"])
def test_odometer_jacobian(rng, frame, scale_factors):
    layout = layout_with(scale_factors)
    state = random_state(rng, layout)
    m = veh.Odometer(0.0, 13.7, 0.05, ODO_LEVER, OMEGA_RAW)
    _, H, _ = check_jacobian(m, state, layout, frame)
    assert H[0, layout[veh.ODOMETER_SCALE]][0] == pytest.approx(14.0, abs=0.5)   # dz/dk = speed


@pytest.mark.parametrize("scale_factors", [False, True, "misalignment"])
def test_zero_velocity_and_angular_rate_jacobians(rng, frame, scale_factors):
    layout = layout_with(scale_factors, mounting=False, odometer=False)
    state = random_state(rng, layout)
    check_jacobian(veh.ZeroVelocity(0.0, 0.02), state, layout, frame)
    m = veh.ZeroAngularRate(0.0, state.b_g + 1e-5, np.eye(3) * 1e-10)
    _, H, _ = check_jacobian(m, state, layout, frame)
    np.testing.assert_array_equal(H[:, layout["b_g"]], np.eye(3))


def test_models_against_hand_computed_cases(frame):
    """No mounting, level, heading north: the body frame is NED. A car at 10 m/s north turning
    right at 0.2 rad/s has, at a point 1.5 m behind the IMU, the lateral velocity
    omega x l = (0, 0, 0.2) x (-1.5, 0, 0) = (0, -0.3, 0) m/s; an odometer there reads the
    forward 10 m/s times (1 + k)."""
    layout = layout_with(False)
    state = NavState(0.0, np.eye(3), np.array([10.0, 0.0, 0.0]), np.zeros(3),
                     aux={veh.MOUNTING: np.zeros(2), veh.ODOMETER_SCALE: np.array([0.02])})
    omega = np.array([0.0, 0.0, 0.2]) + np.eye(3) @ frame.omega_ie_t    # omega_tb_b = (0, 0, 0.2)
    imu = ImuContext(0.0, state.C_b_t, omega, np.zeros(3), frame.omega_ie_t, frame, layout)
    dz, _, _ = veh.NonHolonomic(0.0, 0.1, np.array([-1.5, 0.0, 0.0])).innovation(state, imu)
    np.testing.assert_allclose(dz, [0.3, 0.0], atol=1e-12)          # z = 0 minus (-0.3, 0)
    dz, _, _ = veh.Odometer(0.0, 10.2, 0.1, np.array([-1.5, 0.0, 0.0])).innovation(state, imu)
    np.testing.assert_allclose(dz, [0.0], atol=1e-12)
    # a 1-degree mounting yaw: the vehicle axis points 1 degree right of the body x axis, so a
    # velocity along body x has a lateral component -10 sin(1 deg) in the vehicle frame
    state.aux[veh.MOUNTING] = np.radians([0.0, 1.0])
    dz, _, _ = veh.NonHolonomic(0.0, 0.1, np.zeros(3)).innovation(state, imu)
    assert dz[0] == pytest.approx(10.0 * math.sin(math.radians(1.0)), rel=1e-12)


def test_the_vehicle_kinds_are_measurements():
    for m in (veh.NonHolonomic(0.0, 0.1, np.zeros(3)), veh.Odometer(0.0, 1.0, 0.1, np.zeros(3)),
              veh.ZeroVelocity(0.0, 0.02), veh.ZeroAngularRate(0.0, np.zeros(3), np.eye(3))):
        assert isinstance(m, Measurement)
        m.validate()
    with pytest.raises(ValueError, match="sigma"):
        veh.NonHolonomic(0.0, 0.0, np.zeros(3)).validate()
    with pytest.raises(ValueError, match="speed"):
        veh.Odometer(0.0, math.nan, 0.1, np.zeros(3)).validate()
    with pytest.raises(ValueError, match="positive definite"):
        veh.ZeroAngularRate(0.0, np.zeros(3), -np.eye(3)).validate()


def test_a_moving_state_refuses_zero_velocity(frame):
    layout = em.StateLayout()
    state = NavState(0.0, np.eye(3), np.array([3.0, 0.0, 0.0]), np.zeros(3))
    imu = ImuContext(0.0, np.eye(3), np.zeros(3), np.zeros(3), frame.omega_ie_t, frame, layout)
    assert np.isnan(veh.ZeroVelocity(0.0, 0.02, max_speed=1.5).innovation(state, imu)[0]).all()
    assert np.isfinite(veh.ZeroVelocity(0.0, 0.02).innovation(state, imu)[0]).all()
    m = veh.ZeroAngularRate(0.0, np.zeros(3), np.eye(3), max_speed=1.5)
    assert np.isnan(m.innovation(state, imu)[0]).all()


# ------------------------------------------------------------------------------- config, files
def test_vehicle_config_defaults_units_and_errors():
    c = parse_config({}).vehicle
    assert not c.non_holonomic and not c.zero_velocity          # all aids off by default
    assert c.nhc_std == 0.1 and c.odometer_std == 0.1
    assert c.odometer_scale_std == pytest.approx(0.01)           # 10000 ppm
    assert c.nhc_mounting_std == pytest.approx(math.radians(1.0))
    c = parse_config({"vehicle": {"non_holonomic": True, "nhc_lever_arm": [-1.0, 0.0, 1.2],
                                  "odometer_scale_std": 2000, "nhc_mounting_std": 0.5}}).vehicle
    np.testing.assert_array_equal(c.nhc_lever_arm_b, [-1.0, 0.0, 1.2])
    assert c.odometer_scale_std == pytest.approx(2e-3)
    assert c.nhc_mounting_std == pytest.approx(math.radians(0.5))
    for bad, match in [({"nhc": True}, "unknown key 'nhc' in \\[vehicle\\]"),
                       ({"nhc_std": 0.0}, "nhc_std: must be > 0"),
                       ({"non_holonomic": 1}, "true or false"),
                       ({"odometer_lever_arm": [1, 2]}, "odometer_lever_arm: expected a list of 3"),
                       ({"odometer_scale_std": -1}, "must be >= 0")]:
        with pytest.raises(InputError, match=match):
            parse_config({"vehicle": bad}, "cfg.toml")


def test_vehicle_states_follow_the_config():
    c = parse_config({"vehicle": {"non_holonomic": True}}).vehicle
    assert [s.name for s in veh.vehicle_states(c)] == [veh.MOUNTING]
    assert [s.name for s in veh.vehicle_states(c, odometer=True)] == [veh.MOUNTING,
                                                                      veh.ODOMETER_SCALE]
    c = parse_config({"vehicle": {"nhc_mounting_std": 0.0, "odometer_scale_std": 0.0,
                                  "non_holonomic": True}}).vehicle
    assert veh.vehicle_states(c, odometer=True) == ()
    assert veh.vehicle_states(parse_config({}).vehicle) == ()     # no aid, no state


@pytest.mark.parametrize("text, match", [
    ("time,velocity\n1,2\n", "missing column 'speed'"),
    ("time,speed\n1,2\n1,3\n", "row 3: time repeats"),
    ("time,speed\n1,2\n2,nan\n", "row 3"),
    ("time,speed\n1,2\n2,300\n", "row 3: speed 300.0 m/s is implausible"),
    ("", "empty file")])
def test_bad_odometer_files(tmp_path, text, match):
    path = tmp_path / "odo.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=match):
        datafiles.read_odometer(path)


def test_odometer_file_round_trip(tmp_path):
    path = tmp_path / "odo.csv"
    path.write_text("time,speed,extra\n10.0,1.5,7\n10.1,-0.25,7\n")
    odo = datafiles.read_odometer(path)
    np.testing.assert_array_equal(odo.time, [10.0, 10.1])
    np.testing.assert_array_equal(odo.speed, [1.5, -0.25])


# ------------------------------------------------------------------------------------ drives
OUTAGE = (120.0, 60.0)          # s after the start, s
AIDS = {"non_holonomic": True, "zero_velocity": True}


@pytest.fixture(scope="module")
def car():
    """A MEMS car, 300 s, GNSS withheld for 60 s from 120 s (an 8 s stop at 160-168 s is inside)."""
    return simulate.simulate(profile="car", duration=300.0, imu_errors="mems", seed=0,
                             outages=[OUTAGE])


_DRIVES = {}


def drive_once(name, result, *args, **kw):
    """drive(), computed once per test module run for the shared scenarios."""
    if name not in _DRIVES:
        _DRIVES[name] = drive(result, *args, **kw)
    return _DRIVES[name]


def drive(result, vehicle=None, odometer=None, mounting_deg=None):
    """Navigate a simulated result through pipeline.navigate; the horizontal error's maximum
    inside the outage and its RMS outside. mounting_deg: (pitch, yaw) of a residual rotation of
    the IMU axes from the vehicle's (x_imu = C^T x_vehicle, C = Rz(yaw) Ry(pitch))."""
    from copy import deepcopy
    from ins_gnss import frames, pipeline
    from support.helpers import solution_errors
    from support.scenarios import as_inputs
    imu, gnss, _ = as_inputs(result)
    document = deepcopy(result.config)
    if mounting_deg is not None:
        C = frames.euler_to_dcm(0.0, *np.radians(mounting_deg))
        imu = datafiles.ImuData("sim", imu.time, imu.dtheta_b @ C, imu.dv_b @ C, "increments")
        C_b_n = frames.euler_to_dcm(*np.radians(document["initial"]["attitude"])) @ C
        document["initial"]["attitude"] = list(np.degrees(frames.dcm_to_euler(C_b_n)) % 360.0)
    if vehicle:
        document["vehicle"] = vehicle
    blocks = []
    summary = pipeline.navigate(parse_config(document, "sim"), imu, gnss, sink=blocks.append,
                                odometer=odometer)
    sol = {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}
    t = result.truth
    truth = {"time": t.time, "lat": t.lat_deg, "lon": t.lon_deg, "height": t.states.height}
    err = solution_errors(sol, truth)
    horizontal = np.hypot(err["pos_ned"][:, 0], err["pos_ned"][:, 1])
    start = result.t0 + OUTAGE[0]
    inside = (err["time"] >= start) & (err["time"] <= start + OUTAGE[1] + 1.0)
    return {"max": float(horizontal[inside].max()),
            "rms_gnss": float(np.sqrt(np.mean(horizontal[~inside] ** 2))), "summary": summary}


def test_nhc_and_zupt_bound_the_outage_drift(car):
    """60 s outage: the largest horizontal error 17.4 m -> 2.1 m with NHC and ZUPT, and the
    horizontal RMS with GNSS present improves too (0.57 -> 0.48 m)."""
    plain, aided = drive_once("plain", car), drive_once("aided", car, AIDS)
    assert plain["max"] > 15.0
    assert aided["max"] < 2.6, aided["max"]
    assert aided["rms_gnss"] < plain["rms_gnss"] and aided["rms_gnss"] < 0.55
    nav = aided["summary"].navigator
    kinds = {u.kind for u in nav.updates if u.accepted}
    assert {"nhc", "zupt", "zaru"} <= kinds
    t = car.truth
    speed = np.hypot(t.states.v_eb_n[:, 0], t.states.v_eb_n[:, 1])
    for u in nav.updates:                      # a ZUPT is applied only where the car is at rest
        if u.kind == "zupt" and u.accepted:
            assert speed[np.searchsorted(t.time, u.time - 1e-9)] < 0.05, u.time
    events = [e.kind for e in aided["summary"].aiding.events if e.kind.startswith("stationary")]
    # parked, and the stop at 160-168 s; constant speed in the outage is rest to the IMU, and
    # the filter refused those periods (its speed, above ZUPT_MAX_SPEED)
    assert events.count("stationary") == 2 and "stationary_rejected" in events


def test_the_odometer_scale_is_estimated(car):
    """An odometer 0.5 % fast (5000 ppm) with 0.05 m/s noise at 10 Hz: its scale-factor state
    converges to it, and the drift stays at the aided level or below."""
    odometer = simulate.simulate_odometer(car, scale_error=5000.0, sigma=0.05)
    aided = drive_once("aided", car, AIDS)
    with_odometer = drive(car, AIDS, odometer=odometer)
    assert with_odometer["max"] <= aided["max"]
    nav = with_odometer["summary"].navigator
    sl = nav.layout[veh.ODOMETER_SCALE]
    k, sigma = nav.state.aux[veh.ODOMETER_SCALE][0], math.sqrt(nav.covariance[sl, sl][0, 0])
    assert abs(k - 5e-3) < 3 * sigma and sigma < 5e-4, (k, sigma)


def test_mounting_residual_is_estimated(car):
    """IMU axes 0.5 deg off the vehicle's in pitch and yaw: the two mounting states find the
    rotation (to 0.1 deg) and the drift stays that of an aligned IMU; assumed zero
    (nhc_mounting_std = 0), the NHC turns the misalignment into a bias: drift 2.1 -> 3.4 m."""
    estimated = drive(car, AIDS, mounting_deg=(-0.5, 0.5))
    fixed = drive(car, dict(AIDS, nhc_mounting_std=0.0), mounting_deg=(-0.5, 0.5))
    mounting = np.degrees(estimated["summary"].navigator.state.aux[veh.MOUNTING])
    np.testing.assert_allclose(mounting, [0.5, -0.5], atol=0.1)   # C_v_b = C^T: the inverse
    assert estimated["max"] < 2.6 and fixed["max"] > 1.5 * estimated["max"]


def test_false_stops_are_refused_while_the_filter_can_tell():
    """A robot whose GNSS is withheld for 60 s: the IMU sees rest on its straight stretches at
    0.5-1.2 m/s (test_stationary.py). For the first 30 s of the outage the filter's velocity is
    good enough for the chi-square gate to refuse every such zero-velocity update, and the
    events file marks those periods; the stops with GNSS present are applied."""
    robot = simulate.simulate(profile="cart", duration=150.0, imu_errors="mems", seed=3,
                              outages=[(100.0, 60.0)])
    aided = drive(robot, {"zero_velocity": True})
    nav = aided["summary"].navigator
    t = robot.truth
    speed = np.hypot(t.states.v_eb_n[:, 0], t.states.v_eb_n[:, 1])
    early = robot.t0 + 100.0 + 30.0
    zupt = [u for u in nav.updates if u.kind == "zupt"]
    moving = [u for u in zupt if speed[np.searchsorted(t.time, u.time - 1e-9)] > 0.1]
    assert moving and all(not u.accepted for u in moving if u.time < early)
    assert all(u.accepted for u in zupt if u.time < robot.t0 + 96.0)      # stops with GNSS
    kinds = [e.kind for e in aided["summary"].aiding.events]
    assert kinds.count("stationary") >= 2 and "stationary_rejected" in kinds


# ------------------------------------------------------------------------------ command line
@pytest.fixture(scope="module")
def files(tmp_path_factory):
    out = tmp_path_factory.mktemp("veh")
    result = simulate.simulate(profile="car", duration=60.0, imu_errors="mems", seed=2,
                               imu_rate=50.0)
    simulate.write_scenario(result, out)
    simulate.write_odometer(simulate.simulate_odometer(result), out / "odometer.csv")
    with open(out / "config.toml", "a") as fh:
        fh.write("\n[vehicle]\nnon_holonomic = true\nzero_velocity = true\n")
    return out


def cli_run(capsys, files, out, *extra):
    """`ins-gnss run` in this process: (exit status, stderr)."""
    from ins_gnss import cli
    code = cli.main(["run", str(files / "imu.csv"), str(files / "gnss.csv"), "-c",
                     str(files / "config.toml"), "-o", str(out), *extra])
    return code, capsys.readouterr().err


def test_run_with_odometer_writes_the_events(capsys, files, tmp_path):
    out = tmp_path / "sol.csv"
    code, err = cli_run(capsys, files, out, "--odometer", str(files / "odometer.csv"))
    assert code == 0, err
    assert "1 stationary periods detected" in err and "odometer " in err
    events = (tmp_path / "sol.events.csv").read_text().splitlines()
    assert events[0] == "start,end,kind" and events[1].endswith(",stationary")
    start, end = (float(v) for v in events[1].split(",")[:2])
    assert start == pytest.approx(345600.0, abs=0.2) and end == pytest.approx(345620.0, abs=1.0)


@pytest.mark.parametrize("change, must", [
    (lambda t, v: (t, v * 3.6), "times the GNSS speed (median over the moving epochs): expected m/s"),
    (lambda t, v: (t, -v), "positive must be forward"),
    (lambda t, v: (t + 1000.0, v), "do not overlap")])
def test_bad_odometer_ends_with_exit_2(capsys, files, tmp_path, change, must):
    odo = datafiles.read_odometer(files / "odometer.csv")
    t, v = change(odo.time, odo.speed)
    bad = tmp_path / "odo.csv"
    datafiles.write_table(bad, {"time": t, "speed": v}, {"time": "%.6f", "speed": "%.6f"})
    out = tmp_path / "sol.csv"
    code, err = cli_run(capsys, files, out, "--odometer", str(bad))
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert must in err and str(bad) in err
    assert not out.exists() and not (tmp_path / "sol.events.csv").exists()


@pytest.mark.parametrize("odometer, vehicle, must", [
    ("time,spd\n345600,0\n345601,0\n", None, "missing column 'speed' in the odometer header"),
    ("time,speed\n345600,0\n345600.5,fast\n", None, "row 3: column 'speed': 'fast' is not a number"),
    ("time,speed\n345600,0\n345600,0\n", None, "row 3: time repeats"),
    ("time,speed\n345600,0\n345600.5,200\n", None, "km/h instead of m/s?"),
    (None, "nhc_sdt = 0.1", "unknown key 'nhc_sdt' in [vehicle]"),
    (None, "odometer_std = 'x'", "[vehicle] odometer_std: expected a finite number"),
    (None, "odometer_lever_arm = [1, 2]", "[vehicle] odometer_lever_arm: expected a list of 3"),
    (None, "nhc_std = 0", "[vehicle] nhc_std: must be > 0")])
def test_malformed_vehicle_input_at_the_cli_ends_with_exit_2(capsys, files, tmp_path, odometer,
                                                             vehicle, must):
    """`ins-gnss run` with a malformed odometer file or a bad [vehicle] key: exit 2 and one
    line naming the file, no traceback, nothing written."""
    extra = []
    if odometer is not None:
        (tmp_path / "odo.csv").write_text(odometer)
        extra = ["--odometer", str(tmp_path / "odo.csv")]
    config = tmp_path / "config.toml"
    text = (files / "config.toml").read_text().replace("[vehicle]\n", "[vehicle]\n" + (vehicle or "") + "\n")
    config.write_text(text)
    from ins_gnss import cli
    out = tmp_path / "sol.csv"
    code = cli.main(["run", str(files / "imu.csv"), str(files / "gnss.csv"), "-c", str(config),
                     "-o", str(out), *extra])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert must in err and (str(tmp_path / "odo.csv") if odometer else str(config)) in err, err
    assert not out.exists() and not (tmp_path / "sol.events.csv").exists()


def test_a_streamed_log_gives_the_same_aided_run(files, monkeypatch):
    """The aids are made from the blocks the navigation is fed (with HISTORY s of rows kept
    before each), and the stops from a first pass over the file's 0.1-s sums: an IMU file read
    block by block (datafiles.open_imu, as `ins-gnss run` does) gives the run that the same file read
    into memory gives (datafiles.read_imu), and the vehicle updates do not depend on the block size."""
    config = load_config(files / "config.toml")
    gnss = datafiles.read_gnss(files / "gnss.csv")
    odometer = datafiles.read_odometer(files / "odometer.csv")
    runs = []
    for block_rows, read in ((20000, datafiles.read_imu), (700, datafiles.read_imu), (700, datafiles.open_imu)):
        monkeypatch.setattr(pipeline, "BLOCK_SAMPLES", block_rows)
        blocks = []
        summary = pipeline.navigate(config, read(files / "imu.csv"), gnss, sink=blocks.append,
                                    odometer=odometer)
        runs.append((summary, {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}))
    (one, sol_one), (a, sol_a), (b, sol_b) = runs
    assert len(sol_a["time"]) > 4 * 700                                      # several blocks
    events = [[(e.start, e.end, e.kind) for e in s.aiding.events] for s, _ in runs]
    assert events[0] == events[1] == events[2] and events[0]
    vehicle = [[(u.kind, u.time) for u in s.navigator.updates if u.kind in ("nhc", "zupt", "zaru",
                                                                             "odometer")]
               for s, _ in runs]
    assert vehicle[0] == vehicle[1] == vehicle[2]
    assert {"nhc", "zupt", "zaru", "odometer"} <= {k for k, _ in vehicle[0]}
    for name in ("lat", "lon", "height", "yaw"):
        np.testing.assert_array_equal(sol_a[name], sol_b[name])
    np.testing.assert_allclose(sol_one["lat"], sol_a["lat"], rtol=0, atol=1e-9)    # deg: < 0.1 mm
