"""`ins-gnss report`: one self-contained, interactive HTML page of a solution (plotly, optional
extra "report").

The page holds plotly.js inline (no CDN: it opens offline; only the map's background tiles come
from the network), a summary table, the map and the panels of report_panels.py. Inputs:

* SOLUTION_CSV (the smoothed one when `forward_csv` is the forward run's solution): every
  figure of the summary table is computed on all its rows; only the curves drawn are decimated
  (report_panels.decimate, `max_points` per trace).
* `truth_csv`: evaluate.align's errors (solution - truth, the truth interpolated linearly to
  the solution epochs; m, m/s, deg), computed ALIGN_CHUNK epochs at a time so that an hour at
  200 Hz needs little memory; RMS = sqrt(mean(e^2)) over every scored epoch.
* `gnss_csv`: the fixes (hidden map trace) and the GNSS outages, its gaps longer than
  `gap_factor` x the median fix interval and its unaided tail (outages.outages_from_gnss).
  Without it the outages come from the fix times of `quality_csv`; `outages` given by hand
  ('START:END,...', absolute s) win over both.
* `quality_csv`: the run's NAME.gnss.csv (docs/formats.md): `accepted` (1/0 every part of the
  fix accepted), `recovery`, `nis`, `dof`, the innovations `innov_n,e,d[,innov_vn,ve,vd]` and
  the parts' `accepted_pos`, `accepted_vel`. When it also carries the innovation covariance's
  diagonal (S_n ... S_vd, m^2 and m^2/s^2, or innov_std_n ... innov_std_vd, sqrt(S)) the
  innovation panels draw +-sqrt(S); otherwise their titles say that S is not in the file.
"""
from __future__ import annotations

import html
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import datafiles
from . import evaluate as ev
from . import report_panels as rp
from .errors import InputError
from .outages import GAP_FACTOR, horizontal_sigma, outages_from_gnss, parse_outages
from .units import DEG_PER_HOUR, MILLI_G

ALIGN_CHUNK = 100_000            # solution epochs aligned to the truth at a time
QUALITY_REQUIRED = ("time", "accepted", "innov_n", "innov_e", "innov_d")
AXES = {"pos": ("n", "e", "d"), "vel": ("vn", "ve", "vd")}
FORWARD_DOT = "dot"              # the forward run's +-3 sigma in the error panels
AXIS_NAMES = ("north", "east", "down")
ERROR_STATES = (("pos_n", "north position", "m"), ("pos_e", "east position", "m"),
                ("pos_d", "down position", "m"), ("vel_n", "north velocity", "m/s"),
                ("vel_e", "east velocity", "m/s"), ("vel_d", "down velocity", "m/s"),
                ("roll", "roll", "deg"), ("pitch", "pitch", "deg"), ("yaw", "yaw", "deg"))
SIGMA_ROWS = (("position 1σ (m)", "m", ("pos_std_n", "pos_std_e", "pos_std_d"), AXIS_NAMES),
              ("velocity 1σ (m/s)", "m/s", ("vel_std_n", "vel_std_e", "vel_std_d"), AXIS_NAMES),
              ("attitude 1σ (deg)", "deg", ("roll_std", "pitch_std", "yaw_std"),
               ("roll", "pitch", "yaw")))
MAGNITUDES = (("horizontal", "horizontal position error", "m"),
              ("pos_3d", "3D position error", "m"),
              ("vel_horizontal", "horizontal velocity error", "m/s"),
              ("att_angle", "attitude error angle", "deg"))


def sqrt_s(quality: dict, suffix: str):
    """sqrt(S) (m or m/s) of the innovation component `suffix` (n, e, d, vn, ve, vd) from an
    innovation file: column `innov_std_<suffix>` (sqrt S), or `S_<suffix>` (the diagonal of
    S = H P H^T + R, m^2 or m^2/s^2); None when the file has neither."""
    if f"innov_std_{suffix}" in quality:
        return np.asarray(quality[f"innov_std_{suffix}"], float)
    for name in (f"S_{suffix}", f"s_{suffix}"):
        if name in quality:
            return np.sqrt(np.maximum(np.asarray(quality[name], float), 0.0))
    return None


