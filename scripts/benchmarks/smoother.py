#!/usr/bin/env python3
"""Time and memory of the smoother: `ins-gnss run --smooth` against the forward-only
`ins-gnss run` on speed.py's cached 200 Hz car logs (1 h and 10 h by default).

Each run is a fresh subprocess (best of --repeat; logs >= 5 h once): wall time and peak resident
memory (wait4's ru_maxrss) of both, and the smoothed run's own split from its summary line:
forward pass (filter and epoch log to disk), backward pass (RTS), output (smoothed rows
corrected, converted and written: what the forward-only run spends on its own rows, plus the
interpolation and correction), and the epoch log's size on disk. The epoch log goes to a
temporary folder beside the output. No assertions: it prints the figures.

    python scripts/benchmarks/smoother.py [--hours 1 --hours 10] [--repeat 2] [--json]
    python scripts/benchmarks/speed.py --smooth ...          # the same
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(REPO))

from speed import cache_dir, generate, machine, _env_for      # noqa: E402  (same folder)

SUMMARY = re.compile(r"smoothed \(forward pass ([0-9.]+) s, backward ([0-9.]+) s, "
                     r"output ([0-9.]+) s, epoch log ([0-9.]+) MB on disk\)")
ROWS = (
    ("log", "{length}, {imu_rows:,} IMU rows"),
    ("ins-gnss run (forward only)", "{forward_e2e_s:.1f} s, {forward_e2e_rss_mb:.0f} MB peak RSS"),
    ("ins-gnss run --smooth", "{smooth_e2e_s:.1f} s, {smooth_e2e_rss_mb:.0f} MB peak RSS"),
    ("  forward pass + epoch log", "{forward_pass_s:.1f} s"),
    ("  backward pass (RTS)", "{backward_s:.1f} s"),
    ("  smoothed rows out", "{output_s:.1f} s"),
    ("  backward pass / forward pass", "{backward_over_forward:.2f}"),
    ("  --smooth run / forward-only run", "{smooth_over_forward_e2e:.2f}"),
    ("  epoch log on disk", "{epoch_log_mb:.0f} MB"))


def run(argv, env, cwd) -> tuple[float, float, str]:
    """(wall s, peak RSS MB, stderr text) of argv run to completion; RuntimeError if it fails."""
    started = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env,
                            cwd=cwd)
    err = proc.stderr.read().decode(errors="replace")
    _, status, usage = os.wait4(proc.pid, 0)
    proc.stderr.close()
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"{' '.join(map(str, argv))} failed: {err.strip()[-800:]}")
    return time.perf_counter() - started, usage.ru_maxrss / 1024.0, err


def measure(folder: Path, repeat: int, env, log=sys.stderr) -> dict:
    meta = json.loads((folder / "meta.json").read_text())
    best = {}

    def keep(key, value):
        best[key] = min(best.get(key, math.inf), value)

    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        base = [sys.executable, "-m", "ins_gnss.cli", "run", str(folder / "imu.csv"),
                str(folder / "gnss.csv"), "-c", str(folder / "config.toml"),
                "-o", str(Path(tmp) / "solution.csv")]
        for r in range(repeat):
            print(f"benchmark_smoother: {folder.name}: pass {r + 1}/{repeat}", file=log, flush=True)
            wall, rss, _ = run(base + ["-q"], env, tmp)
            keep("forward_e2e_s", wall)
            keep("forward_e2e_rss_mb", rss)
            wall, rss, err = run(base + ["--smooth"], dict(env, TMPDIR=tmp), tmp)
            keep("smooth_e2e_s", wall)
            keep("smooth_e2e_rss_mb", rss)
            found = SUMMARY.search(err)
            if found is None:
                raise RuntimeError(f"no smoothing summary in: {err.strip()[-800:]}")
            for key, value in zip(("forward_pass_s", "backward_s", "output_s", "epoch_log_mb"),
                                  found.groups()):
                keep(key, float(value))
    out = {"log": folder.name, "hours": meta["hours"], "imu_rows": meta["imu_rows"]}
    out.update({k: round(v, 3) for k, v in best.items()})
    out["backward_over_forward"] = round(best["backward_s"] / best["forward_pass_s"], 3)
    out["smooth_over_forward_e2e"] = round(best["smooth_e2e_s"] / best["forward_e2e_s"], 3)
    return out


def table(results) -> str:
    for r in results:
        r["length"] = f"{r['hours']:g} h" if r["hours"] >= 1 else f"{r['hours'] * 60:.0f} min"
    width = max(len(name) for name, _ in ROWS)
    return "\n".join(f"{name:<{width}}  " + "  |  ".join(f"{cell.format(**r):<32}" for r in results)
                     for name, cell in ROWS)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hours", type=float, action="append",
                        help="log length(s) in hours (repeatable; default 1 and 10)")
    parser.add_argument("--repeat", type=int, default=2, help="passes per log, best taken")
    parser.add_argument("--cache-dir", help="where speed.py's generated logs live")
    parser.add_argument("--package-root", default=str(REPO))
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = parser.parse_args(argv)
    root = cache_dir(args.cache_dir)
    root.mkdir(parents=True, exist_ok=True)
    env = _env_for(args.package_root)
    results = [measure(generate(h, root), args.repeat if h < 5 else 1, env)
               for h in (args.hours or [1.0, 10.0])]
    info = machine(env)
    if args.json:
        print(json.dumps({"machine": info, "results": results}, indent=1))
    else:
        print(f"machine: {info['cpu']}, {info['cores']} cores; load average at the end "
              f"{info['load_average_1min']:.1f}")
        print(table(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
