"""A whole simulated scenario as simulate.simulate returns it (and the scenario writer and the
odometer take it): the arrays, the frame, the error model and its draw, the config document.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import frames
from ..scenarios import Profile
from .data import SimulatedGnss, SimulatedImu
from .imu_errors import ImuErrorModel, ImuErrorRealization
from .truth import TruthData


@dataclass
class SimulationResult:
    """A whole scenario: IMU, GNSS and truth arrays, the frame, the error model and its draw,
    and the config document (datasheet units, docs/formats.md keys only). imu and gnss are
    datafiles' data classes (SimulatedImu, SimulatedGnss: simulation/data.py), which
    pipeline.navigate and the Navigator take as they are."""
    profile: Profile
    frame: frames.TangentialFrame
    t0: float
    imu: SimulatedImu
    gnss: SimulatedGnss
    truth: TruthData
    imu_errors: ImuErrorModel
    imu_realization: ImuErrorRealization
    lever_arm_b: np.ndarray
    config: dict
    seed: int
