"""Online noise scales learnt from the innovation sequence, accepted and rejected measurements
alike: one scale beta_k of R per measurement kind (the receiver's sigma) and one scale alpha of
Q (the IMU's figures), so that a wrong figure costs some accuracy but never the track.

The level. For a consistent filter the normalized innovation squared NIS = dz^T S^-1 dz of a
measurement of dof components is chi-square(dof), so

    l = log(NIS) - E[log chi2(dof)],        E[log chi2(d)] = digamma(d / 2) + log 2,

has mean 0. S too small (optimistic figures) makes l > 0 on average, S too large l < 0. Each
measurement's l is clipped to +-CLIP (one outlier moves nothing by more than that) and kept in
an exponentially weighted mean m (weight RATE, l clipped to +-LEVEL_CLIP there): the scales move only while |m| > DEADBAND, a
level that a consistent filter's m passes rarely, so a well-tuned run is left alone.

Which scale. S = H P H^T + R is too small either because R is (the fixes are noisier than
their sigma) or because P is (the IMU drifts more than Q says). Mehra (1970) gave the test that
tells them apart: an optimal filter's innovations are white, a filter whose gain is too low has
positively correlated innovations (it follows the truth late), one whose gain is too high
negatively correlated ones (it follows the fixes' noise). With whitened innovations
w_i = dz_i / sqrt(S_ii) (components clipped to +-W_CLIP), rho is the weighted mean of
w_k . w_(k-1) / dof over consecutive measurements of a kind. Then, per measurement while
|m| > DEADBAND, with step = GAIN l:

    m > 0 (S too small), rho >  RHO: gain too low   -> alpha *= exp(step) (more Q)
    m > 0,               rho <= RHO: gain too high  -> beta_k *= exp(step) (more R)
    m < 0 (S too large), rho < -RHO: gain too high  -> alpha *= exp(step) (less Q)
    m < 0,               rho >= -RHO: gain too low  -> beta_k *= exp(step) (less R)

Only kinds that observe the IMU's drift through the vehicle's motion (the GNSS fixes) may move
alpha. A kind that sees one angle or the height alone (magnetometer, dual-antenna heading,
barometer: the measurement's informs_process_noise = False) moves only its own beta: its
typical error is slowly varying (hard iron turning with the body, a baseline's multipath, a
pressure front), which makes its innovations correlated exactly as a too-low gain would, and
read as Q's fault it would scale the whole IMU's noise for one mis-calibrated sensor (a 20 uT
hard iron drove alpha to SCALE_MAX and R's scale to SCALE_MIN, the yaw lost).

The step uses the measurement's own l (not m), so the scale stops moving as soon as the
innovations fit: there is no integrator to wind up. Both scales stay within [SCALE_MIN,
SCALE_MAX]. This is the covariance matching of Mohamed & Schwarz (1999), reduced to one scalar
per noise source and made robust by the clipping.

Measurements the caller marks as not learnable (a fix that broke from the fixes' own track:
reanchor.py) leave every figure as it was, so a fault in the fixes does not teach the filter to
accept the fault.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from . import kernels


CLIP = 3.0                 # |l| beyond this counts as this (a factor e^3 = 20 in NIS)
LEVEL_CLIP = 1.5           # |l| beyond this counts as this in m: one outlier moves m by 0.15
RATE = 0.1                 # weight of one measurement in m (a memory of ~10)
RHO_RATE = 0.02            # weight of one pair in rho (a memory of ~50: its noise is 0.06 for
                           # 3 dof, against RHO)
MIN_PAIRS = 20             # accepted pairs before rho is trusted (until then: R's scale moves)
SHIFT_GAIN = 0.3           # log-scale shift of alpha against beta per unit of rho beyond RHO
DEADBAND = 0.5             # |m| below this: the scales stay (NIS within a factor 1.65)
GAIN = 0.05                # log-scale step per unit of l
RHO = 0.15                 # |rho| beyond which the innovations are not white
W_CLIP = 3.0               # whitened innovation components clipped to +-this
SCALE_MIN, SCALE_MAX = 1e-2, 1e4
MAX_PAIR_GAP = 5.0         # s: measurements of a kind further apart are not consecutive
_EULER_GAMMA = 0.5772156649015329


def expected_log_chi2(dof: int) -> float:
    """E[log X] for X ~ chi-square(dof): digamma(dof / 2) + log 2, digamma of integers and
    half-integers in closed form."""
    if dof % 2 == 0:
        psi = -_EULER_GAMMA + sum(1.0 / k for k in range(1, dof // 2))
    else:
        psi = -_EULER_GAMMA - 2.0 * math.log(2.0) + sum(2.0 / (2 * k - 1)
                                                       for k in range(1, (dof - 1) // 2 + 1))
    return psi + math.log(2.0)


_EXPECTED = {d: expected_log_chi2(d) for d in range(1, 13)}


@dataclass
class KindScale:
    """What the estimator keeps for one measurement kind: R's scale beta, the level m, the
    whiteness rho, the last whitened innovation and its time."""
    beta: float = 1.0
    level: float = 0.0
    rho: float = 0.0
    last_w: list | None = None
    last_time: float = -math.inf
    count: int = 0
    pairs: int = 0
    rejected: int = 0

    def copy(self) -> "KindScale":
        return KindScale(self.beta, self.level, self.rho, self.last_w, self.last_time, self.count,
                         self.pairs, self.rejected)


@dataclass
class NoiseScales:
    """The online scales: alpha of Q, beta per kind of R (module docstring). `enabled` False
    keeps every scale at 1 (the [gnss] adaptive_noise = false of a user who wants the figures
    as given)."""
    enabled: bool = True
    alpha: float = 1.0
    kinds: dict = field(default_factory=dict)

    def copy(self) -> "NoiseScales":
        return NoiseScales(self.enabled, self.alpha, {k: s.copy() for k, s in self.kinds.items()})

    def beta(self, kind) -> float:
        s = self.kinds.get(kind)
        return 1.0 if s is None else s.beta

    def learn(self, kind, time, dz, S, nis, accepted, learnable=True,
              informs_process_noise=True) -> None:
        """One measurement of `kind` at `time` (s): innovation dz, its covariance S (with the
        scales in use), NIS, and whether the gate accepted it. Updates the level, the
        whiteness (from consecutive accepted measurements only: a rejected one is not fed
        back, so the next innovation repeats it) and one of the scales; only beta when
        `informs_process_noise` is False (module docstring)."""
        if not self.enabled or not learnable or not math.isfinite(nis):
            return
        s = self.kinds.get(kind)
        if s is None:
            s = self.kinds[kind] = KindScale()
        dof = dz.size
        args = (s, dz, S, nis, accepted, time, informs_process_noise,
                _EXPECTED.get(dof, math.log(dof)), self.alpha)
        try:
            self.alpha = kernels.learn_scale(*args)
        except (BufferError, ValueError, TypeError):    # not C-contiguous float64: the twin
            self.alpha = _learn_scale(*args)

    def bounded_by(self, before: "NoiseScales", factor: float) -> None:
        """Keep every scale within `factor` (either way) of its value in `before`."""
        self.alpha = min(before.alpha * factor, max(before.alpha / factor, self.alpha))
        for kind, s in self.kinds.items():
            b = before.beta(kind)
            s.beta = min(b * factor, max(b / factor, s.beta))

    def forget_pairs(self):
        """After a re-anchor: no innovation pairs across it."""
        for s in self.kinds.values():
            s.last_w = None


def _learn_scale(s: KindScale, dz, S, nis, accepted, time, informs_process_noise, expected,
                 alpha) -> float:
    """One measurement's lesson (NoiseScales.learn, module docstring): s the kind's KindScale
    (updated), dz (d,) the innovation, S (d, d) its covariance with the scales in use, nis its
    NIS (finite), expected = E[log chi2(d)], alpha Q's scale; returns the new alpha. The
    Python twin of the compiled kernels.learn_scale, statement for statement."""
    dof = dz.size
    # (the clips as conditional expressions, not min/max calls: the same values, every fix)
    ell = math.log(nis if nis >= 1e-12 else 1e-12) - expected
    ell = CLIP if ell >= CLIP else (-CLIP if ell < -CLIP else ell)
    s.level += RATE * ((LEVEL_CLIP if ell >= LEVEL_CLIP else
                        (-LEVEL_CLIP if ell < -LEVEL_CLIP else ell)) - s.level)
    s.count += 1
    if accepted:
        # each component over its own sigma (the whitening that the lag products need;
        # a full Cholesky whitening costs 4x as much per fix and moves rho by < 0.01)
        w = []
        for z, v in zip(dz.tolist(), S.diagonal().tolist()):
            if v > 0.0:
                x = z / math.sqrt(v)
                w.append(W_CLIP if x >= W_CLIP else (-W_CLIP if x < -W_CLIP else x))
            else:
                w.append(0.0)
        last = s.last_w
        if last is not None and len(last) == dof and time - s.last_time <= MAX_PAIR_GAP:
            lag = 0.0
            for a, b in zip(w, last):
                lag += a * b
            s.rho += RHO_RATE * (lag / dof - s.rho)
            s.pairs += 1
        s.last_w, s.last_time = w, time
    else:
        s.last_w = None
        s.rejected += 1
    white_known = s.pairs >= MIN_PAIRS
    if abs(s.level) > DEADBAND:
        step = GAIN * ell
        gain_wrong = informs_process_noise and white_known and (
            s.rho > RHO if s.level > 0.0 else s.rho < -RHO)
        if gain_wrong:
            alpha = _bounded(alpha * math.exp(step))
        else:
            s.beta = _bounded(s.beta * math.exp(step))
    elif informs_process_noise and white_known and abs(s.rho) > RHO:
        # the level fits but the gain does not: move Q against R, S about as it is
        shift = math.exp(SHIFT_GAIN * (s.rho - math.copysign(RHO, s.rho)))
        alpha = _bounded(alpha * shift)
        s.beta = _bounded(s.beta / shift)
    return alpha


def _bounded(x):
    """min(SCALE_MAX, max(SCALE_MIN, x)) (NaN: SCALE_MIN, as max and min take it)."""
    y = x if x > SCALE_MIN else SCALE_MIN
    return y if y < SCALE_MAX else SCALE_MAX


kernels.PYTHON["learn_scale"] = _learn_scale     # the kernels' table of twins (tests)
if not hasattr(kernels, "learn_scale"):          # no compiled extension (or an older one)
    kernels.learn_scale = _learn_scale


NOTE_FACTOR = 4.0          # a learnt scale beyond this (or below its inverse) is worth a note


def tuning_note(scales: NoiseScales) -> str | None:
    """The diagnosis of a run whose figures the innovations showed wrong by a scale: which
    figures, by what factor of sigma (the root of the learnt variance scale), or None when
    every scale stayed within NOTE_FACTOR of 1. A mistake no scale explains (units, axes)
    still ends the run (plausibility.py); this is the tuning the run could learn."""
    if not scales.enabled:
        return None
    parts = []
    for kind, s in sorted(scales.kinds.items()):
        if 2 * s.rejected > s.count:
            continue         # refused more often than applied: its own note names it, not R
        if s.beta > NOTE_FACTOR or s.beta < 1.0 / NOTE_FACTOR:
            name = kind.replace("gnss_", "the fixes' ").replace("_", " ")
            parts.append(f"{name} sigma look {math.sqrt(max(s.beta, 1 / s.beta)):.1f}x "
                         f"{'optimistic' if s.beta > 1 else 'pessimistic'} (R learnt "
                         f"x{s.beta:.3g})")
    if scales.alpha > NOTE_FACTOR ** 2 or scales.alpha < 1.0 / NOTE_FACTOR ** 2:
        parts.append(f"the [imu] noise figures look {math.sqrt(max(scales.alpha, 1 / scales.alpha)):.1f}x "
                     f"{'optimistic' if scales.alpha > 1 else 'pessimistic'} (Q learnt "
                     f"x{scales.alpha:.3g})")
    if not parts:
        return None
    return ("; ".join(parts) + ": the run learnt the scales and kept the track; the config's "
            "figures are worth correcting")
