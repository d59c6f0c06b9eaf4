"""SIGTERM raised like KeyboardInterrupt, for the command line and the batch cases: on the way
out every temporary output and the smoother's epoch log are removed (outputs.OutputSet)."""
from __future__ import annotations

import contextlib
import signal


class Terminated(BaseException):
    """SIGTERM, raised like KeyboardInterrupt so that every temporary output and the smoother's
    epoch log are removed on the way out (a BaseException: no `except Exception` stops it)."""


def _terminate(signum, frame):
    raise Terminated


@contextlib.contextmanager
def sigterm_raises():
    """Inside the block SIGTERM raises Terminated; the previous handler is put back after it.
    Outside the main thread (a Dask worker's thread) signals cannot be handled: SIGTERM is left
    alone."""
    try:
        previous, installed = signal.signal(signal.SIGTERM, _terminate), True
    except ValueError:                   # not the main thread: leave SIGTERM alone
        previous, installed = None, False
    try:
        yield
    finally:
        if installed:
            signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)
