"""The file schemas of docs/formats.md: IMU, GNSS, truth and solution tables, validated at the
edge, and atomic writing.

Tables are CSV or Parquet, chosen by the file extension (tables.py reads and writes both with
pyarrow); the column names and units are the same in both. Reading never knows about the filter.
Every problem raises InputError naming the file and the row (CSV: the line in the file, the
header being line 1; Parquet: the data row, the first being 1) or the column.

An IMU file is read in blocks (ImuStream), so a run holds only the start of the log and one
block at a time; the checks that need the whole file (time strictly increasing, plausible units)
run block by block, and those that look at the whole log finish at its end.
"""
from __future__ import annotations

import itertools
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from . import tables
from .limits import (MAX_ABS_LAT_DEG, MAX_ABS_LON_DEG, MAX_PLAUSIBLE_GNSS_SIGMA,
                     MAX_PLAUSIBLE_GNSS_VELOCITY, MAX_PLAUSIBLE_GNSS_VELOCITY_SIGMA,
                     MAX_PLAUSIBLE_HEIGHT, MAX_PLAUSIBLE_RATE, PLAUSIBLE_SPECIFIC_FORCE,
                     specific_force_verdict)
from .errors import InputError
from .outputs import OutputSet
from .units import STANDARD_GRAVITY  # noqa: F401 (datafiles.STANDARD_GRAVITY: m/s^2 per g)

IMU_INCREMENT_COLUMNS = ("time", "dtheta_x", "dtheta_y", "dtheta_z", "dvel_x", "dvel_y", "dvel_z")
IMU_RATE_COLUMNS = ("time", "gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z")
GNSS_POSITION_COLUMNS = ("time", "lat", "lon", "height")
GNSS_SIGMA_COLUMNS = ("sigma_n", "sigma_e", "sigma_d")
GNSS_VELOCITY_COLUMNS = ("vel_n", "vel_e", "vel_d")
GNSS_VELOCITY_SIGMA_COLUMNS = ("sigma_vn", "sigma_ve", "sigma_vd")
GNSS_COLUMNS = (GNSS_POSITION_COLUMNS + GNSS_SIGMA_COLUMNS + GNSS_VELOCITY_COLUMNS
                + GNSS_VELOCITY_SIGMA_COLUMNS)
TRUTH_COLUMNS = ("time", "lat", "lon", "height", "vel_n", "vel_e", "vel_d", "roll", "pitch", "yaw")
SOLUTION_COLUMNS = TRUTH_COLUMNS + (
    "pos_std_n", "pos_std_e", "pos_std_d", "vel_std_n", "vel_std_e", "vel_std_d",
    "roll_std", "pitch_std", "yaw_std",
    "gyro_bias_x", "gyro_bias_y", "gyro_bias_z", "accel_bias_x", "accel_bias_y", "accel_bias_z")


def read_table(path, required=(), what="CSV", optional=(),
               unknown=True) -> dict[str, np.ndarray]:
    """Read a numeric CSV or Parquet table into {column: float array} (tables.py).

    Raises InputError for a missing file, a missing column from `required` (naming it, with the
    header found), a non-numeric, NaN or infinite value in a required or `optional` column
    (naming the row and the column), or no data rows. Other columns are kept while they hold
    numbers and dropped otherwise; with unknown=False they are not read (faster on wide files).
    """
    columns, _ = tables.read_columns(path, required, optional, what, with_rows=False,
                                     unknown=unknown)
    return columns


def check_time(path, time, what="time", rows=None, previous=None) -> None:
    """Strictly increasing time: name the first row where it repeats or goes backwards.
    rows: the row names (tables.Block.row) of the values (default: CSV lines from 2);
    previous: the time of the row before time[0], if any (block by block reading)."""
    time = np.asarray(time, dtype=float)
    full = time if previous is None else np.concatenate(([previous], time))
    dt = np.diff(full)
    bad = np.flatnonzero(dt <= 0.0)
    if bad.size:
        k = int(bad[0]) + 1                              # index in `full`
        i = k if previous is None else k - 1             # index in `time`
        row = rows(i) if rows is not None else f"row {i + 2}"
        verb = "repeats" if dt[k - 1] == 0.0 else "goes backwards"
        raise InputError(f"{path}: {row}: {what} {verb} ({float(full[k])!r} after "
                         f"{float(full[k - 1])!r})")


