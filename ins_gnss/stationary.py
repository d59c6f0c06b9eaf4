"""Stationary periods from the IMU, and from GNSS and odometer speed when present: the initial
period of the self-alignment (alignment.py, `detect_stationary`) and every stop of a log, for
zero-velocity updates (`detect_stationary_periods`). One rule serves both.

Rule. The rates omega = dtheta/dt (rad/s) and f = dv/dt (m/s^2) are first averaged over blocks of
`smoothing` s (0.1 s: a low-pass that removes engine vibration, 30-40 Hz in a car, which is no
motion of the vehicle). Windows of `window` s (1 s) slide by one block. A period starts at a window
that passes the window tests and grows while the following windows pass them and the shift tests
(thresholds: `stationary_thresholds`):

    window tests   std of |f| over the window's block means           < accel variation
                   largest per-axis std of the omega block means        < gyro variation
                   (periods of a log only) |mean omega over the window| < gyro level
                   (periods of a log only) no GNSS or odometer speed inside the window above its
                   rest speed (gnss_rest_speed)
    shift tests    |mean f over the window - mean f of the period so far|          < accel shift
                   |mean omega over the window - mean omega of the period so far|  < gyro shift

("the period so far" = its blocks before the window, at least one window). The variation tests
catch bumps and handling, the shift tests a sustained acceleration or turn that begins smoothly
(|f| alone is blind to a horizontal acceleration a: |f| - g ~ a^2 / 2g), the level test a turn
that is already steady when a period would start (a robot turning on the spot). The period ends
at the first row of the first window that fails (motion begins inside that window, so the end is
conservative by up to one window) and must last >= min_duration s. With GNSS velocities inside
it, their mean must be at rest too: |mean horizontal velocity| <= GNSS_REST_SIGMAS sigma / sqrt(N)
(at least GNSS_REST_MIN_MEAN), which catches a creeping motion (0.3 m/s) that single fixes with
0.1 m/s noise cannot tell from rest.

What an IMU cannot see: motion at constant velocity (a straight, smooth road or floor) is rest
to it. GNSS or odometer speed vetoes such windows where they are present; where they are absent
only the innovation gate of the zero-velocity update stands between a slow steady motion and a
false stop (the update's NIS is large when the filter knows the vehicle moves).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import ImuConfig
from .units import DEG_PER_S                  # rad/s per deg/s

SMOOTHING = 0.1                           # s, block length of the low-pass (block means)
ACCEL_VARIATION_FLOOR = 0.25              # m/s^2, std of |f| block means within a window
GYRO_VARIATION_FLOOR = 1.0 * DEG_PER_S    # rad/s, std of omega block means (largest axis)
ACCEL_SHIFT_FLOOR = 0.1                   # m/s^2, |window mean f - period mean f|
GYRO_SHIFT_FLOOR = 0.5 * DEG_PER_S        # rad/s, |window mean omega - period mean omega|
GYRO_LEVEL_FLOOR = 0.5 * DEG_PER_S        # rad/s, |window mean omega| (the bias is not removed)
K_SIGMA = 5.0                             # noise-derived thresholds are K_SIGMA times the 1-sigma
MIN_STATIONARY = 2.0                      # s, shorter rest is not a stationary period
GNSS_REST_SPEED = 0.5                     # m/s, a GNSS velocity above this ends a stationary period
GNSS_REST_SIGMAS = 4.0                    # ... or above this many of its own horizontal 1-sigma
GNSS_REST_MIN = 0.1                       # m/s, but never a rest speed below this
GNSS_REST_MIN_MEAN = 0.05                 # m/s, the same floor for the mean over a period
_SCAN = 600                               # windows examined per step while a period grows


@dataclass(frozen=True)
class StationaryPeriod:
    """A stationary period: IMU rows start_index..end_index-1 (end exclusive).

    start_time / end_time are the time tags of its first and last rows (s); duration (s) is the
    time its increments cover (sum of the intervals, the first row's taken as the second's).
    omega_mean_b (rad/s) and f_mean_b (m/s^2) are sum(dtheta)/duration and sum(dv)/duration.
    """
    start_index: int
    end_index: int
    start_time: float
    end_time: float
    duration: float
    omega_mean_b: np.ndarray
    f_mean_b: np.ndarray


def intervals(time):
    """dt_k = t_k - t_{k-1} (s); the first row's interval is taken as the second's (datafiles convention)."""
    time = np.asarray(time, dtype=float)
    return np.diff(time, prepend=2.0 * time[0] - time[1])


def period(time, dt, dtheta_b, dv_b, i0, i1) -> StationaryPeriod:
    """The StationaryPeriod of rows i0..i1-1."""
    duration = float(dt[i0:i1].sum())
    return StationaryPeriod(int(i0), int(i1), float(time[i0]), float(time[i1 - 1]), duration,
                            dtheta_b[i0:i1].sum(axis=0) / duration,
                            dv_b[i0:i1].sum(axis=0) / duration)


def rolling(x, n):
    """Mean and population std over every run of n consecutive rows of x (m, ...) -> (m-n+1, ...)."""
    x = x - x[0]                                  # conditioning of the sum of squares
    zero = np.zeros((1,) + x.shape[1:])
    c1 = np.concatenate([zero, np.cumsum(x, axis=0)])
    c2 = np.concatenate([zero, np.cumsum(x * x, axis=0)])
    mean = (c1[n:] - c1[:-n]) / n
    var = np.maximum((c2[n:] - c2[:-n]) / n - mean * mean, 0.0)
    return mean, np.sqrt(var)


def stationary_thresholds(noise: ImuConfig, window=1.0, smoothing=SMOOTHING, k_sigma=K_SIGMA,
                          accel_floor=ACCEL_VARIATION_FLOOR, gyro_floor=GYRO_VARIATION_FLOOR,
                          accel_shift_floor=ACCEL_SHIFT_FLOOR, gyro_shift_floor=GYRO_SHIFT_FLOOR):
    """The four thresholds of the window and shift tests (m/s^2, rad/s, m/s^2, rad/s):

        accel variation  max(k sqrt(S_a / T_s),      accel_floor)
        gyro variation   max(k sqrt(S_g / T_s),      gyro_floor)
        accel shift      max(k sqrt(2 S_a / window), accel_shift_floor)
        gyro shift       max(k sqrt(2 S_g / window), gyro_shift_floor)

    S_a = VRW^2 ((m/s)^2/s) and S_g = ARW^2 (rad^2/s) are the white-noise PSDs, T_s the smoothing
    block (s): sqrt(S / T_s) is the 1-sigma of a block mean, sqrt(2 S / window) that of the
    difference of two means over >= window.

    Floors (vehicle vibration, not sensor noise, sets them; noise terms win for poor sensors):
    0.25 m/s^2, 1 deg/s, 0.1 m/s^2, 0.5 deg/s. Measured on rtklibexplorer_drive (car parked
    with the engine running, people getting in at 19-27 s): variation <= 0.20 m/s^2 and
    0.57 deg/s, shift <= 0.08 m/s^2 and 0.30 deg/s; the raw per-sample std there is 0.13 m/s^2
    and 2.7 deg/s, which is why the statistics are taken on 0.1-s means.
    """
    return (max(k_sigma * math.sqrt(noise.accel_psd / smoothing), accel_floor),
            max(k_sigma * math.sqrt(noise.gyro_psd / smoothing), gyro_floor),
            max(k_sigma * math.sqrt(2.0 * noise.accel_psd / window), accel_shift_floor),
            max(k_sigma * math.sqrt(2.0 * noise.gyro_psd / window), gyro_shift_floor))


def gyro_level_threshold(noise: ImuConfig, window=1.0, k_sigma=K_SIGMA, floor=GYRO_LEVEL_FLOOR):
    """max(k sqrt(sigma_b^2 + S_g / window), floor) (rad/s): how far a window's mean rate may be
    from zero at rest, sigma_b the gyro bias 1-sigma (turn-on and in-run), S_g the ARW PSD
    (the Earth rate, <= 0.004 deg/s, is left in: it is far below the floor)."""
    sigma_b2 = noise.gyro_bias_std ** 2 + noise.gyro_bias_markov_std ** 2
    return max(k_sigma * math.sqrt(sigma_b2 + noise.gyro_psd / window), floor)


@dataclass(frozen=True)
class _Windows:
    """Block means and per-window statistics of a log (see the module docstring)."""
    n_b: int                  # samples per block
    n_w: int                  # blocks per window
    block_end: np.ndarray     # (blocks,) time of each block's last row (s)
    f: np.ndarray             # (blocks, 3) block means
    omega: np.ndarray
    f_var: np.ndarray         # (windows,) std of |f| block means
    w_var: np.ndarray         # (windows,) largest per-axis std of omega block means
    f_win: np.ndarray         # (windows, 3) window means
    w_win: np.ndarray
    cf: np.ndarray            # (blocks + 1, 3) cumulative sums of the block means, from 0
    cw: np.ndarray


def _windows(time, dt, dtheta_b, dv_b, window, smoothing):
    n = time.size
    dt_med = float(np.median(dt))
    n_b = max(1, int(round(smoothing / dt_med)))        # samples per block
    n_blocks = n // n_b
    used = n_blocks * n_b
    T = dt[:used].reshape(n_blocks, n_b).sum(axis=1)
    return _windows_from_sums(time[n_b - 1:used:n_b], T,
                              dtheta_b[:used].reshape(n_blocks, n_b, 3).sum(axis=1),
                              dv_b[:used].reshape(n_blocks, n_b, 3).sum(axis=1), n_b, dt_med,
                              window)


def _windows_from_sums(block_end, T, sum_dtheta_b, sum_dv_b, n_b, dt_med, window):
    """_Windows from per-block sums: the time of each block's last row (s), its duration T (s),
    and its sums of dtheta (rad) and dv (m/s); None when the log is shorter than one window."""
    n_blocks = T.size
    n_w = max(2, int(round(window / (n_b * dt_med))))   # blocks per window
    if n_blocks < n_w:
        return None
    omega = sum_dtheta_b / T[:, None]
    f = sum_dv_b / T[:, None]
    _, f_var = rolling(np.linalg.norm(f, axis=1), n_w)
    _, w_var = rolling(omega, n_w)
    f_win, _ = rolling(f, n_w)
    w_win, _ = rolling(omega, n_w)
    zero = np.zeros((1, 3))
    return _Windows(n_b, n_w, block_end, f, omega, f_var, w_var.max(axis=1),
                    f_win + f[0], w_win + omega[0], np.concatenate([zero, np.cumsum(f, axis=0)]),
                    np.concatenate([zero, np.cumsum(omega, axis=0)]))


def _grow(w: _Windows, p, ok, th_fshift, th_wshift):
    """The first window j >= p that fails (ok[j] false or a shift test against the period that
    started at window p), or the number of windows."""
    n_win = w.f_var.size
    for lo in range(p, n_win, _SCAN):
        j = np.arange(lo, min(lo + _SCAN, n_win))
        m = np.maximum(j - p, w.n_w)                     # blocks in "the period so far"
        f_shift = np.linalg.norm(w.f_win[j] - (w.cf[p + m] - w.cf[p]) / m[:, None], axis=1)
        w_shift = np.linalg.norm(w.w_win[j] - (w.cw[p + m] - w.cw[p]) / m[:, None], axis=1)
        failed = np.flatnonzero(~ok[j] | (f_shift > th_fshift) | (w_shift > th_wshift))
        if failed.size:
            return int(j[failed[0]])
    return n_win


def detect_stationary(time, dtheta_b, dv_b, noise: ImuConfig, window=1.0, smoothing=SMOOTHING,
                      min_duration=MIN_STATIONARY, k_sigma=K_SIGMA,
                      accel_floor=ACCEL_VARIATION_FLOOR, gyro_floor=GYRO_VARIATION_FLOOR,
                      accel_shift_floor=ACCEL_SHIFT_FLOOR, gyro_shift_floor=GYRO_SHIFT_FLOOR
                      ) -> StationaryPeriod | None:
    """The stationary period at the start of an IMU log, or None if the log starts moving: the
    module's rule (variation and shift tests only) with the period starting at the first row.

    time (n,) s; dtheta_b, dv_b (n, 3) rad, m/s increments over (t_{k-1}, t_k]. An IMU alone
    cannot tell rest from motion at constant velocity on a smooth road: `alignment.align` also
    checks GNSS speed.
    """
    time = np.asarray(time, dtype=float)
    dtheta_b, dv_b = np.asarray(dtheta_b, dtype=float), np.asarray(dv_b, dtype=float)
    if time.size < 2:
        return None
    dt = intervals(time)
    w = _windows(time, dt, dtheta_b, dv_b, window, smoothing)
    if w is None:
        return None
    th_fvar, th_wvar, th_fshift, th_wshift = stationary_thresholds(
        noise, window, w.n_b * float(np.median(dt)), k_sigma, accel_floor, gyro_floor,
        accel_shift_floor, gyro_shift_floor)
    ok = (w.f_var <= th_fvar) & (w.w_var <= th_wvar)
    end = _grow(w, 0, ok, th_fshift, th_wshift) * w.n_b
    if end == w.f_var.size * w.n_b:
        end = time.size                                  # never failed: rest to the end
    if end < 2:
        return None
    found = period(time, dt, dtheta_b, dv_b, 0, end)
    return found if found.duration >= min_duration else None


def gnss_rest_speed(sigma_vel_ne):
    """The horizontal GNSS speed (m/s) above which a fix vetoes rest: GNSS_REST_SIGMAS times the
    fix's per-axis horizontal 1-sigma, within [GNSS_REST_MIN, GNSS_REST_SPEED]."""
    sigma = np.sqrt(np.mean(np.asarray(sigma_vel_ne, float) ** 2, axis=-1))
    return np.clip(GNSS_REST_SIGMAS * sigma, GNSS_REST_MIN, GNSS_REST_SPEED)


