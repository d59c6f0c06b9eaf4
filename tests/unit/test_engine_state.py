"""The engine state (engine_state.EngineState) is everything a re-run needs: a checkpoint is its
copy, a restore gives back every field as it was, and a run changes nothing of the Navigator
outside it but the input side (Navigator.INPUT_SIDE)."""
import dataclasses
import pickle

import numpy as np
import pytest

from ins_gnss import simulate
from ins_gnss.engine_state import Checkpoint, EngineState, EventQueue
from ins_gnss.initialization import find_start
from ins_gnss.navigator import Navigator
from ins_gnss.pipeline import observations

from support.scenarios import as_inputs


@pytest.fixture(scope="module")
def inputs():
    result = simulate.simulate(profile="car", duration=40.0, imu_rate=100.0, gnss_rate=2.0,
                               imu_errors="mems", seed=8)
    imu, gnss, config = as_inputs(result)
    return imu, gnss, config, find_start(config, imu, gnss)


def _navigator(inputs, **kw):
    imu, gnss, config, start = inputs
    return Navigator(config, start.initial, frame=start.frame,
                     previous_imu_time=start.previous_imu_time, **kw)


def _push(nav, inputs, t_from, t_to, late=0.3):
    """The IMU samples in (t_from, t_to] one at a time, each fix `late` s after its time (a
    re-run from a checkpoint for each), a read now and then."""
    imu, gnss, config, start = inputs
    fixes = [f for f in observations(config, gnss, range(start.next_fix, len(gnss)))
             if t_from - late < f.time <= t_to - late]
    k = 0
    first = np.arange(len(imu.time)) >= start.first_imu
    for i in np.flatnonzero(first & (imu.time > t_from) & (imu.time <= t_to)):
        while k < len(fixes) and fixes[k].time <= imu.time[i] - late:
            nav.push_gnss(fixes[k])
            k += 1
        nav.push_imu(imu.time[i], imu.dtheta_b[i], imu.dv_b[i])
        if i % 37 == 0:
            nav.position, nav.std


def _described(engine: EngineState) -> dict:
    """Each field as bytes (pickled), the append-only logs by their marks."""
    marks = engine.marks()
    return {f.name: marks[f.name] if f.name in marks else pickle.dumps(getattr(engine, f.name))
            for f in dataclasses.fields(engine)}


def test_a_restore_gives_back_every_field_of_the_checkpoint(inputs):
    nav = _navigator(inputs, epoch_log=lambda event: None)
    t0 = inputs[3].initial.time
    _push(nav, inputs, t0 - 1.0, t0 + 10.0)
    nav.flush()
    saved = Checkpoint.of(nav._engine)
    before = _described(nav._engine)
    _push(nav, inputs, t0 + 10.0, t0 + 20.0)
    nav.flush()
    after_run = _described(nav._engine)
    # the run moved the fields (so that the comparison below can fail): all but those a car
    # drive without gaps leaves as they were
    unchanged = {name for name in before if before[name] == after_run[name]}
    assert unchanged <= {"recoveries", "pending_gaps", "gaps", "numerical_refusals",
                         "output_slot"}, unchanged
    restored = saved.restored()
    got = _described(restored)
    # the epoch-log events handed out since are final (no re-run changes them): the queue
    # keeps those after the checkpoint's mark that are not
    assert got.pop("log") == max(before.pop("log"), restored.log.dropped)
    assert got == before
    # and the logs themselves were cut back to the checkpoint's lengths
    assert len(nav.updates) == before["updates"]


def test_a_copy_shares_only_what_the_run_never_changes_in_place(inputs):
    nav = _navigator(inputs)
    t0 = inputs[3].initial.time
    _push(nav, inputs, t0 - 1.0, t0 + 5.0)
    nav.flush()
    engine = nav._engine
    copy = engine.copy()
    for f in dataclasses.fields(engine):
        value, copied = getattr(engine, f.name), getattr(copy, f.name)
        kept = f.metadata.get("copy") in ("append_only", "shared") or isinstance(
            value, (int, float, tuple, type(None)))
        assert (copied is value) == kept, f.name
    assert copy.filter.P is not engine.filter.P
    np.testing.assert_array_equal(copy.filter.P, engine.filter.P)


def test_a_field_without_a_copy_rule_is_refused(inputs):
    nav = _navigator(inputs)
    broken = dataclasses.replace(nav._engine, open=object())
    with pytest.raises(TypeError, match="no copy rule"):
        broken.copy()


def test_a_run_changes_nothing_of_the_navigator_outside_the_engine_state(inputs):
    """Every attribute the run rebinds or adds after construction is the input side's: a new
    mutable quantity of the run belongs in EngineState, where checkpoints copy it."""
    nav = _navigator(inputs, record=True, epoch_log=lambda event: None)
    after_init = {name: id(value) for name, value in vars(nav).items()}
    t0 = inputs[3].initial.time
    _push(nav, inputs, t0 - 1.0, t0 + 15.0)
    nav.take_solution()
    nav.finish()
    changed = {name for name, value in vars(nav).items()
               if after_init.get(name) != id(value)}
    assert "_engine" in changed                  # (re-runs restored it: the test sees rebinding)
    assert changed <= Navigator.INPUT_SIDE, changed - Navigator.INPUT_SIDE


def test_event_queue_marks_survive_handing_out_from_the_front():
    queue = EventQueue()
    queue.extend([(0.0, "a"), (1.0, "b"), (2.0, "c")])
    mark = queue.mark()
    queue.append((3.0, "d"))
    queue.drop_front(2)                      # a and b handed out
    queue.truncate(mark)
    assert list(queue) == [(2.0, "c")]
    queue.truncate(1)                        # a mark before what was handed out: all gone
    assert list(queue) == []
