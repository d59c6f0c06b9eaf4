"""The Navigator as a fusion pipeline drives it: one IMU sample at a time, reads in
between, fixes handed over late, bad and duplicated fixes. The batch run (pipeline.navigate,
what `ins-gnss run` does) is the reference."""
import math
from dataclasses import replace

import numpy as np
import pytest

from ins_gnss import datafiles, simulate
from ins_gnss.engine_state import Checkpoint
from ins_gnss.errors import InputError
from ins_gnss.initialization import find_start
from ins_gnss.limits import MAX_PLAUSIBLE_RATE
from ins_gnss.navigator import UNIT_CHECK_SAMPLES, GnssObservation, Navigator
from ins_gnss.error_model import OFF_DIAGONAL
from ins_gnss.pipeline import navigate, observations, smooth_navigate
from ins_gnss.update_log import UpdateLog

from support.scenarios import as_inputs

SCENARIO = dict(profile="car", duration=90.0, imu_rate=100.0, gnss_rate=1.0, imu_errors="mems",
                gnss_sigma_h=1.5, gnss_sigma_v=1.5, gnss_sigma_vel=0.1, perturb_initial=True,
                seed=31)
LATE = 0.1            # s: each fix is handed over when the IMU data are this far past it


@pytest.fixture(scope="module")
def case():
    result = simulate.simulate(**SCENARIO)
    imu, gnss, config = as_inputs(result)
    blocks = []
    summary = navigate(config, imu, gnss, sink=blocks.append)
    batch = {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}
    return imu, gnss, config, batch, summary


def stream(imu, gnss, config, late=LATE, read_every=None, extra=None, record=True):
    """Push the run sample by sample; fixes `late` s after their time (0: before the IMU
    sample that reaches them). Returns (navigator, solution, positions read in between)."""
    start = find_start(config, imu, gnss)
    nav = Navigator(config, start.initial, frame=start.frame,
                    previous_imu_time=start.previous_imu_time, record=record)
    fixes = list(observations(config, gnss, range(start.next_fix, len(gnss))))
    if extra:
        fixes = sorted(fixes + extra, key=lambda f: f.time)
    k, reads, blocks = 0, [], []
    for i in range(start.first_imu, len(imu)):
        t = imu.time[i]
        while k < len(fixes) and fixes[k].time <= t - late + 1e-12:
            try:
                nav.push_gnss(fixes[k])
            except ValueError as exc:
                reads.append(("refused", str(exc)))
            k += 1
        nav.push_imu(t, imu.dtheta_b[i], imu.dv_b[i])
        if read_every and (i - start.first_imu) % read_every == 0:
            reads.append((nav.time, nav.position))
        if record and i % 500 == 0:
            block = nav.take_solution()
            if block is not None:
                blocks.append(block)
    nav.finish()
    if record:
        block = nav.take_solution()
        if block is not None:
            blocks.append(block)
    solution = {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]} if blocks else None
    return nav, solution, reads


def position_difference(a, b):
    """Largest difference in metres between two solutions' positions (same epochs)."""
    assert len(a["time"]) == len(b["time"])
    np.testing.assert_allclose(a["time"], b["time"], rtol=0, atol=1e-9)
    north = np.radians(a["lat"] - b["lat"]) * 6.37e6
    east = np.radians(a["lon"] - b["lon"]) * 6.37e6 * np.cos(np.radians(a["lat"]))
    return float(np.max(np.abs(np.concatenate([north, east, a["height"] - b["height"]]))))


def test_late_fixes_and_reads_give_the_batch_solution(case):
    """Fixes pushed 0.1 s late, one sample at a time, position read every 10 samples: the
    recorded solution equals the batch run's (every epoch, to 1e-6 m), as do the updates."""
    imu, gnss, config, batch, summary = case
    nav, sol, reads = stream(imu, gnss, config, read_every=10)
    assert position_difference(sol, batch) < 1e-6
    for key in ("vel_n", "roll", "yaw", "pos_std_n", "yaw_std", "gyro_bias_z"):
        np.testing.assert_allclose(sol[key], batch[key], rtol=1e-6, atol=1e-9, err_msg=key)
    assert [u.accepted for u in nav.updates] == [u.accepted for u in summary.navigator.updates]
    assert len(reads) > 800


@pytest.fixture(scope="module")
def case_10hz():
    """30 s of the car with 10 Hz fixes: a late fix then comes before the next one is due."""
    result = simulate.simulate(**dict(SCENARIO, duration=30.0, gnss_rate=10.0))
    imu, gnss, config = as_inputs(result)
    blocks = []
    navigate(config, imu, gnss, sink=blocks.append)
    return imu, gnss, config, {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}


