"""The gate's innovation-ratio window (gating.KindState): its median, kept sorted as ratios
arrive and leave, is statistics.median of the last WINDOW accepted ratios, through the window's
wrap-around, repeated values and checkpoint copies; Gate.ratio uses it from MIN_WINDOW accepted
measurements on, and only above ADAPT_THRESHOLD."""
import statistics

import numpy as np

from ins_gnss import gating
from ins_gnss.gating import ADAPT_THRESHOLD, MIN_WINDOW, WINDOW, Gate, KindState


def test_window_median_is_the_median_of_the_last_ratios(rng):
    state = KindState()
    arrived = []
    values = np.concatenate((rng.chisquare(3, 200) / 3, np.full(40, 1.25), rng.uniform(0, 5, 60)))
    for k, ratio in enumerate(values.tolist()):
        state.add(ratio)
        arrived.append(ratio)
        last = arrived[-WINDOW:]
        assert list(state.window) == last
        assert state.ordered == sorted(last)
        assert state.median() == statistics.median(last), k
        if k == 150:                                   # a checkpoint copy is independent
            copy = state.copy()
            copy.add(99.0)
            assert state.median() == statistics.median(last)
            assert copy.median() == statistics.median(last[1:] + [99.0])


def test_gate_ratio_uses_the_window_median_above_the_threshold():
    gate = Gate(0.9999, 10.0, 5)
    dof = 3
    per_dof = gating.chi2_median_per_dof(dof)
    for k in range(MIN_WINDOW - 1):                    # NIS of ratio 2: accepted below 17.5
        gate.decide("gnss_position", float(k), 2.0 * dof * per_dof, dof, 2.0 * dof * per_dof)
    assert gate.ratio("gnss_position") == 1.0          # too few accepted yet
    gate.decide("gnss_position", 99.0, 2.0 * dof * per_dof, dof, 2.0 * dof * per_dof)
    assert abs(gate.ratio("gnss_position") - 2.0) < 1e-12 and 2.0 > ADAPT_THRESHOLD
    for k in range(WINDOW):                            # a consistent filter: back to 1
        gate.decide("gnss_position", 100.0 + k, dof * per_dof, dof, dof * per_dof)
    assert gate.ratio("gnss_position") == 1.0
