"""The fixed-interval smoother (ins_gnss.smoother).

1. A linear-Gaussian system run through a closed-loop (reset) filter that writes the Navigator's
   epoch-log events: the smoothed states and covariances equal the batch least-squares solution
   (the exact smoother: one linear solve over every epoch at once), including updates with
   intermediate covariance epochs between them, two updates at one epoch, an update at the
   start and covariances widened by hand.
2. The INS: smoothed runs are more accurate than the forward filter, continuous across updates,
   honest (3 sigma) in an outage, independent of the covariance grid, of how the data are
   pushed (late fixes), and of IMU gaps and gate recoveries; the store cleans up after itself.
"""
import os
import sys

import numpy as np
import pytest

from ins_gnss import simulate, smoother, smoother_backward
from ins_gnss.pipeline import navigate
from ins_gnss.solution import compact_index

from support.error_model_oracles import expm
from support.helpers import solution_errors
from support.scenarios import as_inputs

# ---------------------------------------------------------------- 1. linear-Gaussian reference
N_TOY = 11          # >= 9: the compact covariance has 3x3 blocks for states 0..8
DT = 0.1


def _spd(rng, n, scale):
    A = rng.normal(size=(n, n))
    return scale * (A @ A.T / n + 0.1 * np.eye(n))


def toy_run(rng, n_commits=14, consider=()):
    """A closed-loop filter on x_{j+1} = F_j x_j + w_j with measurements z = H x + v at commit
    points, writing epoch-log events. Returns (events, epochs, batch problem, final P): epochs
    lists, per epoch of the smoother (epoch order), the batch node, the nominal before and after
    any update there and whether it is a commit point. `consider`: states whose gain rows the
    filter zeroes (a Schmidt-consider filter, suboptimal; P by the Joseph form)."""
    n = N_TOY
    F_c = 0.4 * rng.normal(size=(n, n)) - 0.3 * np.eye(n)
    m0 = rng.normal(size=n)
    P0 = _spd(rng, n, 1.0)
    x_true = rng.multivariate_normal(m0, P0)
    nominal, P = m0.copy(), P0.copy()
    events = []
    # batch problem: nodes with transitions (a, b, F, Q), measurements (node, H, R, z)
    transitions, measurements = [], []
    node = 0
    epochs = []          # (node, nominal before, nominal after) per smoother epoch

    def update(t):
        nonlocal nominal, P
        H = rng.normal(size=(3, n))
        R = _spd(rng, 3, 0.3)
        z = H @ x_true + rng.multivariate_normal(np.zeros(3), R)
        dz = z - H @ nominal
        S = H @ P @ H.T + R
        K = np.linalg.solve(S, H @ P).T
        K[list(consider)] = 0.0
        dx = K @ dz
        I_KH = np.eye(n) - K @ H
        P_post = I_KH @ P @ I_KH.T + K @ R @ K.T
        events.append({"type": "update", "time": t, "P_prior": P.copy(), "P_post": P_post,
                       "dx": dx, "dz": dz, "H": H, "R": R})
        measurements.append((node, H, R, z))
        before = nominal.copy()
        nominal, P = nominal + dx, P_post
        return before

    def widen(t):
        nonlocal node, P, x_true
        dP = _spd(rng, n, 0.05)
        x_true = x_true + rng.multivariate_normal(np.zeros(n), dP)
        transitions.append((node, node + 1, np.eye(n), dP))
        node += 1
        P = P + dP
        events.append({"type": "widen", "time": t, "reason": "test", "P": P.copy()})

    t = 0.0
    before = update(t)                            # an update at the start, before any propagation
    epochs.append((node, before, nominal.copy(), True))
    for c in range(1, n_commits):
        m = int(rng.integers(1, 6))               # covariance intervals in this event
        Phi_0, Q_0 = np.eye(n), np.zeros((n, n))
        Phis, Qs, times, inter = [], [], [], []
        P_start, x_nom, t_prev = P.copy(), nominal.copy(), t
        for j in range(m):
            F = expm((F_c + 0.1 * rng.normal(size=(n, n))) * DT)
            Q = _spd(rng, n, 0.02)
            x_true = F @ x_true + rng.multivariate_normal(np.zeros(n), Q)
            x_nom = F @ x_nom
            Phi_0, Q_0 = F @ Phi_0, F @ Q_0 @ F.T + Q
            Phis.append(Phi_0)
            Qs.append(Q_0)
            t += DT
            times.append(t)
            transitions.append((node, node + 1, F, Q))
            node += 1
            if j < m - 1:
                inter.append((node, x_nom.copy(), x_nom.copy(), False))
        events.append({"type": "propagate", "start": t_prev,
                       "times": np.array(times), "Phi": np.array(Phis), "Q": np.array(Qs),
                       "P_start": P_start})
        P = Phi_0 @ P_start @ Phi_0.T + Q_0
        nominal = x_nom
        epochs.extend(inter)
        if rng.random() < 0.3:
            widen(t)
        before = nominal.copy()
        if rng.random() < 0.8:
            before = update(t)
            if rng.random() < 0.25:               # a second update at the same epoch
                epochs.append((node, before, nominal.copy(), True))
                before = update(t)
        epochs.append((node, before, nominal.copy(), True))
    return events, epochs, (m0, P0, transitions, measurements, node + 1), P