# ----------------------------------------------------------------------------- truth errors

@dataclass
class Errors:
    """Solution - truth: curves[state] = (time s, error, sigma or None) decimated for display;
    rms[name] and peak[name] (max |e|) over every scored epoch, for the components and the
    MAGNITUDES; epochs: how many were scored."""
    curves: dict = field(default_factory=dict)
    rms: dict = field(default_factory=dict)
    peak: dict = field(default_factory=dict)
    epochs: int = 0


def truth_errors(solution: dict, truth: dict, points: int = rp.MAX_POINTS) -> Errors:
    """evaluate.align over ALIGN_CHUNK solution epochs at a time (the truth's own gap limit,
    3 x its median interval, as one call would take it): each chunk's curves decimated to its
    share of `points`, the sums of squares and the peaks accumulated over every epoch.

    Parameters
    ----------
    solution, truth : dict
        {column: array}, file units (evaluate.read_solution, read_truth).
    points : int
        Display budget per curve.

    Returns
    -------
    Errors
        InputError when no solution epoch lies inside the truth.
    """
    n = len(solution["time"])
    t_truth = np.asarray(truth["time"], float)
    gap = 3.0 * float(np.median(np.diff(t_truth)))
    out, parts, sums, counts, first_error = Errors(), {}, {}, {}, None
    for lo in range(0, n, ALIGN_CHUNK):
        chunk = {k: v[lo:lo + ALIGN_CHUNK] for k, v in solution.items()}
        # the truth rows around the chunk only (align unwraps the angles of what it is given)
        first = max(0, int(np.searchsorted(t_truth, chunk["time"][0], "right")) - 1)
        last = min(t_truth.size, max(first + 2, int(np.searchsorted(t_truth, chunk["time"][-1],
                                                                    "left")) + 1))
        part = {k: v[first:last] for k, v in truth.items()}
        try:
            al = ev.align(chunk, part, max_truth_gap=gap)
        except InputError as exc:            # this chunk lies outside the truth
            first_error = first_error or exc
            continue
        out.epochs += al.time.size
        share = max(4, int(points * al.time.size / n) - 2)      # its first and last are added
        for name, e in list(al.err.items()) + list(al.mag.items()):
            sums[name] = sums.get(name, 0.0) + float(np.sum(e ** 2))
            counts[name] = counts.get(name, 0) + e.size
            out.peak[name] = max(out.peak.get(name, 0.0), float(np.max(np.abs(e))))
        for state, e in al.err.items():
            s = al.sigma.get(state)
            k = rp.decimate(e, *(() if s is None else (s,)), points=share)
            parts.setdefault(state, []).append((al.time[k], e[k], None if s is None else s[k]))
    if not out.epochs:
        raise first_error
    for state, pieces in parts.items():
        sig = None if pieces[0][2] is None else np.concatenate([p[2] for p in pieces])
        out.curves[state] = (np.concatenate([p[0] for p in pieces]),
                             np.concatenate([p[1] for p in pieces]), sig)
    out.rms = {k: math.sqrt(sums[k] / counts[k]) for k in counts}
    return out


# ----------------------------------------------------------------------------- inputs

@dataclass
class Inputs:
    """The tables a report reads (evaluate's readers: {column: float array}) and its outages."""
    solution: dict
    truth: dict | None = None
    gnss: dict | None = None
    quality: dict | None = None
    forward: dict | None = None
    outages: list = field(default_factory=list)
    names: dict = field(default_factory=dict)


