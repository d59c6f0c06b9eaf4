"""Display decimation that keeps every curve's extremes (the figures of `plot` and `report`
draw from it; no figure that is computed, an RMS or a maximum, ever is)."""
from __future__ import annotations

import numpy as np


def extreme_indices(curves, buckets: int) -> np.ndarray:
    """Sorted sample indices: for each curve (n,) the index of its minimum and of its maximum
    in each of `buckets` equal buckets (NaN ignored), the union over the curves, plus the first
    and the last sample."""
    n = len(curves[0])
    buckets = max(1, int(buckets))
    size = -(-n // buckets)
    rows = np.arange(buckets) * size
    keep = [np.array([0, n - 1])]
    for y in curves:
        padded = np.full(buckets * size, np.nan)
        padded[:n] = np.asarray(y, float)
        padded = padded.reshape(buckets, size)
        finite = np.isfinite(padded)
        keep.append(rows + np.argmin(np.where(finite, padded, np.inf), axis=1))
        keep.append(rows + np.argmax(np.where(finite, padded, -np.inf), axis=1))
    idx = np.unique(np.concatenate(keep))
    return idx[idx < n]
