"""ins_gnss: loosely coupled INS/GNSS navigation in the tangential frame (see README.md).

The public face (docs/api.md), imported on first use so that `import ins_gnss` stays cheap:

* `Navigator`, `InitialState`, `GnssObservation`: the streaming API (push and read).
* `load_config`, `read_imu`, `read_gnss`: the TOML configuration and the two input files.
* `run_files`: `ins-gnss run` as a function; `evaluate(solution, truth)`: the figures of a
  solution against a truth; `simulate(...)`: a seeded scenario. `ins_gnss.evaluate` and
  `ins_gnss.simulate` are the modules of those names, callable as their function
  (callable_module.py).

`ins_gnss.__version__` is the version of pyproject.toml: read from it in a source checkout
(the code that runs is the checkout's), else from the installed package's metadata.
"""
from __future__ import annotations

import importlib
from pathlib import Path

# public name -> the module that defines it (evaluate, simulate: the callable modules themselves)
_PUBLIC = {"Navigator": "navigator", "InitialState": "initial_state",
           "GnssObservation": "measurements.gnss", "load_config": "config", "read_imu": "datafiles",
           "read_gnss": "datafiles", "run_files": "pipeline", "evaluate": "evaluate",
           "simulate": "simulate"}
__all__ = list(_PUBLIC)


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
    if name in _PUBLIC:
        module = importlib.import_module(f"{__name__}.{_PUBLIC[name]}")
        value = module if _PUBLIC[name] == name else getattr(module, name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'ins_gnss' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC) | {"__version__"})
