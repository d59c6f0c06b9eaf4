"""Fixed-interval smoothing of a closed-loop (reset) error-state filter: a Rauch-Tung-Striebel
pass over the Navigator's epoch log, stored on disk.

Why a derivation. The forward filter feeds every estimate back into the nominal state and resets
the error state to zero (docs/math.md, Eq. 36), so the stored covariances refer to errors about a
nominal that jumps at every update. A textbook RTS pass over (x = 0, P-, P+, Phi) then smooths
nothing, and one that treats the fed-back estimates as open-loop states mixes errors about
different nominals. pyins' smoother (before its 1.0) re-referenced the recorded error states to
a "partially corrected trajectory" (its own docstring's words) and ran the plain recursion over
them; its 1.0 notes removed it as "a half-baked approach which doesn't correspond to a well
defined optimal algorithm". The recursion below is the exact RTS smoother of the linear model
the forward filter uses, written in the closed loop's variables.

Index map. Commit points k = 0..K are the times t_k where the filter commits P: the start, every
measurement epoch, every bridged IMU gap's end and the end of every block of covariance
intervals the engine propagates at once (an epoch-log "propagate" event ends at one). Between
t_{k-1} and t_k lie the event's intermediate covariance epochs tau_j (j = 1..m-1, tau_m = t_k,
tau_0 = t_{k-1}), every `covariance_interval`, and the solution rows. At t_k:

    x^-_k    the nominal state before the update at t_k (mechanized from x^+_{k-1})
    x^+_k    = x^-_k (+) dx_k, the nominal after feeding back dx_k (dx_k = 0 without an update)
    y_k      = x_true (-) x^-_k   the error about the prior nominal   (truth minus estimate)
    e_k      = x_true (-) x^+_k   the error about the posterior nominal
    y_k      = e_k (+) dx_k      attitude composed: exp([y_psi x]) = exp([e_psi x]) exp([dpsi x]),
                                 every other block added (v, r, biases, scale factors, and
                                 augmented states are additive: x^+ = x^- + dx exactly)
    (+) is NavState.corrected: C <- exp([dpsi x]) C, v <- v + dv, ...

What the forward filter knows (Z_k = measurements up to t_k):

    e_{k-1} | Z_{k-1} ~ N(0, P+_{k-1})                    (reset: the estimate is fed back)
    y_k      = Phi_k e_{k-1} + w_k,   w_k ~ N(0, Q_k)     Phi_k, Q_k composed over the event
    y_k | Z_{k-1} ~ N(0, P-_k),  P-_k = Phi_k P+_{k-1} Phi_k^T + Q_k (+ W_k)
    y_k | Z_k     ~ N(dx_k, P+_k)   hence   e_k | Z_k ~ N(0, P+_k)

W_k is a covariance set by hand at t_k ("widen" events: an IMU gap's end, a gate recovery): it
is process noise injected at t_k, so P-_k is the P the update saw (the update's P_prior, or the
next propagation's P_start when no update follows). dx_k is a function of Z_k; given all data
Z_K it is a known constant, so the model is a linear-Gaussian system with a known input and the
RTS recursion applies to it unchanged:

    E[y_k | Z_K] = s_k (+) dx_k =: y^s_k                   s_k := E[e_k | Z_K]
    A_{k-1} = P+_{k-1} Phi_k^T (P-_k)^-1                   (RTS gain)
    s_{k-1} = A_{k-1} (y^s_k - E[y_k | Z_{k-1}]) = A_{k-1} y^s_k       (E[y_k | Z_{k-1}] = 0)
    Ps_{k-1} = P+_{k-1} + A_{k-1} (Ps_k - P-_k) A_{k-1}^T
    s_K = 0,  Ps_K = P+_K                                  (the last epoch: smoothed = filtered)

so the smoothed error at t_{k-1} is about the forward posterior nominal x^+_{k-1}, and the
fed-back correction enters as y^s_k = s_k (+) dx_k: the smoothed error about the posterior
nominal at t_k plus the correction brings it to the prior nominal, which is what Phi_k
propagates to. Ps is the covariance of both e_k and y_k given Z_K (first order).
Written with the adjoint lambda_k = (P-_k)^-1 y^s_k and Lambda_k = (P-_k)^-1 (Ps_k - P-_k) (P-_k)^-1:

    s_{k-1} = P+_{k-1} Phi_k^T lambda_k,   Ps_{k-1} = P+_{k-1} + P+_{k-1} Phi_k^T Lambda_k Phi_k P+_{k-1}

Intermediate covariance epochs. No measurement lies in (t_{k-1}, t_k), so by the Markov property
the error x_j at tau_j (about the same nominal as the rows there, mechanized from x^+_{k-1})
depends on the data after t_{k-1} only through y_k:

    E[x_j | Z_K] = N_j lambda_k,   Cov[x_j | Z_K] = P_j + N_j Lambda_k N_j^T
    P_j = Phi_0j P+_{k-1} Phi_0j^T + Q_0j         (the forward P at tau_j)
    N_j = Cov[x_j, y_k | Z_{k-1}] = P_j Phi_{j->m}^T,   Phi_{j->m} = Phi_0m Phi_0j^-1

with Phi_0j, Q_0j composed from t_{k-1} (the log's "Phi", "Q"). At j = 0 this is the commit
recursion above (N_0 = P+_{k-1} Phi_k^T). N_j and P_j are formed when the event is logged, so
the backward pass needs no forward quantities but (t_k, Phi_k, P-_k, P+_{k-1}, dx_k) per commit
and (tau_j, N_j, compact P_j) per intermediate epoch.

Solution rows. A row at t in (tau_{j-1}, tau_j] lies on the nominal of its event (the log's rows
are recorded before any update at t_k, so a row at t_k is on x^-_k). Its smoothed error is the
linear interpolation in time of the smoothed errors at tau_{j-1} and tau_j, where the event's
ends are s_{k-1} (about x^+_{k-1}, the nominal the event starts from) and y^s_k (about x^-_k);
its smoothed covariance interpolates Ps likewise (the forward recorder interpolates P the same
way). The smoothed row is the row's nominal corrected by that error (NavState.corrected).
Because y^s_k (+) x^-_k = s_k (+) x^+_k exactly, the smoothed trajectory has no jump at the
updates, where the forward one does.

Every block of the error state is smoothed the same way (core, scale factors, and any augmented
states a run has: GNSS error states, odometer scale, a user's barometer bias): the recursion
never looks at the layout except for the attitude composition (PSI, always first).

A suboptimal forward filter. The recursion above needs E[e_k | Z_k] = 0 with covariance P+_k,
which holds when every update is the Kalman update for its (dz, H, R). A Schmidt-consider filter
(states carried in P but never estimated: K's rows zeroed, P by the Joseph form) breaks it: its
P+ is the exact covariance of its own error, but that error is correlated with the data, and an
RTS pass over it grows the covariance instead of shrinking it. The store checks each update
against the Kalman update of the logged (dz, H, R) (`_optimal`); from the first one that differs
it runs its own Kalman filter about the forward nominal, on the same linear model:

    y_k = Phi_k e_{k-1} + w_k,  e_k = y_k (-) dx_k (dx_k the forward filter's correction)
    y^_{k|k-1} = Phi_k e^_{k-1|k-1},   Pi-_k = Phi_k Pi+_{k-1} Phi_k^T + Q_k (+ the same W_k)
    y^_{k|k} = y^_{k|k-1} + K_k (dz_k - H_k y^_{k|k-1}),  K_k the Kalman gain for Pi-_k
    e^_{k|k} = y^_{k|k} (-) dx_k,   Pi+_k by the Joseph form

and the general RTS step, which the closed-loop form above is with zero filtered means:

    s_{k-1} = e^_{k-1|k-1} + Pi+_{k-1} Phi_k^T lambda_k,  lambda_k = (Pi-_k)^-1 (y^s_k - y^_{k|k-1})
    s_K = e^_{K|K},  intermediate epochs: E[x_j | Z_K] = Phi_0j e^_{k-1|k-1} + N_j lambda_k

So the consider states are estimated by the smoother (their effect on the navigation states is
then removed as far as the data allow), and it stays the exact smoother of the linear model.

Storage (bounded memory). EpochStore writes fixed-size float64 records to files in a temporary
directory (removed on success, error and Ctrl-C: `with EpochStore() as store`, or cleanup()):
per commit 3 n^2 + 3 n + 1 values (t_k, Phi_k, P-_k, P+_k, dx_k, y^_{k|k-1}, e^_{k|k}), per
intermediate epoch n^2 + 2 n + 19 (tau_j, N_j, its forward mean, compact P_j), per row 22 (time,
C_b_t, v_tb_t, r_tb_t, b_a, b_g; 28 with s_a, s_g; 6 more per misalignment block, 3 with a
lever-arm state, 2 with a clock-offset state: calibration_solution.py). Records
are written and read with plain file I/O in blocks rather than through np.memmap, whose touched
pages would count in the process's resident memory. Memory held: a few index arrays (8-24 bytes
per epoch) and one block of records at a time.

    store = EpochStore()                              # the Navigator's epoch_log hook
    nav = Navigator(config, initial, epoch_log=store)
    ... push_imu / push_gnss ...
    nav.finish()
    for block in smooth(store, nav.layout, nav.frame):   # solution blocks (take_solution's keys)
        ...
    store.cleanup()
"""
from __future__ import annotations