@contextmanager
def atomic_output(path, binary=False):
    """Open `path` for writing (text, or bytes with binary=True) through a temporary file in the
    same folder; rename on success, with the permissions a plain open() would give (umask).
    A folder, a special file, a link to anything but a regular file (a link to one is written
    through) or a missing or unwritable folder is refused with InputError (outputs.py).

    On any exception the temporary file is removed and `path` is left untouched. Several files
    that must appear together: outputs.OutputSet (write_table's `output`).
    """
    with OutputSet() as group:
        with group.file(path, binary) as fh:
            yield fh
        group.commit()


WRITE_BLOCK_ROWS = 65536        # rows converted at a time by write_table


def write_table(path, columns: dict[str, np.ndarray], fmt: dict[str, str] | None = None,
                output: OutputSet | None = None) -> None:
    """Write {column: array} atomically as CSV, or Parquet for a `.parquet` path. fmt maps a
    column to its precision as a printf format (default '%.9g'): CSV values are rounded to it
    and written as the shortest text of the rounded double (tables.rounded); Parquet keeps
    every double as it is. With `output` (an outputs.OutputSet) the table goes to a temporary
    that the set's commit() renames with the others."""
    fmt = fmt or {}
    names = list(columns)
    arrays = {n: np.atleast_1d(np.asarray(columns[n], dtype=float)) for n in names}
    rows = len(arrays[names[0]]) if names else 0
    with (atomic_output(path, binary=True) if output is None
          else output.file(path, binary=True)) as fh:
        writer = tables.TableWriter(fh, {n: fmt.get(n, "%.9g") for n in names},
                                    parquet=tables.is_parquet(path))
        try:
            for lo in range(0, max(rows, 1), WRITE_BLOCK_ROWS):
                writer.write({n: a[lo:lo + WRITE_BLOCK_ROWS] for n, a in arrays.items()})
        except BaseException:
            writer.abort()
            raise
        writer.close()


# ---------------------------------------------------------------------------- IMU and GNSS files
MAX_IMU_INTERVAL = 0.5                   # s: a median interval this long is no strapdown IMU
MILLISECOND = 1e-3                       # s per ms


class ImuData:
    """IMU samples as increments over (t_{k-1}, t_k]: time (n,), dtheta_b (n, 3) rad,
    dv_b (n, 3) m/s. `form` is the input form ('increments' or 'rates'). The first row's
    interval start is unknown; `first_interval` is taken as the second row's."""

    def __init__(self, path, time, dtheta_b, dv_b, form):
        self.path, self.time, self.dtheta_b, self.dv_b, self.form = path, time, dtheta_b, dv_b, form

    def __len__(self):
        return len(self.time)

    def part(self, lo, hi) -> "ImuData":
        return ImuData(self.path, self.time[lo:hi], self.dtheta_b[lo:hi], self.dv_b[lo:hi],
                       self.form)

    # the block interface of ImuStream, for arrays already in memory
    def head(self, rows) -> tuple["ImuData", bool]:
        return self, True

    def last_time(self) -> float:
        return float(self.time[-1])

    def blocks(self, first=0, rows=20000):
        """The samples from row `first` on, in ImuData blocks of at most `rows` rows."""
        for lo in range(first, len(self), rows):
            yield self.part(lo, lo + rows)


def _imu_form(path, names):
    if all(c in names for c in IMU_INCREMENT_COLUMNS):
        return "increments", IMU_INCREMENT_COLUMNS
    if all(c in names for c in IMU_RATE_COLUMNS):
        return "rates", IMU_RATE_COLUMNS
    inc = [c for c in IMU_INCREMENT_COLUMNS if c not in names]
    rate = [c for c in IMU_RATE_COLUMNS if c not in names]
    missing = inc if len(inc) <= len(rate) else rate
    raise InputError(f"{path}: missing IMU column {missing[0]!r} (expected "
                     f"{','.join(IMU_INCREMENT_COLUMNS)} or {','.join(IMU_RATE_COLUMNS)}; "
                     f"found: {','.join(names)})")


