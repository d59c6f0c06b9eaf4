#!/usr/bin/env python3
"""Speed and memory benchmark of `ins-gnss run` on seeded simulated logs (200 Hz IMU, 1 Hz GNSS).

The logs are generated once with the package's simulator and cached outside the repository
(--cache-dir, default $XDG_CACHE_HOME/ins_gnss_bench or ~/.cache/ins_gnss_bench):

* 1 h  : the car profile (the simulator's 148 s drive cycle: accelerations, turns, a hill, a
         stop), MEMS IMU, seed 1, increments form, GNSS with sigmas and velocity;
* 10 h : ten consecutive 1 h car segments (seeds 1..10). Each segment ends at rest and the next
         starts at rest from the previous segment's end position and heading, so position,
         velocity and attitude are continuous; the IMU error realization (turn-on biases, noise)
         is redrawn each hour, so the biases jump at each hour boundary. The simulator needs
         ~0.9 GB for one such hour, so a 10 h log is made segment by segment and concatenated
         (generation: ~3 min, 1.1 GB of IMU CSV).
* 10 min (--quick): the plain 600 s car profile.

Each measurement runs in a fresh subprocess (best of --repeat wall times). Peak resident memory
is the child's own VmHWM, read by the child as it ends: the run alone, not the generation of the
log nor this script (a fork's ru_maxrss would include the parent's peak).

* end to end, CSV     : `ins-gnss run IMU.csv GNSS.csv -c CONFIG -o OUT.csv -q` (ins_gnss.cli.main
                        in the child);
* end to end, Parquet : the same log as Parquet (converted once, cached): `.parquet` in and out;
* split               : read (datafiles.read_imu + datafiles.read_gnss), navigate + convert (the solution
                        arrays made and handed to a sink), write (the time inside the writer);
* engine              : pipeline.navigate(config, imu, gnss, sink=None) on arrays in memory (no
                        solution recorded), and with a sink that discards the solution blocks;
* startup             : `python -X importtime` of what `ins-gnss run` imports, and its filterpy
                        part.

--baseline ROOT measures another copy of the package (e.g. the previous version, its kernels
built in place) in the same run, case by case after this one, so the ratios between the two
are measured under the same load. Rates are IMU epochs (rows of the IMU file) per second of
wall time. No assertions: this prints a table (or --json) for a human or a CI log to read. The
measurements are the CASES below (add one there: a name, a child mode, the keys it reports).

    python scripts/benchmarks/speed.py              # 1 h and 10 h logs
    python scripts/benchmarks/speed.py --quick      # 10 min log only
    python scripts/benchmarks/speed.py --hours 1 --repeat 5 --json
    python scripts/benchmarks/speed.py --hours 1 --baseline /tmp/previous-version
    python scripts/benchmarks/speed.py --fixes      # what a fix costs at 1-20 Hz, aircraft, streaming
                                             # (scripts/benchmarks/fixes.py)
    python scripts/benchmarks/speed.py --smooth     # run --smooth against the forward run, 1 h and
                                             # 10 h (scripts/benchmarks/smoother.py)
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:                     # run from a checkout without installing
    sys.path.insert(0, str(REPO))

IMU_RATE = 200.0        # Hz
GNSS_RATE = 1.0         # Hz
TRUTH_RATE = 10.0       # Hz (truth.csv is not used by the timings; it is kept for evaluation)
SEGMENT = 3600.0        # s, one simulator call of a long log
CACHE_VERSION = 1       # bump when the generated logs change


def cache_dir(arg=None) -> Path:
    if arg:
        return Path(arg)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ins_gnss_bench"


# ------------------------------------------------------------------------------ generation
def _segment_profile(duration, heading0):
    """The car drive cycle, its first start delayed so that the segment ends at rest (the cycle
    stops at 140 s and waits until 148 s: the end falls at 144 s into a cycle)."""
    from ins_gnss import scenarios as sc
    start = sc.CAR_START + math.fmod(duration - sc.CAR_START - 144.0, sc.CAR_PERIOD)
    events = tuple(sc._repeat(sc.CAR_CYCLE, start, sc.CAR_PERIOD, duration))
    return sc.Profile("car", {"heading": heading0}, events, roll0=0.2 * sc.DEG, k_roll=-0.05)


def _append_rows(src: Path, dst, skip_first_row: bool):
    """Append the data rows of CSV `src` (header dropped; also the first row if asked) to the
    open binary file `dst`, streaming."""
    with open(src, "rb") as fh:
        fh.readline()
        if skip_first_row:
            fh.readline()
        shutil.copyfileobj(fh, dst, 16 << 20)


def generate(hours: float, root: Path, log=sys.stderr) -> Path:
    """The cached log folder (imu.csv, gnss.csv, truth.csv, config.toml, meta.json) of `hours`."""
    from ins_gnss import simulate as sim
    duration = hours * 3600.0
    name = f"car_{duration:g}s_{IMU_RATE:g}hz_v{CACHE_VERSION}"
    folder = root / name
    if (folder / "meta.json").exists():
        return folder
    folder.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    n_seg = max(1, int(math.ceil(duration / SEGMENT - 1e-9)))
    outputs = {k: open(folder / f"{k}.csv.part", "wb") for k in ("imu", "gnss", "truth")}
    origin, heading, t0 = sim.DEFAULT_ORIGIN, None, sim.DEFAULT_T0
    try:
        for i in range(n_seg):
            seg = min(SEGMENT, duration - i * SEGMENT) if n_seg > 1 else duration
            profile = "car" if n_seg == 1 else _segment_profile(seg, heading if heading is not None
                                                               else 35.0 * sim.DEG)
            print(f"benchmark: simulating segment {i + 1}/{n_seg} ({seg:g} s at {IMU_RATE:g} Hz)",
                  file=log, flush=True)
            result = sim.simulate(profile=profile, duration=seg, imu_rate=IMU_RATE,
                                  gnss_rate=GNSS_RATE, imu_errors="mems", seed=1 + i,
                                  origin=origin, t0=t0, truth_rate=TRUTH_RATE)
            with tempfile.TemporaryDirectory(dir=folder) as tmp:
                paths = sim.write_scenario(result, tmp)
                if i == 0:
                    for k, fh in outputs.items():
                        with open(paths[k], "rb") as src:
                            fh.write(src.readline())
                    shutil.copy(paths["config"], folder / "config.toml")
                for k, fh in outputs.items():          # the first IMU/truth row of a later
                    _append_rows(paths[k], fh, i > 0 and k != "gnss")   # segment repeats
            truth = result.truth
            origin = (float(truth.lat_deg[-1]), float(truth.lon_deg[-1]), float(truth.height[-1]))
            heading = float(truth.states.yaw[-1])
            t0 = float(result.imu.time[-1])
            del result, truth
    finally:
        for fh in outputs.values():
            fh.close()
    for k in outputs:
        os.replace(folder / f"{k}.csv.part", folder / f"{k}.csv")
    rows = sum(1 for _ in open(folder / "imu.csv", "rb")) - 1
    meta = {"hours": hours, "imu_rate": IMU_RATE, "gnss_rate": GNSS_RATE, "imu_rows": rows,
            "segments": n_seg, "profile": "car", "imu": "mems", "seeds": list(range(1, n_seg + 1)),
            "imu_bytes": (folder / "imu.csv").stat().st_size,
            "generation_s": round(time.perf_counter() - t_start, 1)}
    (folder / "meta.json").write_text(json.dumps(meta, indent=1))
    return folder


# ------------------------------------------------------------------------------ measurements
CHILD = r"""
import json, sys, time
from pathlib import Path
mode, folder, out, fmt = sys.argv[1], Path(sys.argv[2]), sys.argv[3], sys.argv[4]
clock = time.perf_counter
res = {}
def hwm():
    with open("/proc/self/status") as fh:
        return next(int(l.split()[1]) for l in fh if l.startswith("VmHWM")) / 1024
