"""A whole run on logged files: read, start, feed the Navigator in blocks, write the solution.

Memory stays bounded: the IMU file is read in blocks (datafiles.ImuStream: the start of the log that
the alignment needs, then one block at a time), each block is fed to the Navigator, and its
solution rows are converted and written before the next is read (the rows go to a temporary
file that is renamed only when the run succeeds, so an input error found late leaves no output).
Every output path is checked before the inputs are read (outputs.py), and a run's files (the
solution, NAME.gnss.csv, NAME.events.csv, the forward solution) are renamed into place
together, the solution last (outputs.OutputSet): all of them or none.
"""
from __future__ import annotations

import contextlib
import sys
import time

import numpy as np

from . import frames, datafiles, plausibility, tables
from . import outputs as out_files
from .adaptive import tuning_note
from .aiding import VehicleAiding, check_odometer, no_overlap, stop_periods
from .config import Config, load_config
from .errors import InputError
from .initialization import NeedMoreImu, describe, find_start, fix_sigmas
from .measurements.gnss import velocity_rates
from .measurements.vehicle import vehicle_states
from .navigator import GnssObservation, Navigator
from .outages import UnaidedTail
from .run_records import (GNSS_KINDS, FixRecord, FixTable, RunSummary,  # noqa: F401 (API)
                          gnss_fix_records, gnss_quality, noise_scales_text, quality_path,
                          update_records, write_events)
from .stack_room import with_stack_room

BLOCK_SAMPLES = 20000          # IMU samples fed (and solution rows written) per block
PLAUSIBILITY_SAMPLES = 1 << 18  # IMU samples the pre-run plausibility checks read (22 min at 200 Hz)
START_SAMPLES = 1 << 17        # IMU samples first read for the start (alignment); grown x4 as
                               # long as the start needs more of the log
SOLUTION_FORMATS = {"quality": "%d", "time": "%.6f", "lat": "%.10f", "lon": "%.10f", "height": "%.4f",
                    "vel_n": "%.5f", "vel_e": "%.5f", "vel_d": "%.5f",
                    "roll": "%.6f", "pitch": "%.6f", "yaw": "%.6f"}
OTHER_FORMAT = "%.8e"          # sigmas and biases: 9 significant digits, as '%.9g' gave


class SolutionWriter:
    """The solution sink: CSV (or Parquet with parquet=True) on an open binary file, columns
    from the first block (SOLUTION_FORMATS, OTHER_FORMAT for the other columns: the precision
    of the CSV text, tables.TableWriter). close() when the run is done."""

    def __init__(self, fh, parquet=False):
        self.fh = fh
        self.parquet = parquet
        self.writer = None

    @property
    def rows(self) -> int:
        return 0 if self.writer is None else self.writer.rows

    def __call__(self, block):
        if self.writer is None:
            self.writer = tables.TableWriter(
                self.fh, {n: SOLUTION_FORMATS.get(n, OTHER_FORMAT) for n in block}, self.parquet)
        self.writer.write(block)

    def close(self):
        if self.writer is not None:
            self.writer.close()

    def __enter__(self):
        return self

    def __exit__(self, kind, value, traceback):
        """On an error: stop the writer (the file is discarded by datafiles.atomic_output)."""
        if kind is not None and self.writer is not None:
            self.writer.abort()


def mounted(imu: datafiles.ImuData, mounting) -> datafiles.ImuData:
    """IMU samples rotated from the IMU axes into the body frame: x_b = C_imu_b x_imu with
    C_imu_b = Rz(yaw) Ry(pitch) Rx(roll) of `mounting` (rad). Exact for increments (coning and
    sculling cross products rotate with them)."""
    if not np.any(mounting):
        return imu
    C_imu_b = frames.euler_to_dcm(*mounting)
    return datafiles.ImuData(imu.path, imu.time, imu.dtheta_b @ C_imu_b.T, imu.dv_b @ C_imu_b.T, imu.form)


