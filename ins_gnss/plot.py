"""PNG figures of a navigation solution (`ins-gnss plot`); matplotlib is an optional extra.

Files written into OUTDIR (each only when its inputs exist):

* `track.png` -- east/north (m) from the first solution point (local NED there, WGS-84): the
  solution, the truth (if given), the GNSS fixes as dots (if given), the solution inside GNSS
  outages highlighted.
* `position_error.png`, `velocity_error.png`, `attitude_error.png` -- three stacked panels
  (north/east/down in m, m/s; roll/pitch/yaw in deg) against time (s): the error solution - truth (evaluate.align: truth interpolated to the solution
  epochs, angles wrapped to (-180, 180]) with the filter's +-3 sigma envelope shaded. Without a
  truth, the +-3 sigma envelope alone. GNSS outages shaded grey. With `--forward FORWARD_CSV`
  (a smoothed run's forward solution) the forward error and its +-3 sigma (dashed) are drawn
  too, and track.png shows both tracks.
* `biases.png` -- gyro bias estimates (deg/h) and accelerometer bias estimates (mg) with +-3 sigma
  bands when the solution has `gyro_bias_std_*` / `accel_bias_std_*`, and the true biases when
  the truth has them.
* `innovations.png` -- from a GNSS quality file (`time,accepted,nis,dof,innov_n,innov_e,innov_d`,
  `--quality`, the NAME.gnss.csv that `ins-gnss run` writes) or innovation columns in the
  solution: north/east/down position innovations (m) and, when the file has them
  (`innov_vn,innov_ve,innov_vd`), velocity innovations (m/s), each with its ±√S band when the
  file has `innov_std_*` (the predicted 1σ of the innovation), rejected fixes marked, and the
  normalised
  innovation squared against each fix's own degrees of freedom (3: position, 6: position and
  velocity): its expected value dof and the gate in use, the chi-square(dof) quantile of
  `[gnss] gate_probability` (from `-c CONFIG`; default 0.9999). The filter raises that nominal
  gate by the recent median NIS/dof when it exceeds 1.5 (navigator.py), so a rejected fix lies
  above the line drawn, an accepted one may too.

Every time axis of one plot_files call has one origin, the solution's first epoch t0, named on
the axis ("time − 345600.000 s (s)"), the innovations' too. Every panel carries tick labels on
both axes (shared time axes included; a log axis spanning less than two decades gets 1-2-5 or
evenly spaced ticks, so a sigma that hardly changes still has numbers).

Long logs are decimated before drawing (`decimate`): each curve keeps at most MAX_POINTS
points, the minimum and maximum of each of MAX_POINTS / 2 consecutive buckets, so peaks and
drift extremes stay exactly as they are while memory and render time stay bounded.

Rendering uses matplotlib's Agg canvas directly (no pyplot state, no display needed); every PNG
is written through a temporary file and renamed, so no half-written image is ever left.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pymap3d

from . import evaluate as ev
from . import datafiles
from .consistency import chi_square_quantile
from .decimation import extreme_indices
from .errors import InputError

DPI = 110
DEFAULT_GATE_PROBABILITY = 0.9999        # [gnss] gate_probability's default (config.py)
MAX_POINTS = 4000                        # points per drawn curve (decimate)
_LEGEND_OUTSIDE = dict(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=9,
                       borderaxespad=0.0, frameon=False)
_OUTAGE_STYLE = dict(color="0.85", zorder=0)
_AXIS_NAMES = ("north", "east", "down")


def _figure(nrows, ncols=1, size=(10.0, 8.0), sharex=True, margins=None):
    try:
        from matplotlib.figure import Figure
    except ImportError:                  # pragma: no cover - depends on the environment
        raise InputError("ins-gnss plot needs matplotlib (an optional extra): "
                         'pip install "ins_gnss[plot]"') from None
    fig = Figure(figsize=size, dpi=DPI)
    # fixed margins (figures have fixed sizes): constrained layout would double the render time
    fig.subplots_adjust(**(margins or dict(left=0.09, right=0.98, bottom=0.07, top=0.92,
                                           hspace=0.32, wspace=0.18)))
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
    return fig, axes


def _save(fig, path: Path) -> Path:
    """Render to PNG atomically (datafiles.atomic_output: a temporary file renamed over `path`)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    with datafiles.atomic_output(path, binary=True) as fh:
        fig.savefig(fh, format="png", dpi=DPI)
    return path


