"""CSV schemas of INTERFACE.md: reading with validation at the edge, atomic writing.

Reading never knows about the filter. Every problem raises InputError naming the file and the
row (1-based line number in the file, the header being line 1) or the column.
"""
from __future__ import annotations

import io as _io
import math
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .errors import InputError

IMU_INCREMENT_COLUMNS = ("time", "dtheta_x", "dtheta_y", "dtheta_z", "dvel_x", "dvel_y", "dvel_z")
IMU_RATE_COLUMNS = ("time", "gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z")
GNSS_POSITION_COLUMNS = ("time", "lat", "lon", "height")
GNSS_SIGMA_COLUMNS = ("sigma_n", "sigma_e", "sigma_d")
GNSS_VELOCITY_COLUMNS = ("vel_n", "vel_e", "vel_d")
GNSS_VELOCITY_SIGMA_COLUMNS = ("sigma_vn", "sigma_ve", "sigma_vd")
TRUTH_COLUMNS = ("time", "lat", "lon", "height", "vel_n", "vel_e", "vel_d", "roll", "pitch", "yaw")
SOLUTION_COLUMNS = TRUTH_COLUMNS + (
    "pos_std_n", "pos_std_e", "pos_std_d", "vel_std_n", "vel_std_e", "vel_std_d",
    "roll_std", "pitch_std", "yaw_std",
    "gyro_bias_x", "gyro_bias_y", "gyro_bias_z", "accel_bias_x", "accel_bias_y", "accel_bias_z")


def _header(path: Path) -> list[str]:
    try:
        with open(path, "r", newline="") as fh:
            line = fh.readline()
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, not a CSV file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot be read ({exc.__class__.__name__}: {exc})") from None
    names = [h.strip() for h in line.strip().split(",")]
    if not line.strip() or not names or names == [""]:
        raise InputError(f"{path}: empty file, expected a header row")
    return names


def _locate_bad_value(path: Path, ncols: int) -> str:
    """Scan the file for the first row that is not ncols finite numbers; describe it."""
    with open(path, "r", newline="") as fh:
        fh.readline()
        for lineno, line in enumerate(fh, start=2):
            if not line.strip():
                continue
            fields = line.strip().split(",")
            if len(fields) != ncols:
                return f"row {lineno}: {len(fields)} values, the header has {ncols}"
            for value in fields:
                try:
                    x = float(value)
                except ValueError:
                    return f"row {lineno}: {value.strip()!r} is not a number"
                if not math.isfinite(x):
                    return f"row {lineno}: value {value.strip()!r} is not finite"
    return "unreadable values"


def read_table(path, required=(), what="CSV") -> dict[str, np.ndarray]:
    """Read a numeric CSV with a header row into {column: float array}.

    Raises InputError for a missing file, a missing column from `required` (naming the closest
    misspelling), non-numeric, NaN or infinite values (naming the row), or no data rows.
    """
    path = Path(path)
    names = _header(path)
    missing = [c for c in required if c not in names]
    if missing:
        raise InputError(f"{path}: missing column {missing[0]!r} in the {what} header "
                         f"(found: {','.join(names)})")
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise InputError(f"{path}: column {dup!r} appears twice in the header")
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, dtype=float)
    except ValueError:
        raise InputError(f"{path}: {_locate_bad_value(path, len(names))}") from None
    if data.shape[0] == 0:
        raise InputError(f"{path}: no data rows after the header")
    if data.shape[1] != len(names):
        raise InputError(f"{path}: {_locate_bad_value(path, len(names))}")
    finite = np.isfinite(data)
    if not finite.all():
        row = int(np.argmin(finite.all(axis=1)))
        col = int(np.argmin(finite[row]))
        raise InputError(f"{path}: row {row + 2}: column {names[col]!r} is {data[row, col]!r}, "
                         "expected a finite number")
    return {name: data[:, i] for i, name in enumerate(names)}


