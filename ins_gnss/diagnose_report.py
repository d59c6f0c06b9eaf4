"""`ins-gnss diagnose` on files: read and check the inputs, run the checks of diagnose.py and
diagnose_offset.py, print the report (one block per check: its figures, then `finding:` lines
each with the config line to write) and write the JSON file (report_json) atomically.

Bad input (a file, a config key, --offsets, a refused --json path) is an InputError before any
check runs; a decisive plausibility finding is a finding of the report, not an error.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import (datafiles, diagnose, diagnose_offset, diagnose_sensors, plausibility,
               sensor_files, tune)
from . import outputs as out_files
from .config import load_config, parse_config

if sys.version_info >= (3, 11):
    import tomllib
else:                                            # pragma: no cover - Python 3.10
    import tomli as tomllib

JSON_VERSION = 1


@dataclass
class Report:
    """The checks of one log (diagnose.Check, in order), why the filter checks were left out
    (None when they ran), the inputs' names and the seconds taken."""
    imu_path: str
    gnss_path: str
    config_path: str | None
    checks: list = field(default_factory=list)
    skipped: str | None = None
    runs: int = 0
    seconds: float = 0.0

    @property
    def findings(self) -> list:
        return [f for c in self.checks for f in c.findings]


def diagnose_log(document, imu, gnss, offsets=None, source="config", config_path=None,
                 progress=None, sensors=None) -> Report:
    """Every check of diagnose.py on a log (datafiles.ImuData, GnssData) with a config document
    (a TOML dict; {} for the defaults).

    Parameters
    ----------
    document : dict
        The config as TOML data.
    imu, gnss : datafiles.ImuData, datafiles.GnssData
        The log, the IMU in its own axes and time stamps.
    offsets : sequence of float or None, optional
        The [imu] time_offset sweep (s); None: diagnose_offset.OFFSET_SWEEP.
    source : str, optional
        The config's name in error messages.
    config_path : str or None, optional
        Shown in the report.
    progress : progress.Bar or None, optional
        Advanced by one per filter run.
    sensors : dict or None, optional
        {"heading": ..., "barometer": ..., "magnetometer": ...}: sensor_files' data to check
        (diagnose_sensors.py), each optional.

    Returns
    -------
    Report
    """
    started = time.perf_counter()
    config = parse_config(document, source)
    offsets = list(diagnose_offset.OFFSET_SWEEP if offsets is None else offsets)
    C_imu_b = diagnose.mounting_dcm(document)
    from .pipeline import PLAUSIBILITY_SAMPLES
    findings = plausibility.check_inputs(config, imu.part(0, PLAUSIBILITY_SAMPLES), gnss,
                                         C_imu_b)
    report = Report(str(imu.path), str(gnss.path), config_path)
    report.checks.append(diagnose.imu_check(config, document, imu, gnss, findings))
    report.checks.append(diagnose.gnss_check(config, document, gnss, findings))
    report.checks += diagnose_sensors.sensor_checks(config, imu, C_imu_b, gnss,
                                                    **(sensors or {}))
    decisive = [f for f in findings if f.decisive]
    if decisive:
        report.skipped = "a decisive mistake above (the runs would only measure it)"
    elif any(f.check == "imu" for f in report.checks[0].findings):
        report.skipped = "the IMU axes above (the runs would only measure them)"
    elif any(f.check == "heading" for f in report.checks[0].findings):
        report.skipped = ("the [initial] attitude yaw above (the runs, with the figures as "
                          "given, would only measure it)")
    if report.skipped is None:
        fit = tune.Fit(document, imu, gnss, ["time_offset"], source, progress, by_kind=True)
        if progress is not None:
            progress.total = len(offsets) + 1 + diagnose_offset.PARABOLA_RUNS
            progress.stage("time offset sweep")
        sweep = diagnose_offset.sweep_offsets(fit, fit.values["time_offset"], offsets)
        offset = diagnose_offset.time_offset_check(sweep, len(fit.reference))
        report.checks.append(offset)
        report.checks.append(diagnose.noise_check(fit, document, sweep,
                                                  tune.sigma_from_file(config, gnss),
                                                  offset.findings))
        report.runs = fit.runs
    report.seconds = time.perf_counter() - started
    return report


