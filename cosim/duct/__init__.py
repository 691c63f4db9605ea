"""The duct-cleaning application: the paper's scenario built from the blocks, its presets, the
metrics its claims are judged by, the figures and the main job (``cosim run duct-cleaning``).

The co-simulation master (:mod:`cosim`) does not import this package: ``import cosim`` loads
the master only. This application runs on the compiled engine by default, so its scenarios
(:mod:`cosim.duct.scenarios`) import :mod:`fmu`, which registers it (``engine='compiled'``)
with the master. The names below are imported on first use (as :mod:`cosim`'s are), so the
process drawing a figure imports :mod:`cosim.duct.report` without the scenario's blocks.
"""
from cosim.exports import lazy_exports

#: each public name, by the module that defines it
_HOMES = {"DEFAULT_PRESET": ".presets", "DURATION": ".presets", "PRESETS": ".presets",
          "STEP": ".presets", "TRANSIENT": ".presets",
          "RECORD": ".scenarios", "duct_cleaning": ".scenarios"}

__getattr__, __dir__ = lazy_exports(__name__, _HOMES)
__all__ = list(_HOMES)
