"""Many navigation runs from one manifest (`ins-gnss batch`): parallel, isolated, reported.

Each case -- logged files or a seeded simulation -- is navigated and then evaluated against its
truth (evaluate.py: errors are solution - truth, m, m/s, deg, deg/h, mg). Every case runs in a
fresh process of its own (multiprocessing, forkserver start method, spawn where there is none:
no state is shared between runs, and a case that crashes, even by killing its process, is
recorded as an error while the others go on). With `--scheduler ADDRESS` the same `run_case`
is submitted to a Dask cluster (`distributed`, an optional extra); the workers must see the
manifest's files and OUTDIR at the same paths (a shared file system).

Manifest (TOML; paths relative to the manifest's folder)
--------------------------------------------------------
::

    [defaults]                  # optional: any case key except name; a case's own value wins,
    max = { horizontal_rms = 5.0 }   # max/min tables are merged key by key
    gap_factor = 3.0

    [[case]]
    name = "psins"              # required, unique; letters, digits, _ . - (the case's folder)
    imu = "psins/imu.csv"       # required unless simulate is given
    gnss = "psins/gnss.csv"     #   "
    truth = "psins/truth.csv"   #   "
    config = "psins/config.toml"     # optional (simulated cases: the simulator's config)

    [[case]]
    name = "sim_car_seed3"
    simulate = { profile = "car", duration = 300, imu = "mems", seed = 3 }

Case keys:

* `simulate` -- keyword arguments of `ins_gnss.simulate.simulate` (profile, duration, imu_rate,
  gnss_rate, seed, outages = [[start s after t0, duration s], ...], ...), with `imu` accepted
  for `imu_errors` and `imu_form` ("increments" or "rates") passed to `write_scenario`. The
  scenario is generated into the case's folder; `imu`/`gnss`/`truth`/`config` given beside it
  override the generated file (e.g. a mistuned config).
* `outages` -- GNSS outages for the evaluation, "START:END,..." or [[start, end], ...] in
  absolute time (s); default: the gaps of the case's GNSS file longer than `gap_factor` (3) x its
  median fix interval.
* `skip` -- seconds after the solution's first epoch left out of every figure (the filter's
  convergence; default 0); `window` -- "START:END" or [start, end], absolute times (s): only
  the epochs inside are scored (`ins-gnss evaluate --skip`, `--window`).
* `max`, `min` -- thresholds on evaluate's figure keys ({horizontal_rms = 1.5}); a violated
  threshold makes the case fail.
* `timeout` -- seconds; a case still running then is stopped and reported as an error (local
  scheduler only).

Unknown keys and unknown figure names are errors (exit status 2) before anything runs; a missing
or bad file of one case is that case's error.

Outputs in OUTDIR
-----------------
* `cases/<name>/` -- the case's work folder: the simulated scenario, `solution.csv`,
  `evaluation.json`, and `traceback.txt` after an unexpected exception.
* `summary.csv` -- one row per case: name, status (passed / failed / error), duration_s and the
  main figures (SUMMARY_FIGURES; empty where not computed), message.
* `summary.json` -- {manifest, scheduler, counts, cases: [{name, status, message, violations,
  duration_s, workdir, figures}]} (figures: evaluate's full dict).
* `junit.xml` -- one <testsuite>, one <testcase> per case; a threshold violation is a
  <failure>, an exception an <error>; the key figures in <system-out>.

Exit status of the command: 0 when every case passed, 1 otherwise, 2 for a bad manifest.
"""
from __future__ import annotations

import contextlib
import csv
import io as _stdio
import json
import math
import multiprocessing
import multiprocessing.connection
import os
import re
import sys
import time
import traceback
import xml.etree.ElementTree as ET
from pathlib import Path

from . import evaluate as ev
from . import datafiles
from .errors import InputError
from .outputs import check_output_folder

if sys.version_info >= (3, 11):
    import tomllib
else:                                            # pragma: no cover - Python 3.10
    import tomli as tomllib

