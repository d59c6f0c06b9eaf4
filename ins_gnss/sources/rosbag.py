"""ROS 1 `.bag` and ROS 2 bags (sqlite3 `.db3`, MCAP, or the bag folder) via `rosbags`.

Messages read (definitions from ROS common_interfaces):
- sensor_msgs/Imu: angular_velocity (rad/s) and linear_acceleration (m/s^2, specific force) in
  the IMU's frame, whose axes are forward-left-up by REP 103 / REP 145; converted to our body
  forward-right-down (axes.C_FLU_FRD; `imu_axes='frd'` skips it for drivers that publish FRD).
  "If you have no estimate for one of the data elements ... set element 0 of the associated
  covariance matrix to -1": such a topic is refused. Written as the rates form (each sample taken
  as the mean over the interval since the previous one). A positive, constant covariance
  diagonal gives the noise densities noted in config.toml: ARW = sigma sqrt(dt).
- sensor_msgs/NavSatFix: latitude, longitude (deg), altitude ("Positive is above the WGS 84
  ellipsoid"); position_covariance "East, North, and Up (ENU), in row-major order" (m^2),
  converted to sigma north, east, down; covariance_type UNKNOWN (0) = no sigma. Fixes with
  status.status = STATUS_NO_FIX (-1) or a NaN coordinate are skipped.
- velocity: geometry_msgs/TwistStamped or TwistWithCovarianceStamped whose twist.linear is the
  antenna velocity in east-north-up, as the u-blox and nmea_navsat drivers publish it (the
  topic with the fix's frame_id is picked automatically, else `velocity_topic`); the
  covariance's linear block (rows/columns 0-2 of the 6x6, ENU) gives sigma_vn, sigma_ve,
  sigma_vd. A fix takes the twist with the same stamp (within VELOCITY_MATCH s).
- odometer (`odometer_topic` only): nav_msgs/Odometry twist.twist.linear.x, or a
  TwistStamped / TwistWithCovarianceStamped linear.x: the forward speed (m/s, signed).

Lever arm: from the static transforms (tf2_msgs/TFMessage on /tf_static), where they link the
Imu's header.frame_id to the NavSatFix's: the position of the fix's frame origin in the IMU
frame, composed along the tree (p_parent = R p_child + t per transform), then FLU -> FRD.

Time: header.stamp (sec, nanosec) of each message, UNIX time as stamped; messages are sorted by
it and exact repeats dropped.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..units import RAD_TO_DEG_PER_ROOT_HOUR    # deg/sqrt(h) per rad/sqrt(s)
from . import axes
from .optional import require
from .streams import (NO_VELOCITY_SIGMA, GnssStream, ImuStream, OdometerStream, Source,
                      drop_repeats)
from .timebase import GpsTime

IMU_TYPE = "sensor_msgs/msg/Imu"
FIX_TYPE = "sensor_msgs/msg/NavSatFix"
TF_TYPE = "tf2_msgs/msg/TFMessage"
TF_STATIC_TOPIC = "/tf_static"
TWIST_TYPES = ("geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/TwistWithCovarianceStamped")
ODOMETER_TYPES = ("nav_msgs/msg/Odometry",) + TWIST_TYPES
STATUS_NO_FIX = -1
COVARIANCE_TYPE_UNKNOWN = 0
VELOCITY_MATCH = 0.005          # s: largest stamp difference between a fix and its twist
M_S_TO_M_S_PER_ROOT_HOUR = 60.0                    # m/s/sqrt(h) per m/s/sqrt(s)


def is_bag(path: Path) -> bool:
    return (path.suffix in (".bag", ".db3", ".mcap")
            or (path.is_dir() and (path / "metadata.yaml").exists()))


def _open(path: Path):
    rosbags = require("rosbags", "ros", "ROS bags", path)
    highlevel, typesys = rosbags.highlevel, rosbags.typesys
    store = typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)
    try:
        reader = highlevel.AnyReader([path], default_typestore=store)
        reader.open()
    except FileNotFoundError as exc:
        raise InputError(f"{path}: not a ROS bag ({exc})") from None
    except Exception as exc:        # rosbags, sqlite3 and mcap errors alike
        raise InputError(f"{path}: cannot be read as a ROS bag "
                         f"({exc.__class__.__name__}: {exc})".replace("\n", " ")) from None
    return reader


def _pick(path, topics, types, requested, what, option):
    """The topic of one of `types`: the requested one, or the only one; None if there is none."""
    candidates = {name: info for name, info in topics.items() if info.msgtype in types}
    listing = ", ".join(f"{n} ({i.msgtype.split('/')[-1]}, {i.msgcount} messages)"
                        for n, i in sorted(candidates.items())) or "none"
    if requested is not None:
        if requested not in topics:
            raise InputError(f"{path}: {option} {requested}: no such topic ({what} topics: "
                             f"{listing})")
        if requested not in candidates:
            raise InputError(f"{path}: {option} {requested}: is {topics[requested].msgtype}, "
                             f"not {' or '.join(types)}")
        return requested
    if len(candidates) > 1:
        raise InputError(f"{path}: {len(candidates)} {what} topics, choose one with {option} "
                         f"({listing})")
    return next(iter(candidates), None)


def _messages(path, reader, topic):
    """(stamp seconds (n,) int64, nanoseconds (n,) int64, messages) of a topic, stamp order."""
    connections = [c for c in reader.connections if c.topic == topic]
    sec, nsec, msgs = [], [], []
    try:
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            sec.append(msg.header.stamp.sec)
            nsec.append(msg.header.stamp.nanosec)
            msgs.append(msg)
    except InputError:
        raise
    except Exception as exc:
        raise InputError(f"{path}: topic {topic}: message {len(msgs) + 1} cannot be read "
                         f"({exc.__class__.__name__}: {exc})".replace("\n", " ")) from None
    sec, nsec = np.array(sec, np.int64), np.array(nsec, np.int64)
    order = np.lexsort((nsec, sec))
    return sec[order], nsec[order], [msgs[i] for i in order]


def _vectors(items):
    return np.array([(v.x, v.y, v.z) for v in items], dtype=float).reshape(-1, 3)


def read(path, imu_topic=None, gnss_topic=None, velocity_topic=None, odometer_topic=None,
         imu_axes="flu", leap=None) -> Source:
    """Read a bag (see the module docstring); the topic arguments choose among several."""
    path = Path(path)
    if imu_axes not in ("flu", "frd"):
        raise InputError(f"--imu-axes: expected flu or frd, got {imu_axes!r}")
    reader = _open(path)
    try:
        topics = reader.topics
        source = Source(path, "rosbag", "unix")
        imu_name = _pick(path, topics, (IMU_TYPE,), imu_topic, "sensor_msgs/Imu", "--imu-topic")
        fix_name = _pick(path, topics, (FIX_TYPE,), gnss_topic, "sensor_msgs/NavSatFix",
                         "--gnss-topic")
        if imu_name is None and fix_name is None:
            found = ", ".join(f"{n} ({i.msgtype})" for n, i in sorted(topics.items())) or "none"
            raise InputError(f"{path}: no sensor_msgs/Imu topic and no sensor_msgs/NavSatFix "
                             f"topic (topics: {found})")
        imu_frame = None
        if imu_name is not None:
            source.imu, imu_frame = _imu(path, reader, imu_name, imu_axes, leap, source.skipped)
            source.notes.append(f"IMU: {imu_name} (sensor_msgs/Imu, {imu_axes.upper()} axes"
                                f"{' -> FRD' if imu_axes == 'flu' else ''})")
        if fix_name is not None:
            source.gnss, frame_id = _fixes(path, reader, fix_name, leap, source.skipped)
            source.notes.append(f"GNSS: {fix_name} (sensor_msgs/NavSatFix){source.gnss.what}")
            twist = _velocity_topic(path, reader, topics, velocity_topic, frame_id)
            if twist is not None:
                matched = _attach_velocity(path, reader, twist, source.gnss, leap)
                source.notes.append(f"GNSS velocity: {twist} ({topics[twist].msgtype.split('/')[-1]}, "
                                    f"ENU), {matched} of {len(source.gnss.lat)} fixes matched")
            if imu_frame is not None and TF_STATIC_TOPIC in topics \
                    and topics[TF_STATIC_TOPIC].msgtype == TF_TYPE:
                lever = _static_lever_arm(path, reader, imu_frame, frame_id)
                if lever is not None:
                    source.lever_arm_b = axes.flu_to_frd(lever) if imu_axes == "flu" else lever
                    source.notes.append(f"lever arm: {imu_frame} -> {frame_id} from "
                                        f"{TF_STATIC_TOPIC}: {np.round(source.lever_arm_b, 4).tolist()} "
                                        "m (FRD)")
        if odometer_topic is not None:
            name = _pick(path, topics, ODOMETER_TYPES, odometer_topic, "odometer",
                         "--odometer-topic")
            source.odometer = _odometer(path, reader, name, leap, source.skipped)
            source.notes.append(f"odometer: {name} (twist linear.x, m/s)")
    finally:
        reader.close()
    return source


def _stamp_of(topic, sec, nsec):
    """where(k) for drop_repeats: the topic and the stamp of message k (in stamp order)."""
    return lambda k: f"topic {topic} stamp {int(sec[k])}.{int(nsec[k]):09d}"


def _imu(path, reader, topic, imu_axes, leap, skipped) -> ImuStream:
    sec, nsec, msgs = _messages(path, reader, topic)
    if not msgs:
        raise InputError(f"{path}: topic {topic}: no messages")
    cov_g = np.array([m.angular_velocity_covariance for m in msgs], dtype=float)
    cov_a = np.array([m.linear_acceleration_covariance for m in msgs], dtype=float)
    for cov, what in ((cov_g, "angular_velocity"), (cov_a, "linear_acceleration")):
        if np.any(cov[:, 0] == -1.0):
            k = int(np.argmax(cov[:, 0] == -1.0)) + 1
            raise InputError(f"{path}: topic {topic}: message {k}: {what}_covariance[0] = -1, "
                             f"the driver publishes no {what}")
    gyro = _vectors([m.angular_velocity for m in msgs])
    accel = _vectors([m.linear_acceleration for m in msgs])
    if imu_axes == "flu":
        gyro, accel = axes.flu_to_frd(gyro), axes.flu_to_frd(accel)
    times = GpsTime.from_unix(sec, nsec, str(path), leap)
    times, gyro, accel, cov_g, cov_a, dropped = drop_repeats(
        times, gyro, accel, cov_g, cov_a, skipped=skipped, where=_stamp_of(topic, sec, nsec))
    stream = ImuStream(times, gyro, accel, "rates",
                       f", {dropped} repeated stamps dropped" if dropped else "")
    stream.noise = _noise(times, cov_g, cov_a)
    return stream, msgs[0].header.frame_id


def _static_lever_arm(path, reader, imu_frame, gnss_frame):
    """Translation of gnss_frame's origin in imu_frame (m, the IMU frame's axes) through the
    static transform tree, or None when the two frames are not linked."""
    edges = {}
    connections = [c for c in reader.connections if c.topic == TF_STATIC_TOPIC]
    for connection, _, raw in reader.messages(connections=connections):
        for tf in reader.deserialize(raw, connection.msgtype).transforms:
            parent, child = tf.header.frame_id.lstrip("/"), tf.child_frame_id.lstrip("/")
            q, t = tf.transform.rotation, tf.transform.translation
            R = axes.quaternion_to_dcm(q.x, q.y, q.z, q.w)
            t = np.array([t.x, t.y, t.z])
            edges.setdefault(parent, {})[child] = (R, t)           # pose of child in parent
            edges.setdefault(child, {})[parent] = (R.T, -R.T @ t)
    start, goal = imu_frame.lstrip("/"), gnss_frame.lstrip("/")
    if start == goal:
        return np.zeros(3)
    poses, todo = {start: (np.eye(3), np.zeros(3))}, [start]       # pose of frame in start
    while todo:
        frame = todo.pop()
        R0, t0 = poses[frame]
        for other, (R, t) in edges.get(frame, {}).items():
            if other not in poses:
                poses[other] = (R0 @ R, R0 @ t + t0)
                todo.append(other)
    return poses[goal][1] if goal in poses else None


def _noise(times, cov_g, cov_a):
    """Noise densities from a constant positive covariance diagonal: sigma sqrt(dt)."""
    dt = float(np.median(np.diff(times.seconds("gps-tow")))) if len(times) > 1 else 0.0
    out = {}
    for cov, key, unit in ((cov_g, "gyro_arw", RAD_TO_DEG_PER_ROOT_HOUR),
                           (cov_a, "accel_vrw", M_S_TO_M_S_PER_ROOT_HOUR)):
        diag = cov[:, [0, 4, 8]]
        if dt > 0 and np.all(diag > 0) and np.ptp(diag) <= 1e-12 * diag.max():
            out[key] = float(np.sqrt(diag.mean() * dt) * unit)
    return out


def _fixes(path, reader, topic, leap, skipped):
    sec, nsec, msgs = _messages(path, reader, topic)
    status = np.array([m.status.status for m in msgs], dtype=int)
    llh = np.array([(m.latitude, m.longitude, m.altitude) for m in msgs], dtype=float).reshape(-1, 3)
    cov = np.array([m.position_covariance for m in msgs], dtype=float).reshape(-1, 9)
    cov_type = np.array([m.position_covariance_type for m in msgs], dtype=int)
    keep = (status != STATUS_NO_FIX) & np.isfinite(llh).all(axis=1)
    no_fix, nan = int(np.sum(status == STATUS_NO_FIX)), int(np.sum(~np.isfinite(llh).all(axis=1)))
    if not keep.any():
        raise InputError(f"{path}: topic {topic}: no usable fix among {len(msgs)} messages "
                         f"({no_fix} with status NO_FIX, {nan} with NaN coordinates)")
    for k in np.flatnonzero(~keep).tolist():
        skipped.add(_stamp_of(topic, sec, nsec)(k), "NavSatFix without a fix",
                    "status NO_FIX" if status[k] == STATUS_NO_FIX else "NaN coordinates")
    times = GpsTime.from_unix(sec[keep], nsec[keep], str(path), leap)
    llh, cov, cov_type, status = llh[keep], cov[keep], cov_type[keep], status[keep]
    times, llh, cov, cov_type, status, dropped = drop_repeats(
        times, llh, cov, cov_type, status, skipped=skipped,
        where=_stamp_of(topic, sec[keep], nsec[keep]))
    known = cov_type != COVARIANCE_TYPE_UNKNOWN
    sigma = None
    if known.any():
        sigma = axes.enu_covariance_to_ned_sigma(cov)
        sigma[~known] = np.nan                       # filled with the defaults by load()
    what = (f", {len(llh)} fixes, {no_fix} NO_FIX and {nan} NaN skipped"
            + (f", {dropped} repeated stamps dropped" if dropped else "")
            + ("" if known.all() else f", {int(np.sum(~known))} without covariance"))
    stream = GnssStream(times, llh[:, 0], llh[:, 1], llh[:, 2], sigma_ned=sigma,
                        extra={"status": status.astype(float)}, what=what)
    return stream, msgs[0].header.frame_id if msgs else ""


def _velocity_topic(path, reader, topics, requested, frame_id):
    if requested is not None:
        return _pick(path, topics, TWIST_TYPES, requested, "twist", "--velocity-topic")
    candidates = [n for n, i in topics.items() if i.msgtype in TWIST_TYPES]
    same_frame = []
    for name in candidates:
        connections = [c for c in reader.connections if c.topic == name]
        for connection, _, raw in reader.messages(connections=connections):
            if reader.deserialize(raw, connection.msgtype).header.frame_id == frame_id:
                same_frame.append(name)
            break
    if len(same_frame) > 1:
        raise InputError(f"{path}: {len(same_frame)} twist topics in the fix's frame "
                         f"{frame_id!r}, choose one with --velocity-topic ({', '.join(same_frame)})")
    return same_frame[0] if same_frame else None


def _linear(msg):
    """(ENU velocity (3,), covariance 3x3 or None) of a TwistStamped / TwistWithCovarianceStamped."""
    twist = msg.twist
    if hasattr(twist, "covariance"):
        c = np.asarray(twist.covariance, dtype=float).reshape(6, 6)[:3, :3]
        return twist.twist.linear, (c if np.all(np.diag(c) > 0) else None)
    return twist.linear, None


def _attach_velocity(path, reader, topic, gnss: GnssStream, leap) -> int:
    """Velocity (NED) and its sigma for the fixes with a twist of the same stamp; the others get
    zero velocity with NO_VELOCITY_SIGMA. Returns the number matched."""
    sec, nsec, msgs = _messages(path, reader, topic)
    if not msgs:
        return 0
    t_twist = GpsTime.from_unix(sec, nsec, str(path), leap).seconds("gps")
    t_fix = gnss.times.seconds("gps")
    pairs = [_linear(m) for m in msgs]
    v_enu = _vectors([p[0] for p in pairs])
    cov = [p[1] for p in pairs]
    j = np.clip(np.searchsorted(t_twist, t_fix), 1, len(t_twist) - 1) if len(t_twist) > 1 \
        else np.zeros(len(t_fix), int)
    j = np.where(np.abs(t_twist[j - 1] - t_fix) < np.abs(t_twist[j] - t_fix), j - 1, j) \
        if len(t_twist) > 1 else j
    ok = np.abs(t_twist[j] - t_fix) <= VELOCITY_MATCH
    if not ok.any():
        return 0
    vel = np.zeros((len(t_fix), 3))
    vel[ok] = axes.enu_to_ned(v_enu[j[ok]])
    sigma = np.full((len(t_fix), 3), NO_VELOCITY_SIGMA)
    with_cov = np.array([cov[k] is not None for k in j]) & ok
    if with_cov.any():
        sigma[with_cov] = axes.enu_covariance_to_ned_sigma(
            np.array([cov[k].ravel() for k in j[with_cov]]))
    sigma[ok & ~with_cov] = np.nan                   # the default [gnss] sigma_velocity
    gnss.vel_ned, gnss.sigma_vel = vel, sigma
    return int(ok.sum())


def _odometer(path, reader, topic, leap, skipped) -> OdometerStream:
    sec, nsec, msgs = _messages(path, reader, topic)
    if not msgs:
        raise InputError(f"{path}: topic {topic}: no messages")
    speed = np.array([(m.twist.twist.linear.x if hasattr(m.twist, "twist") else m.twist.linear.x)
                      for m in msgs], dtype=float)
    times, speed, _ = drop_repeats(GpsTime.from_unix(sec, nsec, str(path), leap), speed,
                                   skipped=skipped, where=_stamp_of(topic, sec, nsec))
    return OdometerStream(times, speed)
