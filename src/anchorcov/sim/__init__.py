"""The simulator: world (truth), dynamics, sensors, network, engine and metrics."""

from .. import _jitcache

# Before any compiled kernel is defined: the cache is keyed by the sources, and numba's
# threading layer must run before a cached kernel does (see _jitcache).
_jitcache.prepare()


from .engine import EngineSpec, RunResult, SimulationError, run
from .world import World, WorldParams

__all__ = ["EngineSpec", "RunResult", "SimulationError", "World", "WorldParams", "run"]