CASE_KEYS = ("name", "imu", "gnss", "truth", "config", "simulate", "outages", "gap_factor",
             "skip", "window", "max", "min", "timeout")
PATH_KEYS = ("imu", "gnss", "truth", "config")
SUMMARY_FIGURES = ("epochs_scored", "horizontal_rms", "horizontal_p95", "horizontal_max",
                   "pos_3d_rms", "pos_3d_max", "vel_3d_rms", "roll_rms", "pitch_rms", "yaw_rms",
                   "att_angle_rms", "outage_count", "outage_horizontal_max",
                   "outage_growth_quadratic", "nees_pos_mean", "nees_vel_mean", "nees_att_mean")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
REPORT_FILES = ("summary.csv", "summary.json", "junit.xml")          # written into OUTDIR


# ----------------------------------------------------------------------------- manifest

def load_manifest(path) -> list[dict]:
    """Read and validate a manifest; return the resolved cases (plain, picklable dicts with
    absolute paths, thresholds merged with the defaults). InputError names the file and case."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            doc = tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(f"{path}: manifest not found") from None
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"{path}: not a valid TOML manifest ({exc})") from None
    unknown = set(doc) - {"defaults", "case"}
    if unknown:
        raise InputError(f"{path}: unknown top-level key {sorted(unknown)[0]!r} "
                         "(expected [defaults] and [[case]])")
    defaults = doc.get("defaults", {})
    if not isinstance(defaults, dict):
        raise InputError(f"{path}: [defaults] must be a table")
    if "name" in defaults:
        raise InputError(f"{path}: [defaults] cannot set 'name'")
    raw_cases = doc.get("case", [])
    if not isinstance(raw_cases, list) or not raw_cases:
        raise InputError(f"{path}: no [[case]] entries")
    base = path.resolve().parent
    cases, seen = [], set()
    for i, raw in enumerate(raw_cases, 1):
        where = f"{path}: case {i}"
        if not isinstance(raw, dict):
            raise InputError(f"{where}: must be a table")
        name = raw.get("name")
        if not isinstance(name, str) or not _NAME.match(name):
            raise InputError(f"{where}: 'name' must be a string of letters, digits, _ . - "
                             f"(got {name!r})")
        where = f"{path}: case {name!r}"
        if name in seen:
            raise InputError(f"{where}: the name is used twice")
        seen.add(name)
        cases.append(_resolve_case(raw, defaults, base, where))
    return cases


def _resolve_case(raw, defaults, base: Path, where) -> dict:
    for source, label in ((defaults, " in [defaults]"), (raw, "")):
        unknown = [k for k in source if k not in CASE_KEYS]
        if unknown:
            raise InputError(f"{where}: unknown key {unknown[0]!r}{label} (known: "
                             f"{', '.join(CASE_KEYS)})")
    case = {k: v for k, v in defaults.items() if k not in ("max", "min")}
    case.update({k: v for k, v in raw.items() if k not in ("max", "min")})
    for key in ("max", "min"):
        merged = {}
        for source in (defaults, raw):
            table = source.get(key, {})
            if not isinstance(table, dict):
                raise InputError(f"{where}: '{key}' must be a table of figure = value")
            merged.update(table)
        case[key] = ev.parse_thresholds(merged, f"{where}: {key}")
    for key in PATH_KEYS:
        if key in case:
            if not isinstance(case[key], str) or not case[key]:
                raise InputError(f"{where}: '{key}' must be a path string")
            case[key] = str((base / case[key]).resolve())
        else:
            case[key] = None
    sim = case.get("simulate")
    if sim is not None:
        if not isinstance(sim, dict):
            raise InputError(f"{where}: 'simulate' must be a table of simulate() arguments")
        _check_simulate_keys(sim, where)
    else:
        missing = [k for k in ("imu", "gnss", "truth") if case[k] is None]
        if missing:
            raise InputError(f"{where}: '{missing[0]}' is required (or give 'simulate')")
    outages = case.get("outages")
    if outages is not None:
        if not isinstance(outages, (str, list)):
            raise InputError(f"{where}: 'outages' must be \"START:END,...\" or "
                             "[[start, end], ...]")
        outages = ev.parse_outages(outages, f"{where}: outages")
    case["outages"] = outages
    skip = case.get("skip", 0.0)
    if isinstance(skip, bool) or not isinstance(skip, (int, float)) or not (
            math.isfinite(skip) and skip >= 0.0):
        raise InputError(f"{where}: 'skip' must be seconds >= 0, got {skip!r}")
    case["skip"] = float(skip)
    window = case.get("window")
    if window is not None:
        if not isinstance(window, (str, list)):
            raise InputError(f"{where}: 'window' must be \"START:END\" or [start, end]")
        window = ev.parse_window(window if isinstance(window, str) else [window],
                                 f"{where}: window")
    case["window"] = window
    for key, default in (("gap_factor", 3.0), ("timeout", None)):
        value = case.get(key, default)
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                  or not math.isfinite(value) or value <= 0):
            raise InputError(f"{where}: '{key}' must be a positive number, got {value!r}")
        case[key] = None if value is None else float(value)
    if case["gap_factor"] <= 1.0:
        raise InputError(f"{where}: 'gap_factor' must be greater than 1")
    return case


def _check_simulate_keys(sim, where):
    import inspect

    try:
        from . import simulate as simulate_module
    except ImportError:                  # pragma: no cover - simulator not installed
        return
    params = inspect.signature(simulate_module.simulate).parameters
    known = {name for name, p in params.items() if p.kind is not p.KEYWORD_ONLY}
    known |= {"imu", "imu_form"}
    unknown = [k for k in sim if k not in known]
    if unknown:
        raise InputError(f"{where}: unknown simulate key {unknown[0]!r} (known: "
                         f"{', '.join(sorted(known))})")


# ----------------------------------------------------------------------------- one case

def _run_navigation(imu, gnss, config, solution_csv) -> None:
    """`ins-gnss run IMU GNSS [-c CONFIG] -o SOLUTION -q`, in this process: pipeline.run_files
    (imported lazily) with no log, its warnings discarded, SIGTERM raising
    interrupts.Terminated so that a timed-out case's temporary outputs are removed.

    Raises InputError "navigation failed: ins-gnss: error: ..." (the CLI's one line) when the
    files are bad or contradict each other (InputError, plausibility.PlausibilityError among
    them); an unexpected exception propagates (run_case records it with its traceback)."""
    from .interrupts import Terminated, sigterm_raises
    from .pipeline import run_files

    try:
        with sigterm_raises():
            run_files(imu, gnss, config, solution_csv, log=None, warn=_stdio.StringIO())
    except InputError as exc:            # PlausibilityError is one
        raise InputError(f"navigation failed: ins-gnss: error: {exc}".replace("\n", " ")) \
            from None
    except KeyboardInterrupt:
        raise InputError("navigation failed: ins-gnss: interrupted") from None
    except Terminated:
        raise InputError("navigation failed: ins-gnss: terminated") from None


def _simulate_case(spec: dict, workdir: Path) -> dict:
    """Generate the scenario into workdir; {imu, gnss, truth, config: path}."""
    from . import simulate as sim

    kwargs = dict(spec)
    imu_form = kwargs.pop("imu_form", "increments")
    if "imu" in kwargs:
        kwargs["imu_errors"] = kwargs.pop("imu")
    if "outages" in kwargs:
        kwargs["outages"] = [tuple(w) for w in kwargs["outages"]]
    result = sim.simulate(**kwargs)
    paths = sim.write_scenario(result, workdir, imu_form=imu_form)
    return {k: str(paths[k]) for k in ("imu", "gnss", "truth", "config")}


def _result(case, status, message="", figures=None, violations=(), started=None, workdir=None):
    return {"name": case["name"], "status": status, "message": message,
            "violations": list(violations), "figures": figures or {},
            "duration_s": round(time.monotonic() - started, 3) if started else 0.0,
            "workdir": str(workdir) if workdir else ""}


def run_case(case: dict, workdir, navigate=None) -> dict:
    """Run one resolved case in workdir and return its result dict; never raises.

    (a) simulate if asked, (b) navigate (navigate(imu, gnss, config, solution_csv); default
    _run_navigation, the real engine), (c) evaluate against the truth and check the thresholds.
    status: 'passed', 'failed' (a threshold violated) or 'error' (anything raised; message is
    one line, the traceback of an unexpected exception goes to workdir/traceback.txt).
    """
    started = time.monotonic()
    workdir = Path(workdir)
    navigate = navigate or _run_navigation
    try:
        workdir.mkdir(parents=True, exist_ok=True)
        for stale in ("solution.csv", "evaluation.json", "traceback.txt"):
            (workdir / stale).unlink(missing_ok=True)
        files = {k: case.get(k) for k in PATH_KEYS}
        if case.get("simulate") is not None:
            generated = _simulate_case(case["simulate"], workdir)
            files = {k: files[k] or generated[k] for k in PATH_KEYS}
        solution = workdir / "solution.csv"
        navigate(files["imu"], files["gnss"], files["config"], solution)
        figures = ev.evaluate_files(solution, files["truth"], outages=case.get("outages"),
                                    gnss_csv=files["gnss"] if case.get("outages") is None
                                    else None, gap_factor=case.get("gap_factor") or 3.0,
                                    skip=case.get("skip", 0.0), window=case.get("window"))
        violations = ev.check_thresholds(figures, case.get("max"), case.get("min"))
        with datafiles.atomic_output(workdir / "evaluation.json") as fh:
            fh.write(ev.to_json(figures))
    except InputError as exc:
        return _result(case, "error", str(exc).replace("\n", " "), started=started,
                       workdir=workdir)
    except Exception as exc:             # one case never stops the others
        with contextlib.suppress(OSError):
            (workdir / "traceback.txt").write_text(traceback.format_exc())
        return _result(case, "error", f"{type(exc).__name__}: {exc}".replace("\n", " "),
                       started=started, workdir=workdir)
    status = "failed" if violations else "passed"
    return _result(case, status, "; ".join(violations), figures, violations, started, workdir)


# ----------------------------------------------------------------------------- schedulers

def _child(conn, case, workdir, navigate):
    try:
        result = run_case(case, workdir, navigate)
    except BaseException as exc:         # pragma: no cover - KeyboardInterrupt and the like
        result = _result(case, "error", f"{type(exc).__name__}: {exc}", workdir=workdir)
    conn.send(result)
    conn.close()


class _Progress:
    """A one-line stderr progress bar, drawn only on a terminal."""

    def __init__(self, total, enabled, stream=None):
        self.stream = stream or sys.stderr
        self.total, self.done, self.enabled = total, 0, enabled
        self.counts = {"passed": 0, "failed": 0, "error": 0}
        self.started = time.monotonic()
        self._draw()

    def update(self, result):
        self.done += 1
        self.counts[result["status"]] += 1
        self._draw()

    def _draw(self):
        if not self.enabled:
            return
        width = 30
        filled = int(width * self.done / max(self.total, 1))
        c = self.counts
        self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total}"
                          f"  passed {c['passed']}  failed {c['failed']}  errors {c['error']}"
                          f"  {time.monotonic() - self.started:6.1f} s")
        self.stream.flush()

    def close(self):
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def _process_context(navigate):
    """forkserver where available, else spawn: either way each case gets a new process that
    shares no state with the parent or with other cases. The fork server imports the package
    (and the module of a given navigate function) once, so a case starts in milliseconds
    instead of re-importing numpy each time."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")       # pragma: no cover - Windows
    ctx = multiprocessing.get_context("forkserver")
    preload = ["ins_gnss.batch"]
    module = getattr(navigate, "__module__", None)
    if module and module != "__main__":
        preload.append(module)
    ctx.set_forkserver_preload(preload)        # effective when the server starts (first use)
    return ctx