def read_inputs(solution_csv, truth_csv=None, gnss_csv=None, quality_csv=None, forward_csv=None,
                outages=None, gap_factor: float = GAP_FACTOR) -> Inputs:
    """Read and check every input (InputError naming the file, row or column)."""
    data = Inputs(solution=ev.read_solution(solution_csv))
    data.names = {"solution": solution_csv, "truth": truth_csv, "GNSS": gnss_csv,
                  "innovations": quality_csv, "forward": forward_csv}
    if truth_csv is not None:
        data.truth = ev.read_truth(truth_csv)
        ev.check_order(data.solution, solution_csv, data.truth, truth_csv)
    if forward_csv is not None:
        data.forward = ev.read_solution(forward_csv)
    if gnss_csv is not None:
        data.gnss = datafiles.read_table(gnss_csv, ev.REQUIRED, what="GNSS")
        datafiles.check_time(gnss_csv, data.gnss["time"])
    if quality_csv is not None:
        data.quality = datafiles.read_table(quality_csv, QUALITY_REQUIRED, what="GNSS quality")
        datafiles.check_time(quality_csv, data.quality["time"])
    end = float(data.solution["time"][-1])
    if outages is not None:
        data.outages = parse_outages(outages)
    elif data.gnss is not None:
        data.outages = outages_from_gnss(data.gnss["time"], gap_factor, end)
    elif data.quality is not None:
        data.outages = outages_from_gnss(data.quality["time"], gap_factor, end)
    return data


def _fix_positions(times, data: Inputs) -> dict:
    """lat, lon (deg) of fixes at `times` (s): the GNSS file's own where its times match,
    else the solution interpolated to them."""
    sol = data.solution
    lat = np.interp(times, sol["time"], sol["lat"])
    lon = np.interp(times, sol["time"], np.unwrap(sol["lon"], period=360.0))
    lon = ev.wrap_deg(lon)
    if data.gnss is not None and times.size:
        g = data.gnss["time"]
        k = np.clip(np.searchsorted(g, times), 0, g.size - 1)
        near = np.abs(g[k] - times) < 1e-6
        lat[near], lon[near] = data.gnss["lat"][k[near]], data.gnss["lon"][k[near]]
    return {"lat": lat, "lon": lon, "time": np.asarray(times, float)}


def _flag(table: dict, name: str, default=None):
    """A 1/0 column as booleans (NaN: False), or `default`."""
    if name not in table:
        return default
    v = np.asarray(table[name], float)
    return np.isfinite(v) & (v > 0.5)


# ----------------------------------------------------------------------------- panels

def _sigma_panels(data: Inputs, points: int) -> list:
    sol, fwd = data.solution, data.forward
    t0 = float(sol["time"][0])
    panels = []
    for title, unit, columns, names in SIGMA_ROWS:
        if not any(c in sol for c in columns):
            continue
        panel = rp.Panel(title + (" — smoothed solid, forward dashed" if fwd is not None
                                  else ""), unit, log=True)
        for column, name, colour in zip(columns, names, rp.AXIS_COLOURS):
            for table, label, dash in ((sol, name, None), (fwd, f"{name} forward",
                                                            rp.FORWARD_DASH)):
                if table is None or column not in table:
                    continue
                s = np.asarray(table[column], float)
                k = rp.decimate(s, points=points)
                panel.line(table["time"][k] - t0, s[k], label, colour, dash=dash)
        panels.append(panel)
    return panels