def batch_smoother(m0, P0, transitions, measurements, n_nodes):
    """Mean and covariance of every node given all data: the minimum of the quadratic cost
    |x_0 - m0|^2_P0^-1 + sum |x_b - F x_a|^2_Q^-1 + sum |z - H x|^2_R^-1 (one dense solve)."""
    n = N_TOY
    J = np.zeros((n_nodes * n, n_nodes * n))
    h = np.zeros(n_nodes * n)
    blk = lambda i: slice(i * n, (i + 1) * n)
    W0 = np.linalg.inv(P0)
    J[blk(0), blk(0)] += W0
    h[blk(0)] += W0 @ m0
    for a, b, F, Q in transitions:
        W = np.linalg.inv(Q)
        J[blk(a), blk(a)] += F.T @ W @ F
        J[blk(a), blk(b)] -= F.T @ W
        J[blk(b), blk(a)] -= W @ F
        J[blk(b), blk(b)] += W
    for i, H, R, z in measurements:
        W = np.linalg.inv(R)
        J[blk(i), blk(i)] += H.T @ W @ H
        h[blk(i)] += H.T @ W @ z
    cov = np.linalg.inv(J)
    mean = cov @ h
    return mean.reshape(n_nodes, n), np.array([cov[blk(i), blk(i)] for i in range(n_nodes)])


@pytest.mark.parametrize("seed, consider", [(1, ()), (2, ()), (3, ()), (4, (9, 10))],
                         ids=["1", "2", "3", "schmidt"])
def test_closed_loop_smoother_equals_batch_least_squares(seed, consider, monkeypatch):
    """Also with a suboptimal (Schmidt-consider) forward filter: the smoother then runs its own
    Kalman filter about the forward nominal and is still the exact smoother."""
    rng = np.random.default_rng(seed)
    events, epochs, problem, _ = toy_run(rng, consider=consider)
    mean, cov = batch_smoother(*problem)
    # small blocks, so that the backward pass crosses block boundaries
    monkeypatch.setattr(smoother_backward, "MAX_BLOCK_COMMITS", 3)
    monkeypatch.setattr(smoother_backward, "MAX_BLOCK_EPOCHS", 4)
    with smoother.EpochStore(attitude=None) as store:
        for event in events:
            store(event)
        ep = store.smoothed_epochs()
        commits = store.smoothed_commits()
        assert store.refiltered == bool(consider)
    assert len(ep["time"]) == len(epochs)
    for k, (node, before, after, _) in enumerate(epochs):
        np.testing.assert_allclose(before + ep["dx_prior"][k], mean[node], rtol=0, atol=1e-9)
        np.testing.assert_allclose(after + ep["dx_post"][k], mean[node], rtol=0, atol=1e-9)
        np.testing.assert_allclose(ep["P_compact"][k], cov[node].ravel()[compact_index(N_TOY)],
                                   rtol=1e-8, atol=1e-11)
    commit_nodes = [node for node, _, _, is_commit in epochs if is_commit]
    assert len(commit_nodes) == len(commits["time"])
    for k, node in enumerate(commit_nodes):
        np.testing.assert_allclose(commits["P"][k], cov[node], rtol=1e-8, atol=1e-11)
    # the run has what it should test: widening, a double update, intermediate epochs
    kinds = [e["type"] for e in events]
    assert "widen" in kinds and len(commit_nodes) > len(set(commit_nodes))
    assert len(epochs) > len(commit_nodes)