def _run_local(cases, workdirs, jobs, navigate, progress):
    """Each case in a fresh process, at most `jobs` at a time."""
    ctx = _process_context(navigate)
    results = [None] * len(cases)
    pending = list(range(len(cases)))
    running = {}                                     # index -> (process, reader, deadline)
    try:
        while pending or running:
            while pending and len(running) < jobs:
                i = pending.pop(0)
                reader, writer = ctx.Pipe(duplex=False)
                proc = ctx.Process(target=_child, args=(writer, cases[i], workdirs[i], navigate),
                                   name=f"ins-gnss-case-{cases[i]['name']}", daemon=True)
                proc.start()
                writer.close()
                timeout = cases[i].get("timeout")
                running[i] = (proc, reader, time.monotonic() + timeout if timeout else None,
                              time.monotonic())
            ready = multiprocessing.connection.wait([r for _, r, _, _ in running.values()],
                                                    timeout=0.5)
            for i, (proc, reader, deadline, started) in list(running.items()):
                result = None
                if reader in ready:
                    try:
                        result = reader.recv()
                    except EOFError:
                        proc.join()
                        result = _result(cases[i], "error", f"the case's process died (exit "
                                         f"code {proc.exitcode})", started=started,
                                         workdir=workdirs[i])
                elif deadline is not None and time.monotonic() > deadline:
                    proc.terminate()
                    result = _result(cases[i], "error", f"timed out after "
                                     f"{cases[i]['timeout']:g} s", started=started,
                                     workdir=workdirs[i])
                if result is not None:
                    proc.join()
                    reader.close()
                    del running[i]
                    results[i] = result
                    progress.update(result)
    finally:
        for proc, reader, _, _ in running.values():    # interrupted: leave no orphans
            proc.terminate()
            proc.join()
            reader.close()
    return results