class ImuStream:
    """An IMU file (either form of docs/formats.md, detected from the header) read and validated
    block by block: finite numbers, strictly increasing time in seconds, plausible units (rad,
    rad/s, m/s, m/s^2). Rates are turned into increments (x dt).

    head(rows) reads (and keeps) the first blocks, blocks(first) yields everything from a row on,
    the head first; the file is read once. The median specific force is checked on the first
    block and, at the end, over the whole file.
    """

    def __init__(self, path, time_offset=0.0):
        self.path = Path(path)
        self.time_offset = float(time_offset)   # s added to every time stamp once validated
        self._reader = tables.TableReader(self.path, (), IMU_INCREMENT_COLUMNS + IMU_RATE_COLUMNS,
                                          "IMU")
        self.form, self.columns = _imu_form(self.path, self._reader.names)
        self._source = self._validated()
        self._head: list[ImuData] = []
        self._head_rows = 0
        self._complete = False
        self._last_time = None
        self.head(2)                       # the first block's errors come first

    def _pull(self) -> bool:
        block = next(self._source, None)
        if block is None:
            self._complete = True
            return False
        self._head.append(block)
        self._head_rows += len(block)
        return True

    def head(self, rows) -> tuple[ImuData, bool]:
        """(the first >= `rows` rows, or all of them; True if that is the whole file)."""
        while self._head_rows < rows and not self._complete:
            self._pull()
        if not self._head:
            raise InputError(f"{self.path}: no data rows after the header")
        data = _joined(self._head)
        self._head = [data]
        if self._complete:
            self._last_time = float(data.time[-1])
        return data, self._complete

    def last_time(self) -> float:
        """The time of the last row. Reads (and validates) the rest of the file without keeping
        it: for error messages; afterwards blocks() yields the head only."""
        if self._last_time is None:
            tail = None
            for tail in self._source:
                pass
            self._complete = True
            self._last_time = float((tail or self._head[-1]).time[-1])
        return self._last_time

    def blocks(self, first=0, rows=20000):
        """The samples from row `first` on in ImuData blocks of `rows` rows (the last one
        shorter): the blocks ImuData.blocks gives, whatever the file's own blocks are, so a
        run is the same from a CSV or a Parquet file or from memory. The head is released as
        it is passed."""
        head, self._head = self._head, []
        pieces, count, skip = [], 0, first
        for block in itertools.chain(head, self._source):
            if skip >= len(block):
                skip -= len(block)
                continue
            block, skip = block.part(skip, len(block)), 0
            while len(block):
                take = min(rows - count, len(block))
                pieces.append(block.part(0, take))
                count += take
                block = block.part(take, len(block))
                if count == rows:
                    yield _joined(pieces)
                    pieces, count = [], 0
        if pieces:
            yield _joined(pieces)

    def _validated(self):
        """The file's rows as validated ImuData blocks (increments)."""
        path, form, columns = self.path, self.form, self.columns
        previous = None                      # time of the last row of the previous block
        checks = _UnitChecks(path, form, columns)
        pending = None                       # a first block of one row waits for the next
        for block in self._reader.blocks():
            if not len(block):
                continue
            if pending is not None:
                block, pending = tables.join_blocks(pending, block), None
            if previous is None and len(block) < 2:
                pending = block
                continue
            data = np.column_stack([block.columns[c] for c in columns])
            time = data[:, 0]
            check_time(path, time, rows=block.row, previous=previous)
            first = 2.0 * time[0] - time[1] if previous is None else previous
            dt = np.diff(time, prepend=first)
            a, b = data[:, 1:4], data[:, 4:7]
            checks.add(a, b, dt, block.row, first_block=previous is None)
            if form == "rates":              # rates -> increments, in place
                a *= dt[:, None]
                b *= dt[:, None]
            previous = float(time[-1])
            yield ImuData(path, time + self.time_offset if self.time_offset else time, a, b, form)
        if previous is None:
            if pending is None:
                raise InputError(f"{path}: no data rows after the header")
            raise InputError(f"{path}: needs at least 2 IMU rows, found {len(pending)}")
        checks.finish()