def test_smoothing_without_future_data_changes_nothing_at_the_end():
    """The last epoch: smoothed equals filtered (s_K = 0, Ps_K = P+_K)."""
    rng = np.random.default_rng(5)
    events, epochs, _, P_end = toy_run(rng, n_commits=4)
    with smoother.EpochStore(attitude=None) as store:
        for event in events:
            store(event)
        c = store.smoothed_commits()
    np.testing.assert_array_equal(c["dx_post"][-1], 0.0)
    np.testing.assert_allclose(c["P"][-1], P_end, rtol=0, atol=0)


def test_an_unlogged_covariance_change_is_noticed():
    """A widening without its "widen" event: the store counts it (and trusts the P the filter
    used, which the next event carries)."""
    rng = np.random.default_rng(2)
    events, _, _, _ = toy_run(rng)
    with smoother.EpochStore(attitude=None) as store:
        for event in events:
            store(event)
        assert store.unlogged_changes == []
    with smoother.EpochStore(attitude=None) as store:
        for event in events:
            if event["type"] != "widen":
                store(event)
        assert len(store.unlogged_changes) == sum(e["type"] == "widen" for e in events)


# ---------------------------------------------------------------- 2. the INS
CAR = dict(profile="car", duration=240.0, imu_rate=100.0, gnss_rate=1.0, imu_errors="mems",
           gnss_sigma_h=1.5, gnss_sigma_v=1.5, gnss_sigma_vel=0.1, perturb_initial=True, seed=7,
           outages=[(120.0, 60.0)])


def truth_table(result):
    tr = result.truth
    euler = tr.euler_deg
    v = tr.states.v_eb_n
    return {"time": tr.time, "lat": tr.lat_deg, "lon": tr.lon_deg, "height": tr.height,
            "vel_n": v[:, 0], "vel_e": v[:, 1], "vel_d": v[:, 2],
            "roll": euler[:, 0], "pitch": euler[:, 1], "yaw": euler[:, 2]}


def run_both(imu, gnss, config, store_dir=None):
    """(forward solution, smoothed solution, summary, events seen) of one run."""
    blocks, smoothed = [], []
    summary = None
    with smoother.EpochStore(store_dir) as store:
        seen = []

        def log(event):
            seen.append((event["type"], event.get("reason")))
            store(event)

        summary = navigate(config, imu, gnss, sink=blocks.append, epoch_log=log)
        nav = summary.navigator
        smoothed = list(smoother.smooth(store, nav.layout, nav.frame))
        summary.unlogged = list(store.unlogged_changes)
    cat = lambda bs: {k: np.concatenate([b[k] for b in bs]) for k in bs[0]}
    return cat(blocks), cat(smoothed), summary, seen


@pytest.fixture(scope="module")
def car():
    result = simulate.simulate(**CAR)
    imu, gnss, config = as_inputs(result)
    forward, smoothed, summary, _ = run_both(imu, gnss, config)
    return result, imu, gnss, config, forward, smoothed, summary


def horizontal(err):
    return np.hypot(err["pos_ned"][:, 0], err["pos_ned"][:, 1])