def counting_updates(monkeypatch):
    """Count the measurements applied (an UpdateRecord each, re-runs included: a re-run cuts
    the log back and appends again) and the re-runs (a checkpoint restored: engine_state's
    Checkpoint.restored; an update that fails numerically restores one too, none does here)."""
    counts = {"updates": 0, "reruns": 0}
    append, restored = UpdateLog.append, Checkpoint.restored

    def counted_append(self, *args, **kwargs):
        counts["updates"] += 1
        return append(self, *args, **kwargs)

    def counted_restore(self, *args, **kwargs):
        counts["reruns"] += 1
        return restored(self, *args, **kwargs)
    monkeypatch.setattr(UpdateLog, "append", counted_append)
    monkeypatch.setattr(Checkpoint, "restored", counted_restore)
    return counts


def test_fixes_late_by_two_fix_intervals_need_no_rerun(case_10hz, monkeypatch):
    """10 Hz fixes, each pushed 0.1 s late (one sample at a time): a fix makes the engine
    mechanize the samples up to it, not to the newest, so the next one (0.1 s later, pushed
    0.1 s late) is never behind the state: no re-run, each measurement applied once, and the
    batch solution. (The engine used to mechanize to the newest sample, then re-run from the
    first checkpoint before the next fix, over a span that grew with every fix: 20 Hz fixes
    streamed at 50 samples/s.)"""
    imu, gnss, config, batch = case_10hz
    counts = counting_updates(monkeypatch)
    stream(imu, gnss, config, late=0.0)              # each fix before the sample reaching it
    in_order = dict(counts)
    counts.update(updates=0, reruns=0)
    nav, sol, _ = stream(imu, gnss, config, late=0.1)
    assert in_order["reruns"] == 0 and counts["reruns"] == 0
    # each measurement applied once: all of them, but the last fix's (less than 0.1 s before
    # the end)
    assert counts["updates"] == len(nav.updates) > 500
    assert in_order["updates"] - counts["updates"] in (1, 2)
    before_last = {k: v[sol["time"] < gnss.time[-1]] for k, v in sol.items()}
    assert position_difference(before_last, {k: v[:len(before_last["time"])]
                                             for k, v in batch.items()}) < 1e-6


def test_out_of_order_fixes_rerun_a_bounded_span(case_10hz, monkeypatch):
    """Fixes pushed in swapped pairs (fix k + 1, then fix k, each pair 0.15 s late), so every
    second fix makes the engine re-run: the re-run leaves checkpoints behind it, so each one
    starts at most a checkpoint spacing (max_latency / 4) before its fix, re-applying a few
    measurements, not every one since an old checkpoint; the solution is the batch one."""
    imu, gnss, config, batch = case_10hz
    start = find_start(config, imu, gnss)
    fixes = list(observations(config, gnss, range(start.next_fix, len(gnss))))
    swapped = []
    for k in range(0, len(fixes) - 1, 2):
        swapped += [fixes[k + 1], fixes[k]]
    swapped += fixes[len(swapped):]
    counts = counting_updates(monkeypatch)
    nav = Navigator(config, start.initial, frame=start.frame,
                    previous_imu_time=start.previous_imu_time, record=True)
    k, blocks = 0, []
    for i in range(start.first_imu, len(imu)):
        pair_end = lambda k: max(swapped[k].time, swapped[k - k % 2].time)   # noqa: E731
        while k < len(swapped) and pair_end(k) <= imu.time[i] - 0.15:
            nav.push_gnss(swapped[k])
            k += 1
        nav.push_imu(imu.time[i], imu.dtheta_b[i], imu.dv_b[i])
    for fix in swapped[k:]:                          # the last, less than 0.15 s before the end
        nav.push_gnss(fix)
    nav.finish()
    sol = nav.take_solution()
    assert counts["reruns"] >= len(swapped) // 2 - 2
    spacing_fixes = nav.max_latency / 4.0 * 10.0     # checkpoint spacing, 10 Hz fixes
    # per re-run: the swapped pair again, plus at most the fixes of one spacing + the lateness
    parts = len(nav.updates) / len(swapped)                  # measurements per fix
    per_rerun = (counts["updates"] - len(nav.updates)) / parts / counts["reruns"]
    assert per_rerun <= 2 * (2 + spacing_fixes + 0.15 * 10.0), per_rerun
    assert position_difference(sol, batch) < 1e-6


@pytest.mark.slow
def test_reading_never_changes_the_result(case):
    """Reading every sample (position, covariance, std) or never gives the same solution, to
    rounding (0.1 um; a latitude's last digit is 1 nm): a read propagates a copy of P and never
    commits a covariance epoch early."""
    imu, gnss, config, _, _ = case
    n = len(imu) // 3
    short = type(imu)(imu.path, imu.time[:n], imu.dtheta_b[:n], imu.dv_b[:n], imu.form)
    _, quiet, _ = stream(short, gnss, config, late=0.0)
    start = find_start(config, short, gnss)
    nav = Navigator(config, start.initial, frame=start.frame,
                    previous_imu_time=start.previous_imu_time, record=True)
    fixes = list(observations(config, gnss, range(start.next_fix, len(gnss))))
    k = 0
    for i in range(start.first_imu, n):
        while k < len(fixes) and fixes[k].time <= short.time[i]:
            nav.push_gnss(fixes[k])
            k += 1
        nav.push_imu(short.time[i], short.dtheta_b[i], short.dv_b[i])
        nav.position, nav.covariance, nav.std, nav.attitude        # noqa: B018 (reads)
    nav.finish()
    noisy = nav.take_solution()
    assert position_difference(noisy, quiet) < 1e-7
    np.testing.assert_allclose(noisy["yaw_std"], quiet["yaw_std"], rtol=1e-9)


