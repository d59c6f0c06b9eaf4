"""Never lose the track: mis-tuned figures, a receiver's optimistic sigma and IMU gaps cost some
accuracy but never the track (adaptive.py, reanchor.py, the gate's Huber weights).

Each case is a simulated scenario spoiled the way users' files are (ins_gnss.mistune) and run
through `ins-gnss run`'s own path. "Lost" is the issue's bound: a horizontal error above 3 m
after the first 60 s, an IMU gap and the 10 s after it excepted. Each of these failed before the
robust estimation: exit 2 ("fixes and IMU disagree") or a track lost by hundreds of metres.
"""
from __future__ import annotations

import io as io_text
import math

import numpy as np
import pytest

from ins_gnss import evaluate, datafiles, pipeline, simulate
from ins_gnss.adaptive import CLIP, NoiseScales, expected_log_chi2
from ins_gnss.mistune import spoil
from ins_gnss.solution import QUALITY_HELD, QUALITY_POSITION_STD, quality_flags
from ins_gnss.reanchor import (BREAK, REANCHOR, WAIT, FixTrack, TrackFix,
                               attitude_from_velocity_changes)

LOST = 3.0          # m
SKIP = 60.0         # s


def _scenario(tmp_path, **kwargs):
    errors = simulate.ImuErrorModel.preset(kwargs.pop("imu"))
    result = simulate.simulate(imu_errors=errors, duration=300.0, imu_rate=100.0, **kwargs)
    paths = simulate.write_scenario(result, tmp_path)
    return paths, datafiles.read_table(paths["truth"])


def _run(paths, truth, tmp_path, gap=None, log=None):
    solution = tmp_path / "solution.csv"
    summary = pipeline.run_files(paths["imu"], paths["gnss"], paths["config"], solution,
                                 log=log)
    sol, _ = evaluate.select_epochs(datafiles.read_table(solution), SKIP)
    al = evaluate.align(sol, truth)
    h = al.mag["horizontal"]
    keep = np.ones(h.size, bool) if gap is None else ~(
        (al.time >= gap[0]) & (al.time <= gap[1] + 10.0))
    return summary, float(h[keep].max()), float(np.sqrt(np.mean(h[keep] ** 2)))




@pytest.mark.slow
def test_optimistic_receiver_sigma_keeps_the_track_and_learns_the_scale(tmp_path):
    """An aircraft's receiver reports sigma 5x too small (variance 25x): the run exits 0, the
    track stays within 3 m and the learnt scale of the position R is near the truth's 25."""
    paths, truth = _scenario(tmp_path, profile="aircraft", gnss_rate=5.0, imu="tactical",
                             seed=32)
    spoil(paths, "sigma_x0.2", truth)
    log = io_text.StringIO()
    summary, worst, _ = _run(paths, truth, tmp_path, log=log)
    assert worst < LOST
    # the diagnosis: a tuning the run could learn, named with its factor (the truth's 5)
    note = next(line for line in log.getvalue().splitlines() if "sigma look" in line)
    factor = float(note.split("position sigma look ")[1].split("x")[0])
    assert 3.0 < factor < 9.0 and "optimistic" in note
    beta = summary.navigator.gate.scales.beta("gnss_position")
    assert 8.0 < beta < 80.0
    quality = datafiles.read_table(pipeline.quality_path(tmp_path / "solution.csv"))
    assert quality["noise_scale"][-1] > 8.0           # written per fix
    assert "process_noise_scale" in quality and "weight" in quality


def test_optimistic_imu_figures_are_learnt_as_process_noise(tmp_path):
    """A consumer robot whose config's IMU figures are 10x optimistic (PSDs 100x): every fix
    was rejected before; now the run keeps the track and the learnt Q scale is > 10, while R's
    scales stay within a factor of 3 of 1."""
    paths, truth = _scenario(tmp_path, profile="robot", gnss_rate=1.0, imu="consumer", seed=33,
                             gnss_sigma_h=0.5, gnss_sigma_v=1.0, gnss_sigma_vel=0.05)
    spoil(paths, "imu_x0.1", truth)
    summary, worst, _ = _run(paths, truth, tmp_path)
    assert worst < LOST
    scales = summary.navigator.gate.scales
    assert scales.alpha > 10.0
    assert all(1 / 3 < s.beta < 3 for s in scales.kinds.values())


