"""Experiment scenarios (TOML, validated on load); see :mod:`anchorcov.experiments.config`.

The names below load on first use (PEP 562), as the top-level package's do: a scenario is read
and validated (``anchorcov show``, a robot process) without importing the simulator, its
compiled kernels and SciPy, which ``simulate`` and the runner need.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .. import _lazy

_CONFIG = (
    "Anchor",
    "Boundary",
    "ConfigError",
    "Convergence",
    "Density",
    "Metrics",
    "Network",
    "Robots",
    "Scenario",
    "Sensors",
    "SweepPoint",
    "Workspace",
    "list_scenarios",
    "load_scenario",
    "parse_override",
    "scenario_from_dict",
    "scenario_hash",
    "scenario_to_dict",
    "sweep_points",
)
_RUNNER = ("METHODS", "build_density", "preflight", "simulate", "trial_start")
# Where each public name lives: its module, relative to this package.
_HOMES = {**dict.fromkeys(_CONFIG, ".config"), **dict.fromkeys(_RUNNER, ".runner")}

__all__ = [
    "METHODS",
    "Anchor",
    "Boundary",
    "ConfigError",
    "Convergence",
    "Density",
    "Metrics",
    "Network",
    "Robots",
    "Scenario",
    "Sensors",
    "SweepPoint",
    "Workspace",
    "build_density",
    "list_scenarios",
    "load_scenario",
    "parse_override",
    "preflight",
    "scenario_from_dict",
    "scenario_hash",
    "scenario_to_dict",
    "simulate",
    "sweep_points",
    "trial_start",
]

if TYPE_CHECKING:
    from .config import (
        Anchor,
        Boundary,
        ConfigError,
        Convergence,
        Density,
        Metrics,
        Network,
        Robots,
        Scenario,
        Sensors,
        SweepPoint,
        Workspace,
        list_scenarios,
        load_scenario,
        parse_override,
        scenario_from_dict,
        scenario_hash,
        scenario_to_dict,
        sweep_points,
    )
    from .runner import METHODS, build_density, preflight, simulate, trial_start


__getattr__, __dir__ = _lazy.exports(__name__, _HOMES, globals())