def test_state_reads_between_fixes_equal_the_processed_state(case):
    """Position, velocity and attitude reads between fixes come from a side mechanization of
    the unprocessed samples (Navigator._read_state): each equals what the engine gives after
    processing them (flush) to 1 um and 1e-10 rad, and the solution is the one of a run
    that never reads."""
    imu, gnss, config, _, _ = case
    n = len(imu) // 3
    short = type(imu)(imu.path, imu.time[:n], imu.dtheta_b[:n], imu.dv_b[:n], imu.form)
    _, quiet, _ = stream(short, gnss, config, late=0.0)
    start = find_start(config, short, gnss)
    navs = [Navigator(config, start.initial, frame=start.frame,
                      previous_imu_time=start.previous_imu_time, record=True) for _ in range(2)]
    reader, flushed = navs
    fixes = list(observations(config, gnss, range(start.next_fix, len(gnss))))
    k, reads, previewed = 0, 0, 0
    for i in range(start.first_imu, n):
        while k < len(fixes) and fixes[k].time <= short.time[i]:
            for nav in navs:
                nav.push_gnss(fixes[k])
            k += 1
        for nav in navs:
            nav.push_imu(short.time[i], short.dtheta_b[i], short.dv_b[i])
        if i % 7 == 0:
            previewed += reader._engine.raw_index < reader._raw.end
            a = reader.state
            flushed.flush()
            b = flushed.state
            assert a.time == b.time
            assert np.abs(a.r_tb_t - b.r_tb_t).max() < 1e-6
            assert np.abs(a.v_tb_t - b.v_tb_t).max() < 1e-8
            assert np.abs(a.C_b_t - b.C_b_t).max() < 1e-10
            assert np.allclose(reader.attitude, flushed.attitude, rtol=0, atol=1e-8)
            reads += 1
    assert previewed > 0.8 * reads          # the side path was taken
    reader.finish()
    assert position_difference(reader.take_solution(), quiet) < 1e-7


def test_real_time_reads_follow_the_batch_track(case):
    """The positions read at 10 Hz while fixes arrive 0.1 s late: once every fix up to a read's
    time has arrived, the read is the batch track's (1e-6 m); in the 0.1 s between a fix's time
    and its arrival the read lacks that fix's correction (with 1.5 m fixes at 1 Hz, 0.1-0.5 m),
    which is all that separates the real-time track from the batch one."""
    imu, gnss, config, batch, _ = case
    _, _, reads = stream(imu, gnss, config, read_every=10, record=False)
    t = np.array([r[0] for r in reads])
    pos = np.array([r[1] for r in reads])
    k = np.searchsorted(batch["time"], t - 1e-9)
    north = np.radians(pos[:, 0] - batch["lat"][k]) * 6.37e6
    east = np.radians(pos[:, 1] - batch["lon"][k]) * 6.37e6 * np.cos(np.radians(pos[:, 0]))
    error = np.sqrt(north ** 2 + east ** 2 + (pos[:, 2] - batch["height"][k]) ** 2)
    last_fix = gnss.time[np.searchsorted(gnss.time, t, side="right") - 1]
    settled = t - last_fix >= LATE
    assert settled.mean() > 0.85 and error[settled].max() < 1e-6
    assert 0.02 < error[~settled].mean() < 1.0


def test_nan_fixes_are_refused_and_duplicates_ignored(case):
    """A fix with NaN latitude is refused by push_gnss (ValueError naming lat_deg), a fix pushed
    twice is applied once and counted; the run is the batch run's."""
    imu, gnss, config, batch, _ = case
    start = find_start(config, imu, gnss)
    fixes = list(observations(config, gnss, range(start.next_fix, len(gnss))))
    bad = replace(fixes[10], lat_deg=math.nan)
    twice = replace(fixes[20])
    nav, sol, reads = stream(imu, gnss, config, extra=[bad, twice])
    refused = [r[1] for r in reads if r[0] == "refused"]
    assert len(refused) == 1 and "lat_deg" in refused[0] and "finite" in refused[0]
    assert nav.duplicates == 1
    assert position_difference(sol, batch) < 1e-6