def _joined(parts: list[ImuData]) -> ImuData:
    if len(parts) == 1:
        return parts[0]
    return ImuData(parts[0].path, np.concatenate([p.time for p in parts]),
                   np.concatenate([p.dtheta_b for p in parts]),
                   np.concatenate([p.dv_b for p in parts]), parts[0].form)


def open_imu(path, time_offset=0.0) -> ImuStream:
    """An IMU file opened for block reading (ImuStream); `time_offset` (s, [imu] time_offset) is
    added to its time stamps."""
    return ImuStream(path, time_offset)


def read_imu(path, time_offset=0.0) -> ImuData:
    """Read a whole IMU file (CSV or Parquet, either form of docs/formats.md) and validate it
    (ImuStream): strictly increasing time, finite numbers, units plausible; `time_offset` (s)
    added to its time stamps.

    Parameters
    ----------
    path : str or os.PathLike
        The IMU file: CSV, or Parquet for a ``.parquet`` name (increments or rates form).
    time_offset : float, optional
        Seconds added to every time stamp (``[imu] time_offset``; default 0).

    Returns
    -------
    ImuData
        time (n,) s, dtheta_b (n, 3) rad and dv_b (n, 3) m/s, increments over (t_{k-1}, t_k]
        in the file's axes, whichever form the file has.

    Raises
    ------
    InputError
        The file is missing, malformed or implausible; the message names the file and row.
    """
    stream = ImuStream(path, time_offset)
    return stream.head(np.inf)[0]


class _UnitChecks:
    """The unit checks of an IMU file, block by block: the median interval (time in seconds)
    and the median specific force on the first block, the peak angular rate on every block, and
    at the end the median specific force of the whole file (by counts: more than half of the
    rows below or above the plausible range)."""

    def __init__(self, path, form, columns):
        self.path, self.form, self.columns = path, form, columns
        self.rows = self.low = self.high = 0

    def add(self, a, b, dt, rows, first_block):
        path, form, columns = self.path, self.form, self.columns
        if first_block:
            _check_interval(path, dt)
        if form == "rates":
            omega, f = a, b
        else:
            omega, f = a / dt[:, None], b / dt[:, None]
        f_norm = np.sqrt(np.add.reduce(f * f, axis=1))      # = np.linalg.norm(f, axis=1)
        low, high = PLAUSIBLE_SPECIFIC_FORCE
        if first_block:
            _check_specific_force(path, form, columns, float(np.median(f_norm)))
        self.rows += len(f_norm)
        self.low += int(np.count_nonzero(f_norm < low))
        self.high += int(np.count_nonzero(f_norm > high))
        peak = np.abs(omega).max(axis=0)
        if peak.max() > MAX_PLAUSIBLE_RATE:
            k = int(np.argmax(peak))
            i = int(np.argmax(np.abs(omega[:, k])))
            raise InputError(f"{path}: {rows(i)}: column {columns[1 + k]!r}: angular rate "
                             f"{float(omega[i, k]):.4g} rad/s exceeds {MAX_PLAUSIBLE_RATE:g} "
                             "rad/s (deg/s instead of rad/s?)")

    def finish(self):
        low, high = PLAUSIBLE_SPECIFIC_FORCE
        cols = ",".join(self.columns[4:7])
        for count, where in ((self.low, f"below {low:g}"), (self.high, f"above {high:g}")):
            if 2 * count > self.rows:
                raise InputError(f"{self.path}: columns {cols}: the specific force is {where} "
                                 f"m/s^2 on {count / self.rows:.0%} of the rows (median far "
                                 "from gravity): wrong units")