def _veto(w: _Windows, times, moving, n_windows):
    """Windows that contain a time at which `moving` is true."""
    bad = np.zeros(n_windows + 1, int)
    block = np.searchsorted(w.block_end, np.asarray(times)[moving], side="left")
    block = block[block < w.block_end.size]
    np.add.at(bad, np.maximum(block - w.n_w + 1, 0), 1)         # windows block-n_w+1 .. block
    np.add.at(bad, np.minimum(block + 1, n_windows), -1)
    return np.cumsum(bad[:-1]) > 0


def _mean_at_rest(found: StationaryPeriod, gnss, v, sigma) -> bool:
    """Whether the mean GNSS horizontal velocity over the period is at rest (module docstring)."""
    inside = (gnss.time >= found.start_time) & (gnss.time <= found.end_time)
    n = int(inside.sum())
    if n < 2:
        return True
    mean = v[inside, :2].mean(axis=0)
    limit = max(GNSS_REST_SIGMAS * float(np.sqrt(np.mean(sigma[inside] ** 2))) / math.sqrt(n),
                GNSS_REST_MIN_MEAN)
    return float(np.hypot(*mean)) <= limit


RATE_ROWS = 20000           # rows whose median interval sets a log's block length (n_b)


class BlockSums:
    """The 0.1-s block sums of a whole log, accumulated block by block (`add`), which is all
    detect_stationary_periods needs: a log read as a stream is never held in memory (6 sums and
    2 times per 0.1 s: 6 MB per hour). Blocks are runs of n_b consecutive rows from the log's
    first row, n_b = round(smoothing / median interval of the first RATE_ROWS rows), so a log
    gives the same blocks whatever pieces it is added in.

    Per block: first_time, last_time (s, its first and last rows' time tags), T (s, the sum of its
    rows' intervals; the first row's interval is taken as the second's), sum_dtheta_b (rad) and
    sum_dv_b (m/s). The rows after the last whole block are kept as a remainder (a period that
    reaches the end of the log takes them in)."""

    def __init__(self, smoothing=SMOOTHING):
        self.smoothing = smoothing
        self.n_b = None
        self.dt_med = None
        self.rows = 0
        self.last_row_time = None
        self._pending = []                 # (time, dt, dtheta_b, dv_b) rows not yet in a block
        self._parts = []                   # per add: (first_time, last_time, T, sum_th, sum_dv)
        self._previous = None              # time of the last row added
        self._first = None                 # a one-row first piece, until the next rows come

    def add(self, time, dtheta_b, dv_b) -> None:
        """The next rows of the log: time (k,) s, dtheta_b and dv_b (k, 3) increments (body axes)."""
        time = np.asarray(time, dtype=float)
        dtheta_b, dv_b = np.asarray(dtheta_b, dtype=float), np.asarray(dv_b, dtype=float)
        if time.size == 0:
            return
        if self._previous is None:
            if self._first is not None:    # a one-row first piece waited for its interval
                t0, a0, b0 = self._first
                time, dtheta_b, dv_b = (np.concatenate((t0, time)), np.concatenate((a0, dtheta_b)),
                                        np.concatenate((b0, dv_b)))
                self._first = None
            if time.size < 2:
                self._first = (time, dtheta_b, dv_b)
                return
            first = 2.0 * time[0] - time[1]
        else:
            first = self._previous
        dt = np.diff(time, prepend=first)
        self._previous = float(time[-1])
        self.rows += time.size
        self.last_row_time = float(time[-1])
        self._pending.append((time, dt, dtheta_b, dv_b))
        if self.n_b is None and sum(p[0].size for p in self._pending) < RATE_ROWS:
            return
        self._flush()

    def _joined(self):
        return tuple(np.concatenate([p[k] for p in self._pending]) for k in range(4))

    def _flush(self):
        time, dt, dth, dv = self._joined()
        if self.n_b is None:
            self.dt_med = float(np.median(dt[:RATE_ROWS]))
            self.n_b = max(1, int(round(self.smoothing / self.dt_med)))
        n_b = self.n_b
        n_blocks = time.size // n_b
        used = n_blocks * n_b
        if n_blocks:
            self._parts.append((time[:used:n_b], time[n_b - 1:used:n_b],
                                dt[:used].reshape(n_blocks, n_b).sum(axis=1),
                                dth[:used].reshape(n_blocks, n_b, 3).sum(axis=1),
                                dv[:used].reshape(n_blocks, n_b, 3).sum(axis=1)))
        self._pending = [(time[used:], dt[used:], dth[used:], dv[used:])] if used < time.size else []

    def finish(self) -> dict:
        """The block arrays (first_time, last_time, T, sum_dtheta_b, sum_dv_b) and the remainder
        (rest_T, rest_dtheta_b, rest_dv_b: the rows after the last whole block), once all rows
        are added."""
        if self._pending:
            self._flush()
        names = ("first_time", "last_time", "T", "sum_dtheta_b", "sum_dv_b")
        out = {n: (np.concatenate([p[k] for p in self._parts]) if self._parts
                   else np.zeros((0,) + ((3,) if k > 2 else ()))) for k, n in enumerate(names)}
        rest = self._joined() if self._pending else None
        out["rest_T"] = float(rest[1].sum()) if rest is not None else 0.0
        out["rest_dtheta_b"] = rest[2].sum(axis=0) if rest is not None else np.zeros(3)
        out["rest_dv_b"] = rest[3].sum(axis=0) if rest is not None else np.zeros(3)
        return out