@pytest.mark.parametrize("field, value", [("sigma_ned", [1.0, 0.0, 1.0]),
                                          ("sigma_ned", [1.0, math.inf, 1.0]),
                                          ("height", math.inf),
                                          ("velocity_n", [1.0, math.nan, 0.0]),
                                          ("lat_deg", 90.5), ("lon_deg", 1e30),
                                          ("height", -2.0e6),
                                          ("velocity_n", [1.0, 1500.0, 0.0])])
def test_bad_values_are_refused_with_the_field_named(case, field, value):
    imu, gnss, config, _, _ = case
    start = find_start(config, imu, gnss)
    nav = Navigator(config, start.initial, frame=start.frame)
    fix = next(iter(observations(config, gnss, [start.next_fix])))
    with pytest.raises(ValueError, match=field):
        nav.push_gnss(replace(fix, **{field: value}))
    with pytest.raises(ValueError, match="dv_b"):
        nav.push_imu(start.initial.time + 0.01, [0.0, 0.0, 0.0], [0.0, math.nan, 0.0])


@pytest.mark.parametrize("field, value, reader_bound", [("lat", 90.5, "lat"),
                                                        ("lon", -400.0, "lon"),
                                                        ("height", 2.0e6, "height"),
                                                        ("vel_e", 1500.0, "vel_e")])
def test_the_api_refuses_what_the_file_reader_refuses(case, tmp_path, field, value, reader_bound):
    """One value beyond the limits: datafiles.read_gnss refuses it in a file (InputError naming the
    column), push_gnss_array refuses the same value (ValueError naming the field)."""
    imu, gnss, config, _, _ = case
    table = {"time": gnss.time[:3], "lat": gnss.lat[:3], "lon": gnss.lon[:3],
             "height": gnss.height[:3], "vel_n": gnss.vel_ned[:3, 0], "vel_e": gnss.vel_ned[:3, 1],
             "vel_d": gnss.vel_ned[:3, 2]}
    table[field] = table[field].copy()
    table[field][1] = value
    path = tmp_path / "gnss.csv"
    rows = [",".join(repr(float(table[k][i])) for k in table) for i in range(3)]
    path.write_text(",".join(table) + "\n" + "\n".join(rows) + "\n")
    with pytest.raises(InputError, match=reader_bound):
        datafiles.read_gnss(path)
    start = find_start(config, imu, gnss)
    nav = Navigator(config, start.initial, frame=start.frame)
    api_name = {"lat": "lat_deg", "lon": "lon_deg", "height": "height", "vel_e": "velocity_n"}
    with pytest.raises(ValueError, match=api_name[field]):
        nav.push_gnss_array(table["time"] + 1e3, table["lat"], table["lon"], table["height"],
                            np.ones((3, 3)),
                            np.column_stack([table["vel_n"], table["vel_e"], table["vel_d"]]),
                            np.full((3, 3), 0.1))


def test_the_api_refuses_the_readers_angular_rate_bound(case):
    """An angular rate beyond limits.MAX_PLAUSIBLE_RATE (the file reader's bound) is refused by
    push_imu, push_imu_rates and push_imu_array (ValueError naming the sample and the rate), on
    the first sample (its interval from previous_imu_time) and later; a rate just below passes."""
    imu, gnss, config, _, _ = case
    start = find_start(config, imu, gnss)
    j = start.first_imu

    def navigator():
        return Navigator(config, start.initial, frame=start.frame,
                         previous_imu_time=start.previous_imu_time)

    spin = np.array([0.0, 0.0, 1.01 * MAX_PLAUSIBLE_RATE])       # rad/s
    for first in (True, False):
        nav = navigator()
        if not first:
            nav.push_imu_array(imu.time[j:j + 10], imu.dtheta_b[j:j + 10], imu.dv_b[j:j + 10])
        k = j if first else j + 10
        t = float(imu.time[k])
        step = t - (start.previous_imu_time if first else float(imu.time[k - 1]))
        with pytest.raises(ValueError, match=r"angular rate of 35\.35 rad/s beyond 35"):
            nav.push_imu(t, spin * step, imu.dv_b[k])
        with pytest.raises(ValueError, match="angular rate"):
            nav.push_imu_rates(t, spin, imu.dv_b[k] / step)
        dtheta = imu.dtheta_b[k:k + 5].copy()
        dtheta[3, 1] = -spin[2] * float(imu.time[k + 3] - imu.time[k + 2])
        with pytest.raises(ValueError, match=r"IMU sample 3 .*dtheta_b\[1\]"):
            nav.push_imu_array(imu.time[k:k + 5], dtheta, imu.dv_b[k:k + 5])
        nav.push_imu(t, 0.99 * spin * step, imu.dv_b[k])           # within the bound: taken
        with pytest.raises(ValueError, match="increase strictly"):
            nav.push_imu(t, imu.dtheta_b[k], imu.dv_b[k])


