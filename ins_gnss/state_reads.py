"""The Navigator's reads: the state, its covariance and sigmas at the latest pushed IMU time
(a side mechanization that commits nothing: reads never change the result), and the final
solution rows in user frames (take_solution). A mixin of navigator.Navigator.
"""
from __future__ import annotations

import math

import numpy as np

from . import error_model as em
from . import frames
from .measurements.calibration import TIME_OFFSET, effective_lever_arm
from .calibration_solution import increasing
from .solution import compact_covariance, to_user_frames
from .propagation import _TIME_EPS, _steps
from .strapdown import NavState, end_state


class StateReads:
    """What a user reads from the engine (module docstring)."""

    def _read_state(self) -> NavState:
        """The nominal state at the latest pushed IMU time, for a read of the state (not of P).

        The samples not yet processed are mechanized from the committed state on the side (a
        preview: nothing of the engine changes, the next read continues from it) when they
        reach no measurement, hold no gap (no interval over twice the nominal one) and start
        after the state's time; the engine processes them when a measurement, a read of P or
        MAX_CHUNK_SAMPLES come. Otherwise, or once the preview is stale (the committed state
        moved), they are processed. The preview uses the committed gravity linearization (a
        relinearization in between moves it by far less than a millimetre)."""
        end = self._raw.end
        if self._engine.raw_index == end:
            self._process()
            return self._engine.nominal
        preview = self._preview
        if preview is not None and preview[0] is self._engine.nominal and preview[1] == end:
            return preview[2]
        nominal = self._engine.intervals.previous_block
        if (nominal is None or self._engine.raw_prev_time < self._engine.nominal.time - _TIME_EPS
                or (self._pending and self._pending[0][0] <= self._latest_imu_time + _TIME_EPS)):
            self._process()
            return self._engine.nominal
        engine = self._engine
        if preview is not None and preview[0] is engine.nominal and preview[1] < end:
            _, start, state, prev_time, previous = preview
        else:
            start, state, prev_time = engine.raw_index, engine.nominal, engine.raw_prev_time
            previous = engine.previous_increments
        rows = self._raw.rows(start, end)
        time = rows[:, 0]
        if np.any(_steps(prev_time, time) > 2.0 * nominal):
            self._process()
            return self._engine.nominal
        chunk = self.strapdown.mechanize(state, time, rows[:, 1:4], rows[:, 4:7], engine.gravity,
                                         previous)
        state = end_state(state, chunk)
        self._preview = (engine.nominal, end, state, float(time[-1]), chunk.previous)
        return state

    @property
    def state(self) -> NavState:
        """The nominal state at the latest pushed IMU time (a copy)."""
        state = self._read_state()
        return state.with_aux(self._aux_now(state.time)).copy()

    @property
    def time(self):
        return self._read_state().time

    @property
    def covariance(self):
        """P (n x n) of the error state in self.layout's order, in t (SI), at self.time."""
        self._process()
        return self._covariance_now()

    @property
    def position(self):
        """(lat deg, lon deg, height m) of the IMU."""
        state = self._read_state()
        if self._geodetic[0] is not state:
            self._geodetic = (state, self.frame.point_to_geodetic(state.r_tb_t))
        return self._geodetic[1]

    @property
    def velocity_ned(self):
        """Velocity in local NED at the current position (m/s)."""
        lat, lon, _ = self.position
        return self.frame.C_t_n(lat, lon) @ self._geodetic[0].v_tb_t

    @property
    def attitude(self):
        """(roll, pitch, yaw) in degrees of the body relative to local NED, yaw in [0, 360)."""
        lat, lon, _ = self.position
        roll, pitch, yaw = frames.dcm_to_euler(self.frame.C_t_n(lat, lon) @ self._geodetic[0].C_b_t)
        return (math.degrees(roll), math.degrees(pitch), math.degrees(yaw) % 360.0)

    @property
    def gyro_bias(self):
        """Current gyro bias estimate (rad/s), body axes."""
        self._process()
        return self._engine.nominal.b_g.copy()

    @property
    def accel_bias(self):
        """Current accelerometer bias estimate (m/s^2), body axes."""
        self._process()
        return self._engine.nominal.b_a.copy()

    @property
    def scale_factors(self):
        """Current (accelerometer, gyro) scale-factor estimates (dimensionless), body axes."""
        self._process()
        return self._engine.nominal.s_a.copy(), self._engine.nominal.s_g.copy()

    @property
    def misalignment(self):
        """Current (accelerometer, gyro) misalignment estimates M^_a, M^_g (3, 3, dimensionless
        ~ rad, zero diagonal): zero unless misalignment states are estimated."""
        self._process()
        s = self._engine.nominal
        return em.misalignment_matrix(s.m_a), em.misalignment_matrix(s.m_g)

    @property
    def lever_arm(self):
        """The GNSS antenna's lever arm used (m, body FRD, IMU to antenna): [gnss] lever_arm
        plus the estimate of the lever-arm state ([gnss] lever_arm_std), else [gnss] lever_arm;
        its 1-sigma in std["lever_arm_std_x".."_z"]."""
        self._process()
        return np.array(effective_lever_arm(self.lever_arm_b, self._engine.nominal, self.layout),
                        float)

    @property
    def time_offset(self):
        """The IMU-to-GNSS clock offset (s; IMU time + offset = GNSS time): [imu] time_offset
        plus the estimate of the clock-offset state ([imu] time_offset_std > 0), else [imu]
        time_offset; its 1-sigma in std["time_offset_std"]. With the state, the solution's
        epochs are the engine's (self.time) plus the state's estimate (docs/formats.md)."""
        self._process()
        offset = float(self.config.imu.time_offset)
        if TIME_OFFSET in self.layout:
            offset += float(self._engine.nominal.aux[TIME_OFFSET][0])
        return offset

    @property
    def std(self):
        """1-sigma values in user frames: dict of arrays (m NED, m/s NED, deg roll/pitch/yaw,
        rad/s and m/s^2 for the biases; with calibration states m for the lever arm and s for
        the clock offset)."""
        self._process()
        s = self._engine.nominal
        data = {"time": np.array([s.time]), "C_b_t": s.C_b_t[None], "v_tb_t": s.v_tb_t[None],
                "r_tb_t": s.r_tb_t[None], "b_a": s.b_a[None], "b_g": s.b_g[None],
                "P_compact": compact_covariance(self._covariance_now())[None]}
        if self.layout.scale_factors:
            data["s_a"], data["s_g"] = s.s_a[None], s.s_g[None]
        for block in self.layout.misalignment_blocks:
            data[block] = getattr(s, block)[None]
        for name, value in (self._calibration_values(s) or {}).items():
            data[name] = value[None]
        sol = to_user_frames(self.frame, data, layout=self.layout)
        return {k: sol[k][0] for k in sol if "std" in k}

    def take_solution(self):
        """The recorded epochs that are final (older than the latest IMU sample by more than
        max_latency, or all after finish()), in user frames (see solution.to_user_frames)."""
        if self.recorder is None:
            raise RuntimeError("Navigator(record=True) is needed to record a solution")
        horizon = self._final_horizon()
        # the samples up to the covariance interval that holds the horizon (its rows' sigma
        # is known once it closes), and no further: a fix pushed late then needs no re-run
        self._process(max(self._due_stop(), self._stop_after(horizon + self._interval)))
        data = self.recorder.take(horizon)
        if data is None:
            return None
        out = to_user_frames(self.frame, data, self.config.filter.quality_position_std,
                             self.layout)
        if self._calibration_fields:         # shifted epochs kept strictly increasing
            out, self.recorder.shifted_until = increasing(out, self.recorder.shifted_until)
            if len(out["time"]) == 0:
                return None
        return out