def check_imu_units(path, form, columns, a, b, dt) -> None:
    """The unit checks of a whole IMU log in memory (a, b: the file's columns, increments or
    rates; dt (n,) s): the checks ImuStream runs block by block, on one block."""
    checks = _UnitChecks(path, form, columns)
    checks.add(a, b, dt, lambda i: f"row {int(i) + 2}", first_block=True)
    checks.finish()


def _check_interval(path, dt):
    """The median interval of an IMU log is milliseconds, not seconds (50-400 Hz typical)."""
    interval = float(np.median(dt))
    if interval > MAX_IMU_INTERVAL:
        hint = (" (time in milliseconds instead of seconds?)"
                if 1.0 / 1000.0 <= interval * MILLISECOND <= 1.0 / 10.0 else "")
        raise InputError(f"{path}: column 'time': the median interval between rows is "
                         f"{interval:.4g} s, a {1.0 / interval:.3g} Hz IMU{hint}")


def _check_specific_force(path, form, columns, f_median):
    verdict = specific_force_verdict(f_median)
    if verdict is not None:
        what = "accelerometer" if form == "rates" else "velocity increment"
        raise InputError(f"{path}: columns {','.join(columns[4:7])}: median specific force "
                         f"{f_median:.4g} m/s^2 is {verdict[0]}, wrong {what} units{verdict[1]}")


class GnssData:
    """GNSS fixes as arrays: time (n,), lat/lon (deg), height (m), sigma_ned (n, 3) m or None,
    vel_ned (n, 3) m/s or None, sigma_vel (n, 3) or None; `rows` are the file's row numbers
    (CSV lines, Parquet data rows)."""

    def __init__(self, path, time, lat, lon, height, sigma_ned, vel_ned, sigma_vel, rows=None):
        self.path, self.time, self.lat, self.lon, self.height = path, time, lat, lon, height
        self.sigma_ned, self.vel_ned, self.sigma_vel = sigma_ned, vel_ned, sigma_vel
        self.rows = np.arange(2, len(time) + 2) if rows is None else rows

    def __len__(self):
        return len(self.time)

    def subset(self, keep) -> "GnssData":
        """The fixes where the boolean mask `keep` (n,) is true (their file row numbers kept)."""
        pick = lambda a: None if a is None else a[keep]           # noqa: E731
        return GnssData(self.path, self.time[keep], self.lat[keep], self.lon[keep],
                        self.height[keep], pick(self.sigma_ned), pick(self.vel_ned),
                        pick(self.sigma_vel), self.rows[keep])


def _optional_block(path, table, names, columns, what):
    present = [c for c in columns if c in names]
    if not present:
        return None
    if len(present) != len(columns):
        missing = [c for c in columns if c not in names]
        raise InputError(f"{path}: {what} columns incomplete: missing {missing[0]!r}")
    return np.column_stack([table[c] for c in columns])