def test_smoothed_beats_forward_and_is_honest_in_an_outage(car):
    """MEMS car, 60 s outage: the smoothed solution keeps the forward one's rows and columns,
    its horizontal RMS is under 70 % of the forward one's, its largest error in the outage under
    a third, attitude RMS better; >= 90 % of the outage epochs lie inside 3 sigma in position
    (the issue's figure) and >= 90 % of all epochs in every position, velocity and attitude axis
    (one run: the Monte-Carlo NEES of test_consistency.py is the statistical test)."""
    result, _, _, _, forward, smoothed, summary = car
    assert list(smoothed) == list(forward)
    np.testing.assert_array_equal(smoothed["time"], forward["time"])
    truth = truth_table(result)
    e_f, e_s = solution_errors(forward, truth), solution_errors(smoothed, truth)
    h_f, h_s = horizontal(e_f), horizontal(e_s)
    rms = lambda x: float(np.sqrt(np.mean(x ** 2)))
    assert rms(h_s) < 0.7 * rms(h_f), (rms(h_s), rms(h_f))
    t0 = result.t0
    outage = (e_s["time"] > t0 + 120.0) & (e_s["time"] < t0 + 180.0)
    assert h_s[outage].max() < h_f[outage].max() / 3.0, (h_s[outage].max(), h_f[outage].max())
    assert np.all(rms(e_s["att"]) < rms(e_f["att"]))
    for key in ("pos", "vel", "att"):
        inside = np.abs(e_s[f"{key}_ned" if key != "att" else key]) <= 3 * e_s[f"{key}_std"]
        if key == "pos":
            assert np.all(inside[outage].mean(axis=0) >= 0.9), inside[outage].mean(axis=0)
        assert np.all(inside.mean(axis=0) >= 0.9), (key, inside.mean(axis=0))


def test_smoothed_trajectory_is_continuous_across_updates(car):
    """The forward position jumps at every fix by its correction; the smoothed one does not:
    r_{i+1} - r_i - (v_i + v_{i+1}) dt / 2 over the IMU intervals with a fix is under 1 mm
    (measured 0.1 mm, as between fixes), where the forward solution's 90th percentile is
    decimetres (measured 0.38 m): y^s_k (+) x^-_k = s_k (+) x^+_k."""
    result, _, _, config, forward, smoothed, summary = car
    nav = summary.navigator
    import pymap3d
    def jumps(sol):
        n, e, d = pymap3d.geodetic2ned(sol["lat"], sol["lon"], sol["height"],
                                       sol["lat"][0], sol["lon"][0], sol["height"][0])
        r = np.column_stack([n, e, d])
        v = np.column_stack([sol["vel_n"], sol["vel_e"], sol["vel_d"]])
        dt = np.diff(sol["time"])[:, None]
        return np.linalg.norm(np.diff(r, axis=0) - 0.5 * (v[1:] + v[:-1]) * dt, axis=1)
    fixes = np.unique([u.time for u in nav.updates if u.accepted])
    t = smoothed["time"]
    at_fix = np.zeros(len(t) - 1, bool)            # the row intervals (t_i, t_i+1] with a fix
    at_fix[np.searchsorted(t, fixes[(fixes > t[0]) & (fixes <= t[-1])]) - 1] = True
    assert at_fix.sum() > 100
    j_f, j_s = jumps(forward), jumps(smoothed)
    assert np.percentile(j_f[at_fix], 90) > 0.05, np.percentile(j_f[at_fix], 90)
    assert j_s[at_fix].max() < 0.001, j_s[at_fix].max()


def test_smoothed_solution_does_not_depend_on_the_covariance_grid(car):
    """The rows between covariance epochs are interpolated: with a covariance epoch at every
    IMU sample (0.01 s) instead of every 0.1 s, the smoothed positions differ by < 2 cm (the
    difference of the two linearizations; the smoothed errors themselves are ~0.4 m)."""
    result, imu, gnss, config, _, coarse, _ = car
    _, fine, _, _ = run_both(imu, gnss,
                             config.with_values({"filter": {"covariance_interval": 0.01}}))
    np.testing.assert_array_equal(fine["time"], coarse["time"])
    from test_streaming import position_difference
    assert position_difference(fine, coarse) < 0.02, position_difference(fine, coarse)


