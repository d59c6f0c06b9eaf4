"""`ins-gnss tune`: a config's noise figures fitted to the log's own GNSS innovations by maximum
likelihood, and written back into the config.

For a Gaussian filter the innovations dz_k of the fixes, with their predicted covariances
S_k = H_k P_k^- H_k^T + R_k, are independent given the model, and the log-likelihood of the
fixes given the figures theta is the prediction-error decomposition (Schweppe 1965, Mehra 1970)

    log L(theta) = -1/2 sum_k (dz_k^T S_k^-1 dz_k + log det S_k + m_k log 2 pi)     (nats)

over every GNSS update k of a run (m_k its rows: 3 position and 3 velocity; dz in m and m/s),
read from the Navigator's epoch-log "update" events (P before the update, H, R and dz), as
scripts/innovation_likelihood.py does. No reference trajectory enters: only the log's fixes
and IMU.

The fit runs the filter with [gnss] adaptive_noise = false and gate_probability = 1: the figures
as given and every fix used (the adaptive scales would absorb the mis-tuning the fit must find,
the gate would drop the fixes that show it). It is a coordinate ascent: each figure in turn by
golden-section search, over log10 of its value (correlated_fraction and time_offset: over the
value), in a bracket around the current value, the others held; PASSES passes, the second in a
narrower bracket, and it stops early when a pass gains under STOP_GAIN nats. A figure leaves its
given value only when log L gains at least MIN_GAIN = 1.92 nats, the likelihood-ratio test's 95
% level for one figure: a likelihood that cannot tell (a figure the log does not show) leaves it
as it was, where a search over a flat likelihood would wander; once moved, it moves again for
REFINE_GAIN. At the end each moved figure whose gain (below) is under MIN_GAIN, a move the
figures found after it no longer support, is put back. Every candidate value is rounded as it
will be written (3 significant digits; 0.01 for the fraction, 1 ms for the offset) before it is
run, so what is written is what was scored. The runs are ~0.2 s for a 6-minute 100 Hz log
(compiled kernels): the default search makes at most ~200 of them.

What is reported for each figure: its gain, log L at the end minus log L with that figure
alone put back to its old value (nats), and its profile, how much log L drops with that figure
alone at x0.5 and x2 (time_offset: -+10 ms; correlated_fraction: -+0.1): a drop of a few nats
or more on both sides pins the figure; under PROFILE_SILENT on a side the log cannot tell
values that way (the figure is then only as good as where it started).

The terms are summed over the fixes of the first run (their times): a candidate whose run lacks
one (a time offset that moves the start) is scored by its mean term in its place, so that every
candidate is scored on the same fixes.
"""
from __future__ import annotations

import copy
import math
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import error_model as em
from . import datafiles, pipeline, plausibility, toml_edit
from . import outputs as out_files
from .config import _SCHEMA, load_config, parse_config
from .errors import InputError

if sys.version_info >= (3, 11):
    import tomllib
else:                                            # pragma: no cover - Python 3.10
    import tomli as tomllib

FIT_SETTINGS = {"gnss": {"adaptive_noise": False, "gate_probability": 1.0}}
MIN_GAIN = 1.92                # nats a figure's move must gain: the likelihood-ratio test's 95 %
                               # level for one figure (chi-square(1) 0.95 quantile 3.84, / 2)
REFINE_GAIN = 0.1              # nats a figure already moved must gain to move again
STOP_GAIN = 1.0                # nats: a pass gaining less ends the fit
PROFILE_SILENT = 0.5           # nats: a profile side dropping less cannot tell values that way
PASSES = 2
CORRELATION_TIME_TRIAL = 10.0  # s: correlation_time tried with the fraction when it is 0
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
KINDS = (("position", em.POS), ("velocity", em.VEL))


