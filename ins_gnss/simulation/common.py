"""What the simulator's rooms share: the argument checks (InputError naming the option), the
seed's random streams and the progress stepper."""
from __future__ import annotations

import math

from ..errors import InputError


def _finite(name, value, option, low=-math.inf, high=math.inf, low_open=False):
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} ({option}): expected a number, got {value!r}") from None
    if not math.isfinite(x) or x < low or x > high or (low_open and x == low):
        bound = (f"> {low:g}" if low_open else f">= {low:g}") if high == math.inf else \
            f"in {'(' if low_open else '['}{low:g}, {high:g}]"
        raise InputError(f"{name} ({option}): must be a finite number {bound}, got {value!r}")
    return x


def _vector3(name, value, option):
    try:
        vec = [float(v) for v in value]
    except (TypeError, ValueError):
        raise InputError(f"{name} ({option}): expected 3 numbers, got {value!r}") from None
    if len(vec) != 3 or not all(math.isfinite(v) for v in vec):
        raise InputError(f"{name} ({option}): expected 3 finite numbers, got {value!r}")
    return vec


SEED_STREAMS = ("imu_constants", "gyro_bias", "accel_bias", "gyro_noise", "accel_noise",
                "gnss_position", "gnss_velocity", "initial", "gnss_correlated")
# (SeedSequence.spawn children are numbered: a stream appended here leaves the others unchanged)


def _stepper(progress):
    """step(name): finish the previous stage of `progress` (a progress.Bar or None), start
    `name` (None: the last stage is done)."""
    state = {"started": False}

    def step(name):
        if progress is None:
            return
        if state["started"]:
            progress(1)
        state["started"] = name is not None
        if name is not None:
            progress.stage(name)
    return step