def test_streamed_with_late_fixes_smooths_like_the_batch_run(car):
    """Samples pushed a few at a time, each fix 0.1 s late (re-runs from checkpoints), with
    reads in between: the epoch log holds only final events, so the smoothed solution equals
    the batch run's to 1e-6 m."""
    from ins_gnss.initialization import find_start
    from ins_gnss.navigator import Navigator
    from ins_gnss.pipeline import observations
    from test_streaming import position_difference
    result, imu, gnss, config, _, batch, _ = car
    start = find_start(config, imu, gnss)
    with smoother.EpochStore() as store:
        nav = Navigator(config, start.initial, frame=start.frame,
                        previous_imu_time=start.previous_imu_time, epoch_log=store)
        fixes = list(observations(config, gnss, range(start.next_fix, len(gnss))))
        k = 0
        for i in range(start.first_imu, len(imu), 7):
            j = min(i + 7, len(imu))
            while k < len(fixes) and fixes[k].time <= imu.time[j - 1] - 0.1:
                nav.push_gnss(fixes[k])
                k += 1
            nav.push_imu_array(imu.time[i:j], imu.dtheta_b[i:j], imu.dv_b[i:j])
            if i % 70 == 0:
                nav.position
        for fix in fixes[k:]:
            nav.push_gnss(fix)
        nav.finish()
        streamed = smoother.smooth_log(store, nav.layout, nav.frame)
    assert position_difference(streamed, batch) < 1e-6


@pytest.fixture(scope="module")
def faults(tmp_path_factory):
    """A MEMS car (GNSS velocity) with a 2 s IMU hole at 100 s and a permanent 20 m step in
    the positions from 150 s (a gate recovery 90 s later)."""
    result = simulate.simulate(**dict(CAR, duration=300.0, outages=(), seed=12))
    imu, gnss, config = as_inputs(result)
    t = imu.time
    hole = (t > result.t0 + 100.0) & (t <= result.t0 + 102.0)
    imu = type(imu)("sim", t[~hole], imu.dtheta_b[~hole], imu.dv_b[~hole], "increments")
    lat = gnss.lat.copy()
    lat[gnss.time >= result.t0 + 150.0] += np.degrees(20.0 / 6.36e6)
    gnss = type(gnss)("sim", gnss.time, lat, gnss.lon, gnss.height, gnss.sigma_ned,
                      gnss.vel_ned, gnss.sigma_vel)
    return result, run_both(imu, gnss, config)


def test_imu_gap_and_gate_recovery_are_logged_and_smoothed(faults):
    """The gap's widened P and the recovery's are logged as "widen" events (no covariance
    change goes unlogged); before the step the smoothed solution beats the forward one and is
    inside 3 sigma on >= 90 % of epochs (through the gap's end), and after the recovery it
    follows the stepped fixes as the forward one does."""
    result, (forward, smoothed, summary, seen) = faults
    assert ("widen", "imu_gap") in seen and ("widen", "gate_recovery") in seen
    assert summary.unlogged == []
    assert len(summary.navigator.gaps) == 1 and summary.navigator.recoveries >= 1
    truth = truth_table(result)
    e_f, e_s = solution_errors(forward, truth), solution_errors(smoothed, truth)
    before = e_s["time"] < result.t0 + 150.0
    rms = lambda e: float(np.sqrt(np.mean(horizontal(e)[before] ** 2)))
    assert rms(e_s) < rms(e_f), (rms(e_s), rms(e_f))
    inside = np.abs(e_s["pos_ned"]) <= 3 * e_s["pos_std"]
    assert np.all(inside[before].mean(axis=0) >= 0.9), inside[before].mean(axis=0)
    gap_end = summary.navigator.gaps[0][1]
    after_gap = np.flatnonzero(e_s["time"] >= gap_end)[0]
    assert np.all(inside[after_gap:after_gap + 100]), "outside 3 sigma after the gap"
    end = e_s["time"] >= e_s["time"][-1] - 30.0
    assert np.all(np.abs(e_s["pos_ned"][end, 0] - 20.0) < 2.0)