def check_time(path, time, what="time") -> None:
    """Strictly increasing time: name the first row where it repeats or goes backwards."""
    dt = np.diff(time)
    bad = np.flatnonzero(dt <= 0.0)
    if bad.size:
        k = int(bad[0]) + 1
        verb = "repeats" if dt[k - 1] == 0.0 else "goes backwards"
        raise InputError(f"{path}: row {k + 2}: {what} {verb} ({time[k]!r} after {time[k - 1]!r})")


@contextmanager
def atomic_output(path):
    """Open `path` for writing text through a temporary file in the same folder; rename on success.

    On any exception the temporary file is removed and `path` is left untouched.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"{path}: output folder {folder} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_table(path, columns: dict[str, np.ndarray], fmt: dict[str, str] | None = None) -> None:
    """Write {column: array} as CSV atomically; fmt maps a column to a printf format."""
    fmt = fmt or {}
    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    formats = [fmt.get(n, "%.9g") for n in names]
    with atomic_output(path) as fh:
        fh.write(",".join(names) + "\n")
        buffer = _io.StringIO()
        np.savetxt(buffer, data, delimiter=",", fmt=formats)
        fh.write(buffer.getvalue())


# ---------------------------------------------------------------------------- IMU and GNSS files
STANDARD_GRAVITY = 9.80665               # m/s^2 per g
MAX_PLAUSIBLE_RATE = 35.0                # rad/s (2000 deg/s, the largest common MEMS range)
PLAUSIBLE_SPECIFIC_FORCE = (2.0, 40.0)   # m/s^2: median |f| of any log on Earth lies inside


class ImuData:
    """IMU samples as increments over (t_{k-1}, t_k]: time (n,), dtheta_b (n, 3) rad,
    dv_b (n, 3) m/s. `form` is the input form ('increments' or 'rates'). The first row's
    interval start is unknown; `first_interval` is taken as the second row's."""

    def __init__(self, path, time, dtheta_b, dv_b, form):
        self.path, self.time, self.dtheta_b, self.dv_b, self.form = path, time, dtheta_b, dv_b, form

    def __len__(self):
        return len(self.time)


def read_imu(path) -> ImuData:
    """Read an IMU CSV of either INTERFACE.md form (detected from the header) and validate it:
    strictly increasing time, finite numbers, and units (rad, rad/s, m/s, m/s^2) plausible."""
    path = Path(path)
    names = _header(path)
    if all(c in names for c in IMU_INCREMENT_COLUMNS):
        form, columns = "increments", IMU_INCREMENT_COLUMNS
    elif all(c in names for c in IMU_RATE_COLUMNS):
        form, columns = "rates", IMU_RATE_COLUMNS
    else:
        inc = [c for c in IMU_INCREMENT_COLUMNS if c not in names]
        rate = [c for c in IMU_RATE_COLUMNS if c not in names]
        missing = inc if len(inc) <= len(rate) else rate
        raise InputError(f"{path}: missing IMU column {missing[0]!r} (expected "
                         f"{','.join(IMU_INCREMENT_COLUMNS)} or {','.join(IMU_RATE_COLUMNS)})")
    table = read_table(path, columns, "IMU")
    time = table["time"]
    if len(time) < 2:
        raise InputError(f"{path}: needs at least 2 IMU rows, found {len(time)}")
    check_time(path, time)
    a = np.column_stack([table[c] for c in columns[1:4]])
    b = np.column_stack([table[c] for c in columns[4:7]])
    dt = np.diff(time, prepend=2 * time[0] - time[1])
    if form == "rates":
        omega, f = a, b
        dtheta_b, dv_b = a * dt[:, None], b * dt[:, None]
    else:
        omega, f = a / dt[:, None], b / dt[:, None]
        dtheta_b, dv_b = a, b
    _check_imu_units(path, form, columns, omega, f)
    return ImuData(path, time, dtheta_b, dv_b, form)


