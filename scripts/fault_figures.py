#!/usr/bin/env python3
"""The fault figures of docs/validation.md (Accuracy, simulated): tests/integration/test_faults.py's MEMS car with GNSS
velocity (480 s, seed 12), a 20 m north offset on the positions for 60 s from t0 + 150 s, with
the gate on and off, and a permanent 20 m step from t0 + 150 s.

    python scripts/fault_figures.py
"""
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from figures_common import FAULT_SCENARIO, horizontal, run_folder, shifted_north  # noqa: E402
from ins_gnss import datafiles, simulate            # noqa: E402
from ins_gnss.protocols import solution_errors  # noqa: E402


def main():
    folder = Path(tempfile.mkdtemp())
    result = simulate.simulate(**dict(FAULT_SCENARIO, gnss_velocity=True, duration=480.0, seed=12))
    simulate.write_scenario(result, folder)
    truth, table = datafiles.read_table(folder / "truth.csv"), datafiles.read_table(folder / "gnss.csv")
    t0, t1 = result.t0 + 150.0, result.t0 + 210.0
    faulty = shifted_north(table, (table["time"] >= t0) & (table["time"] < t1), 20.0)
    for name, extra in (("gated", ""), ("ungated", "gate_probability = 1.0")):
        sol, summary = run_folder(folder, gnss_table=faulty, config_extra=extra)
        err = solution_errors(sol, truth)
        hz = horizontal(err)
        during = (err["time"] >= t0) & (err["time"] < t1)
        after = err["time"] >= t1 + 40.0
        print(f"60 s fault, {name}: max horizontal error during it {hz[during].max():.2f} m, "
              f"RMS from 40 s after it {np.sqrt(np.mean(hz[after] ** 2)):.2f} m, "
              f"{summary.fixes_rejected} fixes rejected")
    clean, _ = run_folder(folder)
    print(f"clean run: horizontal RMS {np.sqrt(np.mean(horizontal(solution_errors(clean, truth)) ** 2)):.2f} m")
    sol, summary = run_folder(folder, gnss_table=shifted_north(table, table["time"] >= t0, 20.0))
    err = solution_errors(sol, truth)
    end = err["time"] >= err["time"][-1] - 30.0
    print(f"permanent step: {summary.navigator.recoveries} gate recovery, north error over the "
          f"last 30 s {err['pos_ned'][end, 0].min():.2f} to {err['pos_ned'][end, 0].max():.2f} m "
          "(20 m = on the stepped fixes)")


if __name__ == "__main__":
    main()
