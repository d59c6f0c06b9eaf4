"""PNG figures of a navigation solution (`ins-gnss plot`); matplotlib is an optional extra.

Files written into OUTDIR (each only when its inputs exist):

* `track.png` -- east/north (m) from the first solution point (local NED there, WGS-84): the
  solution, the truth (if given), the GNSS fixes as dots (if given), the solution inside GNSS
  outages highlighted.
* `position_error.png`, `velocity_error.png`, `attitude_error.png` -- three stacked panels
  (north/east/down in m, m/s; roll/pitch/yaw in deg) against time since the first solution
  epoch (s): the error solution - truth (evaluate.align: truth interpolated to the solution
  epochs, angles wrapped to (-180, 180]) with the filter's +-3 sigma envelope shaded. Without a
  truth, the +-3 sigma envelope alone. GNSS outages shaded grey. With `--forward FORWARD_CSV`
  (a smoothed run's forward solution) the forward error and its +-3 sigma (dashed) are drawn
  too, and track.png shows both tracks.
* `biases.png` -- gyro bias estimates (deg/h) and accelerometer bias estimates (mg) with +-1 sigma
  bands when the solution has `gyro_bias_std_*` / `accel_bias_std_*`, and the true biases when
  the truth has them.
* `innovations.png` -- from a GNSS quality file (`time,accepted,nis,innov_n,innov_e,innov_d`,
  `--quality`) or innovation columns in the solution: north/east/down innovations (m), rejected
  fixes marked, and the normalised innovation squared with the chi-square(3) 95 % gate (7.81).

Rendering uses matplotlib's Agg canvas directly (no pyplot state, no display needed); every PNG
is written through a temporary file and renamed, so no half-written image is ever left.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pymap3d

from . import evaluate as ev
from . import io
from .errors import InputError

DPI = 110
CHI2_3_95 = 7.815                        # chi-square 95 % quantile, 3 degrees of freedom
_OUTAGE_STYLE = dict(color="0.85", zorder=0)
_AXIS_NAMES = ("north", "east", "down")


def _figure(nrows, ncols=1, size=(10.0, 8.0), sharex=True, margins=None):
    try:
        from matplotlib.figure import Figure
    except ImportError:                  # pragma: no cover - depends on the environment
        raise InputError("ins-gnss plot needs matplotlib (an optional extra): "
                         "pip install matplotlib") from None
    fig = Figure(figsize=size, dpi=DPI)
    # fixed margins (figures have fixed sizes): constrained layout would double the render time
    fig.subplots_adjust(**(margins or dict(left=0.09, right=0.98, bottom=0.07, top=0.92,
                                           hspace=0.32, wspace=0.18)))
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
    return fig, axes


def _save(fig, path: Path) -> Path:
    """Render to PNG atomically (io.atomic_output: a temporary file renamed over `path`)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    with io.atomic_output(path, binary=True) as fh:
        fig.savefig(fh, format="png", dpi=DPI)
    return path


def _shade_outages(ax, outages, t0, label=True):
    for i, (start, end) in enumerate(outages):
        ax.axvspan(start - t0, end - t0, label="GNSS outage" if (label and i == 0) else None,
                   **_OUTAGE_STYLE)