def _error_panels(errors: Errors, forward: Errors | None, t0: float) -> list:
    panels = []
    for (state, name, unit), colour in zip(ERROR_STATES, rp.AXIS_COLOURS * 3):
        if state not in errors.curves:
            continue
        t, e, s = errors.curves[state]
        title = (f"{name} error ({unit}), solution − truth: rms {errors.rms[state]:.3g}, "
                 f"max |e| {errors.peak[state]:.3g}")
        if forward is not None and state in forward.curves:
            title += f" (forward: rms {forward.rms[state]:.3g}, max {forward.peak[state]:.3g})"
        panel = rp.Panel(title, unit)
        if s is not None:
            panel.band(t - t0, -3 * s, 3 * s, "±3σ", colour)
        if forward is not None and state in forward.curves:
            tf, ef, sf = forward.curves[state]
            if sf is not None:
                panel.line(tf - t0, 3 * sf, "±3σ forward", "#7f7f7f", dash=FORWARD_DOT, width=1)
                panel.line(tf - t0, -3 * sf, "-3σ forward", "#7f7f7f", dash=FORWARD_DOT,
                           width=1, showlegend=False)
            panel.line(tf - t0, ef, "error forward", "#7f7f7f", dash=rp.FORWARD_DASH, width=1)
        panel.line(t - t0, e, "error", colour)
        panels.append(panel)
    return panels



def _innovation_panels(quality: dict, t0: float, points: int) -> list:
    panels = []
    t_all = quality["time"] - t0
    for kind, unit, what in (("pos", "m", "position"), ("vel", "m/s", "velocity")):
        columns = [f"innov_{a}" for a in AXES[kind]]
        if not all(c in quality for c in columns):
            continue
        accepted = _flag(quality, f"accepted_{kind}", _flag(quality, "accepted"))
        have_s = all(sqrt_s(quality, a) is not None for a in AXES[kind])
        title = (f"GNSS {what} innovations ({unit}), measured − predicted, "
                 + ("with ±√S" if have_s else "S is not in the file: no ±√S"))
        panel = rp.Panel(title, unit)
        for a, name, column, colour in zip(AXES[kind], AXIS_NAMES, columns, rp.AXIS_COLOURS):
            z = np.asarray(quality[column], float)
            present = np.isfinite(z)
            ok = np.flatnonzero(present & accepted)
            bad = np.flatnonzero(present & ~accepted)
            if have_s:
                root = sqrt_s(quality, a)
                m = np.flatnonzero(present & np.isfinite(root))
                k = m[rp.decimate(root[m], points=points)]
                panel.line(t_all[k], root[k], f"±√S {name}", colour, dash="dot", width=1)
                panel.line(t_all[k], -root[k], f"-√S {name}", colour, dash="dot", width=1,
                           showlegend=False)
            k = ok[rp.decimate(z[ok], points=points)] if ok.size else ok
            panel.markers(t_all[k], z[k], f"{name}", colour)
            if bad.size:
                k = bad[rp.decimate(z[bad], points=points)]
                panel.markers(t_all[k], z[k], f"{name} rejected", colour, symbol="x", size=8)
        panels.append(panel)
    return panels


def _bias_panels(data: Inputs, points: int) -> list:
    sol, truth = data.solution, data.truth
    t0 = float(sol["time"][0])
    panels = []
    for sensor, label, unit, scale in (("gyro", "gyro", "deg/h", 1.0 / DEG_PER_HOUR),
                                       ("accel", "accelerometer", "mg", 1.0 / MILLI_G)):
        if not any(f"{sensor}_bias_{a}" in sol for a in "xyz"):
            continue
        panel = rp.Panel(f"{label} bias estimate ({unit})"
                         + (", ±3σ" if f"{sensor}_bias_std_x" in sol else ""), unit)
        t = sol["time"] - t0
        for a, colour in zip("xyz", rp.AXIS_COLOURS):
            name = f"{sensor}_bias_{a}"
            if name not in sol:
                continue
            b = np.asarray(sol[name], float) * scale
            std = sol.get(f"{sensor}_bias_std_{a}")
            if std is not None:
                s3 = 3.0 * np.asarray(std, float) * scale
                k = rp.decimate(b - s3, b + s3, points=points)
                panel.band(t[k], b[k] - s3[k], b[k] + s3[k], f"±3σ {a}", colour)
            k = rp.decimate(b, points=points)
            panel.line(t[k], b[k], a, colour)
            if truth is not None and name in truth:
                k = rp.decimate(truth[name], points=points)
                panel.line(truth["time"][k] - t0, truth[name][k] * scale, f"{a} truth", colour,
                           dash="dash", width=1)
        panels.append(panel)
    return panels