def _run_dask(cases, workdirs, address, navigate, progress, connect_timeout=30.0):
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise InputError("--scheduler needs distributed (an optional extra): "
                         'pip install "ins_gnss[dask]"') from None
    results = [None] * len(cases)
    try:
        client = Client(address, timeout=connect_timeout)
    except (OSError, TimeoutError) as exc:
        raise InputError(f"--scheduler {address}: cannot connect ({exc})") from None
    with client:
        futures = {client.submit(run_case, case, str(wd), navigate, pure=False,
                                 key=f"ins-gnss-{case['name']}-{os.getpid()}-{time.time_ns()}"):
                   i for i, (case, wd) in enumerate(zip(cases, workdirs))}
        for future in as_completed(futures):
            i = futures[future]
            try:
                result = future.result()
            except Exception as exc:     # a lost worker, a serialisation problem
                result = _result(cases[i], "error", f"dask: {type(exc).__name__}: {exc}",
                                 workdir=workdirs[i])
            results[i] = result
            progress.update(result)
    return results


# ----------------------------------------------------------------------------- reports

def _cell(value):
    if value is None:
        return ""
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def write_summary_csv(path, results):
    header = ["name", "status", "duration_s", *SUMMARY_FIGURES, "message"]
    with datafiles.atomic_output(path) as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(header)
        for r in results:
            writer.writerow([r["name"], r["status"], _cell(r["duration_s"]),
                             *(_cell(r["figures"].get(k)) for k in SUMMARY_FIGURES),
                             r["message"]])


