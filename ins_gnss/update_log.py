"""The per-measurement outcome log of a Navigator (Navigator.updates), held in columns.

One entry per measurement handed to the gate: time (s), source row, NIS with the R in use and
its degrees of freedom, the innovation (truth minus estimate in t) and the diagonal of its
predicted covariance S = H P- H^T + R (R in use: the S of the NIS), accepted / recovery flags,
the adaptive noise scale and the measurement kind. A ten-hour log at 1 Hz with position and
velocity holds 72,000 entries: as UpdateRecord objects with their own innovation arrays that
is ~25 MB of small Python objects (and as much again of malloc fragmentation); in these
columns it is ~6 MB, grown by doubling. Reading it entry by entry (indexing, iteration) gives
UpdateRecord objects made on access; the columns themselves serve the batch readers
(pipeline.gnss_quality and the per-fix records)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(slots=True)
class UpdateRecord:
    """What happened to one measurement: time, kind, source row, normalized innovation squared
    (with the R in use) and its degrees of freedom, the innovation (truth minus estimate in t)."""
    time: float
    index: int
    nis: float
    dof: int
    innovation: np.ndarray
    accepted: bool = True
    recovery: bool = False        # applied after rejections for gate_recovery_time, P widened
    noise_scale: float = 1.0      # R used = noise_scale * the measurement's R (adaptive noise)
    kind: str = ""
    process_scale: float = 1.0    # Q in use = process_scale * the [imu] figures' Q (adaptive)
    weight: float = 1.0           # the robust update's weight: R applied = R used / weight


BUFFERED = 256                 # entries appended before they move into the columns
_SCALARS = (("time", float), ("index", np.int64), ("nis", float), ("dof", np.int32),
            ("accepted", bool), ("recovery", bool), ("noise_scale", float), ("kind_code", np.int16),
            ("start", np.int64), ("process_scale", float), ("weight", float))


# the order of an appended entry's tuple (its ninth item, the entry's size, gives "start")
_BUFFER_ORDER = ("time", "index", "nis", "dof", "accepted", "recovery", "noise_scale",
                 "kind_code", "_size", "process_scale", "weight")


class UpdateLog:
    """A sequence of UpdateRecord stored as columns (module doc). append() adds one; del
    log[k:] (or truncate(k)) forgets the last ones (a re-run from a checkpoint)."""

    def __init__(self, capacity: int = 256):
        self._n = 0
        self._cols = {name: np.empty(capacity, dtype) for name, dtype in _SCALARS}
        self._values = np.empty(3 * capacity)        # the innovations, back to back
        self._variances = np.empty(3 * capacity)     # diag(S) of each, beside its values
        self._used = 0                               # values in use
        self.kinds: list[str] = []                   # kind_code -> kind
        self._codes: dict[str, int] = {}
        # entries appended since the last flush, as Python tuples and floats: one tuple per
        # entry costs a third of eleven numpy item stores (every fix appends two); moved into
        # the columns every BUFFERED entries and before anything reads or cuts the log
        self._rows: list[tuple] = []
        self._row_values: list[float] = []
        self._row_variances: list[float] = []

    def __len__(self) -> int:
        return self._n + len(self._rows)

    def append(self, time, index, nis, dof, innovation, accepted=True, recovery=False,
               noise_scale=1.0, kind="", process_scale=1.0, weight=1.0, variance=None):
        """Add one entry; `variance`: diag(S) of the innovation (units squared), NaN when
        not given."""
        code = self._codes.get(kind)
        if code is None:
            code = self._codes[kind] = len(self.kinds)
            self.kinds.append(kind)
        values = innovation.tolist() if isinstance(innovation, np.ndarray) else \
            [float(v) for v in innovation]
        self._rows.append((time, index, nis, dof, accepted, recovery, noise_scale, code,
                           len(values), process_scale, weight))
        self._row_values.extend(values)
        if variance is None:
            self._row_variances.extend([math.nan] * len(values))
        else:
            self._row_variances.extend(variance.tolist() if isinstance(variance, np.ndarray)
                                       else [float(v) for v in variance])
        if len(self._rows) >= BUFFERED:
            self._flush()

    def _flush(self):
        """Move the buffered entries into the columns (their values converted as numpy's item
        stores convert them: the same numbers)."""
        rows = self._rows
        if not rows:
            return
        m, n = len(rows), self._n
        size = len(self._row_values)
        if n + m > len(self._cols["time"]):
            grown = max(2 * len(self._cols["time"]), n + m)
            self._cols = {k: np.resize(v, grown) for k, v in self._cols.items()}
        if self._used + size > len(self._values):
            self._values = np.resize(self._values, 2 * (self._used + size))
            self._variances = np.resize(self._variances, len(self._values))
        c = self._cols
        # column by column from the tuples (each through its own dtype, as item stores do)
        columns = list(zip(*rows))
        for name, values in zip(_BUFFER_ORDER, columns):
            if name != "_size":
                c[name][n:n + m] = values
        sizes = np.asarray(columns[8], np.int64)
        c["start"][n:n + m] = self._used + np.concatenate(([0], np.cumsum(sizes[:-1])))
        self._values[self._used:self._used + size] = self._row_values
        self._variances[self._used:self._used + size] = self._row_variances
        self._used += size
        self._n = n + m
        self._rows, self._row_values, self._row_variances = [], [], []

    def truncate(self, n: int):
        """Keep the first n entries."""
        self._flush()
        if 0 <= n < self._n:
            self._n = n
            self._used = int(self._cols["start"][n])

    def __delitem__(self, key):
        if not (isinstance(key, slice) and key.step is None and key.stop is None):
            raise TypeError("UpdateLog: only `del log[k:]` (forget the last entries) is supported")
        start = 0 if key.start is None else key.start
        self.truncate(start if start >= 0 else max(0, len(self) + start))

    def column(self, name: str) -> np.ndarray:
        """One column (a read-only view) of the entries: time, index, nis, dof, accepted,
        recovery, noise_scale, process_scale, weight or kind_code (kinds[kind_code] is the
        kind)."""
        self._flush()
        view = self._cols[name][:self._n]
        view.flags.writeable = False
        return view

    def kind_mask(self, kind: str) -> np.ndarray:
        """Which entries are of `kind` (bool, len(self))."""
        self._flush()
        code = self._codes.get(kind)
        if code is None:
            return np.zeros(self._n, bool)
        return self._cols["kind_code"][:self._n] == code

    def nis_per_dof(self, kind: str) -> np.ndarray:
        """NIS / dof of the entries of `kind` (what the consistency figures of the scripts
        and docs/validation.md quote: the chi-square median per dof is ~0.79 for 3 dof)."""
        mask = self.kind_mask(kind)
        return self.column("nis")[mask] / self.column("dof")[mask]

    def innovation(self, k: int) -> np.ndarray:
        self._flush()
        start = int(self._cols["start"][k])
        return self._values[start:start + int(self._cols["dof"][k])].copy()

    def innovation_variance(self, k: int) -> np.ndarray:
        """diag(S) of entry k's innovation (NaN where the update did not compute it)."""
        self._flush()
        start = int(self._cols["start"][k])
        return self._variances[start:start + int(self._cols["dof"][k])].copy()

    def innovations(self, entries, dof: int):
        """(innovations, diag(S)) of `entries` (m,), each of `dof` values: two (m, dof)
        arrays (the rows of innovation(k) and innovation_variance(k)); ValueError for an entry
        of another size."""
        self._flush()
        entries = np.asarray(entries, np.intp)
        if np.count_nonzero(self._cols["dof"][:self._n][entries] != dof):
            raise ValueError(f"UpdateLog.innovations: an entry without {dof} values")
        at = self._cols["start"][:self._n][entries][:, None] + np.arange(dof)
        return self._values[at], self._variances[at]

    def __getitem__(self, key):
        self._flush()
        if isinstance(key, slice):
            return [self[k] for k in range(*key.indices(self._n))]
        k = int(key)
        if k < 0:
            k += self._n
        if not 0 <= k < self._n:
            raise IndexError("UpdateLog index out of range")
        c = self._cols
        return UpdateRecord(float(c["time"][k]), int(c["index"][k]), float(c["nis"][k]),
                            int(c["dof"][k]), self.innovation(k), bool(c["accepted"][k]),
                            bool(c["recovery"][k]), float(c["noise_scale"][k]),
                            self.kinds[c["kind_code"][k]], float(c["process_scale"][k]),
                            float(c["weight"][k]))

    def __iter__(self):
        self._flush()
        for k in range(self._n):
            yield self[k]

    def __repr__(self):
        self._flush()
        return f"UpdateLog({self._n} entries, kinds {self.kinds})"
