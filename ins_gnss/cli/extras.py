"""The optional extras of the subcommands: a missing one is bad input (exit status 2) in one
line naming the extra to install. Called inside a subcommand's `run`, so that only the command
that needs the library imports it."""
from __future__ import annotations

import importlib

from ..errors import InputError

# import name -> (the extra of pyproject.toml that installs it, its PyPI name)
EXTRAS = {"matplotlib": ("plot", "matplotlib"), "allantools": ("allan", "allantools"),
          "distributed": ("dask", "dask[distributed]"), "plotly": ("report", "plotly"),
          "simplekml": ("export", "simplekml"), "gpxpy": ("export", "gpxpy"),
          "geojson": ("export", "geojson"), "pygeomag": ("magnetometer", "pygeomag")}


def install_hint(module: str) -> str:
    """'pip install "ins_gnss[EXTRA]"' for the import name `module` (EXTRAS)."""
    return f'pip install "ins_gnss[{EXTRAS[module][0]}]"'


def require(module: str, what: str):
    """Import `module` (a key of EXTRAS) and return it, or raise InputError "<what> needs
    <package> (an optional extra): pip install "ins_gnss[<extra>]"". `what` names the
    command (and option) that needs it, e.g. "ins-gnss plot"."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise InputError(f"{what} needs {EXTRAS[module][1]} (an optional extra): "
                         f"{install_hint(module)}") from None
