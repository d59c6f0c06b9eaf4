"""imu_stream.NominalInterval: the block-median estimate of the nominal IMU interval, whatever
the arrays the samples come in, against its definition sample by sample."""
import math

import numpy as np
import pytest

from ins_gnss.imu_stream import BLOCK, NominalInterval


def definition(dt):
    """Sample k's nominal interval by the module's definition: the median of the intervals of
    block k // BLOCK - 1; in the first block the median of the intervals before k (nan at 0)."""
    out = np.empty(len(dt))
    for k in range(len(dt)):
        b = k // BLOCK
        before = dt[(b - 1) * BLOCK:b * BLOCK] if b else dt[:k]
        out[k] = float(np.median(tuple(before.tolist()))) if len(before) else math.nan
    return out


@pytest.mark.parametrize("seed", range(6))
def test_nominal_is_the_definition_for_any_split(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 12 * BLOCK))
    dt = 0.005 + 1e-4 * rng.standard_normal(n)
    dt[rng.integers(0, n, 3)] = 0.05                      # a few long intervals
    cuts = np.sort(rng.choice(np.arange(1, n), size=min(n - 1, int(rng.integers(0, 9))),
                              replace=False)) if n > 1 else []
    estimate, got = NominalInterval(), []
    for a, b in zip(np.concatenate(([0], cuts)).astype(int), np.concatenate((cuts, [n])).astype(int)):
        got.append(estimate.nominal(dt[a:b], a))
    expected = definition(dt)
    np.testing.assert_array_equal(np.concatenate(got), expected)   # bit for bit, nan at 0


def test_state_after_a_call_is_that_of_one_sample_at_a_time():
    rng = np.random.default_rng(7)
    dt = 0.01 + 1e-4 * rng.standard_normal(5 * BLOCK + 17)
    whole, single = NominalInterval(), NominalInterval()
    whole.nominal(dt[:3], 0)
    whole.nominal(dt[3:], 3)
    for k in range(len(dt)):
        single.nominal(dt[k:k + 1], k)
    assert (whole.previous_block, whole.current, whole.block_start) == (
        single.previous_block, single.current, single.block_start)
    # a copy taken here (a checkpoint) goes on as the original
    a, b = whole.copy(), whole
    more = 0.01 + 1e-4 * rng.standard_normal(3 * BLOCK)
    np.testing.assert_array_equal(a.nominal(more, len(dt)), b.nominal(more.copy(), len(dt)))
