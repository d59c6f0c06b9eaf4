"""Progress bars for the long commands (`run`, `simulate`, `plot`): tqdm, drawn on stderr only
when stderr is a terminal and the command is not quiet (-q), so pipes, logs and CI stay clean.

A bar counts units (IMU rows for `run`, steps for `simulate` and `plot`). It is drawn from the
first time its total is set or it advances, and removed when it closes, so lines the command
prints before or after it stay clean.
"""
from __future__ import annotations

import sys


class Bar:
    """A tqdm bar or, when disabled, nothing: `bar.total = n` sets the total, `bar(n)` adds n
    units, `bar.stage(text)` names what is being done, `bar.close()` removes it (idempotent).
    unit_scale: 12.0k-style counts (for rows; steps are counted as integers)."""

    def __init__(self, desc: str, unit: str = "it", total=None, quiet: bool = False,
                 stream=None, unit_scale: bool = False):
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = not quiet and bool(getattr(self.stream, "isatty", lambda: False)())
        self._options = dict(desc=desc, unit=unit, unit_scale=unit_scale, leave=False,
                             dynamic_ncols=True, mininterval=0.2, file=self.stream)
        self._total = total
        self._bar = None
        self._closed = False

    def _get(self):
        if self._bar is None and self.enabled and not self._closed:
            from tqdm import tqdm                  # only for a bar drawn (import time)
            self._bar = tqdm(total=self._total, **self._options)
        return self._bar

    @property
    def total(self):
        return self._total

    @total.setter
    def total(self, value):
        self._total = value
        bar = self._get()
        if bar is not None:
            bar.total = value
            bar.refresh()

    def __call__(self, n=1):
        bar = self._get()
        if bar is not None:
            bar.update(n)

    def stage(self, text: str) -> None:
        bar = self._get()
        if bar is not None:
            bar.set_postfix_str(text, refresh=True)

    def close(self):
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
