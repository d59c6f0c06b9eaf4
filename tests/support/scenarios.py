"""Simulated inputs shared by the tests: a simulator result as the (ImuData, GnssData, Config)
that `pipeline.navigate` and the Navigator take (the simulator's data are datafiles' classes: only
the config is parsed), and hand-made truth tracks with known answers for evaluate and plot."""
import math

import numpy as np
import pymap3d

from ins_gnss.config import parse_config


def as_inputs(result):
    return result.imu, result.gnss, parse_config(result.config, "sim")


def straight_track(duration=60.0, rate=10.0, t0=400000.0, speed=10.0, course_deg=45.0,
                   yaw_deg=45.0):
    """A truth dict: constant velocity on a straight line from (35 N, 139 E, 50 m)."""
    t = t0 + np.arange(0.0, duration + 0.5 / rate, 1.0 / rate)
    s = speed * (t - t0)
    c = math.radians(course_deg)
    lat, lon, h = pymap3d.ned2geodetic(s * math.cos(c), s * math.sin(c), 0.0 * s, 35.0, 139.0, 50.0)
    n = t.size
    return {"time": t, "lat": np.asarray(lat), "lon": np.asarray(lon), "height": np.asarray(h),
            "vel_n": np.full(n, speed * math.cos(c)), "vel_e": np.full(n, speed * math.sin(c)),
            "vel_d": np.zeros(n), "roll": np.zeros(n), "pitch": np.zeros(n),
            "yaw": np.full(n, yaw_deg % 360.0)}


def offset(truth, dn=0.0, de=0.0, dd=0.0):
    """A solution = truth displaced by (dn, de, dd) m in the local NED at each truth point."""
    sol = {k: np.array(v, dtype=float) for k, v in truth.items()}
    lat, lon, h = pymap3d.ned2geodetic(dn, de, dd, truth["lat"], truth["lon"], truth["height"])
    sol["lat"], sol["lon"], sol["height"] = np.asarray(lat), np.asarray(lon), np.asarray(h)
    return sol


def with_sigma(sol, pos=1.0, vel=0.1, att=0.5):
    n = sol["time"].size
    for a in "ned":
        sol[f"pos_std_{a}"] = np.full(n, pos)
        sol[f"vel_std_{a}"] = np.full(n, vel)
    for a in ("roll", "pitch", "yaw"):
        sol[f"{a}_std"] = np.full(n, att)
    return sol
