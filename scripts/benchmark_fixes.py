#!/usr/bin/env python3
"""What a GNSS fix costs: the name the speed contract gives `scripts/benchmarks/fixes.py`, which
this runs with the same arguments (its docstring and --help: --targets, --instructions,
--pieces).

    python scripts/benchmark_fixes.py --targets [--repeat 5]
"""
import runpy
import sys
from pathlib import Path

if __name__ == "__main__":
    target = Path(__file__).resolve().parent / "benchmarks" / "fixes.py"
    sys.argv[0] = str(target)
    runpy.run_path(str(target), run_name="__main__")
