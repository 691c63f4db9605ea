"""A package's public names imported on first use (PEP 562), each from the module that
defines it: ``__getattr__, __dir__ = lazy_exports(__name__, {"System": ".system", ...})`` in
the package's ``__init__``. ``import cosim`` (or ``fmu``, ``cosim.duct``) then loads nothing
but the package itself, so a command can start work before numpy and the rest are imported
(the main job forks the process drawing its figure first, :mod:`cosim.forked`)."""
from __future__ import annotations

import importlib
import sys
from typing import Callable, Mapping


def lazy_exports(package: str, homes: Mapping[str, str]) -> tuple[Callable, Callable]:
    """(``__getattr__``, ``__dir__``) for the package named ``package``: a name of ``homes``
    (name -> module, relative to the package) is imported from its module on first access and
    kept as the package's attribute; any other name is an AttributeError."""
    def __getattr__(name: str):
        if name not in homes:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(homes[name], package), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__():
        return sorted(set(vars(sys.modules[package])) | set(homes))

    return __getattr__, __dir__


__all__ = ["lazy_exports"]