def start_from(config: Config, imu, gnss: datafiles.GnssData):
    """find_start on the beginning of `imu` (datafiles.ImuData or datafiles.ImuStream): START_SAMPLES rows,
    four times more each time the start needs more of the log, the whole file at most."""
    rows = START_SAMPLES
    while True:
        head, complete = imu.head(rows)
        try:
            return find_start(config, mounted(head, config.imu.mounting), gnss, complete,
                              imu.last_time)
        except NeedMoreImu:
            rows = 4 * len(head)


def observations(config: Config, gnss: datafiles.GnssData, indices):
    """GnssObservation objects for the given fix indices (sigmas from the file or defaults)."""
    for k in indices:
        sigma, vel, sigma_vel = fix_sigmas(config, gnss, k)
        yield GnssObservation(float(gnss.time[k]), float(gnss.lat[k]), float(gnss.lon[k]),
                              float(gnss.height[k]), sigma, vel, sigma_vel, int(gnss.rows[k]))


def push_fixes(nav: Navigator, config: Config, gnss: datafiles.GnssData, rows: slice,
               acceleration_n=None):
    """Push the fixes gnss[rows] to the navigator in one call (Navigator.push_gnss_array), with
    the file's sigmas or the config's defaults, and velocity when the file has it and
    [gnss] use_velocity is on (initialization.fix_sigmas); acceleration_n: the whole file's
    (fix_accelerations), of which rows' are given."""
    sigma, vel, sigma_vel = fix_sigmas(config, gnss, rows)
    nav.push_gnss_array(gnss.time[rows], gnss.lat[rows], gnss.lon[rows], gnss.height[rows], sigma,
                        vel, sigma_vel, gnss.rows[rows],
                        None if acceleration_n is None or vel is None else acceleration_n[rows])


def fix_accelerations(config: Config, gnss: datafiles.GnssData):
    """The antennas' accelerations (m/s^2, local NED) from the whole file's velocities
    (measurements.gnss.velocity_rates) when the clock-offset state needs them ([imu]
    time_offset_std > 0 and the file's velocities used), else None: computed once, so the
    solution does not depend on where the IMU blocks cut the fixes."""
    if config.imu.time_offset_std > 0 and gnss.vel_ned is not None and config.gnss.use_velocity:
        return velocity_rates(gnss.time, gnss.vel_ned)
    return None


def with_time_offset(imu, time_offset):
    """`imu` (datafiles.ImuData, or an datafiles.ImuStream of the file as read) with `time_offset` (s) added
    to its time stamps: an ImuData is copied with shifted times, a stream is opened again with
    the offset (its rows are read once, by the navigation). Unchanged for an offset of 0."""
    if time_offset == 0.0:
        return imu
    if isinstance(imu, datafiles.ImuData):
        return datafiles.ImuData(imu.path, imu.time + time_offset, imu.dtheta_b, imu.dv_b, imu.form)
    if not isinstance(imu, datafiles.ImuStream) or imu.time_offset != 0.0:
        raise ValueError(f"{imu.path}: [imu] time_offset needs an datafiles.ImuData or an datafiles.ImuStream "
                         "of the file as read (opened without an offset)")
    return datafiles.open_imu(imu.path, time_offset)


def navigate(config: Config, imu, gnss: datafiles.GnssData, sink=None,
             output_interval=None, progress=None, epoch_log=None,
             odometer: datafiles.OdometerData | None = None, heading=None, barometer=None,
             magnetometer=None) -> RunSummary:
    """Run the filter over a whole log: `imu` an datafiles.ImuData (arrays in memory) or an
    datafiles.ImuStream (a file read block by block); `sink(columns)` receives each block's solution
    rows: every IMU epoch, or with `output_interval` (s) the first IMU epoch at or after each
    multiple of it from the start (Navigator's output_interval). `progress(n)` is called with
    the number of IMU rows processed after each block. `epoch_log`: the Navigator's hook (a
    smoother.EpochStore for a smoothed solution: smooth_navigate).

    The [vehicle] aids and the odometer's speeds are made from each IMU block and pushed with
    the block's fixes (aiding.VehicleAiding). With zero_velocity the stops are found first, over
    the whole log (aiding.stop_periods): an datafiles.ImuStream's file is then opened and read a second
    time (reduced to 0.1-s sums as it is read, never held in memory).

    `heading`, `barometer`, `magnetometer` (sensor_files' data, each optional): the dual-antenna
    heading, barometric height and magnetic heading measurements (sensor_aiding.SensorAiding:
    its extra states go to the Navigator, its measurements are pushed before each block).

    [imu] time_offset is added to the IMU's time stamps here (with_time_offset), so every run
    of a file (ins-gnss run, batch, the scripts) shifts them once.

    The run's frames start a data-stack chunk of their own (stack_room.with_stack_room)."""
    return with_stack_room(_navigate, config, imu, gnss, sink, output_interval, progress,
                           epoch_log, odometer, heading, barometer, magnetometer)