def _shade_outages(ax, outages, t0, label=True):
    for i, (start, end) in enumerate(outages):
        ax.axvspan(start - t0, end - t0, label="GNSS outage" if (label and i == 0) else None,
                   **_OUTAGE_STYLE)


def _time_label(t0):
    """The x label of every time axis: one origin for all figures of a plot_files call (the
    solution's first epoch), named on the axis."""
    return f"time − {t0:.3f} s (s)"


def _label_every_panel(axes):
    """Tick labels on both axes of every panel (shared x axes hide them on all but the
    bottom row): each panel can be read alone."""
    for ax in np.ravel(axes):
        ax.tick_params(labelbottom=True, labelleft=True)


def decimate(*curves, points=None):
    """Sorted sample indices that keep every curve's extremes: for each curve (n,) the index
    of its minimum and of its maximum in each of points // 2 equal buckets (NaN ignored), the
    union over the curves, plus the first and last sample. All indices when n <= points
    (default MAX_POINTS)."""
    points = MAX_POINTS if points is None else points
    if len(curves[0]) <= points:
        return np.arange(len(curves[0]))
    return extreme_indices(curves, points // 2)


def _plain_log_ticks(ax, values):
    """Ticks of a log y axis labelled as plain numbers (0.01, 1, 100, 1e+04): decades when
    `values` (the positive data drawn) span two decades or more, else 1-2-5 steps in each
    decade when those give at least three ticks, else about five evenly spaced ticks (a sigma
    that changes by less than a decade still gets numbers); unlabelled minor ticks."""
    from matplotlib import ticker

    v = np.asarray(values, float)
    v = v[np.isfinite(v) & (v > 0)]
    lo, hi = (float(v.min()), float(v.max())) if v.size else (1.0, 10.0)
    span = math.log10(hi / lo) if hi > lo else 0.0
    if span >= 2.0:
        major = ticker.LogLocator(base=10.0, numticks=12)
    else:
        steps = [m * 10.0 ** e for e in range(math.floor(math.log10(lo)) - 1,
                                              math.ceil(math.log10(hi)) + 2) for m in (1, 2, 5)]
        if sum(lo <= x <= hi for x in steps) >= 3:
            major = ticker.LogLocator(base=10.0, subs=(1.0, 2.0, 5.0), numticks=30)
        else:
            major = ticker.MaxNLocator(nbins=5)
            if hi > lo:
                pad = 0.05 * (hi - lo)
                ax.set_ylim(max(lo - pad, lo / 2.0), hi + pad)
            else:
                ax.set_ylim(lo / 1.2, hi * 1.2)
    ax.yaxis.set_major_locator(major)
    ax.yaxis.set_major_formatter(ticker.FuncFormatter(lambda x, _: f"{x:g}"))
    ax.yaxis.set_minor_formatter(ticker.NullFormatter())


# ----------------------------------------------------------------------------- figures

def plot_track(solution, path, truth=None, gnss=None, outages=(), forward=None) -> Path:
    """track.png: east/north (m) from the first solution point (and the forward solution's
    track when `forward` is given: a smoothed run's)."""
    lat0, lon0, h0 = (float(solution[k][0]) for k in ("lat", "lon", "height"))

    def en(table):
        n, e, _ = pymap3d.geodetic2ned(table["lat"], table["lon"], table["height"], lat0, lon0, h0)
        return np.asarray(e, float), np.asarray(n, float)

    fig, axes = _figure(1, size=(8.5, 8.0), sharex=False,
                        margins=dict(left=0.11, right=0.97, bottom=0.08, top=0.94))
    ax = axes[0, 0]
    if truth is not None:
        e, n = en(truth)
        k = decimate(e, n)
        ax.plot(e[k], n[k], color="0.3", lw=2.5, alpha=0.45, label="truth", zorder=1)
    if gnss is not None:
        e, n = en(gnss)
        k = decimate(e, n)
        ax.plot(e[k], n[k], ".", color="C2", ms=2.5, alpha=0.5, label="GNSS fixes", zorder=2)
    if forward is not None:
        e, n = en(forward)
        k = decimate(e, n)
        ax.plot(e[k], n[k], color="C1", lw=1.0, label="forward", zorder=3)
    e, n = en(solution)
    t = solution["time"]
    k = decimate(e, n)
    label = "solution" if forward is None else "smoothed"
    ax.plot(e[k], n[k], color="C0", lw=1.2, label=label, zorder=3)
    for i, (start, end) in enumerate(outages):
        m = np.flatnonzero((t >= start) & (t <= end))
        if m.size:
            sub = m[decimate(e[m], n[m])]
            ax.plot(e[sub], n[sub], color="C3", lw=2.5, zorder=4,
                    label=f"{label} in GNSS outage" if i == 0 else None)
            ax.plot(e[m[-1]], n[m[-1]], "x", color="C3", ms=7, mew=2, zorder=5,
                    label="end of outage" if i == 0 else None)
    ax.plot(e[0], n[0], "o", color="k", ms=6, label="start", zorder=6)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.4)
    ax.legend(loc="best", fontsize=9, framealpha=0.9)
    ax.set_title(f"track, origin {lat0:.6f}°, {lon0:.6f}°, {h0:.1f} m")
    return _save(fig, Path(path))


