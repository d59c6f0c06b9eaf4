"""The figures of `ins-gnss evaluate`: their keys and units (COMPONENTS, the magnitudes, the
groups; figure_names, unit_of), the thresholds on them (--max/--min: parse_thresholds,
check_thresholds), the forward-against-smoothed comparison, and the text and JSON reports
(format_table, to_json). evaluate.py computes the figures and re-exports these names; what each
figure means is in its docstring.
"""
from __future__ import annotations

import difflib
import json
import math

from .errors import InputError
from .units import DEG_PER_HOUR, MILLI_G       # rad/s per deg/h, m/s^2 per mg

SIGMA_LEVELS = (1, 2, 3)
GAUSSIAN_WITHIN = {1: 0.6827, 2: 0.9545, 3: 0.9973}   # P(|x| <= k sigma), x ~ N(0, sigma^2)

# Component states: name -> (solution column, truth column, 1-sigma column, unit, file -> unit).
# Position is special (geodetic -> NED); its columns are given for the sigma only.
COMPONENTS = {
    "pos_n": (None, None, "pos_std_n", "m", 1.0),
    "pos_e": (None, None, "pos_std_e", "m", 1.0),
    "pos_d": (None, None, "pos_std_d", "m", 1.0),
    "vel_n": ("vel_n", "vel_n", "vel_std_n", "m/s", 1.0),
    "vel_e": ("vel_e", "vel_e", "vel_std_e", "m/s", 1.0),
    "vel_d": ("vel_d", "vel_d", "vel_std_d", "m/s", 1.0),
    "roll": ("roll", "roll", "roll_std", "deg", 1.0),        # degrees in the files already
    "pitch": ("pitch", "pitch", "pitch_std", "deg", 1.0),
    "yaw": ("yaw", "yaw", "yaw_std", "deg", 1.0),
    **{f"gyro_bias_{a}": (f"gyro_bias_{a}", f"gyro_bias_{a}", f"gyro_bias_std_{a}", "deg/h",
                          1.0 / DEG_PER_HOUR) for a in "xyz"},
    **{f"accel_bias_{a}": (f"accel_bias_{a}", f"accel_bias_{a}", f"accel_bias_std_{a}", "mg",
                           1.0 / MILLI_G) for a in "xyz"},
}
_ANGLES = ("roll", "pitch", "yaw")
_GROUPS = {
    "pos": ("pos_n", "pos_e", "pos_d"),
    "vel": ("vel_n", "vel_e", "vel_d"),
    "att": ("roll", "pitch", "yaw"),
    "gyro_bias": ("gyro_bias_x", "gyro_bias_y", "gyro_bias_z"),
    "accel_bias": ("accel_bias_x", "accel_bias_y", "accel_bias_z"),
}
# Magnitudes: name -> (components, unit). att_angle is computed from the DCMs, not from these.
_MAGNITUDES = {
    "horizontal": (("pos_n", "pos_e"), "m"),
    "pos_3d": (("pos_n", "pos_e", "pos_d"), "m"),
    "vel_horizontal": (("vel_n", "vel_e"), "m/s"),
    "vel_3d": (("vel_n", "vel_e", "vel_d"), "m/s"),
    "att_angle": (("roll", "pitch", "yaw"), "deg"),
    "tilt": (("roll", "pitch"), "deg"),
}
_OUTAGE_QUANTITIES = ("pos_n", "pos_e", "pos_d", "horizontal", "pos_3d", "vel_n", "vel_e",
                      "vel_d", "vel_horizontal", "vel_3d", "roll", "pitch", "yaw", "tilt",
                      "att_angle")
_COUNT_KEYS = ("epochs_solution", "epochs_scored", "epochs_left_out", "epochs_outside_truth",
               "epochs_in_truth_gaps", "scored_span_s")
_OUTAGE_KEYS = ("outage_count", "outage_total_s", "outage_epochs", "outage_growth_linear",
                "outage_growth_quadratic")


def _stat_keys(name):
    signed = name in COMPONENTS
    return tuple(f"{name}_{s}" for s in (("mean",) if signed else ()) + ("rms", "p95", "max"))


def figure_names() -> tuple[str, ...]:
    """Every numeric figure key evaluate() can produce (the valid threshold names)."""
    names = list(_COUNT_KEYS)
    for q in list(COMPONENTS) + list(_MAGNITUDES):
        names += _stat_keys(q)
    for state in COMPONENTS:
        names += [f"within_{k}sigma_{state}" for k in SIGMA_LEVELS]
    for g in _GROUPS:
        names += [f"nees_{g}_mean", f"nees_{g}_expected"]
    names += _OUTAGE_KEYS
    for q in _OUTAGE_QUANTITIES:
        names += ["outage_" + k for k in _stat_keys(q)]
    for state in COMPONENTS:
        names += [f"outage_within_{k}sigma_{state}" for k in SIGMA_LEVELS]
    return tuple(names)