def _navigate(config, imu, gnss, sink, output_interval, progress, epoch_log, odometer,
              heading, barometer, magnetometer) -> RunSummary:
    """navigate()'s work."""
    imu = with_time_offset(imu, config.imu.time_offset)
    start = start_from(config, imu, gnss)
    head, _ = imu.head(2)
    imu_first_time = float(head.time[0])
    if odometer is not None:
        check_odometer(odometer, imu_first_time,
                       imu.last_time() if isinstance(imu, datafiles.ImuData) else None, gnss)
    vehicle = config.vehicle
    aiding = None
    if vehicle.non_holonomic or vehicle.zero_velocity or odometer is not None:
        periods = []
        if vehicle.zero_velocity:
            source = (imu if isinstance(imu, datafiles.ImuData)
                      else datafiles.open_imu(imu.path, imu.time_offset))
            periods = stop_periods(config, (mounted(b, config.imu.mounting)
                                            for b in source.blocks(0, BLOCK_SAMPLES)),
                                   gnss, odometer)
        aiding = VehicleAiding(config, periods, odometer, start.initial.time)
    sensors = None
    if heading is not None or barometer is not None or magnetometer is not None:
        from .sensor_aiding import SensorAiding      # only with those sensors (import time)
        initial = start.initial
        sensors = SensorAiding(config, initial.time, heading=heading, barometer=barometer,
                               magnetometer=magnetometer, gnss=gnss,
                               start_geodetic=(initial.lat_deg, initial.lon_deg, initial.height))
    nav = Navigator(config, start.initial, frame=start.frame,
                    previous_imu_time=start.previous_imu_time, record=sink is not None,
                    output_interval=output_interval, epoch_log=epoch_log,
                    states=vehicle_states(vehicle, odometer is not None)
                    + (sensors.states if sensors is not None else ()),
                    check_imu_units=False)           # the IMU reader checked them
    fix_times = gnss.time
    next_fix = start.next_fix
    accelerations = fix_accelerations(config, gnss)
    epochs = 0
    last_imu_time = imu_first_time
    for block in imu.blocks(start.first_imu, BLOCK_SAMPLES):
        block = mounted(block, config.imu.mounting)
        last_fix = int(np.searchsorted(fix_times, block.time[-1], side="right"))
        if last_fix > next_fix:
            push_fixes(nav, config, gnss, slice(next_fix, last_fix), accelerations)
        next_fix = max(next_fix, last_fix)
        if aiding is not None:
            for m in aiding.block(block):
                nav.push_measurement(m)
        if sensors is not None:
            for m in sensors.block(block):
                nav.push_measurement(m)
        last_imu_time = float(block.time[-1])
        nav.push_imu_array(block.time, block.dtheta_b, block.dv_b)
        nav.flush()
        if sink is not None:
            epochs += _drain(nav, sink)
        if progress is not None:
            progress(len(block))
    nav.finish()
    if sink is not None:
        epochs += _drain(nav, sink)
    if aiding is not None:
        if odometer is not None and aiding.odometer_epochs == 0:
            raise no_overlap(odometer, imu_first_time, last_imu_time)
        aiding.close(nav.updates)
    records = update_records(nav)
    rejected = int(np.count_nonzero(~records.accepted))
    return RunSummary(epochs, len(records) - rejected, describe(start), nav, rejected,
                      len(gnss) - len(records) - 1, aiding=aiding, sensors=sensors)