def test_ten_second_imu_gap_while_turning_re_anchors(tmp_path):
    """10 s of IMU rows missing while the car turns, fixes going on: before, the bridge's yaw
    error (tens of degrees) made the gate reject the fixes for minutes and the track was lost by
    hundreds of metres; now the run holds the fixes, re-anchors and is back within 3 m 10 s
    after the gap, with the NIS of the next fixes at its normal level."""
    paths, truth = _scenario(tmp_path, profile="car", gnss_rate=1.0, imu="mems", seed=31)
    gap = spoil(paths, "gap_10", truth)
    summary, worst, _ = _run(paths, truth, tmp_path, gap)
    assert worst < LOST
    nav = summary.navigator
    assert nav.gate.reanchors >= 1 and len(nav.gaps) == 1
    log = nav.updates
    mask = log.kind_mask("gnss_position")
    t = log.column("time")[mask]
    nis = log.column("nis")[mask] / 3.0
    after = (t > gap[1] + 10.0) & (t < gap[1] + 70.0)
    assert np.median(nis[after]) < 1.5                # chi-square(3)/3 median: 0.79
    assert np.mean(log.column("accepted")[mask][after]) > 0.95
    # the solution flags the epochs mechanized from the bridge before the re-anchor
    sol = datafiles.read_table(tmp_path / "solution.csv")
    held = (sol["quality"].astype(int) & QUALITY_HELD) > 0
    assert held.any() and not held[sol["time"] < gap[0]].any()
    assert not held[sol["time"] > gap[1] + 60.0].any()


@pytest.mark.slow
def test_a_correctly_tuned_run_keeps_its_scales_near_one(tmp_path):
    """With the simulator's own figures the scales move little (the dead band): R's and Q's
    within a factor of 2 of 1 at the end."""
    paths, truth = _scenario(tmp_path, profile="car", gnss_rate=1.0, imu="mems", seed=31)
    summary, worst, _ = _run(paths, truth, tmp_path)
    scales = summary.navigator.gate.scales
    assert 0.5 < scales.alpha < 2.0
    assert all(0.5 < s.beta < 2.0 for s in scales.kinds.values())
    assert summary.navigator.gate.reanchors == 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_one_outlier_moves_no_scale(seed):
    """A consistent innovation sequence, and the same with one gross outlier (NIS 1e6) in the
    middle: the clipped level keeps the scales where the clean sequence leaves them (5 %)."""
    S = np.eye(3)
    ends = []
    for outlier in (1.0, 1000.0):
        rng = np.random.default_rng(seed)
        scales = NoiseScales()
        for k in range(200):
            dz = rng.standard_normal(3) * (outlier if k == 100 else 1.0)
            scales.learn("gnss_position", float(k), dz, S, float(dz @ dz), True)
        ends.append((scales.alpha, scales.beta("gnss_position")))
    assert ends[1][0] == pytest.approx(ends[0][0], rel=0.05)
    assert ends[1][1] == pytest.approx(ends[0][1], rel=0.05)


def test_the_level_is_centred_for_a_consistent_filter():
    """E[log chi2(d)] against a large sample: the level of a consistent filter is 0."""
    rng = np.random.default_rng(1)
    for dof in (1, 2, 3, 6):
        sample = np.log(rng.chisquare(dof, 400_000)).mean()
        assert expected_log_chi2(dof) == pytest.approx(sample, abs=0.01)
    assert CLIP > 0


def _fix(t, p, v, sigma=0.5, sigma_v=0.1):
    return TrackFix(t, p=np.asarray(p, float), Rp=np.eye(3) * sigma ** 2,
                    v=np.asarray(v, float), Rv=np.eye(3) * sigma_v ** 2,
                    dz_p=np.zeros(3))


