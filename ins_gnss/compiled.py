"""The optional compiled kernels, and the switch that turns them off.

setup.py builds one C extension when a compiler is available: `_navkernels` (strapdown
mechanization, covariance discretization of a chunk, conversion of solution rows to user
frames). It computes what a Python function of the package computes (the tests compare the two
to rounding), so a missing extension costs speed, not results. Set the environment variable
INS_GNSS_NO_COMPILED=1 to run the Python code even where the extension is built.
"""
from __future__ import annotations

import importlib
import os

DISABLED = os.environ.get("INS_GNSS_NO_COMPILED", "").strip() not in ("", "0")


def load(name: str):
    """The extension module ins_gnss.<name>, or None if it is not built or is disabled."""
    if DISABLED:
        return None
    try:
        return importlib.import_module(f"ins_gnss.{name}")
    except ImportError:
        return None


def status() -> dict[str, bool]:
    """{extension name: in use} for the benchmark and the README's figures."""
    return {name: load(name) is not None for name in ("_navkernels",)}
