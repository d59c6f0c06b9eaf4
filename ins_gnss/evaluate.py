"""Error statistics of a navigation solution against a reference trajectory (`ins-gnss evaluate`).

What is computed
----------------
Errors are **solution minus truth** (the estimate's error as a user sees it; note the filter's
error *state* is truth minus estimate, docs/math.md, Eq. 1).

* Selection: `skip` s after the solution's first epoch (the filter's convergence) and the epochs
  outside `window` (START, END absolute times) are left out of every figure.
* Alignment: the truth is interpolated linearly in time to each solution epoch. Angles are
  unwrapped (period 360 deg) before interpolating, so a yaw going 359 -> 1 deg interpolates
  through 0, not through 180. Solution epochs outside the truth's time span, or inside a gap of
  the truth longer than `max_truth_gap` (default 3x the truth's median interval), are dropped;
  the figures say how many epochs were scored (`epochs_scored`) and dropped.
* Position error (m): north, east, down of the solution point in the local NED frame whose
  origin is the interpolated truth point (pymap3d geodetic2ned on WGS-84, exact at any distance,
  so no tangential-frame approximation enters). horizontal = sqrt(n^2 + e^2),
  3D = sqrt(n^2 + e^2 + d^2).
* Velocity error (m/s): difference of the local-NED velocities, per axis, horizontal and 3D.
* Attitude error (deg): ZYX Euler-angle differences wrapped to (-180, 180] -- the same quantities
  as the solution's `roll_std, pitch_std, yaw_std`, so the consistency figures compare like with
  like. A 2 deg yaw offset gives yaw error 2; yaw 1 against a truth of 359 gives +2, not -358.
  Also the total attitude error `att_angle` (deg): the angle of the rotation C_sol C_truth^T,
  independent of the Euler convention and free of its singularity at pitch +-90 deg (where the
  individual roll and yaw errors lose meaning).
* Bias errors (when the truth has `gyro_bias_*` / `accel_bias_*`, as from our simulator):
  solution estimate minus true bias, gyro in deg/h, accelerometer in mg.
* Statistics per quantity: `mean` (signed components only), `rms` = sqrt(mean(e^2)),
  `p95` = 95th percentile of |e| (numpy's linear interpolation between order statistics),
  `max` = max |e|.
* Consistency (where the solution has the state's 1-sigma column): fraction of epochs with
  |e| <= k sigma, k = 1, 2, 3 (a Gaussian gives 0.683, 0.954, 0.997), and the normalised
  estimation error squared per group, NEES = sum_i (e_i / sigma_i)^2 over the group's
  components, averaged over the epochs. The solution file carries only the diagonal of the
  covariance (no cross-covariances), so this NEES ignores correlations between the components;
  its expected value for a consistent filter is the group's dimension (`nees_*_expected`).
  Epochs with a sigma <= 0 are left out of that state's consistency figures.
* Sanity of the pair (evaluate_files, unless `force`): a truth whose track lies a median
  horizontal distance over MAX_TRUTH_DISTANCE from the solution (another trajectory's), and a
  SOLUTION without sigma columns against a TRUTH with them (the arguments swapped), are
  InputErrors naming the files (and the median distance).
* GNSS outages: from `--outages START:END,...` (absolute times) or from the gaps of a GNSS file
  longer than `gap_factor` x its median fix interval (the outage is the gap between the two
  fixes), and its unaided tail: the fixes ending that long before the solution does (from the
  last fix to the solution's last epoch; outages.py). Epochs strictly inside an outage are scored again (`outage_*` figures) and per outage:
  duration, max horizontal error, horizontal error at the last epoch before GNSS returns.
  Growth of the max horizontal error m with outage length T: least-squares fits through the
  origin, m = k1 T (`outage_growth_linear`, m/s) and m = k2 T^2 (`outage_growth_quadratic`,
  m/s^2; k2 is half the equivalent constant acceleration error).

Figure keys (JSON, and names for `--max NAME=VALUE` / `--min NAME=VALUE`)
--------------------------------------------------------------------------
Units: m, m/s, deg, deg/h (gyro bias), mg (accelerometer bias), s. A key is present only when
the inputs allow it (a reference without attitude has no `roll_*`, `yaw_*`, ...).

* counts: `epochs_solution`, `epochs_scored`, `epochs_left_out` (by `skip` and `window`),
  `epochs_outside_truth` (outside the truth span), `epochs_in_truth_gaps`, `scored_span_s` (time
  from the first to the last scored epoch)
* components `pos_n, pos_e, pos_d, vel_n, vel_e, vel_d, roll, pitch, yaw, gyro_bias_x..z,
  accel_bias_x..z`: `<q>_mean`, `<q>_rms`, `<q>_p95`, `<q>_max`
* magnitudes `horizontal, pos_3d, vel_horizontal, vel_3d, tilt, att_angle`: `<q>_rms`, `<q>_p95`,
  `<q>_max` (tilt = sqrt(roll^2 + pitch^2) of the Euler-angle errors)
* consistency: `within_1sigma_<state>`, `within_2sigma_<state>`, `within_3sigma_<state>`
  (fractions 0..1) for the component states above; `nees_<group>_mean` and
  `nees_<group>_expected` for the groups `pos, vel, att, gyro_bias, accel_bias`
* outages: `outage_count`, `outage_total_s`, `outage_epochs`, `outage_<key>` for the position,
  velocity and attitude statistics above (e.g. `outage_horizontal_max`), `outage_growth_linear`,
  `outage_growth_quadratic`, `outage_within_{1,2,3}sigma_<state>` (consistency inside outages)
* nested, with `--forward FORWARD_CSV` (a smoothed run's forward solution): `forward`, the same
  figures of the forward solution (the text report adds a forward-against-smoothed table of
  COMPARED figures)
* nested, not usable as thresholds: `outages` (list of {`start`, `end`, `duration`, `epochs`,
  `max_horizontal`, `end_horizontal`, `rms_horizontal`, `max_pos_3d`}) and `info` (strings:
  error convention, frames, units, files).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pymap3d

from . import frames, datafiles
from .errors import InputError
from .evaluate_figures import (  # noqa: F401 (API: evaluate.format_table, evaluate.COMPONENTS, ...)
    _ANGLES, _GROUPS, _MAGNITUDES, _OUTAGE_QUANTITIES, COMPARED, COMPONENTS, GAUSSIAN_WITHIN,
    SIGMA_LEVELS, check_thresholds, compare_forward, figure_names, format_table,
    parse_thresholds, to_json, unit_of)
from .outages import GAP_FACTOR, outages_from_gnss, parse_outages  # noqa: F401 (API)
from .units import DEG, DEG_PER_HOUR, MILLI_G  # noqa: F401 (evaluate.DEG_PER_HOUR, ...)

REQUIRED = ("time", "lat", "lon", "height")
SIGMA_COLUMNS = ("pos_std_n", "pos_std_e", "pos_std_d")   # a solution's; a truth seldom has them
MAX_TRUTH_DISTANCE = 1000.0              # m: median horizontal distance of a truth of this run


# ----------------------------------------------------------------------------- helpers

def wrap_deg(angle):
    """Wrap angles (deg) to (-180, 180]."""
    return 180.0 - np.mod(180.0 - np.asarray(angle, dtype=float), 360.0)


def rotation_angle_deg(C):
    """Angle (deg) of rotation matrices (..., 3, 3): atan2(|vee(C - C^T)| / 2, (tr C - 1) / 2)."""
    v = np.stack([C[..., 2, 1] - C[..., 1, 2], C[..., 0, 2] - C[..., 2, 0],
                  C[..., 1, 0] - C[..., 0, 1]], -1)
    trace = C[..., 0, 0] + C[..., 1, 1] + C[..., 2, 2]
    return np.degrees(np.arctan2(0.5 * np.linalg.norm(v, axis=-1), 0.5 * (trace - 1.0)))


def _interpolate(columns, idx, w, angle_columns):
    """Linear interpolation x[idx] + w (x[idx + 1] - x[idx]) of each column (angles unwrapped
    first, period 360 deg)."""
    out = {}
    for name, x in columns.items():
        x = np.asarray(x, dtype=float)
        if name in angle_columns:
            x = np.unwrap(x, period=360.0)
        out[name] = x[idx] + w * (x[idx + 1] - x[idx])
    return out


@dataclass
class AlignedErrors:
    """Solution errors at the scored epochs (solution minus truth), in the figures' units.

    time: (N,) solution times (s); err[state] and sigma[state]: (N,) arrays in the state's unit
    (m, m/s, deg, deg/h, mg); mag[name]: (N,) magnitudes (horizontal, pos_3d, ..., att_angle).
    solution / truth: the solution rows kept and the truth interpolated to them (file units).
    """
    time: np.ndarray
    err: dict = field(default_factory=dict)
    sigma: dict = field(default_factory=dict)
    mag: dict = field(default_factory=dict)
    solution: dict = field(default_factory=dict)
    truth: dict = field(default_factory=dict)
    epochs_solution: int = 0
    epochs_outside_truth: int = 0
    epochs_in_truth_gaps: int = 0


def align(solution: dict, truth: dict, max_truth_gap: float | None = None) -> AlignedErrors:
    """Interpolate the truth to the solution epochs and form the errors (see module docstring).

    solution and truth map CSV column names to arrays in file units (deg for lat/lon/angles,
    m, m/s, rad/s and m/s^2 for biases); both need time, lat, lon, height with strictly increasing
    time. Raises InputError if the truth has fewer than two rows or no solution epoch falls
    inside it.
    """
    for what, table in (("solution", solution), ("truth", truth)):
        missing = [c for c in REQUIRED if c not in table]
        if missing:
            raise InputError(f"{what}: missing column {missing[0]!r}")
    t_sol = np.asarray(solution["time"], dtype=float)
    t_tru = np.asarray(truth["time"], dtype=float)
    if t_tru.size < 2:
        raise InputError("truth: at least two rows are needed to interpolate")
    if max_truth_gap is None:
        max_truth_gap = 3.0 * float(np.median(np.diff(t_tru)))
    inside = (t_sol >= t_tru[0]) & (t_sol <= t_tru[-1])
    idx_all = np.clip(np.searchsorted(t_tru, t_sol, side="right") - 1, 0, t_tru.size - 2)
    interval = t_tru[idx_all + 1] - t_tru[idx_all]
    # an epoch that coincides with a truth sample is scored even at the edge of a long gap
    gap = ((interval > max_truth_gap) & (t_sol != t_tru[idx_all])
           & (t_sol != t_tru[idx_all + 1]))
    keep = inside & ~gap
    if not keep.any():
        raise InputError(f"no solution epoch inside the truth time span "
                         f"[{float(t_tru[0])!r}, {float(t_tru[-1])!r}] (solution: "
                         f"[{float(t_sol[0])!r}, {float(t_sol[-1])!r}])")
    t = t_sol[keep]
    idx = idx_all[keep]
    w = (t - t_tru[idx]) / (t_tru[idx + 1] - t_tru[idx])
    sol = {k: np.asarray(v, dtype=float)[keep] for k, v in solution.items()}
    angle_columns = set(_ANGLES) | {"lon"}
    tru = _interpolate({k: v for k, v in truth.items() if k != "time"}, idx, w, angle_columns)
    tru["time"] = t
    tru["lon"] = wrap_deg(tru["lon"])
    out = AlignedErrors(time=t, solution=sol, truth=tru, epochs_solution=int(t_sol.size),
                        epochs_outside_truth=int((~inside).sum()),
                        epochs_in_truth_gaps=int((inside & gap).sum()))

    n, e, d = pymap3d.geodetic2ned(sol["lat"], sol["lon"], sol["height"],
                                   tru["lat"], tru["lon"], tru["height"])
    out.err.update(pos_n=np.asarray(n, float), pos_e=np.asarray(e, float),
                   pos_d=np.asarray(d, float))
    for state, (sol_col, tru_col, _, _, scale) in COMPONENTS.items():
        if sol_col is None or sol_col not in sol or tru_col not in tru:
            continue
        diff = sol[sol_col] - tru[tru_col]
        out.err[state] = wrap_deg(diff) if state in _ANGLES else diff * scale
    for state, (_, _, std_col, _, scale) in COMPONENTS.items():
        if state in out.err and std_col in sol:
            out.sigma[state] = sol[std_col] * scale
    for name, (parts, _) in _MAGNITUDES.items():
        if name == "att_angle":
            if all(a in sol and a in tru for a in _ANGLES):
                C_sol = frames.euler_to_dcm_many(*(np.radians(sol[a]) for a in _ANGLES))
                C_tru = frames.euler_to_dcm_many(*(np.radians(tru[a]) for a in _ANGLES))
                out.mag[name] = rotation_angle_deg(C_sol @ np.swapaxes(C_tru, -1, -2))
        elif all(p in out.err for p in parts):
            out.mag[name] = np.sqrt(sum(out.err[p] ** 2 for p in parts))
    return out


def _statistics(figures, prefix, name, e):
    a = np.abs(e)
    if name in COMPONENTS:
        figures[f"{prefix}{name}_mean"] = float(np.mean(e))
    figures[f"{prefix}{name}_rms"] = float(np.sqrt(np.mean(e * e)))
    figures[f"{prefix}{name}_p95"] = float(np.percentile(a, 95.0))
    figures[f"{prefix}{name}_max"] = float(np.max(a))


def _error_figures(figures, al: AlignedErrors, mask, prefix, quantities):
    for q in quantities:
        series = al.err.get(q, al.mag.get(q))
        if series is not None and mask.any():
            _statistics(figures, prefix, q, series[mask])


def _consistency(figures, al: AlignedErrors, mask=None, prefix=""):
    """within_{k}sigma_<state> (and the NEES groups, over all epochs only) for the epochs of
    mask (default: all), named with prefix ("outage_" inside outages)."""
    for state, sigma in al.sigma.items():
        valid = (sigma > 0.0) if mask is None else (sigma > 0.0) & mask
        if not valid.any():
            continue
        ratio = np.abs(al.err[state][valid]) / sigma[valid]
        for k in SIGMA_LEVELS:
            figures[f"{prefix}within_{k}sigma_{state}"] = float(np.mean(ratio <= k))
    if mask is not None:
        return
    for group, states in _GROUPS.items():
        present = [s for s in states if s in al.sigma]
        if not present:
            continue
        valid = np.logical_and.reduce([al.sigma[s] > 0.0 for s in present])
        if not valid.any():
            continue
        nees = sum((al.err[s][valid] / al.sigma[s][valid]) ** 2 for s in present)
        figures[f"nees_{group}_mean"] = float(np.mean(nees))
        figures[f"nees_{group}_expected"] = len(present)


# ----------------------------------------------------------------------------- outages

def _outage_figures(figures, al: AlignedErrors, outages):
    rows = []
    union = np.zeros(al.time.size, dtype=bool)
    for start, end in outages:
        mask = (al.time > start) & (al.time < end)
        union |= mask
        row = {"start": float(start), "end": float(end), "duration": float(end - start),
               "epochs": int(mask.sum())}
        if mask.any():
            h = al.mag["horizontal"][mask]
            row.update(max_horizontal=float(h.max()), end_horizontal=float(h[-1]),
                       rms_horizontal=float(np.sqrt(np.mean(h * h))),
                       max_pos_3d=float(al.mag["pos_3d"][mask].max()))
        rows.append(row)
    figures["outages"] = rows
    figures["outage_count"] = len(rows)
    figures["outage_total_s"] = float(sum(r["duration"] for r in rows))
    figures["outage_epochs"] = int(union.sum())
    _error_figures(figures, al, union, "outage_", _OUTAGE_QUANTITIES)
    _consistency(figures, al, union, "outage_")
    scored = [r for r in rows if r["epochs"]]
    if scored:
        T = np.array([r["duration"] for r in scored])
        m = np.array([r["max_horizontal"] for r in scored])
        figures["outage_growth_linear"] = float(np.sum(T * m) / np.sum(T ** 2))
        figures["outage_growth_quadratic"] = float(np.sum(T ** 2 * m) / np.sum(T ** 4))


# ----------------------------------------------------------------------------- public API

def parse_window(text, option: str = "--window") -> tuple[float, float]:
    """'START:END' or (start, end) (absolute times, s) -> (start, end); InputError naming
    option."""
    spans = parse_outages(text, option)
    if len(spans) != 1:
        raise InputError(f"{option} {text!r}: expected one START:END span")
    return spans[0]


def check_skip(skip) -> float:
    """`skip` (s) as a float; InputError unless it is a finite number >= 0."""
    if not (math.isfinite(skip) and skip >= 0.0):
        raise InputError(f"--skip {skip!r}: expected seconds >= 0")
    return float(skip)


def select_epochs(solution: dict, skip: float = 0.0, window=None) -> tuple[dict, int]:
    """The solution without its first `skip` s (from its first epoch) and without the epochs
    outside `window` (start, end) (absolute s, inclusive); and how many were left out.
    InputError when none is left."""
    skip = check_skip(skip)
    time = np.asarray(solution["time"], dtype=float)
    keep = time >= time[0] + skip
    if window is not None:
        keep &= (time >= window[0]) & (time <= window[1])
    if not keep.any():
        span = "" if window is None else f" and window [{window[0]!r}, {window[1]!r}]"
        raise InputError(f"no solution epoch left by skip {skip!r} s{span} (solution: "
                         f"[{float(time[0])!r}, {float(time[-1])!r}])")
    if keep.all():
        return solution, 0
    return {k: np.asarray(v)[keep] for k, v in solution.items()}, int(keep.size - keep.sum())


def evaluate(solution: dict, truth: dict, outages=None, max_truth_gap: float | None = None,
             skip: float = 0.0, window=None, max_distance: float | None = None) -> dict:
    """Figures of the solution against the truth (keys and units: module docstring).

    solution, truth: {CSV column: array} in file units. outages: [(start, end)] absolute times
    (s) or None. skip (s), window (start, end) absolute s or None: the epochs scored
    (select_epochs). max_distance (m) or None: InputError when the median horizontal distance
    between the two tracks exceeds it (a truth of another trajectory). Pure: reads nothing,
    writes nothing.

    Parameters
    ----------
    solution : dict
        {column: array} of a solution file (read_solution): time, lat, lon, height, vel_*,
        roll/pitch/yaw and, when present, the sigma and bias columns.
    truth : dict
        {column: array} of a reference trajectory (read_truth), the same units.
    outages : sequence of (float, float) or None, optional
        GNSS outages (start, end), absolute times (s): the drift figures inside each.
    max_truth_gap : float or None, optional
        Solution epochs inside truth gaps longer than this (s) are dropped; None: 3x the
        truth's median interval.
    skip : float, optional
        Seconds after the solution's first epoch left out of every figure.
    window : (float, float) or None, optional
        Only the epochs from start to end (absolute s) are scored.
    max_distance : float or None, optional
        InputError when the tracks lie a median of more than this (m) apart.

    Returns
    -------
    dict
        The figures: error statistics (m, m/s, deg, deg/h, mg), consistency (within_*sigma_*,
        nees_*), outage drift, epoch counts and an "info" entry (module docstring).
    """
    epochs = int(np.asarray(solution["time"]).size)
    solution, left_out = select_epochs(solution, skip, window)
    al = align(solution, truth, max_truth_gap)
    if max_distance is not None:
        median = float(np.median(al.mag["horizontal"]))
        if median > max_distance:
            raise InputError(f"the truth's track lies a median {median / 1000.0:.3g} km from "
                             f"the solution's (over {al.time.size} epochs; more than "
                             f"{max_distance / 1000.0:g} km): the truth of another trajectory? "
                             "(--force evaluates anyway)")
    figures: dict = {
        "epochs_solution": epochs,
        "epochs_scored": int(al.time.size),
        "epochs_left_out": left_out,
        "epochs_outside_truth": al.epochs_outside_truth,
        "epochs_in_truth_gaps": al.epochs_in_truth_gaps,
        "scored_span_s": float(al.time[-1] - al.time[0]),
    }
    everything = np.ones(al.time.size, dtype=bool)
    _error_figures(figures, al, everything, "", list(COMPONENTS) + list(_MAGNITUDES))
    _consistency(figures, al)
    if outages is not None:
        _outage_figures(figures, al, outages)
    figures["info"] = {
        "error": "solution - truth",
        "position": "north, east, down of the solution in the local NED frame at the "
                    "interpolated truth point (WGS-84)",
        "attitude": "ZYX Euler-angle differences wrapped to (-180, 180]; att_angle = angle "
                    "of C_sol C_truth^T",
        "nees": "diagonal sigma from the solution file (no cross-covariances)",
        "units": "m, m/s, deg, gyro bias deg/h, accel bias mg, s",
    }
    return figures


def read_solution(path):
    table = datafiles.read_table(path, REQUIRED, what="solution")
    datafiles.check_time(path, table["time"])
    return table


def read_truth(path):
    table = datafiles.read_table(path, REQUIRED, what="truth")
    datafiles.check_time(path, table["time"])
    if table["time"].size < 2:
        raise InputError(f"{path}: at least two rows are needed to interpolate the truth")
    return table


def read_gnss_outages(path, gap_factor: float = GAP_FACTOR, end_time: float | None = None):
    """The outages of a GNSS file (outages.outages_from_gnss): its gaps, and with `end_time`
    (s, the solution's last epoch) its unaided tail."""
    table = datafiles.read_table(path, ("time",), what="GNSS")
    datafiles.check_time(path, table["time"])
    return outages_from_gnss(table["time"], gap_factor, end_time)


def check_order(solution: dict, solution_csv, truth: dict, truth_csv) -> None:
    """InputError when SOLUTION_CSV has none of the SIGMA_COLUMNS and TRUTH_CSV has them all:
    the arguments swapped (a truth file seldom carries a filter's sigmas)."""
    if not any(c in solution for c in SIGMA_COLUMNS) and all(c in truth for c in SIGMA_COLUMNS):
        raise InputError(f"{solution_csv}: no {','.join(SIGMA_COLUMNS)} columns, while the truth "
                         f"{truth_csv} has them: SOLUTION_CSV and TRUTH_CSV swapped? (ins-gnss "
                         "evaluate SOLUTION_CSV TRUTH_CSV; --force evaluates anyway)")


def evaluate_files(solution_csv, truth_csv, outages=None, gnss_csv=None,
                   gap_factor: float = GAP_FACTOR, max_truth_gap: float | None = None,
                   forward_csv=None, skip: float = 0.0, window=None, force=False) -> dict:
    """evaluate() on CSV files; outages: [(start, end)] or a 'START:END,...' string; gnss_csv:
    outages from the gaps of that GNSS file (gap_factor x median interval) and its unaided tail
    before the solution's end. forward_csv: the forward filter's solution of a smoothed run
    (`run --smooth --forward-output`), evaluated the same way into figures["forward"] (see
    compare_forward). skip (s), window ((start, end) or 'START:END'): the epochs scored, in
    both. InputError on bad files, naming the file; without `force` also for swapped arguments
    (check_order) and a truth a median of over MAX_TRUTH_DISTANCE m from the solution."""
    if isinstance(window, str):
        window = parse_window(window)
    solution = read_solution(solution_csv)
    truth = read_truth(truth_csv)
    if not force:
        check_order(solution, solution_csv, truth, truth_csv)
    forward = read_solution(forward_csv) if forward_csv is not None else None
    if outages is not None:
        outages = parse_outages(outages)
    if gnss_csv is not None:
        outages = sorted((outages or []) + read_gnss_outages(gnss_csv, gap_factor,
                                                             float(solution["time"][-1])))
    selection = dict(max_truth_gap=max_truth_gap, skip=skip, window=window,
                     max_distance=None if force else MAX_TRUTH_DISTANCE)
    figures = _evaluated(solution, solution_csv, truth, truth_csv, outages, selection)
    figures["info"].update(solution=str(solution_csv), truth=str(truth_csv))
    if gnss_csv is not None:
        figures["info"]["gnss"] = str(gnss_csv)
    if forward is not None:
        figures["forward"] = _evaluated(forward, forward_csv, truth, truth_csv, outages,
                                        selection)
        del figures["forward"]["info"]
        figures["info"]["forward"] = str(forward_csv)
    return figures


def _evaluated(solution, solution_csv, truth, truth_csv, outages, selection):
    try:
        return evaluate(solution, truth, outages, **selection)
    except InputError as exc:
        raise InputError(f"{solution_csv} against {truth_csv}: {exc}") from None


# ins_gnss.evaluate(...) is evaluate(...) (callable_module.py)
from .callable_module import make_callable  # noqa: E402

make_callable(__name__)