if mode == "e2e":                                 # the command line, in this process
    from ins_gnss import cli
    args = ["run", str(folder / f"imu.{fmt}"), str(folder / f"gnss.{fmt}"), "-c",
            str(folder / "config.toml"), "-o", out, "-q"] + sys.argv[5:]
    t = clock(); code = cli.main(args); res["e2e"] = clock() - t
    if code:
        sys.exit(code)
    res["vm_hwm_mb"] = hwm()
    print(json.dumps(res)); sys.exit(0)
from ins_gnss import datafiles, pipeline
from ins_gnss.config import load_config
t = clock()
config = load_config(folder / "config.toml")
imu = datafiles.read_imu(folder / "imu.csv")
gnss = datafiles.read_gnss(folder / "gnss.csv")
res["read"] = clock() - t
if mode == "engine":
    t = clock(); pipeline.navigate(config, imu, gnss, sink=None); res["engine"] = clock() - t
elif mode == "engine_sink":
    t = clock(); pipeline.navigate(config, imu, gnss, sink=lambda block: None)
    res["engine_sink"] = clock() - t
elif mode == "split":
    spent = [0.0]
    import inspect
    binary = "close" in dict(inspect.getmembers(pipeline.SolutionWriter))   # the pyarrow writer
    with datafiles.atomic_output(out, binary=binary) as fh:
        writer = pipeline.SolutionWriter(fh)
        def sink(block):
            t0 = clock(); writer(block); spent[0] += clock() - t0
        t = clock(); pipeline.navigate(config, imu, gnss, sink=sink)
        total = clock() - t
        t0 = clock()
        if binary:
            writer.close()
        spent[0] += clock() - t0
    res["navigate_convert"] = total - (spent[0] - (clock() - t0))
    res["write"] = spent[0]
    Path(out).unlink()
