"""The innovation gate: a chi-square test on every measurement's NIS, and recovery from a run
of rejections, kept per measurement kind.

A measurement with innovation dz and innovation covariance S = H P H^T + R is accepted when

    NIS = dz^T S^-1 dz <= chi2_quantile(gate_probability, dof) * ratio

written `not (nis <= threshold)` for the rejection, so that a NaN can never pass. S grows by
itself when P grows (an outage, an IMU gap), so the gate widens with it: no measurement is let in
ungated. `ratio` >= 1 is the recent innovation ratio of the kind: the median of NIS / (dof
m_dof) over the last WINDOW accepted measurements (m_dof = median(chi2_dof) / dof), or 1 while
that median is below ADAPT_THRESHOLD; a filter that real data show to be optimistic (time-tag
errors, optimistic receiver sigmas) then does not reject good fixes wholesale. Only accepted
measurements enter the window, so a run of faulty fixes cannot widen the gate for itself.
With adaptive_noise (the default) the ratio is 1 and the gate the plain quantile: R and Q are
scaled instead by what the innovations show, rejected ones included (adaptive.py).

Recovery. After rejections the prior keeps growing by the model, as in an outage, and a fix that
fits the grown P is readmitted by the test itself. Only when a kind has been rejecting for
gate_recovery_time seconds (at least gate_max_rejections times, with no REACCEPT_RUN acceptances
in a row since the run of rejections began) is P widened by hand (the measurement's `widen`, e.g. the position variance by the squared innovation) and the
measurement applied: a persistent step in the fixes is then followed, while a fault shorter than
gate_recovery_time is coasted through.

A measurement that observes the attitude alone (defers_to_fixes = True: a dual-antenna heading,
a magnetometer) recovers only when no GNSS fix was accepted since its rejections began. While the fixes agree
with the INS, an attitude sensor that keeps disagreeing with both is the one that is wrong (a
baseline configured 90 or 180 deg off, antennas swapped, a magnetometer near steel), and
widening the attitude to follow it would hand it the yaw: the robot's yaw then went to the
heading's wrong 90 deg, the fixes' noise scales to their bounds and the position 230 m off.
"""
from __future__ import annotations

import bisect
import math
import collections
from dataclasses import dataclass, field

from .adaptive import NoiseScales
from .consistency import chi_square_quantile
from .reanchor import FixTrack

WINDOW = 30                    # accepted measurements in the median of the innovation ratio
ADAPT_THRESHOLD = 1.5          # median ratio above which the gate (or R) is scaled: a consistent
                               # filter exceeds it over 30 fixes with probability < 1e-3
MIN_WINDOW = WINDOW // 2       # accepted measurements before the ratio is trusted
ANCHOR_KINDS = frozenset({"gnss_position", "gnss_velocity"})
REACCEPT_RUN = 3               # acceptances in a row that end a run of rejections: one fix that
                               # slips through a grown P does not restart the recovery clock


HUBER_PROBABILITY = 0.99       # accepted measurements whose NIS exceeds this chi-square quantile
                               # are down-weighted (R / w, w = sqrt(limit / NIS): Huber's weight
                               # on the Mahalanobis distance); the gate stays for gross outliers
_HUBER_LIMITS: dict = {}


def huber_limit(dof) -> float:
    """The NIS above which an accepted measurement of `dof` components is down-weighted."""
    limit = _HUBER_LIMITS.get(dof)
    if limit is None:
        limit = _HUBER_LIMITS[dof] = chi_square_quantile(HUBER_PROBABILITY, dof)
    return limit


def chi2_median_per_dof(dof):
    """median(chi-square(dof)) / dof."""
    return chi_square_quantile(0.5, dof) / dof


ACCEPT, REJECT, RECOVER = "accept", "reject", "recover"


@dataclass
class KindState:
    """Gate memory of one measurement kind (copied into the engine's checkpoints): rejections
    since the run of rejections began (at rejecting_since), acceptances in a row since the last
    rejection, and the window of recent accepted NIS ratios, in arrival order (window) and
    sorted (ordered), so that its median is read, not sorted, at every measurement."""
    rejected: int = 0
    rejecting_since: float = 0.0
    accepted_in_a_row: int = 0
    window: collections.deque = field(default_factory=lambda: collections.deque(maxlen=WINDOW))
    ordered: list = field(default_factory=list)

    def copy(self) -> "KindState":
        return KindState(self.rejected, self.rejecting_since, self.accepted_in_a_row,
                         collections.deque(self.window, maxlen=WINDOW), list(self.ordered))

    def add(self, ratio: float):
        """One accepted NIS ratio into the window (the oldest leaves a full one)."""
        if len(self.window) == WINDOW:
            oldest = self.window[0]
            del self.ordered[bisect.bisect_left(self.ordered, oldest)]
        self.window.append(ratio)
        bisect.insort(self.ordered, ratio)

    def median(self) -> float:
        """The window's median (statistics.median's: the mean of the middle two of an even
        count)."""
        ordered, n = self.ordered, len(self.ordered)
        half = n // 2
        return ordered[half] if n % 2 else (ordered[half - 1] + ordered[half]) / 2