@dataclass(frozen=True)
class Figure:
    """A config figure the fit can move: its key, unit, how it is searched (log: over log10 of
    the value, else over the value), each pass's bracket half-width and final bracket width (in
    decades, or the unit), the range it keeps to and how it is rounded (digits: significant
    digits; step: a multiple of step)."""
    section: str
    key: str
    unit: str
    log: bool
    span: tuple
    tolerance: tuple
    low: float
    high: float
    digits: int = 3
    step: float = 0.0
    ends: bool = False            # also try the range's ends (a share may be exactly 0)
    profile: float = 2.0          # the profile's neighbours: value x/ this (log), value -+ this

    @property
    def name(self) -> str:
        return f"[{self.section}] {self.key}"


def _noise(section, key, unit, low, high):
    return Figure(section, key, unit, True, (1.5, 0.3), (0.15, 0.05), low, high)


FIGURES = {f.key: f for f in (
    _noise("gnss", "sigma_scale", "x", 1e-3, 1e3),
    _noise("imu", "gyro_bias_std", "deg/h", 1e-4, 3.6e5),
    _noise("imu", "accel_bias_std", "mg", 1e-5, 2e3),
    _noise("imu", "gyro_arw", "deg/sqrt(h)", 1e-5, 600.0),
    _noise("imu", "accel_vrw", "m/s/sqrt(h)", 1e-6, 600.0),
    _noise("imu", "gyro_bias_instability", "deg/h", 1e-4, 3.6e5),
    _noise("imu", "accel_bias_instability", "mg", 1e-5, 2e3),
    Figure("gnss", "correlated_fraction", "-", False, (1.0, 0.2), (0.05, 0.02), 0.0, 0.95,
           step=0.01, ends=True, profile=0.1),
    Figure("gnss", "correlation_time", "s", True, (1.0, 0.3), (0.15, 0.05), 0.5, 3600.0),
    Figure("imu", "time_offset", "s", False, (0.5, 0.03), (0.01, 0.003), -10.0, 10.0,
           step=0.001, profile=0.01),
)}
DEFAULT_KEYS = tuple(FIGURES)        # the order of the coordinate ascent


class InnovationTerms:
    """Epoch-log hook (Navigator epoch_log): the log-likelihood terms of each "update" event's
    GNSS rows, told apart by H (a position row is a unit row in the position columns, a velocity
    row one in the velocity columns; rows of other aids are left out).

    joint: [(time s, term nats, rows)] with term = -1/2 (dz^T S^-1 dz + log det S + m log 2 pi)
    of the update's GNSS rows together (S = H P^- H^T + R their block); with by_kind also
    terms[kind]: [(NIS, log det S, rows)] of each kind's own block (its marginal at that epoch;
    scripts/innovation_likelihood.py) and innovations[kind]: [(time s, dz of its rows)] (m, m/s,
    ins-gnss diagnose's autocorrelations)."""

    def __init__(self, by_kind=True):
        self.by_kind = by_kind
        self.terms = {kind: [] for kind, _ in KINDS}
        self.innovations = {kind: [] for kind, _ in KINDS}
        self.joint = []

    def __call__(self, event):
        if event["type"] != "update":
            return
        H, dz = event["H"], np.asarray(event["dz"], float)
        picked = []
        for kind, columns in KINDS:
            block = H[:, columns]
            rows = np.flatnonzero((np.count_nonzero(block, axis=1) == 1)
                                  & (block.sum(axis=1) == 1.0))
            if rows.size:
                picked.append((kind, rows))
        if not picked:
            return
        rows = np.concatenate([r for _, r in picked])
        H_g = H[rows]
        S = H_g @ event["P_prior"] @ H_g.T + event["R"][np.ix_(rows, rows)]
        d = dz[rows]
        if self.by_kind:
            offset = 0
            for kind, r in picked:
                k = slice(offset, offset + r.size)
                S_k, d_k = S[k, k], d[k]
                self.terms[kind].append((float(d_k @ np.linalg.solve(S_k, d_k)),
                                         float(np.linalg.slogdet(S_k)[1]), r.size))
                self.innovations[kind].append((float(event.get("time", math.nan)),
                                               np.array(d_k, float)))
                offset += r.size
        sign, logdet = np.linalg.slogdet(S)
        term = -math.inf
        if sign > 0:
            term = -0.5 * (float(d @ np.linalg.solve(S, d)) + logdet
                           + rows.size * math.log(2.0 * math.pi))
        self.joint.append((float(event.get("time", math.nan)), term, rows.size))

    def kind_figures(self) -> dict:
        """{kind: (fixes, log L (nats), median NIS/dof, mean NIS/dof)} of each kind's own terms
        (by_kind): log L = -1/2 sum (NIS + log det S + m log 2 pi) over that kind's blocks;
        kinds without a term are left out."""
        out = {}
        for kind, terms in self.terms.items():
            if not terms:
                continue
            nis, logdet, dof = (np.array(c, float) for c in zip(*terms))
            log_l = -0.5 * float(np.sum(nis + logdet + dof * math.log(2.0 * math.pi)))
            out[kind] = (len(terms), log_l, float(np.median(nis / dof)),
                         float(np.mean(nis / dof)))
        return out


