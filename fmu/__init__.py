"""FMI and SSP on top of the co-simulation master: external FMUs as components
(:func:`load`), systems and blocks as standalone FMUs (:func:`export`), system structure files
(:func:`load_ssp`, :func:`save_ssp`), and the compiled engine (generated C run in-process),
which importing this package registers as ``engine='compiled'``.

The importing side (fmpy, lxml: ``load``, ``IsolatedFMU``, ``load_ssp``, ``save_ssp``) is
imported on first use of those names, so a process that only runs the compiled engine (a
warm ``cosim run duct-cleaning``) does not pay for it."""
from cosim.exports import lazy_exports

from .csource import ExportError  # noqa: E402
from .export import export  # noqa: E402  standalone FMI 2.0/3.0 co-simulation FMUs (fmu/export.py)
from .compiled import make_compiled_engine  # noqa: E402  registers engine='compiled'

#: the names imported on first use, by the module that defines them
_LAZY = {"load": ".loader",  # external FMUs as co-simulation components (fmu/importer.py)
         "IsolatedFMU": ".isolated",  # an FMU in a process of its own (load(isolate=True))
         "load_ssp": ".ssp", "save_ssp": ".ssp"}  # SSP 1.0 system structure files (fmu/ssp.py)

__getattr__, __dir__ = lazy_exports(__name__, _LAZY)

__all__ = ["load", "IsolatedFMU", "ExportError", "export", "make_compiled_engine", "load_ssp",
           "save_ssp"]
