"""The simulator: world (truth), dynamics, sensors, network, engine and metrics."""

from .engine import EngineSpec, RunResult, SimulationError, run
from .world import World, WorldParams

__all__ = ["EngineSpec", "RunResult", "SimulationError", "World", "WorldParams", "run"]
