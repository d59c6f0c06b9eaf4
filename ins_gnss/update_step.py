"""The Navigator's update room: the measurements of one epoch gated, learnt from (the noise
scales), down-weighted (the robust update), re-anchored on when the fixes agree with each other
but not with the INS, applied together in one filterpy update and fed back (closed loop), and
a numerical failure kept from escaping. A mixin of navigator.Navigator: the methods work on
the Navigator's own state (its docstring: "How a run is processed").
"""
from __future__ import annotations

import math

import numpy as np

from . import error_model as em
from . import kernels
from .events import UpdateEvent, WidenEvent
from .gating import ACCEPT, RECOVER, REJECT, huber_limit
from .measurements.base import ImuContext, padded
from .reanchor import (COURSE_SPEED, COURSE_YAW_STD, HOLD_YAW_STD, REANCHOR,
                       TrackFix,
                       attitude_from_velocity_changes, reanchor_covariance, tilt_part)


_TIME_EPS = 1e-9               # s: times closer than this are the same epoch
RUN_LESSON = 4.0               # the most one re-anchored run may move a noise scale by
_GNSS_KINDS = ("gnss_position", "gnss_velocity")


MAX_SEQUENTIAL_DOT = 16        # numpy's ddot sums a shorter vector term by term (the kernel's)


def _gate_statistics(arguments) -> int:
    """kernels.gate_statistics(*arguments), or its Python twin where the compiled kernel's
    sums would not be numpy's: a one-row H (numpy's dgemv and ddot), a measurement of
    MAX_SEQUENTIAL_DOT values or more (its vectorized ddot); and where an argument is not what
    the kernel takes (not C-contiguous float64, an R given as a scalar)."""
    if arguments[1].shape[0] > 1 and max(dz.size for dz in arguments[3::4]) < MAX_SEQUENTIAL_DOT:
        try:
            return kernels.gate_statistics(*arguments)
        except (BufferError, ValueError, TypeError, ImportError):
            pass
    return kernels.PYTHON["gate_statistics"](*arguments)


def _all_finite(*arrays) -> bool:
    """Every value of every array finite, in one call of the compiled kernel (its Python twin:
    np.isfinite per array; no sum-based shortcut: a sum that overflows or meets inf - inf
    warns, where np.isfinite stays silent)."""
    try:
        return kernels.all_finite(*arrays)
    except (BufferError, ValueError, TypeError):      # not C-contiguous float64: the twin
        return kernels.PYTHON["all_finite"](*arrays)


