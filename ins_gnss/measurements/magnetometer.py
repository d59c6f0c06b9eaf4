"""Magnetic heading from a three-axis magnetometer, a Measurement (base.py).

The reading, calibrated (hard iron h_b, soft iron A: m_b = A (m_raw - h_b), T, body FRD), is
levelled with the estimate's roll phi and pitch theta and gives the magnetic azimuth; the
World Magnetic Model's declination D (magnetic_field.py) makes it a true heading:

    m_lev = Ry(theta) Rx(phi) m_b,      psi_m = atan2(-m_lev_y, m_lev_x),      z = psi_m + D
    m_lev_x = m_x cos(theta) + (m_y sin(phi) + m_z cos(phi)) sin(theta)
    m_lev_y = m_y cos(phi) - m_z sin(phi)

The measured z uses the estimate's tilt, so its error carries the tilt error: with f the
azimuth of the levelled field and delta = truth minus estimate (docs/math.md, Eq. 3),

    dz = z - psi^ = delta psi - f_phi delta phi - f_theta delta theta,
    f_phi = (X dY/dphi - Y dX/dphi) / (X^2 + Y^2), X = m_lev_x, Y = -m_lev_y (and theta alike)

and H = (-f_phi, -f_theta, 1) E^-1 C^n_t on the attitude block, E = frames.euler_error_jacobian
(delta_psi^n = E (d phi, d theta, d psi)) and C^n_t the tangential-to-local-NED rotation. R is
sigma^2 / |m_lev,NE|^2 (each field component's noise sigma across the horizontal field).

Hard-iron states ([magnetometer] hard_iron_std; magnetometer_state): the hard iron used is then
[magnetometer] hard_iron + the MAG_HARD_IRON state's nominal value h^ (T, body FRD, a random
constant starting at zero), the reading m_b = A (raw - hard_iron - h^), and with the error
dh = h - h^ (truth minus estimate) the reading is the true field plus A dh, so

    dz += J A dh,      J = d psi_m / d m_b = (X dY/dm - Y dX/dm) / (X^2 + Y^2),
    dX/dm = (cos theta, sin phi sin theta, cos phi sin theta),  dY/dm = (0, -cos phi, sin phi)

A hard iron turns with the body, so its heading error goes round with the yaw (J A dh changes
sign over a half turn) while a yaw error stays: a vehicle that turns separates the two, and
GNSS sees the yaw in between. Level, J has no vertical part: the z component is observed only
through the tilt.

Robust to local disturbances (steel, motors, buildings): a reading whose field magnitude or dip
differs from the model's by more than MAX_MAGNITUDE_DEVIATION or MAX_DIP_DEVIATION gets
DISTURBED_VARIANCE_FACTOR times its variance (it still passes the gate, it moves nothing);
one whose heading disagrees with the estimate is gated like every kind, with the gate's own
recovery (widen below) after a lasting disagreement.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..error_model import AugmentedState
from ..frames import dcm_to_euler, euler_error_jacobian
from ..units import DEG
from .base import finite_time, finite_vector, positive_sigma
from .calibration import at_clock_offset
from .heading import widened_attitude, wrap_angle

MAG_HARD_IRON = "mag_hard_iron"     # augmented state: hard-iron correction (T, body FRD)
MAX_MAGNITUDE_DEVIATION = 0.15       # share of the model's |B|
MAX_DIP_DEVIATION = 5.0 * DEG        # rad
DISTURBED_VARIANCE_FACTOR = 1.0e4


def magnetometer_state(hard_iron_std_b) -> AugmentedState:
    """The MAG_HARD_IRON block: 3 components (body FRD), prior 1-sigma hard_iron_std_b (3,) T,
    a random constant (its heading error changes as the body turns; module docstring)."""
    sigma = np.maximum(np.asarray(hard_iron_std_b, float), 1e-12)      # a zero axis: ~fixed
    return AugmentedState(MAG_HARD_IRON, 3, sigma=tuple(sigma.tolist()))


@dataclass(frozen=True)
class MagneticHeading:
    """time (s, IMU time base), mag_b (3,) calibrated field (T, body FRD), sigma (T, 1-sigma of
    each component), field_n (3,) the model's field (T, local NED) at the place and date;
    soft_iron the 3x3 A the reading was calibrated with (identity when None), which maps the
    MAG_HARD_IRON state into the reading when the layout has it."""
    time: float
    mag_b: np.ndarray
    sigma: float
    field_n: np.ndarray
    index: int = -1
    soft_iron: np.ndarray | None = None
    kind = "magnetometer"
    informs_process_noise = False     # its errors move its own R's scale only (adaptive.py)
    defers_to_fixes = True            # no gate recovery while fixes agree (gating.py)

    def validate(self):
        finite_time("MagneticHeading", self.time)
        finite_vector("MagneticHeading", "mag_b", self.mag_b, 3)
        positive_sigma("MagneticHeading", "sigma", self.sigma, 1)
        b = finite_vector("MagneticHeading", "field_n", self.field_n, 3)
        if not math.hypot(b[0], b[1]) > 0.0:
            raise ValueError("MagneticHeading: the model's field has no horizontal part here")
        if self.soft_iron is not None:
            A = np.asarray(self.soft_iron, float)
            if A.shape != (3, 3) or not np.all(np.isfinite(A)):
                raise ValueError("MagneticHeading: soft_iron must be a finite 3x3 matrix")

    def fingerprint(self):
        return (self.kind, float(self.time), np.asarray(self.mag_b, float).tobytes(),
                float(self.sigma), np.asarray(self.field_n, float).tobytes(),
                None if self.soft_iron is None else np.asarray(self.soft_iron, float).tobytes())

    def _soft_iron(self):
        return np.eye(3) if self.soft_iron is None else np.asarray(self.soft_iron, float)

    def reading(self, state, layout) -> np.ndarray:
        """The calibrated field (T, body FRD) with the MAG_HARD_IRON state's estimate taken
        out when the layout has it: mag_b - A h^."""
        m = np.asarray(self.mag_b, float)
        if MAG_HARD_IRON in layout:
            m = m - self._soft_iron() @ state.aux[MAG_HARD_IRON]
        return m

    def disturbed(self, roll, pitch, m=None) -> bool:
        """Whether the reading's magnitude or dip (with the given tilt) is off the model's;
        `m` the reading to screen (mag_b when None)."""
        m = np.asarray(self.mag_b if m is None else m, float)
        b = np.asarray(self.field_n, float)
        norm_m, norm_b = float(np.linalg.norm(m)), float(np.linalg.norm(b))
        if abs(norm_m - norm_b) > MAX_MAGNITUDE_DEVIATION * norm_b:
            return True
        down = -math.sin(pitch) * m[0] + math.cos(pitch) * (math.sin(roll) * m[1]
                                                            + math.cos(roll) * m[2])
        dip_m = math.asin(max(-1.0, min(1.0, down / norm_m)))
        return abs(dip_m - math.asin(b[2] / norm_b)) > MAX_DIP_DEVIATION

    def innovation(self, state, imu):
        lat, lon, _ = imu.frame.to_geodetic(state.r_tb_t)
        C_t_n = imu.frame.C_t_n(float(lat), float(lon))
        roll, pitch, yaw = (float(a) for a in dcm_to_euler(C_t_n @ state.C_b_t))
        layout = imu.layout
        m_b = self.reading(state, layout)
        mx, my, mz = m_b.tolist()
        sr, cr, sp, cp = math.sin(roll), math.cos(roll), math.sin(pitch), math.cos(pitch)
        X = mx * cp + (my * sr + mz * cr) * sp
        Y = -(my * cr - mz * sr)
        dX_droll, dX_dpitch = (my * cr - mz * sr) * sp, -mx * sp + (my * sr + mz * cr) * cp
        dY_droll = my * sr + mz * cr
        h2 = X * X + Y * Y
        f_roll = (X * dY_droll - Y * dX_droll) / h2
        f_pitch = -Y * dX_dpitch / h2
        b = np.asarray(self.field_n, float)
        declination = math.atan2(b[1], b[0])
        dz = wrap_angle(math.atan2(Y, X) + declination - yaw)
        H_euler = np.array([-f_roll, -f_pitch, 1.0])
        H = np.zeros((1, layout.n))
        H[0, layout["psi"]] = H_euler @ np.linalg.solve(euler_error_jacobian(roll, pitch, yaw),
                                                        C_t_n)
        if MAG_HARD_IRON in layout:
            dX_dm = np.array([cp, sr * sp, cr * sp])
            dY_dm = np.array([0.0, -cr, sr])
            H[0, layout[MAG_HARD_IRON]] = ((X * dY_dm - Y * dX_dm) / h2) @ self._soft_iron()
        def rate():
            # the measured heading's rate: H_euler times the Euler angles' rates (omega_tb_b
            # in the body), the levelling's tilt being the estimate's at t
            wx, wy, wz = (imu.omega_ib_b - state.C_b_t.T @ imu.omega_ie_t).tolist()
            euler_rates = np.array([wx + (sr * wy + cr * wz) * sp / cp, cr * wy - sr * wz,
                                    (sr * wy + cr * wz) / cp])
            return np.array([H_euler @ euler_rates])

        dz, H = at_clock_offset(np.array([dz]), H, state, layout, rate)
        variance = float(self.sigma) ** 2 / h2
        if self.disturbed(roll, pitch, m_b):
            variance *= DISTURBED_VARIANCE_FACTOR
        return dz, H, np.array([[variance]])

    def widen(self, P, dz, layout):
        """Gate recovery: the attitude's variances grown by the squared heading innovation."""
        return widened_attitude(P, dz, layout)