def read_gnss(path) -> GnssData:
    """Read and validate a GNSS table (docs/formats.md): lat/lon in degrees, sigmas > 0 and
    within any receiver's (MAX_PLAUSIBLE_GNSS_SIGMA m, MAX_PLAUSIBLE_GNSS_VELOCITY_SIGMA m/s).
    Columns other than the schema's are ignored.

    Parameters
    ----------
    path : str or os.PathLike
        The GNSS file: CSV, or Parquet for a ``.parquet`` name, with time,lat,lon,height and
        optionally the sigma_*, vel_* and sigma_v* columns.

    Returns
    -------
    GnssData
        time (n,) s, lat/lon (deg), height (m), sigma_ned (n, 3) m, vel_ned (n, 3) m/s and
        sigma_vel (n, 3) m/s (each None when the file has no such columns), and the file's
        row numbers.

    Raises
    ------
    InputError
        The file is missing, malformed or implausible; the message names the file and row.
    """
    path = Path(path)
    table, line = tables.read_columns(path, GNSS_POSITION_COLUMNS, GNSS_COLUMNS, "GNSS")
    label = ((lambda i: f"data row {int(line[i])}") if tables.is_parquet(path)
             else (lambda i: f"row {int(line[i])}"))
    names = list(table)
    time = table["time"]
    check_time(path, time, rows=label)
    lat, lon, height = table["lat"], table["lon"], table["height"]
    for name, values, bound in (("lat", lat, MAX_ABS_LAT_DEG), ("lon", lon, MAX_ABS_LON_DEG)):
        bad = np.flatnonzero(np.abs(values) > bound)
        if bad.size:
            raise InputError(f"{path}: {label(bad[0])}: {name} {float(values[bad[0]])!r} is out "
                             "of range for degrees")
    bad = np.flatnonzero(np.abs(height) > MAX_PLAUSIBLE_HEIGHT)
    if bad.size:
        raise InputError(f"{path}: {label(bad[0])}: height {float(height[bad[0]])!r} m is "
                         "implausible")
    sigma = _optional_block(path, table, names, GNSS_SIGMA_COLUMNS, "sigma")
    vel = _optional_block(path, table, names, GNSS_VELOCITY_COLUMNS, "velocity")
    sigma_vel = _optional_block(path, table, names, GNSS_VELOCITY_SIGMA_COLUMNS, "velocity sigma")
    for block, cols, bound, unit in (
            (sigma, GNSS_SIGMA_COLUMNS, MAX_PLAUSIBLE_GNSS_SIGMA, "m"),
            (sigma_vel, GNSS_VELOCITY_SIGMA_COLUMNS, MAX_PLAUSIBLE_GNSS_VELOCITY_SIGMA, "m/s")):
        if block is not None and np.any(block <= 0):
            r, c = np.argwhere(block <= 0)[0]
            raise InputError(f"{path}: {label(r)}: {cols[c]} must be > 0, got "
                             f"{float(block[r, c])!r}")
        if block is not None and np.any(block > bound):
            r, c = np.argwhere(block > bound)[0]
            raise InputError(f"{path}: {label(r)}: {cols[c]} {float(block[r, c])!r} {unit} is "
                             f"beyond any receiver (at most {bound:g} {unit})")
    if vel is not None and np.abs(vel).max() > MAX_PLAUSIBLE_GNSS_VELOCITY:
        r, c = np.unravel_index(np.argmax(np.abs(vel)), vel.shape)
        raise InputError(f"{path}: {label(r)}: {GNSS_VELOCITY_COLUMNS[c]} {float(vel[r, c])!r} "
                         "m/s is implausible")
    return GnssData(path, time, lat, lon, height, sigma, vel, sigma_vel, line)


ODOMETER_COLUMNS = ("time", "speed")
MAX_PLAUSIBLE_SPEED = 150.0              # m/s (540 km/h): beyond it the file is not in m/s


class OdometerData:
    """Odometer speeds as arrays: time (n,) s, speed (n,) m/s (signed, positive forward);
    `rows` are the file's row numbers (CSV lines, Parquet data rows)."""

    def __init__(self, path, time, speed, rows=None):
        self.path, self.time, self.speed = path, time, speed
        self.rows = np.arange(2, len(time) + 2) if rows is None else rows

    def __len__(self):
        return len(self.time)


def read_odometer(path) -> OdometerData:
    """Read and validate an odometer table `time,speed` (s, m/s signed; CSV or Parquet like the
    GNSS table, other columns ignored): InputError naming the row for a missing column, a
    non-finite value, time that does not increase, or a speed beyond MAX_PLAUSIBLE_SPEED (km/h
    or mph instead of m/s?)."""
    path = Path(path)
    table, line = tables.read_columns(path, ODOMETER_COLUMNS, (), "odometer")
    label = ((lambda i: f"data row {int(line[i])}") if tables.is_parquet(path)
             else (lambda i: f"row {int(line[i])}"))
    time, speed = table["time"], table["speed"]
    check_time(path, time, rows=label)
    bad = np.flatnonzero(np.abs(speed) > MAX_PLAUSIBLE_SPEED)
    if bad.size:
        raise InputError(f"{path}: {label(bad[0])}: speed {float(speed[bad[0]])!r} m/s is "
                         f"implausible (over {MAX_PLAUSIBLE_SPEED:g} m/s: km/h instead of m/s?)")
    return OdometerData(path, time, speed, line)