@pytest.mark.parametrize("scale, where", [(1.0 / 9.80665, "below"), (1000.0, "above")])
def test_the_api_refuses_specific_force_in_other_units(case, scale, where):
    """Velocity increments in g (or mm/s) are refused once UNIT_CHECK_SAMPLES are in, as the file
    reader refuses such a file, whether pushed one at a time or as an array; in m/s they pass."""
    imu, gnss, config, _, _ = case
    start = find_start(config, imu, gnss)
    j, n = start.first_imu, UNIT_CHECK_SAMPLES
    for one_at_a_time in (True, False):
        nav = Navigator(config, start.initial, frame=start.frame,
                        previous_imu_time=start.previous_imu_time)
        dv = imu.dv_b[j:j + n] * scale
        with pytest.raises(ValueError, match=f"median specific force .* far {where} gravity"):
            if one_at_a_time:
                for i in range(n):
                    nav.push_imu(imu.time[j + i], imu.dtheta_b[j + i], dv[i])
            else:
                nav.push_imu_array(imu.time[j:j + n], imu.dtheta_b[j:j + n], dv)
    nav = Navigator(config, start.initial, frame=start.frame,
                    previous_imu_time=start.previous_imu_time)
    for i in range(j, j + n + 10):
        nav.push_imu(imu.time[i], imu.dtheta_b[i], imu.dv_b[i])
    unchecked = Navigator(config, start.initial, frame=start.frame,      # samples datafiles.read_imu
                          previous_imu_time=start.previous_imu_time,    # checked: no check here
                          check_imu_units=False)
    unchecked.push_imu_array(imu.time[j:j + n], imu.dtheta_b[j:j + n] * 1e4,
                             imu.dv_b[j:j + n] * scale)


def test_too_late_is_refused(case):
    """A fix older than the IMU data by more than [filter] max_latency is refused."""
    imu, gnss, config, _, _ = case
    start = find_start(config, imu, gnss)
    nav = Navigator(config, start.initial, frame=start.frame,
                    previous_imu_time=start.previous_imu_time)
    j = start.first_imu
    nav.push_imu_array(imu.time[j:j + 200], imu.dtheta_b[j:j + 200], imu.dv_b[j:j + 200])
    fix = next(iter(observations(config, gnss, [start.next_fix])))
    assert fix.time < imu.time[j + 199] - config.filter.max_latency
    with pytest.raises(ValueError, match="max_latency"):
        nav.push_gnss(fix)


def test_gaps_are_found_sample_by_sample(case):
    """A 1 s hole in the IMU rows, pushed one sample at a time, is found and bridged as in the
    batch run (the nominal interval is a running estimate, not the first chunk's)."""
    imu, gnss, config, _, _ = case
    t = imu.time
    hole = (t > t[0] + 40.0) & (t <= t[0] + 41.0)
    cut = type(imu)(imu.path, t[~hole], imu.dtheta_b[~hole], imu.dv_b[~hole], imu.form)
    batch_nav = navigate(config, cut, gnss).navigator
    nav, _, _ = stream(cut, gnss, config, late=0.0, record=False)
    assert len(batch_nav.gaps) == 1 and nav.gaps == batch_nav.gaps
    assert nav.gaps[0][1] - nav.gaps[0][0] == pytest.approx(1.01, abs=1e-6)


def test_velocity_only_fixes(case):
    """GNSS velocity without position (a GnssObservation with only velocity_n) is fused: the
    velocity error stays at the fixes' level, while the position drifts as it must."""
    imu, gnss, config, _, _ = case
    start = find_start(config, imu, gnss)
    nav = Navigator(config, start.initial, frame=start.frame,
                    previous_imu_time=start.previous_imu_time)
    for obs in observations(config, gnss, range(start.next_fix, len(gnss))):
        nav.push_gnss(GnssObservation(obs.time, velocity_n=obs.velocity_n,
                                      sigma_velocity_ned=obs.sigma_velocity_ned, index=obs.index))
    j, k = start.first_imu, int(np.searchsorted(imu.time, gnss.time[-1]))
    nav.push_imu_array(imu.time[j:k], imu.dtheta_b[j:k], imu.dv_b[j:k])     # to the last fix
    nav.finish()
    kinds = {u.kind for u in nav.updates}
    assert kinds == {"gnss_velocity"} and all(u.accepted for u in nav.updates)
    v_err = nav.velocity_ned - gnss.vel_ned[-1]         # antenna vs IMU: the lever-arm rate
    assert np.all(np.abs(v_err) < 0.5), v_err
    assert np.all(nav.std["vel_std_n"] < 0.2)