# ---------------------------------------------------------------- the store's files
def store_dirs(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("ins_gnss_smooth_"))


def test_store_is_removed_on_success_error_and_ctrl_c(car, tmp_path, monkeypatch):
    """smooth_navigate's temporary directory is gone after a run that succeeds, one that fails
    in the forward pass, and one interrupted (KeyboardInterrupt, as Ctrl-C raises) in the forward
    pass and in the backward pass."""
    from ins_gnss.pipeline import smooth_navigate
    _, imu, gnss, config, _, _, _ = car
    short = type(imu)("sim", imu.time[:3000], imu.dtheta_b[:3000], imu.dv_b[:3000], "increments")
    seen = []
    smooth_navigate(config, short, gnss, lambda b: seen.append(store_dirs(tmp_path)),
                    store_dir=tmp_path)
    assert seen and seen[0] and store_dirs(tmp_path) == []      # it existed during the run
    calls = [0]
    real_call = smoother.EpochStore.__call__

    def failing(exc, after):
        def call(self, event):
            calls[0] += 1
            if calls[0] == after:
                raise exc
            return real_call(self, event)
        return call

    for exc in (ValueError("disk full"), KeyboardInterrupt()):
        calls[0] = 0
        monkeypatch.setattr(smoother.EpochStore, "__call__", failing(exc, 50))
        with pytest.raises(type(exc)):
            smooth_navigate(config, short, gnss, lambda b: None, store_dir=tmp_path)
        assert store_dirs(tmp_path) == []
    monkeypatch.setattr(smoother.EpochStore, "__call__", real_call)

    def interrupted(self):
        raise KeyboardInterrupt
    monkeypatch.setattr(smoother.EpochStore, "_backward_block", lambda *a: interrupted(a))
    with pytest.raises(KeyboardInterrupt):
        smooth_navigate(config, short, gnss, lambda b: None, store_dir=tmp_path)
    assert store_dirs(tmp_path) == []


@pytest.mark.parametrize("signal_name, status, line", [
    ("SIGINT", 130, "ins-gnss: interrupted"), ("SIGTERM", 143, "ins-gnss: terminated")])
@pytest.mark.slow
def test_ctrl_c_during_a_smoothed_run_leaves_nothing(car, tmp_path, signal_name, status, line):
    """A real SIGINT (Ctrl-C) or SIGTERM (kill, a scheduler's timeout) to `ins-gnss run
    --smooth` while it runs: exit status 130 / 143, one line on stderr, no solution, no forward
    solution, no epoch log left in the temporary folder."""
    import signal
    import subprocess
    import time
    result = car[0]
    paths = simulate.write_scenario(result, tmp_path / "data")
    temp = tmp_path / "tmp"
    temp.mkdir()
    env = dict(os.environ, TMPDIR=str(temp))
    out, fwd = tmp_path / "smooth.csv", tmp_path / "forward.csv"
    proc = subprocess.Popen([sys.executable, "-m", "ins_gnss.cli", "run", str(paths["imu"]),
                             str(paths["gnss"]), "-c", str(paths["config"]), "-o", str(out),
                             "--smooth", "--forward-output", str(fwd)],
                            env=env, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60.0

    def logging():                  # the forward pass has begun writing the epoch log
        try:
            return any(f.stat().st_size for d in store_dirs(temp) for f in (temp / d).iterdir())
        except FileNotFoundError:   # removed meanwhile: the run has ended
            return False
    while not logging() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.01)
    assert logging(), "the run never wrote its epoch log"
    proc.send_signal(getattr(signal, signal_name))
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == status, err
    assert err.strip().splitlines()[-1] == line
    assert not out.exists() and not fwd.exists()
    assert store_dirs(temp) == [] and not [p for p in tmp_path.iterdir() if p.suffix == ".tmp"]


# ---------------------------------------------------------------- command line
@pytest.fixture(scope="module")
def written(car, tmp_path_factory):
    folder = tmp_path_factory.mktemp("smooth_cli")
    return folder, simulate.write_scenario(car[0], folder / "data")