def unit_of(name: str) -> str:
    """The unit of a figure key ('' for counts and fractions)."""
    base = name.removeprefix("outage_")
    for q, spec in list(COMPONENTS.items()) + list(_MAGNITUDES.items()):
        if base in _stat_keys(q):
            return spec[3] if q in COMPONENTS else spec[1]
    return {"scored_span_s": "s", "outage_total_s": "s", "outage_growth_linear": "m/s",
            "outage_growth_quadratic": "m/s^2"}.get(name, "")


# the figures compared between the forward and the smoothed solution, in this order
COMPARED = ("horizontal_rms", "horizontal_max", "pos_3d_rms", "pos_d_rms", "vel_3d_rms",
            "roll_rms", "pitch_rms", "tilt_rms", "yaw_rms", "att_angle_rms", "gyro_bias_z_rms",
            "accel_bias_z_rms", "within_3sigma_pos_n", "within_3sigma_pos_e",
            "within_3sigma_pos_d", "within_3sigma_yaw", "outage_horizontal_max",
            "outage_horizontal_rms", "outage_within_3sigma_pos_n", "outage_within_3sigma_pos_e")


def compare_forward(figures: dict) -> list[tuple[str, float, float]]:
    """[(figure, forward value, this solution's value)] for COMPARED figures both have."""
    forward = figures.get("forward", {})
    return [(k, forward[k], figures[k]) for k in COMPARED if k in forward and k in figures]


# ----------------------------------------------------------------------------- thresholds