@pytest.mark.slow
def test_misalignment_estimates_move_towards_the_truth():
    """A MEMS car with 3 mrad misalignment per entry, the true figures in the config: the gyro
    entries that the yaw rate excites (x and y gyros picking up omega_z: M_g[0, 2], M_g[1, 2])
    are estimated with the truth's sign and a smaller error than the prior's zero (measured
    0.77 against 1.44 and -0.82 against -4.34 mrad); the diagonal stays zero, and consider
    states (estimate_misalignment = false) leave M^ at zero."""
    errors = simulate.ImuErrorModel.preset("mems", gyro_misalignment=3.0, accel_misalignment=3.0)
    result = simulate.simulate(profile="car", duration=300.0, imu_rate=50.0, gnss_rate=1.0,
                               imu_errors=errors, seed=5)
    imu, gnss, config = as_inputs(result)
    forward, smoothed = [], []
    nav = smooth_navigate(config, imu, gnss, smoothed.append, forward.append).navigator
    M_a, M_g = nav.misalignment
    truth = result.imu_realization.M_g
    for i, j in ((0, 2), (1, 2)):
        assert np.sign(M_g[i, j]) == np.sign(truth[i, j])
        assert abs(M_g[i, j] - truth[i, j]) < abs(truth[i, j]), (M_g[i, j], truth[i, j])
    assert np.all(np.diag(M_g) == 0.0) and np.all(np.diag(M_a) == 0.0)
    # the solution's misalignment columns (ppm): the estimates, and the sqrt of P's diagonal
    forward, smoothed = (join(forward), join(smoothed))
    std = nav.std
    for name, M, block in (("accel", M_a, "m_a"), ("gyro", M_g, "m_g")):
        sigma = np.sqrt(np.diag(nav.covariance)[nav.layout[block]])
        for k, (i, j) in enumerate(OFF_DIAGONAL):
            column = f"{name}_misalignment_{'xyz'[i]}{'xyz'[j]}"
            assert forward[column][-1] == pytest.approx(M[i, j] * 1e6, rel=1e-12)
            assert forward[column.replace("_misalignment_", "_misalignment_std_")][-1] == \
                pytest.approx(sigma[k] * 1e6, rel=1e-9)
            assert np.isfinite(smoothed[column]).all() and column in smoothed
    assert forward["gyro_misalignment_std_xz"][0] == pytest.approx(3000.0)
    assert forward["gyro_misalignment_std_xz"][-1] < 3000.0
    assert std["accel_misalignment_std_zy"] == pytest.approx(forward["accel_misalignment_std_zy"][-1],
                                                             rel=1e-9)
    consider = config.with_values({"imu": {"estimate_misalignment": False}})
    blocks = []
    nav = navigate(consider, imu, gnss, sink=blocks.append).navigator
    M_a, M_g = nav.misalignment
    assert not M_a.any() and not M_g.any()
    forward = join(blocks)
    assert not forward["gyro_misalignment_xz"].any()
    np.testing.assert_allclose(forward["gyro_misalignment_std_xz"], 3000.0, rtol=1e-9)


def join(blocks):
    return {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}


@pytest.mark.slow
def test_velocity_latency_applies_the_velocity_where_it_was_measured():
    """[gnss] velocity_latency: fixes whose velocity is that of 0.2 s before their time stamp
    (a receiver whose velocity lags its position) are fused as well as timely ones when the key
    says so: the velocity NIS median is that of the timely fixes' run (within 25 %), the velocity
    records are at the time minus the latency, one per-fix record per fix; ignored, the lag
    makes the median 2.7 times larger (seed 7)."""
    from ins_gnss.pipeline import update_records
    result = simulate.simulate(profile="car", duration=120.0, imu_rate=100.0, gnss_rate=5.0,
                               imu_errors="mems", gnss_sigma_h=0.5, gnss_sigma_v=0.5,
                               gnss_sigma_vel=0.05, seed=7)
    imu, gnss, config = as_inputs(result)
    latency = 0.2
    truth = result.truth
    v_true = np.column_stack([np.interp(gnss.time, truth.time, truth.states.v_eb_n[:, j])
                              for j in range(3)])
    v_then = np.column_stack([np.interp(gnss.time - latency, truth.time,
                                        truth.states.v_eb_n[:, j]) for j in range(3)])
    lagged = type(gnss)("lagged", gnss.time, gnss.lat, gnss.lon, gnss.height, gnss.sigma_ned,
                        gnss.vel_ned - v_true + v_then, gnss.sigma_vel)

    def velocity_nis(g, cfg):
        summary = navigate(cfg, imu, g, sink=lambda block: None)
        log = summary.navigator.updates
        times = log.column("time")[log.kind_mask("gnss_velocity")]
        return (np.median(log.nis_per_dof("gnss_velocity")), times,
                update_records(summary.navigator))

    # the figures kept as given: the learnt noise scales would absorb part of the unmodelled lag
    config = config.with_values({"gnss": {"adaptive_noise": False}})
    timely, _, _ = velocity_nis(gnss, config)
    modelled, times, records = velocity_nis(
        lagged, config.with_values({"gnss": {"velocity_latency": latency}}))
    ignored, _, _ = velocity_nis(lagged, config)
    assert abs(modelled / timely - 1.0) < 0.25, (timely, modelled)
    assert ignored > 2.0 * timely, (timely, ignored)
    k = np.searchsorted(gnss.time, times + latency - 1e-6)
    np.testing.assert_allclose(gnss.time[k], times + latency, rtol=0, atol=1e-9)
    assert len(records) == len(times) == len(np.unique(records.index))
    np.testing.assert_allclose(records.time, times + latency, rtol=0, atol=1e-9)