@dataclass
class Line:
    """One figure's search in one pass: the values tried and their log L (nats)."""
    values: list = field(default_factory=list)
    log_l: list = field(default_factory=list)


@dataclass
class TuneResult:
    """What `tune` found: old and new value of each figure searched (a figure not searched has
    its reason in notes), its gain and profile (nats, module docstring; profile: (drop at the
    lower neighbour, at the upper) or None for a side outside the figure's range), log L
    before and after (nats), fixes, runs and seconds."""
    keys: list
    old: dict
    new: dict
    gain: dict
    profile: dict
    notes: dict
    log_l_start: float
    log_l_end: float
    fixes: int
    runs: int
    seconds: float
    sigma_columns: bool = True        # the fixes' sigmas come from the GNSS file (any of them)


def figure_value(document: dict, figure: Figure) -> float:
    """The figure's value in a config document, its schema default where absent."""
    default = _SCHEMA[figure.section][figure.key]
    return float(document.get(figure.section, {}).get(figure.key, default))


def rounded(figure: Figure, value: float) -> float:
    """The value as it is written: 3 significant digits, or a multiple of figure.step."""
    if figure.step:
        return float(f"{round(value / figure.step) * figure.step:.6g}")
    return float(f"{value:.{figure.digits}g}") if value != 0.0 else 0.0


def parse_keys(items) -> list:
    """--keys: names (`gyro_arw`, `imu.gyro_arw` or `[imu] gyro_arw`; spaces or commas between)
    -> the keys in the fit's order; InputError naming an unknown one."""
    if not items:
        return list(DEFAULT_KEYS)
    wanted = []
    text = re.sub(r"\[\s*(\w+)\s*\]\s*", r"\1.", " ".join(items))     # [imu] key -> imu.key
    for item in text.replace(",", " ").split():
        section, _, key = item.rpartition(".")
        figure = FIGURES.get(key)
        if figure is None or section not in ("", figure.section):
            raise InputError(f"--keys: {item!r} is not a figure tune fits (known: "
                             f"{', '.join(f.name for f in FIGURES.values())})")
        wanted.append(key)
    return [k for k in DEFAULT_KEYS if k in wanted]