_ERROR_KINDS = {
    "position": (("pos_n", "pos_e", "pos_d"), "m", "position error (solution − truth)"),
    "velocity": (("vel_n", "vel_e", "vel_d"), "m/s", "velocity error (solution − truth)"),
    "attitude": (("roll", "pitch", "yaw"), "deg", "attitude error (solution − truth)"),
}


def _sigma_of(solution, state):
    std_col = ev.COMPONENTS[state][2]
    return solution.get(std_col)


def plot_errors(kind, solution, path, aligned=None, outages=(), forward=None,
                t0=None) -> Path | None:
    """<kind>_error.png for kind in position, velocity, attitude; None if nothing to show.
    forward: the forward filter's errors (_align_in_chunks) when `solution` is a smoothed run's:
    both errors and both +-3 sigma envelopes are drawn. t0: the time origin (s; default the
    solution's first epoch)."""
    states, unit, title = _ERROR_KINDS[kind]
    t_all = solution["time"]
    t0 = float(t_all[0]) if t0 is None else float(t0)
    have_err = aligned is not None and any(s in aligned.err for s in states)
    have_sigma = any(_sigma_of(solution, s) is not None for s in states)
    if not have_err and not have_sigma:
        return None
    reason = ("no reference given" if aligned is None
              else f"the reference has no {'velocity' if kind == 'velocity' else kind}")
    fig, axes = _figure(3)
    for ax, state, name in zip(axes[:, 0], states, ("roll", "pitch", "yaw") if kind == "attitude"
                               else _AXIS_NAMES):
        _shade_outages(ax, outages, t0, label=ax is axes[0, 0])
        if have_err and state in aligned.err:
            t, e = aligned.err[state]
            sigma = aligned.sigma.get(state)
            rms, peak = aligned.rms[state], aligned.peak[state]
            heading = f"{name}: rms {rms:.3g} {unit}, max |e| {peak:.3g} {unit}"
            compared = forward is not None and state in forward.err
            if compared:
                tf, ef = forward.err[state]
                if state in forward.sigma:
                    tsf, sf = forward.sigma[state]
                    k = decimate(sf)
                    ax.plot(tsf[k] - t0, 3 * sf[k], color="C1", lw=0.8, ls="--",
                            label="±3σ (forward)")
                    ax.plot(tsf[k] - t0, -3 * sf[k], color="C1", lw=0.8, ls="--")
                k = decimate(ef)
                ax.plot(tf[k] - t0, ef[k], color="C1", lw=0.9, label="error (forward)")
                heading = (f"{name}: rms {rms:.3g} {unit} smoothed, {forward.rms[state]:.3g} "
                           f"{unit} forward; max |e| {peak:.3g} / {forward.peak[state]:.3g} "
                           f"{unit}")
            if sigma is not None:
                ts, s = sigma
                k = decimate(s)
                ax.fill_between(ts[k] - t0, -3 * s[k], 3 * s[k], color="C0", alpha=0.2, lw=0,
                                label="±3σ (smoothed)" if compared else "±3σ (filter)")
                sigma = s
            k = decimate(e)
            ax.plot(t[k] - t0, e[k], color="C3", lw=1.0,
                    label="error (smoothed)" if compared else "error")
            ax.set_title(heading, fontsize=10, loc="left")
            ax.set_ylim(*_robust_limits(np.concatenate((e, ef)) if compared else e, sigma))
        else:                            # no error to show: the filter's sigma, log scale
            sigma = _sigma_of(solution, state)
            if sigma is None:
                ax.text(0.5, 0.5, "not available", transform=ax.transAxes, ha="center")
            else:
                s = sigma * ev.COMPONENTS[state][4]
                k = decimate(s)
                ax.semilogy(t_all[k] - t0, np.where(s[k] > 0, s[k], np.nan), color="C0",
                            lw=1.2, label="filter 1σ")
                _plain_log_ticks(ax, s[k])
                ax.set_title(f"{name}: filter 1σ ({reason}), last {s[-1]:.3g} {unit}",
                             fontsize=10, loc="left")
        if have_err:
            ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(f"{name} ({unit})")
        ax.grid(True, which="both" if not have_err else "major", alpha=0.4)
    for ax in axes[:, 0]:
        ax.set_xlabel(_time_label(t0) if ax is axes[-1, 0] else "")
    _label_every_panel(axes)
    if have_err and forward is not None:     # the legend above the panels: forward curves fill them
        fig.subplots_adjust(top=0.88)
        axes[0, 0].legend(loc="lower right", bbox_to_anchor=(1.0, 1.12), fontsize=8, ncols=5,
                          frameon=False)
        fig.suptitle(title.replace("(solution − truth)", "(solution − truth): smoothed and "
                                   "forward"), y=0.985)
    else:
        axes[0, 0].legend(loc="upper right", fontsize=9, ncols=3)
        fig.suptitle(title if have_err else f"{kind} uncertainty: filter 1σ ({reason})")
    return _save(fig, Path(path))


