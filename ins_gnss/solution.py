"""The solution rows: per-epoch t-frame quantities recorded by the engine, and their conversion to
the user frames of the solution CSV (docs/formats.md): geodetic position, local-NED velocity,
roll/pitch/yaw and their 1-sigma values rotated out of t.
"""
from __future__ import annotations

import numpy as np

from . import error_model as em
from . import calibration_solution, frames, kernels
from .limits import DEFAULT_QUALITY_POSITION_STD  # noqa: F401 (the smoother's default)
from .strapdown import NavState

_TIME_EPS = 1e-9               # s: times closer than this are the same epoch


def compact_index(n):
    """compact_covariance(P) == P.ravel()[compact_index(len(P))]."""
    full = np.arange(n * n).reshape(n, n)
    return np.concatenate([full[sl, sl].ravel() for sl in (em.PSI, em.VEL, em.POS)]
                          + [np.arange(9, n) * (n + 1)])


def compact_covariance(P):
    """The parts of P the solution reports: the psi, v, r 3x3 blocks and the variances of every
    further state (33 values for 15 states; + 6 scale-factor variances with 21)."""
    return np.concatenate((P[em.PSI, em.PSI].ravel(), P[em.VEL, em.VEL].ravel(),
                           P[em.POS, em.POS].ravel(), np.diag(P)[9:]))