class Fit:
    """The coordinate ascent of the module docstring on one log (datafiles.ImuData, datafiles.GnssData) from a
    config document; `progress` a progress.Bar (or None). With by_kind, each run's hook (an
    InnovationTerms with its per-kind terms) is kept in hooks, by the run's cache key."""

    def __init__(self, document, imu, gnss, keys, source="config", progress=None,
                 by_kind=False):
        self.document, self.imu, self.gnss, self.source = document, imu, gnss, source
        self.by_kind = by_kind
        self.hooks = {}
        self.keys = list(keys)
        self.values = {k: figure_value(document, FIGURES[k]) for k in FIGURES}
        self.cache = {}
        self.reference = None            # the first run's fix times (us)
        self.runs = 0
        self.progress = progress

    def config_document(self, values) -> dict:
        """The document a candidate is run with: the figures' values and FIT_SETTINGS."""
        doc = copy.deepcopy(self.document)
        for key, value in values.items():
            figure = FIGURES[key]
            doc.setdefault(figure.section, {})[figure.key] = value
        for section, settings in FIT_SETTINGS.items():
            doc.setdefault(section, {}).update(settings)
        return doc

    def log_likelihood(self, values, strict=False) -> float:
        """log L (nats) of a run with `values`, over the reference fixes; -inf for a candidate
        the filter cannot run (strict: raise instead)."""
        key = tuple(sorted(values.items()))
        if key in self.cache:
            return self.cache[key]
        hook = InnovationTerms(by_kind=self.by_kind)
        try:
            config = parse_config(self.config_document(values), self.source)
            pipeline.navigate(config, self.imu, self.gnss, epoch_log=hook)
        except (InputError, np.linalg.LinAlgError, FloatingPointError):
            if strict:
                raise
            hook = InnovationTerms(by_kind=self.by_kind)
        self.runs += 1
        if self.by_kind:
            self.hooks[key] = hook
        if self.progress is not None:
            self.progress(1)
        times = np.array([round(t * 1e6) for t, _, _ in hook.joint], np.int64)
        terms = np.array([v for _, v, _ in hook.joint])
        if self.reference is None:
            if times.size == 0:
                raise InputError(f"{self.gnss.path}: no GNSS fix was applied in the run: "
                                 "nothing to fit")
            self.reference = times
        mine = np.isin(times, self.reference)
        if not mine.any() or not np.all(np.isfinite(terms[mine])):
            log_l = -math.inf
        else:
            log_l = float(terms[mine].sum()
                          + (self.reference.size - np.count_nonzero(mine)) * terms[mine].mean())
        self.cache[key] = log_l
        return log_l

    def hook(self, values) -> InnovationTerms:
        """The hook of the run with `values` (by_kind only), run first if it was not."""
        self.log_likelihood(values)
        return self.hooks[tuple(sorted(values.items()))]

    def kinds(self, values) -> dict:
        """The per-kind figures (InnovationTerms.kind_figures) of the run with `values`, run
        first if it was not (by_kind only)."""
        return self.hook(values).kind_figures()

    def _candidate(self, key, value):
        values = dict(self.values, **{key: value})
        if key == "correlated_fraction" and value > 0.0 and values["correlation_time"] <= 0.0:
            values["correlation_time"] = CORRELATION_TIME_TRIAL
        return values

    def _search(self, key, span, tolerance) -> Line:
        """Golden-section search of one figure in a bracket of +-span around its value."""
        figure = FIGURES[key]
        line = Line()

        def f(u):
            value = rounded(figure, 10.0 ** u if figure.log else u)
            value = min(max(value, figure.low), figure.high)
            log_l = self.log_likelihood(self._candidate(key, value))
            line.values.append(value)
            line.log_l.append(log_l)
            return log_l

        value = self.values[key]
        if figure.log:
            centre = math.log10(value if value > 0 else _SCHEMA[figure.section][figure.key])
            lo_limit, hi_limit = math.log10(figure.low), math.log10(figure.high)
        else:
            centre, lo_limit, hi_limit = value, figure.low, figure.high
        a, b = max(centre - span, lo_limit), min(centre + span, hi_limit)
        c, d = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
        fc, fd = f(c), f(d)
        while b - a > tolerance:
            if fc >= fd:
                b, d, fd = d, c, fc
                c = b - _GOLDEN * (b - a)
                fc = f(c)
            else:
                a, c, fc = c, d, fd
                d = a + _GOLDEN * (b - a)
                fd = f(d)
        if figure.ends:                     # the bracket's ends (a share may be exactly 0)
            f(max(centre - span, lo_limit))
            f(min(centre + span, hi_limit))
        return line

    def gain(self, key, old) -> float:
        """log L (nats) at the end minus log L with `key` alone at its old value."""
        if self.values[key] == old:
            return 0.0
        values = dict(self.values, **{key: old})
        return self.log_likelihood(self.values) - self.log_likelihood(values)

    def revert_losses(self, old) -> None:
        """Put back, one at a time (the least supported first), each moved figure whose gain is
        below MIN_GAIN at the end: a move the figures found after it no longer support."""
        while True:
            losses = [(g, k) for k, g in ((k, self.gain(k, old[k])) for k in self.keys)
                      if g < MIN_GAIN and self.values[k] != old[k]]
            if not losses:
                if self.values["correlated_fraction"] <= 0.0:     # the time does nothing then
                    self.values["correlation_time"] = old["correlation_time"]
                return
            self.values = dict(self.values, **{min(losses)[1]: old[min(losses)[1]]})

    def profile(self, key):
        """(drop at the lower neighbour, at the upper) of log L (nats) with `key` alone moved
        (Figure.profile); None for a side outside the figure's range."""
        figure = FIGURES[key]
        value = self.values[key]
        best = self.log_likelihood(self.values)
        if figure.log:
            sides = (value / figure.profile, value * figure.profile) if value > 0 else (None, None)
        else:
            sides = (value - figure.profile, value + figure.profile)
        out = []
        for side in sides:
            if side is None or not figure.low <= side <= figure.high:
                out.append(None)
                continue
            out.append(best - self.log_likelihood(self._candidate(key, rounded(figure, side))))
        return tuple(out)

    def planned_runs(self, passes) -> int:
        """Runs the search makes at most (the bar's total): per figure and pass the golden
        section's evaluations, 2 + ceil(log(tolerance / width) / log(0.618)), and the first."""
        total = 1
        for p in range(passes):
            for key in self.keys:
                figure = FIGURES[key]
                i = min(p, len(figure.span) - 1)
                width = 2.0 * figure.span[i]
                total += 2 + max(0, math.ceil(math.log(figure.tolerance[i] / width)
                                              / math.log(_GOLDEN))) + (2 if figure.ends else 0)
        return total + 3 * len(self.keys)            # gains and profiles

    def run(self, passes=PASSES, stage=None):
        """The ascent; returns (log L at the start, at the end)."""
        start = best = self.log_likelihood(self.values, strict=True)
        given = dict(self.values)
        for p in range(passes):
            before = best
            for key in self.keys:
                figure = FIGURES[key]
                if key == "correlation_time" and self.values["correlated_fraction"] <= 0.0:
                    continue                         # no correlated part: the time does nothing
                if stage is not None:
                    stage(f"pass {p + 1}/{passes}: {figure.name}, log L {best:.1f}")
                i = min(p, len(figure.span) - 1)
                line = self._search(key, figure.span[i], figure.tolerance[i])
                k = int(np.argmax(line.log_l))
                needed = MIN_GAIN if self.values[key] == given[key] else REFINE_GAIN
                if line.log_l[k] >= best + needed:
                    self.values = self._candidate(key, line.values[k])
                    best = line.log_l[k]
            if best - before < STOP_GAIN:
                break
        return start, best


