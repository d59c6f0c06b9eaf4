"""Vehicle aiding over a whole run: which non-holonomic, zero-velocity / zero-angular-
rate and odometer measurements (measurements/vehicle.py) `ins-gnss run` pushes, and when.

Rates. The errors of these pseudo-measurements are not white: tyre slip, suspension travel and
road roughness (NHC), wheel slip and tyre deformation (odometer) persist for tenths of a second to
seconds. A white sigma applied at the IMU rate would count one error 100 times over and make the
filter over-confident, so each aid is applied at most once per its interval on an absolute grid
from the start, moved to the first IMU sample at or after each grid time, where the engine has a
covariance epoch anyway (an odometer epoch keeps its own time: it carries data):

    NHC_INTERVAL = 0.5 s        measured on rtklibexplorer_drive (roof IMU, all RTK fixes, NHC
                                every 0.1 s with sigma 0.05 m/s): the innovations have a std of
                                0.046 m/s lateral, 0.056 m/s vertical, and autocorrelation 0.68 /
                                0.49 / 0.24 (lateral) and 0.38 / 0.29 / 0.18 (vertical) at 0.5 /
                                1 / 2 s. Sampled every 0.5 s, such an error counts as white of
                                sigma * sqrt(1 + 2 sum_k rho(k 0.5 s)) ~ 2.2 sigma ~ 0.1 m/s: the
                                nhc_std default. Faster sampling adds no information (every
                                sample repeats most of the last one's error), slower loses some.
    ODOMETER_INTERVAL = 0.5 s   the odometer's samples are averaged over each interval: the mean
                                speed at the mean time of the samples (a mean of ticks over
                                0.5 s also removes the quantization of a wheel encoder)
    ZUPT_INTERVAL = 1.0 s       at rest, one zero-velocity and one zero-angular-rate update per
                                second of the detected period; the angular rate is the mean raw
                                gyro over that second, its R the variance of its 0.1-s means / 10
                                (at least ARW^2 / 1 s): measured, so engine vibration is covered

A detected stop can be false: motion at constant velocity is rest to an IMU (stationary.py).
Where GNSS or an odometer is present they veto it; in an outage the zero-velocity and
zero-rate updates are refused when the nominal speed exceeds ZUPT_MAX_SPEED (a car in a tunnel
at constant speed) and, with gating on, when the chi-square gate rejects them. Slow steady motion
late in a long outage (a robot at 0.5 m/s, 40 s without fixes) can pass both: use the odometer.

Where NHC does not hold. Hard cornering: tyres slip (the slip angle grows with the lateral
acceleration, beyond about 0.4 g the tyre leaves its linear range), so an NHC epoch is skipped
when the mean lateral specific force over the RATE_WINDOW before it exceeds
NHC_MAX_LATERAL_ACCEL (the raw f_y: the lateral acceleration minus g sin(roll), within 0.5 m/s^2
of it for |roll| <= 3 deg). NHC stays on in detected stops: a stop can be false (constant
velocity, above) and its updates refused, and at true rest NHC repeats two components of ZUPT
with a twelfth of its weight (0.1 m/s every 0.5 s against 0.02 m/s every 1 s). Reversing does
not break NHC (a reversing car does not slip sideways either).

The lever-arm rate of NHC and odometer epochs is the mean raw gyro over RATE_WINDOW before the
epoch (vibration averaged out), bias-corrected by the measurement with the state's estimate.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import stationary
from .config import Config
from .errors import InputError
from .measurements.vehicle import NonHolonomic, Odometer, ZeroAngularRate, ZeroVelocity
from .update_log import UpdateLog

NHC_INTERVAL = 0.5                 # s
ODOMETER_INTERVAL = 0.5            # s
ZUPT_INTERVAL = 1.0                # s
ZUPT_STD = 0.02                    # m/s: a parked car rocks (people, wind, engine) by ~1 cm/s
ZUPT_MAX_SPEED = 1.5               # m/s: above this nominal speed a detected stop is refused
ZARU_BLOCKS = 10                   # sub-blocks of a ZUPT interval whose means give the rate's R
RATE_WINDOW = 0.1                  # s: the mean rate of an NHC / odometer epoch
HISTORY = 1.5                      # s of IMU rows kept before a block: > ZUPT_INTERVAL, RATE_WINDOW
NHC_MAX_LATERAL_ACCEL = 4.0        # m/s^2 (0.4 g)
ODOMETER_REST_SIGMAS = 3.0         # an odometer |speed| above this many odometer_std vetoes rest
ODOMETER_REST_MIN = 0.05           # m/s, but never a rest speed below this
ODOMETER_CHECK_SPEED = 3.0         # m/s: GNSS epochs faster than this check the odometer's units
VEHICLE_KINDS = ("nhc", "zupt", "zaru", "odometer")
_TIME_EPS = 1e-9


@dataclass
class Event:
    """A detected period of a run: start and end time (s) and its kind ('stationary', or
    'nhc_skipped' for a run of NHC epochs skipped in hard cornering)."""
    start: float
    end: float
    kind: str


def stop_periods(config: Config, imu_blocks, gnss, odometer) -> list:
    """The stationary periods of a whole log (stationary.detect_stationary_periods' rule) from
    its IMU blocks (datafiles.ImuData in body axes, mounting applied, from the log's first row on), GNSS
    (datafiles.GnssData or None) and odometer (datafiles.OdometerData or None). The blocks are reduced to their
    0.1-s sums as they come (stationary.BlockSums), so a streamed log is never held in memory;
    but the detector needs the whole log before the navigation starts (a period's end, and so
    whether it lasts MIN_STATIONARY s, is known only from the samples after it), so a file is
    read twice with zero_velocity on: this pass, then the navigation's."""
    vehicle = config.vehicle
    sums = stationary.BlockSums()
    for block in imu_blocks:
        sums.add(block.time, block.dtheta_b, block.dv_b)
    odo = None if odometer is None else (odometer.time, odometer.speed)
    rest = max(ODOMETER_REST_MIN, ODOMETER_REST_SIGMAS * vehicle.odometer_std)
    return stationary.stationary_periods_from_sums(
        sums, config.imu, gnss=gnss, sigma_velocity=config.gnss.sigma_velocity, odometer=odo,
        odometer_rest_speed=rest)


@dataclass
class VehicleAiding:
    """The vehicle measurements of a run, made block by block from the IMU blocks the
    navigation is fed (`block`): nothing of the log is kept but the last HISTORY s (the windows
    of the rates before an epoch).

    config: the run's Config; periods: the stationary periods (stop_periods; [] without
    zero_velocity); odometer: datafiles.OdometerData or None; t_start: the navigation's start (s):
    nothing is pushed at or before it. `events` are the periods and the skipped NHC runs.
    """
    config: Config
    periods: list
    odometer: object
    t_start: float
    events: list = field(default_factory=list)

    def __post_init__(self):
        self.events = [Event(p.start_time, p.end_time, "stationary") for p in self.periods]
        self._zupt = np.array(
            [t for p in self.periods for t in _grid(max(p.start_time, self.t_start), p.end_time,
                                                    ZUPT_INTERVAL, first=p.start_time + ZUPT_INTERVAL)])
        self._odo_time, self._odo_speed = _odometer_slots(self.odometer, self.t_start, math.inf)
        self._cursor = self.t_start
        self._time = np.empty(0)           # the IMU rows kept: the last HISTORY s, then a block
        self._dtheta_b = np.empty((0, 3))
        self._dv_b = np.empty((0, 3))
        self._prev = None                  # the time of the row before self._time[0]
        self.nhc_skipped = 0
        self.odometer_epochs = 0

    def block(self, block) -> list:
        """The measurements with time in (the previous block's end, this block's end], in time
        order, for the IMU block (datafiles.ImuData, body axes) about to be pushed. NHC and ZUPT epochs
        sit on IMU samples: each grid time moves to the first sample at or after it."""
        self._keep(block)
        time = self._time
        lo, hi = self._cursor, float(time[-1])
        self._cursor = max(lo, hi)
        out = []
        vehicle = self.config.vehicle
        if vehicle.non_holonomic:
            k0 = math.floor((lo - self.t_start) / NHC_INTERVAL + 1e-9) + 1
            k1 = math.floor((hi - self.t_start) / NHC_INTERVAL + 1e-9)
            grid = self.t_start + NHC_INTERVAL * np.arange(max(k0, 1), k1 + 1)
            sel = _between(self._on_samples(grid), lo, hi)
            if sel.size:
                omega, f = self._rates(sel, RATE_WINDOW)
                hard = np.abs(f[:, 1]) > NHC_MAX_LATERAL_ACCEL
                self._note_skipped(sel[hard])
                out += [NonHolonomic(float(t), vehicle.nhc_std, vehicle.nhc_lever_arm_b, w)
                        for t, w in zip(sel[~hard], omega[~hard])]
        if self._zupt.size:
            grid = self._zupt[(self._zupt > lo) & (self._zupt <= hi + _TIME_EPS)]
            for t in _between(self._on_samples(grid), lo, hi):
                omega, R = self._zaru_rate(t)
                out.append(ZeroVelocity(float(t), ZUPT_STD, ZUPT_MAX_SPEED))
                out.append(ZeroAngularRate(float(t), omega, R, ZUPT_MAX_SPEED))
        k = np.flatnonzero((self._odo_time > lo + _TIME_EPS) & (self._odo_time <= hi + _TIME_EPS))
        if k.size:
            omega, _ = self._rates(self._odo_time[k], RATE_WINDOW)
            out += [Odometer(float(self._odo_time[i]), float(self._odo_speed[i]),
                             vehicle.odometer_std, vehicle.odometer_lever_arm_b, w)
                    for i, w in zip(k, omega)]
            self.odometer_epochs += k.size
        out.sort(key=lambda m: m.time)
        return out

    def close(self, updates: UpdateLog) -> None:
        """After the run: a stationary period whose zero-velocity updates were all refused (the
        filter knew the vehicle moved: the gate, or the nominal speed above ZUPT_MAX_SPEED)
        becomes a 'stationary_rejected' event."""
        zupt = updates.kind_mask("zupt")
        if not zupt.any():
            return
        times = updates.column("time")[zupt]
        accepted = updates.column("accepted")[zupt]
        for e in self.events:
            if e.kind != "stationary":
                continue
            inside = (times >= e.start - _TIME_EPS) & (times <= e.end + _TIME_EPS)
            if inside.any() and not accepted[inside].any():
                e.kind = "stationary_rejected"

    def describe(self, updates: UpdateLog) -> str:
        """The summary-line part: stationary periods detected, vehicle updates applied."""
        seconds = sum(p.end_time - p.start_time for p in self.periods)
        refused = sum(e.kind == "stationary_rejected" for e in self.events)
        text = (f"; {len(self.periods)} stationary periods detected ({seconds:.1f} s"
                + (f", {refused} refused by the filter" if refused else "") + ")"
                if self.config.vehicle.zero_velocity else "")
        counts = {}
        accepted = updates.column("accepted")
        for kind in VEHICLE_KINDS:
            mine = updates.kind_mask(kind)
            if mine.any():
                counts[kind] = [int(np.count_nonzero(accepted[mine])),
                                int(np.count_nonzero(~accepted[mine]))]
        parts = [f"{k} {a}" + (f" ({r} rejected)" if r else "") for k, (a, r) in counts.items()]
        if self.nhc_skipped:
            parts.append(f"{self.nhc_skipped} NHC epochs skipped in hard cornering")
        return text + ("; vehicle updates: " + ", ".join(parts) if parts else "")

    def _keep(self, block) -> None:
        """Append the block's rows to the history, then drop rows older than HISTORY s before
        the block's start (the one before them is kept as the interval start `_prev`)."""
        time = np.concatenate((self._time, block.time))
        dth = np.concatenate((self._dtheta_b, block.dtheta_b))
        dv = np.concatenate((self._dv_b, block.dv_b))
        drop = int(np.searchsorted(time, float(block.time[0]) - HISTORY, side="left")) - 1
        if drop > 0:
            self._prev = float(time[drop - 1])
            time, dth, dv = time[drop:], dth[drop:], dv[drop:]
        self._time, self._dtheta_b, self._dv_b = time, dth, dv

    def _on_samples(self, times):
        """Each time moved to the first IMU sample at or after it (duplicates dropped; times
        after the rows kept are dropped). NHC and ZUPT hold at any time, and a measurement at a
        sample costs no split of an IMU interval (the engine closes its covariance interval
        there: every measurement epoch ends one)."""
        if times.size == 0:
            return times
        k = np.searchsorted(self._time, times - _TIME_EPS, side="left")
        return np.unique(self._time[k[k < len(self._time)]])

    def _rates(self, times, window):
        """Mean raw angular rate (rad/s) and specific force (m/s^2), body axes, over the rows
        whose intervals end in (t - window, t] (at least one row) for each time: (m, 3) each.
        Rows before the history (HISTORY s before the block) are not seen."""
        time = self._time
        times = np.asarray(times, dtype=float)
        i1 = np.searchsorted(time, times + _TIME_EPS, side="right")
        i0 = np.searchsorted(time, times - window + _TIME_EPS, side="right")
        i1 = np.minimum(np.maximum(i1, i0 + 1), len(time))
        i0 = np.minimum(i0, i1 - 1)
        lo, hi = int(i0.min()), int(i1.max())
        if lo > 0:
            prev = time[lo - 1]
        elif self._prev is not None:
            prev = self._prev
        else:                                                   # datafiles' interval convention
            prev = 2.0 * time[0] - time[1] if len(time) > 1 else time[0] - 1.0
        dt = np.diff(np.concatenate(([prev], time[lo:hi])))
        c_dt = np.concatenate(([0.0], np.cumsum(dt)))
        c_th = np.vstack((np.zeros((1, 3)), np.cumsum(self._dtheta_b[lo:hi], axis=0)))
        c_dv = np.vstack((np.zeros((1, 3)), np.cumsum(self._dv_b[lo:hi], axis=0)))
        a, b = i0 - lo, i1 - lo
        T = (c_dt[b] - c_dt[a])[:, None]
        return (c_th[b] - c_th[a]) / T, (c_dv[b] - c_dv[a]) / T

    def _zaru_rate(self, t):
        """(mean raw rate (3,) rad/s over (t - ZUPT_INTERVAL, t], its R (3, 3)): the variance of
        ZARU_BLOCKS sub-block means over their count, at least ARW^2 / ZUPT_INTERVAL."""
        edges = t - ZUPT_INTERVAL + ZUPT_INTERVAL * np.arange(ZARU_BLOCKS + 1) / ZARU_BLOCKS
        omega, _ = self._rates(edges[1:], ZUPT_INTERVAL / ZARU_BLOCKS)
        mean = omega.mean(axis=0)
        var = np.maximum(omega.var(axis=0, ddof=1) / ZARU_BLOCKS,
                         self.config.imu.gyro_psd / ZUPT_INTERVAL)
        return mean, np.diag(var)

    def _note_skipped(self, times):
        """Count skipped NHC epochs and merge consecutive ones into 'nhc_skipped' events."""
        self.nhc_skipped += times.size
        for t in times:
            last = self.events[-1] if self.events else None
            if (last is not None and last.kind == "nhc_skipped"
                    and t - last.end <= NHC_INTERVAL + _TIME_EPS):
                last.end = float(t)
            else:
                self.events.append(Event(float(t), float(t), "nhc_skipped"))


def check_odometer(odometer, imu_first_time, imu_last_time, gnss) -> None:
    """InputError (naming the odometer file) when its times do not overlap the IMU's
    [imu_first_time, imu_last_time] (s; imu_last_time None: not known yet, a streamed file:
    the run checks that any odometer epoch was used, `no_overlap`), or when, at the GNSS epochs
    faster than ODOMETER_CHECK_SPEED with an odometer sample within 1 s, the median of odometer
    speed / GNSS horizontal speed is outside [0.5, 2] (3.6: km/h, 2.24: mph) or below -0.5 (the
    sign is reversed)."""
    t = odometer.time
    if imu_last_time is None and t[-1] < imu_first_time:
        raise InputError(f"{odometer.path}: odometer times {float(t[0])!r}..{float(t[-1])!r} end "
                         f"before the IMU's first row at {float(imu_first_time)!r} (the files do "
                         "not overlap)")
    if imu_last_time is not None and (t[-1] < imu_first_time or t[0] > imu_last_time):
        raise no_overlap(odometer, imu_first_time, imu_last_time)
    if gnss is None or gnss.vel_ned is None or len(t) < 2:
        return
    speed = np.hypot(gnss.vel_ned[:, 0], gnss.vel_ned[:, 1])
    k = np.clip(np.searchsorted(t, gnss.time), 1, len(t) - 1)
    near = np.minimum(np.abs(t[k] - gnss.time), np.abs(t[k - 1] - gnss.time)) <= 1.0
    use = near & (speed > ODOMETER_CHECK_SPEED)
    if use.sum() < 5:
        return
    ratio = float(np.median(np.interp(gnss.time[use], t, odometer.speed) / speed[use]))
    if ratio < -0.5:
        raise InputError(f"{odometer.path}: the speed is negative while GNSS shows forward motion "
                         f"(median odometer / GNSS speed {ratio:.2f}): positive must be forward")
    if not 0.5 <= ratio <= 2.0:
        raise InputError(f"{odometer.path}: the speed is {ratio:.2f} times the GNSS speed (median "
                         "over the moving epochs): expected m/s (3.6 is km/h, 2.24 mph)")


def no_overlap(odometer, imu_first_time, imu_last_time) -> InputError:
    """The error for an odometer file whose times miss the IMU's."""
    t = odometer.time
    return InputError(f"{odometer.path}: odometer times {float(t[0])!r}..{float(t[-1])!r} do not "
                      f"overlap the IMU's {float(imu_first_time)!r}..{float(imu_last_time)!r} "
                      "(the files do not overlap)")


def _grid(t0, t1, step, first=None):
    """Times first, first + step, ... <= t1 (first defaults to t0 + step), all > t0."""
    first = t0 + step if first is None else first
    if first > t1:
        return np.empty(0)
    times = first + step * np.arange(int(math.floor((t1 - first) / step + 1e-9)) + 1)
    return times[times > t0 + _TIME_EPS]


def _between(times, lo, hi):
    return times[(times > lo + _TIME_EPS) & (times <= hi + _TIME_EPS)] if times.size else times


def _odometer_slots(odometer, t_start, t_end):
    """(times, speeds): the odometer samples after t_start averaged over each ODOMETER_INTERVAL
    slot of the absolute grid from t_start, at the mean time of each slot's samples."""
    if odometer is None:
        return np.empty(0), np.empty(0)
    t, v = np.asarray(odometer.time, float), np.asarray(odometer.speed, float)
    keep = (t > t_start + _TIME_EPS) & (t <= t_end)
    t, v = t[keep], v[keep]
    if t.size == 0:
        return t, v
    slot = np.ceil((t - t_start) / ODOMETER_INTERVAL - 1e-9).astype(np.int64)
    first = np.flatnonzero(np.diff(slot, prepend=slot[0] - 1))
    counts = np.diff(np.append(first, t.size))
    return np.add.reduceat(t, first) / counts, np.add.reduceat(v, first) / counts