def _drain(nav: Navigator, sink) -> int:
    """Hand the navigator's final solution rows to sink; the number of rows."""
    block = nav.take_solution()
    if block is None:
        return 0
    sink(block)
    return len(block["time"])


def smooth_navigate(config: Config, imu, gnss: datafiles.GnssData, sink, forward_sink=None,
                    output_interval=None, store_dir=None, progress=None,
                    odometer: datafiles.OdometerData | None = None, heading=None,
                    barometer=None, magnetometer=None) -> RunSummary:
    """navigate(), then the fixed-interval smoother over its epoch log (smoother.py): `sink`
    receives the smoothed solution's blocks, `forward_sink` (optional) the forward filter's;
    `heading`, `barometer`, `magnetometer` as navigate's (their updates are in the epoch log).
    The epoch log lives in a temporary directory (under store_dir, default the system's
    temporary folder) removed however the run ends. summary.epochs counts the smoothed rows;
    summary.smoothing holds the timings (s) and the store's size (MB)."""
    from .smoother import EpochStore, smooth         # only for a smoothed run (import time)
    with EpochStore(store_dir) as store:
        started = time.perf_counter()
        summary = navigate(config, imu, gnss, forward_sink, output_interval, progress,
                           epoch_log=store, odometer=odometer, heading=heading,
                           barometer=barometer, magnetometer=magnetometer)
        forward_s = time.perf_counter() - started
        nav = summary.navigator
        summary.epochs = 0
        for block in smooth(store, nav.layout, nav.frame,
                            position_std_bound=config.filter.quality_position_std):
            sink(block)
            summary.epochs += len(block["time"])
        summary.smoothing = {"forward_s": forward_s, "backward_s": store.backward_seconds,
                             "output_s": time.perf_counter() - started - forward_s
                             - store.backward_seconds,
                             "store_mb": store.bytes_on_disk / 2 ** 20,
                             "commits": store.commits, "epochs": store.epochs}
    return summary


_same_file = out_files.same_file                            # the rules live in outputs.py
refuse_overwriting_inputs = out_files.refuse_overwriting_inputs


def _warn(stream, finding: plausibility.Finding, kept: str) -> None:
    if stream is not None:
        print(f"ins-gnss: warning: {finding.message()} ({kept}: --force)", file=stream)