def test_a_track_that_continues_re_anchors_and_a_jump_is_a_break():
    """Fixes moving at 10 m/s north that the INS rejects: a run continuing the last accepted
    fix re-anchors after RUN_LENGTH fixes; a run that starts 20 m off is a fault (BREAK)."""
    track = FixTrack()
    track.accepted(_fix(0.0, [0, 0, 0], [10, 0, 0]))
    verdicts = [track.rejected(_fix(float(k), [10 * k, 0, 0], [10, 0, 0])) for k in (1, 2, 3, 4)]
    assert verdicts == [WAIT, WAIT, WAIT, REANCHOR]
    track = FixTrack()
    track.accepted(_fix(0.0, [0, 0, 0], [10, 0, 0]))
    verdicts = [track.rejected(_fix(float(k), [10 * k + 20.0, 0, 0], [10, 0, 0]))
                for k in (1, 2, 3, 4)]
    assert verdicts == [BREAK] * 4


def test_attitude_from_velocity_changes_recovers_a_heading_error():
    """The INS's velocity changes are the truth's rotated by -30 deg: the estimate is 30 deg."""
    psi = math.radians(30.0)
    R = np.array([[math.cos(-psi), -math.sin(-psi), 0], [math.sin(-psi), math.cos(-psi), 0],
                  [0, 0, 1]])
    run = []
    for k in range(6):
        v = np.array([5 * math.cos(0.4 * k), 5 * math.sin(0.4 * k), 0.0])
        fix = _fix(float(k), [0, 0, 0], v, sigma_v=0.05)
        fix.v_ins = R @ v
        run.append(fix)
    estimate = attitude_from_velocity_changes(run)
    assert estimate is not None and estimate[2][2]
    assert math.degrees(estimate[0][2]) == pytest.approx(30.0, abs=0.5)
    assert math.degrees(estimate[1][2]) < 5.0


def test_quality_flags_name_the_epochs_past_the_limits():
    """Bit 1: horizontal sigma above the bound; bit 2: held after a long IMU gap."""
    flags = quality_flags(np.array([1.0, 40.0, 1.0]), np.array([1.0, 40.0, 1.0]), 50.0,
                          np.array([0.0, 0.0, 1.0]))
    assert flags.tolist() == [0, QUALITY_POSITION_STD, QUALITY_HELD]


def test_an_unaided_tail_is_flagged_once_its_sigma_passes_the_bound(tmp_path):
    """Fixes ending 100 s before the IMU, [filter] quality_position_std = 5 m: the solution is
    flagged from where its horizontal sigma passes 5 m on, never before the fixes end."""
    paths, truth = _scenario(tmp_path, profile="car", gnss_rate=1.0, imu="mems", seed=31)
    gnss = datafiles.read_table(paths["gnss"])
    end = gnss["time"][-1] - 100.0
    datafiles.write_table(paths["gnss"], {k: v[gnss["time"] <= end] for k, v in gnss.items()},
                   {n: "%.10f" if n in ("lat", "lon") else "%.9g" for n in gnss})
    with open(paths["config"], "a") as fh:
        fh.write("\n[filter]\nquality_position_std = 5.0\n")
    pipeline.run_files(paths["imu"], paths["gnss"], paths["config"], tmp_path / "s.csv",
                       log=None)
    sol = datafiles.read_table(tmp_path / "s.csv")
    flagged = (sol["quality"].astype(int) & QUALITY_POSITION_STD) > 0
    sigma_h = np.hypot(sol["pos_std_n"], sol["pos_std_e"])
    assert flagged.any() and not flagged[sol["time"] <= end].any()
    np.testing.assert_array_equal(flagged, sigma_h > 5.0)


