#!/usr/bin/env python3
"""What a GNSS fix costs, and the streaming API's throughput.

Seeded simulated logs, cached beside speed.py's (--cache-dir):

* rates: one 10 min car log, 200 Hz IMU (120,001 rows), fixes at 20 Hz with velocity; the
         1, 5 and 10 Hz GNSS files are the 20 Hz file decimated, so the four runs share the IMU
         file. `ins-gnss run ... -q` end to end for each: wall time, the ratio to the 1 Hz run
         and the cost of one more fix, (t(rate) - t(1 Hz)) / (fixes(rate) - fixes(1 Hz)).
* vibration: the 20 Hz run again with `[imu] gyro_arw_per_vibration = 0.42` (a copy of the
         config beside the cached log; this version only): its cost against the 20 Hz run.
* default GNSS model: the 20 Hz run again with the config's [gnss] correlation_time and
         correlated_fraction left out, i.e. the defaults (10 s, 0.8: 3 more error states, 18 in
         all; the cached log's config says white fixes, 15 states, as the simulator made them):
         what a user with the default config pays per fix (this version only).
* aircraft: a 15 min aircraft log, 200 Hz IMU (180,001 rows), 5 Hz fixes: end to end, epochs/s.
* streaming: the 10 min log pushed through the Python API one sample at a time
         (Navigator.push_imu), the 1 Hz fixes handed over 0.1 s late, the position read at
         10 Hz (every 20th sample; the 10 Hz benchmark case): IMU samples per second of CPU time of the loop (time.process_time).
         streaming 20 Hz: the same with the 20 Hz fixes, over the log's first STREAM_20HZ_SAMPLES
         samples (15 s: a version that re-runs from old checkpoints takes minutes over them).
* targets (--targets, instead of the cases above): the speed contract's ratios, each measured
         in one run with its two sides interleaved (the default [gnss] correlation model, 18
         states, as `Navigator(...).layout.n` says for a default config):
         - filterpy's bare KalmanFilter.predict() + update() (as filterpy ships it, its own
           np.linalg.inv) for the run's state size and a 6-row (position + velocity) and a
           3-row (position only) fix, µs of CPU time a pair, in the same interpreter as
         - the engine's whole cost per extra fix: the 20 Hz run minus the 1 Hz run on the same
           200 Hz IMU, divided by the extra fixes (cli.main in one interpreter, CPU time by
           time.process_time, the two runs alternated --repeat times; medians), and the ratio
           of the two (target <= 3);
         - `ins-gnss run` end to end of the 20 Hz against the 1 Hz file, each a fresh process,
           alternated, the median of the pair ratios (wall and CPU; target <= 1.5);
         - `ins-gnss run` on a 10 s log against `python -c "import filterpy.kalman"`, each a
           fresh process, alternated, the median of the pair ratios (target <= 1.3);
         - `ins-gnss run` on the aircraft log (15 min, 200 Hz IMU, 5 Hz fixes, its own config)
           against `python -c "import filterpy.kalman"`, the same way (target <= 2).
* pieces (--pieces, instead of the cases above): where an extra fix's time goes. The 1 Hz and
         the 20 Hz runs of the rates log, in one interpreter, each engine function of PIECES
         wrapped in a timer; per piece the time (inclusive of the pieces it calls) of the 20 Hz
         run minus the 1 Hz run's, divided by the extra fixes. The wrappers add ~0.5 us a call,
         so the run is slower than unwrapped; read the shares.
* instructions (--instructions, instead of the cases above): the engine's cost per extra fix in
         machine instructions, which do not depend on the machine's load (CPU times on a shared
         machine move by a third between runs): `ins-gnss run` under valgrind's callgrind
         (valgrind on PATH) on the rates log's first INSTRUCTIONS_SECONDS s with the 1 Hz and
         the 20 Hz fixes (the default [gnss] model, 18 states; PYTHONHASHSEED=0, one thread
         per library: OPENBLAS_NUM_THREADS, OMP_NUM_THREADS, POLARS_MAX_THREADS = 1), (I(20 Hz) -
         I(1 Hz)) / extra fixes; and filterpy's bare predict() + update() pair (the run's state
         count, a 6-row fix) counted the same way, with the ratio of the two. A few minutes:
         the interpreter runs ~50x slower under it.

Each case runs in a fresh subprocess; best of --repeat. No assertions: it prints the figures.

    python scripts/benchmarks/fixes.py [--repeat 3] [--json] [--baseline ROOT]
    python scripts/benchmarks/fixes.py --pieces [--json] [--package-root ROOT]
    python scripts/benchmarks/fixes.py --targets [--repeat 5] [--json] [--package-root ROOT]
    python scripts/benchmarks/fixes.py --instructions [--json] [--package-root ROOT]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(REPO))

from speed import cache_dir, machine, _env_for            # noqa: E402  (same folder)

RATES = (1, 5, 10, 20)
VIBRATION_K = 0.42             # deg/sqrt(h) per deg/s, the vibration case's gyro_arw_per_vibration
CACHE_VERSION = 1


def generate(root: Path) -> dict:
    """{name: folder} of the cached logs (made once)."""
    from ins_gnss import datafiles, simulate
    folders = {}
    for name, kwargs in (("rates", dict(profile="car", duration=600.0, gnss_rate=20.0, seed=21)),
                         ("aircraft", dict(profile="aircraft", duration=900.0, gnss_rate=5.0,
                                           seed=22)),
                         ("short", dict(profile="car", duration=10.0, gnss_rate=1.0, seed=23))):
        folder = root / f"fixes_{name}_v{CACHE_VERSION}"
        folders[name] = folder
        if (folder / "done").exists():
            continue
        print(f"benchmark_fixes: generating {folder}", file=sys.stderr, flush=True)
        result = simulate.simulate(imu_rate=200.0, imu_errors="mems", truth_rate=10.0,
                                   gnss_sigma_h=1.5, gnss_sigma_v=3.0, gnss_sigma_vel=0.1,
                                   **kwargs)
        simulate.write_scenario(result, folder)
        if name == "rates":
            table = datafiles.read_table(folder / "gnss.csv")
            for rate in RATES:
                step = int(round(20 / rate))
                datafiles.write_table(folder / f"gnss_{rate}hz.csv", {k: v[::step] for k, v in table.items()},
                               {"time": "%.9f", "lat": "%.12f", "lon": "%.12f", "height": "%.6f"})
        (folder / "done").write_text("ok\n")
    return folders


def run_e2e(imu, gnss, config, env, repeat) -> tuple[float, float]:
    """Best wall time and best CPU time (s; the process's, all threads) of `ins-gnss run` in a
    fresh interpreter. On a shared machine the CPU time varies less than the wall time."""
    wall = cpu = float("inf")
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeat):
            code = ("import sys, time\nfrom ins_gnss import cli\n"
                    "t, c0 = time.perf_counter(), time.process_time()\n"
                    "c = cli.main(sys.argv[1:])\n"
                    "print(time.perf_counter() - t, time.process_time() - c0)\nsys.exit(c)")
            p = subprocess.run([sys.executable, "-c", code, "run", str(imu), str(gnss), "-c",
                                str(config), "-o", str(Path(tmp) / "sol.csv"), "-q"],
                               env=env, capture_output=True, text=True, cwd=tmp)
            if p.returncode:
                raise RuntimeError(p.stderr[-800:])
            w, c = (float(v) for v in p.stdout.strip().splitlines()[-1].split())
            wall, cpu = min(wall, w), min(cpu, c)
    return wall, cpu


STREAM = r"""
import sys, time, numpy as np
from pathlib import Path
from ins_gnss import datafiles
from ins_gnss.config import load_config
from ins_gnss.initialization import find_start
from ins_gnss.navigator import Navigator
from ins_gnss.pipeline import observations
folder = Path(sys.argv[1])
config = load_config(folder / "config.toml")
imu, gnss = datafiles.read_imu(folder / "imu.csv"), datafiles.read_gnss(folder / sys.argv[2])
limit = int(sys.argv[3])
start = find_start(config, imu, gnss)
nav = Navigator(config, start.initial, frame=start.frame, previous_imu_time=start.previous_imu_time)
fixes = list(observations(config, gnss, range(start.next_fix, len(gnss))))
times, dth, dv = imu.time, imu.dtheta_b, imu.dv_b
every = max(1, round(0.1 / float(np.median(np.diff(times[:1000])))))   # reads at 10 Hz
k, n = 0, 0
t0 = time.process_time()
for i in range(start.first_imu, min(len(imu), limit)):
    while k < len(fixes) and fixes[k].time <= times[i] - 0.1:
        nav.push_gnss(fixes[k]); k += 1
    nav.push_imu(times[i], dth[i], dv[i])
    if n % every == 0:
        nav.position
    n += 1
nav.finish()
print(n / (time.process_time() - t0))
"""


STREAM_20HZ_SAMPLES = 3000


def run_stream(folder, env, repeat, gnss="gnss_1hz.csv", limit=None) -> float:
    """IMU samples per second of CPU time of the STREAM loop (best of `repeat`), over the
    first `limit` samples (all by default)."""
    best = 0.0
    limit = str(2 ** 62 if limit is None else limit)
    for _ in range(repeat):
        p = subprocess.run([sys.executable, "-c", STREAM, str(folder), gnss, limit], env=env,
                           capture_output=True, text=True, cwd=tempfile.gettempdir())
        if p.returncode:
            raise RuntimeError(p.stderr[-800:])
        best = max(best, float(p.stdout.strip().splitlines()[-1]))
    return best


FILTERPY = r"""
import timeit, numpy as np
from filterpy.kalman import KalmanFilter
n = 15
rng = np.random.default_rng(0)
A = rng.normal(size=(n, n)); P0 = A @ A.T + np.eye(n)
kf = KalmanFilter(dim_x=n, dim_z=6)
H, R, z = rng.normal(size=(6, n)), np.eye(6), rng.normal(size=(6, 1))
F, Q = np.eye(n) + 0.01 * rng.normal(size=(n, n)), 1e-4 * np.eye(n)
def update():
    kf.x = np.zeros((n, 1)); kf.P = P0; kf.update(z, R=R, H=H)
def predict():
    kf.P = P0; kf.predict(F=F, Q=Q)
best = lambda f: min(timeit.repeat(f, number=2000, repeat=5)) / 2000 * 1e6
print(best(predict), best(update))
"""


# (module, class or None, function): the engine's pieces on a fix's path, for --pieces
PIECES = (
    ("ins_gnss.navigator", "Navigator", "_run"),
    ("ins_gnss.navigator", "Navigator", "_apply_due"),
    ("ins_gnss.navigator", "Navigator", "_update"),
    ("ins_gnss.navigator", "Navigator", "_mechanize"),
    ("ins_gnss.navigator", "Navigator", "_propagate"),
    ("ins_gnss.interval_model", "IntervalModel", "matrices"),
    ("ins_gnss.propagation", None, "end_state"),
    ("ins_gnss.strapdown", "Strapdown", "mechanize"),
    ("ins_gnss.strapdown", "NavState", "corrected"),
    ("ins_gnss.filter", "ClosedLoopFilter", "predict"),
    ("ins_gnss.filter", "ClosedLoopFilter", "update"),
    ("ins_gnss.measurements.gnss", "GnssPosition", "innovation"),
    ("ins_gnss.measurements.gnss", "GnssVelocity", "innovation"),
    ("ins_gnss.gating", "Gate", "ratio"),
    ("ins_gnss.gating", "Gate", "decide"),
    ("ins_gnss.update_log", "UpdateLog", "append"),
    ("ins_gnss.solution", "Recorder", "add"),
    ("ins_gnss.solution", "Recorder", "fill"),
    ("ins_gnss.solution", "Recorder", "replace_last"),
)

PIECES_RUN = r"""
import functools, importlib, json, sys, time
from ins_gnss import cli
pieces, folder = json.loads(sys.argv[1]), sys.argv[2]
total, calls = {}, {}
def timed(label, f):
    @functools.wraps(f)
    def wrapper(*args, **kwargs):
        t = time.perf_counter()
        try:
            return f(*args, **kwargs)
        finally:
            total[label] += time.perf_counter() - t
            calls[label] += 1
    return wrapper
labels = []
for module, owner, name in pieces:
    target = importlib.import_module(module)
    target = target if owner is None else getattr(target, owner)
    labels.append(name if owner is None else owner + "." + name)
    setattr(target, name, timed(labels[-1], getattr(target, name)))
out = {}
for rate in (1, 20):
    for k in labels:
        total[k], calls[k] = 0.0, 0
    t = time.perf_counter()
    cli.main(["run", folder + "/imu.csv", folder + f"/gnss_{rate}hz.csv", "-c",
              folder + "/config.toml", "-o", "sol.csv", "-q"])
    out[rate] = {"wall": time.perf_counter() - t, "total": dict(total), "calls": dict(calls)}
print(json.dumps(out))
"""


def measure_pieces(folder: Path, env) -> dict:
    """--pieces: per piece of PIECES, (us per extra fix, calls per extra fix) between the 1 Hz
    and 20 Hz runs, with the run's own us per extra fix under "whole run"."""
    with tempfile.TemporaryDirectory() as tmp:
        p = subprocess.run([sys.executable, "-c", PIECES_RUN, json.dumps(PIECES), str(folder)],
                           env=env, capture_output=True, text=True, cwd=tmp)
    if p.returncode:
        raise RuntimeError(p.stderr[-800:])
    runs = {int(k): v for k, v in json.loads(p.stdout.strip().splitlines()[-1]).items()}
    extra = runs[20]["calls"]["Navigator._update"] - runs[1]["calls"]["Navigator._update"]
    per_fix = lambda a, b: 1e6 * (a - b) / extra
    out = {"whole run": (per_fix(runs[20]["wall"], runs[1]["wall"]), 1.0)}
    for label in runs[20]["total"]:
        out[label] = (per_fix(runs[20]["total"][label], runs[1]["total"][label]),
                      (runs[20]["calls"][label] - runs[1]["calls"][label]) / extra)
    return out


def filterpy_floor(env):
    """(predict, update) us of filterpy's KalmanFilter alone, 15 states and a 6-row fix: what
    every GNSS fix costs at the least while the filter is filterpy's."""
    p = subprocess.run([sys.executable, "-c", FILTERPY], env=env, capture_output=True,
                       text=True, cwd=tempfile.gettempdir())
    if p.returncode:
        raise RuntimeError(p.stderr[-800:])
    return tuple(float(v) for v in p.stdout.split())


# ------------------------------------------------------------------------------ --targets
TARGETS_RUN = r"""
import json, statistics, sys, time
import numpy as np
from filterpy.kalman import KalmanFilter
from ins_gnss import cli
from ins_gnss.config import load_config
from ins_gnss.initial_state import InitialState
from ins_gnss.navigator import Navigator
folder, config, repeat = sys.argv[1], sys.argv[2], int(sys.argv[3])
ones = np.ones(3)
n = Navigator(load_config(config), InitialState(0.0, 35.0, 139.0, 40.0, np.zeros(3), np.zeros(3),
                                                ones, 0.1 * ones, 0.01 * ones)).layout.n
rng = np.random.default_rng(0)
A = rng.normal(size=(n, n)); P0 = A @ A.T + np.eye(n)
F, Q = np.eye(n) + 0.01 * rng.normal(size=(n, n)), 1e-4 * np.eye(n)
def bare(m, count=2000):
    # filterpy as it ships: predict(F, Q) then update(z, R, H) of an m-row fix
    kf = KalmanFilter(dim_x=n, dim_z=m)
    H, R, z = rng.normal(size=(m, n)), np.eye(m), rng.normal(size=(m, 1))
    best = float("inf")
    for _ in range(5):
        c = time.process_time()
        for _ in range(count):
            kf.x = np.zeros((n, 1)); kf.P = P0
            kf.predict(F=F, Q=Q)
            kf.update(z, R=R, H=H)
        best = min(best, (time.process_time() - c) / count)
    return 1e6 * best
def run(rate):
    c = time.process_time()
    code = cli.main(["run", folder + "/imu.csv", folder + f"/gnss_{rate}hz.csv", "-c", config,
                     "-o", f"sol_{rate}.csv", "-q"])
    if code:
        raise SystemExit(f"ins-gnss run exited {code}")
    return time.process_time() - c
run(1)                                             # warm: imports, caches
out = {"n": n, "t1": [], "t20": [], "bare6": [], "bare3": []}
for _ in range(repeat):
    out["bare6"].append(bare(6)); out["bare3"].append(bare(3))
    out["t1"].append(run(1)); out["t20"].append(run(20))
print(json.dumps(out))
"""


def _timed_process(argv, env, cwd) -> tuple[float, float]:
    """(wall s, CPU s: user + system of the child) of one fresh process."""
    before = os.times()
    t = time.perf_counter()
    p = subprocess.run(argv, env=env, capture_output=True, text=True, cwd=cwd)
    wall = time.perf_counter() - t
    after = os.times()
    if p.returncode:
        raise RuntimeError(p.stderr[-800:])
    return wall, (after.children_user - before.children_user
                  + after.children_system - before.children_system)


def _paired(a_argv, b_argv, env, cwd, repeat) -> dict:
    """A and B alternated `repeat` times (after one warm-up pair): per pair the ratio A / B of
    wall and of CPU time; medians of the times and of the ratios."""
    _timed_process(a_argv, env, cwd), _timed_process(b_argv, env, cwd)
    rows = []
    for _ in range(repeat):
        rows.append(_timed_process(a_argv, env, cwd) + _timed_process(b_argv, env, cwd))
    med = lambda values: statistics.median(values)
    return {"a_wall": med([r[0] for r in rows]), "a_cpu": med([r[1] for r in rows]),
            "b_wall": med([r[2] for r in rows]), "b_cpu": med([r[3] for r in rows]),
            "ratio_wall": med([r[0] / r[2] for r in rows]),
            "ratio_cpu": med([r[1] / r[3] for r in rows]), "pairs": len(rows)}


def _ins_gnss_run(folder, gnss, config, output) -> list:
    """argv of `ins-gnss run` (the console script's entry point) in a fresh interpreter."""
    return [sys.executable, "-c", "import sys; from ins_gnss.cli import console_main; "
            "sys.exit(console_main())", "run", str(folder / "imu.csv"), str(folder / gnss),
            "-c", str(config), "-o", str(output), "-q"]


def measure_targets(folders, env, repeat) -> dict:
    """The --targets figures (module doc)."""
    rates, short, air = folders["rates"], folders["short"], folders["aircraft"]
    config = default_gnss_config(rates)
    fixes = {rate: sum(1 for _ in open(rates / f"gnss_{rate}hz.csv")) - 1 for rate in (1, 20)}
    extra = fixes[20] - fixes[1]
    with tempfile.TemporaryDirectory() as tmp:
        p = subprocess.run([sys.executable, "-c", TARGETS_RUN, str(rates), str(config),
                            str(repeat)], env=env, capture_output=True, text=True, cwd=tmp)
        if p.returncode:
            raise RuntimeError(p.stderr[-800:])
        inproc = json.loads(p.stdout.strip().splitlines()[-1])
        per_fix = [1e6 * (b - a) / extra for a, b in zip(inproc["t1"], inproc["t20"])]
        e2e = _paired(_ins_gnss_run(rates, "gnss_20hz.csv", config, Path(tmp) / "a.csv"),
                      _ins_gnss_run(rates, "gnss_1hz.csv", config, Path(tmp) / "b.csv"),
                      env, tmp, repeat)
        startup = _paired(_ins_gnss_run(short, "gnss.csv", default_gnss_config(short),
                                        Path(tmp) / "c.csv"),
                          [sys.executable, "-c", "import filterpy.kalman"], env, tmp,
                          max(repeat, 5))
        aircraft = _paired(_ins_gnss_run(air, "gnss.csv", air / "config.toml",
                                         Path(tmp) / "d.csv"),
                           [sys.executable, "-c", "import filterpy.kalman"], env, tmp, repeat)
    bare6, bare3 = statistics.median(inproc["bare6"]), statistics.median(inproc["bare3"])
    fix = statistics.median(per_fix)
    return {"states": inproc["n"], "fixes": fixes, "filterpy_bare_us": {"6": bare6, "3": bare3},
            "per_extra_fix_us": fix, "per_extra_fix_all_us": per_fix,
            "per_fix_over_filterpy": fix / bare6,
            "in_process_cpu_s": {"1 Hz": statistics.median(inproc["t1"]),
                                 "20 Hz": statistics.median(inproc["t20"])},
            "e2e_20hz_over_1hz": e2e, "run_10s_over_filterpy_import": startup,
            "aircraft_over_filterpy_import": aircraft}


def print_targets(t):
    n = t["states"]
    print(f"filterpy KalmanFilter alone, {n} states, predict() + update() (CPU, median of the "
          f"runs' best of 5 x 2000): {t['filterpy_bare_us']['6']:.0f} us with a 6-row fix "
          f"(position + velocity), {t['filterpy_bare_us']['3']:.0f} us with a 3-row one")
    print(f"engine, whole cost per extra fix (10 min 200 Hz log, 20 Hz minus 1 Hz fixes, "
          f"{t['fixes'][20] - t['fixes'][1]} extra, {n} states, CPU, median of "
          f"{len(t['per_extra_fix_all_us'])}): {t['per_extra_fix_us']:.0f} us "
          f"(1 Hz {t['in_process_cpu_s']['1 Hz']:.2f} s, 20 Hz "
          f"{t['in_process_cpu_s']['20 Hz']:.2f} s in one interpreter)")
    print(f"  ratio to filterpy's bare predict + update (6 rows): "
          f"{t['per_fix_over_filterpy']:.2f} (target <= 3)")
    e = t["e2e_20hz_over_1hz"]
    print(f"`ins-gnss run` end to end, 20 Hz / 1 Hz fixes (median of {e['pairs']} alternated "
          f"pairs): wall {e['ratio_wall']:.2f}, CPU {e['ratio_cpu']:.2f} (target <= 1.5; "
          f"{e['a_wall']:.2f} s / {e['b_wall']:.2f} s wall)")
    s = t["run_10s_over_filterpy_import"]
    print(f"`ins-gnss run` on a 10 s log / `python -c \"import filterpy.kalman\"` (median of "
          f"{s['pairs']} alternated pairs): wall {s['ratio_wall']:.2f}, CPU "
          f"{s['ratio_cpu']:.2f} (target <= 1.3; {s['a_wall']:.2f} s / {s['b_wall']:.2f} s wall)")
    a = t["aircraft_over_filterpy_import"]
    print(f"`ins-gnss run` on the aircraft log (15 min, 200 Hz IMU, 5 Hz fixes) / `python -c "
          f"\"import filterpy.kalman\"` (median of {a['pairs']} alternated pairs): wall "
          f"{a['ratio_wall']:.2f}, CPU {a['ratio_cpu']:.2f} (target <= 2; {a['a_wall']:.2f} s / "
          f"{a['b_wall']:.2f} s wall)")


# ------------------------------------------------------------------------------ --instructions
INSTRUCTIONS_SECONDS = 30.0    # s of the rates log run under callgrind


def cut_rates_log(rates: Path) -> Path:
    """The rates log's first INSTRUCTIONS_SECONDS s (IMU rows, the 1 Hz and 20 Hz fixes before
    its end, the default [gnss] config), written once beside it."""
    folder = rates / f"first_{INSTRUCTIONS_SECONDS:g}s"
    if (folder / "done").exists():
        return folder
    folder.mkdir(exist_ok=True)
    with open(rates / "imu.csv") as fh:
        header = fh.readline()
        first = fh.readline()
        t0 = float(first.split(",")[0])
        rows = [first]
        for line in fh:
            if float(line.split(",")[0]) > t0 + INSTRUCTIONS_SECONDS + 1e-9:
                break
            rows.append(line)
    (folder / "imu.csv").write_text(header + "".join(rows))
    for rate in (1, 20):
        lines = (rates / f"gnss_{rate}hz.csv").read_text().splitlines(keepends=True)
        (folder / f"gnss_{rate}hz.csv").write_text(lines[0] + "".join(
            line for line in lines[1:]
            if float(line.split(",")[0]) <= t0 + INSTRUCTIONS_SECONDS - 1.0))
    (folder / "config.toml").write_text(default_gnss_config(rates).read_text())
    (folder / "done").write_text("ok\n")
    return folder


def measure_instructions(rates: Path, env) -> dict:
    """The --instructions figures (module doc)."""
    import shutil
    if shutil.which("valgrind") is None:
        raise RuntimeError("--instructions needs valgrind on PATH")
    folder = cut_rates_log(rates)
    # one thread per library pool: an idle pool's threads spin for a scheduler-dependent while
    # (OpenBLAS's server alone counted tens of M instructions a run), which made the count move
    # by up to 0.15 M a fix between runs; the matrices here are too small for threads to matter
    env = dict(env, PYTHONHASHSEED="0", OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
               POLARS_MAX_THREADS="1")
    out = {"seconds": INSTRUCTIONS_SECONDS}
    with tempfile.TemporaryDirectory() as tmp:
        for rate in (1, 20):
            p = subprocess.run(["valgrind", "--tool=callgrind", "--cache-sim=no",
                                f"--callgrind-out-file={tmp}/callgrind.out", sys.executable,
                                "-m", "ins_gnss", "run", str(folder / "imu.csv"),
                                str(folder / f"gnss_{rate}hz.csv"), "-c",
                                str(folder / "config.toml"), "-o", f"{tmp}/sol.csv", "-q"],
                               env=env, capture_output=True, text=True, cwd=tmp)
            collected = [line for line in p.stderr.splitlines() if "Collected :" in line]
            if p.returncode or not collected:
                raise RuntimeError(p.stderr[-800:])
            out[f"instructions_{rate}hz"] = int(collected[-1].split(":")[-1])
            out[f"fixes_{rate}hz"] = sum(1 for _ in open(folder / f"gnss_{rate}hz.csv")) - 1
    extra = out["fixes_20hz"] - out["fixes_1hz"]
    out["per_extra_fix"] = (out["instructions_20hz"] - out["instructions_1hz"]) / extra
    # filterpy's bare predict() + update() for the same state size and a 6-row fix, counted
    # the same way: (I(BARE_PAIRS + 10 pairs) - I(10 pairs)) / BARE_PAIRS
    counts = []
    with tempfile.TemporaryDirectory() as tmp:
        for pairs in (10, 10 + BARE_PAIRS):
            p = subprocess.run(["valgrind", "--tool=callgrind", "--cache-sim=no",
                                "--callgrind-out-file=/dev/null", sys.executable, "-c",
                                BARE_RUN, str(folder / "config.toml"), str(pairs)],
                               env=env, capture_output=True, text=True, cwd=tmp)
            collected = [line for line in p.stderr.splitlines() if "Collected :" in line]
            if p.returncode or not collected:
                raise RuntimeError(p.stderr[-800:])
            counts.append(int(collected[-1].split(":")[-1]))
    out["filterpy_bare_pair"] = (counts[1] - counts[0]) / BARE_PAIRS
    out["per_fix_over_filterpy"] = out["per_extra_fix"] / out["filterpy_bare_pair"]
    return out


BARE_PAIRS = 2000
BARE_RUN = r"""
import sys
import numpy as np
from filterpy.kalman import KalmanFilter
from ins_gnss.config import load_config
from ins_gnss.initial_state import InitialState
from ins_gnss.navigator import Navigator
ones = np.ones(3)
n = Navigator(load_config(sys.argv[1]), InitialState(0.0, 35.0, 139.0, 40.0, np.zeros(3),
              np.zeros(3), ones, 0.1 * ones, 0.01 * ones)).layout.n
rng = np.random.default_rng(0)
A = rng.normal(size=(n, n)); P0 = A @ A.T + np.eye(n)
F, Q = np.eye(n) + 0.01 * rng.normal(size=(n, n)), 1e-4 * np.eye(n)
kf = KalmanFilter(dim_x=n, dim_z=6)
H, R, z = rng.normal(size=(6, n)), np.eye(6), rng.normal(size=(6, 1))
for _ in range(int(sys.argv[2])):
    kf.x = np.zeros((n, 1)); kf.P = P0
    kf.predict(F=F, Q=Q)
    kf.update(z, R=R, H=H)
"""


def vibration_config(folder: Path) -> Path:
    """The log's config with [imu] gyro_arw_per_vibration = VIBRATION_K, written beside it."""
    text = (folder / "config.toml").read_text()
    line = f"gyro_arw_per_vibration = {VIBRATION_K}\n"
    text = text.replace("[imu]\n", "[imu]\n" + line, 1) if "[imu]\n" in text else (
        text + "\n[imu]\n" + line)
    path = folder / "config_vibration.toml"
    path.write_text(text)
    return path


def default_gnss_config(folder: Path) -> Path:
    """The log's config without its [gnss] correlation_time and correlated_fraction (so the
    defaults hold: the 18-state filter), written beside it."""
    lines = [line for line in (folder / "config.toml").read_text().splitlines(keepends=True)
             if not line.startswith(("correlation_time", "correlated_fraction"))]
    path = folder / "config_default_gnss.toml"
    path.write_text("".join(lines))
    return path


def measure(folders, envs, repeat) -> dict:
    """Every case for every package root (label -> env), interleaved case by case, so that a
    ratio between two roots compares runs made minutes apart on the same machine."""
    rates, air = folders["rates"], folders["aircraft"]
    out = {label: {"rates": {}, "rates_cpu": {}} for label in envs}
    for rate in RATES:
        for label, env in envs.items():
            out[label]["rates"][rate], out[label]["rates_cpu"][rate] = run_e2e(
                rates / "imu.csv", rates / f"gnss_{rate}hz.csv", rates / "config.toml", env, repeat)
    out["this"]["vibration_20hz"], out["this"]["vibration_20hz_cpu"] = run_e2e(
        rates / "imu.csv", rates / "gnss_20hz.csv", vibration_config(rates), envs["this"],
        repeat)
    for rate in (1, 20):
        out["this"][f"default_gnss_{rate}hz"], out["this"][f"default_gnss_{rate}hz_cpu"] = run_e2e(
            rates / "imu.csv", rates / f"gnss_{rate}hz.csv", default_gnss_config(rates),
            envs["this"], repeat)
    for label, env in envs.items():
        out[label]["aircraft_s"], out[label]["aircraft_cpu_s"] = run_e2e(
            air / "imu.csv", air / "gnss.csv", air / "config.toml", env, repeat)
        out[label]["aircraft_epochs_per_s"] = 180001 / out[label]["aircraft_s"]
    for label, env in envs.items():
        out[label]["streaming_samples_per_s"] = run_stream(rates, env, repeat)
        out[label]["streaming_20hz_samples_per_s"] = run_stream(
            rates, env, repeat, "gnss_20hz.csv", STREAM_20HZ_SAMPLES)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int)
    parser.add_argument("--cache-dir")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--package-root", default=str(REPO))
    parser.add_argument("--pieces", action="store_true",
                        help="where an extra fix's time goes, piece by piece (only that)")
    parser.add_argument("--targets", action="store_true",
                        help="the speed contract's ratios, each in one interleaved run (only "
                             "that; --repeat alternations, 5 by default here)")
    parser.add_argument("--instructions", action="store_true",
                        help="the engine's instructions per extra fix under valgrind's "
                             "callgrind, independent of the machine's load (only that)")
    parser.add_argument("--baseline", metavar="ROOT",
                        help="also measure the ins_gnss package in ROOT (e.g. the previous "
                             "version, its kernels built in place), interleaved, with ratios")
    args = parser.parse_args(argv)
    root = cache_dir(args.cache_dir)
    root.mkdir(parents=True, exist_ok=True)
    folders = generate(root)
    envs = {"this": _env_for(args.package_root)}
    if args.targets:
        targets = measure_targets(folders, envs["this"], args.repeat or 5)
        if args.json:
            print(json.dumps({"machine": machine(envs["this"]), "targets": targets}, indent=1))
        else:
            print_targets(targets)
        return 0
    if args.instructions:
        result = measure_instructions(folders["rates"], envs["this"])
        if args.json:
            print(json.dumps({"machine": machine(envs["this"]), "instructions": result},
                             indent=1))
        else:
            print(f"engine, instructions per extra fix (callgrind; the rates log's first "
                  f"{result['seconds']:g} s, {result['fixes_1hz']} / {result['fixes_20hz']} "
                  f"fixes at 1 / 20 Hz, 18 states): {result['per_extra_fix'] / 1e6:.3f} M "
                  f"({result['instructions_1hz'] / 1e9:.3f} / "
                  f"{result['instructions_20hz'] / 1e9:.3f} G in all)")
            print(f"filterpy's bare predict() + update() (the same states, a 6-row fix), counted "
                  f"the same way: {result['filterpy_bare_pair'] / 1e6:.3f} M a pair; the "
                  f"ratio: {result['per_fix_over_filterpy']:.2f}")
        return 0
    args.repeat = args.repeat or 3
    if args.pieces:
        pieces = measure_pieces(folders["rates"], envs["this"])
        if args.json:
            print(json.dumps({"machine": machine(envs["this"]), "pieces": pieces}, indent=1))
            return 0
        print("where an extra fix goes (20 Hz run minus 1 Hz run, per extra fix; inclusive "
              "times, so a piece holds the pieces it calls; timers add ~0.5 us a call):")
        for label, (us, n) in sorted(pieces.items(), key=lambda item: -item[1][0]):
            print(f"  {label:32s} {us:7.1f} us  ({n:.2f} calls)")
        return 0
    if args.baseline:
        envs["baseline"] = _env_for(args.baseline)
    fixes = {rate: sum(1 for _ in open(folders["rates"] / f"gnss_{rate}hz.csv")) - 1
             for rate in RATES}
    results = measure(folders, envs, args.repeat)
    out = {"machine": machine(envs["this"]), "fixes": fixes,
           "filterpy_predict_update_us": filterpy_floor(envs["this"]), **results["this"]}
    if args.baseline:
        out["baseline"] = results["baseline"]
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    m = out["machine"]
    print(f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy {m['numpy']}; "
          f"load average at the end {m['load_average_1min']:.1f}")
    for label, r in results.items():
        print(f"[{label}] 10 min car log, 200 Hz IMU (120,001 rows), `ins-gnss run` end to end, "
              f"wall | CPU:")
        for rate in RATES:
            cells = []
            for key in ("rates", "rates_cpu"):
                t, base = r[key][rate], r[key][1]
                extra = ("" if rate == 1 else
                         f", {1e6 * (t - base) / (fixes[rate] - fixes[1]):4.0f} us/extra fix")
                cells.append(f"{t:6.2f} s, {t / base:4.2f} x 1 Hz{extra}")
            print(f"  {rate:2d} Hz fixes ({fixes[rate]:5d}): " + " | ".join(cells))
        if "vibration_20hz" in r:
            print(f"  20 Hz fixes with gyro_arw_per_vibration = {VIBRATION_K}: "
                  f"{r['vibration_20hz']:6.2f} s, {r['vibration_20hz'] / r['rates'][20]:4.2f} x "
                  f"the 20 Hz run | CPU {r['vibration_20hz_cpu']:6.2f} s, "
                  f"{r['vibration_20hz_cpu'] / r['rates_cpu'][20]:4.2f} x")
        if "default_gnss_20hz" in r:
            cells = []
            for key in ("", "_cpu"):
                t1, t20 = r[f"default_gnss_1hz{key}"], r[f"default_gnss_20hz{key}"]
                cells.append(f"1 Hz {t1:6.2f} s, 20 Hz {t20:6.2f} s, "
                             f"{1e6 * (t20 - t1) / (fixes[20] - fixes[1]):4.0f} us/extra fix")
            print("  default [gnss] correlation model (18 states): " + " | ".join(cells))
        print(f"  aircraft, 15 min, 200 Hz IMU, 5 Hz fixes: {r['aircraft_s']:.2f} s "
              f"(CPU {r['aircraft_cpu_s']:.2f} s), {r['aircraft_epochs_per_s']:,.0f} epochs/s "
              f"end to end")
        print(f"  streaming (push_imu one sample at a time, position read at 10 Hz, fixes 0.1 s "
              f"late): {r['streaming_samples_per_s']:,.0f} samples/s of CPU time")
        print(f"  streaming with the 20 Hz fixes (the first {STREAM_20HZ_SAMPLES} samples): "
              f"{r['streaming_20hz_samples_per_s']:,.0f} samples/s of CPU time")
    if args.baseline:
        this, before = results["this"], results["baseline"]
        for key, name in (("", "wall"), ("_cpu", "CPU")):
            cells = [f"{rate} Hz {before['rates' + key][rate] / this['rates' + key][rate]:.2f}x"
                     for rate in RATES]
            cells.append(f"aircraft {before['aircraft' + key + '_s'] / this['aircraft' + key + '_s']:.2f}x")
            print(f"speed-up against the baseline, {name} (its time / this time): "
                  + ", ".join(cells))
        ratio = {key: this[key] / before[key]
                 for key in ("streaming_samples_per_s", "streaming_20hz_samples_per_s")}
        print(f"streaming: {ratio['streaming_samples_per_s']:.2f}x the baseline's samples/s with "
              f"1 Hz fixes, {ratio['streaming_20hz_samples_per_s']:.1f}x with 20 Hz fixes")
    predict, update = out["filterpy_predict_update_us"]
    print(f"filterpy KalmanFilter alone (15 states, 6-row fix): predict {predict:.0f} us, update "
          f"{update:.0f} us per call")
    return 0


if __name__ == "__main__":
    sys.exit(main())