def run_files(imu_csv, gnss_csv, config_toml, solution_csv, log=sys.stderr,
              output_rate=None, force=False, warn=None, progress=None, smooth=False,
              forward_output=None, odometer_csv=None, heading_csv=None, barometer_csv=None,
              magnetometer_csv=None) -> RunSummary:
    """`ins-gnss run`: read and validate everything first, then write the solution atomically.
    `output_rate` (Hz): write the first IMU epoch at or after each 1/output_rate s from the
    start instead of every IMU epoch. `smooth`: write the fixed-interval smoother's solution
    (same columns; smooth_navigate), and with `forward_output` the forward filter's solution
    there too (both renamed into place only when the run succeeds). `odometer_csv`:
    `time,speed` (m/s) for the odometer aid. With [vehicle] zero_velocity, non_holonomic or an
    odometer, the detected stationary periods and skipped NHC runs go to NAME.events.csv.

    Plausibility (plausibility.py): a decisive finding on the inputs stops the run before it
    starts, and innovations that show fixes and IMU disagreeing stop it before the solution is
    renamed into place (plausibility.PlausibilityError, exit 2 at the CLI); with `force` both
    become warnings on `warn` (default: sys.stderr) and the solution is written.
    `progress`: a callable given the IMU rows done after each block, with `progress.total` set
    to the row count first and `progress.close()` called when the navigation ends
    (progress.Bar).

    Parameters
    ----------
    imu_csv, gnss_csv : str or os.PathLike
        The IMU and GNSS files (CSV, or Parquet for a ``.parquet`` name; docs/formats.md).
    config_toml : str or os.PathLike or None
        The TOML configuration; None: the documented defaults.
    solution_csv : str or os.PathLike
        The solution to write; SOLUTION.gnss.csv (and SOLUTION.events.csv) beside it.
    log : file-like or None, optional
        Where the summary line and the notes go (default sys.stderr; None: nowhere).
    output_rate : float or None, optional
        Solution rows per second (Hz); None: every IMU epoch.
    force : bool, optional
        Navigate and keep the solution even when the files contradict each other.
    warn : file-like or None, optional
        Where the plausibility warnings go (None: sys.stderr).
    progress : progress.Bar or None, optional
        Advanced with the IMU rows done.
    smooth : bool, optional
        Write the fixed-interval smoother's solution instead of the forward filter's.
    forward_output : str or os.PathLike or None, optional
        With `smooth`: also write the forward solution there.
    odometer_csv : str or os.PathLike or None, optional
        ``time,speed`` (s, m/s) fused as odometer measurements.
    heading_csv, barometer_csv, magnetometer_csv : str or os.PathLike or None, optional
        Dual-antenna heading ``time,heading,sigma_heading[,pitch,sigma_pitch]`` (s, deg),
        barometer ``time,pressure`` (Pa) or ``time,height`` (m) and magnetometer
        ``time,mag_x,mag_y,mag_z`` (uT, body FRD) files (sensor_files.py), fused as
        measurements (sensor_aiding.py; the magnetometer needs [magnetometer] date).

    Returns
    -------
    RunSummary
        Epochs written, fixes used, rejected and skipped, how the navigation started, the
        Navigator itself, the plausibility warnings kept with `force`, and the smoother's
        timings.

    Raises
    ------
    InputError
        Bad input, or plausibility.PlausibilityError (an InputError) when the files contradict
        each other and `force` is not given; nothing is written then.
    """
    warn = sys.stderr if warn is None else warn
    inputs = {"IMU": imu_csv, "GNSS": gnss_csv, "config": config_toml, "odometer": odometer_csv,
              "heading": heading_csv, "barometer": barometer_csv,
              "magnetometer": magnetometer_csv}
    out_files.check_output_file(solution_csv, "-o")       # before anything is read
    out_files.check_output_files("-o", (quality_path(solution_csv),
                                        quality_path(solution_csv, "events")))
    if forward_output is not None:
        out_files.check_output_file(forward_output, "--forward-output")
    refuse_overwriting_inputs(
        f"-o {solution_csv}",
        {"solution": solution_csv, "GNSS quality file": quality_path(solution_csv),
         "events file": quality_path(solution_csv, "events")}, inputs)
    if forward_output is not None:
        if not smooth:
            raise InputError("--forward-output: only with --smooth (without it, -o is the "
                             "forward solution)")
        for other in (solution_csv, quality_path(solution_csv)):
            if _same_file(forward_output, other):
                raise InputError(f"--forward-output {forward_output}: the same file as -o "
                                 f"or its quality file {other}")
        refuse_overwriting_inputs(
            f"--forward-output {forward_output}", {"forward solution": forward_output}, inputs)
    config = load_config(config_toml)
    imu = datafiles.open_imu(imu_csv)
    gnss = datafiles.read_gnss(gnss_csv)
    odometer = None if odometer_csv is None else datafiles.read_odometer(odometer_csv)
    if magnetometer_csv is not None and config.magnetometer.date is None:
        raise InputError(f"{config_toml or 'the default configuration'}: [magnetometer] date "
                         "(YYYY-MM-DD, the World Magnetic Model's epoch) is needed with "
                         "--magnetometer")
    if heading_csv is not None or barometer_csv is not None or magnetometer_csv is not None:
        from . import sensor_files                   # only with those files (import time)
    sensor_data = {"heading": (None if heading_csv is None
                               else sensor_files.read_heading(heading_csv)),
                   "barometer": (None if barometer_csv is None
                                 else sensor_files.read_barometer(barometer_csv)),
                   "magnetometer": (None if magnetometer_csv is None
                                    else sensor_files.read_magnetometer(magnetometer_csv))}
    C_imu_b = frames.euler_to_dcm(*config.imu.mounting) if np.any(config.imu.mounting) else None
    head, _ = imu.head(PLAUSIBILITY_SAMPLES)         # the checks look at the log's beginning
    findings = plausibility.check_inputs(config, head, gnss, C_imu_b)
    note = plausibility.latency_note(config, gnss)
    if note is not None and log is not None:
        print(f"ins-gnss: note: {note}", file=log)
    warnings = []
    decisive = [f for f in findings if f.decisive]
    if decisive:
        if not force:
            raise plausibility.PlausibilityError(decisive[0])
        _warn(warn, decisive[0], "navigated anyway")
        warnings.append(decisive[0])
    interval = None if output_rate is None else 1.0 / float(output_rate)
    if progress is not None:
        progress.total = len(imu) if isinstance(imu, datafiles.ImuData) else None
    with out_files.OutputSet() as written, \
            written.file(solution_csv, binary=True, last=True) as fh, \
            SolutionWriter(fh, parquet=tables.is_parquet(solution_csv)) as sink, \
            _forward_writer(written, forward_output) as forward_sink:
        tail = UnaidedTail(sink, gnss.time)          # watches the rows after the last fix
        if smooth:
            summary = smooth_navigate(config, imu, gnss, tail, forward_sink, interval,
                                      progress=progress, odometer=odometer, **sensor_data)
        else:
            summary = navigate(config, imu, gnss, tail, output_interval=interval,
                               progress=progress, odometer=odometer, **sensor_data)
        if progress is not None:
            progress.close()                 # before any warning or summary line
        if sink.writer is None:
            raise datafiles.InputError(f"{imu_csv}: no IMU epoch after the first GNSS fix: nothing to write")
        sink.close()
        if forward_sink is not None:
            forward_sink.close()
        disagreement = plausibility.check_innovations(update_records(summary.navigator),
                                                      findings, gnss_csv, imu_csv,
                                                      quality_path(solution_csv))
        if disagreement is not None:
            if not force:
                raise plausibility.PlausibilityError(disagreement, "--force keeps the solution")
            _warn(warn, disagreement, "solution kept")
            warnings.append(disagreement)
        quality = gnss_quality(summary.navigator)
        datafiles.write_table(quality_path(solution_csv), quality,
                       {"time": "%.6f", "row": "%d", "accepted": "%d", "recovery": "%d", "dof": "%d",
                        "accepted_pos": "%.0f", "accepted_vel": "%.0f"}, output=written)
        if summary.aiding is not None:
            write_events(quality_path(solution_csv, "events"), summary.aiding.events, written)
        written.commit()                 # the side files, then the solution: all or none
    summary.warnings = warnings
    if log is not None:
        done = f" -> {solution_csv}"
        if smooth:
            m = summary.smoothing
            done = (f"; smoothed (forward pass {m['forward_s']:.1f} s, backward "
                    f"{m['backward_s']:.1f} s, output {m['output_s']:.1f} s, epoch log "
                    f"{m['store_mb']:.0f} MB on disk)" + done
                    + (f", forward solution -> {forward_output}" if forward_output else ""))
        print(f"ins-gnss: {summary.describe()}{done}", file=log)
        mistakes = plausibility.notes(findings, warnings)
        # a named mistake (an [initial] yaw 180 deg off, ...) also moves the learnt scales:
        # then they are no diagnosis of the figures
        tuning = None if mistakes else tuning_note(summary.navigator.gate.scales)
        for note in mistakes + [tail.describe(gnss_csv), tuning]:
            if note is not None:
                print(f"ins-gnss: note: {note}", file=log)
    return summary


@contextlib.contextmanager
def _forward_writer(written: out_files.OutputSet, path):
    """The --forward-output sink (a SolutionWriter on a temporary of `written`), or None."""
    if path is None:
        yield None
        return
    with written.file(path, binary=True) as fh, \
            SolutionWriter(fh, parquet=tables.is_parquet(path)) as sink:
        yield sink