import tempfile
from array import array
from pathlib import Path

import numpy as np

from . import error_model as em
from .smoother_backward import (BLOCK_ROWS, CALIBRATION_FIELDS, MISALIGNMENT_FIELDS,  # noqa: F401
                                ROW_FIELDS,
                                SCALE_FIELDS, _TIME_EPS, BackwardPass, _Records, _symmetric,
                                compose, decompose)  # compose: part of this module's API
from .solution import DEFAULT_QUALITY_POSITION_STD, compact_index

__all__ = ["EpochStore", "smooth", "smooth_log"]


def _optimal(P_prior, P_post, dx, ev, tolerance=1e-6):
    """Whether an update event is the optimal (Kalman) one for its dz, H, R: P_post =
    P - P H^T S^-1 H P and dx = P H^T S^-1 dz, to `tolerance` of the posterior sigmas."""
    H, R, dz = (np.asarray(ev[k], float) for k in ("H", "R", "dz"))
    PHt = P_prior @ H.T
    K = np.linalg.solve(H @ PHt + R, PHt.T).T
    d = np.sqrt(np.abs(np.diagonal(P_post)))
    scale = tolerance * d[:, None] * d[None, :] + 1e-300
    return (np.all(np.abs(P_prior - K @ PHt.T - P_post) <= scale)
            and np.all(np.abs(K @ dz - dx) <= tolerance * d + 1e-300))


