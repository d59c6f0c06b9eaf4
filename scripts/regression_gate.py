#!/usr/bin/env python3
"""Accuracy regression gate: run data/regression/manifest.toml, compare with baseline.json.

    python scripts/regression_gate.py [-o OUTDIR] [--jobs N]        # CI: exit 1 on regression
    python scripts/regression_gate.py --update-baseline             # after an intended change

The rule, the margins and the outputs: ins_gnss/regression_gate.py (its docstring; --help).
"""
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:                    # run from a checkout without installing
    sys.path.insert(0, str(REPO))

from ins_gnss.regression_gate import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