def _robust_limits(e, sigma):
    """Symmetric y-limits showing every error (drift peaks matter) and the typical 3-sigma
    envelope (its median: a start-up envelope many times wider is clipped rather than allowed
    to flatten the rest), with a 15 % margin."""
    top = float(np.max(np.abs(e))) if np.size(e) else 0.0
    if sigma is not None:
        top = max(top, float(np.median(3 * sigma)))
    top = 1.15 * top if top > 0 else 1.0
    return -top, top


def plot_biases(solution, path, truth=None, t0=None) -> Path | None:
    """biases.png: gyro (deg/h) and accelerometer (mg) bias estimates with +-3 sigma; t0: the
    time origin (s; default the solution's first epoch)."""
    if not any(f"gyro_bias_{a}" in solution or f"accel_bias_{a}" in solution for a in "xyz"):
        return None
    t0 = float(solution["time"][0]) if t0 is None else float(t0)
    fig, axes = _figure(3, 2, size=(12.0, 8.0))
    for col, (sensor, unit, scale) in enumerate((("gyro", "deg/h", 1.0 / ev.DEG_PER_HOUR),
                                                 ("accel", "mg", 1.0 / ev.MILLI_G))):
        for row, a in enumerate("xyz"):
            ax = axes[row, col]
            name = f"{sensor}_bias_{a}"
            if name not in solution:
                ax.text(0.5, 0.5, "not in the solution", transform=ax.transAxes, ha="center")
                continue
            t = solution["time"] - t0
            b = solution[name] * scale
            std = solution.get(f"{sensor}_bias_std_{a}")
            if std is not None:
                k = decimate(b - 3 * std * scale, b + 3 * std * scale)
                ax.fill_between(t[k], b[k] - 3 * std[k] * scale, b[k] + 3 * std[k] * scale,
                                color="C0", alpha=0.25, lw=0, label="±3σ")
            k = decimate(b)
            ax.plot(t[k], b[k], color="C0", lw=1.2, label="estimate")
            if truth is not None and name in truth:
                k = decimate(truth[name])
                ax.plot(truth["time"][k] - t0, truth[name][k] * scale, "--", color="k",
                        lw=1.0, label="truth")
            ax.set_ylabel(f"{sensor} {a} ({unit})")
            ax.grid(True, alpha=0.4)
            if row == 0:
                ax.set_title(f"{'gyro' if sensor == 'gyro' else 'accelerometer'} bias "
                             f"estimate ({unit})", fontsize=11)
                ax.legend(loc="upper right", fontsize=9, ncols=3)
        axes[-1, col].set_xlabel(_time_label(t0))
    _label_every_panel(axes)
    return _save(fig, Path(path))


