"""`ins-gnss tune`: fit a config's noise figures to the log's own GNSS innovations. The
subcommand is tune.py's own (tune.add_subcommand, func=tune.run_tune_command), registered here
as its author wrote it."""
from __future__ import annotations


def add_subcommand(subparsers):
    """Register `tune` (tune.add_subcommand)."""
    from .. import tune

    return tune.add_subcommand(subparsers)
