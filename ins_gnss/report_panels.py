"""The plotly figures of `ins-gnss report` (report.py reads the files and writes the page).

Two figures, each a plotly graph div of the page:

* the map (`map_figure`): plotly's scattermap traces on OpenStreetMap tiles (the only thing
  the page loads from the network; offline the track is drawn on a blank background). The
  solution's track coloured by its horizontal 1-sigma sqrt(pos_std_n^2 + pos_std_e^2) (m, the
  colour scale in log10), the truth and the forward solution as lines, the GNSS fixes (hidden
  until clicked in the legend), the track inside GNSS outages, the rejected fixes and the
  recoveries (a fix applied after P was widened by hand) as traces of their own.
* the panels (`panels_figure`): stacked subplots sharing one time axis, seconds since the
  solution's first epoch t0 (named on the axis): position, velocity and attitude 1-sigma (log
  scale; the forward solution's dashed), with a truth the errors (solution - truth, evaluate's
  units: m, m/s, deg) inside the filter's +-3 sigma band, the GNSS innovations (m, m/s) per
  kind with +-sqrt(S) when the innovation file has S, and the gyro (deg/h) and accelerometer
  (mg) bias estimates with +-3 sigma. GNSS outages are shaded grey across every panel.

Display only is decimated (`decimate`): each trace keeps at most `max_points` points, the
minimum and maximum of each of max_points / 2 equal buckets of samples (NaN ignored), so every
peak of an error or a sigma stays where it is. Figures quoted in titles and in the summary are
computed by report.py on every sample.
"""
from __future__ import annotations

import math

import numpy as np

from .decimation import extreme_indices

MAX_POINTS = 4000                 # points per panel trace (display only)
MAP_POINTS = 3000                 # points of the map's track
ROW_HEIGHT = 190                  # px per panel
AXIS_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c")       # n/x, e/y, d/z
FORWARD_DASH = "dash"
OUTAGE_FILL = "rgba(128, 128, 128, 0.22)"
MAX_OUTAGE_SHAPES = 500           # shaded spans drawn at most (the summary counts all)
TRACE_TYPE = "scatter"          # SVG: scattergl is slower in a software-GL browser


