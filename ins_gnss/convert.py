"""`ins-gnss convert SOURCE [SOURCE ...] -o DIR`: logs of the field into the contract's files.

Reads the sources with ins_gnss.sources.load (ROS 1/2 bags, u-blox UBX, NMEA, RTKLIB .pos,
i2Nav text; see that package for every format, axis and time convention), then writes into DIR,
each file atomically and only after every source has been read and checked:

    imu.csv        time + rates (gyro_x.., accel_x..) or increments (dtheta_x.., dvel_x..), FRD
    gnss.csv       time,lat,lon,height[,sigma_n..][,vel_n..,sigma_vn..] + the source's quality
                   columns (RTKLIB q and ns, UBX fix_type and num_sv, NMEA quality and num_sv,
                   ROS status), which `ins-gnss run` ignores
    odometer.csv   time,speed (m/s, signed), the schema of `ins-gnss run --odometer`
    truth.csv      time,lat,lon,height,vel_n,vel_e,vel_d,roll,pitch,yaw (i2Nav trajectories)
    config.toml    a skeleton holding what the sources tell (lever arm where known; noise and
                   sigma figures as comments), valid for `ins-gnss run -c`
    convert.log    every record a source held that is in none of the files above (a bad
                   checksum, a truncated last message, a fix flagged invalid, ...), one line each
                   under a count by cause per source (format_log; docs/formats.md)

and prints what it found (sources, topics or messages, counts, rates, time spans, what was
skipped by cause) unless -q. The output folder and every file it will hold are checked before
a source is read (outputs.py), an output that would replace a source is refused, and the
files appear together or not at all (outputs.OutputSet).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from . import datafiles
from .config import parse_config
from .errors import InputError
from .outputs import OutputSet, check_output_folder, same_file
from .simulate import ANGLE_FORMAT, DATA_FORMAT, TIME_FORMAT, output_folder

if sys.version_info >= (3, 11):
    import tomllib
else:                                            # pragma: no cover - Python 3.10
    import tomli as tomllib

VELOCITY_FORMAT = "%.9f"
HEIGHT_FORMAT = "%.6f"
OUTPUT_FILES = ("imu.csv", "gnss.csv", "odometer.csv", "truth.csv", "config.toml", "convert.log")


def check_outputs(specs, out, option="-o") -> None:
    """Before any source is read: the output folder and the OUTPUT_FILES it may hold pass
    outputs.check_output_folder, and none of them is one of the sources (an i2Nav prefix
    imu:/gnss:/truth: stripped)."""
    from .sources.i2nav import parse_kind

    check_output_folder(out, option, OUTPUT_FILES)
    for spec in specs:
        source = parse_kind(str(spec))[1]
        for name in OUTPUT_FILES:
            if same_file(Path(out) / name, source):
                raise InputError(f"{option} {out}: {Path(out) / name} would overwrite the "
                                 f"source {source}; choose another output folder")


def write(data, out) -> dict:
    """Write the files of the module docstring into `out`, all of them or none; returns
    {name: path}."""
    out = output_folder(out, "-o")
    written = {}
    with OutputSet() as files:
        if data.imu is not None:
            written["imu"] = out / "imu.csv"
            datafiles.write_table(written["imu"], data.imu_columns,
                           {n: TIME_FORMAT if n == "time" else DATA_FORMAT
                            for n in data.imu_columns}, output=files)
        if data.gnss is not None:
            written["gnss"] = out / "gnss.csv"
            datafiles.write_table(written["gnss"], *gnss_columns(data), output=files)
        if data.odometer is not None:
            written["odometer"] = out / "odometer.csv"
            datafiles.write_table(written["odometer"], data.odometer,
                           {"time": TIME_FORMAT, "speed": DATA_FORMAT}, output=files)
        if data.truth is not None:
            written["truth"] = out / "truth.csv"
            fmt = {n: ANGLE_FORMAT for n in ("lat", "lon", "roll", "pitch", "yaw")}
            fmt.update({"time": TIME_FORMAT, "height": HEIGHT_FORMAT})
            fmt.update({n: VELOCITY_FORMAT for n in datafiles.GNSS_VELOCITY_COLUMNS})
            datafiles.write_table(written["truth"], data.truth, fmt, output=files)
        written["config"] = out / "config.toml"
        text = config_skeleton(data)
        parse_config(tomllib.loads(text), "config skeleton")       # valid by construction
        with files.file(written["config"]) as fh:
            fh.write(text)
        written["log"] = out / "convert.log"
        with files.file(written["log"]) as fh:
            fh.write(format_log(data.sources))
        files.commit()
    return written


def format_log(sources) -> str:
    """convert.log (docs/formats.md): two '#' lines, then per source (in the order given) the
    line 'SOURCE (KIND): N skipped: CAUSE xK, ...' (or 'nothing skipped') followed by one line
    'SOURCE: WHERE: CAUSE: DETAIL' per record left out, in the order the reader met them."""
    lines = ["# ins-gnss convert: the records of each source that are in none of the files "
             "written",
             "# SOURCE (KIND): count by cause, then SOURCE: WHERE: CAUSE: DETAIL per record"]
    for s in sources:
        lines.append(f"{s.path} ({s.kind}): {s.skipped.summary()}")
        lines += [f"{s.path}: {where}: {cause}" + (f": {detail}" if detail else "")
                  for where, cause, detail in s.skipped.records]
    return "\n".join(lines) + "\n"


def gnss_columns(data):
    """({column: array}, formats) of gnss.csv."""
    g = data.gnss
    columns = {"time": g.time, "lat": g.lat, "lon": g.lon, "height": g.height}
    fmt = {"time": TIME_FORMAT, "lat": ANGLE_FORMAT, "lon": ANGLE_FORMAT, "height": HEIGHT_FORMAT}
    if g.sigma_ned is not None:
        columns.update({n: g.sigma_ned[:, i] for i, n in enumerate(datafiles.GNSS_SIGMA_COLUMNS)})
    if g.vel_ned is not None:
        columns.update({n: g.vel_ned[:, i] for i, n in enumerate(datafiles.GNSS_VELOCITY_COLUMNS)})
        fmt.update({n: VELOCITY_FORMAT for n in datafiles.GNSS_VELOCITY_COLUMNS})
        if g.sigma_vel is not None:
            columns.update({n: g.sigma_vel[:, i]
                            for i, n in enumerate(datafiles.GNSS_VELOCITY_SIGMA_COLUMNS)})
    for name, values in data.gnss_extra.items():
        columns[name] = values
        fmt[name] = "%.9g"
    return columns, fmt


def config_skeleton(data) -> str:
    """TOML with the lever arm where a source gives it and the rest as comments."""
    names = ", ".join(str(s.path) for s in data.sources)
    lines = [f"# ins-gnss convert: config skeleton from {names}",
             "# Only what the sources tell; every key left out keeps its documented default.",
             "", "[imu]"]
    noise = data.imu_noise
    if noise:
        lines.append("# noise densities from the IMU messages' covariance (the driver's "
                     "figures: check them against the datasheet or an Allan variance)")
    for key, unit in (("gyro_arw", "deg/sqrt(h)"), ("accel_vrw", "m/s/sqrt(h)")):
        if key in noise:
            lines.append(f"# {key} = {noise[key]:.4g}    # {unit}")
    if not noise:
        lines.append("# the sources state no IMU noise: take gyro_arw, accel_vrw, ... from "
                     "the datasheet")
    lines += ["", "[gnss]"]
    if data.lever_arm_b is not None:
        arm = ", ".join(f"{v:.4f}" for v in data.lever_arm_b)
        lines.append(f"lever_arm = [{arm}]    # m, body FRD, IMU to antenna, from the sources")
    else:
        lines.append("# lever_arm = [0.0, 0.0, 0.0]    # m, body FRD, IMU to antenna: not in "
                     "the sources, measure it")
    g = data.gnss
    if g is not None and g.sigma_ned is not None:
        med = np.median(g.sigma_ned, axis=0)
        lines.append(f"# the fixes carry sigma columns (median north/east/down {med[0]:.3g}, "
                     f"{med[1]:.3g}, {med[2]:.3g} m): sigma_horizontal/sigma_vertical are unused")
    elif g is not None:
        lines.append("# the fixes carry no sigma: sigma_horizontal = 2.0, sigma_vertical = 4.0 "
                     "(m, the defaults) apply")
    if g is not None and g.vel_ned is not None and g.sigma_vel is not None:
        med = np.median(g.sigma_vel, axis=0)
        lines.append(f"# the fixes carry velocity sigma columns (median {med[0]:.3g}, "
                     f"{med[1]:.3g}, {med[2]:.3g} m/s)")
    for what in data.gnss_defaults_used:
        lines.append(f"# some fixes gave no {what}: the default [gnss] value was written")
    return "\n".join(lines) + "\n"


def _rate(t):
    if len(t) < 2:
        return "1 row"
    dt = float(np.median(np.diff(t)))
    return f"{len(t)} rows, {1.0 / dt:.4g} Hz" if dt > 0 else f"{len(t)} rows"


def describe(data, written) -> str:
    """What was found and written, for stdout."""
    lines = []
    for s in data.sources:
        lines.append(f"{s.path} ({s.kind}):")
        lines += [f"  {note}" for note in s.notes]
        lines.append(f"  {s.skipped.summary()}" + (f" (each in {written['log']})"
                                                    if s.skipped else ""))
    lines.append(f"time base: {data.time_base}")
    for name, t in (("imu", None if data.imu is None else data.imu.time),
                    ("gnss", None if data.gnss is None else data.gnss.time),
                    ("odometer", None if data.odometer is None else data.odometer["time"]),
                    ("truth", None if data.truth is None else data.truth["time"])):
        if t is not None:
            lines.append(f"{written[name]}: {_rate(t)}, {t[0]:.3f} .. {t[-1]:.3f} s "
                         f"({t[-1] - t[0]:.1f} s)")
    lines.append(f"{written['config']}: skeleton")
    skipped = sum(len(s.skipped) for s in data.sources)
    lines.append(f"{written['log']}: " + (f"{skipped} skipped record{'s' * (skipped != 1)} "
                                           "listed" if skipped else "nothing skipped"))
    return "\n".join(lines) + "\n"
