"""The online noise scales (adaptive.py) of a kind whose measurement says
informs_process_noise = False: innovations too large and positively correlated (a slowly
varying error, a hard iron turning with the body) move only its own R's scale, where a GNSS
kind's move Q's; and a kind refused more often than applied gets no tuning note."""
import math

import numpy as np

from ins_gnss.adaptive import NoiseScales, tuning_note


def _correlated(scales, kind, informs, n=300, sigma=3.0, rho=0.95, seed=4):
    """An AR(1) innovation of standard deviation `sigma` against S = 1 (3x optimistic,
    correlated at `rho` between consecutive measurements), 1 s apart."""
    rng = np.random.default_rng(seed)
    e = 0.0
    for k in range(n):
        e = rho * e + math.sqrt(1.0 - rho ** 2) * sigma * rng.standard_normal()
        dz = np.array([e])
        scales.learn(kind, float(k), dz, np.eye(1), float(dz @ dz), True,
                     informs_process_noise=informs)


def test_an_attitude_sensor_moves_its_own_r_never_q():
    anchor, sensor = NoiseScales(), NoiseScales()
    _correlated(anchor, "gnss_velocity", True)
    _correlated(sensor, "magnetometer", False)
    assert anchor.alpha > 4.0                          # read as a too-low gain: Q's fault
    assert sensor.alpha == 1.0
    assert sensor.beta("magnetometer") > 4.0           # the sensor's own R instead


def test_a_kind_refused_more_than_applied_gets_no_r_note():
    scales = NoiseScales()
    for k in range(100):
        dz = np.array([30.0])
        scales.learn("heading", float(k), dz, np.eye(1), 900.0, accepted=k % 4 == 0,
                     informs_process_noise=False)
    assert scales.beta("heading") > 16.0
    assert tuning_note(scales) is None
    copy = scales.copy()
    assert copy.kinds["heading"].rejected == scales.kinds["heading"].rejected == 75
