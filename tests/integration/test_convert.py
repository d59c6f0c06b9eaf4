"""`ins-gnss convert`: round trips through files written by each format's own library
(rosbags, pyubx2, pynmeagps) or after its published layout (RTKLIB .pos, i2Nav text), frames,
time systems, and bad input."""
import datetime as dt
import os
import sys

import numpy as np
import pymap3d
import pytest

from ins_gnss import datafiles, simulate
from ins_gnss.cli import main
from ins_gnss.config import load_config
from ins_gnss.errors import InputError
from ins_gnss.pipeline import run_files
from ins_gnss.sources import load, timebase

from ins_gnss import source_writers as W
from support.helpers import solution_errors

FIXES = 80                       # GNSS epochs of SCENARIO (1 Hz, offset 0.01 s, 80 s)
SCENARIO = dict(profile="car", duration=80.0, imu_rate=50.0, gnss_rate=1.0, seed=3,
                gnss_time_offset=0.01, gnss_sigma_h=1.5, gnss_sigma_v=3.0, gnss_sigma_vel=0.1)


def horizontal_rms(solution, truth):
    err = solution_errors(solution, truth)
    return float(np.sqrt(np.mean(np.sum(err["pos_ned"][:, :2] ** 2, axis=1))))


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    """The scenario's CSVs, and the reference runs on them: with the GNSS velocity columns
    and without (the i2Nav GNSS format has none)."""
    root = tmp_path_factory.mktemp("convert")
    result = simulate.simulate(**SCENARIO)
    simulate.write_scenario(result, root / "csv")
    table = datafiles.read_table(root / "csv" / "gnss.csv")
    datafiles.write_table(root / "csv" / "gnss_position.csv",
                   {k: table[k] for k in ("time", "lat", "lon", "height", "sigma_n", "sigma_e",
                                          "sigma_d")}, {"lat": "%.12f", "lon": "%.12f"})
    refs = {}
    for name, gnss in (("velocity", "gnss.csv"), ("position", "gnss_position.csv")):
        out = root / "csv" / f"solution_{name}.csv"
        run_files(root / "csv" / "imu.csv", root / "csv" / gnss, root / "csv" / "config.toml",
                  out, log=None)
        refs[name] = datafiles.read_table(out)
    return root, result, refs, datafiles.read_table(root / "csv" / "truth.csv")