def sigma_from_file(config, gnss: datafiles.GnssData) -> bool:
    """Whether any sigma the run uses comes from the GNSS file (else all are [gnss] sigma_*)."""
    velocity = gnss.vel_ned is not None and config.gnss.use_velocity
    return gnss.sigma_ned is not None or (velocity and gnss.sigma_vel is not None)


def tune(document, imu, gnss, keys=DEFAULT_KEYS, passes=PASSES, source="config",
         progress=None) -> TuneResult:
    """Fit the figures `keys` (FIGURES) of a config document on a log (module docstring)."""
    started = time.perf_counter()
    config = parse_config(document, source)
    fit = Fit(document, imu, gnss, keys, source, progress)
    if progress is not None:
        progress.total = fit.planned_runs(passes)
    old = {k: figure_value(document, FIGURES[k]) for k in FIGURES}
    start, end = fit.run(passes, None if progress is None else progress.stage)
    if progress is not None:                 # the search's runs are done: what is left
        progress.total = fit.runs + 3 * len(keys) + 1
        progress.stage("gains and profiles")
    fit.revert_losses(old)
    end = fit.log_likelihood(fit.values)
    notes = {}
    keys_out = list(keys)
    moved = fit.values["correlation_time"] != old["correlation_time"]
    if "correlation_time" in keys and fit.values["correlated_fraction"] <= 0.0 and not moved:
        notes["correlation_time"] = "not fitted: correlated_fraction = 0 (white fixes)"
    elif moved and "correlation_time" not in keys:
        keys_out.append("correlation_time")      # set with the fraction it came with
        notes["correlation_time"] = f"set with correlated_fraction ({CORRELATION_TIME_TRIAL:g} s)"
    gain = {k: fit.gain(k, old[k]) for k in keys_out}
    profile = {k: None if k in notes and fit.values[k] == old[k] else fit.profile(k)
               for k in keys_out}
    return TuneResult(keys_out, old, dict(fit.values), gain, profile, notes, start, end,
                      len(fit.reference), fit.runs, time.perf_counter() - started,
                      sigma_from_file(config, gnss))