def _check_imu_units(path, form, columns, omega, f):
    f_norm = np.median(np.linalg.norm(f, axis=1))
    low, high = PLAUSIBLE_SPECIFIC_FORCE
    what = "accelerometer" if form == "rates" else "velocity increment"
    cols = ",".join(columns[4:7])
    if f_norm < low:
        hint = " (in g instead of m/s^2?)" if 0.5 < f_norm < 2.0 else ""
        raise InputError(f"{path}: columns {cols}: median specific force {f_norm:.4g} m/s^2 is "
                         f"far below gravity, wrong {what} units{hint}")
    if f_norm > high:
        raise InputError(f"{path}: columns {cols}: median specific force {f_norm:.4g} m/s^2 is "
                         f"far above gravity, wrong {what} units")
    peak = np.abs(omega).max(axis=0)
    if peak.max() > MAX_PLAUSIBLE_RATE:
        k = int(np.argmax(peak))
        row = int(np.argmax(np.abs(omega[:, k]))) + 2
        raise InputError(f"{path}: row {row}: column {columns[1 + k]!r}: angular rate "
                         f"{omega[row - 2, k]:.4g} rad/s exceeds {MAX_PLAUSIBLE_RATE:g} rad/s "
                         "(deg/s instead of rad/s?)")


class GnssData:
    """GNSS fixes as arrays: time (n,), lat/lon (deg), height (m), sigma_ned (n, 3) m or None,
    vel_ned (n, 3) m/s or None, sigma_vel (n, 3) or None; `rows` are file line numbers."""

    def __init__(self, path, time, lat, lon, height, sigma_ned, vel_ned, sigma_vel):
        self.path, self.time, self.lat, self.lon, self.height = path, time, lat, lon, height
        self.sigma_ned, self.vel_ned, self.sigma_vel = sigma_ned, vel_ned, sigma_vel
        self.rows = np.arange(2, len(time) + 2)

    def __len__(self):
        return len(self.time)


def _optional_block(path, table, names, columns, what):
    present = [c for c in columns if c in names]
    if not present:
        return None
    if len(present) != len(columns):
        missing = [c for c in columns if c not in names]
        raise InputError(f"{path}: {what} columns incomplete: missing {missing[0]!r}")
    return np.column_stack([table[c] for c in columns])


def read_gnss(path) -> GnssData:
    """Read and validate a GNSS CSV (INTERFACE.md): lat/lon in degrees, sigmas > 0."""
    path = Path(path)
    table = read_table(path, GNSS_POSITION_COLUMNS, "GNSS")
    names = list(table)
    time = table["time"]
    check_time(path, time)
    lat, lon, height = table["lat"], table["lon"], table["height"]
    for name, values, bound in (("lat", lat, 90.0), ("lon", lon, 360.0)):
        bad = np.flatnonzero(np.abs(values) > bound)
        if bad.size:
            raise InputError(f"{path}: row {bad[0] + 2}: {name} {values[bad[0]]!r} is out of "
                             f"range for degrees")
    bad = np.flatnonzero(np.abs(height) > 1.0e6)
    if bad.size:
        raise InputError(f"{path}: row {bad[0] + 2}: height {height[bad[0]]!r} m is implausible")
    sigma = _optional_block(path, table, names, GNSS_SIGMA_COLUMNS, "sigma")
    vel = _optional_block(path, table, names, GNSS_VELOCITY_COLUMNS, "velocity")
    sigma_vel = _optional_block(path, table, names, GNSS_VELOCITY_SIGMA_COLUMNS, "velocity sigma")
    for block, cols in ((sigma, GNSS_SIGMA_COLUMNS), (sigma_vel, GNSS_VELOCITY_SIGMA_COLUMNS)):
        if block is not None and np.any(block <= 0):
            r, c = np.argwhere(block <= 0)[0]
            raise InputError(f"{path}: row {r + 2}: {cols[c]} must be > 0, got {block[r, c]!r}")
    if vel is not None and np.abs(vel).max() > 1000.0:
        r, c = np.unravel_index(np.argmax(np.abs(vel)), vel.shape)
        raise InputError(f"{path}: row {r + 2}: {GNSS_VELOCITY_COLUMNS[c]} {vel[r, c]!r} m/s "
                         "is implausible")
    return GnssData(path, time, lat, lon, height, sigma, vel, sigma_vel)