def detect_stationary_periods(time, dtheta_b, dv_b, noise: ImuConfig, gnss=None,
                              sigma_velocity=0.2, odometer=None, odometer_rest_speed=0.05,
                              window=1.0, smoothing=SMOOTHING, min_duration=MIN_STATIONARY,
                              k_sigma=K_SIGMA, gyro_level=True) -> list[StationaryPeriod]:
    """Every stationary period of an IMU log (the module's rule), in time order.

    time (n,) s; dtheta_b, dv_b (n, 3) rad, m/s increments (body axes, raw: not bias-corrected).
    gnss: datafiles.GnssData (or any object with time, vel_ned (m, 3) m/s local NED or None, sigma_vel
    (m, 3) or None) whose horizontal speeds above gnss_rest_speed veto rest (sigma_velocity m/s
    when the file has no velocity sigmas). odometer: (time (k,) s, speed (k,) m/s) whose |speed|
    above odometer_rest_speed (m/s) vetoes rest. gyro_level: apply the gyro level test
    (gyro_level_threshold). Thresholds from `noise` (the [imu] figures) and the floors.
    For a log read block by block, accumulate a BlockSums and call stationary_periods_from_sums.
    """
    time = np.asarray(time, dtype=float)
    if time.size < 2:
        return []
    sums = BlockSums(smoothing)
    sums.add(time, dtheta_b, dv_b)
    return stationary_periods_from_sums(sums, noise, gnss, sigma_velocity, odometer,
                                        odometer_rest_speed, window, min_duration, k_sigma,
                                        gyro_level)


