"""Accuracy regression gate: run data/regression/manifest.toml, compare with baseline.json.

Rule. For every case of the baseline and every gated figure F (MARGINS) with baseline value b,
the gate fails when

    value > b * (1 + rel_F) + abs_F

e.g. horizontal_rms may grow by 10 % plus 0.05 m before the gate fails. The absolute term keeps
centimetre-level figures from failing on noise; the relative term scales with the case. It also
fails when a case is not 'passed' (an error, or a violated threshold of the manifest), when a
case of the manifest has no baseline, or when a gated figure the baseline has is missing.
Improvements never fail; they are listed so the baseline can be tightened.

The cases are seeded, so on one machine the figures are reproducible; the margins absorb
floating-point differences across platforms and library versions.

Usage:
    python scripts/regression_gate.py [-o OUTDIR] [--jobs N]        # CI: exit 1 on regression
    python scripts/regression_gate.py --update-baseline             # after an intended change

After --update-baseline, commit data/regression/baseline.json with the change that moved the
figures, and say why in the commit message. Outputs in OUTDIR: the batch's summary.csv,
summary.json and junit.xml (absolute thresholds per case), gate.json (every comparison) and
gate_junit.xml (one testcase per case, failed when a figure regressed).
Exit status: 0 pass, 1 regression (or a case failed), 2 bad input (missing manifest/baseline).

The command is scripts/regression_gate.py; the code lives here so that the tests use it
without importing a script.
"""
from __future__ import annotations

import argparse
import datetime
import json
import sys
import tempfile
from pathlib import Path

from . import batch, datafiles
from .errors import InputError

REPO = Path(__file__).resolve().parents[1]        # the checkout: data/regression is not installed

DEFAULT_MANIFEST = REPO / "data" / "regression" / "manifest.toml"
DEFAULT_BASELINE = REPO / "data" / "regression" / "baseline.json"

# figure: (rel, abs) -- fail if value > baseline * (1 + rel) + abs   (units of the figure)
MARGINS = {
    "horizontal_rms": (0.10, 0.05),          # m
    "horizontal_max": (0.10, 0.10),          # m
    "pos_3d_rms": (0.10, 0.05),              # m
    "outage_horizontal_max": (0.10, 0.10),   # m
    "vel_3d_rms": (0.10, 0.01),              # m/s
    "roll_rms": (0.10, 0.02),                # deg
    "pitch_rms": (0.10, 0.02),               # deg
    "yaw_rms": (0.10, 0.02),                 # deg
}
RULE = "fail if value > baseline * (1 + rel) + abs; margins: {figure: [rel, abs]}"


def limit(figure: str, base: float) -> float:
    rel, add = MARGINS[figure]
    return base * (1.0 + rel) + add


def compare(baseline_cases: dict, results: dict) -> list[dict]:
    """One verdict per (case, figure): {case, figure, baseline, value, limit, ok, note}.

    baseline_cases: {case: {figure: value}}; results: {case: batch result dict}."""
    verdicts = []
    for name, result in results.items():
        base = baseline_cases.get(name)
        if base is None:
            verdicts.append(dict(case=name, figure="", baseline=None, value=None, limit=None,
                                 ok=False, note="no baseline for this case: run "
                                                "--update-baseline"))
            continue
        if result["status"] != "passed":
            verdicts.append(dict(case=name, figure="", baseline=None, value=None, limit=None,
                                 ok=False,
                                 note=f"case {result['status']}: {result.get('message', '')}"))
            continue
        for figure, b in base.items():
            if figure not in MARGINS:
                continue
            value = result["figures"].get(figure)
            if value is None:
                verdicts.append(dict(case=name, figure=figure, baseline=b, value=None,
                                     limit=None, ok=False, note="figure missing"))
                continue
            top = limit(figure, b)
            note = "worse" if value > top else ("better" if value < b / (1.0 + MARGINS[figure][0])
                                                - MARGINS[figure][1] else "")
            verdicts.append(dict(case=name, figure=figure, baseline=b, value=value, limit=top,
                                 ok=value <= top, note=note))
    return verdicts