# ----------------------------------------------------------------------------- summary

def summary_rows(data: Inputs, errors: Errors | None, forward_errors: Errors | None) -> list:
    """The summary table: (figure, value[, forward value]) rows, every one computed on all the
    rows of its file (never on the decimated curves)."""
    sol = data.solution
    t = sol["time"]
    rows = [("epochs", f"{t.size:,}"),
            ("duration", f"{float(t[-1] - t[0]):.3f} s (t0 = {float(t[0]):.3f} s)")]
    if t.size > 1:
        rows.append(("output rate", f"{1.0 / float(np.median(np.diff(t))):.4g} Hz"))
    if "pos_std_n" in sol and "pos_std_e" in sol:
        sh = horizontal_sigma(sol)
        rows.append(("horizontal 1σ: median / max / last",
                     f"{np.median(sh):.3g} / {np.max(sh):.3g} / {sh[-1]:.3g} m"))
    if "quality" in sol:
        flagged = int(np.count_nonzero(np.asarray(sol["quality"]) != 0))
        rows.append(("epochs flagged (quality ≠ 0)",
                     f"{flagged:,} ({100.0 * flagged / t.size:.2f} %)"))
    if data.gnss is not None:
        rows.append(("GNSS fixes in the file", f"{data.gnss['time'].size:,}"))
    if data.outages:
        lengths = [b - a for a, b in data.outages]
        rows.append(("GNSS outages", f"{len(lengths)}, {sum(lengths):.1f} s in all, longest "
                                     f"{max(lengths):.1f} s"))
    q = data.quality
    if q is not None:
        n = q["time"].size
        accepted = int(_flag(q, "accepted").sum())
        rows.append(("fixes accepted / rejected", f"{accepted:,} / {n - accepted:,} "
                     f"({100.0 * (n - accepted) / max(n, 1):.2f} % rejected)"))
        rec = _flag(q, "recovery")
        if rec is not None:
            rows.append(("recoveries (P widened by hand)", f"{int(rec.sum())}"))
        if "nis" in q and "dof" in q:
            ratio = np.asarray(q["nis"], float) / np.maximum(np.asarray(q["dof"], float), 1.0)
            rows.append(("median NIS / dof", f"{np.nanmedian(ratio):.3g}"))
    if errors is not None:
        rows.append(("epochs scored against the truth", f"{errors.epochs:,}"))
        for name, label, unit in MAGNITUDES + tuple((s, f"{n} error", u)
                                                    for s, n, u in ERROR_STATES):
            if name in errors.rms:
                row = (f"{label}: RMS / max", _rms_max(errors, name, unit))
                if forward_errors is not None and name in forward_errors.rms:
                    row += (_rms_max(forward_errors, name, unit),)
                rows.append(row)
    return rows


def _rms_max(errors: Errors, name: str, unit: str) -> str:
    return f"{errors.rms[name]:.4g} / {errors.peak[name]:.4g} {unit}"


def _table_html(rows, forward: bool) -> str:
    head = "<tr><th>figure</th><th>{}</th>{}</tr>".format(
        "smoothed" if forward else "value", "<th>forward</th>" if forward else "")
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row)
                   + ("<td></td>" * (1 + forward - (len(row) - 1))) + "</tr>" for row in rows)
    return f'<table id="summary">{head}{body}</table>'


# ----------------------------------------------------------------------------- the page

@dataclass
class Report:
    """What write_report wrote: the page's path and size (bytes), the summary rows, the two
    figures (plotly Figure objects: 'map', 'panels') and the panels' titles, top to bottom."""
    path: Path
    size: int
    summary: list
    figures: dict
    panel_titles: list


