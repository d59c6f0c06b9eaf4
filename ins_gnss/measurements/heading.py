"""Dual-antenna GNSS heading (and optionally pitch) of a baseline, a Measurement (base.py).

Two antennas on the vehicle, the secondary at baseline l_b (m, body FRD) from the primary,
give the baseline's azimuth (clockwise from true north) and its elevation. In local NED at the
current position, with C^n_t = frames.TangentialFrame.C_t_n(lat, lon):

    b_n = C^n_t C_b_t l_b,      heading = atan2(b_E, b_N),      pitch = atan2(-b_D, |b_NE|)

C_b_t = (I + [delta_psi x]) C^_b_t (docs/math.md, Eq. 1) moves the baseline by
delta b_n = -[b^_n x] C^n_t delta_psi, so, truth minus estimate (angles wrapped to (-pi, pi]):

    d heading / d b_n = (-b_E, b_N, 0) / |b_NE|^2
    d pitch / d b_n   = (b_D b_N / |b_NE|, b_D b_E / |b_NE|, -|b_NE|) / |b|^2
    H_psi = (d angle / d b_n) (-[b^_n x] C^n_t)

The rotation of local NED with position (C^n_t's derivative, ~1.6e-7 rad per m) is left out of
H: over a baseline's noise (0.1 deg = 1.7e-3 rad) it is nothing.

The baseline's azimuth in the body ([heading] azimuth_std; heading_state): its mounting error a
(rad, about the body's z axis) is then a random-constant state whose estimate a^ rotates the
configured baseline, l_b(a^) = Rz(a^) l_b, and with da = a - a^ (truth minus estimate)

    delta b_n = C^n_t C^_b_t (e_z x l_b(a^)) da,     H_a = (d angle / d b_n) C^n_t C^_b_t (e_z x l_b)

(for a level body d heading / da = 1). A heading alone cannot tell a from the yaw; the fixes'
velocities and accelerations see the yaw, and so separate the two as the vehicle moves.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..error_model import AugmentedState
from ..frames import skew
from .base import finite_time, finite_vector, positive_sigma
from .calibration import at_clock_offset

MIN_BASELINE = 0.05          # m: shorter baselines give no usable heading
HEADING_AZIMUTH = "heading_azimuth"   # augmented state: the baseline's azimuth error (rad)


def heading_state(azimuth_std) -> AugmentedState:
    """The HEADING_AZIMUTH block: 1 component, prior 1-sigma azimuth_std (rad), a random
    constant (module docstring)."""
    return AugmentedState(HEADING_AZIMUTH, 1, sigma=float(azimuth_std))


def _rotated_z(baseline_b, angle):
    c, s = math.cos(angle), math.sin(angle)
    x, y, z = (float(v) for v in baseline_b)
    return np.array([c * x - s * y, s * x + c * y, z])


def wrap_angle(a):
    """a (rad) wrapped to (-pi, pi]."""
    return math.pi - (math.pi - a) % (2.0 * math.pi)


@dataclass(frozen=True)
class DualAntennaHeading:
    """time (s, IMU time base), heading (rad, azimuth of the baseline from true north,
    clockwise), sigma_heading (rad), baseline_b (3,) m body FRD primary to secondary antenna;
    pitch and sigma_pitch (rad) optional (the baseline's elevation, positive up)."""
    time: float
    heading: float
    sigma_heading: float
    baseline_b: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    pitch: float | None = None
    sigma_pitch: float | None = None
    index: int = -1
    kind = "heading"
    informs_process_noise = False     # its errors move its own R's scale only (adaptive.py)
    defers_to_fixes = True            # no gate recovery while fixes agree (gating.py)

    def validate(self):
        finite_time("DualAntennaHeading", self.time)
        finite_vector("DualAntennaHeading", "heading", self.heading, 1)
        positive_sigma("DualAntennaHeading", "sigma_heading", self.sigma_heading, 1)
        b = finite_vector("DualAntennaHeading", "baseline_b", self.baseline_b, 3)
        if float(np.hypot(b[0], b[1])) < MIN_BASELINE:
            raise ValueError(f"DualAntennaHeading: baseline_b {b.tolist()} has less than "
                             f"{MIN_BASELINE} m across the body's x-y plane: no heading")
        if (self.pitch is None) != (self.sigma_pitch is None):
            raise ValueError("DualAntennaHeading: pitch and sigma_pitch go together")
        if self.pitch is not None:
            finite_vector("DualAntennaHeading", "pitch", self.pitch, 1)
            positive_sigma("DualAntennaHeading", "sigma_pitch", self.sigma_pitch, 1)

    def fingerprint(self):
        return (self.kind, float(self.time), float(self.heading), float(self.sigma_heading),
                np.asarray(self.baseline_b, float).tobytes(),
                None if self.pitch is None else (float(self.pitch), float(self.sigma_pitch)))

    def innovation(self, state, imu):
        layout = imu.layout
        lat, lon, _ = imu.frame.to_geodetic(state.r_tb_t)
        C_t_n = imu.frame.C_t_n(float(lat), float(lon))
        baseline_b = np.asarray(self.baseline_b, float)
        if HEADING_AZIMUTH in layout:
            baseline_b = _rotated_z(baseline_b, float(state.aux[HEADING_AZIMUTH][0]))
        b_n = C_t_n @ (state.C_b_t @ baseline_b)
        n, e, d = b_n.tolist()
        h2 = n * n + e * e
        h = math.sqrt(h2)
        rows = [np.array([-e / h2, n / h2, 0.0])]
        dz = [wrap_angle(float(self.heading) - math.atan2(e, n))]
        var = [float(self.sigma_heading) ** 2]
        if self.pitch is not None:
            b2 = h2 + d * d
            rows.append(np.array([d * n / h, d * e / h, -h]) / b2)
            dz.append(wrap_angle(float(self.pitch) - math.atan2(-d, h)))
            var.append(float(self.sigma_pitch) ** 2)
        d_b_d_psi = -skew(b_n) @ C_t_n
        H = np.zeros((len(rows), layout.n))
        H[:, layout["psi"]] = np.array(rows) @ d_b_d_psi
        if HEADING_AZIMUTH in layout:
            turned_n = C_t_n @ (state.C_b_t @ np.array([-baseline_b[1], baseline_b[0], 0.0]))
            H[:, layout[HEADING_AZIMUTH]] = (np.array(rows) @ turned_n)[:, None]

        def rate():          # d/dt of the angles: b_n turns with omega_tb_b
            omega_tb_b = imu.omega_ib_b - state.C_b_t.T @ imu.omega_ie_t
            b_dot_n = C_t_n @ (state.C_b_t @ np.cross(omega_tb_b, baseline_b))
            return np.array(rows) @ b_dot_n

        dz, H = at_clock_offset(np.array(dz), H, state, layout, rate)
        return dz, H, np.diag(var)

    def widen(self, P, dz, layout):
        """Gate recovery: the attitude's variances grown by the squared innovation."""
        return widened_attitude(P, dz, layout)


def widened_attitude(P, dz, layout):
    """A copy of P whose attitude variances are grown by the largest squared angle of dz
    (rad): the recovery of a kind that measures an angle of the attitude."""
    P = P.copy()
    psi = layout["psi"]
    P[psi, psi] += np.eye(3) * float(np.max(np.asarray(dz) ** 2))
    return P