def nis_gate(dof, gate_probability=DEFAULT_GATE_PROBABILITY):
    """The nominal gate of each fix: the chi-square(dof) quantile gate_probability (the
    navigator's consistency.chi_square_quantile), for an array of per-fix dof."""
    dof = np.asarray(dof, float)
    quantile = {d: chi_square_quantile(gate_probability, d) for d in np.unique(dof)}
    return np.array([quantile[d] for d in dof])


def plot_innovations(quality, path, gate_probability=DEFAULT_GATE_PROBABILITY,
                     t0=None) -> Path | None:
    """innovations.png: GNSS position innovations (m) and, when the file has them, velocity
    innovations (m/s), each with its ±√S band when the file has `innov_std_*` (√ of the
    innovation's predicted variance S = H P- Hᵀ + R, the S of its NIS: about 68 % of the
    accepted innovations of a consistent filter lie inside, the share is written on each
    panel), and the NIS against each fix's dof with the nominal gate chi-square(dof) quantile
    `gate_probability`; rejected fixes marked. Legends sit right of the panels, so they hide
    no point. t0: the time origin (s; default the first fix)."""
    if not all(f"innov_{a}" in quality for a in "ned"):
        return None
    t0 = float(quality["time"][0]) if t0 is None else float(t0)
    t = quality["time"] - t0
    accepted = quality["accepted"] > 0.5 if "accepted" in quality else np.ones(t.size, bool)
    has_nis = "nis" in quality
    dof = (np.asarray(quality["dof"], float) if "dof" in quality
           else np.full(t.size, 3.0))                      # a file without dof: position only
    panels = [(a, name, "m") for a, name in zip("ned", _AXIS_NAMES)]
    if all(f"innov_v{a}" in quality for a in "ned"):
        panels += [(f"v{a}", f"{name} vel.", "m/s") for a, name in zip("ned", _AXIS_NAMES)]
    rows = len(panels) + has_nis
    fig, axes = _figure(rows, size=(10.0, 2.1 * rows), margins=dict(
        left=0.08, right=0.80, bottom=0.5 / (2.1 * rows), top=1.0 - 0.55 / (2.1 * rows),
        hspace=0.45))
    counts = {}
    for ax, (a, name, unit) in zip(axes[:, 0], panels):
        z = quality[f"innov_{a}"]
        std = quality.get(f"innov_std_{a}")
        finite = np.isfinite(z)
        ok, bad = np.flatnonzero(accepted & finite), np.flatnonzero(~accepted & finite)
        counts[unit] = (ok.size, bad.size)
        sigma = None
        if std is not None:
            have = np.flatnonzero(finite & np.isfinite(std))
            if have.size:
                k = have[decimate(std[have])]
                ax.fill_between(t[k], -std[k], std[k], color="C0", alpha=0.2, lw=0,
                                label="±√S\n(predicted 1σ)")
                sigma = std[have] / 3.0          # _robust_limits shows 3 x its median
                inside = np.abs(z[ok]) <= std[ok]
                if ok.size:
                    ax.text(0.995, 0.96, f"{100.0 * np.mean(inside):.0f} % of accepted within "
                            "±√S (68 % expected)", transform=ax.transAxes, ha="right",
                            va="top", fontsize=8, zorder=6,
                            bbox=dict(facecolor="white", alpha=0.8, lw=0, pad=1.5))
        k = ok[decimate(z[ok])] if ok.size else ok
        ax.plot(t[k], z[k], ".", ms=3, color="C0", label="accepted")
        _, top = _robust_limits(z[ok] if ok.size else z[finite], sigma)
        if bad.size:
            # show rejected fixes up to 10x the accepted spread; beyond, pinned to the edge
            top = max(top, min(1.05 * np.max(np.abs(z[bad])), 10.0 * top))
            k = bad[decimate(z[bad])]
            ax.plot(t[k], np.clip(z[k], -top, top), "x", ms=6, mew=1.5, color="C3",
                    label="rejected\n(clipped to\nthe axes)")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(f"{name} ({unit})")
        ax.grid(True, alpha=0.4)
        ax.set_ylim(-1.1 * top, 1.1 * top)
    axes[0, 0].legend(**_LEGEND_OUTSIDE)
    ok_n, bad_n = counts["m"]
    axes[0, 0].set_title(f"GNSS position innovations (m): {ok_n} accepted, {bad_n} rejected",
                         fontsize=11, loc="left")
    if "m/s" in counts:
        ok_n, bad_n = counts["m/s"]
        axes[3, 0].set_title(f"GNSS velocity innovations (m/s): {ok_n} accepted, {bad_n} "
                             "rejected", fontsize=11, loc="left")
    if has_nis:
        ax = axes[-1, 0]
        nis = np.maximum(quality["nis"], 1e-3)
        ok, bad = np.flatnonzero(accepted), np.flatnonzero(~accepted)
        k = ok[decimate(np.log10(nis[ok]))] if ok.size else ok
        ax.semilogy(t[k], nis[k], ".", ms=3, color="C0", label="accepted")
        if bad.size:
            k = bad[decimate(np.log10(nis[bad]))]
            ax.semilogy(t[k], nis[k], "x", ms=6, mew=1.5, color="C3", label="rejected")
        gate = nis_gate(dof, gate_probability)
        dofs = "/".join(f"{d:g}" for d in np.unique(dof))
        ax.plot(t, gate, color="C3", lw=1.0, drawstyle="steps-mid",
                label=f"gate: χ²(dof)\nquantile {gate_probability:g}\n(nominal)")
        ax.plot(t, dof, color="k", lw=0.8, ls="--", drawstyle="steps-mid",
                label="expected\nvalue (dof)")
        ax.set_ylabel("NIS (−)")
        ax.set_title(f"normalised innovation squared, {dofs} dof per fix", fontsize=10,
                     loc="left")
        _plain_log_ticks(ax, np.concatenate((nis, gate, dof)))
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(**_LEGEND_OUTSIDE)
    axes[-1, 0].set_xlabel(_time_label(t0))
    _label_every_panel(axes)
    return _save(fig, Path(path))