PAGE_STYLE = """body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;
margin:1em 1.5em;color:#222}h1{font-size:1.3em;margin:0 0 .3em}p.files{font-size:.85em;
color:#555;margin:.2em 0 .8em}table#summary{border-collapse:collapse;font-size:.9em;
margin-bottom:1em}table#summary td,table#summary th{border:1px solid #ccc;padding:2px 8px;
text-align:left}table#summary th{background:#f2f2f2}"""


def build_figures(data: Inputs, points: int = rp.MAX_POINTS, map_points: int = rp.MAP_POINTS):
    """The map and panels figures and the summary rows of `data` (read_inputs).

    Returns
    -------
    (figures, panel_titles, summary) : (dict, list of str, list of tuple)
    """
    sol = data.solution
    t0 = float(sol["time"][0])
    errors = forward_errors = None
    if data.truth is not None:
        errors = _aligned(sol, data, "solution", points)
        if data.forward is not None:
            forward_errors = _aligned(data.forward, data, "forward", points)
    panels = _sigma_panels(data, points)
    if errors is not None:
        panels += _error_panels(errors, forward_errors, t0)
    if data.quality is not None:
        panels += _innovation_panels(data.quality, t0, points)
    panels += _bias_panels(data, points)
    if not panels:
        raise InputError(f"{data.names['solution']}: nothing to draw (no sigma, bias or "
                         "innovation columns and no truth)")
    track = {"time": sol["time"], "lat": sol["lat"], "lon": sol["lon"],
             "sigma_h": horizontal_sigma(sol) if "pos_std_n" in sol and "pos_std_e" in sol
             else None}
    rejected = recoveries = None
    q = data.quality
    if q is not None:
        rejected = _fix_positions(q["time"][~_flag(q, "accepted")], data)
        rec = _flag(q, "recovery", np.zeros(q["time"].size, bool))
        recoveries = _fix_positions(q["time"][rec], data)
    figures = {
        "map": rp.map_figure(track, data.outages, truth=data.truth, forward=data.forward,
                             gnss=data.gnss, rejected=rejected, recoveries=recoveries,
                             points=min(map_points, points)),
        "panels": rp.panels_figure(panels, t0, data.outages),
    }
    return figures, [p.title for p in panels], summary_rows(data, errors, forward_errors)


def _aligned(table, data: Inputs, which: str, points: int) -> Errors:
    try:
        return truth_errors(table, data.truth, points)
    except InputError as exc:
        raise InputError(f"{data.names[which]} against {data.names['truth']}: {exc}") from None


MAP_TILE_NOTE = ("the map's background tiles could not be loaded (offline?): the track is "
                 "drawn on a blank background")
# plotly rejects the map's Plotly.newPlot promise with this message when the tile server fails
# (plotly.js src/plots/map/constants.js mapOnErrorMsg): handled on the page, any other error
# is thrown on
PLOTLY_MAP_ERROR = "Map error."


def _graph(div_id: str, fig, config: dict, height: int) -> str:
    """A plotly graph div and the script that draws it (Plotly.newPlot on the figure's JSON,
    numpy arrays as base64 typed arrays); the map's tile failures are shown as a note."""
    import json

    import plotly.io as pio

    data = pio.to_json(fig, validate=False, pretty=False).replace("</", "<\\/")
    catch = ".catch(tileFailure)" if div_id == "map" else ""
    return (f'<div id="{div_id}" class="plotly-graph-div" style="height:{height}px; '
            f'width:100%;"></div>\n<script type="text/javascript">(function () {{ '
            f"var fig = {data}; Plotly.newPlot({json.dumps(div_id)}, fig.data, fig.layout, "
            f"{json.dumps(config)}){catch}; }})();</script>")


