"""What a run did, read off its Navigator: the per-fix records (a fix's position and velocity
parts together: gnss_fix_records, update_records, FixTable), the columns of NAME.gnss.csv
(gnss_quality), the summary line (RunSummary, noise_scales_text), and the side files beside a
solution (quality_path, write_events). pipeline.py runs the log and re-exports these names.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import datafiles, tables
from . import outputs as out_files
from .aiding import VehicleAiding
from .navigator import Navigator


@dataclass(frozen=True)
class FixRecord:
    """One GNSS fix's outcome, its parts (position, velocity) together: time (s), file row,
    NIS and dof summed over the parts, accepted when every part was, recovery when any was, the
    largest noise scale."""
    time: float
    index: int
    nis: float
    dof: int
    accepted: bool
    recovery: bool
    noise_scale: float
    process_noise_scale: float = 1.0
    weight: float = 1.0


class FixTable:
    """The per-fix records of a run as columns (time, index, nis, dof, accepted, recovery,
    noise_scale, process_noise_scale, weight: arrays of one entry per fix, in time order);
    iterating gives FixRecord."""

    FIELDS = ("time", "index", "nis", "dof", "accepted", "recovery", "noise_scale",
              "process_noise_scale", "weight")

    def __init__(self, **columns):
        for name in self.FIELDS:
            setattr(self, name, columns[name])

    def __len__(self):
        return len(self.time)

    def __iter__(self):
        for values in zip(*(getattr(self, name).tolist() for name in self.FIELDS)):
            yield FixRecord(*values)


def update_records(nav: Navigator, parts=None) -> FixTable:
    """The per-fix records of a run: the one place this module reads them from the Navigator
    (whose records are per measurement: a fix's position and velocity parts are gated apart).
    `parts`: gnss_fix_records(nav), if the caller has it."""
    if parts is None:
        parts = gnss_fix_records(nav)
    log = nav.updates
    have = parts >= 0
    rows = np.where(have, parts, 0)

    def column(name, empty):
        return np.where(have, log.column(name)[rows], empty)

    first = np.where(have[:, 0], rows[:, 0], rows[:, 1])
    return FixTable(time=log.column("time")[first], index=log.column("index")[first],
                    nis=column("nis", 0.0).sum(axis=1), dof=column("dof", 0).sum(axis=1),
                    accepted=column("accepted", True).all(axis=1),
                    recovery=column("recovery", False).any(axis=1),
                    noise_scale=column("noise_scale", -np.inf).max(axis=1),
                    process_noise_scale=column("process_scale", -np.inf).max(axis=1),
                    weight=column("weight", np.inf).min(axis=1))


GAPS_NAMED = 10                # IMU gaps the summary names one by one


@dataclass
class RunSummary:
    """What a run did: epochs written, fixes used and rejected, IMU gaps bridged, the start."""
    epochs: int
    fixes_used: int
    start: str
    navigator: Navigator
    fixes_rejected: int = 0
    fixes_skipped: int = 0          # outside the IMU time range, or before the start fix
    warnings: list = field(default_factory=list)   # plausibility findings kept with --force
    smoothing: dict = field(default_factory=dict)  # smooth_navigate's timings and store size
    aiding: VehicleAiding | None = None            # the [vehicle] aids and odometer, if any
    sensors: object = None          # sensor_aiding.SensorAiding: heading, barometer, magnetometer

    def describe(self) -> str:
        nav = self.navigator
        gaps = nav.gaps
        text = (f"{self.start}; {self.epochs} epochs, {self.fixes_used} GNSS fixes used, "
                f"{self.fixes_rejected} rejected by the innovation gate "
                f"({nav.recoveries} recoveries), {self.fixes_skipped} outside the run")
        text += noise_scales_text(nav)
        if gaps:
            longest = max(gaps, key=lambda g: g[1] - g[0])
            text += (f"; {len(gaps)} IMU gaps bridged, {sum(b - a for a, b in gaps):.3f} s in "
                     f"all, longest {longest[1] - longest[0]:.3f} s at t={longest[0]:.3f}")
            if len(gaps) > 1:                 # each gap by name, the first GAPS_NAMED of them
                named = ", ".join(f"{b - a:.3f} s at t={a:.3f}" for a, b in gaps[:GAPS_NAMED])
                more = len(gaps) - GAPS_NAMED
                text += f" (each: {named}" + (f", and {more} more)" if more > 0 else ")")
            long_gaps = [g for g in gaps if g[1] - g[0] > nav.config.imu.max_gap]
            if long_gaps:
                text += (f"; {len(long_gaps)} past [imu] max_gap "
                         f"({nav.config.imu.max_gap:g} s): the fixes after them re-anchored the "
                         "run (the solution's quality column flags the epochs before)")
        if self.aiding is not None:
            text += self.aiding.describe(nav.updates)
        if self.sensors is not None:
            text += self.sensors.describe(nav.updates, nav)
        return text


def noise_scales_text(nav: Navigator) -> str:
    """The summary's words on the learnt noise scales (adaptive.py) and re-anchors, or ""."""
    gate = nav.gate
    text = ""
    if gate.adaptive_noise:
        betas = {kind.replace("gnss_", ""): s.beta for kind, s in gate.scales.kinds.items()}
        moved = {k: b for k, b in betas.items() if abs(math.log(b)) > 0.01}
        if moved or abs(math.log(gate.scales.alpha)) > 0.01:
            text += ("; noise scales learnt at the end: "
                     + ", ".join(f"R {kind} x{b:.3g}" for kind, b in sorted(betas.items()))
                     + f", Q x{gate.scales.alpha:.3g}")
    else:
        scales = update_records(nav).noise_scale
        if scales.size and scales.max() > 1.0:
            text += (f"; fix sigmas scaled by the adaptive noise estimate on "
                     f"{np.mean(scales > 1.0) * 100:.0f} % of fixes (median "
                     f"{np.median(scales):.2f}, max {scales.max():.1f})")
    if gate.reanchors:
        text += f"; re-anchored on the fixes {gate.reanchors} times"
    return text


GNSS_KINDS = {"gnss_position": 0, "gnss_velocity": 1}     # part of a fix -> its column group


def gnss_fix_records(nav: Navigator) -> np.ndarray:
    """The navigator's GNSS records grouped by fix: (fixes, 2) entries of nav.updates, the
    position and the velocity record of each fix (-1 for a part the fix does not have), the
    fixes in the order of their first record (time order)."""
    log = nav.updates
    kind_of = {log.kinds.index(k): part for k, part in GNSS_KINDS.items() if k in log.kinds}
    if not kind_of:
        return np.zeros((0, 2), np.intp)
    codes = log.column("kind_code")
    mine = np.flatnonzero(np.isin(codes, list(kind_of)))
    fast = _fix_records_by_row(mine, codes[mine], log.column("index")[mine], kind_of)
    if fast is not None:
        return fast
    return _fix_records_by_key(mine, codes[mine], log.column("time")[mine],
                               log.column("index")[mine], kind_of,
                               nav.config.gnss.velocity_latency)


def _fix_records_by_key(mine, codes, times, rows, kind_of, latency):
    """gnss_fix_records' grouping, record by record: a fix is its source row, or where it has
    none its time in microseconds ([gnss] velocity_latency applies the velocity part at the
    fix's time - latency: added back, within a rounding step of the position part's, so a
    neighbouring key is tried too); a part a fix has already starts a new fix."""
    fixes, where = [], {}
    velocity = GNSS_KINDS["gnss_velocity"]
    for k, code, t, i in zip(mine.tolist(), codes.tolist(), times.tolist(), rows.tolist()):
        part = kind_of[code]
        if i >= 0:
            candidates = [("row", i)]
        else:
            key = round((t + latency if part == velocity else t) * 1e6)
            candidates = [("time", key), ("time", key - 1), ("time", key + 1)]
        slot = next((where[c] for c in candidates
                     if c in where and fixes[where[c]][part] < 0), None)
        if slot is None:
            slot = where[candidates[0]] = len(fixes)
            fixes.append([-1, -1])
        fixes[slot][part] = k
    return np.array(fixes, dtype=np.intp).reshape(-1, 2)


def _fix_records_by_row(mine, codes, rows, kind_of):
    """gnss_fix_records' grouping in array operations for the common case, every part with its
    source row and no row with a part twice: a fix is then its row, the fixes in the order of
    their rows' first records (what _fix_records_by_key gives then). None otherwise."""
    if mine.size == 0 or rows.min() < 0:
        return None
    part = np.zeros(mine.size, np.intp)
    for code, p in kind_of.items():
        part[codes == code] = p
    unique, first, slot = np.unique(rows, return_index=True, return_inverse=True)
    if np.unique(2 * slot + part).size != mine.size:       # a row with a part twice
        return None
    order = np.argsort(first, kind="stable")     # the fixes in their first record's order
    rank = np.empty(unique.size, np.intp)
    rank[order] = np.arange(unique.size)
    fixes = np.full((unique.size, 2), -1, np.intp)
    fixes[rank[slot], part] = mine
    return fixes


def gnss_quality(nav: Navigator) -> dict:
    """Per-fix quality columns: time, row (file line), accepted (1/0: every part of the fix was
    accepted), recovery (1/0), nis and dof (sums over the fix's parts), the position and velocity
    parts' own accepted_pos/accepted_vel and nis_pos/nis_vel, noise_scale, and the innovation
    (measured minus predicted) in t, NED at the origin (m, m/s); last innov_std_* (m, m/s), the
    root of the diagonal of each innovation's predicted covariance S = H P- H^T + R with the R
    in use (the S of nis), for the same components."""
    parts = gnss_fix_records(nav)
    log = nav.updates
    table = update_records(nav, parts)
    n = len(parts)
    out = {"time": table.time, "row": table.index.astype(float),
           "accepted": table.accepted.astype(float), "recovery": table.recovery.astype(float),
           "nis": table.nis, "dof": table.dof.astype(float), "noise_scale": table.noise_scale}
    innovation = np.full((n, 6), np.nan)
    variance = np.full((n, 6), np.nan)
    part_columns = {}                    # accepted_pos, nis_pos, accepted_vel, nis_vel
    for p, suffix in enumerate(("pos", "vel")):
        have = np.flatnonzero(parts[:, p] >= 0)
        if have.size == 0:
            continue
        entries = parts[have, p]
        innovation[have, 3 * p:3 * p + 3], variance[have, 3 * p:3 * p + 3] = \
            log.innovations(entries, 3)
        for name in ("accepted", "nis"):
            part_columns[f"{name}_{suffix}"] = np.full(n, np.nan)
            part_columns[f"{name}_{suffix}"][have] = log.column(name)[entries]
    for k, name in enumerate(("innov_n", "innov_e", "innov_d", "innov_vn", "innov_ve", "innov_vd")):
        if np.isfinite(innovation[:, k]).any():
            out[name] = innovation[:, k]
    out.update(part_columns)             # after the innovations: the file's column order
    out["process_noise_scale"] = table.process_noise_scale
    out["weight"] = table.weight
    for k, a in enumerate(("n", "e", "d", "vn", "ve", "vd")):    # added 2026-12-25: last
        if np.isfinite(innovation[:, k]).any():
            out[f"innov_std_{a}"] = np.sqrt(variance[:, k])
    return out


def quality_path(solution_csv, kind="gnss") -> Path:
    """Where a side file goes: beside the solution, `NAME.gnss.csv` (per-fix quality) or
    `NAME.events.csv` (kind 'events': detected periods), `.parquet` beside a Parquet solution."""
    path = Path(solution_csv)
    return path.with_name(f"{path.stem}.{kind}" + (".parquet" if tables.is_parquet(path) else ".csv"))


def write_events(path, events, output: out_files.OutputSet | None = None) -> None:
    """NAME.events.csv (or .parquet): `start,end,kind` (s, s, text), one row per aiding.Event.
    With `output` the file is a temporary of that set, renamed by its commit()."""
    path = Path(path)

    def opened(binary):
        return (datafiles.atomic_output(path, binary=binary) if output is None
                else output.file(path, binary=binary))

    if tables.is_parquet(path):
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.table({"start": [e.start for e in events], "end": [e.end for e in events],
                          "kind": pa.array([e.kind for e in events], pa.string())})
        with opened(True) as fh:
            pq.write_table(table, fh)
        return
    with opened(False) as fh:
        fh.write("start,end,kind\n")
        for e in events:
            fh.write(f"{e.start:.6f},{e.end:.6f},{e.kind}\n")