class Recorder:
    """The solution rows (t-frame quantities and compact P), held until they are handed out.

    A row is recorded when its sample is mechanized; its covariance follows when the covariance
    interval it lies in closes (fill: P interpolated linearly in time between the interval's
    ends). take(until) hands out the rows earlier than `until` whose P is known; rows at or
    before the last time handed out are never recorded again (a re-run after a late measurement
    reproduces them unchanged). truncate_after(t) forgets the rows later than t, unfill_after(t)
    the covariance of the rows later than t (both for a re-run from a checkpoint)."""

    KEYS = ("time", "C_b_t", "v_tb_t", "r_tb_t", "b_a", "b_g", "P_compact", "s_a", "s_g",
            "m_a", "m_g", "held") + tuple(name for name, _ in calibration_solution.FIELDS)
    ROW_FIELDS = (0, 1, 2, 3, 6)       # one entry per row; the others are (3,) or (6,) per chunk

    @classmethod
    def _cut(cls, chunk, index):
        """The chunk's rows `index` (a slice or mask), the per-chunk fields as they are."""
        return [a[index] if i in cls.ROW_FIELDS else a for i, a in enumerate(chunk)]

    def __init__(self, width, scale_factors=False, misalignment=(), calibration=(),
                 calibration_values=None):
        self.width = width                      # values per compact P row
        self.scale_factors = scale_factors
        self.misalignment = tuple(misalignment)  # the layout's misalignment blocks: "m_a", "m_g"
        # the calibration values the rows carry (calibration_solution.fields_for's names) and
        # calibration_values(state), theirs for rows of `state` (replace_last)
        self.calibration = tuple(calibration)
        self.calibration_values = calibration_values
        self.keys = [i for i, key in enumerate(self.KEYS)
                     if i < 7 or (scale_factors and key in ("s_a", "s_g"))
                     or key in self.misalignment or key == "held" or key in self.calibration]
        self.chunks = []                        # [time, C, v, r, b_a, b_g, P_compact, s_a, s_g,
                                                #  m_a, m_g]
        self.filled = 0                         # rows (from the first held) whose P is known
        self._rows_total = 0
        self.taken_until = -np.inf
        self.shifted_until = -np.inf            # the last solution time handed out, shifted by
                                                # the clock-offset estimate (take_solution)

    def add(self, time, C_b_t, v_tb_t, r_tb_t, b_a, b_g, s_a=None, s_g=None, m_a=None,
            m_g=None, held=False, calibration=None):
        """Rows of mechanized samples, their P to follow (fill); b_a, b_g (and s_a, s_g) (3,)
        and m_a, m_g (6,) are the estimates they were mechanized with (kept once per call,
        expanded by take); `held`: mechanized from a bridged IMU gap past [imu] max_gap whose
        re-anchor is still to come (the solution's `quality` column); `calibration`: the
        calibration values they carry (calibration_solution.row_values; None: none)."""
        if len(time) and time[0] <= self.taken_until:
            new = time > self.taken_until
            time, C_b_t, v_tb_t, r_tb_t = time[new], C_b_t[new], v_tb_t[new], r_tb_t[new]
        n = len(time)
        if n == 0:
            return
        cal = calibration or {}
        self.chunks.append([time, C_b_t, v_tb_t, r_tb_t, b_a, b_g, np.empty((n, self.width)),
                            s_a, s_g, m_a, m_g, np.array([float(held)])]
                           + [cal.get(name) for name, _ in calibration_solution.FIELDS])
        self._rows_total += n

    def _rows(self):
        return sum(len(c[0]) for c in self.chunks)

    def _unfilled_from(self):
        """(chunk index, row offset) of the first row whose P is unknown; the unknown rows are
        the last ones, so this walks back from the end."""
        unfilled = self._rows_total - self.filled
        k = len(self.chunks)
        while unfilled > 0 and k > 0:
            k -= 1
            unfilled -= len(self.chunks[k][0])
        return k, -unfilled

    def fill(self, t_start, P_start, t_ends, P_ends):
        """Covariance of the rows in (t_start, t_ends[-1]]: compact P interpolated linearly in
        time, P_start (width,) at t_start, P_ends (m, width) at the interval ends t_ends (m,)."""
        if self.filled == self._rows_total:
            return
        one = len(t_ends) == 1
        if not one:
            t_all = np.concatenate(([t_start], t_ends))
            P_all = np.vstack((P_start[None], P_ends))
        k, skip = self._unfilled_from()
        for chunk in self.chunks[k:]:
            time = chunk[0]
            stop = (len(time) if time[-1] <= t_ends[-1] + _TIME_EPS     # the whole chunk
                    else int(np.searchsorted(time, t_ends[-1] + _TIME_EPS)))
            todo = slice(skip, stop)
            skip = 0
            t = time[todo]
            if len(t) == 0:
                break
            if one:                        # the common case: one interval
                w = ((t - t_start) / (t_ends[0] - t_start))[:, None]
                chunk[6][todo] = P_start + w * (P_ends[0] - P_start)
            else:
                j = np.searchsorted(t_all, t - _TIME_EPS) - 1
                np.minimum(np.maximum(j, 0, out=j), len(t_ends) - 1, out=j)
                w = ((t - t_all[j]) / (t_all[j + 1] - t_all[j]))[:, None]
                chunk[6][todo] = (1.0 - w) * P_all[j] + w * P_all[j + 1]
            self.filled += len(t)
            if todo.stop < len(time):
                break

    def replace_last(self, state: NavState, P_compact, held=False):
        """Overwrite the last recorded epoch if it is state.time (a fix applied exactly at an
        IMU epoch: the solution there includes the fix)."""
        if not self.chunks or abs(self.chunks[-1][0][-1] - state.time) > _TIME_EPS:
            return
        c = self.chunks[-1]
        if len(c[0]) > 1:                 # the last row becomes a chunk of its own
            self.chunks[-1] = self._cut(c, slice(None, -1))
            c = self._cut(c, slice(-1, None))
            self.chunks.append(c)
        c[1][-1], c[2][-1], c[3][-1], c[6][-1] = state.C_b_t, state.v_tb_t, state.r_tb_t, P_compact
        c[4], c[5], c[7], c[8], c[9], c[10] = (state.b_a, state.b_g, state.s_a, state.s_g,
                                               state.m_a, state.m_g)
        c[11] = np.array([float(held)])
        if self.calibration:
            values = self.calibration_values(state)
            for i, (name, _) in enumerate(calibration_solution.FIELDS, start=12):
                c[i] = values.get(name)

    def truncate_after(self, t):
        """Forget the rows later than t (s)."""
        while self.chunks and self.chunks[-1][0][0] > t:
            self.chunks.pop()
        if self.chunks and self.chunks[-1][0][-1] > t:
            keep = self.chunks[-1][0] <= t
            self.chunks[-1] = self._cut(self.chunks[-1], keep)
        self._rows_total = self._rows()
        self.filled = min(self.filled, self._rows_total)

    def unfill_after(self, t):
        """Mark the covariance of the rows later than t (s) unknown again."""
        before = 0
        for chunk in self.chunks:
            n_before = int(np.searchsorted(chunk[0], t + _TIME_EPS))
            before += n_before
            if n_before < len(chunk[0]):
                break
        self.filled = min(self.filled, before)

    def take(self, until=np.inf):
        """The recorded rows earlier than `until` (s) whose P is known, as arrays (KEYS), and
        forget them here; None if there are none."""
        out, budget = [], self.filled
        while self.chunks and budget > 0:
            chunk = self.chunks[0]
            n = min(budget, int(np.searchsorted(chunk[0], until, side="left")))
            if n == 0:
                break
            if n == len(chunk[0]):
                out.append(self.chunks.pop(0))
            else:
                out.append(self._cut(chunk, slice(None, n)))
                self.chunks[0] = self._cut(chunk, slice(n, None))
            budget -= n
            if n < len(chunk[0]):
                break
        if not out:
            return None
        taken = sum(len(c[0]) for c in out)
        self.filled -= taken
        self._rows_total -= taken
        self.taken_until = max(self.taken_until, float(out[-1][0][-1]))
        # the per-chunk fields repeated over their chunks' rows (one np.repeat, not a
        # broadcast view per chunk: at 20 Hz fixes a chunk is a few rows)
        counts = [len(c[0]) for c in out]
        return {self.KEYS[i]: (np.concatenate([c[i] for c in out]) if i in self.ROW_FIELDS
                               else np.repeat(np.array([c[i] for c in out], dtype=float),
                                              counts, axis=0))
                for i in self.keys}


