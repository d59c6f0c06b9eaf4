"""Writers of field log formats for the convert tests, from a simulated scenario, built with the
format's own libraries (rosbags' writers, pyubx2 and pynmeagps message generation) or, for the
plain-text formats, by hand after their published layouts. Independent of ins_gnss.sources:
the axis and time conversions are written out here again from the definitions."""
from __future__ import annotations

import calendar
import datetime as dt
import math

import numpy as np

GPS_EPOCH = dt.datetime(1980, 1, 6)
GPS_EPOCH_UNIX = calendar.timegm(GPS_EPOCH.timetuple())      # 315964800
LEAP = 18                                                    # GPS - UTC since 2017-01-01
WEEK = 2400                                                  # 2026-01-04 .. 2026-01-10


def utc_of(tow, week=WEEK):
    """UTC datetime of a GPS week/seconds of week (LEAP s, valid for 2017 on)."""
    return GPS_EPOCH + dt.timedelta(weeks=week, seconds=float(tow) - LEAP)


def unix_ns(tow, week=WEEK):
    """Integer UNIX nanoseconds of GPS times (tow on a 10 ms grid: exact)."""
    tow_ns = np.round(np.asarray(tow) * 1e9).astype(np.int64)
    return (GPS_EPOCH_UNIX + week * 604800 - LEAP) * 1_000_000_000 + tow_ns


# ROS REP 103: FLU body axes; ENU geographic axes. Ours: FRD, NED.
FRD_TO_FLU = np.diag([1.0, -1.0, -1.0])


def ned_to_enu(v):
    v = np.asarray(v)
    return np.column_stack([v[:, 1], v[:, 0], -v[:, 2]])


def write_bag(path, result, storage="sqlite3", ros1=False, extra_imu_topic=False,
              imu=True, gnss=True, twist=True, other_topic=False, odometer=False, tf_static=None):
    """A bag as a ROS driver writes it: /imu (sensor_msgs/Imu, FLU), /fix (NavSatFix, ENU
    covariance), /fix_velocity (TwistWithCovarianceStamped, ENU), optional /wheel, and with
    tf_static = [(parent, child, (tx, ty, tz), (qx, qy, qz, qw)), ...] a /tf_static message."""
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = store.types
    Time = T["builtin_interfaces/msg/Time"]
    Header = T["std_msgs/msg/Header"]
    Vector3 = T["geometry_msgs/msg/Vector3"]
    Quaternion = T["geometry_msgs/msg/Quaternion"]

    def header(ns, frame):
        kwargs = dict(stamp=Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000)),
                      frame_id=frame)
        if ros1:
            kwargs["seq"] = 0
        return Header(**kwargs)

    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    if ros1:
        from rosbags.rosbag1 import Writer
        writer = Writer(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer
        writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP if storage == "mcap"
                        else StoragePlugin.SQLITE3)
    messages = []                                  # (ns, connection, bytes)
    with writer:
        if imu:
            c = writer.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=store)
            topics = [c]
            if extra_imu_topic:
                topics.append(writer.add_connection("/imu2", "sensor_msgs/msg/Imu", typestore=store))
            dt_imu = result.imu.dt
            gyro = result.imu.dtheta_b / dt_imu @ FRD_TO_FLU.T
            accel = result.imu.dv_b / dt_imu @ FRD_TO_FLU.T
            var_g = (result.imu_errors.gyro_arw * math.pi / 180 / 60) ** 2 / dt_imu
            var_a = (result.imu_errors.accel_vrw / 60) ** 2 / dt_imu
            no_orientation = np.zeros(9)
            no_orientation[0] = -1.0
            for ns, w, f in zip(unix_ns(result.imu.time), gyro, accel):
                msg = T["sensor_msgs/msg/Imu"](
                    header=header(ns, "imu_link"), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=no_orientation,
                    angular_velocity=Vector3(x=w[0], y=w[1], z=w[2]),
                    angular_velocity_covariance=np.diag([var_g] * 3).ravel(),
                    linear_acceleration=Vector3(x=f[0], y=f[1], z=f[2]),
                    linear_acceleration_covariance=np.diag([var_a] * 3).ravel())
                data = serialize(msg, "sensor_msgs/msg/Imu")
                for conn in topics:
                    messages.append((int(ns), conn, data))
        g = result.gnss
        if gnss:
            c = writer.add_connection("/fix", "sensor_msgs/msg/NavSatFix", typestore=store)
            Status = T["sensor_msgs/msg/NavSatStatus"]
            for k, ns in enumerate(unix_ns(g.time)):
                s = g.sigma_ned[k]
                cov = np.diag([s[1] ** 2, s[0] ** 2, s[2] ** 2]).ravel()   # E, N, U
                msg = T["sensor_msgs/msg/NavSatFix"](
                    header=header(ns, "gps"), status=Status(status=0, service=1),
                    latitude=float(g.lat[k]), longitude=float(g.lon[k]),
                    altitude=float(g.height[k]), position_covariance=cov,
                    position_covariance_type=2)
                messages.append((int(ns), c, serialize(msg, "sensor_msgs/msg/NavSatFix")))
        if twist:
            c = writer.add_connection("/fix_velocity", "geometry_msgs/msg/TwistWithCovarianceStamped",
                                      typestore=store)
            v_enu = ned_to_enu(g.vel_ned)
            for k, ns in enumerate(unix_ns(g.time)):
                s = g.sigma_vel[k]
                cov = np.zeros((6, 6))
                cov[:3, :3] = np.diag([s[1] ** 2, s[0] ** 2, s[2] ** 2])
                cov[3:, 3:] = np.eye(3)
                tw = T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](
                        linear=Vector3(x=v_enu[k, 0], y=v_enu[k, 1], z=v_enu[k, 2]),
                        angular=Vector3(x=0.0, y=0.0, z=0.0)),
                    covariance=cov.ravel())
                msg = T["geometry_msgs/msg/TwistWithCovarianceStamped"](header=header(ns, "gps"),
                                                                        twist=tw)
                messages.append((int(ns), c, serialize(msg, "geometry_msgs/msg/TwistWithCovarianceStamped")))
        if odometer:
            c = writer.add_connection("/wheel", "geometry_msgs/msg/TwistStamped", typestore=store)
            speed = np.linalg.norm(result.truth.states.v_eb_n, axis=1)
            for ns, v in zip(unix_ns(result.truth.time)[::10], speed[::10]):
                msg = T["geometry_msgs/msg/TwistStamped"](
                    header=header(ns, "base_link"),
                    twist=T["geometry_msgs/msg/Twist"](linear=Vector3(x=float(v), y=0.0, z=0.0),
                                                       angular=Vector3(x=0.0, y=0.0, z=0.0)))
                messages.append((int(ns), c, serialize(msg, "geometry_msgs/msg/TwistStamped")))
        if other_topic:
            c = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
            messages.append((int(unix_ns([result.t0])[0]), c,
                             serialize(T["std_msgs/msg/String"](data="hello"), "std_msgs/msg/String")))
        if tf_static:
            c = writer.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=store)
            transforms = [T["geometry_msgs/msg/TransformStamped"](
                header=header(int(unix_ns([result.t0])[0]), parent), child_frame_id=child,
                transform=T["geometry_msgs/msg/Transform"](
                    translation=Vector3(x=t[0], y=t[1], z=t[2]),
                    rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])))
                for parent, child, t, q in tf_static]
            messages.append((int(unix_ns([result.t0])[0]), c, serialize(
                T["tf2_msgs/msg/TFMessage"](transforms=transforms), "tf2_msgs/msg/TFMessage")))
        for ns, conn, data in sorted(messages, key=lambda m: m[0]):
            writer.write(conn, ns, data)
    return path


