"""The simulator: world (truth), dynamics, sensors, network, engine and metrics."""

from .engine import METHODS, RunResult, SimulationError, simulate

__all__ = ["METHODS", "RunResult", "SimulationError", "simulate"]