def junit_xml(results, suite_name) -> str:
    """A JUnit XML report: one testcase per case (failure = threshold, error = exception)."""
    failures = sum(r["status"] == "failed" for r in results)
    errors = sum(r["status"] == "error" for r in results)
    total_time = sum(r["duration_s"] for r in results)
    attrs = dict(name=suite_name, tests=str(len(results)), failures=str(failures),
                 errors=str(errors), skipped="0", time=f"{total_time:.3f}")
    root = ET.Element("testsuites", attrs)
    suite = ET.SubElement(root, "testsuite", dict(attrs, timestamp=time.strftime(
        "%Y-%m-%dT%H:%M:%S")))
    for r in results:
        tc = ET.SubElement(suite, "testcase", classname=f"ins_gnss.batch.{suite_name}",
                           name=r["name"], time=f"{r['duration_s']:.3f}")
        if r["status"] == "failed":
            el = ET.SubElement(tc, "failure", message=r["message"], type="threshold")
            el.text = "\n".join(r["violations"])
        elif r["status"] == "error":
            el = ET.SubElement(tc, "error", message=r["message"], type="error")
            el.text = r["message"]
        shown = [f"{k} = {r['figures'][k]:.6g} {ev.unit_of(k)}".rstrip()
                 for k in SUMMARY_FIGURES if k in r["figures"]]
        if shown:
            ET.SubElement(tc, "system-out").text = "\n".join(shown)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") \
        + "\n"


