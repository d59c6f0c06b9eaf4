"""What no navigation input can be: the bounds the file readers (datafiles) and the push_* API
(Navigator, measurements.gnss) share, so that a value refused in a file is refused when a
pipeline pushes it, and the reverse."""

MAX_ABS_LAT_DEG = 90.0                   # deg
MAX_ABS_LON_DEG = 360.0                  # deg: both the -180..180 and the 0..360 conventions
MAX_PLAUSIBLE_HEIGHT = 1.0e6             # m above the ellipsoid, either way (1000 km)
MAX_PLAUSIBLE_GNSS_VELOCITY = 1000.0     # m/s per NED component
MAX_PLAUSIBLE_GNSS_SIGMA = 1.0e5         # m: a fix's position 1-sigma per NED axis (100 km)
MAX_PLAUSIBLE_GNSS_VELOCITY_SIGMA = 1.0e3    # m/s: a fix's velocity 1-sigma per NED axis
MAX_PLAUSIBLE_RATE = 35.0                # rad/s (2000 deg/s, the largest common MEMS range)
PLAUSIBLE_SPECIFIC_FORCE = (2.0, 40.0)   # m/s^2: median |f| of any log on Earth lies inside


def specific_force_verdict(f_median):
    """None when a log's median |f| (m/s^2) lies within PLAUSIBLE_SPECIFIC_FORCE (about 1 g);
    else what is wrong, as "far below gravity" or "far above gravity", and a unit hint ("" or
    " (in g instead of m/s^2?)")."""
    low, high = PLAUSIBLE_SPECIFIC_FORCE
    if f_median < low:
        return "far below gravity", " (in g instead of m/s^2?)" if 0.5 < f_median else ""
    if f_median > high:
        return "far above gravity", ""
    return None

DEFAULT_QUALITY_POSITION_STD = 50.0   # m: horizontal 1-sigma past which a solution epoch is
                                      # flagged ([filter] quality_position_std's default)