# ----------------------------------------------------------------------------- files

ALIGN_CHUNK = 100_000                    # solution epochs aligned at a time (bounded memory)


@dataclass
class _Errors:
    """What the error figures need of evaluate.AlignedErrors, decimated: err and sigma
    {state: (time s, values)} keeping each chunk's extremes (decimate), and the rms and max
    |error| {state: value} of every epoch."""
    err: dict
    sigma: dict
    rms: dict
    peak: dict


def _align_in_chunks(solution, truth) -> _Errors:
    """evaluate.align over ALIGN_CHUNK solution epochs at a time, each chunk's curves
    decimated to its share of MAX_POINTS at once: align's per-epoch arrays then exist for one
    chunk only. The truth gap limit is the whole truth's (as one align call would take it)."""
    n = len(solution["time"])
    gap = 3.0 * float(np.median(np.diff(truth["time"]))) if len(truth["time"]) > 1 else None
    share = max(4, int(MAX_POINTS * min(ALIGN_CHUNK, n) / max(n, 1)))
    err, sigma, sum_sq, count, peak, first_error = {}, {}, {}, {}, {}, None
    for lo in range(0, n, ALIGN_CHUNK):
        part = {k: v[lo:lo + ALIGN_CHUNK] for k, v in solution.items()}
        try:
            al = ev.align(part, truth, max_truth_gap=gap)
        except InputError as exc:        # this chunk lies outside the truth
            first_error = first_error or exc
            continue
        for state, e in al.err.items():
            k = decimate(e, points=share)
            err.setdefault(state, []).append((al.time[k], e[k]))
            sum_sq[state] = sum_sq.get(state, 0.0) + float(np.sum(e ** 2))
            count[state] = count.get(state, 0) + e.size
            peak[state] = max(peak.get(state, 0.0), float(np.max(np.abs(e))))
        for state, s in al.sigma.items():
            k = decimate(s, points=share)
            sigma.setdefault(state, []).append((al.time[k], s[k]))
    if not err:
        raise first_error

    def join(parts):
        return {k: (np.concatenate([p[0] for p in v]), np.concatenate([p[1] for p in v]))
                for k, v in parts.items()}
    return _Errors(join(err), join(sigma), {k: math.sqrt(sum_sq[k] / count[k]) for k in count},
                   peak)