def _tile_failure_script() -> str:
    """tileFailure(err): shows MAP_TILE_NOTE for plotly's map error (a tile server that cannot
    be reached) and throws every other error on; the same for a promise plotly itself leaves
    unhandled with that error (its map re-plots on resize)."""
    import json

    msg, note = json.dumps(PLOTLY_MAP_ERROR), json.dumps(MAP_TILE_NOTE)
    return ('<script type="text/javascript">function tileFailure(err) { '
            f"if (err && err.message === {msg}) {{ var note = document.getElementById('map-note'); "
            f"note.textContent = {note}; note.style.display = 'block'; return; }} throw err; }}\n"
            "window.addEventListener('unhandledrejection', function (event) { "
            f"if (event.reason && event.reason.message === {msg}) {{ event.preventDefault(); "
            "tileFailure(event.reason); } });</script>")


def page_html(figures: dict, summary: list, data: Inputs) -> str:
    """The page: plotly.js inline (plotly.offline.get_plotlyjs: no CDN), then the summary
    table, the map (div id 'map') and the panels (div id 'panels')."""
    from plotly.offline import get_plotlyjs

    config = {"displaylogo": False, "responsive": True}
    graphs = [_graph(div_id, figures[div_id], dict(config, scrollZoom=(div_id == "map")),
                     int(figures[div_id].layout.height)) for div_id in ("map", "panels")]
    name = html.escape(Path(str(data.names["solution"])).name)
    files = "; ".join(f"{html.escape(k)}: {html.escape(str(v))}"
                      for k, v in data.names.items() if v is not None)
    forward = data.forward is not None and any(len(r) > 2 for r in summary)
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f"<title>ins-gnss report: {name}</title>\n<style>{PAGE_STYLE}</style>\n"
            f'<script type="text/javascript">{get_plotlyjs()}</script>\n</head>\n'
            f"<body>\n<h1>ins-gnss report: {name}</h1>\n<p class=\"files\">{files}</p>\n"
            f"{_table_html(summary, forward)}\n"
            f'<p id="map-note" class="files" style="display:none"></p>\n'
            f"{_tile_failure_script()}\n"
            f"{graphs[0]}\n{graphs[1]}\n</body>\n</html>\n")


def write_report(solution_csv, output, truth_csv=None, gnss_csv=None, quality_csv=None,
                 forward_csv=None, outages=None, gap_factor: float = GAP_FACTOR,
                 max_points: int = rp.MAX_POINTS) -> Report:
    """Write the HTML report of a solution (module docstring).

    Parameters
    ----------
    solution_csv, truth_csv, gnss_csv, quality_csv, forward_csv : path or None
        The solution (smoothed, with forward_csv), the reference, the GNSS fixes, the run's
        NAME.gnss.csv, the forward run's solution.
    output : path
        The .html file; checked before anything is read (outputs.check_output_file), refused
        when it is one of the inputs, written through a temporary file and renamed.
    outages : str or list of (start, end) or None
        GNSS outages (absolute s); default from the gaps of gnss_csv (else of quality_csv).
    gap_factor : float
        An outage is a gap longer than this many median fix intervals.
    max_points : int
        Display budget per panel trace (report_panels.decimate), 100 to 100000.

    Returns
    -------
    Report
    """
    from .outputs import check_output_file, refuse_overwriting_inputs

    if not 100 <= int(max_points) <= 100_000:
        raise InputError(f"--max-points {max_points}: expected 100 to 100000")
    check_output_file(output, "-o")
    refuse_overwriting_inputs("-o", {"report": output}, {
        "solution": solution_csv, "truth": truth_csv, "GNSS": gnss_csv,
        "innovations": quality_csv, "forward": forward_csv})
    data = read_inputs(solution_csv, truth_csv, gnss_csv, quality_csv, forward_csv, outages,
                       gap_factor)
    figures, titles, summary = build_figures(data, int(max_points))
    text = page_html(figures, summary, data)
    with datafiles.atomic_output(output, binary=True) as fh:
        fh.write(text.encode("utf-8"))
    path = Path(output)
    return Report(path=path, size=path.stat().st_size, summary=summary, figures=figures,
                  panel_titles=titles)
