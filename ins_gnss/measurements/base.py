"""The measurement seam (docs/architecture.md, "Where a new sensor goes"): what every aiding measurement gives the engine.

A measurement is any object with

    time: float                                   s, on the IMU's time base
    kind: str                                     names its gate, records and duplicates
    innovation(state, imu) -> (dz, H, R)          dz (m,), H (m, k), R (m, m)

where dz = z~ - h(x^) is truth-minus-estimate (docs/math.md, Eq. 3), H its Jacobian with respect to the
error state (columns in the order of imu.layout; k <= n: a measurement of the core states only
may return the first 15 columns and the engine pads the rest with zeros) and R the noise
covariance. `state` is the nominal strapdown.NavState at `time` (with NavState.aux holding
the nominal values of augmented states), `imu` the ImuContext below. Optional members:

    gated: bool = True                            False: never gated (the chi-square test)
    index: int = -1                               row of the source file, for the records
    validate() -> None                            ValueError naming the bad field
    widen(P, dz, layout) -> P                     the prior P widened to admit dz, used by
                                                  gate recovery; absent: no recovery, the
                                                  kind is readmitted only by P's own growth
    informs_process_noise: bool = True            False: its innovations move only its own
                                                  R's noise scale, never Q's (adaptive.py;
                                                  a sensor of one angle or the height alone)
    defers_to_fixes: bool = False                 True: no gate recovery while GNSS fixes
                                                  are accepted (gating.py; a sensor of the
                                                  attitude alone: heading, magnetometer)

Navigator.push_measurement does the rest for every kind: the IMU interval is split at `time`,
the innovation gated on S = H P H^T + R, the update applied with filterpy, the error fed back
(closed loop) and the outcome recorded. A user adds a kind in their own module without
editing the package (tests/integration/test_measurements.py fuses a barometer that way).
"""
from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from ..error_model import StateLayout
from ..frames import TangentialFrame


class ImuContext(NamedTuple):
    """The IMU context at a measurement's time: nominal attitude C_b_t, the bias-corrected
    angular rate omega_ib_b (rad/s) and specific force f_ib_b (m/s^2) of the IMU interval that
    ends at `time` (the interval is split there), the Earth rate omega_ie_t (rad/s), the
    tangential frame, and the error-state layout (slices of every block)."""
    time: float
    C_b_t: np.ndarray
    omega_ib_b: np.ndarray
    f_ib_b: np.ndarray
    omega_ie_t: np.ndarray
    frame: TangentialFrame
    layout: StateLayout


@runtime_checkable
class Measurement(Protocol):
    time: float
    kind: str

    def innovation(self, state, imu: ImuContext) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """dz (m,), H (m, k <= n_states), R (m, m): truth minus estimate (docs/math.md, Eq. 1-3)."""


def finite_vector(owner: str, name: str, value, size: int) -> np.ndarray:
    """value as a float array of `size` finite numbers, else ValueError naming owner.name."""
    try:
        array = np.asarray(value, dtype=float).reshape(size)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}: {name} must be {size} numbers, got {value!r}") from None
    if not all(map(math.isfinite, array.tolist())):      # 1 us, np.isfinite().all() 4 us
        raise ValueError(f"{owner}: {name} must be finite, got {array.tolist()}")
    return array


def positive_sigma(owner: str, name: str, value, size: int) -> np.ndarray:
    """A 1-sigma vector: `size` finite numbers > 0, else ValueError naming owner.name."""
    sigma = finite_vector(owner, name, value, size)
    if not min(sigma.tolist()) > 0.0:
        raise ValueError(f"{owner}: {name} must be > 0, got {sigma.tolist()}")
    return sigma


def finite_time(owner: str, value) -> float:
    try:
        t = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}: time must be a number, got {value!r}") from None
    if not math.isfinite(t):
        raise ValueError(f"{owner}: time must be finite, got {t!r}")
    return t


def fingerprint(measurement) -> tuple:
    """What makes two measurements exact duplicates: the measurement's own fingerprint() if it
    has one, else kind, time and every value (dataclass fields, arrays by their bytes), or the
    object's identity for other classes."""
    own = getattr(measurement, "fingerprint", None)
    if own is not None:
        return own()
    if dataclasses.is_dataclass(measurement):
        values = []
        for f in dataclasses.fields(measurement):
            v = getattr(measurement, f.name)
            if f.name == "index":
                continue              # the same fix from another row is still a duplicate
            if isinstance(v, np.ndarray):
                v = (v.shape, v.tobytes())
            values.append(v)
        return (type(measurement).__name__, measurement.kind, float(measurement.time), tuple(values))
    return (type(measurement).__name__, id(measurement))


def widened(P: np.ndarray, block: slice, dz: np.ndarray) -> np.ndarray:
    """A copy of P with the variances of `block` (the states a measurement observes directly)
    grown by the squared innovation dz: the gate's recovery widening (gating.py)."""
    P = P.copy()
    P[block, block] += np.diag(dz ** 2)
    return P


def padded(H: np.ndarray, n: int) -> np.ndarray:
    """H (m, k <= n) with zero columns appended to n."""
    H = np.asarray(H, dtype=float)
    if H.ndim != 2 or H.shape[1] > n:
        raise ValueError(f"measurement H must be (m, <= {n}), got shape {H.shape}")
    if H.shape[1] == n:
        return H
    out = np.zeros((H.shape[0], n))
    out[:, :H.shape[1]] = H
    return out
