"""Helpers the figure scripts share (fault_figures.py, outage_attitude.py, gyro_pitch_check.py):
a shipped log loaded with changed config keys, a run to solution columns, a simulated scenario
folder run through `run_files` with an edited GNSS table or config, and horizontal errors.
Scripts only: the tests do not import it (tests/ and scripts/ do not import each other)."""
from __future__ import annotations

import sys
import tomllib
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:                    # run from a checkout without installing
    sys.path.insert(0, str(REPO))

from ins_gnss import datafiles, protocols  # noqa: E402
from ins_gnss.config import parse_config  # noqa: E402
from ins_gnss.pipeline import run_files  # noqa: E402

# The MEMS car of tests/integration/test_faults.py (SCENARIO there; fault_figures.py runs it
# with GNSS velocity for 480 s, seed 12)
FAULT_SCENARIO = dict(profile="car", duration=420.0, imu_rate=100.0, gnss_rate=1.0,
                      imu_errors="mems", gnss_sigma_h=1.5, gnss_sigma_v=1.5, gnss_sigma_vel=0.1,
                      perturb_initial=True, gnss_velocity=False, seed=11)


def load(case, settings):
    """(Config, ImuData, GnssData) of data/real/<case> with "SECTION.KEY=VALUE" `settings`."""
    folder = REPO / "data" / "real" / case
    doc = tomllib.loads((folder / "config.toml").read_text())
    for item in settings:
        key, value = item.split("=", 1)
        section, name = key.split(".")
        doc.setdefault(section, {})[name] = tomllib.loads(f"x = {value}")["x"]
    return (parse_config(doc, str(folder / "config.toml")), datafiles.read_imu(folder / "imu.csv"),
            datafiles.read_gnss(folder / "gnss.csv"))


def run(config, imu, gnss):
    """The solution columns of pipeline.navigate."""
    return protocols.solution_columns(config, imu, gnss)[0]


def run_folder(folder, gnss_table=None, config_extra=""):
    """(solution table, RunSummary) of `ins-gnss run` on a simulated scenario folder, with
    `gnss_table` in place of its gnss.csv and `config_extra` lines added to its [gnss]."""
    gnss_path = folder / "gnss.csv"
    if gnss_table is not None:
        gnss_path = folder / "gnss_edit.csv"
        datafiles.write_table(gnss_path, gnss_table, {"lat": "%.12f", "lon": "%.12f"})
    config = folder / "config.toml"
    if config_extra:
        config = folder / "config_edit.toml"
        config.write_text((folder / "config.toml").read_text().replace("[gnss]", "[gnss]\n" + config_extra, 1))
    out = folder / "solution.csv"
    summary = run_files(folder / "imu.csv", gnss_path, config, out, log=None)
    return datafiles.read_table(out), summary


def shifted_north(table, rows, metres):
    """The GNSS table with `rows` moved `metres` north (converted with the meridian radius)."""
    out = {k: v.copy() for k, v in table.items()}
    out["lat"][rows] += np.degrees(metres / 6.36e6)
    return out


def horizontal(err):
    """Horizontal error (m) of protocols.solution_errors' pos_ned."""
    return np.hypot(err["pos_ned"][:, 0], err["pos_ned"][:, 1])
