"""Our own CI's accuracy regression gate (scripts/regression_gate.py) on the shipped manifest:
fails when a figure is worse than data/regression/baseline.json by more than its margin."""
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_regression_gate_passes_against_the_committed_baseline(tmp_path):
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "regression_gate.py"), "-q",
                        "-o", str(tmp_path / "gate")], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    assert "regression gate: passed" in p.stdout + p.stderr
