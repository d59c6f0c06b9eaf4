"""The README's Python block runs exactly as written, from the checkout root (issue 12/15)."""
import contextlib
import io as _io
import os
import re
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def python_block():
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Python API"):]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_python_api_block_runs_as_written():
    namespace = {}
    out = _io.StringIO()
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        with contextlib.redirect_stdout(out):
            exec(compile(python_block(), "README.md (Python API)", "exec"), namespace)
    finally:
        os.chdir(cwd)
    nav, gnss = namespace["nav"], namespace["gnss"]
    assert "nav.time" in python_block() and len(out.getvalue().splitlines()) == 2
    # it navigated the whole log, every fix applied, and ends where the last fix says
    assert nav.time == namespace["imu"].time[-1]
    pushed = np.sum((gnss.time > 1.0) & (gnss.time <= nav.time - 0.1))     # 0.1 s late
    assert len([u for u in nav.updates if u.kind == "gnss_position"]) == pushed >= 97
    lat, lon, h = nav.position
    north = np.radians(lat - gnss.lat[-1]) * 6.37e6
    east = np.radians(lon - gnss.lon[-1]) * 6.37e6 * np.cos(np.radians(lat))
    assert np.hypot(north, east) < 15.0          # < 1 s of driving at 12 m/s from the last fix