def _text(value) -> str:
    return f"{value:.6g}"


def changes(result: TuneResult, document: dict) -> dict:
    """{(section, key): (value, comment)} to write: each figure searched, with its old value, new
    value and gain; the sigma scale as [gnss] sigma_scale when the file gives sigmas, else as
    sigma_horizontal, sigma_vertical and sigma_velocity times the factor."""
    out = {}
    kept = f"(no value tried gains {MIN_GAIN:g} nats)"
    for key in result.keys:
        figure = FIGURES[key]
        old, new = result.old[key], result.new[key]
        if key in result.notes and old == new:
            continue
        gain = result.gain.get(key, 0.0)
        if new != old:
            comment = f"ins-gnss tune: {_text(old)} -> {_text(new)}, log L +{gain:.1f} nats"
        else:
            comment = f"ins-gnss tune: kept {_text(old)} {kept}"
        if key == "sigma_scale" and not result.sigma_columns:
            ratio = new / old
            for name in ("sigma_horizontal", "sigma_vertical", "sigma_velocity"):
                was = float(document.get("gnss", {}).get(name, _SCHEMA["gnss"][name]))
                now = float(f"{was * ratio:.3g}")
                text = (f"ins-gnss tune: {_text(was)} -> {_text(now)} (fixes' sigmas x"
                        f"{_text(ratio)}), log L +{gain:.1f} nats" if new != old else
                        f"ins-gnss tune: kept {_text(was)} {kept}")
                out[("gnss", name)] = (now, text)
            continue
        if key in result.notes:
            comment += f"; {result.notes[key]}"
        out[(figure.section, figure.key)] = (new, comment)
    return out


def profile_text(figure: Figure, drops) -> str:
    """'x0.5: 12.3, x2: 0.1 (cannot tell higher)'-style text of a profile (Fit.profile)."""
    if drops is None:
        return ""
    names = ((f"x{1 / figure.profile:g}", f"x{figure.profile:g}") if figure.log
             else (f"-{figure.profile:g}", f"+{figure.profile:g}"))
    cells = [f"{n}: {'-' if d is None else f'{d:.1f}'}" for n, d in zip(names, drops)]
    silent = [w for w, d in zip(("lower", "higher"), drops)
              if d is not None and d < PROFILE_SILENT]
    return ", ".join(cells) + (f" (cannot tell {' or '.join(silent)})" if silent else "")


