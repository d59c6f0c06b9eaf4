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

Each measurement runs in a fresh subprocess (best of --repeat wall times; peak resident memory:
the end-to-end child's ru_maxrss from wait4, the others' VmHWM):

* end to end : `python -m ins_gnss.cli run IMU GNSS -c CONFIG -o OUT -q` (CSV in and out);
* split      : read (io.read_imu + io.read_gnss), navigate + convert (the solution arrays made
               and handed to a sink), write (the time spent inside the solution writer);
* engine     : pipeline.navigate(config, imu, gnss, sink=None) on arrays in memory (no
               solution recorded), and with a sink that discards the solution blocks.

Rates are IMU epochs (rows of the IMU file) per second of wall time. No assertions: this prints
a table (or --json) for a human or a CI log to read.

    python scripts/benchmark.py              # 1 h and 10 h logs
    python scripts/benchmark.py --quick      # 10 min log only
    python scripts/benchmark.py --hours 1 --repeat 5 --json
    python scripts/benchmark.py --smooth --repeat 1     # run --smooth against the forward run
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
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
import json, resource, sys, time
from pathlib import Path
mode, folder, out = sys.argv[1], Path(sys.argv[2]), sys.argv[3]
from ins_gnss import io, pipeline
from ins_gnss.config import load_config
clock = time.perf_counter
res = {}
t = clock()
config = load_config(folder / "config.toml")
imu = io.read_imu(folder / "imu.csv")
gnss = io.read_gnss(folder / "gnss.csv")
res["read"] = clock() - t
if mode == "read":
    pass
elif mode == "engine":
    t = clock(); pipeline.navigate(config, imu, gnss, sink=None); res["engine"] = clock() - t
elif mode == "engine_sink":
    t = clock(); pipeline.navigate(config, imu, gnss, sink=lambda block: None)
    res["engine_sink"] = clock() - t
elif mode == "split":
    spent = [0.0]
    with io.atomic_output(out) as fh:
        make = getattr(pipeline, "SolutionWriter", None)
        if make is not None:
            writer = make(fh)
        else:                                        # the writer before SolutionWriter existed
            import numpy as np
            header = []
            def writer(block):
                names = list(block)
                if not header:
                    fh.write(",".join(names) + "\n"); header.append(1)
                np.savetxt(fh, np.column_stack([block[n] for n in names]), delimiter=",",
                           fmt=[pipeline.SOLUTION_FORMATS.get(n, "%.9g") for n in names])
        def sink(block):
            t0 = clock(); writer(block); spent[0] += clock() - t0
        t = clock(); pipeline.navigate(config, imu, gnss, sink=sink)
        total = clock() - t
        close = getattr(writer, "close", None)
        t0 = clock()
        if close: close()
    spent[0] += clock() - t0
    res["navigate_convert"] = total - spent[0]
    res["write"] = spent[0]
    Path(out).unlink()
res["imu_rows"] = len(imu)
with open("/proc/self/status") as fh:
    res["vm_hwm_mb"] = next(int(l.split()[1]) for l in fh if l.startswith("VmHWM")) / 1024
