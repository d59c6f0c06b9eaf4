"""Axis conventions of the sources, converted to ours (body FRD, local NED) in one place.

ROS (REP 103 "Standard Units of Measure and Coordinate Conventions"; REP 145 for IMU drivers):
a body frame is x forward, y left, z up (FLU), and a geographic frame is east-north-up (ENU; the
NavSatFix covariance is "East, North, and Up (ENU), in row-major order" per its message
definition). Ours (docs/formats.md): body forward-right-down (FRD), local north-east-down (NED).

    FLU -> FRD:  x_frd = C_flu_frd x_flu,   C_flu_frd = diag(1, -1, -1)
                 (a rotation of 180 deg about x: det = +1, so a right-handed rotation rate
                 about FLU's z-up is minus the rate about FRD's z-down)
    ENU -> NED:  x_ned = C_enu_ned x_enu,   C_enu_ned = [[0, 1, 0], [1, 0, 0], [0, 0, -1]]
    a covariance: P_ned = C_enu_ned P_enu C_enu_ned^T (so var_n = P_enu[1,1], var_e =
                 P_enu[0,0], var_d = P_enu[2,2])

A specific force transforms like any vector: an FLU IMU at rest reads f_z = +g (up), ours
reads f_z = -g (down).
"""
from __future__ import annotations

import numpy as np

C_FLU_FRD = np.diag([1.0, -1.0, -1.0])
C_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def flu_to_frd(x_flu):
    """Vectors (..., 3) from forward-left-up to forward-right-down axes."""
    return np.asarray(x_flu, dtype=float) @ C_FLU_FRD.T


def enu_to_ned(x_enu):
    """Vectors (..., 3) from east-north-up to north-east-down components."""
    return np.asarray(x_enu, dtype=float) @ C_ENU_NED.T


def enu_covariance_to_ned_sigma(cov_enu):
    """1-sigma north, east, down (n, 3) from row-major 3x3 ENU covariances (n, 9): the square
    roots of the diagonal of C_enu_ned P C_enu_ned^T (cross terms are not carried by the CSV)."""
    cov = np.asarray(cov_enu, dtype=float).reshape(-1, 3, 3)
    variance_ned = np.einsum("ij,njk,lk->nil", C_ENU_NED, cov, C_ENU_NED)
    return np.sqrt(np.clip(np.diagonal(variance_ned, axis1=1, axis2=2), 0.0, None))


def quaternion_to_dcm(x, y, z, w):
    """The rotation matrix of a unit quaternion (x, y, z, w) as ROS stores it (Hamilton,
    scalar last): R = (w^2 - |v|^2) I + 2 v v^T + 2 w [v x], v = (x, y, z). For a transform
    parent -> child it maps child coordinates to parent ones: p_parent = R p_child + t."""
    q = np.array([x, y, z, w], dtype=float)
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