def decimate(*curves, points: int = MAX_POINTS) -> np.ndarray:
    """Sorted indices that keep every curve's extremes: for each of the m curves (n,) the
    index of its minimum and of its maximum in each of points // (2 m) equal buckets (NaN
    ignored), the union over the curves, plus the first and last sample: at most points + 2
    indices. All indices when n <= points.

    Parameters
    ----------
    *curves : array_like, each (n,)
        The values whose extremes must survive.
    points : int
        The budget of the union (a trace drawn from these indices has at most points + 2).

    Returns
    -------
    numpy.ndarray of int
        Indices into the curves, increasing.
    """
    if len(curves[0]) <= points:
        return np.arange(len(curves[0]))
    return extreme_indices(curves, points // (2 * len(curves)))


def _f32(a):
    """Display arrays as float32: half the page's size (0.4 ms resolution over an hour)."""
    return np.asarray(a, dtype=np.float32)


def _go():
    import plotly.graph_objects as go

    return go


# ----------------------------------------------------------------------------- the map

def _zoom(lat, lon) -> float:
    """A web-map zoom level that fits the box of lat/lon (deg): 360 deg / 2^zoom per 512 px."""
    lat_span = float(np.nanmax(lat) - np.nanmin(lat))
    lon_span = (float(np.nanmax(lon) - np.nanmin(lon))
                * math.cos(math.radians(float(np.nanmean(lat)))))
    span = max(lat_span, lon_span, 1e-5)
    return float(np.clip(math.log2(360.0 / span) - 0.9, 1.0, 19.0))


def _log_ticks(lo: float, hi: float):
    """Colour-bar ticks of a log10 scale from 10^lo to 10^hi: decades, or 1, 2, 5 per decade, or
    finer steps when that gives fewer than three ticks; at most seven."""
    for mantissas in ((1,), (1, 2, 5), (1, 1.5, 2, 3, 4, 5, 6, 8), tuple(range(10, 100))):
        vals = [m * 10.0 ** d for d in range(int(math.floor(lo)) - 2, int(math.ceil(hi)) + 1)
                for m in mantissas]
        vals = [float(f"{v:.3g}") for v in vals if lo - 1e-9 <= math.log10(v) <= hi + 1e-9]
        if len(vals) >= 3:
            break
    vals = (vals or [10 ** lo])[::max(1, math.ceil(len(vals) / 7))]       # 7 ticks at most
    return [math.log10(v) for v in vals], [f"{v:g}" for v in vals]


def map_figure(track: dict, outages=(), truth=None, forward=None, gnss=None, rejected=None,
               recoveries=None, points: int = MAP_POINTS):
    """The map: the solution's track coloured by horizontal sigma, and the legend traces.

    Parameters
    ----------
    track : dict
        time (s), lat, lon (deg) and sigma_h (m, or None) of every solution epoch.
    outages : list of (start, end)
        GNSS outages, absolute times (s): the track inside each gets a red band under it.
    truth, forward, gnss : dict or None
        time, lat, lon (deg) of the truth, the forward solution, the GNSS fixes.
    rejected, recoveries : dict or None
        lat, lon (deg) and time (s) of the rejected fixes and of the recoveries (None: no
        innovation file, no trace).
    points : int
        The track's display budget.

    Returns
    -------
    plotly.graph_objects.Figure
    """
    go = _go()
    fig = go.Figure()
    lat, lon, t = track["lat"], track["lon"], track["time"]
    sigma = track.get("sigma_h")
    for name, other, colour, width in (("truth", truth, "#333333", 4), ("forward", forward,
                                                                       "#ff7f0e", 2)):
        if other is not None:
            k = decimate(other["lat"], other["lon"], points=points)
            fig.add_trace(go.Scattermap(lat=other["lat"][k], lon=other["lon"][k], mode="lines",
                                        name=name, line=dict(color=colour, width=width),
                                        opacity=0.6, hoverinfo="skip"))
    if gnss is not None:
        k = decimate(gnss["lat"], gnss["lon"], points=points)
        fig.add_trace(go.Scattermap(lat=gnss["lat"][k], lon=gnss["lon"][k], mode="markers",
                                    name=f"GNSS fixes ({gnss['lat'].size})",
                                    marker=dict(size=4, color="#2ca02c"), visible="legendonly",
                                    customdata=_f32(gnss["time"][k] - t[0]),
                                    hovertemplate="fix at t0+%{customdata:.2f} s<extra></extra>"))
    # under the track: a red band around the coloured points, whose sigma still shows
    if outages:
        la, lo_, total = [], [], 0.0
        for start, end in outages:
            m = np.flatnonzero((t >= start) & (t <= end))
            total += end - start
            if m.size:
                sub = m[decimate(lat[m], lon[m], points=max(8, points // (2 * len(outages))))]
                la += [lat[sub], [np.nan]]
                lo_ += [lon[sub], [np.nan]]
        fig.add_trace(go.Scattermap(
            lat=np.concatenate(la) if la else [], lon=np.concatenate(lo_) if lo_ else [],
            mode="lines", line=dict(color="#d62728", width=11), opacity=0.75, hoverinfo="skip",
            name=f"GNSS outages ({len(outages)}, {total:.1f} s)"))
    k = decimate(sigma if sigma is not None else lat, lat, lon, points=points)
    marker = dict(size=6, color="#1f77b4")
    name = "solution"
    if sigma is not None:
        s = np.log10(np.maximum(sigma[k], 1e-4))
        lo, hi = float(np.min(s)), float(np.max(s))
        hi = hi if hi > lo else lo + 1.0
        tickvals, ticktext = _log_ticks(lo, hi)
        marker = dict(size=6, color=_f32(s), colorscale="Turbo", cmin=lo, cmax=hi,
                      colorbar=dict(title=dict(text="horizontal σ (m)"), tickvals=tickvals,
                                    ticktext=ticktext, x=1.0, len=0.8))
        name = "solution (colour: horizontal σ)"
        custom = np.column_stack([t[k] - t[0], sigma[k]]).astype(np.float32)
        hover = "t0+%{customdata[0]:.2f} s<br>σh %{customdata[1]:.3g} m<extra></extra>"
    else:
        custom = _f32(t[k] - t[0])
        hover = "t0+%{customdata:.2f} s<extra></extra>"
    fig.add_trace(go.Scattermap(lat=lat[k], lon=lon[k], mode="markers", name=name,
                                marker=marker, customdata=custom, hovertemplate=hover))
    for what, one, fixes, colour, size in (("rejected fixes", "rejected fix", rejected,
                                            "#000000", 10),
                                           ("recoveries", "recovery", recoveries, "#e377c2", 13)):
        if fixes is None:
            continue
        fig.add_trace(go.Scattermap(
            lat=fixes["lat"], lon=fixes["lon"], mode="markers",
            name=f"{what} ({fixes['lat'].size})",
            marker=dict(size=size, color=colour), customdata=_f32(fixes["time"] - t[0]),
            hovertemplate=one + " at t0+%{customdata:.2f} s<extra></extra>"))
    fig.add_trace(go.Scattermap(lat=lat[:1], lon=lon[:1], mode="markers", name="start",
                                marker=dict(size=12, color="#000000"), hoverinfo="skip"))
    fig.update_layout(
        map=dict(style="open-street-map", center=dict(lat=float(np.mean(lat[k])),
                                                      lon=float(np.mean(lon[k]))),
                 zoom=_zoom(lat[k], lon[k])),
        height=560, margin=dict(l=0, r=0, t=30, b=0),
        legend=dict(x=0.01, y=0.99, bgcolor="rgba(255,255,255,0.85)"),
        title=dict(text="track (map tiles © OpenStreetMap contributors)", x=0.01, y=0.99,
                   font=dict(size=13)))
    return fig


# ----------------------------------------------------------------------------- the panels

class Panel:
    """One row of the panels figure: a title, a y-axis label, its traces (plotly trace dicts
    without axes) and whether its y axis is logarithmic."""

    def __init__(self, title: str, ylabel: str, log: bool = False):
        self.title, self.ylabel, self.log, self.traces = title, ylabel, log, []

    def line(self, t, y, name, colour, dash=None, width=1.3, **extra):
        self.traces.append(dict(type=TRACE_TYPE, x=_f32(t), y=_f32(y), mode="lines", name=name,
                                line=dict(color=colour, dash=dash, width=width), **extra))

    def band(self, t, lower, upper, name, colour):
        """A +-3 sigma band: the lower edge, then the upper filled down to it."""
        rgba = _rgba(colour, 0.16)
        self.traces.append(dict(type=TRACE_TYPE, x=_f32(t), y=_f32(lower), mode="lines",
                                line=dict(width=0, color=rgba), showlegend=False,
                                hoverinfo="skip", name=name))
        self.traces.append(dict(type=TRACE_TYPE, x=_f32(t), y=_f32(upper), mode="lines",
                                line=dict(width=0, color=rgba), fill="tonexty", fillcolor=rgba,
                                name=name, hoverinfo="skip"))

    def markers(self, t, y, name, colour, symbol="circle", size=4):
        self.traces.append(dict(type=TRACE_TYPE, x=_f32(t), y=_f32(y), mode="markers", name=name,
                                marker=dict(color=colour, symbol=symbol, size=size)))


def _rgba(colour: str, alpha: float) -> str:
    r, g, b = (int(colour[i:i + 2], 16) for i in (1, 3, 5))
    return f"rgba({r}, {g}, {b}, {alpha})"


def panels_figure(panels: list, t0: float, outages=()):
    """Stack `panels` (Panel) as subplots sharing one time axis (s since t0), each with its
    own legend at its right; GNSS outages shaded grey across all of them.

    Parameters
    ----------
    panels : list of Panel
        Rows, top to bottom; their traces' x are seconds since t0.
    t0 : float
        The time origin (s, the solution's first epoch), named on the time axis.
    outages : list of (start, end)
        Absolute times (s).

    Returns
    -------
    plotly.graph_objects.Figure
    """
    from plotly.subplots import make_subplots

    rows = len(panels)
    height = ROW_HEIGHT * rows + 110
    fig = make_subplots(rows=rows, cols=1, shared_xaxes=True,
                        vertical_spacing=min(0.08, 48.0 / height),
                        subplot_titles=[p.title for p in panels])
    for r, panel in enumerate(panels, start=1):
        legend = "legend" if r == 1 else f"legend{r}"
        for trace in panel.traces:
            fig.add_trace(dict(trace, legend=legend), row=r, col=1)
        axis = fig.layout["yaxis" if r == 1 else f"yaxis{r}"]
        axis.update(title=dict(text=panel.ylabel, font=dict(size=11)),
                    type="log" if panel.log else "linear", exponentformat="power")
        top = axis.domain[1]
        fig.layout[legend] = dict(y=top, yanchor="top", x=1.01, xanchor="left",
                                  font=dict(size=10), tracegroupgap=2, traceorder="normal")
    shapes = [dict(type="rect", xref="x", yref="paper", x0=start - t0, x1=end - t0, y0=0, y1=1,
                   fillcolor=OUTAGE_FILL, line=dict(width=0), layer="below")
              for start, end in list(outages)[:MAX_OUTAGE_SHAPES]]
    fig.update_layout(height=height, margin=dict(l=70, r=170, t=40, b=50), shapes=shapes,
                      hovermode="x unified", template="plotly_white")
    fig.update_annotations(font_size=12)
    fig.update_xaxes(showspikes=True, spikemode="across", spikethickness=1)
    fig.update_xaxes(title_text=f"time since t0 = {t0:.3f} s (s)"
                     + ("; GNSS outages shaded grey" if outages else ""), row=rows, col=1)
    return fig