def test_run_smooth_writes_the_smoothed_and_the_forward_solution(written, capsys):
    """`run --smooth --forward-output F`: -o has the forward solution's columns and rows with
    the smoothed values, F is byte for byte the solution of a run without --smooth, the per-fix
    quality file is written beside -o, the summary line says what was done."""
    from ins_gnss import datafiles
    from ins_gnss.cli import main
    folder, p = written
    args = ["run", str(p["imu"]), str(p["gnss"]), "-c", str(p["config"])]
    assert main(args + ["-o", str(folder / "plain.csv"), "-q"]) == 0
    assert main(args + ["-o", str(folder / "smooth.csv"), "--smooth", "--forward-output",
                        str(folder / "forward.csv")]) == 0
    line = capsys.readouterr().err
    assert "smoothed (forward pass" in line and "forward solution ->" in line
    assert (folder / "forward.csv").read_bytes() == (folder / "plain.csv").read_bytes()
    plain, smooth = datafiles.read_table(folder / "plain.csv"), datafiles.read_table(folder / "smooth.csv")
    assert list(smooth) == list(plain)
    np.testing.assert_array_equal(smooth["time"], plain["time"])
    assert not np.array_equal(smooth["lat"], plain["lat"])
    assert (folder / "smooth.gnss.csv").exists()


@pytest.mark.parametrize("extra, message", [
    (["--forward-output", "{folder}/f.csv"], "--forward-output: only with --smooth"),
    (["--smooth", "--forward-output", "{folder}/out.csv"], "the same file as -o"),
])
def test_run_smooth_refuses_bad_options(written, capsys, extra, message):
    from ins_gnss.cli import main
    folder, p = written
    args = ["run", str(p["imu"]), str(p["gnss"]), "-c", str(p["config"]), "-o",
            str(folder / "out.csv")] + [a.format(folder=folder) for a in extra]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (folder / "out.csv").exists() and not (folder / "f.csv").exists()