res["vm_hwm_mb"] = hwm()
print(json.dumps(res))
"""

STARTUP = ("import ins_gnss.cli, ins_gnss.pipeline")

# (name, child mode, input format, keys the child reports); extend here
CASES = [
    ("e2e_csv", "e2e", "csv", ("e2e",)),
    ("e2e_parquet", "e2e", "parquet", ("e2e",)),
    ("split", "split", "csv", ("read", "navigate_convert", "write")),
    ("engine", "engine", "csv", ("engine",)),
    ("engine_sink", "engine_sink", "csv", ("engine_sink",)),
]


def parquet_copy(folder: Path, env) -> bool:
    """imu.parquet and gnss.parquet beside the CSV files (made once with the measured package);
    False when that package cannot write Parquet."""
    probe = "import ins_gnss.datafiles as m, sys; sys.exit(0 if hasattr(m, 'open_imu') else 1)"
    supported = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True,
                               cwd=tempfile.gettempdir()).returncode == 0
    if not supported:
        return False
    if (folder / "imu.parquet").exists() and (folder / "gnss.parquet").exists():
        return True
    code = ("import sys\nfrom pathlib import Path\nfrom ins_gnss import io\nf = Path(sys.argv[1])\n"
            "for k in ('gnss', 'imu'):\n    t = datafiles.read_table(f / f'{k}.csv')\n"
            "    datafiles.write_table(f / f'{k}.parquet', t, {n: '%.17g' for n in t})\n")
    p = subprocess.run([sys.executable, "-c", code, str(folder)], env=env, capture_output=True,
                       text=True, cwd=tempfile.gettempdir())
    return p.returncode == 0


def _child(mode, folder, out, fmt, env, cwd, extra=()):
    p = subprocess.run([sys.executable, "-c", CHILD, mode, str(folder), str(out), fmt, *extra],
                       capture_output=True, text=True, env=env, cwd=cwd)
    if p.returncode != 0:
        raise RuntimeError(f"benchmark child {mode}/{fmt} failed: {p.stderr.strip()[-800:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def startup(env) -> dict:
    """Import time (s) of `ins-gnss run`'s modules, and of filterpy within it (best of 3)."""
    best = {}
    for _ in range(3):
        p = subprocess.run([sys.executable, "-X", "importtime", "-c", STARTUP], env=env,
                           capture_output=True, text=True, cwd=tempfile.gettempdir())
        total = filterpy = 0
        for line in p.stderr.splitlines():
            parts = line.split("|")
            if len(parts) != 3 or not parts[1].strip().isdigit():
                continue
            name, cumulative = parts[2].rstrip(), int(parts[1])
            if len(name) - len(name.lstrip()) == 1:
                total += cumulative                   # a top-level import (one space)
            if name.strip() == "filterpy":
                filterpy = max(filterpy, cumulative)
        for key, value in (("import_s", total / 1e6), ("import_filterpy_s", filterpy / 1e6)):
            best[key] = min(best.get(key, math.inf), value)
    return best