QUALITY_POSITION_STD = 1       # solution `quality` bit: horizontal 1-sigma above the bound
QUALITY_HELD = 2               # bit: mechanized after an IMU gap past [imu] max_gap, before
                               # the fixes re-anchored the run (the bridge's state)


def quality_flags(pos_std_n, pos_std_e, position_std_bound, held=None):
    """The solution's `quality` column: 0 for an epoch within the configured limits, else the
    sum of QUALITY_POSITION_STD (horizontal 1-sigma sqrt(sn^2 + se^2) above
    position_std_bound, m; [filter] quality_position_std) and QUALITY_HELD (held: (n,) or
    (n, 1) flags, None for none)."""
    flags = np.where(np.hypot(pos_std_n, pos_std_e) > position_std_bound,
                     QUALITY_POSITION_STD, 0)
    if held is not None:
        flags = flags + QUALITY_HELD * (np.ravel(held) > 0)
    return flags.astype(float)


def to_user_frames(frame: frames.TangentialFrame, data, position_std_bound=None, layout=None):
    """Convert recorded t-frame arrays into the solution columns of docs/formats.md (docs/math.md, Eq. 58).

    Position -> geodetic (deg, m); v_tb_t -> local NED (m/s); C_b_t -> roll/pitch/yaw of C_b^n
    (deg, yaw in [0, 360)); sigmas: C_t^n P C_n^t for position/velocity, E^-1 C_t^n P_psi C_n^t
    E^-T for the Euler angles (E from frames.euler_error_jacobian), biases' sqrt of the diagonal.
    With scale-factor states (data has s_a, s_g): gyro_scale_x..z, accel_scale_x..z and their
    _std_ columns, in ppm. With misalignment states (data has m_a and/or m_g, (rows, 6) in
    error_model.OFF_DIAGONAL order): accel_misalignment_xy, _xz, _yx, _yz, _zx, _zy (M_ij: what
    axis i reads of the rate or force along axis j, ppm = urad) and their _std_ columns, for
    each sensor whose block the layout has; their compact-P entries follow the scale factors'
    (the layout's order). The rotations run in kernels.user_frames (row by row). With
    calibration states (data has lever_arm and/or time_offset, `layout` the run's
    error_model.StateLayout): lever_arm_x..z, time_offset and their _std_ columns, the time
    column shifted by the clock-offset estimate (calibration_solution.add_columns). With
    position_std_bound (m), the `quality` column last (quality_flags; data's "held" if any).
    """
    lat, lon, h = frame.to_geodetic(data["r_tb_t"])
    Pc = np.ascontiguousarray(data["P_compact"], dtype=float)
    n = len(lat)
    user = np.empty((n, 15))
    kernels.user_frames(n, Pc.shape[1], np.ascontiguousarray(np.radians(lat)),
                        np.ascontiguousarray(np.radians(lon)), np.ascontiguousarray(frame.C_t_e),
                        np.ascontiguousarray(data["C_b_t"], dtype=float),
                        np.ascontiguousarray(data["v_tb_t"], dtype=float), Pc, user)
    v_n, (roll, pitch, yaw) = user[:, 0:3], user[:, 3:6].T
    pos_std, vel_std, att_std = user[:, 6:9], user[:, 9:12], user[:, 12:15]
    ba_var, bg_var = Pc[:, 27:30], Pc[:, 30:33]
    out = {"time": data["time"], "lat": lat, "lon": lon, "height": h,
           "vel_n": v_n[:, 0], "vel_e": v_n[:, 1], "vel_d": v_n[:, 2],
           "roll": roll, "pitch": pitch, "yaw": yaw,
           "pos_std_n": pos_std[:, 0], "pos_std_e": pos_std[:, 1], "pos_std_d": pos_std[:, 2],
           "vel_std_n": vel_std[:, 0], "vel_std_e": vel_std[:, 1], "vel_std_d": vel_std[:, 2],
           "roll_std": att_std[:, 0], "pitch_std": att_std[:, 1], "yaw_std": att_std[:, 2],
           "gyro_bias_x": data["b_g"][:, 0], "gyro_bias_y": data["b_g"][:, 1],
           "gyro_bias_z": data["b_g"][:, 2],
           "accel_bias_x": data["b_a"][:, 0], "accel_bias_y": data["b_a"][:, 1],
           "accel_bias_z": data["b_a"][:, 2]}
    for axis, k in zip("xyz", range(3)):
        out[f"gyro_bias_std_{axis}"] = np.sqrt(bg_var[:, k])
    for axis, k in zip("xyz", range(3)):
        out[f"accel_bias_std_{axis}"] = np.sqrt(ba_var[:, k])
    if "s_a" in data:
        for name, key, var in (("gyro_scale", "s_g", Pc[:, 36:39]), ("accel_scale", "s_a", Pc[:, 33:36])):
            for axis, k in zip("xyz", range(3)):
                out[f"{name}_{axis}"] = data[key][:, k] * 1e6
            for axis, k in zip("xyz", range(3)):
                out[f"{name}_std_{axis}"] = np.sqrt(np.maximum(var[:, k], 0.0)) * 1e6
    first = 27 + (12 if "s_a" in data else 6)        # compact entry of the first further state
    for name, key in (("accel_misalignment", "m_a"), ("gyro_misalignment", "m_g")):
        if key not in data:
            continue
        var = Pc[:, first:first + 6]
        first += 6
        pairs = ["xyz"[i] + "xyz"[j] for i, j in em.OFF_DIAGONAL]
        for pair, k in zip(pairs, range(6)):
            out[f"{name}_{pair}"] = data[key][:, k] * 1e6
        for pair, k in zip(pairs, range(6)):
            out[f"{name}_std_{pair}"] = np.sqrt(np.maximum(var[:, k], 0.0)) * 1e6
    calibration_solution.add_columns(out, data, layout)
    if position_std_bound is not None:
        out["quality"] = quality_flags(out["pos_std_n"], out["pos_std_e"], position_std_bound,
                                       data.get("held"))
    return out
