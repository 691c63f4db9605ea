"""Co-simulation master: systems of blocks and FMUs, scheduled from their feedthrough, run from
one execution plan per system structure (cosim.plan). Imports no FMU or C code: the compiled
engine plugs in through the engine registry (docs/master.md, "Architecture").

The names below are imported on first use, by the module that defines them: ``import cosim``
alone loads nothing else, so a command can start work (the main job forks the process that
draws its figure, :mod:`cosim.forked`) before numpy and the master are imported."""
from .exports import lazy_exports

#: each public name, by the module that defines it
_HOMES = {"Clock": ".clock", "ClockError": ".clock",
          "BlockComponent": ".component", "Component": ".component",
          "LoopConvergenceError": ".engines", "register_engine": ".engines",
          "ExecutionPlan": ".plan",
          "NonFiniteError": ".results", "SimulationError": ".results",
          "plot_result": ".results", "read_csv": ".results", "read_result": ".results",
          "write_csv": ".results",
          "AlgebraicLoopError": ".schedule",
          "System": ".system", "WiringError": ".system",
          "sweep": ".sweeps"}  # parameter sweeps, Monte Carlo

__getattr__, __dir__ = lazy_exports(__name__, _HOMES)
__all__ = list(_HOMES)
