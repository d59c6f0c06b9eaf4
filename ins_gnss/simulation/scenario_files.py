"""A simulated scenario's files: imu.csv, gnss.csv, truth.csv and config.toml
(docs/formats.md schemas), and odometer.csv; the number formats they are written with."""
from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .. import datafiles
from ..errors import InputError
from .common import _stepper

if TYPE_CHECKING:                                   # pragma: no cover
    from .result import SimulationResult

TIME_FORMAT = "%.9f"                    # s; 1 ns at ~6e5 s (15 significant digits)
DATA_FORMAT = "%.15e"                   # 16 significant digits: increments round-trip to ~1e-16
ANGLE_FORMAT = "%.12f"                  # deg; 1e-12 deg = 0.1 um on the Earth


def _toml_value(value):
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, str):
        return json.dumps(value)                 # a TOML basic string
    return repr(float(value))


def config_toml(result: "SimulationResult", include_origin=True) -> str:
    """The config document as TOML text, with a comment naming the simulated error terms the
    docs/formats.md keys cannot express."""
    unmodelled = result.imu_errors.unmodelled_terms()
    lines = [f"# ins-gnss simulate: profile {result.profile.name}, seed {result.seed}, "
             f"t0 {result.t0!r} s",
             "# Not expressible in this config (the filter omits them): accelerometer "
             "non-linearity, gyro g-sensitivity, explicit M/K2/G matrices;",
             "# simulated here: " + (", ".join(f"{k} = {np.asarray(v).tolist()}"
                                               for k, v in unmodelled.items()) or "none (all zero)")]
    for section, table in result.config.items():
        lines.append(f"\n[{section}]")
        for key, value in table.items():
            if key == "origin" and not include_origin:
                continue
            lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def output_folder(out_dir, option="--out") -> Path:
    """The output folder, created if missing; InputError if it is a file or cannot be made."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out} ({option}): exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out} ({option}): cannot create the folder ({exc.strerror})") from None
    return out


SCENARIO_FILES = ("imu.csv", "gnss.csv", "truth.csv", "config.toml")     # write_scenario's
WRITE_STAGES = 3


def write_scenario(result: "SimulationResult", out_dir, imu_form="increments",
                   include_origin=True, *, progress=None, imu_time_offset=0.0) -> dict:
    """Write imu.csv, gnss.csv, truth.csv and config.toml (docs/formats.md schemas) into out_dir,
    each atomically; returns {name: path}. imu_form: 'increments' or 'rates'. progress: a
    progress.Bar (or None), given WRITE_STAGES steps. imu_time_offset S (s): imu.csv's stamps
    are the GNSS times minus S (IMU time + S = GNSS time, the clock error that [imu]
    time_offset corrects); the other files stay on the GNSS time base."""
    step = _stepper(progress)
    if imu_form not in ("increments", "rates"):
        raise InputError(f"imu_form (--form): expected 'increments' or 'rates', got {imu_form!r}")
    out = output_folder(out_dir)
    paths = {name: out / f"{name}.{ext}" for name, ext in
             (("imu", "csv"), ("gnss", "csv"), ("truth", "csv"), ("config", "toml"))}

    step("writing imu.csv")
    imu = result.imu
    names = datafiles.IMU_INCREMENT_COLUMNS if imu_form == "increments" else datafiles.IMU_RATE_COLUMNS
    a, b = (imu.dtheta_b, imu.dv_b) if imu_form == "increments" else (imu.gyro, imu.accel)
    columns = {names[0]: imu.time if imu_time_offset == 0.0 else imu.time - imu_time_offset}
    columns.update({n: a[:, i] for i, n in enumerate(names[1:4])})
    columns.update({n: b[:, i] for i, n in enumerate(names[4:7])})
    datafiles.write_table(paths["imu"], columns, {n: TIME_FORMAT if n == "time" else DATA_FORMAT
                                           for n in names})

    step("writing gnss.csv")
    g = result.gnss
    columns = {"time": g.time, "lat": g.lat, "lon": g.lon, "height": g.height}
    if g.has_sigmas:
        columns.update({n: g.sigma_ned[:, i] for i, n in enumerate(datafiles.GNSS_SIGMA_COLUMNS)})
    if g.has_velocity:
        columns.update({n: g.vel_ned[:, i] for i, n in enumerate(datafiles.GNSS_VELOCITY_COLUMNS)})
        if g.has_sigmas:
            columns.update({n: g.sigma_vel[:, i]
                            for i, n in enumerate(datafiles.GNSS_VELOCITY_SIGMA_COLUMNS)})
    fmt = {"time": TIME_FORMAT, "lat": ANGLE_FORMAT, "lon": ANGLE_FORMAT, "height": "%.6f"}
    fmt.update({n: "%.9f" for n in datafiles.GNSS_VELOCITY_COLUMNS})
    datafiles.write_table(paths["gnss"], columns, fmt)

    step("writing truth.csv")
    t = result.truth
    s = t.states
    euler = t.euler_deg
    columns = {"time": t.time, "lat": t.lat_deg, "lon": t.lon_deg, "height": s.height,
               "vel_n": s.v_eb_n[:, 0], "vel_e": s.v_eb_n[:, 1], "vel_d": s.v_eb_n[:, 2],
               "roll": euler[:, 0], "pitch": euler[:, 1], "yaw": euler[:, 2]}
    for i, axis in enumerate("xyz"):
        columns[f"gyro_bias_{axis}"] = t.gyro_bias[:, i]
    for i, axis in enumerate("xyz"):
        columns[f"accel_bias_{axis}"] = t.accel_bias[:, i]
    fmt = {n: DATA_FORMAT for n in columns}
    fmt.update({"time": TIME_FORMAT, "lat": ANGLE_FORMAT, "lon": ANGLE_FORMAT, "height": "%.9f",
                "roll": ANGLE_FORMAT, "pitch": ANGLE_FORMAT, "yaw": ANGLE_FORMAT})
    datafiles.write_table(paths["truth"], columns, fmt)

    with datafiles.atomic_output(paths["config"]) as fh:
        fh.write(config_toml(result, include_origin))
    step(None)
    return paths


def write_odometer(odometer: datafiles.OdometerData, path) -> Path:
    """odometer.csv (`time,speed`, s and m/s: the schema of `ins-gnss run --odometer`)."""
    datafiles.write_table(path, {"time": odometer.time, "speed": odometer.speed},
                   {"time": TIME_FORMAT, "speed": "%.6f"})
    return Path(path)
