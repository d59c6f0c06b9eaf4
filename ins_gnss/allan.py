"""Noise figures from a stationary IMU log (`ins-gnss allan`): the Allan deviation per axis and
a fit of the filter's own IMU model, printed as a TOML [imu] table to paste into a config.

The Allan variance of a rate (angular rate or specific force) at averaging time tau is
AVAR(tau) = <(mean_{k+1} - mean_k)^2> / 2 over consecutive tau-long averages; it is computed,
overlapping, by allantools (`oadev`, an optional extra: pip install ".[allan]") from the
integrated signal (the angle, resp. velocity, sampled on a uniform grid by linear interpolation
of the cumulative increments, so a log with jittering time tags is handled exactly: the
interpolated integral is the integral of a piecewise-constant rate).

The fitted model is the one the filter assumes (config.py, error_model.py): white noise of PSD
N^2 (N the ARW in rad/sqrt(s), resp. VRW in m/s/sqrt(s)) plus a first-order Gauss-Markov bias
of 1-sigma s and correlation time T, whose Allan variances add (IEEE Std 952-1997, Annex C;
El-Sheimy, Hou, Niu, IEEE Trans. Instrum. Meas. 57(1), 2008, Eq. 13):

    AVAR(tau) = N^2 / tau
              + (q T)^2 / tau * [1 - T / (2 tau) (3 - 4 exp(-tau / T) + exp(-2 tau / T))],
    q^2 = 2 s^2 / T (the driving PSD)

fitted per axis by least squares on log AVAR over the averaging times with at least
MIN_CLUSTERS independent averages (weights: their number). `bias_instability` in the config is
this Gauss-Markov s, not the flicker floor of the Allan plot (for a Gauss-Markov bias the Allan
deviation peaks at 0.62 s near tau = 1.89 T). One bias_corr_time serves both sensors in the
config: the geometric mean of the six axes' T, with s refitted per axis for that T. The [imu]
values pool the three axes of each sensor (the RMS of the axes' figures: the config has one
figure per sensor); the per-axis figures are printed as comments.

A constant (turn-on) bias, gravity and the Earth rate do not change the Allan variance, so the
turn-on keys (gyro_bias_std, accel_bias_std) cannot be measured here and are not printed. When
the log is too short to see the bias (the deviation still falls as tau^-1/2 at the longest
averaging time), the bias figures are upper bounds and the output says so.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import datafiles
from .config import parse_config, tomllib
from .errors import InputError
from .units import DEG_PER_HOUR, DEG_PER_ROOT_HOUR, M_PER_S_PER_ROOT_HOUR, MILLI_G

MIN_CLUSTERS = 9              # independent averages an averaging time needs to be fitted
TAUS_PER_DECADE = 10
SENSORS = (("gyro", "dtheta_b", DEG_PER_ROOT_HOUR, DEG_PER_HOUR, "deg/sqrt(h)", "deg/h"),
           ("accel", "dv_b", M_PER_S_PER_ROOT_HOUR, MILLI_G, "m/s/sqrt(h)", "mg"))


def _allantools():
    try:
        import allantools
    except ImportError:           # pragma: no cover - depends on the environment
        raise InputError("ins-gnss allan needs allantools (an optional extra): "
                         'pip install "ins_gnss[allan]"') from None
    return allantools


@dataclass(frozen=True)
class AllanCurve:
    """Overlapping Allan deviation of one axis: taus (s), adev (rate units: rad/s or m/s^2),
    clusters (number of independent tau-long averages behind each value)."""
    taus: np.ndarray
    adev: np.ndarray
    clusters: np.ndarray


def uniform_integral(time, increments, segments=None):
    """The cumulative increments (n+1,) per axis resampled on a uniform grid of the median
    sample interval: [(grid rate Hz, integral (m, 3))] per segment (start, end) (s) of `time`
    (None: the whole log)."""
    cumulative = np.vstack([np.zeros((1, 3)), np.cumsum(increments, axis=0)])
    dt = np.diff(time)
    t_edges = np.concatenate([[time[0] - np.median(dt)], time])
    step = float(np.median(dt))
    out = []
    for start, end in segments or [(t_edges[0], t_edges[-1])]:
        lo, hi = max(start, t_edges[0]), min(end, t_edges[-1])
        count = int(math.floor((hi - lo) / step + 1e-9)) + 1
        if count < 2 * MIN_CLUSTERS + 1:
            raise InputError(f"allan: segment {start!r}:{end!r} s holds {max(count, 0)} samples "
                             f"of the log, too few")
        grid = lo + step * np.arange(count)
        out.append((1.0 / step, np.column_stack([np.interp(grid, t_edges, cumulative[:, k])
                                                 for k in range(3)])))
    return out


def allan_curves(time, increments, segments=None):
    """AllanCurve per axis (3,) of increments (n, 3) over (time[k-1], time[k]]; several
    stationary segments are combined, each averaging time weighted by its number of overlapping
    terms (allantools' n)."""
    at = _allantools()
    parts = uniform_integral(time, increments, segments)
    rate = parts[0][0]
    longest = max(len(x) for _, x in parts) / rate
    taus = np.unique(np.round(rate * np.logspace(math.log10(1.0 / rate),
                                                 math.log10(longest / MIN_CLUSTERS),
                                                 int(TAUS_PER_DECADE * math.log10(
                                                     longest * rate / MIN_CLUSTERS)) + 1))) / rate
    curves = []
    for k in range(3):
        avar = np.zeros(taus.size)
        terms = np.zeros(taus.size)
        clusters = np.zeros(taus.size)
        for _, x in parts:
            t_out, dev, _, n = at.oadev(x[:, k], rate=rate, data_type="phase", taus=taus)
            idx = np.searchsorted(taus, t_out - 0.5 / rate)
            avar[idx] += dev ** 2 * n
            terms[idx] += n
            clusters[idx] += np.floor(len(x) / (t_out * rate))
        ok = terms > 0
        curves.append(AllanCurve(taus[ok], np.sqrt(avar[ok] / terms[ok]), clusters[ok]))
    return curves


def model_avar(taus, white, sigma, corr_time):
    """AVAR(tau) of white noise (PSD white^2) plus a first-order Gauss-Markov process of 1-sigma
    sigma and correlation time corr_time (module docstring)."""
    taus = np.asarray(taus, float)
    r = taus / corr_time
    safe = np.maximum(r, 1e-2)
    bracket = np.where(r < 1e-2, r ** 2 / 3.0 - r ** 3 / 4.0 + 7.0 * r ** 4 / 60.0,   # series:
                       1.0 + (4.0 * np.expm1(-safe) - np.expm1(-2.0 * safe)) / (2.0 * safe))
    return white ** 2 / taus + (2.0 * sigma ** 2 * corr_time) / taus * bracket


@dataclass(frozen=True)
class AxisFit:
    """The fitted model of one axis (SI: white rad/sqrt(s) or m/s/sqrt(s), sigma rad/s or m/s^2,
    corr_time s); bias_seen is False when the data do not show the bias (an upper bound)."""
    white: float
    sigma: float
    corr_time: float
    bias_seen: bool


def fit_axis(curve: AllanCurve, corr_time=None) -> AxisFit:
    """Least squares of log AVAR against model_avar (weights: clusters), corr_time fitted too
    unless given."""
    from scipy.optimize import least_squares

    ok = curve.clusters >= MIN_CLUSTERS
    taus, avar, w = curve.taus[ok], curve.adev[ok] ** 2, np.sqrt(curve.clusters[ok])
    white0 = float(np.sqrt(avar[0] * taus[0]))
    sigma0 = float(max(np.sqrt(avar.min()), 1e-3 * white0))
    t0 = float(taus[np.argmin(avar)]) / 1.89 if corr_time is None else corr_time
    span = (float(taus[0]) / 10.0, float(taus[-1]) * 100.0)

    def residual(p):
        T = corr_time if corr_time is not None else math.exp(p[2])
        return w * (np.log(model_avar(taus, math.exp(p[0]), math.exp(p[1]), T)) - np.log(avar))

    p0 = [math.log(white0), math.log(sigma0)] + ([] if corr_time is not None
                                                 else [math.log(min(max(t0, span[0]), span[1]))])
    lower = [-np.inf, -np.inf] + ([] if corr_time is not None else [math.log(span[0])])
    upper = [np.inf, np.inf] + ([] if corr_time is not None else [math.log(span[1])])
    p = least_squares(residual, p0, bounds=(lower, upper)).x
    T = corr_time if corr_time is not None else math.exp(p[2])
    white, sigma = math.exp(p[0]), math.exp(p[1])
    # the bias is seen when it lifts the deviation at the longest averaging time above white
    seen = bool(model_avar(taus[-1:], 0.0, sigma, T)[0] > 0.25 * white ** 2 / taus[-1])
    return AxisFit(white, sigma, T, seen)


@dataclass(frozen=True)
class AllanResult:
    """Per sensor (gyro, accel): the three AllanCurves and AxisFits (at the common T), and the
    [imu] figures in datasheet units."""
    curves: dict
    fits: dict
    table: dict
    rate: float
    duration: float
    bias_seen: bool


def _pooled(values):
    """sqrt(mean(values^2)): one figure for the three axes (their mean variance)."""
    return float(np.sqrt(np.mean(np.square(values))))


def analyse(imu: datafiles.ImuData, segments=None) -> AllanResult:
    """Allan deviation and model fit of every axis of a stationary log (module docstring)."""
    curves = {name: allan_curves(imu.time, getattr(imu, attr), segments)
              for name, attr, *_ in SENSORS}
    free = [fit_axis(c) for name in curves for c in curves[name]]
    corr_time = float(np.exp(np.mean(np.log([f.corr_time for f in free]))))
    fits = {name: [fit_axis(c, corr_time) for c in curves[name]] for name in curves}
    table = {}
    for name, _, white_unit, bias_unit, *_ in SENSORS:
        key = "gyro_arw" if name == "gyro" else "accel_vrw"
        table[key] = _pooled([f.white for f in fits[name]]) / white_unit
    for name, _, white_unit, bias_unit, *_ in SENSORS:
        table[f"{name}_bias_instability"] = _pooled([f.sigma for f in fits[name]]) / bias_unit
    table["bias_corr_time"] = corr_time
    dt = float(np.median(np.diff(imu.time)))
    duration = (sum(min(e, imu.time[-1]) - max(s, imu.time[0]) for s, e in segments)
                if segments else float(imu.time[-1] - imu.time[0] + dt))
    return AllanResult(curves, fits, table, 1.0 / dt, duration,
                       all(f.bias_seen for fs in fits.values() for f in fs))


def format_toml(result: AllanResult, source: str) -> str:
    """The [imu] table with per-axis figures as comments; it parses with config.parse_config."""
    lines = [f"# ins-gnss allan {source}: {result.duration:.1f} s stationary at "
             f"{result.rate:.1f} Hz; first-order Gauss-Markov bias + white noise fitted to the "
             f"Allan variance per axis; [imu] pools the axes (RMS)"]
    for name, _, white_unit, bias_unit, wu, bu in SENSORS:
        for axis, f in zip("xyz", result.fits[name]):
            lines.append(f"#   {name} {axis}: white {f.white / white_unit:.4g} {wu}, bias "
                         f"{f.sigma / bias_unit:.4g} {bu} (tau {f.corr_time:.4g} s)"
                         + ("" if f.bias_seen else ", bias not resolved: an upper bound"))
    if not result.bias_seen:
        lines.append("# The log is too short to resolve the bias on every axis: the bias figures "
                     "are upper bounds; keep the datasheet's if they are smaller.")
    lines.append("[imu]")
    t = result.table
    lines += [f"gyro_arw = {t['gyro_arw']:.4g}                # deg/sqrt(h)",
              f"accel_vrw = {t['accel_vrw']:.4g}               # m/s/sqrt(h)",
              f"gyro_bias_instability = {t['gyro_bias_instability']:.4g}   # deg/h, Gauss-Markov 1-sigma",
              f"accel_bias_instability = {t['accel_bias_instability']:.4g}  # mg, Gauss-Markov 1-sigma",
              f"bias_corr_time = {t['bias_corr_time']:.4g}          # s"]
    text = "\n".join(lines) + "\n"
    parse_config(tomllib.loads(text), "ins-gnss allan output")     # valid by construction
    return text


def plot_allan(result: AllanResult, path: Path) -> Path:
    """allan.png: the Allan deviation per axis (log-log) with the fitted model and its white
    (slope -1/2) and Gauss-Markov parts, gyro in deg/h, accelerometer in mg."""
    from .plot import _figure, _save

    fig, axes = _figure(1, 2, size=(12.0, 5.0), sharex=False,
                        margins=dict(left=0.07, right=0.98, bottom=0.11, top=0.9, wspace=0.22))
    for ax, (name, _, white_unit, bias_unit, wu, bu) in zip(axes[0], SENSORS):
        for axis, curve, fit, color in zip("xyz", result.curves[name], result.fits[name],
                                           ("C0", "C1", "C2")):
            ax.loglog(curve.taus, curve.adev / bias_unit, ".", color=color, ms=3,
                      label=f"{axis}: white {fit.white / white_unit:.3g} {wu}, "
                            f"GM {fit.sigma / bias_unit:.3g} {bu}")
            ax.loglog(curve.taus, np.sqrt(model_avar(curve.taus, fit.white, fit.sigma,
                                                     fit.corr_time)) / bias_unit, "-", color=color)
            ax.loglog(curve.taus, fit.white / np.sqrt(curve.taus) / bias_unit, ":", color=color,
                      lw=0.8)
            ax.loglog(curve.taus, np.sqrt(model_avar(curve.taus, 0.0, fit.sigma,
                                                     fit.corr_time)) / bias_unit, "--",
                      color=color, lw=0.8)
        ax.set_xlabel("averaging time tau (s)")
        ax.set_ylabel(f"Allan deviation ({bu})")
        ax.set_title(f"{name}: dots data, line fit, dotted white (slope -1/2), dashed "
                     f"Gauss-Markov (tau {result.table['bias_corr_time']:.3g} s)", fontsize=8)
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=7)
    return _save(fig, Path(path) / "allan.png")


def parse_segments(items):
    """--segment START:END (s, the log's time base), repeatable -> [(start, end)] or None."""
    if not items:
        return None
    out = []
    for text in items:
        parts = text.split(":")
        try:
            start, end = (float(v) for v in parts)
        except ValueError:
            raise InputError(f"--segment: expected START:END in seconds, got {text!r}") from None
        if not (math.isfinite(start) and math.isfinite(end) and end > start):
            raise InputError(f"--segment: expected START < END, got {text!r}")
        out.append((start, end))
    return out