def _time_label(t0):
    return f"time since start (s), t0 = {t0:.3f} s"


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
        ax.plot(*en(truth), color="0.3", lw=2.5, alpha=0.45, label="truth", zorder=1)
    if gnss is not None:
        ax.plot(*en(gnss), ".", color="C2", ms=2.5, alpha=0.5, label="GNSS fixes", zorder=2)
    if forward is not None:
        ax.plot(*en(forward), color="C1", lw=1.0, label="forward", zorder=3)
    e, n = en(solution)
    ax.plot(e, n, color="C0", lw=1.2, label="solution" if forward is None else "smoothed",
            zorder=3)
    t = solution["time"]
    for i, (start, end) in enumerate(outages):
        m = (t >= start) & (t <= end)
        if m.any():
            ax.plot(e[m], n[m], color="C3", lw=2.5, zorder=4,
                    label=(f"{'solution' if forward is None else 'smoothed'} in GNSS outage"
                           if i == 0 else None))
            ax.plot(e[m][-1], n[m][-1], "x", color="C3", ms=7, mew=2, zorder=5,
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


def plot_errors(kind, solution, path, aligned=None, outages=(), forward=None) -> Path | None:
    """<kind>_error.png for kind in position, velocity, attitude; None if nothing to show.
    forward: the forward filter's AlignedErrors (a smoothed solution is then drawn against it:
    both errors and both +-3 sigma envelopes)."""
    states, unit, title = _ERROR_KINDS[kind]
    t_all = solution["time"]
    t0 = float(t_all[0])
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
            t = aligned.time - t0
            e = aligned.err[state]
            sigma = aligned.sigma.get(state)
            rms = float(np.sqrt(np.mean(e ** 2)))
            heading = f"{name}: rms {rms:.3g} {unit}, max |e| {np.max(np.abs(e)):.3g} {unit}"
            label = "filter"
            if forward is not None and state in forward.err:
                label = "smoothed"
                tf, ef, sf = forward.time - t0, forward.err[state], forward.sigma.get(state)
                if sf is not None:
                    ax.plot(tf, 3 * sf, color="C1", lw=0.8, ls="--", label="±3σ (forward)")
                    ax.plot(tf, -3 * sf, color="C1", lw=0.8, ls="--")
                ax.plot(tf, ef, color="C1", lw=0.9, alpha=0.9, label="error (forward)")
                rms_f = float(np.sqrt(np.mean(ef ** 2)))
                heading = (f"{name}: rms {rms:.3g} {unit} smoothed, {rms_f:.3g} {unit} forward; "
                           f"max |e| {np.max(np.abs(e)):.3g} / {np.max(np.abs(ef)):.3g} {unit}")
            if sigma is not None:
                ax.fill_between(t, -3 * sigma, 3 * sigma, color="C0", alpha=0.2, lw=0,
                                label=f"±3σ ({label})")
            ax.plot(t, e, color="C3", lw=1.0, label="error" if label == "filter"
                    else "error (smoothed)")
            ax.set_title(heading, fontsize=10, loc="left")
            if forward is not None and state in forward.err:
                ax.set_ylim(*_robust_limits(np.concatenate((e, forward.err[state])), sigma))
            else:
                ax.set_ylim(*_robust_limits(e, sigma))
        else:                            # no error to show: the filter's sigma, log scale
            sigma = _sigma_of(solution, state)
            if sigma is None:
                ax.text(0.5, 0.5, "not available", transform=ax.transAxes, ha="center")
            else:
                s = sigma * ev.COMPONENTS[state][4]
                ax.semilogy(t_all - t0, np.where(s > 0, s, np.nan), color="C0", lw=1.2,
                            label="filter 1σ")
                ax.set_title(f"{name}: filter 1σ ({reason}), last {s[-1]:.3g} {unit}",
                             fontsize=10, loc="left")
        if have_err:
            ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(f"{name} ({unit})")
        ax.grid(True, which="both" if not have_err else "major", alpha=0.4)
    if forward is None:
        axes[0, 0].legend(loc="upper right", fontsize=9, ncols=3)
    else:                                # above the panels: the forward curves fill them
        axes[0, 0].legend(loc="lower right", bbox_to_anchor=(1.0, 1.12), fontsize=8, ncols=5,
                          frameon=False)
    axes[-1, 0].set_xlabel(_time_label(t0))
    if have_err and forward is not None:
        fig.subplots_adjust(top=0.88)
        fig.suptitle(title.replace("(solution − truth)", "(solution − truth): smoothed and "
                                   "forward"), y=0.985)
    else:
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


def plot_biases(solution, path, truth=None) -> Path | None:
    """biases.png: gyro (deg/h) and accelerometer (mg) bias estimates with +-1 sigma."""
    if not any(f"gyro_bias_{a}" in solution or f"accel_bias_{a}" in solution for a in "xyz"):
        return None
    t0 = float(solution["time"][0])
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
                ax.fill_between(t, b - std * scale, b + std * scale, color="C0", alpha=0.25,
                                lw=0, label="±1σ")
            ax.plot(t, b, color="C0", lw=1.2, label="estimate")
            if truth is not None and name in truth:
                ax.plot(truth["time"] - t0, truth[name] * scale, "--", color="k", lw=1.0,
                        label="truth")
            ax.set_ylabel(f"{sensor} {a} ({unit})")
            ax.grid(True, alpha=0.4)
            if row == 0:
                ax.set_title(f"{'gyro' if sensor == 'gyro' else 'accelerometer'} bias "
                             f"estimate ({unit})", fontsize=11)
                ax.legend(loc="upper right", fontsize=9, ncols=3)
        axes[-1, col].set_xlabel(_time_label(t0))
    return _save(fig, Path(path))


def plot_innovations(quality, path) -> Path | None:
    """innovations.png: GNSS position innovations (m) and NIS, rejected fixes marked."""
    if not all(f"innov_{a}" in quality for a in "ned"):
        return None
    t0 = float(quality["time"][0])
    t = quality["time"] - t0
    accepted = quality["accepted"] > 0.5 if "accepted" in quality else np.ones(t.size, bool)
    has_nis = "nis" in quality
    fig, axes = _figure(4 if has_nis else 3)
    for ax, a, name in zip(axes[:3, 0], "ned", _AXIS_NAMES):
        z = quality[f"innov_{a}"]
        ax.plot(t[accepted], z[accepted], ".", ms=3, color="C0", label="accepted")
        _, top = _robust_limits(z[accepted] if accepted.any() else z, None)
        if (~accepted).any():
            # show rejected fixes up to 10x the accepted spread; beyond, pinned to the edge
            top = max(top, min(1.05 * np.max(np.abs(z[~accepted])), 10.0 * top))
            ax.plot(t[~accepted], np.clip(z[~accepted], -top, top), "x", ms=6, mew=1.5,
                    color="C3", label="rejected (clipped to the axes)")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(f"{name} innovation (m)")
        ax.grid(True, alpha=0.4)
        ax.set_ylim(-1.1 * top, 1.1 * top)
    axes[0, 0].legend(loc="lower right", fontsize=9, ncols=2)
    axes[0, 0].set_title(f"GNSS position innovations: {int(accepted.sum())} accepted, "
                         f"{int((~accepted).sum())} rejected", fontsize=11)
    if has_nis:
        ax = axes[3, 0]
        nis = np.maximum(quality["nis"], 1e-3)
        ax.semilogy(t[accepted], nis[accepted], ".", ms=3, color="C0")
        ax.semilogy(t[~accepted], nis[~accepted], "x", ms=6, mew=1.5, color="C3")
        ax.axhline(CHI2_3_95, color="C3", lw=1.0, label="χ²(3) 95 % = 7.81")
        ax.axhline(3.0, color="k", lw=0.8, ls="--", label="expected mean 3")
        ax.set_ylabel("NIS (−)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="upper right", fontsize=9, ncols=2)
    axes[-1, 0].set_xlabel(_time_label(t0))
    return _save(fig, Path(path))


# ----------------------------------------------------------------------------- files

def plot_files(solution_csv, outdir, truth_csv=None, gnss_csv=None, quality_csv=None,
               outages=None, gap_factor: float = 3.0, forward_csv=None) -> list[Path]:
    """Read the CSVs and write every figure the inputs allow into outdir; returns the paths.

    outages: [(start, end)] absolute times (s), a 'START:END,...' string, or None (then the
    gaps of gnss_csv longer than gap_factor x its median interval, if given). forward_csv: the
    forward solution of a smoothed run, drawn against the (smoothed) solution in track.png and
    the error figures.
    """
    solution = ev.read_solution(solution_csv)
    forward = ev.read_solution(forward_csv) if forward_csv is not None else None
    truth = ev.read_truth(truth_csv) if truth_csv is not None else None
    gnss = None
    if gnss_csv is not None:
        gnss = io.read_table(gnss_csv, ev.REQUIRED, what="GNSS")
        io.check_time(gnss_csv, gnss["time"])
    quality = None
    if quality_csv is not None:
        quality = io.read_table(quality_csv, ("time", "innov_n", "innov_e", "innov_d"),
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
    written = [plot_track(solution, outdir / "track.png", truth, gnss, outages, forward)]
    for kind in _ERROR_KINDS:
        written.append(plot_errors(kind, solution, outdir / f"{kind}_error.png", aligned,
                                   outages, forward_aligned))
    written.append(plot_biases(solution, outdir / "biases.png", truth))
    source = quality if quality is not None else solution
    written.append(plot_innovations(source, outdir / "innovations.png"))
    return [p for p in written if p is not None]


def _aligned(solution, truth, solution_csv, truth_csv):
    try:
        return ev.align(solution, truth)
    except InputError as exc:
        raise InputError(f"{solution_csv} against {truth_csv}: {exc}") from None


def add_subcommand(subparsers) -> argparse.ArgumentParser:
    """Register `plot` on an argparse subparsers object; func=run_plot_command."""
    p = subparsers.add_parser(
        "plot", help="PNG figures of a solution (needs matplotlib)",
        description="Write track.png, position/velocity/attitude_error.png, biases.png and "
                    "innovations.png (those the inputs allow) into OUTDIR.")
    p.add_argument("solution", metavar="SOLUTION_CSV")
    p.add_argument("--truth", metavar="TRUTH_CSV", help="reference trajectory for the errors")
    p.add_argument("--gnss", metavar="GNSS_CSV", help="GNSS fixes to draw; outages from its gaps")
    p.add_argument("--quality", metavar="QUALITY_CSV",
                   help="GNSS quality file (time,accepted,nis,innov_n,innov_e,innov_d)")
    p.add_argument("--outages", metavar="START:END,...",
                   help="GNSS outages, absolute times in s (default: gaps of --gnss)")
    p.add_argument("--gap-factor", type=float, default=3.0, metavar="X",
                   help="an outage is a GNSS gap longer than X times the median interval")
    p.add_argument("--forward", metavar="FORWARD_CSV",
                   help="the forward solution of a smoothed run (run --smooth --forward-output): "
                        "drawn against SOLUTION_CSV, errors and +-3 sigma of both")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="folder for the PNGs")
    p.set_defaults(func=run_plot_command)
    return p


def run_plot_command(args) -> int:
    written = plot_files(args.solution, args.output, truth_csv=args.truth, gnss_csv=args.gnss,
                         quality_csv=args.quality, outages=args.outages,
                         gap_factor=args.gap_factor, forward_csv=args.forward)
    for path in written:
        print(path)
    return 0