def plot_files(solution_csv, outdir, truth_csv=None, gnss_csv=None, quality_csv=None,
               outages=None, gap_factor: float = 3.0,
               gate_probability=DEFAULT_GATE_PROBABILITY, progress=None,
               forward_csv=None) -> list[Path]:
    """Read the CSVs and write every figure the inputs allow into outdir; returns the paths.

    outages: [(start, end)] absolute times (s), a 'START:END,...' string, or None (then the
    gaps of gnss_csv longer than gap_factor x its median interval, if given).
    gate_probability: the run's [gnss] gate_probability, for innovations.png.
    progress: a progress.Bar (or None), advanced once per step (reading, then each figure).
    forward_csv: the forward solution of a smoothed run, drawn against the (smoothed)
    solution in track.png and the error figures.
    """
    step = progress if progress is not None else (lambda n=1: None)
    if progress is not None:
        progress.total = 2 + len(_ERROR_KINDS) + 2
        progress.stage("reading")
    solution = ev.read_solution(solution_csv)
    forward = ev.read_solution(forward_csv) if forward_csv is not None else None
    truth = ev.read_truth(truth_csv) if truth_csv is not None else None
    gnss = None
    if gnss_csv is not None:
        gnss = datafiles.read_table(gnss_csv, ev.REQUIRED, what="GNSS")
        datafiles.check_time(gnss_csv, gnss["time"])
    quality = None
    if quality_csv is not None:
        quality = datafiles.read_table(quality_csv, ("time", "innov_n", "innov_e", "innov_d"),
                                what="GNSS quality")
    if outages is not None:
        outages = ev.parse_outages(outages)
    else:
        outages = ev.outages_from_gnss(gnss["time"], gap_factor) if gnss is not None else []
    outdir = Path(outdir)
    try:
        outdir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{outdir}: cannot create the output folder ({exc})") from None
    aligned = forward_aligned = None
    if truth is not None:
        aligned = _aligned(solution, truth, solution_csv, truth_csv)
        if forward is not None:
            forward_aligned = _aligned(forward, truth, forward_csv, truth_csv)
    step()
    jobs = [("track.png", lambda p: plot_track(solution, p, truth, gnss, outages, forward))]
    t0 = float(solution["time"][0])          # the time origin of every figure
    jobs += [(f"{kind}_error.png", lambda p, kind=kind: plot_errors(kind, solution, p, aligned,
                                                                   outages, forward_aligned, t0))
             for kind in _ERROR_KINDS]
    jobs.append(("biases.png", lambda p: plot_biases(solution, p, truth, t0)))
    source = quality if quality is not None else solution
    jobs.append(("innovations.png", lambda p: plot_innovations(source, p, gate_probability,
                                                               t0)))
    written = []
    for name, draw in jobs:
        if progress is not None:
            progress.stage(name)
        written.append(draw(outdir / name))
        step()
    return [p for p in written if p is not None]


def _aligned(solution, truth, solution_csv, truth_csv) -> _Errors:
    try:
        return _align_in_chunks(solution, truth)
    except InputError as exc:
        raise InputError(f"{solution_csv} against {truth_csv}: {exc}") from None