def format_table(result: TuneResult, output=None) -> str:
    """The old-against-new table `tune` prints."""
    head = (f"ins-gnss tune: log-likelihood of {result.fixes} fixes' innovations "
            f"{result.log_l_start:.1f} -> {result.log_l_end:.1f} nats "
            f"({result.log_l_end - result.log_l_start:+.1f}) in {result.runs} runs "
            f"({result.seconds:.0f} s)")
    rows = [head, f"  {'figure':30s} {'unit':12s} {'old':>10s} {'new':>10s} {'new/old':>8s} "
                  f"{'gain':>8s}  log L drop at the neighbours (nats)"]
    for key in result.keys:
        figure = FIGURES[key]
        old, new = result.old[key], result.new[key]
        ratio = "" if old == 0 or figure.step else f"{new / old:.3g}"
        span = profile_text(figure, result.profile.get(key))
        if key in result.notes:
            span = result.notes[key]
        rows.append(f"  {figure.name:30s} {figure.unit:12s} {_text(old):>10s} {_text(new):>10s} "
                    f"{ratio:>8s} {result.gain.get(key, 0.0):>+8.1f}  {span}")
    if "sigma_scale" in result.keys and not result.sigma_columns:
        rows.append("  (the fixes carry no sigma columns: the scale is written as [gnss] "
                    "sigma_horizontal, sigma_vertical and sigma_velocity)")
    if output is not None:
        rows.append(f"  -> {output}")
    return "\n".join(rows) + "\n"


def tune_files(imu_csv, gnss_csv, config_toml, output_toml, keys=None, passes=PASSES,
               force=False, progress=None, out=None) -> TuneResult:
    """`ins-gnss tune`: check the output, read and check the inputs, fit, write TUNED_TOML
    atomically (the input config's text with the fitted values and their comments; toml_edit),
    print the table on `out` (default sys.stdout; False: not printed)."""
    out_files.check_output_file(output_toml, "-o")               # before anything is read
    out_files.refuse_overwriting_inputs(
        f"-o {output_toml}", {"tuned config": output_toml},
        {"IMU": imu_csv, "GNSS": gnss_csv, "config": config_toml})
    if not 1 <= passes <= 10:
        raise InputError(f"--passes: a whole number from 1 to 10, got {passes!r}")
    keys = parse_keys(keys)
    config = load_config(config_toml)                  # bad file or key: InputError, by name
    text = "" if config_toml is None else Path(config_toml).read_bytes().decode("utf-8")
    document = tomllib.loads(text)
    imu = datafiles.read_imu(imu_csv)
    gnss = datafiles.read_gnss(gnss_csv)
    C_imu_b = None
    if np.any(config.imu.mounting):
        from .frames import euler_to_dcm
        C_imu_b = euler_to_dcm(*config.imu.mounting)
    findings = plausibility.check_inputs(config, imu.part(0, pipeline.PLAUSIBILITY_SAMPLES),
                                         gnss, C_imu_b)
    decisive = [f for f in findings if f.decisive]
    if decisive and not force:
        raise plausibility.PlausibilityError(decisive[0], "--force tunes anyway")
    result = tune(document, imu, gnss, keys, passes, str(config_toml or "defaults"), progress)
    if progress is not None:
        progress.close()
    header = (f"ins-gnss tune {Path(imu_csv).name} {Path(gnss_csv).name}: figures fitted by "
              f"maximum likelihood on {result.fixes} fixes' innovations\n"
              f"(log L {result.log_l_start:.1f} -> {result.log_l_end:.1f} nats; {result.runs} "
              f"runs with adaptive_noise = false, gate_probability = 1);\n"
              f"every other key as in {config_toml or 'the defaults'}")
    new_text, _ = toml_edit.written(text, changes(result, document), header)
    parse_config(tomllib.loads(new_text), str(output_toml))      # what is written reads back
    with datafiles.atomic_output(output_toml) as fh:
        fh.write(new_text)
    if out is not False:
        (sys.stdout if out is None else out).write(format_table(result, output_toml))
    return result