class EpochStore(BackwardPass):
    """The Navigator's epoch log written to disk, and the smoother's backward pass over it.

    Call it with each event (it is the `epoch_log` hook); after the navigator's finish(), use
    smooth() (or smoothed_rows / smoothed_commits). The files live in a temporary directory
    under `directory` (default: the system's temporary folder), removed by cleanup(), at the end
    of a `with` block whatever ends it (an error, KeyboardInterrupt), or when the store is
    garbage-collected. `attitude`: the slice of the error state that is a rotation vector
    composed with the fed-back correction (None: a purely additive error state).
    """

    def __init__(self, directory=None, attitude=em.PSI):
        self.attitude = attitude
        self._tmp = tempfile.TemporaryDirectory(prefix="ins_gnss_smooth_", dir=directory)
        self.path = Path(self._tmp.name)
        self.n = None
        self.scale_factors = None
        self._pending = None            # the commit point still open to widen/update events
        self._commit_time = array("d")
        self._commit_inter = array("q")     # intermediate epochs of the event ending there
        self._epoch_time = array("d")       # every covariance epoch: commits and intermediates
        self._files = {}
        self._finished = False
        self._backward_done = False
        self.backward_seconds = None
        # times where a P_prior or P_start differed from the P the log implied (a change of P
        # by hand without a "widen" event; the smoother then trusts the P the filter used)
        self.unlogged_changes = []
        # False while every update is the optimal one for its (dz, H, R): the backward pass then
        # uses the filter's covariances; True after a suboptimal one (module docstring)
        self._own = False
        self._P_filter = None
        self._last_row_time = -np.inf
        self.rebased = 0                # propagations re-composed from the open commit point

    # ------------------------------------------------------------------ context, cleanup
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.cleanup()
        return False

    def cleanup(self):
        """Close and delete the files (idempotent)."""
        for f in self._files.values():
            f.close()
        self._files = {}
        self._tmp.cleanup()

    @property
    def bytes_on_disk(self) -> int:
        return sum(f.count * f.width * 8 for f in self._files.values())

    @property
    def refiltered(self) -> bool:
        """Whether the forward filter made a suboptimal update, so that the smoother runs its
        own Kalman filter about the forward nominal (module docstring)."""
        return self._own

    @property
    def commits(self) -> int:
        return len(self._commit_time)

    @property
    def epochs(self) -> int:
        return len(self._epoch_time)

    # ------------------------------------------------------------------ the hook
    def __call__(self, event):
        if self._finished:
            raise RuntimeError("EpochStore: an event after the backward pass began")
        kind = event["type"]
        if kind == "propagate":
            self._propagate(event)
        elif kind == "update":
            self._update(event)
        elif kind == "widen":
            self._widen(event)
        elif kind == "rows":
            self._rows(event)
        else:
            raise ValueError(f"EpochStore: unknown epoch-log event type {kind!r}")

    def _open_files(self, n):
        if self.n is None:
            self.n = n
            nc = len(compact_index(n))
            self._compact = compact_index(n)
            self._files["commit"] = _Records(self.path / "commits.f64", 1 + 3 * n * n + 3 * n)
            self._files["inter"] = _Records(self.path / "intermediate.f64", 1 + n * n + n + nc)
        elif n != self.n:
            raise ValueError(f"EpochStore: the state count changed from {self.n} to {n}")

    def _new_commit(self, time, Phi_in, P_prior, mean, n_inter=0):
        """A commit point: P_prior / P_post the covariance before / after any update there,
        y_pred the mean error about the prior nominal before it, e_post the mean error about
        the posterior nominal after it (both zero while the forward filter is optimal)."""
        return {"time": float(time), "Phi": Phi_in, "P_prior": P_prior, "P_post": P_prior,
                "dx": np.zeros(self.n), "y_pred": mean, "e_post": mean.copy(),
                "updated": False, "n_inter": n_inter}

    def _write_commit(self, c):
        rec = np.concatenate(([c["time"]], np.ravel(c["Phi"]), np.ravel(c["P_prior"]),
                              np.ravel(c["P_post"]), c["dx"], c["y_pred"], c["e_post"]))
        self._files["commit"].append(rec)
        self._commit_time.append(c["time"])
        self._commit_inter.append(c["n_inter"])
        self._epoch_time.append(c["time"])

    def _rows(self, ev):
        """Solution rows (their nominal state); rows at or before the last stored one (handed
        out again after a re-run) are skipped."""
        t = np.asarray(ev["time"], float)
        new = t > self._last_row_time
        if not new.any():
            return
        self._open_rows(ev)
        columns = []
        for name, width in self._row_fields:      # per row, or one value for every row
            v = np.asarray(ev[name], float)
            v = (v.reshape(len(t), width) if v.size == len(t) * width
                 else np.broadcast_to(v.reshape(1, width), (len(t), width)))
            columns.append(v[new])
        self._files["rows"].append(np.concatenate(columns, axis=1))
        self._last_row_time = float(t[-1])

    def _open_rows(self, ev):
        if "rows" not in self._files:
            self.scale_factors = "s_a" in ev
            self._row_fields = (ROW_FIELDS + (SCALE_FIELDS if self.scale_factors else ())
                                + tuple(f for f in MISALIGNMENT_FIELDS if f[0] in ev)
                                + tuple(f for f in CALIBRATION_FIELDS if f[0] in ev))
            self._files["rows"] = _Records(self.path / "rows.f64",
                                           sum(w for _, w in self._row_fields))

    def _rebased(self, ev, t_commit):
        """A propagation that starts before the open commit point (the engine re-ran from an
        earlier checkpoint for a late measurement and composed its intervals differently):
        the intervals up to t_commit were logged already, so Phi and Q are re-composed from
        there: Phi_kj = Phi_0j Phi_0k^-1, Q_kj = Q_0j - Phi_kj Q_0k Phi_kj^T."""
        times = np.asarray(ev["times"], float)
        k = int(np.argmin(np.abs(times - t_commit)))
        if abs(times[k] - t_commit) > _TIME_EPS or k == len(times) - 1:
            raise ValueError(f"EpochStore: a propagation from t={ev['start']!r} does not pass "
                             f"the open commit point t={t_commit!r} (events out of order?)")
        Phi, Q = np.asarray(ev["Phi"], float), np.asarray(ev["Q"], float)
        Phi_k = np.linalg.solve(Phi[k].T, np.swapaxes(Phi[k + 1:], 1, 2))     # (Phi_0k^-T Phi_0j^T)
        Phi_k = np.swapaxes(Phi_k, 1, 2)
        Q_k = _symmetric(Q[k + 1:] - Phi_k @ Q[k] @ np.swapaxes(Phi_k, 1, 2))
        P_start = _symmetric(Phi[k] @ np.asarray(ev["P_start"], float) @ Phi[k].T + Q[k])
        return dict(ev, start=float(times[k]), times=times[k + 1:], Phi=Phi_k, Q=Q_k,
                    P_start=P_start)

    def _propagate(self, ev):
        c = self._pending
        if c is not None and "start" in ev and ev["start"] < c["time"] - _TIME_EPS:
            ev = self._rebased(ev, c["time"])
            self.rebased += 1
        P_start = np.asarray(ev["P_start"], float)
        Phi = np.asarray(ev["Phi"], float)
        Q = np.asarray(ev["Q"], float)
        times = np.asarray(ev["times"], float)
        rows = ev.get("rows")
        self._open_files(len(P_start))
        n = self.n
        if c is None:
            c = self._new_commit(ev.get("start", times[0]), np.eye(n), P_start, np.zeros(n))
        elif "start" in ev and abs(ev["start"] - c["time"]) > _TIME_EPS:
            raise ValueError(f"EpochStore: a propagation from t={ev['start']!r} after the commit "
                             f"point t={c['time']!r} (events out of order?)")
        if self._own:
            # the filter's P_start against what its logged events imply; an unlogged change is
            # counted and added to the smoother's own covariance as process noise
            dP = P_start - self._P_filter
            if self._check_logged(self._P_filter, P_start, c["time"]):
                c["P_post"] = c["P_post"] + dP
            P0 = c["P_post"]
            self._P_filter = _symmetric(Phi[-1] @ P_start @ Phi[-1].T + Q[-1])
        else:
            # P_start is what the filter propagated from: the posterior (after any widening)
            self._check_logged(c["P_post"], P_start, c["time"])
            c["P_post"] = P_start
            if not c["updated"]:
                c["P_prior"] = P_start
            P0 = P_start
        e0 = c["e_post"]
        self._write_commit(c)
        m = len(times)
        P_end = _symmetric(Phi[-1] @ P0 @ Phi[-1].T + Q[-1])
        if m > 1:
            Phi_j, Phi_m = Phi[:-1], Phi[-1]
            P_j = _symmetric(Phi_j @ P0 @ np.swapaxes(Phi_j, 1, 2) + Q[:-1])
            to_end_T = np.linalg.solve(np.swapaxes(Phi_j, 1, 2),
                                       np.broadcast_to(Phi_m.T, Phi_j.shape))   # Phi_{j->m}^T
            N = P_j @ to_end_T
            k = m - 1
            self._files["inter"].append(np.concatenate(
                (times[:-1, None], N.reshape(k, -1), Phi_j @ e0,
                 P_j.reshape(k, -1)[:, self._compact]), axis=1))
            self._epoch_time.extend(times[:-1].tolist())
        if rows is not None:                # rows inside the event (an older log's form)
            self._rows(rows)
        self._pending = self._new_commit(times[-1], Phi[-1].copy(), P_end, Phi[-1] @ e0, m - 1)

    def _at_commit(self, t, P_prior):
        """The open commit point at time t (a new one, through an identity transition, when
        the open one has been updated already)."""
        c = self._pending
        if c is None:
            self._open_files(len(P_prior))
            c = self._pending = self._new_commit(t, np.eye(self.n), P_prior, np.zeros(self.n))
        elif abs(c["time"] - t) > _TIME_EPS:
            raise ValueError(f"EpochStore: an event at t={t!r} without a propagation to it "
                             f"(the open commit point is t={c['time']!r})")
        elif c["updated"]:
            self._write_commit(c)
            c = self._pending = self._new_commit(t, np.eye(self.n), c["P_post"], c["e_post"])
        return c

    def _widen(self, ev):
        P = np.asarray(ev["P"], float)
        c = self._at_commit(float(ev["time"]), P)
        if self._own:                     # the same covariance added to the smoother's own P
            widened = _symmetric(c["P_post"] + (P - self._P_filter))
            self._P_filter = P
            P = widened
        c["P_prior"] = c["P_post"] = P

    def _check_logged(self, P_expected, P, t, tolerance=1e-9):
        """Whether P differs from what the log implies (an unlogged change: counted)."""
        d = np.sqrt(np.abs(np.diagonal(P)))
        changed = bool(np.any(np.abs(P - P_expected) > tolerance * (d[:, None] * d[None, :])
                              + 1e-300))
        if changed:
            self.unlogged_changes.append(float(t))
        return changed

    def _update(self, ev):
        P_prior = np.asarray(ev["P_prior"], float)
        P_post = np.asarray(ev["P_post"], float)
        dx = np.asarray(ev["dx"], float).ravel().copy()
        c = self._at_commit(float(ev["time"]), P_prior)
        H = ev.get("H")
        if not self._own and H is not None and not _optimal(P_prior, P_post, dx, ev):
            # a suboptimal forward update (Schmidt-consider states, or any other gain): from
            # here on the smoother runs its own Kalman filter about the forward nominal
            self._own = True
            self._P_filter = P_prior
        if self._own:
            if H is None:
                raise ValueError("EpochStore: an update without dz, H, R after a suboptimal one")
            self._check_logged(self._P_filter, P_prior, c["time"])
            P_m, y_m = c["P_post"], c["e_post"]
            H, R = np.asarray(H, float), np.asarray(ev["R"], float)
            PHt = P_m @ H.T
            K = np.linalg.solve(H @ PHt + R, PHt.T).T
            y_p = y_m + K @ (np.asarray(ev["dz"], float) - H @ y_m)
            IKH = np.eye(self.n) - K @ H
            c["P_post"] = _symmetric(IKH @ P_m @ IKH.T + K @ R @ K.T)
            c["e_post"] = decompose(y_p, dx, self.attitude)
            self._P_filter = P_post
        else:
            self._check_logged(c["P_post"], P_prior, c["time"])
            c["P_prior"], c["P_post"] = P_prior, P_post
        c["dx"] = dx
        c["updated"] = True

    def finish(self):
        """No more events: write the last commit point (idempotent)."""
        if self._finished:
            return
        if self._pending is None:
            raise ValueError("EpochStore: the epoch log is empty (was the Navigator given "
                             "epoch_log=store, and finish() called?)")
        self._write_commit(self._pending)
        self._pending = None
        self._finished = True

    # ------------------------------------------------------------------ backward pass
def smooth(log, layout: em.StateLayout, frame=None, block_rows=BLOCK_ROWS,
           position_std_bound=DEFAULT_QUALITY_POSITION_STD):
    """The smoothed solution of a Navigator's epoch log, in blocks (EpochStore.smoothed_rows):
    `log` is an EpochStore the navigator logged to (finish() called on the navigator), or the
    events themselves (e.g. a list filled by epoch_log=events.append), stored to a temporary
    EpochStore first. position_std_bound (m): the `quality` column's bound."""
    if isinstance(log, EpochStore):
        yield from log.smoothed_rows(layout, frame, block_rows, position_std_bound)
        return
    with EpochStore() as store:
        for event in log:
            store(event)
        yield from store.smoothed_rows(layout, frame, block_rows, position_std_bound)


def smooth_log(log, layout: em.StateLayout, frame=None) -> dict | None:
    """smooth() with every block concatenated into one dict (short logs), or None without rows."""
    blocks = list(smooth(log, layout, frame))
    if not blocks:
        return None
    return {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}
