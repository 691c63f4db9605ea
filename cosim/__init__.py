"""Co-simulation master: systems of blocks and FMUs, scheduled from their feedthrough."""
from .clock import Clock, ClockError
from .component import BlockComponent, Component
from .engines import LoopConvergenceError
from .results import NonFiniteError, SimulationError, plot_result, read_csv, write_csv
from .schedule import AlgebraicLoopError
from .system import System, WiringError
from .sweeps import sweep  # noqa: E402  (module cosim.sweeps: parameter sweeps, Monte Carlo)

__all__ = ["Clock", "ClockError", "BlockComponent", "Component", "LoopConvergenceError",
           "NonFiniteError", "SimulationError", "plot_result", "read_csv", "write_csv",
           "AlgebraicLoopError", "System", "WiringError", "sweep"]