class Gate:
    """Decides accept / reject / recover for each measurement from its NIS (see module doc)."""

    def __init__(self, probability, recovery_time, min_rejections, adaptive_noise=False):
        self.probability = float(probability)
        self.recovery_time = float(recovery_time)
        self.min_rejections = int(min_rejections)
        self.adaptive_noise = bool(adaptive_noise)
        self.kinds: dict[str, KindState] = {}
        # what else a re-run must find as it was: the online noise scales (adaptive.py), the
        # fixes' own track (reanchor.py), the re-anchors so far and whether the fixes are held
        # until one (after an IMU gap longer than [imu] max_gap)
        self.scales = NoiseScales(enabled=self.adaptive_noise)
        self.track = FixTrack()
        self.reanchors = 0
        self.hold_for_reanchor = False
        self.gnss_accepted_at = -math.inf      # s: the last GNSS fix the test accepted

    def copy(self) -> "Gate":
        """The same settings with a copy of the memory (what the engine's checkpoints keep)."""
        new = object.__new__(Gate)                 # copy.copy's result at a fifth of its cost
        new.__dict__.update(self.__dict__)
        new.kinds = {k: s.copy() for k, s in self.kinds.items()}
        new.scales, new.track = self.scales.copy(), self.track.copy()
        return new

    def reset_kinds(self):
        """Forget every kind's run of rejections (after a re-anchor)."""
        for state in self.kinds.values():
            state.rejected = 0
            state.accepted_in_a_row = 0

    def ratio(self, kind) -> float:
        """The kind's recent innovation ratio s >= 1 (1 until MIN_WINDOW accepted ones); 1
        with adaptive_noise, whose scales (adaptive.py) take its place."""
        if self.adaptive_noise:
            return 1.0
        state = self.kinds.get(kind)
        if state is None or len(state.window) < MIN_WINDOW:
            return 1.0
        median = state.median()
        return median if median > ADAPT_THRESHOLD else 1.0

    def noise_scale(self, kind) -> float:
        """The factor R is multiplied by before the test (the learnt scale with
        adaptive_noise, else 1)."""
        return self.scales.beta(kind) if self.adaptive_noise else 1.0

    def decide(self, kind, time, nis, dof, nis_file, ratio=None, gated=True,
               can_recover=True, defers_to_fixes=False) -> str:
        """ACCEPT, REJECT or RECOVER for a measurement of `kind` at `time` (s) whose NIS is `nis`
        with the R in use (nis_file: with the measurement's own R, for the ratio window);
        `ratio`: self.ratio(kind), if the caller has it; `defers_to_fixes`: no recovery while
        GNSS fixes are accepted (module docstring)."""
        state = self.kinds.get(kind)
        if state is None:
            state = self.kinds[kind] = KindState()
        if ratio is None:
            ratio = self.ratio(kind)
        threshold = (chi_square_quantile(self.probability, dof) * ratio
                     if self.probability < 1.0 else float("inf"))
        if gated and not (nis <= threshold):
            if state.rejected == 0:
                state.rejecting_since = time
            state.rejected += 1
            state.accepted_in_a_row = 0
            if (can_recover and state.rejected >= self.min_rejections
                    and time - state.rejecting_since >= self.recovery_time
                    and not (defers_to_fixes
                             and self.gnss_accepted_at >= state.rejecting_since)):
                state.rejected = 0
                return RECOVER
            return REJECT
        state.accepted_in_a_row += 1
        if kind in ANCHOR_KINDS:
            self.gnss_accepted_at = time
        if state.accepted_in_a_row >= REACCEPT_RUN:
            state.rejected = 0
        # the window feeds ratio(), which adaptive_noise replaces by its learnt scales
        if not self.adaptive_noise and nis_file == nis_file:     # (not NaN)
            state.add(nis_file / (dof * chi2_median_per_dof(dof)))
        return ACCEPT