def _table(verdicts) -> str:
    lines = [f"{'case':<30}{'figure':<24}{'baseline':>10}{'value':>10}{'limit':>10}  verdict"]
    for v in verdicts:
        num = lambda x: f"{x:10.4g}" if x is not None else f"{'-':>10}"   # noqa: E731
        verdict = ("ok" if v["ok"] else "FAIL") + (f" ({v['note']})" if v["note"] else "")
        lines.append(f"{v['case']:<30}{v['figure']:<24}{num(v['baseline'])}{num(v['value'])}"
                     f"{num(v['limit'])}  {verdict}")
    return "\n".join(lines) + "\n"


def _write_baseline(path: Path, results: dict) -> None:
    import numpy

    doc = {"rule": RULE, "margins": {k: list(v) for k, v in MARGINS.items()},
           "generated": {"date": datetime.date.today().isoformat(),
                         "python": sys.version.split()[0], "numpy": numpy.__version__},
           "cases": {name: {k: r["figures"][k] for k in MARGINS if k in r["figures"]}
                     for name, r in results.items()}}
    with datafiles.atomic_output(path) as fh:
        fh.write(json.dumps(doc, indent=2) + "\n")


def _gate_junit(verdicts, results) -> str:
    rows = []
    for name, r in results.items():
        bad = [v for v in verdicts if v["case"] == name and not v["ok"]]
        msgs = [f"{v['figure']} = {v['value']:.4g} > {v['limit']:.4g} (baseline "
                f"{v['baseline']:.4g})" if v["value"] is not None else v["note"] for v in bad]
        rows.append({"name": name, "status": "failed" if bad else "passed",
                     "message": "; ".join(msgs), "violations": msgs,
                     "duration_s": r["duration_s"], "figures": r["figures"]})
    return batch.junit_xml(rows, "regression_gate")


def main(argv=None, navigate=None) -> int:
    """Run the gate; navigate: the engine given to batch.run_case (None = the real one)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--manifest", default=str(DEFAULT_MANIFEST))
    p.add_argument("--baseline", default=str(DEFAULT_BASELINE))
    p.add_argument("-o", "--output", default=None, metavar="OUTDIR",
                   help="batch output folder (default: a new temporary folder)")
    p.add_argument("-j", "--jobs", type=int, default=None)
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.add_argument("--update-baseline", action="store_true",
                   help="rewrite the baseline from this run instead of comparing")
    args = p.parse_args(argv)
    try:
        baseline_path = Path(args.baseline)
        baseline = None
        if not args.update_baseline:
            try:
                baseline = json.loads(baseline_path.read_text())["cases"]
            except FileNotFoundError:
                raise InputError(f"{baseline_path}: no baseline; generate it with "
                                 "--update-baseline") from None
            except (ValueError, KeyError, TypeError) as exc:
                raise InputError(f"{baseline_path}: not a baseline file ({exc})") from None
        outdir = Path(args.output or tempfile.mkdtemp(prefix="ins-gnss-regression-"))
        summary = batch.run_batch(args.manifest, outdir, jobs=args.jobs, quiet=args.quiet,
                                  navigate=navigate)
    except InputError as exc:
        print(f"regression_gate: error: {exc}", file=sys.stderr)
        return 2
    results = {r["name"]: r for r in summary["cases"]}
    sys.stdout.write(batch.format_results(summary["cases"]))
    if args.update_baseline:
        broken = [r for r in results.values() if r["status"] != "passed"]
        if broken:
            print(f"regression_gate: not updating the baseline: case {broken[0]['name']} "
                  f"{broken[0]['status']}: {broken[0]['message']}")
            return 1
        _write_baseline(baseline_path, results)
        print(f"regression_gate: wrote {baseline_path} ({len(results)} cases)")
        return 0
    verdicts = compare(baseline, results)
    for name in sorted(set(baseline) - set(results)):
        print(f"regression_gate: note: baseline case {name!r} is not in the manifest")
    with datafiles.atomic_output(outdir / "gate.json") as fh:
        fh.write(json.dumps({"rule": RULE, "verdicts": verdicts}, indent=2) + "\n")
    with datafiles.atomic_output(outdir / "gate_junit.xml") as fh:
        fh.write(_gate_junit(verdicts, results))
    sys.stdout.write(_table(verdicts))
    failed = [v for v in verdicts if not v["ok"]]
    print(f"regression gate: {'FAILED' if failed else 'passed'} "
          f"({len(verdicts) - len(failed)}/{len(verdicts)} comparisons within the margins; "
          f"outputs in {outdir})")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