def write_ubx(path, result, week=WEEK):
    """One UBX-NAV-PVT per fix (pyubx2 generation), 3D fixes with gnssFixOk; lat/lon rounded
    to the message's 1e-7 deg (pyubx2 truncates a float it is given)."""
    from pyubx2 import GET, UBXMessage
    g = result.gnss
    out = bytearray()
    for k in range(len(g.time)):
        utc = utc_of(g.time[k], week)
        whole = utc.replace(microsecond=0)
        msg = UBXMessage(
            "NAV", "NAV-PVT", GET, iTOW=int(round(g.time[k] * 1000)), year=whole.year,
            month=whole.month, day=whole.day, hour=whole.hour, min=whole.minute,
            second=whole.second, validDate=1, validTime=1, fullyResolved=1, tAcc=20,
            nano=utc.microsecond * 1000, fixType=3, gnssFixOk=1, numSV=14,
            lon=round(float(g.lon[k]), 7), lat=round(float(g.lat[k]), 7), height=int(round(g.height[k] * 1000)),
            hMSL=int(round((g.height[k] - 36.7) * 1000)),
            hAcc=int(round(g.sigma_ned[k, 0] * 1000)), vAcc=int(round(g.sigma_ned[k, 2] * 1000)),
            velN=int(round(g.vel_ned[k, 0] * 1000)), velE=int(round(g.vel_ned[k, 1] * 1000)),
            velD=int(round(g.vel_ned[k, 2] * 1000)),
            gSpeed=int(round(math.hypot(g.vel_ned[k, 0], g.vel_ned[k, 1]) * 1000)),
            sAcc=int(round(g.sigma_vel[k, 0] * 1000)), pDOP=1.2)
        out += msg.serialize()
    path.write_bytes(bytes(out))
    return path


GEOID_SEPARATION = 36.71           # m, written in GGA


