"""The lever-arm and clock-offset states' figures (docs/validation.md, README): the simulated
turning MEMS car of ins_gnss/calibration_protocol.py (400 s, seed 1, 2 cm fixes) started from a
zero lever arm (true (0.5, 0.2, -1.0) m) and from IMU stamps 0.05 s early, against the run
given the right values; the Monte-Carlo NEES of tests/integration/test_calibration_states.py;
and rtklibexplorer_drive with time_offset_std = 0.1 s instead of its fitted -0.08 s.

    python scripts/calibration_figures.py
    python scripts/calibration_figures.py --durations     # 400, 900, 1200 s drives, seeds 1-3
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from scipy.stats import chi2  # noqa: E402

from ins_gnss import calibration_protocol as cp, protocols  # noqa: E402
from ins_gnss.config import load_config  # noqa: E402

RTKLIB = REPO / "data" / "real" / "rtklibexplorer_drive"


def car_figures():
    case = cp.car_case(seed=1, duration=400.0)
    right, right_s = cp.run(case), cp.run(case, smooth=True)
    lever = cp.run(case, lever_arm=(0.0, 0.0, 0.0), lever_arm_std=0.5)
    lever_s = cp.run(case, lever_arm=(0.0, 0.0, 0.0), lever_arm_std=0.5, smooth=True)
    at_truth = cp.run(case, lever_arm_std=0.5)
    clock = cp.run(case, imu_shift=cp.TRUE_TIME_OFFSET, time_offset_std=0.1)
    clock_s = cp.run(case, imu_shift=cp.TRUE_TIME_OFFSET, time_offset_std=0.1, smooth=True)
    rms = lambda sol, skip=cp.SKIP: cp.horizontal_rms(sol, case, skip)      # noqa: E731
    for name, sol in (("from zero", lever), ("from the truth", at_truth)):
        e = np.array([cp.final(sol, f"lever_arm_{a}") for a in "xyz"]) - cp.LEVER_ARM_B
        s = [cp.final(sol, f"lever_arm_std_{a}") for a in "xyz"]
        print(f"lever arm {name}: error x {100 * e[0]:+.1f} y {100 * e[1]:+.1f} z "
              f"{100 * e[2]:+.1f} cm (horizontal {100 * np.hypot(e[0], e[1]):.1f}, vertical "
              f"{100 * abs(e[2]):.1f}), 1-sigma {100 * s[0]:.1f} {100 * s[1]:.1f} "
              f"{100 * s[2]:.1f} cm")
    e = cp.final(clock, "time_offset") - cp.TRUE_TIME_OFFSET
    print(f"time offset: error {1000 * e:+.2f} ms, 1-sigma "
          f"{1000 * cp.final(clock, 'time_offset_std'):.2f} ms")
    print(f"horizontal RMS after {cp.SKIP:.0f} s: right values {100 * rms(right):.2f} cm; "
          f"lever arm from zero {100 * rms(lever):.2f} cm (ratio {rms(lever) / rms(right):.2f}; "
          f"after 200 s {rms(lever, 200) / rms(right, 200):.2f}), from the truth ratio "
          f"{rms(at_truth) / rms(right):.2f}; clock {100 * rms(clock):.2f} cm (ratio "
          f"{rms(clock) / rms(right):.2f})")
    print(f"smoothed: right {100 * rms(right_s):.2f} cm; lever arm ratio "
          f"{rms(lever_s) / rms(right_s):.2f}; clock ratio {rms(clock_s) / rms(right_s):.2f}")
    for imu in ("tactical", "perfect"):          # the same car, another IMU: the lever arm
        case = cp.car_case(seed=1, duration=400.0, imu_errors=imu)      # from the truth
        sol = cp.run(case, lever_arm_std=0.5)
        free, exact = cp.horizontal_rms(sol, case), cp.horizontal_rms(cp.run(case), case)
        e = np.array([cp.final(sol, f"lever_arm_{a}") for a in "xyz"]) - cp.LEVER_ARM_B
        print(f"{imu} IMU, lever arm from the truth: error x {1000 * e[0]:+.1f} y "
              f"{1000 * e[1]:+.1f} z {1000 * e[2]:+.1f} mm; horizontal RMS {100 * free:.2f} vs "
              f"{100 * exact:.2f} cm exact (ratio {free / exact:.2f})")


def nees_figures(seeds=range(11, 19), lever_std=0.1, clock_std=0.02, duration=300.0):
    nees = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        offset, shift = rng.normal(0.0, lever_std, 3), rng.normal(0.0, clock_std)
        case = cp.car_case(seed=seed, duration=duration)
        _, summary = cp.solve(case, lever_arm=np.array(cp.LEVER_ARM_B) - offset,
                              lever_arm_std=lever_std, time_offset_std=clock_std,
                              imu_shift=shift)
        nees.append(cp.calibration_nees(summary.navigator, cp.LEVER_ARM_B, shift))
    low, high = chi2.ppf([0.025, 0.975], 4 * len(nees))
    print(f"NEES (lever arm + clock, 4 dof) over {len(nees)} runs of {duration:.0f} s, priors "
          f"{lever_std} m / {clock_std} s: sum {sum(nees):.1f}, 95 % interval [{low:.1f}, "
          f"{high:.1f}]; largest {max(nees):.1f}")


def rtklib_figure():
    config = load_config(RTKLIB / "config.toml").with_values(
        {"imu": {"time_offset": 0.0, "time_offset_std": 0.1}})
    sol, _ = protocols.solve(RTKLIB, config=config)
    print(f"rtklibexplorer_drive, time_offset 0 with time_offset_std 0.1 s: found "
          f"{sol['time_offset'][-1]:+.4f} s (1-sigma {1000 * sol['time_offset_std'][-1]:.1f} ms;"
          f" the shipped fitted value -0.08 s)")


def duration_figures(durations=(400.0, 900.0, 1200.0), seeds=(1, 2, 3)):
    """The lever arm from zero on longer drives: the horizontal RMS ratio to the exact lever
    arm's run after SKIP and after 200 s, smoothed, and calibrating then fixing (the same data
    again with lever_arm = the last estimate, no lever_arm_std)."""
    print("| duration | ratio after 60 s | after 200 s | smoothed | calibrate, then fix | "
          "x 1-sigma |")
    print("|---|---|---|---|---|---|")
    for duration in durations:
        cols, sigmas = [[], [], [], []], []
        for seed in seeds:
            case = cp.car_case(seed=seed, duration=duration)
            right, right_s = cp.run(case), cp.run(case, smooth=True)
            free = cp.run(case, lever_arm=(0.0, 0.0, 0.0), lever_arm_std=0.5)
            free_s = cp.run(case, lever_arm=(0.0, 0.0, 0.0), lever_arm_std=0.5, smooth=True)
            fixed = cp.run(case, lever_arm=[cp.final(free, f"lever_arm_{a}") for a in "xyz"])
            rms = lambda sol, skip=cp.SKIP: cp.horizontal_rms(sol, case, skip)   # noqa: E731
            cols[0].append(rms(free) / rms(right))
            cols[1].append(rms(free, 200.0) / rms(right, 200.0))
            cols[2].append(rms(free_s) / rms(right_s))
            cols[3].append(rms(fixed) / rms(right))
            sigmas.append(cp.final(free, "lever_arm_std_x"))
        text = " | ".join(", ".join(f"{v:.3f}" for v in col) for col in cols)
        print(f"| {duration:.0f} s | {text} | "
              + ", ".join(f"{100 * v:.1f}" for v in sigmas) + " cm |")


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if "--durations" in argv:
        duration_figures()
        return 0
    car_figures()
    nees_figures()
    rtklib_figure()
    return 0


if __name__ == "__main__":
    sys.exit(main())