def measure(folder: Path, repeat: int, envs: dict, extra_run_args=(), log=sys.stderr,
            cases=None) -> dict:
    """{version: figures} for each package version of `envs` ({label: environment}), the
    versions measured one after the other within each pass and case."""
    meta = json.loads((folder / "meta.json").read_text())
    rows = meta["imu_rows"]
    results = {label: {"log": folder.name, "hours": meta["hours"], "imu_rows": rows,
                       "imu_csv_mb": round(meta["imu_bytes"] / 2 ** 20, 1)} for label in envs}
    parquet = {label: parquet_copy(folder, env) for label, env in envs.items()}
    if (folder / "imu.parquet").exists():
        for r in results.values():
            r["imu_parquet_mb"] = round((folder / "imu.parquet").stat().st_size / 2 ** 20, 1)
    best = {label: {} for label in envs}
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        for r in range(repeat):
            for name, mode, fmt, keys in CASES:
                if cases and name not in cases:
                    continue
                for label, env in envs.items():
                    if fmt == "parquet" and not parquet[label]:
                        continue
                    print(f"benchmark: {folder.name}: pass {r + 1}/{repeat}: {name} ({label})",
                          file=log, flush=True)
                    out = Path(tmp) / f"solution.{fmt}"
                    child = _child(mode, folder, out, fmt, env, tmp,
                                   extra_run_args if mode == "e2e" else ())
                    b = best[label]
                    if mode == "e2e":
                        size = out.stat().st_size
                        out.unlink()
                        for side in Path(tmp).glob("solution.gnss.*"):
                            side.unlink()
                        b[f"{name}_out_mb"] = round(size / 2 ** 20, 1)
                        b[f"{name}_s"] = min(b.get(f"{name}_s", math.inf), child["e2e"])
                    else:
                        for key in keys + ("read",):
                            if key in child:
                                b[f"{key}_s"] = min(b.get(f"{key}_s", math.inf), child[key])
                    b[f"{name}_rss_mb"] = min(b.get(f"{name}_rss_mb", math.inf), child["vm_hwm_mb"])
        for label, env in envs.items():
            best[label].update(startup(env))
    for label, b in best.items():
        res = results[label]
        res.update({k: round(v, 3) for k, v in b.items()})
        for key in ("e2e_csv", "e2e_parquet", "engine", "engine_sink"):
            if f"{key}_s" in b:
                res[f"{key}_epochs_per_s"] = round(rows / b[f"{key}_s"])
    return results


def kernel_status(env) -> dict:
    """{extension: in use} of the ins_gnss the measurements import (ins_gnss.compiled.status;
    {} for a version older than the kernels)."""
    code = ("import json\ntry:\n    from ins_gnss import compiled\n    s = compiled.status()\n"
            "except ImportError:\n    s = {}\nprint(json.dumps(s))")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         cwd=tempfile.gettempdir())
    try:
        return json.loads(out.stdout)
    except ValueError:
        return {}