def convert(capsys, *args):
    code = main(["convert", *map(str, args)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def run_converted(root, out):
    """ins-gnss run on the converted files (the scenario's IMU CSV where the source has none)
    with the scenario's config (the skeleton knows no initial state)."""
    imu = out / "imu.csv" if (out / "imu.csv").exists() else root / "csv" / "imu.csv"
    run_files(imu, out / "gnss.csv", root / "csv" / "config.toml", out / "solution.csv", log=None)
    return datafiles.read_table(out / "solution.csv")


def max_horizontal_difference(a, b):
    assert np.array_equal(a["time"], b["time"]) or np.allclose(a["time"], b["time"], atol=1e-6)
    n, e, _ = pymap3d.geodetic2ned(a["lat"], a["lon"], a["height"], b["lat"], b["lon"], b["height"])
    return float(np.max(np.hypot(n, e)))


# base_link -> imu_link and base_link -> gps in FLU: the GNSS antenna 0.5 m ahead, 0.2 m to the
# right and 1 m above the IMU, i.e. the scenario's lever arm (0.5, 0.2, -1.0) m in FRD
TF_STATIC = [("base_link", "imu_link", (0.1, 0.0, 0.2), (0.0, 0.0, 0.0, 1.0)),
             ("base_link", "gps", (0.6, -0.2, 1.2), (0.0, 0.0, 0.0, 1.0))]


def _bag_sqlite(root, r):
    return W.write_bag(root / "ros2_sqlite", r, tf_static=TF_STATIC)


def _bag_mcap(root, r):
    return W.write_bag(root / "ros2_mcap", r, storage="mcap")


def _bag_ros1(root, r):
    return W.write_bag(root / "drive.bag", r, ros1=True)


# name -> (writer of the SOURCE list, reference run, max horizontal difference (m) or None)
LOSSLESS = {
    "ros2-sqlite3": (lambda root, r: [_bag_sqlite(root, r)], "velocity", 0.01),
    "ros2-mcap": (lambda root, r: [_bag_mcap(root, r)], "velocity", 0.01),
    "ros1": (lambda root, r: [_bag_ros1(root, r)], "velocity", 0.01),
    "ubx-nav-pvt": (lambda root, r: [W.write_ubx(root / "pvt.ubx", r)], "velocity", 0.01),
    "rtklib-date": (lambda root, r: [W.write_pos(root / "date.pos", r)], "velocity", 0.01),
    "rtklib-week": (lambda root, r: [W.write_pos(root / "week.pos", r, form="week")],
                    "velocity", 0.01),
    "i2nav": (lambda root, r: list(W.write_i2nav(root, r)), "position", 0.01),
}


@pytest.mark.parametrize("name", list(LOSSLESS))
def test_round_trip_equals_the_csv_run(scenario, capsys, name):
    """The navigation result from the converted files equals the CSV run within 1 cm, and the
    horizontal RMS against truth within 2 % (measured: <= 0.32 cm, UBX's 1e-7 deg and mm
    resolution; 0.001 cm for the bags, 0.005 cm for RTKLIB's 9 decimals)."""
    root, result, refs, truth = scenario
    write, ref_name, tolerance = LOSSLESS[name]
    folder = root / name
    folder.mkdir()
    sources = write(folder, result)
    code, out, err = convert(capsys, *sources, "-o", folder / "out", "--time-base", "gps-tow")
    assert code == 0, err
    assert "time base: gps-tow" in out and f"gnss.csv: {FIXES} rows, 1 Hz" in out
    config = load_config(folder / "out" / "config.toml")         # a valid skeleton
    if name == "ros2-sqlite3":                                     # the lever arm from /tf_static
        np.testing.assert_allclose(config.gnss.lever_arm_b, simulate.DEFAULT_LEVER_ARM, atol=1e-12)
    solution = run_converted(root, folder / "out")
    ref = refs[ref_name]
    assert max_horizontal_difference(solution, ref) < tolerance
    assert horizontal_rms(solution, truth) == pytest.approx(horizontal_rms(ref, truth), rel=0.02)


def test_nmea_round_trip_within_ten_percent(scenario, capsys):
    """GGA + GST + RMC at a receiver's precision (0.01 s, 1e-7 arcmin, 1 mm, 0.01 kn): no
    vertical velocity, so the solution differs from the CSV run by decimetres in places
    (measured: horizontal RMS within 1 % of the CSV run); position only is far worse (+120 %
    here), which is why the horizontal velocity is written by default."""
    root, result, refs, truth = scenario
    log = W.write_nmea(root / "log.nmea", result)
    code, out, err = convert(capsys, log, "-o", root / "nmea")
    assert code == 0, err
    assert f"GGA x{FIXES}, GST x{FIXES}, RMC x{FIXES}" in out
    gnss = datafiles.read_gnss(root / "nmea" / "gnss.csv")
    np.testing.assert_allclose(gnss.time, result.gnss.time, atol=1e-9)
    np.testing.assert_allclose(gnss.height, result.gnss.height, atol=1e-3)   # alt + sep
    np.testing.assert_allclose(gnss.vel_ned[:, 2], 0.0)
    rms_ref = horizontal_rms(refs["velocity"], truth)
    rms = horizontal_rms(run_converted(root, root / "nmea"), truth)
    assert rms == pytest.approx(rms_ref, rel=0.10)
    code, _, err = convert(capsys, log, "-o", root / "nmea_position", "--no-nmea-velocity")
    assert code == 0, err
    assert "vel_n" not in datafiles.read_table(root / "nmea_position" / "gnss.csv")
    assert horizontal_rms(run_converted(root, root / "nmea_position"), truth) > 1.3 * rms


def test_nmea_without_gst_uses_hdop(tmp_path, scenario, capsys):
    """No GST: sigma_n = sigma_e = HDOP x 4 m, sigma_d = 2 HDOP x 4 m (quality 1)."""
    _, result, _, _ = scenario
    log = W.write_nmea(tmp_path / "hdop.nmea", result, gst=False, hdop=1.5)
    code, out, err = convert(capsys, log, "-o", tmp_path / "out")
    assert code == 0, err
    gnss = datafiles.read_gnss(tmp_path / "out" / "gnss.csv")
    np.testing.assert_allclose(gnss.sigma_ned, np.tile([6.0, 6.0, 12.0], (len(gnss), 1)))
    assert f"from HDOP x epe on {FIXES}" in out


def test_bag_imu_noise_lever_and_topics(scenario, tmp_path, capsys):
    """The skeleton notes the noise densities the Imu covariance implies (sigma sqrt(dt)); two
    Imu topics need --imu-topic, whose error lists the candidates."""
    root, result, _, _ = scenario
    bag = W.write_bag(tmp_path / "two", result, extra_imu_topic=True)
    code, _, err = convert(capsys, bag, "-o", tmp_path / "out")
    assert code == 2 and "2 sensor_msgs/Imu topics, choose one with --imu-topic" in err
    assert "/imu (Imu, 4001 messages)" in err and "/imu2" in err and len(err.splitlines()) == 1
    code, out, err = convert(capsys, bag, "-o", tmp_path / "out", "--imu-topic", "/imu2")
    assert code == 0, err
    text = (tmp_path / "out" / "config.toml").read_text()
    arw = float(text.split("# gyro_arw = ")[1].split()[0])
    vrw = float(text.split("# accel_vrw = ")[1].split()[0])
    assert arw == pytest.approx(result.imu_errors.gyro_arw, rel=1e-3)
    assert vrw == pytest.approx(result.imu_errors.accel_vrw, rel=1e-3)
    code, _, err = convert(capsys, bag, "-o", tmp_path / "out", "--imu-topic", "/nope")
    assert code == 2 and "--imu-topic /nope: no such topic" in err


def test_bag_unix_time_base_and_odometer(scenario, tmp_path, capsys):
    """Bags default to UNIX time as stamped; --odometer-topic writes odometer.csv (time, speed)."""
    _, result, _, _ = scenario
    bag = W.write_bag(tmp_path / "odo", result, odometer=True)
    code, out, err = convert(capsys, bag, "-o", tmp_path / "out", "--odometer-topic", "/wheel")
    assert code == 0, err
    assert "time base: unix" in out
    imu = datafiles.read_imu(tmp_path / "out" / "imu.csv")
    np.testing.assert_allclose(imu.time, W.unix_ns(result.imu.time) * 1e-9, rtol=0, atol=1e-6)
    odo = datafiles.read_table(tmp_path / "out" / "odometer.csv")
    assert list(odo) == ["time", "speed"]
    speed = np.linalg.norm(result.truth.states.v_eb_n, axis=1)[::10]
    np.testing.assert_allclose(odo["speed"], speed, rtol=1e-9)


def test_flu_rotation_arrives_as_frd_rates(tmp_path, capsys):
    """Hand-made Imu messages (not our writer): a left turn about FLU z-up at +0.5 rad/s is
    -0.5 rad/s about FRD z-down; a rate about x keeps its sign; a rate about FLU y-left is
    minus the rate about FRD y-right (the axes point opposite ways); gravity's reaction
    +9.81 on FLU z-up is -9.81 on FRD z-down; +1 m/s^2 leftwards is -1 on FRD y-right.
    A NavSatFix covariance diag(E 4, N 9, U 16) gives sigma_n 3, sigma_e 2, sigma_d 4, and
    a twist ENU (1, 2, 3) m/s gives NED (2, 1, -3)."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_HUMBLE)
    T = store.types
    V = T["geometry_msgs/msg/Vector3"]
    t0 = 1767571200                                       # 2026-01-05 00:00:00 UTC

    def header(k, rate=100):
        ns = k * 1_000_000_000 // rate
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
            sec=t0 + ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id="gps")

    cov = np.zeros(9)
    with Writer(tmp_path / "bag", version=9) as w:
        ci = w.add_connection("/imu/data", "sensor_msgs/msg/Imu", typestore=store)
        cf = w.add_connection("/gps/fix", "sensor_msgs/msg/NavSatFix", typestore=store)
        cv = w.add_connection("/gps/vel", "geometry_msgs/msg/TwistStamped", typestore=store)
        for k in range(200):
            msg = T["sensor_msgs/msg/Imu"](
                header=header(k), orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=cov, angular_velocity=V(x=0.1, y=0.2, z=0.5),
                angular_velocity_covariance=cov, linear_acceleration=V(x=0.0, y=1.0, z=9.81),
                linear_acceleration_covariance=cov)
            w.write(ci, k * 10_000_000, store.serialize_cdr(msg, "sensor_msgs/msg/Imu"))
        for k in range(2):
            fix = T["sensor_msgs/msg/NavSatFix"](
                header=header(k, 1), status=T["sensor_msgs/msg/NavSatStatus"](status=0, service=1),
                latitude=35.0, longitude=139.0, altitude=40.0,
                position_covariance=np.diag([4.0, 9.0, 16.0]).ravel(), position_covariance_type=2)
            w.write(cf, k * 1_000_000_000, store.serialize_cdr(fix, "sensor_msgs/msg/NavSatFix"))
            vel = T["geometry_msgs/msg/TwistStamped"](header=header(k, 1), twist=T["geometry_msgs/msg/Twist"](
                linear=V(x=1.0, y=2.0, z=3.0), angular=V(x=0.0, y=0.0, z=0.0)))
            w.write(cv, k * 1_000_000_000, store.serialize_cdr(vel, "geometry_msgs/msg/TwistStamped"))
    code, out, err = convert(capsys, tmp_path / "bag", "-o", tmp_path / "out")
    assert code == 0, err
    imu = datafiles.read_table(tmp_path / "out" / "imu.csv")
    for name, value in (("gyro_x", 0.1), ("gyro_y", -0.2), ("gyro_z", -0.5),
                        ("accel_x", 0.0), ("accel_y", -1.0), ("accel_z", -9.81)):
        np.testing.assert_allclose(imu[name], value, atol=1e-12, err_msg=name)
    gnss = datafiles.read_gnss(tmp_path / "out" / "gnss.csv")
    np.testing.assert_allclose(gnss.sigma_ned, [[3.0, 2.0, 4.0]] * 2)
    np.testing.assert_allclose(gnss.vel_ned, [[2.0, 1.0, -3.0]] * 2)
    np.testing.assert_allclose(gnss.sigma_vel, 0.2)           # no covariance: the default
    assert "GNSS velocity: /gps/vel (TwistStamped, ENU), 2 of 2 fixes matched" in out


def test_static_transforms_compose_to_the_lever_arm(scenario, tmp_path, capsys):
    """imu_link turned 90 deg left (yaw, quaternion (0, 0, sin 45, cos 45)) at (0.1, 0, 0.2) in
    base_link, gps at (0.6, -0.2, 1.2): the antenna is (0.5, -0.2, 1.0) from the IMU in
    base_link axes, R^T (0.5, -0.2, 1.0) = (-0.2, -0.5, 1.0) in imu_link (FLU), so
    (-0.2, 0.5, -1.0) m in FRD."""
    _, result, _, _ = scenario
    s = np.sin(np.pi / 4)
    tf = [("base_link", "imu_link", (0.1, 0.0, 0.2), (0.0, 0.0, s, s)),
          ("gps", "base_link", (-0.6, 0.2, -1.2), (0.0, 0.0, 0.0, 1.0))]    # one inverted
    bag = W.write_bag(tmp_path / "tf", result, tf_static=tf)
    code, out, err = convert(capsys, bag, "-o", tmp_path / "out")
    assert code == 0, err
    lever = load_config(tmp_path / "out" / "config.toml").gnss.lever_arm_b
    np.testing.assert_allclose(lever, [-0.2, 0.5, -1.0], atol=1e-12)
    assert "lever arm: imu_link -> gps from /tf_static" in out


def test_i2nav_truth_becomes_truth_csv(scenario, tmp_path, capsys):
    root, result, _, truth = scenario
    _, _, nav = W.write_i2nav(tmp_path, result)
    code, _, err = convert(capsys, f"truth:{nav}", "-o", tmp_path / "out")
    assert code == 0, err
    converted = datafiles.read_table(tmp_path / "out" / "truth.csv")
    for key in datafiles.TRUTH_COLUMNS:
        np.testing.assert_allclose(converted[key], truth[key], atol=1e-6, err_msg=key)


# ------------------------------------------------------------------------------ time systems

@pytest.mark.parametrize("utc, week, tow", [
    (dt.datetime(2017, 1, 1, 0, 0, 0), 1930, 18.0),         # Sunday: week 1930 began 18 s earlier
    (dt.datetime(2016, 12, 31, 23, 59, 59), 1930, 16.0),    # before the leap second: 17 s
    (dt.datetime(2019, 4, 6, 23, 59, 42), 2048, 0.0),       # the 2nd 10-bit week rollover
    (dt.datetime(2019, 4, 6, 23, 59, 41, 500000), 2047, 604799.5),
    (dt.datetime(1999, 8, 21, 23, 59, 47), 1024, 0.0),      # the 1st rollover, 13 leap seconds
    (dt.datetime(1980, 1, 6), 0, 0.0),
])
def test_utc_to_gps_hand_computed(utc, week, tow):
    """Hand-computed: GPS week w begins at 1980-01-06 + 7w days GPS time, and UTC = GPS - n;
    e.g. week 2048 begins 2019-04-07 00:00:00 GPS = 2019-04-06 23:59:42 UTC (n = 18)."""
    assert timebase.utc_to_gps(utc) == (week, pytest.approx(tow, abs=1e-9))
    assert timebase.gps_to_utc(week, tow) == utc


def test_leap_seconds_table():
    assert timebase.leap_seconds(dt.date(1981, 6, 30)) == 0
    assert timebase.leap_seconds(dt.date(1981, 7, 1)) == 1
    assert timebase.leap_seconds(dt.date(2016, 12, 31)) == 17
    assert timebase.leap_seconds(dt.date(2026, 1, 1)) == 18
    assert not timebase.beyond_table(dt.date(2025, 6, 30))
    assert timebase.beyond_table(dt.date(2025, 7, 1))


def test_week_rollover_keeps_time_increasing():
    """Seconds of week restart at 0 on Sunday: gps-tow counts on from the first week."""
    t = timebase.GpsTime.from_tow([604799.0, 604799.5, 0.0, 0.5], week=2047)
    np.testing.assert_array_equal(t.week, [2047, 2047, 2048, 2048])
    np.testing.assert_allclose(t.seconds("gps-tow"), [604799.0, 604799.5, 604800.0, 604800.5])
    np.testing.assert_allclose(t.seconds("gps"), 2047 * 604800 + np.array([604799.0, 604799.5,
                                                                           604800.0, 604800.5]))
    unknown = timebase.GpsTime.from_tow([604799.0, 0.0])
    np.testing.assert_allclose(unknown.seconds("gps-tow"), [604799.0, 604800.0])
    with pytest.raises(InputError, match="needs --gps-week"):
        unknown.seconds("unix")


def test_unix_round_trip_and_rollover_instant():
    """UNIX 1554595182 = 2019-04-06 23:59:42 UTC = GPS week 2048, 0 s (timegm by hand:
    1554595200 is 2019-04-07 00:00:00 UTC)."""
    assert dt.datetime(1970, 1, 1) + dt.timedelta(seconds=1554595200) == dt.datetime(2019, 4, 7)
    t = timebase.GpsTime.from_unix([1554595182, 1554595181], [0, 500_000_000])
    np.testing.assert_array_equal(t.week, [2048, 2047])
    np.testing.assert_allclose(t.tow, [0.0, 604799.5])
    np.testing.assert_allclose(t.seconds("unix"), [1554595182.0, 1554595181.5])


def test_nmea_date_advances_at_midnight(tmp_path, capsys):
    """An RMC only on the first epoch; the next GGA after 23:59:59 UTC is on the next day:
    2026-01-05 23:59:59 UTC = GPS week 2400 + 1 day 23:59:59 + 18 s."""
    from pynmeagps import GET, NMEAMessage
    lines = []
    for k, t in enumerate((dt.time(23, 59, 58), dt.time(23, 59, 59), dt.time(0, 0, 0))):
        lines.append(NMEAMessage("GN", "GGA", GET, time=t, lat=35.0, NS="N", lon=139.0, EW="E",
                                 quality=1, numSV=9, HDOP=1.0, alt=3.3, altUnit="M", sep=36.7,
                                 sepUnit="M").serialize())
        if k == 0:
            lines.append(NMEAMessage("GN", "RMC", GET, time=t, status="A", lat=35.0, NS="N",
                                     lon=139.0, EW="E", spd=0.0, cog=0.0,
                                     date=dt.date(2026, 1, 5), posMode="A").serialize())
    (tmp_path / "midnight.nmea").write_bytes(b"".join(lines))
    code, _, err = convert(capsys, tmp_path / "midnight.nmea", "-o", tmp_path / "out")
    assert code == 0, err
    gnss = datafiles.read_gnss(tmp_path / "out" / "gnss.csv")
    start = 86400.0 + 23 * 3600 + 59 * 60 + 58 + 18                  # Monday 23:59:58 UTC
    np.testing.assert_allclose(gnss.time, start + np.arange(3))
    np.testing.assert_allclose(gnss.height, 40.0)


def test_rtklib_utc_time_gets_the_leap_seconds(tmp_path, capsys):
    """A UTC .pos row at 2017-01-01 00:00:00 is GPS week 1930, 18 s."""
    (tmp_path / "utc.pos").write_text(
        "%  UTC                   latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)\n"
        "2017/01/01 00:00:00.000   35.000000000  139.000000000    40.0000   5   8   1.0000   1.0000   2.0000\n"
        "2017/01/01 00:00:01.000   35.000000000  139.000000000    40.0000   5   8   0.0000   1.0000   2.0000\n")
    code, out, err = convert(capsys, tmp_path / "utc.pos", "-o", tmp_path / "out")
    assert code == 0, err
    gnss = datafiles.read_gnss(tmp_path / "out" / "gnss.csv")
    np.testing.assert_allclose(gnss.time, [18.0, 19.0])
    assert gnss.sigma_ned[1, 0] == pytest.approx(1e-4)               # 0.0000 -> print resolution
    assert "Q=5 (single) x2" in out


def test_time_bases_agree(scenario, tmp_path):
    """One UBX log read on the three bases: gps = 604800 week + tow, unix = gps + 315964800 - 18."""
    _, result, _, _ = scenario
    ubx = W.write_ubx(tmp_path / "pvt.ubx", result)
    tow = load([ubx]).gnss.time
    gps = load([ubx], time_base="gps").gnss.time
    unix = load([ubx], time_base="unix").gnss.time
    np.testing.assert_allclose(tow, result.gnss.time)
    np.testing.assert_allclose(gps, W.WEEK * 604800 + result.gnss.time, rtol=0, atol=1e-6)
    np.testing.assert_allclose(unix, gps + 315964800 - 18, rtol=0, atol=1e-6)


# ------------------------------------------------------------------------------ bad input

def _one_line_error(capsys, *args, contains=()):
    code, _, err = convert(capsys, *args)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    for text in contains:
        assert text in err, err
    return err


def test_bad_sources_end_with_one_line(scenario, tmp_path, capsys):
    root, result, _, _ = scenario
    out = tmp_path / "out"
    ubx = W.write_ubx(tmp_path / "pvt.ubx", result)
    data = ubx.read_bytes()
    (tmp_path / "cut.ubx").write_bytes(data[:60])                  # not one whole message
    _one_line_error(capsys, tmp_path / "cut.ubx", "-o", out,
                    contains=("cut.ubx: no readable UBX message in 60 bytes",
                              "truncated final message x1"))
    assert not out.exists() or not any(out.iterdir())             # nothing half-written
    (tmp_path / "garbage.nmea").write_text("$GPGGA,123519,4807.038,N*00\nhello world\n")
    _one_line_error(capsys, tmp_path / "garbage.nmea", "-o", out,    # line 1: a bad checksum
                    contains=("garbage.nmea: line 2: not an NMEA sentence",))
    (tmp_path / "text.nmea").write_text("hello world\n")
    _one_line_error(capsys, tmp_path / "text.nmea", "-o", out,
                    contains=("text.nmea: line 1: not an NMEA sentence",))
    bag = W.write_bag(tmp_path / "chatter", result, imu=False, gnss=False, twist=False,
                      other_topic=True)
    _one_line_error(capsys, bag, "-o", out,
                    contains=("no sensor_msgs/Imu topic", "/chatter (std_msgs/msg/String)"))
    pos = W.write_pos(tmp_path / "bad.pos", result).read_text().splitlines()
    pos[10] = pos[10].replace(pos[10].split()[2], "35.x0000000", 1)
    (tmp_path / "bad.pos").write_text("\n".join(pos) + "\n")
    _one_line_error(capsys, tmp_path / "bad.pos", "-o", out,
                    contains=("bad.pos: line 11: '35.x0000000' is not a number",))
    (tmp_path / "photo.jpg").write_bytes(b"\xff\xd8\xff\xe0" + bytes(range(256)) * 4)
    _one_line_error(capsys, tmp_path / "photo.jpg", "-o", out,
                    contains=("photo.jpg: unknown source type",))
    _one_line_error(capsys, tmp_path / "missing.ubx", "-o", out,
                    contains=("missing.ubx: file not found",))


def test_clocks_that_do_not_overlap_are_refused(scenario, tmp_path, capsys):
    root, result, _, _ = scenario
    imu, gnss, _ = W.write_i2nav(tmp_path, result)
    rows = np.loadtxt(imu)
    rows[:, 0] += 3600.0
    np.savetxt(tmp_path / "late_imu.txt", rows, fmt="%.17g")
    _one_line_error(capsys, f"imu:{tmp_path / 'late_imu.txt'}", gnss, "-o", tmp_path / "out",
                    contains=("clocks do not overlap", "IMU 349200.000"))


def test_missing_library_names_the_extra(scenario, tmp_path, capsys, monkeypatch):
    _, result, _, _ = scenario
    ubx = W.write_ubx(tmp_path / "pvt.ubx", result)
    monkeypatch.setitem(sys.modules, "pyubx2", None)              # import pyubx2 -> ImportError
    _one_line_error(capsys, ubx, "-o", tmp_path / "out",
                    contains=("pvt.ubx: reading u-blox UBX logs needs the optional library "
                              "pyubx2", "pip install 'ins_gnss[ublox]'"))


def test_gps_week_for_seconds_of_week_sources(scenario, tmp_path, capsys):
    """i2Nav files carry no week: --time-base unix needs --gps-week, then
    unix = 315964800 + 604800 week + tow - 18."""
    _, result, _, _ = scenario
    imu, gnss, _ = W.write_i2nav(tmp_path, result)
    _one_line_error(capsys, imu, gnss, "-o", tmp_path / "out", "--time-base", "unix",
                    contains=("needs --gps-week N",))
    code, _, err = convert(capsys, imu, gnss, "-o", tmp_path / "out", "--time-base", "unix",
                           "--gps-week", str(W.WEEK))
    assert code == 0, err
    fixes = datafiles.read_gnss(tmp_path / "out" / "gnss.csv")
    np.testing.assert_allclose(fixes.time, 315964800 + 604800 * W.WEEK + result.gnss.time - 18,
                               rtol=0, atol=1e-6)


# ------------------------------------------------------------------ nothing dropped silently

def _log(folder):
    """convert.log's record lines (after the two '#' lines and the source's count line)."""
    lines = (folder / "convert.log").read_text().splitlines()
    assert lines[0].startswith("# ins-gnss convert") and lines[1].startswith("# SOURCE")
    return lines[2], lines[3:]


def test_corrupt_ubx_messages_are_skipped_and_counted(scenario, tmp_path, capsys):
    """A damaged sync byte (message 11) was lost silently ("0 epochs skipped"), a damaged
    payload (message 31) or a cut last message refused the whole log: now each is skipped,
    counted by cause on the summary and listed in convert.log with its byte."""
    _, result, _, _ = scenario
    data = bytearray(W.write_ubx(tmp_path / "pvt.ubx", result).read_bytes())
    size = len(data) // FIXES                                    # 100 bytes per NAV-PVT
    data[10 * size] ^= 0xFF                                      # the sync of message 11
    data[30 * size + 20] ^= 0xFF                                 # a payload byte of message 31
    (tmp_path / "bad.ubx").write_bytes(bytes(data[:-40]))        # the last message cut
    code, out, err = convert(capsys, tmp_path / "bad.ubx", "-o", tmp_path / "out")
    assert code == 0, err
    assert f"gnss.csv: {FIXES - 3} rows" in out
    assert ("3 skipped: bytes outside any UBX message x1, bad checksum x1, truncated final "
            "message x1") in out
    head, records = _log(tmp_path / "out")
    assert head == (f"{tmp_path / 'bad.ubx'} (ubx): 3 skipped: bytes outside any UBX message "
                    "x1, bad checksum x1, truncated final message x1")
    assert [r.split(": ")[1:3] for r in records] == [
        [f"byte {10 * size}", "bytes outside any UBX message"],
        [f"byte {30 * size}", "bad checksum"], [f"byte {79 * size}", "truncated final message"]]
    fixes = datafiles.read_gnss(tmp_path / "out" / "gnss.csv")
    missing = sorted(set(np.round(result.gnss.time, 3)) - set(np.round(fixes.time, 3)))
    np.testing.assert_allclose(missing, result.gnss.time[[10, 30, 79]], atol=1e-6)


def test_nmea_bad_checksum_skips_the_sentence_as_ubx_does(scenario, tmp_path, capsys):
    """One bad checksum refused the whole NMEA file; now that sentence is skipped (its epoch,
    left without GGA, too) and both are counted."""
    _, result, _, _ = scenario
    lines = W.write_nmea(tmp_path / "log.nmea", result).read_bytes().split(b"\n")
    k = 3 * 20                                                   # the GGA of epoch 21
    assert lines[k].startswith(b"$GPGGA")
    lines[k] = lines[k].replace(b",N,", b",S,", 1)               # the checksum no longer holds
    (tmp_path / "bad.nmea").write_bytes(b"\n".join(lines))
    code, out, err = convert(capsys, tmp_path / "bad.nmea", "-o", tmp_path / "out")
    assert code == 0, err
    assert f"gnss.csv: {FIXES - 1} rows" in out
    assert "2 skipped: bad checksum x1, epoch without GGA x1" in out
    _, records = _log(tmp_path / "out")
    assert records[0].split(": ")[1:3] == [f"line {k + 1}", "bad checksum"]
    assert records[1].split(": ")[1:3] == [f"line {k + 2}", "epoch without GGA"]


def test_truncated_final_nmea_sentence_is_dropped_and_counted(scenario, tmp_path, capsys):
    """A file cut inside its last RMC wrote that epoch as a fix with velocity 0 +- 1000 m/s;
    now the cut sentence and its incomplete epoch are left out and counted. A cut GGA whose
    time shows a new epoch leaves the epoch before it whole."""
    _, result, _, _ = scenario
    text = W.write_nmea(tmp_path / "log.nmea", result).read_bytes()
    (tmp_path / "cut.nmea").write_bytes(text[:-30])
    code, out, err = convert(capsys, tmp_path / "cut.nmea", "-o", tmp_path / "cut")
    assert code == 0, err
    assert "2 skipped: truncated final sentence x1, incomplete final epoch x1" in out
    fixes = datafiles.read_gnss(tmp_path / "cut" / "gnss.csv")
    assert len(fixes.time) == FIXES - 1
    assert np.all(fixes.sigma_vel[:, 0] < 1.0)                   # no row without its velocity
    _, records = _log(tmp_path / "cut")
    last_line = text[:-30].count(b"\n") + 1
    assert records[0].split(": ")[1:3] == [f"line {last_line}", "truncated final sentence"]
    assert records[1].split(": ")[1:3] == [f"line {last_line - 2}", "incomplete final epoch"]
    (tmp_path / "new.nmea").write_bytes(text + b"$GPGGA,000200.00,3459.95")
    code, out, err = convert(capsys, tmp_path / "new.nmea", "-o", tmp_path / "new")
    assert code == 0, err
    assert "1 skipped: truncated final sentence x1" in out
    assert len(datafiles.read_gnss(tmp_path / "new" / "gnss.csv").time) == FIXES


def test_convert_log_is_written_when_nothing_is_skipped(scenario, tmp_path, capsys):
    _, result, _, _ = scenario
    ubx = W.write_ubx(tmp_path / "pvt.ubx", result)
    code, out, err = convert(capsys, ubx, "-o", tmp_path / "out")
    assert code == 0, err
    head, records = _log(tmp_path / "out")
    assert head == f"{ubx} (ubx): nothing skipped" and records == []
    assert f"{tmp_path / 'out' / 'convert.log'}: nothing skipped" in out


# ------------------------------------------------------------------ outputs

def _cli(capsys, *argv):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.err.strip(), captured.out


def assert_refused(code, err, name):
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert str(name) in err, err


def test_convert_refuses_to_overwrite_its_sources(capsys, tmp_path):
    """`ins-gnss convert imu:d/imu.csv gnss:d/gnss.csv -o d` exited 0 with the raw logs gone."""
    d = tmp_path / "d"
    d.mkdir()
    t = 345600.0 + 0.01 * np.arange(200)
    imu = np.column_stack([t, np.full((200, 3), 1e-6), np.tile([0.0, 0.0, -0.098], (200, 1))])
    np.savetxt(d / "imu.csv", imu, fmt="%.9f")
    g = 345600.0 + np.arange(2)
    np.savetxt(d / "gnss.csv", np.column_stack([g, [35.0, 35.0], [139.0, 139.0], [40.0, 40.0],
                                                np.ones((2, 3))]), fmt="%.9f")
    raw = {p: p.read_bytes() for p in d.iterdir()}
    code, err, _ = _cli(capsys, "convert", f"imu:{d / 'imu.csv'}", f"gnss:{d / 'gnss.csv'}",
                           "-o", d)
    assert_refused(code, err, d / "imu.csv")
    assert "would overwrite" in err
    assert {p: p.read_bytes() for p in d.iterdir()} == raw


def test_convert_checks_its_output_before_reading(capsys, tmp_path, monkeypatch):
    """A file as -o, a folder that cannot be written, a folder where convert writes a file, an
    empty name: refused before any source is read, nothing left behind."""
    import ins_gnss.sources

    def forbidden(*args, **kwargs):
        raise AssertionError("a source was read before the output was checked")
    monkeypatch.setattr(ins_gnss.sources, "load", forbidden)
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    blocked = tmp_path / "blocked"
    blocked.mkdir()
    (blocked / "convert.log").mkdir()
    for out, name in ((a_file, a_file), ("/sys/out", "/sys/out"),
                      (blocked, blocked / "convert.log"), ("", "-o")):
        before = sorted(os.listdir(tmp_path))
        code, err, _ = _cli(capsys, "convert", "x.ubx", "-o", out)
        assert_refused(code, err, name)
        assert sorted(os.listdir(tmp_path)) == before
