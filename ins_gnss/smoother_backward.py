"""The smoother's backward pass over the EpochStore's files (smoother.py derives it): the RTS
recursion back through the commit points in blocks, the smoothed error and covariance at every
commit and intermediate covariance epoch written back to disk, and the smoothed solution rows
(the forward rows' nominal corrected by the interpolated smoothed error). A mixin of
smoother.EpochStore, with the record files and the error composition both halves use.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from . import error_model as em
from . import calibration_solution, frames
from .solution import DEFAULT_QUALITY_POSITION_STD, to_user_frames

_TIME_EPS = 1e-9               # s: times closer than this are the same epoch
MAX_BLOCK_EPOCHS = 4096        # intermediate epochs held at once in the backward pass
MAX_BLOCK_COMMITS = 1024       # commit points held at once in the backward pass
BLOCK_ROWS = 20000             # solution rows per output block
ROW_FIELDS = (("time", 1), ("C_b_t", 9), ("v_tb_t", 3), ("r_tb_t", 3), ("b_a", 3), ("b_g", 3))
SCALE_FIELDS = (("s_a", 3), ("s_g", 3))
MISALIGNMENT_FIELDS = (("m_a", 6), ("m_g", 6))
CALIBRATION_FIELDS = calibration_solution.FIELDS


class _Records:
    """An append-only file of fixed-width float64 records, read back by index ranges."""

    def __init__(self, path: Path, width: int):
        self.path, self.width, self.count = path, int(width), 0
        self._fh = open(path, "w+b")

    def append(self, values):
        values = np.ascontiguousarray(values, dtype=np.float64).reshape(-1, self.width)
        self._fh.seek(0, 2)
        self._fh.write(memoryview(values).cast("B"))
        self.count += len(values)

    def read(self, lo, hi) -> np.ndarray:
        out = np.empty((max(0, hi - lo), self.width))
        if len(out):
            self._fh.seek(lo * self.width * 8)
            self._fh.readinto(memoryview(out).cast("B"))
        return out

    def write_at(self, lo, values):
        values = np.ascontiguousarray(values, dtype=np.float64).reshape(-1, self.width)
        self._fh.seek(lo * self.width * 8)
        self._fh.write(memoryview(values).cast("B"))

    def close(self):
        self._fh.close()


def _symmetric(P):
    return 0.5 * (P + np.swapaxes(P, -1, -2))


def _scaled_inverse(P):
    """P^-1 of symmetric positive definite matrices (..., n, n), inverted as the correlation
    matrix D^-1 P D^-1 (D = sqrt(diag P)) so that states of very different units (rad^2 and
    m^2) do not spoil the conditioning."""
    d = np.sqrt(np.maximum(np.diagonal(P, axis1=-2, axis2=-1), 1e-300))
    scale = d[..., :, None] * d[..., None, :]
    return _symmetric(np.linalg.inv(P / scale) / scale)


def compose(s, dx, attitude=em.PSI):
    """y = s (+) dx for error vectors (n,): the `attitude` block log(exp([s_psi x])
    exp([dpsi x])) (rotation vectors, rad), every other block added (attitude=None: all)."""
    y = s + dx
    if attitude is not None and np.any(dx[attitude]):
        y[attitude] = frames.rotation_vector(frames.rotation_matrix(s[attitude])
                                             @ frames.rotation_matrix(dx[attitude]))
    return y


def decompose(y, dx, attitude=em.PSI):
    """s with s (+) dx = y (compose's inverse): exp([s_psi x]) = exp([y_psi x]) exp(-[dpsi x])."""
    s = y - dx
    if attitude is not None and np.any(dx[attitude]):
        s[attitude] = frames.rotation_vector(frames.rotation_matrix(y[attitude])
                                             @ frames.rotation_matrix(dx[attitude]).T)
    return s


class BackwardPass:
    """The backward pass and the smoothed outputs (module docstring)."""

    def backward(self):
        """The RTS pass (module docstring), last commit point first: writes, for every
        covariance epoch, the smoothed error about the nominal before and after any update
        there and its compact covariance, and the full smoothed covariance at every commit
        point (idempotent)."""
        if self._backward_done:
            return
        started = time.perf_counter()
        self.finish()
        n, nc, K = self.n, len(self._compact), self.commits
        self._files["smoothed"] = _Records(self.path / "smoothed.f64", 2 * n + nc)
        self._files["smoothed_P"] = _Records(self.path / "smoothed_P.f64", n * n)
        inter = np.frombuffer(self._commit_inter, dtype=np.int64)
        self._inter_end = np.cumsum(inter)                # intermediates up to event k's end
        self._commit_epoch = np.arange(K) + self._inter_end    # epoch index of commit k
        carry, hi = None, K
        while hi > 0:
            lo, total = hi - 1, int(inter[hi - 1])
            while (lo > 0 and hi - lo < MAX_BLOCK_COMMITS
                   and total + int(inter[lo - 1]) <= MAX_BLOCK_EPOCHS):
                lo -= 1
                total += int(inter[lo])
            carry = self._backward_block(lo, hi, carry)
            hi = lo
        self._backward_done = True
        self.backward_seconds = time.perf_counter() - started

    def _backward_block(self, lo, hi, carry):
        """Smooth commit points lo..hi-1 and the intermediate epochs of their events. carry:
        (lambda_hi, Lambda_hi, Phi_hi) of commit hi (None: hi - 1 is the last commit point);
        returns commit lo's."""
        n, nn, count = self.n, self.n * self.n, hi - lo
        rec = self._files["commit"].read(lo, hi)
        Phi = rec[:, 1:1 + nn].reshape(count, n, n)
        P_prior = rec[:, 1 + nn:1 + 2 * nn].reshape(count, n, n)
        P_post = rec[:, 1 + 2 * nn:1 + 3 * nn].reshape(count, n, n)
        at = 1 + 3 * nn
        dx, y_pred, e_post = rec[:, at:at + n], rec[:, at + n:at + 2 * n], rec[:, at + 2 * n:]
        P_inv = _scaled_inverse(P_prior)
        s_all, y_all = np.empty((count, n)), np.empty((count, n))
        P_all = np.empty((count, n, n))
        lam, Lam = np.zeros((count, n)), np.zeros((count, n, n))
        for i in range(count - 1, -1, -1):
            if carry is None:
                s, P_s = e_post[i].copy(), P_post[i]
            else:
                lam_next, Lam_next, Phi_next = carry
                B = Phi_next @ P_post[i]                    # Phi_{k+1} P+_k
                s = e_post[i] + B.T @ lam_next
                P_s = _symmetric(P_post[i] + B.T @ Lam_next @ B)
            y = compose(s, dx[i], self.attitude) if dx[i].any() else s
            s_all[i], y_all[i], P_all[i] = s, y, P_s
            if lo + i == 0:
                break
            lam[i] = P_inv[i] @ (y - y_pred[i])
            Lam[i] = _symmetric(P_inv[i] @ (P_s - P_prior[i]) @ P_inv[i])
            carry = (lam[i], Lam[i], Phi[i])
        self._write_block(lo, hi, s_all, y_all, P_all, lam, Lam)
        return carry

    def _write_block(self, lo, hi, s, y, P, lam, Lam):
        """Write the smoothed records of commits lo..hi-1 and of their events' intermediate
        epochs (which come before each commit in epoch order)."""
        n, cidx = self.n, self._compact
        first_inter = int(self._inter_end[lo - 1]) if lo > 0 else 0
        last_inter = int(self._inter_end[hi - 1])
        base = int(self._commit_epoch[lo]) - (int(self._inter_end[lo]) - first_inter)
        out = np.empty((int(self._commit_epoch[hi - 1]) + 1 - base, 2 * n + len(cidx)))
        at_commit = self._commit_epoch[lo:hi] - base
        out[at_commit, :n] = y
        out[at_commit, n:2 * n] = s
        out[at_commit, 2 * n:] = P.reshape(len(P), -1)[:, cidx]
        if last_inter > first_inter:
            rec = self._files["inter"].read(first_inter, last_inter)
            N = rec[:, 1:1 + n * n].reshape(-1, n, n)
            mean = rec[:, 1 + n * n:1 + n * n + n]
            P_j = rec[:, 1 + n * n + n:]
            owner = np.repeat(np.arange(hi - lo),
                              np.diff(np.concatenate(([first_inter], self._inter_end[lo:hi]))))
            x = mean + np.einsum("jab,jb->ja", N, lam[owner])
            NL = N @ Lam[owner]
            core = NL[:, :9] @ np.swapaxes(N[:, :9], 1, 2)          # psi, v, r blocks
            extra = np.einsum("jab,jab->ja", NL[:, 9:], N[:, 9:])    # diagonal from b_a on
            blocks = np.concatenate([core[:, sl, sl].reshape(len(N), 9) for sl in
                                     (em.PSI, em.VEL, em.POS)], axis=1)
            mask = np.ones(len(out), bool)
            mask[at_commit] = False
            out[mask, :n] = x
            out[mask, n:2 * n] = x
            out[mask, 2 * n:] = P_j + np.concatenate((blocks, extra), axis=1)
        self._files["smoothed"].write_at(base, out)
        self._files["smoothed_P"].write_at(lo, P.reshape(len(P), -1))

    # ------------------------------------------------------------------ results
    def smoothed_commits(self) -> dict:
        """At every commit point: time (K,), dx_post (K, n) the smoothed error about the forward
        nominal after the update there (s_k), dx_prior (K, n) about the nominal before it
        (y^s_k), P (K, n, n) their covariance. Loads K n^2 values: for tests and short logs."""
        self.backward()
        n, K = self.n, self.commits
        sm = self._files["smoothed"].read(0, self.epochs)[self._commit_epoch]
        return {"time": np.frombuffer(self._commit_time, dtype=np.float64).copy(),
                "dx_prior": sm[:, :n], "dx_post": sm[:, n:2 * n],
                "P": self._files["smoothed_P"].read(0, K).reshape(K, n, n)}

    def smoothed_epochs(self) -> dict:
        """At every covariance epoch: time, dx_prior, dx_post (equal except at updates) and
        P_compact (solution.compact_covariance's entries). For tests and short logs."""
        self.backward()
        n = self.n
        sm = self._files["smoothed"].read(0, self.epochs)
        return {"time": np.frombuffer(self._epoch_time, dtype=np.float64).copy(),
                "dx_prior": sm[:, :n], "dx_post": sm[:, n:2 * n], "P_compact": sm[:, 2 * n:]}

    def smoothed_rows(self, layout: em.StateLayout, frame=None, block_rows=BLOCK_ROWS,
                      position_std_bound=DEFAULT_QUALITY_POSITION_STD):
        """The smoothed solution, in blocks of up to block_rows rows, oldest first: the forward
        rows' nominal corrected by the interpolated smoothed error (module docstring). Blocks are
        dicts of t-frame arrays (solution.Recorder.KEYS), or with `frame` the solution columns
        (solution.to_user_frames, as Navigator.take_solution gives; with position_std_bound
        the `quality` column from the smoothed sigma)."""
        self.backward()
        if layout.n != self.n:
            raise ValueError(f"smoothed_rows: layout has {layout.n} states, the log {self.n}")
        rows = self._files.get("rows")
        if rows is None:
            return
        epoch_time = np.frombuffer(self._epoch_time, dtype=np.float64)
        n = self.n
        shifted_until = -np.inf       # the clock-offset states' shifted epochs kept increasing
        for lo in range(0, rows.count, block_rows):
            rec = rows.read(lo, min(rows.count, lo + block_rows))
            t = rec[:, 0]
            right = np.searchsorted(epoch_time, t - _TIME_EPS, side="left")
            right = np.clip(right, 1, len(epoch_time) - 1)
            e0, e1 = int(right.min()) - 1, int(right.max()) + 1
            sm = self._files["smoothed"].read(e0, e1)
            a, b = sm[right - 1 - e0], sm[right - e0]
            t_a, t_b = epoch_time[right - 1], epoch_time[right]
            w = np.clip((t - t_a) / np.where(t_b > t_a, t_b - t_a, 1.0), 0.0, 1.0)[:, None]
            dx = (1.0 - w) * a[:, n:2 * n] + w * b[:, :n]       # after the left epoch's update
            P_compact = (1.0 - w) * a[:, 2 * n:] + w * b[:, 2 * n:]
            data = self._corrected(rec, dx, layout)
            data["P_compact"] = P_compact
            if frame is None:
                yield data
                continue
            out = to_user_frames(frame, data, position_std_bound, layout)
            out, shifted_until = calibration_solution.increasing(out, shifted_until)
            if len(out["time"]):
                yield out

    def _corrected(self, rec, dx, layout):
        """Row nominals (records) corrected by their error estimates dx (NavState.corrected,
        vectorized)."""
        k = len(rec)
        cols, at = {}, 0
        for name, width in self._row_fields:
            cols[name] = rec[:, at:at + width]
            at += width
        data = {"time": cols["time"][:, 0].copy(),
                "C_b_t": frames.rotation_matrices(dx[:, em.PSI]) @ cols["C_b_t"].reshape(k, 3, 3),
                "v_tb_t": cols["v_tb_t"] + dx[:, layout["v"]],
                "r_tb_t": cols["r_tb_t"] + dx[:, layout["r"]],
                "b_a": cols["b_a"] + dx[:, layout["b_a"]],
                "b_g": cols["b_g"] + dx[:, layout["b_g"]]}
        if self.scale_factors:
            data["s_a"] = cols["s_a"] + dx[:, layout["s_a"]]
            data["s_g"] = cols["s_g"] + dx[:, layout["s_g"]]
        for block, _ in MISALIGNMENT_FIELDS:        # consider states too: the smoother estimates
            if block in cols:                       # them (module docstring)
                data[block] = cols[block] + dx[:, layout[block]]
        data.update(calibration_solution.corrected(cols, dx, layout))
        return data