class UpdateStep:
    """The epoch's measurement update (module docstring)."""

    def _apply_due(self):
        """Apply the pending measurements at the state's time (one epoch, one filter update)."""
        t_state = self._engine.nominal.time
        if not self._pending or self._pending[0][0] > t_state + _TIME_EPS:
            return
        pending, k = self._pending, 1
        while k < len(pending) and pending[k][0] <= t_state + _TIME_EPS:
            k += 1
        batch = pending[:k]
        del pending[:k]                   # (one move of the queue, not one per measurement)
        self._close_open()
        self._update_safely([e[2] for e in batch])
        self._history.extend(batch)
        if self.recorder is not None:
            self.recorder.replace_last(self._engine.nominal,
                                       self._engine.filter.P.ravel()[self._compact_index],
                                       self._engine.gate.hold_for_reanchor)

    def _update_safely(self, measurements):
        """_update, or where it fails (numerically: a singular innovation covariance, a
        non-finite state or P after it; or a measurement's innovation raises) the state, P, the
        gate's memory and the logs as they were before it (the engine fields _update changes restored from copies taken before
        it: the filter, the gate, the nominal state, the recoveries, aux_time; the logs cut
        back to their marks), each measurement recorded as refused (nis nan) and the reason kept in
        `numerical_refusals` (time, kind, reason): the run goes on without them. When an
        innovation raised, the epoch's measurements are applied one at a time, so that only
        the one that raised is refused."""
        engine = self._engine
        # what _update changes (the rest of the engine state it only reads): about half the
        # cost of a whole checkpoint (Checkpoint.of copies every field)
        saved = (engine.filter.copy(), engine.gate.copy(), engine.nominal, engine.recoveries,
                 engine.aux_time, engine.marks())
        try:
            tracked = self._update(measurements)
            s = engine.nominal
            if not _all_finite(engine.filter.P, s.C_b_t, s.v_tb_t, s.r_tb_t):
                raise np.linalg.LinAlgError("the update gave a non-finite state or covariance")
            for fix in tracked or ():
                fix.v_ins_post = s.v_tb_t          # the nominal velocity after the update
        except Exception as error:          # noqa: BLE001 - a measurement's own failure too
            (engine.filter, engine.gate, engine.nominal, engine.recoveries, engine.aux_time,
             marks) = saved
            engine.truncate(marks)
            if not isinstance(error, np.linalg.LinAlgError):
                # a measurement whose innovation raised (a user's kind, a barometer pushed to a
                # Navigator without its bias state): the epoch's others are applied one by one,
                # so only the failing one is refused, with its error as the reason
                error = f"{type(error).__name__}: {error}"
                if len(measurements) > 1:
                    for m in measurements:
                        self._update_safely([m])
                    return
            t = engine.nominal.time
            for m in measurements:
                size = getattr(m, "size", 3)
                self._engine.updates.append(t, getattr(m, "index", -1), math.nan, size,
                                            np.full(size, math.nan), False, False, 1.0,
                                            getattr(m, "kind", ""),
                                            self._engine.gate.scales.alpha, 1.0)
                self._engine.numerical_refusals.append((t, getattr(m, "kind", ""), str(error)))

    def _aux_now(self, t):
        """The augmented states' nominal values at t (Gauss-Markov means decay as exp(-dt/tau))."""
        aux = self._engine.nominal.aux
        if not aux or t == self._engine.aux_time:
            return aux
        dt = t - self._engine.aux_time
        return {a.name: aux[a.name] * math.exp(-dt * a.decay_rate) for a in self.layout.augmented}

    def _update(self, measurements):
        """Gate each measurement of one epoch on its own NIS (all on the prior P, R scaled by
        the learnt noise scale), learn the scales from every innovation, accepted or not,
        down-weight the large accepted ones (robust update), re-anchor on the fixes when they
        agree with each other but not with the INS (reanchor.py), apply the accepted ones
        together in one filterpy update and feed the estimate back."""
        t = self._engine.nominal.time
        state = self._engine.nominal
        if state.aux:
            state = state.with_aux(self._aux_now(t))
        layout = self.layout
        ctx = ImuContext(t, state.C_b_t, self._engine.rates[0], self._engine.rates[1],
                         self.strapdown.omega_ie_t, self.frame, layout)
        parts, n = [], layout.n
        for m in measurements:
            dz, H, R = m.innovation(state, ctx)
            if type(H) is not np.ndarray or H.ndim != 2 or H.shape[1] != n \
                    or H.dtype != np.float64:
                H = padded(H, n)                  # (the GNSS fixes' H is (m, n) already)
            parts.append((m, np.asarray(dz, float).ravel(), H, np.asarray(R, float)))
        H_all = parts[0][2] if len(parts) == 1 else np.concatenate([p[2] for p in parts])
        P = self._engine.filter.P
        gate = self._engine.gate
        scales = gate.scales
        # inside a bridged IMU gap (its end not reached yet) the INS is the bridge: a fix there
        # teaches the noise scales nothing, and past [imu] max_gap it is held for the re-anchor
        in_gap = bool(self._engine.pending_gaps) and any(
            g.start < t <= g.end + _TIME_EPS for g in self._engine.pending_gaps)
        if in_gap and any(g.length > self.config.imu.max_gap and g.start < t
                          for g in self._engine.pending_gaps) and not gate.hold_for_reanchor:
            gate.hold_for_reanchor = True
            gate.track.restart(t)
        # the gate's statistic of every part at once (kernels.gate_statistics): S = H P H^T + R
        # with R scaled by the learnt noise scale, and the NIS with the file's R and with it
        statistics = [P, H_all, np.empty(2 * len(parts))]
        for m, dz, H, R in parts:
            statistics += (dz, R, gate.noise_scale(m.kind), np.empty((dz.size, dz.size)))
        nis_pairs = statistics[2]
        if _gate_statistics(statistics) != 0:
            raise np.linalg.LinAlgError("Singular matrix")
        outcomes = []
        for j, (m, dz, H, R) in enumerate(parts):
            kind, dof = m.kind, dz.size
            scale, S = statistics[5 + 4 * j], statistics[6 + 4 * j]
            ratio = gate.ratio(kind)
            nis_file, nis = nis_pairs[2 * j], nis_pairs[2 * j + 1]
            if nis_file != nis_file and not all(map(math.isfinite, dz.tolist())):
                nis_file = nis = math.nan                   # (a NaN S goes to the gate)
                decision = REJECT
            else:
                nis_file, nis = float(nis_file), float(nis)
                if gate.hold_for_reanchor and kind in _GNSS_KINDS:
                    decision = REJECT                       # held until the re-anchor
                else:
                    decision = gate.decide(kind, t, nis, dof, nis_file, ratio,
                                           getattr(m, "gated", True), hasattr(m, "widen"),
                                           getattr(m, "defers_to_fixes", False))
            outcomes.append([m, dz, H, R if scale == 1.0 else R * scale, S, nis, decision,
                             scale, 1.0])
        alpha_before = scales.alpha
        verdict, position = self._follow_track(outcomes, state)
        if verdict == REANCHOR and in_gap:
            verdict = None                  # the INS is still the bridge: no anchor yet
        for m, dz, H, R, S, nis, decision, scale, _ in outcomes:
            learnable = not in_gap and not (gate.hold_for_reanchor and m.kind in _GNSS_KINDS) \
                and not (m.kind == "gnss_position" and gate.track.broken)
            scales.learn(m.kind, t, dz, S, nis, decision != REJECT, learnable,
                         getattr(m, "informs_process_noise", True))
        if scales.alpha > alpha_before:
            # Q's scale grew: so does the IMU states' P at once, by the root of the factor (the
            # steady state's order), so that S answers now and the scale does not overshoot
            P = P.copy()
            ns = layout.n_sensor
            P[:ns, :ns] *= math.sqrt(scales.alpha / alpha_before)
            if self._epoch_log is not None:
                self._log_event(t, WidenEvent(t, "process_noise", P.copy()))
        extra = []
        if verdict == REANCHOR:
            P = self._reanchor(P, outcomes, position, extra)
        for o in outcomes:
            m, dz, H, R, S, nis, decision, scale, _ = o
            if decision == ACCEPT and self._robust and nis > huber_limit(dz.size):
                o[8] = math.sqrt(huber_limit(dz.size) / nis)     # Huber: R / weight
            self._engine.updates.append(t, getattr(m, "index", -1), nis, dz.size, dz,
                                        decision != REJECT, decision == RECOVER, scale, m.kind,
                                        scales.alpha, o[8], S.diagonal())
            if decision == RECOVER and verdict != REANCHOR:
                P = m.widen(P, dz, layout)
                self._engine.recoveries += 1
                if self._epoch_log is not None:
                    self._log_event(t, WidenEvent(t, "gate_recovery", np.array(P, float),
                                                  m.kind))
        used = [(o[1], o[2], o[3] if o[8] == 1.0 else o[3] / o[8]) for o in outcomes
                if o[6] != REJECT] + extra
        if P is not self._engine.filter.P:       # widened (Q's scale, a recovery, a re-anchor)
            self._engine.filter.P = P
        if not used:
            return
        if not extra and len(used) == len(parts) \
                and all(o[2] is p[2] for o, p in zip(outcomes, parts)):   # H as stacked
            H = H_all
            dz = used[0][0] if len(used) == 1 else np.concatenate([u[0] for u in used])
        else:
            dz = np.concatenate([u[0] for u in used])
            H = np.concatenate([u[1] for u in used])
        if len(used) == 1:
            R = used[0][2]
        else:
            R = np.zeros((dz.size, dz.size))
            k = 0
            for u in used:
                size = u[0].size
                R[k:k + size, k:k + size] = u[2]
                k += size
        P_prior = self._engine.filter.P.copy() if self._epoch_log is not None else None
        dx = self._engine.filter.update(dz, H, R)
        self._engine.nominal = state.corrected(dx, layout)
        self._engine.aux_time = t
        if self._epoch_log is not None:
            self._log_event(t, UpdateEvent(t, P_prior, self._engine.filter.P.copy(), dx, dz, H, R))
        # the fix track's post-update velocities are set once the update is known finite
        # (_update_safely): its rollback copy shares these fixes
        velocity = gate.track.last_velocity
        return [f for f in (position if position is not None and position.v_ins is not None
                            else None,
                            velocity if velocity is not None and velocity.time == t else None)
                if f is not None]

    def _follow_track(self, outcomes, state):
        """Add this epoch's GNSS fix to the fixes' own track (reanchor.FixTrack): the position
        part with the velocity part of the same fix (kept from its own, earlier epoch when
        [gnss] velocity_latency applies it there). Returns (the track's verdict or None, the
        position part's TrackFix or None)."""
        track = self._engine.gate.track
        position = None
        for m, dz, H, R, S, nis, decision, scale, _ in outcomes:
            if m.kind == "gnss_velocity":
                track.last_velocity = TrackFix(m.time, v=m.v_ta_t, Rv=R, v_ins=state.v_tb_t,
                                               index=m.index)
            elif m.kind == "gnss_position":
                position = (m, dz, R, decision)
        if position is None:
            if self._engine.gate.hold_for_reanchor and track.hold_over(self._engine.nominal.time):
                # velocity-only fixes cannot re-anchor a position: past the hold's time they
                # go to the gate again, the attitude's widened P taking them
                self._engine.gate.hold_for_reanchor = False
            return None, None
        m, dz, R, decision = position
        fix = TrackFix(m.time, p=m.r_ta_t, Rp=R if m.L_correlated is None
                       else R + m.L_correlated @ m.L_correlated.T, dz_p=dz, index=m.index)
        v = track.last_velocity
        if v is not None and (v.index == m.index if m.index >= 0
                              else abs(v.time + self.config.gnss.velocity_latency - m.time)
                              < 1e-6):
            fix.v, fix.Rv, fix.v_ins, fix.v_ins_post = v.v, v.Rv, v.v_ins, v.v_ins_post
        if decision != REJECT:
            track.accepted(fix)
            return None, fix
        gate = self._engine.gate
        return track.rejected(fix, gate.hold_for_reanchor, gate.scales), fix

    def _reanchor(self, P, outcomes, fix, extra):
        """The re-anchor (reanchor.py): P widened, the epoch's GNSS parts accepted (as
        recoveries), a yaw pseudo-measurement appended to `extra` where the run shows the yaw;
        the gate's memory of the run forgotten. Returns the widened P."""
        gate = self._engine.gate
        velocity = next(((o[1], o[3]) for o in outcomes if o[0].kind == "gnss_velocity"), None)
        run = gate.track.run
        P = reanchor_covariance(P, self._prior_variance, fix, run, velocity)
        attitude = attitude_from_velocity_changes(run)
        shown = attitude is not None and attitude[2][2] and attitude[1][2] <= HOLD_YAW_STD
        level = attitude is not None and bool(np.all(
            np.abs(tilt_part(attitude[0])[:2]) <= 3.0 * attitude[1][:2]))
        holding = gate.hold_for_reanchor and not shown and not gate.track.hold_over(fix.time) \
            and not (level and gate.track.course_settled(fix.time))
        if holding:
            # the attitude stays as it is while held: the fixes do not move it through the
            # lever arm's attitude terms, so the run's velocity changes see one attitude
            ps = em.PSI
            for o in outcomes:
                if o[0].kind in _GNSS_KINDS:
                    o[2] = o[2].copy()
                    o[2][:, ps] = 0.0
            track = gate.track
            speed = 0.0 if fix.v is None else math.hypot(fix.v[0], fix.v[1])
            if not track.course_applied and speed > COURSE_SPEED:
                # the first held fix that moves: the course over ground as the yaw, within
                # COURSE_YAW_STD (a vehicle goes where its x axis points, as the alignment takes
                # it: alignment.yaw_from_gnss); the velocity changes confirm or correct it
                C = self._engine.nominal.C_b_t
                psi_z = math.remainder(math.atan2(fix.v[1], fix.v[0])
                                       - math.atan2(C[1, 0], C[0, 0]), 2.0 * math.pi)
                H = np.zeros((1, self.layout.n))
                H[0, ps.start + 2] = 1.0
                P[ps.start + 2, ps.start + 2] += psi_z ** 2
                extra.append((np.array([psi_z]), H, np.array([[COURSE_YAW_STD ** 2]])))
                track.course_applied = True
                track.course_since = fix.time
                track.run = [fix]
            elif attitude is not None and attitude[2][2] and abs(attitude[0][2]) > 3.0 * \
                    attitude[1][2]:
                # the yaw shows, not yet to HOLD_YAW_STD: take it as far as it shows, and start
                # the run again from the attitude corrected
                psi, sigma, _ = attitude
                H = np.zeros((3, self.layout.n))
                H[np.arange(3), ps.start + np.arange(3)] = 1.0
                P[ps, ps] += np.diag(psi ** 2)
                extra.append((psi, H, np.diag(sigma ** 2)))
                gate.track.run = [fix]
            elif attitude is not None:
                # gravity shows the tilt long before the turns show the yaw: level the INS now
                # (the tilt part of the attitude error), and start the run again from here
                psi_t = tilt_part(attitude[0])
                sigma_t = attitude[1][:2]
                if np.any(np.abs(psi_t[:2]) > 3.0 * sigma_t):
                    H = np.zeros((2, self.layout.n))
                    H[[0, 1], [ps.start, ps.start + 1]] = 1.0
                    P[ps.start, ps.start] += psi_t[0] ** 2
                    P[ps.start + 1, ps.start + 1] += psi_t[1] ** 2
                    extra.append((psi_t[:2], H, np.diag(sigma_t ** 2)))
                    gate.track.run = [fix]
        elif attitude is not None:
            psi, sigma, observed = attitude
            rows = np.flatnonzero(observed)
            H = np.zeros((rows.size, self.layout.n))
            H[np.arange(rows.size), em.PSI.start + rows] = 1.0
            for r in rows:
                P[em.PSI.start + r, em.PSI.start + r] += psi[r] ** 2
            extra.append((psi[rows], H, np.diag(sigma[rows] ** 2)))
        for o in outcomes:
            if o[0].kind in _GNSS_KINDS:
                o[6] = RECOVER
        if gate.track.scales_before is not None and not gate.hold_for_reanchor:
            # the run's innovations were the INS's error, which this removes: an INS that drifts
            # faster than Q says (a lesson for the scales), or a mistake such as a wrong initial
            # yaw (none): what one run taught is kept within RUN_LESSON either way
            gate.scales.bounded_by(gate.track.scales_before, RUN_LESSON)
        gate.scales.forget_pairs()
        gate.reset_kinds()
        if not holding:                  # (holding: the run goes on, to show the yaw)
            gate.track.forget()
            gate.hold_for_reanchor = False
        gate.reanchors += 1
        if self._epoch_log is not None:
            t = self._engine.nominal.time
            self._log_event(t, WidenEvent(t, "reanchor", np.array(P, float)))
        return P