print(json.dumps(res))
"""


def _run_wait4(argv, env, cwd, stderr=False):
    """Run argv to completion; (wall s, peak RSS MB from wait4's rusage), and its stderr text
    with stderr=True."""
    t = time.perf_counter()
    p = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env,
                         cwd=cwd)
    err = p.stderr.read()
    _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t
    p.returncode = os.waitstatus_to_exitcode(status)
    p.stderr.close()
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, argv))} failed ({p.returncode}): "
                           f"{err.decode(errors='replace').strip()}")
    if stderr:
        return wall, usage.ru_maxrss / 1024.0, err.decode(errors="replace")
    return wall, usage.ru_maxrss / 1024.0


def measure(folder: Path, repeat: int, env, extra_run_args=(), log=sys.stderr) -> dict:
    meta = json.loads((folder / "meta.json").read_text())
    rows = meta["imu_rows"]
    py = sys.executable
    res = {"log": folder.name, "hours": meta["hours"], "imu_rows": rows,
           "imu_csv_mb": round(meta["imu_bytes"] / 2 ** 20, 1)}
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        out = Path(tmp) / "solution.csv"
        best = {}
        for r in range(repeat):
            print(f"benchmark: {folder.name}: pass {r + 1}/{repeat}", file=log, flush=True)
            argv = [py, "-m", "ins_gnss.cli", "run", str(folder / "imu.csv"),
                    str(folder / "gnss.csv"), "-c", str(folder / "config.toml"), "-o", str(out),
                    "-q", *extra_run_args]
            wall, rss = _run_wait4(argv, env, tmp)     # cwd: never a checkout on sys.path
            size = out.stat().st_size
            out.unlink()
            _keep(best, "e2e_s", wall, "e2e_rss_mb", rss)
            best["solution_mb"] = round(size / 2 ** 20, 1)
            for mode in ("split", "engine", "engine_sink"):
                p = subprocess.run([py, "-c", CHILD, mode, str(folder), str(out)],
                                   capture_output=True, text=True, env=env, cwd=tmp)
                if p.returncode != 0:
                    raise RuntimeError(f"benchmark child {mode} failed: {p.stderr.strip()}")
                child = json.loads(p.stdout.strip().splitlines()[-1])
                for key in ("read", "engine", "engine_sink", "navigate_convert", "write"):
                    if key in child:
                        best[key + "_s"] = min(best.get(key + "_s", math.inf), child[key])
                best[f"{mode}_rss_mb"] = min(best.get(f"{mode}_rss_mb", math.inf),
                                             child["vm_hwm_mb"])
    res.update({k: round(v, 3) for k, v in best.items()})
    for key in ("e2e", "engine", "engine_sink"):
        res[f"{key}_epochs_per_s"] = round(rows / best[f"{key}_s"])
    return res


def _keep(best, key, value, rss_key, rss):
    best[key] = min(best.get(key, math.inf), value)
    best[rss_key] = min(best.get(rss_key, math.inf), rss)


SMOOTH_SUMMARY = re.compile(r"smoothed \(forward pass ([0-9.]+) s, backward ([0-9.]+) s, "
                            r"output ([0-9.]+) s, epoch log ([0-9.]+) MB on disk\)")


def measure_smoothing(folder: Path, repeat: int, env, log=sys.stderr) -> dict:
    """`ins-gnss run --smooth` against the forward-only run on the same log (each in a fresh
    subprocess, best of `repeat`): wall time and peak RSS (wait4) of both, and the smoothed run's
    own split from its summary line: forward pass (filter + epoch log to disk), backward pass
    (RTS), output (smoothed rows corrected, converted, written), the epoch log's size."""
    meta = json.loads((folder / "meta.json").read_text())
    res = {"log": folder.name, "hours": meta["hours"], "imu_rows": meta["imu_rows"]}
    best = {}
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        out = Path(tmp) / "solution.csv"
        base = [sys.executable, "-m", "ins_gnss.cli", "run", str(folder / "imu.csv"),
                str(folder / "gnss.csv"), "-c", str(folder / "config.toml"), "-o", str(out)]
        for r in range(repeat):
            print(f"benchmark: {folder.name}: smoothing pass {r + 1}/{repeat}", file=log, flush=True)
            wall, rss = _run_wait4(base + ["-q"], env, tmp)
            _keep(best, "forward_e2e_s", wall, "forward_e2e_rss_mb", rss)
            env_smooth = dict(env, TMPDIR=tmp)          # the epoch log beside the output
            wall, rss, err = _run_wait4(base + ["--smooth"], env_smooth, tmp, stderr=True)
            _keep(best, "smooth_e2e_s", wall, "smooth_e2e_rss_mb", rss)
            found = SMOOTH_SUMMARY.search(err)
            if found is None:
                raise RuntimeError(f"no smoothing summary in: {err.strip()}")
            for key, value in zip(("forward_pass_s", "backward_s", "output_s"), found.groups()):
                best[key] = min(best.get(key, math.inf), float(value))
            best["epoch_log_mb"] = float(found.group(4))
    res.update({k: round(v, 3) for k, v in best.items()})
    res["backward_over_forward"] = round((best["backward_s"] + best["output_s"])
                                         / best["forward_pass_s"], 3)
    return res


SMOOTHING_ROWS = (
    ("log", "{length}, {imu_rows:,} IMU rows"),
    ("ins-gnss run (forward only)", "{forward_e2e_s:.1f} s, {forward_e2e_rss_mb:.0f} MB peak RSS"),
    ("ins-gnss run --smooth", "{smooth_e2e_s:.1f} s, {smooth_e2e_rss_mb:.0f} MB peak RSS"),
    ("  forward pass + epoch log", "{forward_pass_s:.1f} s"),
    ("  backward pass (RTS)", "{backward_s:.1f} s"),
    ("  smoothed rows out", "{output_s:.1f} s"),
    ("  (backward + out) / forward", "{backward_over_forward:.2f}"),
    ("  epoch log on disk", "{epoch_log_mb:.0f} MB"))


def smoothing_table(results) -> str:
    """measure_smoothing's results side by side, one SMOOTHING_ROWS line each."""
    for r in results:
        r["length"] = f"{r['hours']:g} h" if r["hours"] >= 1 else f"{r['hours'] * 60:.0f} min"
    width = max(len(name) for name, _ in SMOOTHING_ROWS)
    return "\n".join(f"{name:<{width}}  " + "  |  ".join(f"{cell.format(**r):<32}" for r in results)
                     for name, cell in SMOOTHING_ROWS)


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


def table(results) -> str:
    def length(h):
        return f"{h:g} h" if h >= 1 else f"{h * 60:.0f} min"

    rows = [("log", lambda r: f"{length(r['hours'])}, {r['imu_rows']:,} IMU rows, "
                              f"{r['imu_csv_mb']} MB"),
            ("end to end (ins-gnss run)", lambda r: f"{r['e2e_s']:.2f} s  "
                                                    f"{r['e2e_epochs_per_s']:>9,} epochs/s"),
            ("  read (imu + gnss CSV)", lambda r: f"{r['read_s']:.2f} s"),
            ("  navigate + convert", lambda r: f"{r['navigate_convert_s']:.2f} s"),
            ("  write solution CSV", lambda r: f"{r['write_s']:.2f} s  ({r['solution_mb']} MB)"),
            ("engine alone, sink=None", lambda r: f"{r['engine_s']:.2f} s  "
                                                  f"{r['engine_epochs_per_s']:>9,} epochs/s"),
            ("engine + discarding sink", lambda r: f"{r['engine_sink_s']:.2f} s  "
                                                   f"{r['engine_sink_epochs_per_s']:>9,} epochs/s"),
            ("peak RSS end to end", lambda r: f"{r['e2e_rss_mb']:.0f} MB"),
            ("peak RSS engine alone", lambda r: f"{r['engine_rss_mb']:.0f} MB"),
            ("peak RSS split run (VmHWM)", lambda r: f"{r['split_rss_mb']:.0f} MB")]
    width = max(len(name) for name, _ in rows)
    lines = []
    for name, cell in rows:
        lines.append(f"{name:<{width}}  " + "  |  ".join(f"{cell(r):<34}" for r in results))
    return "\n".join(lines)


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
    parser.add_argument("--smooth", action="store_true",
                        help="measure `ins-gnss run --smooth` against the forward-only run "
                             "instead (time, peak RSS, forward/backward split, epoch log size)")
    parser.add_argument("--package-root", default=str(REPO),
                        help="folder holding the ins_gnss package to measure (default: this "
                             "checkout, with its compiled kernels if built in place by "
                             "`python setup.py build_ext --inplace`), e.g. a copy of an older "
                             "version")
    parser.add_argument("--installed", action="store_true",
                        help="measure the installed ins_gnss (pip install .) instead")
    args = parser.parse_args(argv)
    hours = [10 / 60] if args.quick else (args.hours or [1.0, 10.0])
    root = cache_dir(args.cache_dir)
    root.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    if not args.installed:
        env["PYTHONPATH"] = args.package_root + (os.pathsep + env["PYTHONPATH"]
                                                 if env.get("PYTHONPATH") else "")
    kernels = kernel_status(env)
    extra = ("--output-rate", args.output_rate) if args.output_rate else ()
    results = []
    for h in hours:
        folder = generate(h, root)
        if args.generate_only:
            continue
        repeat = args.repeat if h < 5 else 1
        results.append(measure_smoothing(folder, repeat, env) if args.smooth
                       else measure(folder, repeat, env, extra))
    if args.generate_only:
        return 0
    if args.smooth:
        print(json.dumps({"machine": {"cpus": os.cpu_count()}, "compiled_kernels": kernels,
                          "results": results}, indent=1) if args.json else smoothing_table(results))
        return 0
    if args.json:
        print(json.dumps({"machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]},
                          "compiled_kernels": kernels, "results": results}, indent=1))
    else:
        print("compiled kernels: " + (", ".join(f"{k} {'in use' if v else 'absent'}"
                                                 for k, v in kernels.items()) or "none (a version without them)"))
        print(table(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
