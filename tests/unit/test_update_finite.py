"""update_step._all_finite, the check after every update that the state and P stayed finite
(a failing one rolls the update back: tests/integration/test_streaming.py)."""
import warnings

import numpy as np

from ins_gnss.update_step import _all_finite


def test_all_finite_is_numpys_elementwise_test():
    rng = np.random.default_rng(3)
    P, r = rng.normal(size=(18, 18)), rng.normal(size=3)
    assert _all_finite(P, r)
    for bad in (np.nan, np.inf, -np.inf):
        for k in (0, 7, 323):
            Q = P.copy()
            Q.flat[k] = bad
            assert not _all_finite(r, Q) and not np.isfinite(Q).all()
    # finite values whose sum would overflow are finite, and the test warns of nothing
    huge = np.full(4, 1e308)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _all_finite(huge, r)
        assert not _all_finite(np.array([np.inf, -np.inf, 1.0]))