def test_a_long_imu_gap_with_the_fixes_ending_inside_it_is_flagged(tmp_path):
    """IMU rows missing for 150 s and the fixes ending inside that gap: the run exits 0 and
    every epoch after the gap is flagged in `quality` (held: no fix re-anchored the bridge;
    and past the sigma bound), none before it. Before, the epochs after such a gap were
    written as if sound (a height of 6.2e7 m on a 2 h gap)."""
    from ins_gnss.mistune import cut_imu
    paths, truth = _scenario(tmp_path, profile="car", gnss_rate=1.0, imu="mems", seed=31)
    t0 = truth["time"][0]
    cut_imu(paths["imu"], t0 + 100.0, 150.0)
    gnss = datafiles.read_table(paths["gnss"])
    keep = gnss["time"] <= t0 + 150.0
    datafiles.write_table(paths["gnss"], {k: v[keep] for k, v in gnss.items()},
                   {n: "%.10f" if n in ("lat", "lon") else "%.9g" for n in gnss})
    pipeline.run_files(paths["imu"], paths["gnss"], paths["config"], tmp_path / "s.csv",
                       log=None)
    sol = datafiles.read_table(tmp_path / "s.csv")
    quality = sol["quality"].astype(int)
    after = sol["time"] > t0 + 250.0 + 1e-3
    assert after.any() and np.all(quality[after] & QUALITY_HELD)
    assert np.all(quality[sol["time"] < t0 + 100.0] == 0)


def test_a_run_keeps_the_scales_it_began_with_for_its_re_anchor():
    """The noise scales as the first rejected fix of a run found them are kept (a copy that
    later learning does not touch), for the re-anchor to restore: the run's innovations were
    the INS's error."""
    track = FixTrack()
    track.accepted(_fix(0.0, [0, 0, 0], [10, 0, 0]))
    scales = NoiseScales()
    track.rejected(_fix(1.0, [10, 0, 0], [10, 0, 0]), scales=scales)
    scales.alpha = 50.0
    track.rejected(_fix(2.0, [20, 0, 0], [10, 0, 0]), scales=scales)
    assert track.scales_before.alpha == 1.0
    assert track.copy().scales_before is track.scales_before


def test_one_re_anchored_run_moves_a_scale_by_at_most_its_lesson():
    """What one run taught (Q x1e4, R x18 after an [initial] yaw 180 deg off) is kept within
    RUN_LESSON of the scales the run began with, either way."""
    from ins_gnss.update_step import RUN_LESSON
    before = NoiseScales()
    before.learn("gnss_velocity", 0.0, np.zeros(3), np.eye(3), 3.0, True)
    after = before.copy()
    after.alpha, after.kinds["gnss_velocity"].beta = 1e4, 1e-3
    after.bounded_by(before, RUN_LESSON)
    assert after.alpha == RUN_LESSON and after.beta("gnss_velocity") == 1.0 / RUN_LESSON


def test_a_hold_after_a_gap_ends_on_a_straight_drive(tmp_path):
    """A 5 s IMU gap on a straight drive at 15 m/s: no turn ever shows the yaw, so the hold
    ends on the course (5 s after it) once gravity shows the INS level, and the run goes back
    to its accuracy; before, the hold lasted to the end of the run (244 re-anchors, one per
    fix, horizontal RMS 2 m)."""
    from ins_gnss import scenarios
    from ins_gnss.mistune import cut_imu
    profile = scenarios.Profile("straight", {"speed": 15.0, "heading": 0.6, "gamma": 0.0,
                                             "alpha": 0.0}, ())
    errors = simulate.ImuErrorModel.preset("mems")
    result = simulate.simulate(profile=profile, duration=300.0, imu_rate=100.0, gnss_rate=1.0,
                               imu_errors=errors, seed=31)
    paths = simulate.write_scenario(result, tmp_path)
    truth = datafiles.read_table(paths["truth"])
    t0 = truth["time"][0]
    cut_imu(paths["imu"], t0 + 150.0, 5.0)
    summary, _, _ = _run(paths, truth, tmp_path)
    sol = datafiles.read_table(tmp_path / "solution.csv")
    held = (sol["quality"].astype(int) & QUALITY_HELD) > 0
    assert held.any() and not held[sol["time"] > t0 + 180.0].any()
    assert summary.navigator.gate.reanchors < 20
    al = evaluate.align(sol, truth)
    late = al.time > t0 + 200.0
    assert np.sqrt(np.mean(al.mag["horizontal"][late] ** 2)) < 1.0