def stationary_periods_from_sums(sums: BlockSums, noise: ImuConfig, gnss=None, sigma_velocity=0.2,
                                 odometer=None, odometer_rest_speed=0.05, window=1.0,
                                 min_duration=MIN_STATIONARY, k_sigma=K_SIGMA,
                                 gyro_level=True) -> list[StationaryPeriod]:
    """detect_stationary_periods on a log's BlockSums (every row added). The periods' rows
    start_index..end_index-1 are the log's; a period's duration and means come from its blocks'
    sums (and the remainder's, for a period that reaches the end of the log)."""
    b = sums.finish()
    if sums.rows < 2 or sums.n_b is None:
        return []
    n_b = sums.n_b
    w = _windows_from_sums(b["last_time"], b["T"], b["sum_dtheta_b"], b["sum_dv_b"], n_b,
                           sums.dt_med, window)
    if w is None:
        return []
    th_fvar, th_wvar, th_fshift, th_wshift = stationary_thresholds(
        noise, window, n_b * sums.dt_med, k_sigma)
    n_win = w.f_var.size
    ok = (w.f_var <= th_fvar) & (w.w_var <= th_wvar)
    if gyro_level:
        ok &= np.linalg.norm(w.w_win, axis=1) <= gyro_level_threshold(noise, window, k_sigma)
    v = None
    if gnss is not None and getattr(gnss, "vel_ned", None) is not None:
        v = np.asarray(gnss.vel_ned, float)
        sigma = (np.asarray(gnss.sigma_vel, float)[:, :2] if gnss.sigma_vel is not None
                 else np.full((len(v), 2), float(sigma_velocity)))
        ok &= ~_veto(w, gnss.time, np.hypot(v[:, 0], v[:, 1]) > gnss_rest_speed(sigma), n_win)
    if odometer is not None:
        odo_time, odo_speed = (np.asarray(a, float) for a in odometer)
        ok &= ~_veto(w, odo_time, np.abs(odo_speed) > odometer_rest_speed, n_win)
    c_T = np.concatenate(([0.0], np.cumsum(b["T"])))
    c_th = np.vstack((np.zeros((1, 3)), np.cumsum(b["sum_dtheta_b"], axis=0)))
    c_dv = np.vstack((np.zeros((1, 3)), np.cumsum(b["sum_dv_b"], axis=0)))
    n_blocks = b["T"].size
    periods = []
    p = 0
    while p < n_win:
        start = np.flatnonzero(ok[p:])
        if start.size == 0:
            break
        p += int(start[0])
        j = _grow(w, p, ok, th_fshift, th_wshift)
        to_end = j == n_win
        k = n_blocks if to_end else j                      # blocks p..k-1
        i0, i1 = p * n_b, (sums.rows if to_end else j * n_b)
        if i1 - i0 >= 2:
            duration = float(c_T[k] - c_T[p]) + (b["rest_T"] if to_end else 0.0)
            sum_th = c_th[k] - c_th[p] + (b["rest_dtheta_b"] if to_end else 0.0)
            sum_dv = c_dv[k] - c_dv[p] + (b["rest_dv_b"] if to_end else 0.0)
            end_time = sums.last_row_time if to_end else float(b["last_time"][k - 1])
            found = StationaryPeriod(int(i0), int(i1), float(b["first_time"][p]), end_time,
                                     duration, sum_th / duration, sum_dv / duration)
            if found.duration >= min_duration and (v is None or _mean_at_rest(found, gnss, v, sigma)):
                periods.append(found)
        p = max(j, p + 1)
    return periods
