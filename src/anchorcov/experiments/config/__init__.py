"""Experiment scenarios: TOML files validated into frozen pydantic models.

A scenario fixes everything a run depends on: the workspace (r*, θ*) around the anchor, the
robots and their dynamics, sensor noise, the boundary-consensus protocol, the communication
graph, the importance density φ, the convergence test and the metric settings, plus the
``methods`` it compares, optional ``[plot]`` settings and an optional ``[sweep]`` grid. This
package re-exports the public names of its modules, one idea each:

- :mod:`.schema`: the value types and the model of each table (``[robots]``, ``[sensors]``, …);
- :mod:`.scenario`: :class:`Scenario` (the whole file, rules across tables) and its data forms;
- :mod:`.errors`: :class:`ConfigError`, one line ``"<source>: <dotted.key>: <what is wrong>;
  allowed: <what is allowed>"``, and the translation of pydantic's errors into it;
- :mod:`.overrides`: the ``--set KEY=VALUE`` syntax and where an override lands;
- :mod:`.sweep`: the ``[sweep]`` grid, every point validated like ``--set`` overrides;
- :mod:`.loading`: shipped scenarios by name, other ``.toml`` files by path;
- :mod:`.grid_file`: grid densities read from ``.npy``, ``.csv``, ``.png`` and ``.jpg`` files;
- :mod:`.toml_text`: a scenario written back as TOML (``anchorcov show --toml``);
- :mod:`.reference`: the key reference of docs/scenarios.md, generated from the models;
- :mod:`.template`: the commented template of ``anchorcov new``.

Every key but ``name`` has a default (the paper's small-scale experiment), so a scenario file
states its name and what differs.
"""

from . import _pyo3  # noqa: F401  (first: pydantic-core imported with the signals held)
from .errors import ConfigError
from .loading import list_scenarios, load_scenario
from .overrides import parse_override
from .scenario import (
    DEFAULT_METHODS,
    Method,
    Scenario,
    scenario_from_dict,
    scenario_hash,
    scenario_to_dict,
)
from .schema import (
    Anchor,
    Boundary,
    Convergence,
    Density,
    Estimator,
    Metrics,
    Network,
    Plot,
    Robots,
    Safety,
    Sensors,
    Workspace,
)
from .sweep import SweepPoint, sweep_points

__all__ = [
    "DEFAULT_METHODS",
    "Anchor",
    "Boundary",
    "ConfigError",
    "Convergence",
    "Density",
    "Estimator",
    "Method",
    "Metrics",
    "Network",
    "Plot",
    "Robots",
    "Safety",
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
]
