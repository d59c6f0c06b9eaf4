"""ins_gnss: loosely coupled INS/GNSS navigation in the tangential frame (see README.md).

`ins_gnss.__version__` is the version of pyproject.toml: read from it in a source checkout
(the code that runs is the checkout's), else from the installed package's metadata.
"""
from __future__ import annotations

from pathlib import Path


def _version() -> str:
    pyproject = Path(__file__).resolve().parent.parent / "pyproject.toml"
    if pyproject.is_file():
        try:
            import tomllib
        except ImportError:              # pragma: no cover - Python 3.10
            import tomli as tomllib
        try:
            project = tomllib.loads(pyproject.read_text()).get("project", {})
        except (OSError, ValueError):
            project = {}
        if project.get("name") == "ins_gnss" and "version" in project:
            return str(project["version"])
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("ins_gnss")
    except PackageNotFoundError:         # pragma: no cover - neither installed nor a checkout
        return "0+unknown"


def __getattr__(name):                   # PEP 562: computed on first use, not at import
    if name == "__version__":
        value = _version()
        globals()["__version__"] = value
        return value
    raise AttributeError(f"module 'ins_gnss' has no attribute {name!r}")