def test_velocity_latency_streamed_late_gives_the_batch_solution(case):
    """With [gnss] velocity_latency = 0.3 s, fixes pushed 0.1 s late one sample at a time make
    their velocity part 0.4 s late (a re-run from a checkpoint every time): the solution is the
    batch run's with the same key (1e-6 m), and differs from the run without it."""
    imu, gnss, config, batch, _ = case
    lagged = config.with_values({"gnss": {"velocity_latency": 0.3}})
    blocks = []
    summary = navigate(lagged, imu, gnss, sink=blocks.append)
    batch_lagged = {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}
    nav, sol, reads = stream(imu, gnss, lagged)
    assert not [r for r in reads if r[0] == "refused"]
    assert position_difference(sol, batch_lagged) < 1e-6
    np.testing.assert_allclose(sol["vel_n"], batch_lagged["vel_n"], rtol=1e-6, atol=1e-9)
    assert [u.time for u in nav.updates] == [u.time for u in summary.navigator.updates]
    assert position_difference(batch_lagged, batch) > 1e-3


def test_gyro_vibration_noise_streamed_late_gives_the_batch_solution(case):
    """[imu] gyro_arw_per_vibration (its vibration summed over each covariance interval, across
    chunks and checkpoints): fixes pushed 0.1 s late one sample at a time (a re-run from a
    checkpoint for each) give the batch run's solution and sigmas (1e-6), and the key changes
    them (the sigmas by more than 1 %)."""
    imu, gnss, config, batch, _ = case
    vibrating = config.with_values({"imu": {"gyro_arw_per_vibration": 12.0}})   # 0.2 sqrt(s)
    blocks = []
    navigate(vibrating, imu, gnss, sink=blocks.append)
    batch_vibrating = {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}
    nav, sol, reads = stream(imu, gnss, vibrating)
    assert not [r for r in reads if r[0] == "refused"]
    assert position_difference(sol, batch_vibrating) < 1e-6
    for column in ("pos_std_n", "vel_std_e", "yaw_std"):
        np.testing.assert_allclose(sol[column], batch_vibrating[column], rtol=1e-6)
    assert np.max(np.abs(batch_vibrating["yaw_std"] / batch["yaw_std"] - 1.0)) > 0.01


def test_fixes_without_rows_make_one_record_each_with_a_velocity_latency(case):
    """A fix pushed without a source row (push_gnss, index -1) whose velocity part [gnss]
    velocity_latency moves 0.3 s earlier is still one per-fix record: the row-less run's records
    are the run with rows', fix for fix (times, NIS, acceptance)."""
    from ins_gnss.pipeline import update_records
    imu, gnss, config, _, _ = case
    lagged = config.with_values({"gnss": {"velocity_latency": 0.3}})
    start = find_start(lagged, imu, gnss)

    def records(strip_rows):
        nav = Navigator(lagged, start.initial, frame=start.frame,
                        previous_imu_time=start.previous_imu_time)
        fixes = observations(lagged, gnss, range(start.next_fix, len(gnss)))
        for fix in fixes:
            nav.push_gnss(replace(fix, index=-1) if strip_rows else fix)
        k = start.first_imu
        nav.push_imu_array(imu.time[k:], imu.dtheta_b[k:], imu.dv_b[k:])
        nav.finish()
        return update_records(nav), len(gnss) - start.next_fix

    with_rows, fixes = records(False)
    without, _ = records(True)
    assert len(with_rows) == len(without) == fixes
    assert (without.index == -1).all()
    np.testing.assert_array_equal(without.time, with_rows.time)
    np.testing.assert_array_equal(without.nis, with_rows.nis)
    np.testing.assert_array_equal(without.accepted, with_rows.accepted)


