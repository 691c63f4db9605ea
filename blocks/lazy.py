"""Modules imported on first use: ``sp = lazy("sympy")`` binds a name whose first attribute
access imports SymPy, so a process that finds its equations in the disk cache
(:mod:`blocks.cache`) never pays for importing it (about 0.3 s).

The proxy is not a module object (the cache's walk over a module's globals,
:func:`blocks.cache.source_files`, skips it, and ``'sympy' in sys.modules`` stays False until
something is used); after the import the module's names are copied onto it, so later
accesses are plain attribute reads.
"""
from __future__ import annotations

import importlib


class LazyModule:
    """Stands for the module ``name`` until one of its attributes is read."""

    __slots__ = ("_lazy_name", "__dict__")

    def __init__(self, name: str):
        object.__setattr__(self, "_lazy_name", name)

    def __getattr__(self, attr: str):  # only for names not copied yet
        if attr.startswith("__") and attr.endswith("__"):
            raise AttributeError(attr)  # copy, pickle and inspect probe these: no import
        module = importlib.import_module(self._lazy_name)
        self.__dict__.update(vars(module))
        return getattr(module, attr)  # a submodule imported later is an attribute too

    def __repr__(self) -> str:
        return f"<lazily imported module {self._lazy_name!r}>"

    def __reduce__(self):  # pickled by name, as a module is (never its copied names)
        return (lazy, (self._lazy_name,))


def lazy(name: str) -> LazyModule:
    """A stand-in for ``import name`` that imports it on first attribute access."""
    return LazyModule(name)


__all__ = ["LazyModule", "lazy"]
