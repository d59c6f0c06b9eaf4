"""The per-fix records of a run (ins_gnss/run_records.py): the array grouping of a fix's
position and velocity records by source row gives what the record-by-record grouping gives,
and falls back to it where a record has no row or a row has a part twice."""
import numpy as np
import pytest

from ins_gnss import run_records as rr
from ins_gnss.update_log import UpdateLog

KIND_OF = {0: 0, 1: 1}             # kind code -> part (position 0, velocity 1)


def _both(codes, rows, times=None):
    codes, rows = np.asarray(codes), np.asarray(rows)
    mine = np.arange(len(codes)) * 2 + 1          # entries of a log with other kinds between
    times = np.arange(len(codes), dtype=float) if times is None else np.asarray(times, float)
    by_key = rr._fix_records_by_key(mine, codes, times, rows, KIND_OF, 0.0)
    return rr._fix_records_by_row(mine, codes, rows, KIND_OF), by_key


def test_rows_group_as_record_by_record():
    rng = np.random.default_rng(4)
    for trial in range(50):
        fixes = rng.permutation(60)[:40]              # source rows, not in order
        codes, rows = [], []
        for row in fixes.tolist():
            parts = [[0], [1], [0, 1], [1, 0]][rng.integers(4)]
            codes += parts
            rows += [row] * len(parts)
        # a velocity part may come a few records after its position part
        order = np.arange(len(codes)) + rng.integers(0, 3, len(codes)) * (trial % 2)
        order = np.argsort(order, kind="stable")
        fast, loop = _both(np.array(codes)[order], np.array(rows)[order])
        assert fast is not None
        np.testing.assert_array_equal(fast, loop)
        assert fast.dtype == loop.dtype and fast.shape == loop.shape


def test_other_cases_are_left_to_the_record_by_record_grouping():
    assert _both([0, 1, 0], [5, 5, 5])[0] is None         # row 5 has a position twice
    assert _both([0, 1], [-1, -1])[0] is None             # no source rows
    assert _both([], [])[0] is None


def test_innovations_of_entries_are_their_rows():
    log = UpdateLog(capacity=2)
    rng = np.random.default_rng(1)
    for k in range(9):
        dof = 1 if k % 4 == 3 else 3
        log.append(0.1 * k, k, 1.0, dof, rng.normal(size=dof), variance=rng.random(dof))
    entries = np.array([k for k in range(9) if k % 4 != 3][::-1])
    values, variances = log.innovations(entries, 3)
    np.testing.assert_array_equal(values, [log.innovation(k) for k in entries])
    np.testing.assert_array_equal(variances, [log.innovation_variance(k) for k in entries])
    with pytest.raises(ValueError):
        log.innovations([3], 3)                       # an entry of another size