def machine(env) -> dict:
    """What the figures were measured on."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next(l.split(":", 1)[1].strip() for l in fh if l.startswith("model name"))
    except (OSError, StopIteration):
        pass
    code = ("import json, numpy, sys\ntry:\n    import pyarrow; pa = pyarrow.__version__\n"
            "except ImportError:\n    pa = None\nprint(json.dumps({'numpy': numpy.__version__, "
            "'pyarrow': pa}))")
    versions = json.loads(subprocess.run([sys.executable, "-c", code], env=env,
                                         capture_output=True, text=True).stdout)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            **versions, "load_average_1min": load}


def _fmt(value, pattern):
    return "n/a" if value is None else pattern.format(value)


ROWS = [  # (label, cell(result) -> str); extend with new CASES
    ("log", lambda r: f"{r['hours'] * 60:.0f} min" if r["hours"] < 1 else f"{r['hours']:g} h"),
    ("IMU rows, CSV / Parquet MB", lambda r: f"{r['imu_rows']:,}, {r['imu_csv_mb']} / "
                                             f"{r.get('imu_parquet_mb', 'n/a')}"),
    ("end to end, CSV in and out", lambda r: f"{r['e2e_csv_s']:.2f} s  "
                                             f"{r['e2e_csv_epochs_per_s']:>9,}/s"),
    ("end to end, Parquet in and out", lambda r: _fmt(r.get("e2e_parquet_s"), "{:.2f} s") + (
        f"  {r['e2e_parquet_epochs_per_s']:>9,}/s" if "e2e_parquet_s" in r else "")),
    ("  read (imu + gnss CSV)", lambda r: f"{r['read_s']:.2f} s"),
    ("  navigate + convert", lambda r: f"{r['navigate_convert_s']:.2f} s"),
    ("  write solution CSV", lambda r: f"{r['write_s']:.2f} s  ({r['e2e_csv_out_mb']} MB)"),
    ("engine alone, sink=None", lambda r: f"{r['engine_s']:.2f} s  "
                                          f"{r['engine_epochs_per_s']:>9,}/s"),
    ("engine + discarding sink", lambda r: f"{r['engine_sink_s']:.2f} s  "
                                           f"{r['engine_sink_epochs_per_s']:>9,}/s"),
    ("peak RSS end to end, CSV", lambda r: f"{r['e2e_csv_rss_mb']:.0f} MB"),
    ("peak RSS end to end, Parquet", lambda r: _fmt(r.get("e2e_parquet_rss_mb"), "{:.0f} MB")),
    ("peak RSS engine alone", lambda r: f"{r['engine_rss_mb']:.0f} MB"),
    ("import time (of which filterpy)", lambda r: f"{r['import_s']:.2f} s "
                                                  f"({r['import_filterpy_s']:.2f} s)"),
]


def table(columns) -> str:
    """columns: [(heading, result)]."""
    width = max(len(name) for name, _ in ROWS)
    lines = [f"{'':<{width}}  " + "  |  ".join(f"{h:<32}" for h, _ in columns)]
    for name, cell in ROWS:
        cells = []
        for _, r in columns:
            try:
                cells.append(cell(r))
            except KeyError:
                cells.append("n/a")
        lines.append(f"{name:<{width}}  " + "  |  ".join(f"{c:<32}" for c in cells))
    return "\n".join(lines)


def ratios(results, labels) -> list[str]:
    """this / baseline for the wall times and memory of each log."""
    lines = []
    keys = ("e2e_csv_s", "e2e_parquet_s", "read_s", "write_s", "engine_s", "e2e_csv_rss_mb",
            "import_s")
    for per_log in results:
        a, b = per_log[labels[0]], per_log[labels[1]]
        parts = [f"{k[:-2] if k.endswith('_s') else k} {a[k] / b[k]:.2f}" for k in keys
                 if k in a and k in b and b[k]]
        lines.append(f"{a['log']}: {labels[0]} / {labels[1]}: " + ", ".join(parts))
    return lines


def _env_for(root, installed=False):
    env = dict(os.environ)
    if not installed:
        env["PYTHONPATH"] = str(root) + (os.pathsep + env["PYTHONPATH"]
                                         if env.get("PYTHONPATH") else "")
    return env


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="a 10 min log only")
    parser.add_argument("--hours", type=float, action="append",
                        help="log length(s) in hours (repeatable; default 1 and 10)")
    parser.add_argument("--repeat", type=int, default=3,
                        help="passes per log, best taken (default 3; logs >= 5 h: 1)")
    parser.add_argument("--cache-dir", help="where the generated logs live")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument("--output-rate", help="pass --output-rate HZ to ins-gnss run (the end-to-end "
                                              "measurement only)")
    parser.add_argument("--generate-only", action="store_true")
    parser.add_argument("--package-root", default=str(REPO),
                        help="folder holding the ins_gnss package to measure (default: this "
                             "checkout, with its compiled kernels if built in place by "
                             "`python setup.py build_ext --inplace`), e.g. a copy of an older "
                             "version")
    parser.add_argument("--installed", action="store_true",
                        help="measure the installed ins_gnss (pip install .) instead")
    parser.add_argument("--cases", help="comma-separated subset of the cases to run: "
                                        + ", ".join(c[0] for c in CASES) + " (default: all)")
    parser.add_argument("--baseline", metavar="ROOT",
                        help="also measure the ins_gnss package in ROOT (e.g. the previous "
                             "version), interleaved with this one, and print the ratios")
    parser.add_argument("--fixes", action="store_true",
                        help="the per-fix cases instead: 1, 5, 10, 20 Hz fixes on one 200 Hz log, "
                             "the 5 Hz aircraft, the streaming API (scripts/benchmarks/fixes.py)")
    parser.add_argument("--smooth", action="store_true",
                        help="the smoother instead: run --smooth against the forward run, time, "
                             "peak RSS, forward/backward split (scripts/benchmarks/smoother.py)")
    args = parser.parse_args(argv)
    if args.fixes:
        import fixes as benchmark_fixes
        forwarded = ["--repeat", str(args.repeat), "--package-root", args.package_root]
        forwarded += (["--cache-dir", args.cache_dir] if args.cache_dir else [])
        forwarded += (["--baseline", args.baseline] if args.baseline else [])
        return benchmark_fixes.main(forwarded + (["--json"] if args.json else []))
    if args.smooth:
        import smoother as benchmark_smoother
        forwarded = ["--repeat", str(args.repeat), "--package-root", args.package_root]
        forwarded += (["--cache-dir", args.cache_dir] if args.cache_dir else [])
        forwarded += [a for h in (args.hours or []) for a in ("--hours", str(h))]
        return benchmark_smoother.main(forwarded + (["--json"] if args.json else []))
    hours = [10 / 60] if args.quick else (args.hours or [1.0, 10.0])
    root = cache_dir(args.cache_dir)
    root.mkdir(parents=True, exist_ok=True)
    envs = {"this": _env_for(args.package_root, args.installed)}
    if args.baseline:
        envs["baseline"] = _env_for(args.baseline)
    kernels = {label: kernel_status(env) for label, env in envs.items()}
    extra = ("--output-rate", args.output_rate) if args.output_rate else ()
    folders = [generate(h, root) for h in hours]
    if args.generate_only:
        return 0
    cases = args.cases.split(",") if args.cases else None
    results = [measure(folder, args.repeat if h < 5 else 1, envs, extra, cases=cases)
               for h, folder in zip(hours, folders)]
    info = machine(envs["this"])
    if args.json:
        print(json.dumps({"machine": info, "compiled_kernels": kernels, "results": results},
                         indent=1))
        return 0
    print(f"machine: {info['cpu']}, {info['cores']} cores, Python {info['python']}, numpy "
          f"{info['numpy']}, pyarrow {info['pyarrow']}; load average at the end "
          f"{info['load_average_1min']:.1f}")
    for label, status in kernels.items():
        print(f"compiled kernels ({label}): " + (", ".join(
            f"{k} {'in use' if v else 'absent'}" for k, v in status.items()) or "none"))
    columns = [(f"{label}: {r[label]['hours'] * 60:.0f} min" if r[label]["hours"] < 1 else
                f"{label}: {r[label]['hours']:g} h", r[label]) for r in results for label in envs]
    print(table(columns))
    if args.baseline:
        print("\n".join(ratios(results, list(envs))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
