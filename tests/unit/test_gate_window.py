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


def test_an_attitude_sensor_recovers_only_while_no_fix_agrees():
    """A heading rejected for gate_recovery_time (5 times at least) recovers when no GNSS fix
    was accepted since its rejections began (an outage: the INS drifted, the sensor may be
    right), and keeps being rejected when one was (the fixes agree with the INS)."""
    for fix_accepted, expected in ((False, gating.RECOVER), (True, gating.REJECT)):
        gate = Gate(0.99, 10.0, 5)
        gate.decide("gnss_position", 0.0, 1.0, 3, 1.0)            # accepted before the run
        decisions = []
        for k in range(11):                 # t = 1 .. 11 s: 10 s of rejections at the last
            t = 1.0 + k
            if fix_accepted and k == 3:
                gate.decide("gnss_position", t, 1.0, 3, 1.0)
            elif k == 3:                    # another sensor agreeing is not a fix agreeing
                gate.decide("barometer", t, 1.0, 1, 1.0)
            decisions.append(gate.decide("heading", t, 1e4, 1, 1e4, defers_to_fixes=True))
        assert decisions[-1] == expected, decisions
        assert gating.RECOVER not in decisions[:-1]
        # a GNSS kind recovers whatever the others did
        for k in range(11):
            last = gate.decide("gnss_velocity", 20.0 + k, 1e4, 3, 1e4)
        assert last == gating.RECOVER