def write_nmea(path, result, week=WEEK, gst=True, rmc=True, hdop=0.9):
    """GGA + GST + RMC per fix (pynmeagps generation), at a receiver's precision: time 0.01 s,
    lat/lon 1e-7 arc minutes (high-precision mode), altitude 1 mm, speed 0.001 kn, course 0.01 deg."""
    from pynmeagps import GET, NMEAMessage
    g = result.gnss
    lines = []
    for k in range(len(g.time)):
        utc = utc_of(g.time[k], week)
        t = (utc + dt.timedelta(microseconds=5000)).time()        # to 0.01 s, as printed
        t = t.replace(microsecond=(t.microsecond // 10000) * 10000)
        lat, lon = float(g.lat[k]), float(g.lon[k])
        common = dict(lat=lat, NS="N" if lat >= 0 else "S", lon=lon, EW="E" if lon >= 0 else "W")
        lines.append(NMEAMessage(
            "GP", "GGA", GET, time=t, quality=1, numSV=14, HDOP=hdop,
            alt=round(float(g.height[k]) - GEOID_SEPARATION, 3), altUnit="M",
            sep=GEOID_SEPARATION, sepUnit="M", hpnmeamode=1, **common).serialize())
        if gst:
            lines.append(NMEAMessage(
                "GP", "GST", GET, time=t, rangeRms=1.0, stdMajor=float(g.sigma_ned[k, 0]),
                stdMinor=float(g.sigma_ned[k, 1]), orient=0.0, stdLat=float(g.sigma_ned[k, 0]),
                stdLong=float(g.sigma_ned[k, 1]), stdAlt=float(g.sigma_ned[k, 2])).serialize())
        if rmc:
            vn, ve = g.vel_ned[k, 0], g.vel_ned[k, 1]
            knots = math.hypot(vn, ve) / (1852.0 / 3600.0)
            course = math.degrees(math.atan2(ve, vn)) % 360.0
            lines.append(NMEAMessage(
                "GP", "RMC", GET, time=t, status="A", spd=round(knots, 3), cog=round(course, 2),
                date=utc.date(), mv="", mvEW="", posMode="A", hpnmeamode=1, **common).serialize())
    path.write_bytes(b"".join(lines))
    return path


def write_pos(path, result, week=WEEK, form="date", velocity=True):
    """An RTKLIB .pos as rnx2rtkp prints it: header, GPST time, llh in degrees (9 decimals),
    Q, ns, sdn..sdun (4 decimals), age, ratio, and demo5's velocity columns."""
    g = result.gnss
    head = ["% program   : RNX2RTKP ver.demo5 b34k",
            "% (lat/lon/height=WGS84/ellipsoidal,Q=1:fix,2:float,3:sbas,4:dgps,5:single,6:ppp,ns=# of satellites)",
            "%  GPST                  latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   "
            "sde(m)   sdu(m)  sdne(m)  sdeu(m)  sdun(m) age(s)  ratio"
            + ("    vn(m/s)    ve(m/s)    vu(m/s)      sdvn     sdve     sdvu    sdvne    sdveu    sdvun"
               if velocity else "")]
    rows = []
    for k in range(len(g.time)):
        if form == "date":
            gpst = GPS_EPOCH + dt.timedelta(weeks=week, seconds=float(g.time[k]))
            stamp = gpst.strftime("%Y/%m/%d %H:%M:%S.") + f"{gpst.microsecond // 1000:03d}"
        else:
            stamp = f"{week:4d} {g.time[k]:10.3f}"
        s = g.sigma_ned[k]
        row = (f"{stamp} {g.lat[k]:14.9f} {g.lon[k]:14.9f} {g.height[k]:10.4f} {1:3d} {12:3d} "
               f"{s[0]:8.4f} {s[1]:8.4f} {s[2]:8.4f} {0.0:8.4f} {0.0:8.4f} {0.0:8.4f} {0.0:6.2f} {0.0:6.1f}")
        if velocity:
            v, sv = g.vel_ned[k], g.sigma_vel[k]
            row += (f" {v[0]:10.5f} {v[1]:10.5f} {-v[2]:10.5f} {sv[0]:8.4f} {sv[1]:8.4f} {sv[2]:8.4f}"
                    f" {0.0:8.4f} {0.0:8.4f} {0.0:8.4f}")
        rows.append(row)
    path.write_text("\n".join(head + rows) + "\n")
    return path


def write_i2nav(folder, result):
    """KF-GINS text files: imu.txt (7 columns of increments), gnss.txt (7 columns with STD),
    truth.nav (11 columns, week 0)."""
    i = result.imu
    imu = np.column_stack([i.time, i.dtheta_b, i.dv_b])
    np.savetxt(folder / "imu.txt", imu, fmt="%.17g")
    g = result.gnss
    np.savetxt(folder / "gnss.txt", np.column_stack([g.time, g.lat, g.lon, g.height, g.sigma_ned]),
               fmt=["%.9f", "%.12f", "%.12f", "%.6f", "%.6f", "%.6f", "%.6f"])
    t = result.truth
    nav = np.column_stack([np.zeros(len(t.time)), t.time, t.lat_deg, t.lon_deg, t.height,
                           t.states.v_eb_n, t.euler_deg])
    np.savetxt(folder / "truth.nav", nav, fmt="%.12f")
    return folder / "imu.txt", folder / "gnss.txt", folder / "truth.nav"