def parse_thresholds(items, option: str = "--max") -> dict[str, float]:
    """['horizontal_rms=1.5', ...] (or a {name: value} mapping) -> {name: value}.

    InputError for a malformed item, a non-numeric value or an unknown name (listing the
    valid names, closest first)."""
    if isinstance(items, dict):
        pairs = list(items.items())
    else:
        pairs = []
        for item in items or ():
            name, sep, value = str(item).partition("=")
            if not sep:
                raise InputError(f"{option} {item!r}: expected NAME=VALUE, e.g. "
                                 f"{option} horizontal_rms=1.5")
            pairs.append((name.strip(), value.strip()))
    valid = figure_names()
    out = {}
    for name, value in pairs:
        if name not in valid:
            close = difflib.get_close_matches(name, valid, n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise InputError(f"{option} {name}: unknown figure{hint}; valid names: "
                             f"{', '.join(valid)}")
        try:
            x = float(value)
        except (TypeError, ValueError):
            raise InputError(f"{option} {name}={value!r}: the value is not a number") from None
        if not math.isfinite(x):
            raise InputError(f"{option} {name}={value!r}: the value is not finite")
        out[name] = x
    return out


def check_thresholds(figures: dict, maxima=None, minima=None) -> list[str]:
    """Violations of `figure <= max` and `figure >= min`, one message each ([] when all hold).

    A threshold on a figure these inputs cannot give (e.g. yaw_rms against a reference without
    attitude) is an InputError: the gate cannot be decided.
    """
    violations = []
    for limits, option, worse in ((maxima or {}, "--max", lambda v, x: v > x),
                                  (minima or {}, "--min", lambda v, x: v < x)):
        for name, limit in limits.items():
            if name not in figures:
                raise InputError(f"{option} {name}: not computed for these inputs (missing "
                                 "columns in the solution or truth, or no GNSS outage)")
            value = figures[name]
            if worse(value, limit):
                sign = ">" if option == "--max" else "<"
                unit = unit_of(name)
                violations.append(f"{name} = {value:.6g}{' ' + unit if unit else ''} "
                                  f"{sign} {limit:g} ({option})")
    return violations


# ----------------------------------------------------------------------------- text output

_LABELS = {
    "pos_n": "north", "pos_e": "east", "pos_d": "down", "horizontal": "horizontal",
    "pos_3d": "3D", "vel_n": "vel north", "vel_e": "vel east", "vel_d": "vel down",
    "vel_horizontal": "vel horizontal", "vel_3d": "vel 3D", "roll": "roll", "pitch": "pitch",
    "yaw": "yaw", "tilt": "tilt", "att_angle": "attitude angle",
    **{f"gyro_bias_{a}": f"gyro bias {a}" for a in "xyz"},
    **{f"accel_bias_{a}": f"accel bias {a}" for a in "xyz"},
}
_TABLE_ORDER = ("pos_n", "pos_e", "pos_d", "horizontal", "pos_3d", "vel_n", "vel_e", "vel_d",
                "vel_horizontal", "vel_3d", "roll", "pitch", "yaw", "tilt", "att_angle",
                *(f"gyro_bias_{a}" for a in "xyz"), *(f"accel_bias_{a}" for a in "xyz"))


def _error_rows(figures, prefix, quantities):
    lines = []
    for q in quantities:
        if f"{prefix}{q}_rms" not in figures:
            continue
        mean = figures.get(f"{prefix}{q}_mean")
        cells = [f"{mean:10.3f}" if mean is not None else f"{'':>10}"]
        cells += [f"{figures[f'{prefix}{q}_{s}']:10.3f}" for s in ("rms", "p95", "max")]
        unit = COMPONENTS[q][3] if q in COMPONENTS else _MAGNITUDES[q][1]
        lines.append(f"  {_LABELS[q]:<16}{unit:<7}" + "".join(cells))
    return lines


def format_table(figures: dict) -> str:
    """A human-readable report of evaluate()'s figures."""
    info = figures.get("info", {})
    lines = []
    if "solution" in info:
        lines.append(f"{info['solution']} against {info['truth']}")
    dropped = figures["epochs_solution"] - figures["epochs_scored"]
    lines.append(f"scored {figures['epochs_scored']} of {figures['epochs_solution']} solution "
                 f"epochs over {figures['scored_span_s']:.1f} s ({dropped} dropped: "
                 f"{figures['epochs_left_out']} left out by --skip/--window, "
                 f"{figures['epochs_outside_truth']} outside the truth span, "
                 f"{figures['epochs_in_truth_gaps']} in truth gaps)")
    lines.append("error = solution - truth; position in local NED at the truth point; angles "
                 "wrapped to (-180, 180]")
    header = f"  {'error':<16}{'unit':<7}" + "".join(f"{h:>10}" for h in
                                                     ("mean", "rms", "p95", "max"))
    lines += ["", header] + _error_rows(figures, "", _TABLE_ORDER)

    states = [s for s in COMPONENTS if f"within_1sigma_{s}" in figures]
    if states:
        lines += ["", "consistency (diagonal 1-sigma of the solution file; no cross-covariances)",
                  f"  {'state':<16}" + "".join(f"{f'<= {k} sigma':>12}" for k in SIGMA_LEVELS),
                  f"  {'(Gaussian)':<16}" + "".join(f"{GAUSSIAN_WITHIN[k]:>12.1%}"
                                                    for k in SIGMA_LEVELS)]
        for s in states:
            lines.append(f"  {_LABELS[s]:<16}" + "".join(
                f"{figures[f'within_{k}sigma_{s}']:>12.1%}" for k in SIGMA_LEVELS))
        groups = [g for g in _GROUPS if f"nees_{g}_mean" in figures]
        if groups:
            lines += ["", f"  {'NEES':<16}{'mean':>12}{'expected':>12}"]
            for g in groups:
                lines.append(f"  {g.replace('_', ' '):<16}{figures[f'nees_{g}_mean']:>12.3g}"
                             f"{figures[f'nees_{g}_expected']:>12d}")

    if "outages" in figures:
        rows = figures["outages"]
        lines += ["", f"GNSS outages: {len(rows)}, {figures['outage_total_s']:.1f} s in total, "
                      f"{figures['outage_epochs']} epochs scored inside them"]
        if rows:
            lines.append(f"  {'#':>3}{'start':>14}{'end':>14}{'duration s':>12}{'epochs':>8}"
                         f"{'max horiz m':>13}{'end horiz m':>13}")
            for i, r in enumerate(rows, 1):
                tail = (f"{r['max_horizontal']:>13.3f}{r['end_horizontal']:>13.3f}"
                        if r["epochs"] else f"{'-':>13}{'-':>13}")
                lines.append(f"  {i:>3}{r['start']:>14.3f}{r['end']:>14.3f}"
                             f"{r['duration']:>12.2f}{r['epochs']:>8d}" + tail)
        if "outage_growth_linear" in figures:
            lines.append(f"  growth of the max horizontal error with outage length T: "
                         f"{figures['outage_growth_linear']:.4g} m/s x T, or "
                         f"{figures['outage_growth_quadratic']:.4g} m/s^2 x T^2")
        if figures.get("outage_epochs"):
            lines += ["", "  inside outages:", header] + _error_rows(
                figures, "outage_", _OUTAGE_QUANTITIES)
            inside = [s for s in ("pos_n", "pos_e", "pos_d", "yaw")
                      if f"outage_within_3sigma_{s}" in figures]
            if inside:
                lines.append("  inside 3 sigma in outages: " + ", ".join(
                    f"{_LABELS[s]} {figures[f'outage_within_3sigma_{s}']:.1%}" for s in inside))
    compared = compare_forward(figures)
    if compared:
        lines += ["", f"forward filter ({info.get('forward', '--forward')}) against this "
                      "solution (smoothed)",
                  f"  {'figure':<30}{'forward':>12}{'smoothed':>12}{'change':>10}"]
        for name, fwd, value in compared:
            unit = unit_of(name)
            change = f"{(value - fwd) / fwd:+10.0%}" if fwd and "within" not in name else ""
            lines.append(f"  {name + (' (' + unit + ')' if unit else ''):<30}{fwd:>12.4g}"
                         f"{value:>12.4g}{change:>10}")
    return "\n".join(lines) + "\n"


def to_json(figures: dict) -> str:
    return json.dumps(figures, indent=2, allow_nan=False) + "\n"
