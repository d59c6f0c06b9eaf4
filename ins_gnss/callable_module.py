"""`ins_gnss.evaluate(...)` and `ins_gnss.simulate(...)`: a module that is also its main function.

`ins_gnss.evaluate` and `ins_gnss.simulate` are modules (`from ins_gnss import evaluate` then
`evaluate.evaluate_files(...)`, `import ins_gnss.simulate as sim`), so the package cannot bind
those names to the functions: importing the module rebinds the package attribute. Instead the
module calls the function of its own name: `ins_gnss.evaluate(solution, truth)` is
`ins_gnss.evaluate.evaluate(solution, truth)`, with its signature (inspect.signature).
"""
from __future__ import annotations

import inspect
import sys
import types


class CallableModule(types.ModuleType):
    """A module whose call is its function of the same name (looked up at each call)."""

    def _function(self):
        return getattr(self, self.__name__.rpartition(".")[2])

    def __call__(self, *args, **kwargs):
        return self._function()(*args, **kwargs)

    @property
    def __signature__(self):
        return inspect.signature(self._function())


def make_callable(module_name: str) -> None:
    """Make the (imported) module `module_name` callable as its function of the same name."""
    sys.modules[module_name].__class__ = CallableModule