def format_results(results) -> str:
    keys = ("horizontal_rms", "pos_3d_max", "yaw_rms", "outage_horizontal_max")
    width = max([len(r["name"]) for r in results] + [4])
    lines = [f"{'case':<{width}}  {'status':<7}" + "".join(f"{k:>{len(k) + 2}}" for k in keys)
             + "  message"]
    for r in results:
        cells = "".join(f"{_cell(r['figures'].get(k)) or '-':>{len(k) + 2}}" for k in keys)
        lines.append(f"{r['name']:<{width}}  {r['status']:<7}{cells}  {r['message']}")
    counts = {s: sum(r["status"] == s for r in results) for s in ("passed", "failed", "error")}
    lines.append(f"{len(results)} cases: {counts['passed']} passed, {counts['failed']} failed, "
                 f"{counts['error']} errors")
    return "\n".join(lines) + "\n"


def run_batch(manifest, outdir, jobs=None, scheduler=None, quiet=False, navigate=None,
              progress_stream=None) -> dict:
    """Run every case of the manifest, write summary.csv, summary.json and junit.xml into
    outdir, and return the summary dict ({manifest, scheduler, counts, cases: [results]}).

    navigate: the navigation function given to run_case (a picklable top-level function; None =
    the real engine). jobs: parallel processes (default: the CPU count). scheduler: a Dask
    scheduler address instead of local processes.
    """
    check_output_folder(outdir, "-o", REPORT_FILES, ("cases",))    # before anything is read
    cases = load_manifest(manifest)
    outdir = Path(outdir).resolve()
    try:
        (outdir / "cases").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{outdir}: cannot create the output folder ({exc})") from None
    workdirs = [outdir / "cases" / c["name"] for c in cases]
    stream = progress_stream or sys.stderr
    progress = _Progress(len(cases), enabled=not quiet and stream.isatty(), stream=stream)
    try:
        if scheduler:
            results = _run_dask(cases, workdirs, scheduler, navigate, progress)
        else:
            if jobs is not None and jobs < 1:
                raise InputError(f"--jobs {jobs}: must be at least 1")
            jobs = jobs or os.cpu_count() or 1
            results = _run_local(cases, workdirs, min(jobs, len(cases)), navigate, progress)
    finally:
        progress.close()
    counts = {s: sum(r["status"] == s for r in results) for s in ("passed", "failed", "error")}
    summary = {"manifest": str(Path(manifest).resolve()), "scheduler": scheduler or "local",
               "counts": counts, "cases": results}
    write_summary_csv(outdir / "summary.csv", results)
    with datafiles.atomic_output(outdir / "summary.json") as fh:
        fh.write(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    with datafiles.atomic_output(outdir / "junit.xml") as fh:
        fh.write(junit_xml(results, Path(manifest).stem))
    return summary


# ----------------------------------------------------------------------------- help (cli/batch.py)

def manifest_help() -> str:
    """The manifest and output sections of this module's docstring (one source for both)."""
    doc = __doc__ or ""
    start = doc.find("Manifest (TOML")
    return doc[start:].replace("::\n", "\n").strip() + "\n" if start >= 0 else ""