def format_report(report: Report) -> str:
    """The text `diagnose` prints: a header, one block per check (its figures indented, its
    findings as `finding:` lines with the config line under each), and a last line that counts
    the findings or says there is none."""
    rows = [f"ins-gnss diagnose {Path(report.imu_path).name} {Path(report.gnss_path).name} "
            f"(config: {report.config_path or 'the defaults'})"]
    for check in report.checks:
        rows.append(f"{check.name}:")
        rows += [f"  {line}" for line in check.lines]
        for f in check.findings:
            rows.append(f"  finding: {f.text}")
            if f.config_line:
                rows.append(f"    config: {f.config_line}")
    if report.skipped:
        rows.append(f"time offset and noise figures: not run: {report.skipped}")
    found = report.findings
    tail = (f" ({report.runs} filter runs, {report.seconds:.1f} s)" if report.runs else
            f" ({report.seconds:.1f} s)")
    if not found:
        rows.append("no finding: the log agrees with the config" + tail)
    else:
        rows.append(f"{len(found)} finding{'s' if len(found) > 1 else ''}" + tail)
        lines = [f.config_line for f in found if f.config_line]
        if lines:
            rows.append("config lines to write: " + "; ".join(lines))
    return "\n".join(rows) + "\n"


def _clean(value):
    """JSON-ready: numpy scalars to Python, NaN and infinities to null."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def report_json(report: Report) -> dict:
    """The figures machine-readably (docs/formats.md lists the keys): version, inputs, one
    object per check by its key (imu, gnss, time_offset, noise), the findings and the runs."""
    keys = {"IMU": "imu", "GNSS": "gnss", "IMU-GNSS time offset": "time_offset",
            "noise figures": "noise", "magnetometer": "magnetometer",
            "barometer": "barometer", "dual-antenna heading": "heading"}
    out = {"version": JSON_VERSION, "imu_file": report.imu_path, "gnss_file": report.gnss_path,
           "config_file": report.config_path}
    for check in report.checks:
        out[keys[check.name]] = check.figures
    for key in ("time_offset", "noise"):
        out.setdefault(key, None)
    out["skipped"] = report.skipped
    out["findings"] = [{"check": f.check, "text": f.text, "config_line": f.config_line}
                       for f in report.findings]
    out["runs"] = report.runs
    out["seconds"] = report.seconds
    return _clean(out)


def diagnose_files(imu_csv, gnss_csv, config_toml=None, offsets=None, json_out=None,
                   progress=None, out=None, heading=None, barometer=None,
                   magnetometer=None) -> Report:
    """`ins-gnss diagnose`: check --json (before anything is read), read the config and the
    files, run the checks, print the report on `out` (default sys.stdout) and write the JSON
    file atomically. `offsets`: --offsets text or a sequence of s; heading, barometer,
    magnetometer: the sensor files' paths or None. InputError on bad input."""
    if json_out is not None:
        out_files.check_output_file(json_out, "--json")
        out_files.refuse_overwriting_inputs(f"--json {json_out}", {"JSON file": json_out},
                                            {"IMU": imu_csv, "GNSS": gnss_csv,
                                             "config": config_toml})
    if isinstance(offsets, str):
        offsets = diagnose_offset.parse_offsets(offsets)
    load_config(config_toml)                       # bad file or key: InputError, by name
    text = "" if config_toml is None else Path(config_toml).read_bytes().decode("utf-8")
    document = tomllib.loads(text)
    imu = datafiles.read_imu(imu_csv)
    gnss = datafiles.read_gnss(gnss_csv)
    sensors = {}
    for kind, path in (("heading", heading), ("barometer", barometer),
                       ("magnetometer", magnetometer)):
        if path is not None:
            sensors[kind] = getattr(sensor_files, f"read_{kind}")(path)
    report = diagnose_log(document, imu, gnss, offsets, str(config_toml or "defaults"),
                          None if config_toml is None else str(config_toml), progress, sensors)
    if progress is not None:
        progress.close()
    (sys.stdout if out is None else out).write(format_report(report))
    if json_out is not None:
        with datafiles.atomic_output(json_out) as fh:
            json.dump(report_json(report), fh, indent=1)
            fh.write("\n")
    return report