def test_imu_time_offset_shifts_the_imu_clock(case, tmp_path):
    """[imu] time_offset = 0.05 s: the run equals one on IMU time stamps 0.05 s later, from
    arrays (ImuData) and from a file read block by block (ImuStream); the solution's epochs
    are the shifted IMU epochs."""
    from ins_gnss import datafiles
    imu, gnss, config, _, _ = case
    shifted = config.with_values({"imu": {"time_offset": 0.05}})

    def run(cfg, source):
        blocks = []
        navigate(cfg, source, gnss, sink=blocks.append)
        return join(blocks)

    expected = run(config, datafiles.ImuData(imu.path, imu.time + 0.05, imu.dtheta_b, imu.dv_b,
                                      imu.form))
    by_key = run(shifted, imu)
    np.testing.assert_array_equal(by_key["time"], expected["time"])
    assert position_difference(by_key, expected) == 0.0
    path = tmp_path / "imu.parquet"                # every double as it is
    values = np.column_stack((imu.time, imu.dtheta_b, imu.dv_b))
    datafiles.write_table(path, {c: values[:, k] for k, c in enumerate(datafiles.IMU_INCREMENT_COLUMNS)})
    from_file = run(shifted, datafiles.open_imu(path))
    from_shifted_file = run(config, datafiles.open_imu(path, 0.05))
    np.testing.assert_array_equal(from_file["time"], from_shifted_file["time"])
    assert position_difference(from_file, from_shifted_file) == 0.0
    k = np.searchsorted(imu.time, from_file["time"] - 0.05 - 1e-6)
    np.testing.assert_allclose(from_file["time"], imu.time[k] + 0.05, rtol=0, atol=1e-6)


class _Singular:
    """A user's measurement whose innovation covariance is singular: H observes nothing and R
    is zero (S = 0), which filterpy's inverse cannot take."""
    kind = "singular"

    def __init__(self, time):
        self.time = time

    def innovation(self, state, imu):
        return np.zeros(1), np.zeros((1, imu.layout.n)), np.zeros((1, 1))

    def fingerprint(self):
        return (self.kind, self.time)


def _streamed_with(imu, gnss, config, when, make):
    """The case streamed sample by sample with one extra measurement make(t) pushed at
    t = when(fixes), the first IMU sample at or after it: (the Navigator, its solution)."""
    start = find_start(config, imu, gnss)
    nav = Navigator(config, start.initial, frame=start.frame,
                    previous_imu_time=start.previous_imu_time, record=True)
    fixes = list(observations(config, gnss, range(start.next_fix, len(gnss))))
    t_extra = when(fixes)
    k, pushed = 0, False
    for i in range(start.first_imu, len(imu)):
        t = imu.time[i]
        while k < len(fixes) and fixes[k].time <= t + 1e-12:
            nav.push_gnss(fixes[k])
            k += 1
        if not pushed and t >= t_extra:
            nav.push_measurement(make(t_extra))
            pushed = True
        nav.push_imu(t, imu.dtheta_b[i], imu.dv_b[i])
    nav.finish()
    return nav, nav.take_solution()


def test_a_numerical_failure_in_an_update_is_refused_and_the_run_goes_on(case):
    """A measurement whose S is singular, pushed into a streamed run: the update that holds it
    fails inside, the state and P are those of the run without it, it is recorded as refused
    (nis nan) with the reason, and every later fix is applied as in the run without it. Before,
    the LinAlgError escaped push_measurement with the state half-updated."""
    imu, gnss, config, batch, _ = case
    nav_clean, clean, _ = stream(imu, gnss, config, late=0.0)
    nav, solution = _streamed_with(imu, gnss, config, lambda fixes: fixes[20].time + 0.5,
                                   _Singular)
    assert [r[1] for r in nav.numerical_refusals] == ["singular"]
    refused = nav.updates.kind_mask("singular")
    assert refused.sum() == 1 and not nav.updates.column("accepted")[refused][0]
    assert math.isnan(nav.updates.column("nis")[refused][0])
    assert position_difference(solution, clean) < 1e-6
    # P: the refused measurement's epoch still ended a covariance interval there (a finer
    # discretization by 1e-6 relative); a half-applied update would move it by orders more
    np.testing.assert_allclose(nav.covariance, nav_clean.covariance, rtol=1e-4, atol=1e-15)


def test_a_measurement_whose_innovation_raises_is_refused_alone(case):
    """A barometer reading pushed to a Navigator without the barometer's bias state, at the
    time of a GNSS fix: its innovation raises a ValueError inside the update. Only it is
    refused (the reason kept), the fix of the same epoch is applied, and the run ends as the
    run without it. Before, the error escaped a later push_imu and the fix was lost."""
    from ins_gnss.measurements.barometer import BarometerHeight
    imu, gnss, config, batch, _ = case
    nav_clean, clean, _ = stream(imu, gnss, config, late=0.0)
    nav, solution = _streamed_with(imu, gnss, config, lambda fixes: fixes[20].time,
                                   lambda t: BarometerHeight(t, 40.0, 0.5))
    assert [r[1] for r in nav.numerical_refusals] == ["barometer"]
    assert "baro_bias" in nav.numerical_refusals[0][2]
    assert nav.updates.kind_mask("barometer").sum() == 1
    assert len(nav.updates) == len(nav_clean.updates) + 1
    # that epoch's position and velocity parts are applied one after the other (relinearized
    # in between) instead of stacked: micrometres; a lost fix moves the track by centimetres
    assert position_difference(solution, clean) < 1e-4