@pytest.mark.slow
def test_evaluate_and_plot_compare_forward_and_smoothed(written, capsys):
    """`evaluate SMOOTHED TRUTH --forward FORWARD` adds the forward figures (JSON "forward")
    and a forward-against-smoothed table; `plot --forward` draws both into the error figures."""
    import json
    from ins_gnss import evaluate as ev
    from ins_gnss.cli import main
    folder, p = written
    smooth, fwd = folder / "cmp_smooth.csv", folder / "cmp_forward.csv"
    assert main(["run", str(p["imu"]), str(p["gnss"]), "-c", str(p["config"]), "-o", str(smooth),
                 "--smooth", "--forward-output", str(fwd), "-q"]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(smooth), str(p["truth"]), "--gnss", str(p["gnss"]), "--forward",
                 str(fwd), "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    plain = ev.evaluate_files(fwd, p["truth"], gnss_csv=p["gnss"])
    assert figures["forward"]["horizontal_rms"] == plain["horizontal_rms"]
    assert figures["horizontal_rms"] < figures["forward"]["horizontal_rms"]
    assert figures["outage_horizontal_max"] < figures["forward"]["outage_horizontal_max"]
    assert figures["outage_within_3sigma_pos_n"] >= 0.9
    compared = dict((k, (a, b)) for k, a, b in ev.compare_forward(figures))
    assert {"horizontal_rms", "yaw_rms", "tilt_rms", "outage_horizontal_max"} <= set(compared)
    assert main(["evaluate", str(smooth), str(p["truth"]), "--forward", str(fwd)]) == 0
    text = capsys.readouterr().out
    assert "forward filter (" in text and "horizontal_rms (m)" in text
    pytest.importorskip("matplotlib")
    out = folder / "plots"
    assert main(["plot", str(smooth), "--truth", str(p["truth"]), "--gnss", str(p["gnss"]),
                 "--forward", str(fwd), "-o", str(out)]) == 0
    for name in ("track", "position_error", "velocity_error", "attitude_error"):
        assert (out / f"{name}.png").stat().st_size > 10000


def test_a_propagation_composed_from_an_earlier_commit_point_is_rebased():
    """After a re-run for a late measurement the engine may compose a propagation from an
    older commit point than the last one logged (its intervals cut differently): the store
    re-composes it from the open commit point and smooths exactly as before."""
    rng = np.random.default_rng(11)
    events = toy_run(rng, n_commits=30)[0]
    types = [e["type"] for e in events]
    k = next(i for i in range(len(events) - 1)
             if types[i] == types[i + 1] == "propagate")      # no update or widening between
    first, second = events[k], events[k + 1]
    Phi_end, Q_end = first["Phi"][-1], first["Q"][-1]
    both = dict(second, start=first["start"], times=np.concatenate((first["times"], second["times"])),
                Phi=np.concatenate((first["Phi"], second["Phi"] @ Phi_end)),
                Q=np.concatenate((first["Q"], second["Phi"] @ Q_end @ np.swapaxes(second["Phi"], 1, 2)
                                  + second["Q"])),
                P_start=first["P_start"])
    results = []
    for log in (events, events[:k + 1] + [both] + events[k + 2:]):
        with smoother.EpochStore(attitude=None) as store:
            for event in log:
                store(event)
            results.append(store.smoothed_epochs())
            rebased = store.rebased
    assert rebased == 1
    for key in ("dx_prior", "dx_post", "P_compact"):
        np.testing.assert_allclose(results[1][key], results[0][key], rtol=1e-7, atol=1e-10)


def test_rotation_matrices_match_rotation_matrix(rng):
    """frames.rotation_matrices (the rows' attitude correction) equals rotation_matrix row by
    row, for angles from 1e-9 rad (its series) to pi."""
    from ins_gnss import frames
    phi = rng.normal(size=(200, 3)) * np.logspace(-9, 0.5, 200)[:, None]
    np.testing.assert_allclose(frames.rotation_matrices(phi),
                               np.array([frames.rotation_matrix(p) for p in phi]),
                               rtol=0, atol=1e-15)


@pytest.mark.slow
def test_vehicle_aids_and_the_odometer_are_smoothed(tmp_path):
    """NHC, zero velocity and an odometer (with its scale-factor and the mounting states) in a
    smoothed run: the smoother takes every measurement kind from the epoch log, so the smoothed
    solution is better than the forward one in horizontal position and yaw, and honest (>= 90 %
    of the epochs inside 3 sigma per position axis)."""
    from ins_gnss import evaluate, datafiles
    from ins_gnss.cli import main
    folder = tmp_path / "car"
    assert main(["simulate", "-o", str(folder), "--profile", "car", "--imu", "mems",
                 "--duration", "200", "--seed", "4", "--outage", "100:40", "--odometer",
                 "-q"]) == 0
    with open(folder / "config.toml", "a") as fh:
        fh.write("\n[vehicle]\nnon_holonomic = true\nzero_velocity = true\n"
                 "odometer_std = 0.05\n")
    assert main(["run", str(folder / "imu.csv"), str(folder / "gnss.csv"), "-c",
                 str(folder / "config.toml"), "--odometer", str(folder / "odometer.csv"),
                 "-o", str(folder / "smooth.csv"), "--smooth", "--forward-output",
                 str(folder / "forward.csv"), "-q"]) == 0
    truth = datafiles.read_table(folder / "truth.csv")
    fig = {name: evaluate.evaluate(datafiles.read_table(folder / f"{name}.csv"), truth)
           for name in ("forward", "smooth")}
    assert fig["smooth"]["horizontal_rms"] < 0.9 * fig["forward"]["horizontal_rms"], fig
    assert fig["smooth"]["yaw_rms"] < 0.7 * fig["forward"]["yaw_rms"], fig
    for axis in ("pos_n", "pos_e", "pos_d"):
        assert fig["smooth"][f"within_3sigma_{axis}"] >= 0.9, (axis, fig["smooth"])
