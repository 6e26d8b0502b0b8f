"""Experiment scenarios: TOML files validated into frozen pydantic models.

A scenario fixes everything a run depends on: the workspace (r*, θ*) around the anchor, the
robots and their dynamics, sensor noise, the boundary-consensus protocol, the communication
graph, the importance density φ, the convergence test and the metric settings (see NOTES.md
beside the paper for the meaning of every quantity). Scenarios ship as TOML files in the
``scenarios/`` folder of this package and are loaded by name (``"small"``) or by path.

Every problem found while loading is reported as one :class:`ConfigError` whose message is one
line, ``"<source>: <dotted.key>: <what is wrong>; allowed: <what is allowed>"``, so that a
command-line user sees at once which key of which file (or which ``--set`` override) to fix.

Scalars are validated strictly (TOML already types its values, so ``count = "4"`` is a mistake,
not a number), floats must be finite, and cross-field rules (list lengths against
``robots.count``, positive-definite covariances, a disk graph needs a range, …) are checked on
load. Connectivity of a disk graph depends on positions and is left to the engine.

Beside the physical tables a scenario names the ``methods`` it compares, optional ``[plot]``
settings for its figures, and an optional ``[sweep]`` table, the parameter grid of an experiment
as data: quoted dotted keys (the keys ``--set`` takes) mapped to non-empty lists of values,

    [sweep]
    "robots.count" = [5, 10, 20]
    "sensors.anchor_sigma" = [0.0, 0.25]

The grid is the cartesian product in the order the keys appear (the first key varies slowest).
:func:`sweep_points` expands it; each point is the resolved scenario with that point's values
applied exactly like ``--set`` overrides and re-validated as a whole, so a sweep is type-checked
the same way and every point is checked on load. Values are applied to the *resolved* scenario:
a default derived from another key (``boundary.radius_min`` = 0.1 r*) keeps its base value, so
sweep it too when it should follow.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import re
import tomllib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_serializer,
    field_validator,
    model_validator,
)

from .._files import read_regular
from ..geometry.density import covariance_problem
from ..limits import (
    MAX_RESTARTS,
    MAX_ROBOTS,
    MAX_SEED,
    MAX_STEPS,
    MAX_SWEEP_POINTS,
    MAX_TRIALS,
)

__all__ = [
    "DEFAULT_METHODS",
    "Anchor",
    "Boundary",
    "ConfigError",
    "Convergence",
    "Density",
    "Method",
    "Metrics",
    "Network",
    "Plot",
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
]


class ConfigError(ValueError):
    """An invalid scenario: ``"<source>: <dotted.key>: <what is wrong>; allowed: <allowed>"``.

    The parts are also kept as attributes (``source``, ``key``, ``problem``, ``allowed``) for
    callers that want to format them differently.
    """

    def __init__(self, source: str, key: str, problem: str, allowed: str) -> None:
        self.source, self.key, self.problem, self.allowed = source, key, problem, allowed
        text = f"{source}: {key}: {problem}; allowed: {allowed}"
        # Callers print this as one line (log files, CLI); never let a value break it.
        super().__init__(text.replace("\r", " ").replace("\n", " "))


class _Problem(ValueError):
    """A cross-field rule broken inside a validator, with the offending key relative to the model.

    Pydantic keeps the raised exception in the error's context, so the converter can put the key
    and the allowed values into the :class:`ConfigError` instead of pydantic's generic text.
    """

    def __init__(self, key: str, problem: str, allowed: str) -> None:
        self.key, self.problem, self.allowed = key, problem, allowed
        super().__init__(f"{key}: {problem}; allowed: {allowed}")


# --- value types -------------------------------------------------------------------------------
# Strict: TOML values are already typed, so a string or a bool where a number belongs is an error
# rather than something to coerce. Integers are still accepted for floats (``radius = 1``).
Float = Annotated[float, Field(strict=True, allow_inf_nan=False)]
PositiveFloat = Annotated[Float, Field(gt=0)]
NonNegFloat = Annotated[Float, Field(ge=0)]
Int = Annotated[int, Field(strict=True)]
Bool = Annotated[bool, Field(strict=True)]
Str = Annotated[str, Field(strict=True)]
# Physical bounds: a scenario is metres and seconds on robots, so absurd magnitudes are typos.
# They also keep every derived quantity (σ², 1/σ², r²) far from floating-point overflow.
MAX_LENGTH = 1e6
Coordinate = Annotated[Float, Field(ge=-MAX_LENGTH, le=MAX_LENGTH)]
Length = Annotated[Float, Field(gt=0, le=MAX_LENGTH)]
Sigma = Annotated[Float, Field(ge=0, le=1e3)]
Point = tuple[Coordinate, Coordinate]
Matrix2 = tuple[tuple[Float, Float], tuple[Float, Float]]

_FROZEN = ConfigDict(extra="forbid", frozen=True)


def _fmt(value: object) -> str:
    """Short repr of a value for messages (a long list must not swamp the line)."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


class Workspace(BaseModel):
    """The nominal workspace: a square of half-width r* about the anchor, rotated by θ* (§4)."""

    model_config = _FROZEN

    radius: Length = Field(description="r*, m: half-width of the square (side 2 r*)")
    angle_deg: Float = Field(description="θ*, degrees, in the common heading reference")

    @property
    def angle(self) -> float:
        """θ* in radians."""
        return math.radians(self.angle_deg)


class Anchor(BaseModel):
    """The anchor (access point, landmark, target) in the global frame, static or moving."""

    model_config = _FROZEN

    position: Point = Field(default=(0.0, 0.0), description="start position, global frame, m")
    waypoints: tuple[Point, ...] = Field(
        default=(), description="path after position, in order; the anchor stops at the last"
    )
    speed: NonNegFloat = Field(default=0.0, description="m/s along the waypoint path")

    @model_validator(mode="after")
    def _moving_needs_speed(self) -> Anchor:
        if self.waypoints and self.speed <= 0:
            raise _Problem(
                "speed",
                f"is {self.speed!r} but waypoints are given",
                "a speed > 0 m/s when waypoints is non-empty",
            )
        return self

    @property
    def is_static(self) -> bool:
        """True when the anchor never moves (no waypoints)."""
        return not self.waypoints

    @property
    def path(self) -> np.ndarray:
        """``(1 + len(waypoints), 2)`` polyline: ``position`` then the waypoints."""
        return np.array((self.position, *self.waypoints), dtype=np.float64)


class Robots(BaseModel):
    """The team: size, initial poses, dynamics and the Lloyd gain."""

    model_config = _FROZEN

    count: Annotated[Int, Field(ge=1, le=MAX_ROBOTS)]
    positions: tuple[Point, ...] = Field(
        default=(), description="global frame, m; empty: uniform in the nominal workspace"
    )
    headings_deg: tuple[Float, ...] = Field(default=(), description="empty: uniform random")
    dynamics: Literal["single_integrator", "unicycle"]
    max_speed: PositiveFloat = Field(description="m/s; commands are saturated to it")
    gain: PositiveFloat = Field(description="k in ṗ = k (C − p) (NOTES §5)")
    max_turn_rate_deg: PositiveFloat = Field(default=180.0, description="deg/s, unicycle only")
    lookahead: PositiveFloat = Field(
        default=0.05, description="m, near-identity projection distance, unicycle only"
    )

    @model_validator(mode="after")
    def _lengths_match_count(self) -> Robots:
        for key in ("positions", "headings_deg"):
            n = len(getattr(self, key))
            if n not in (0, self.count):
                raise _Problem(
                    key,
                    f"has {n} entries but robots.count is {self.count}",
                    f"exactly {self.count} entries (one per robot) or an empty list",
                )
        return self

    @property
    def initial_positions(self) -> np.ndarray | None:
        """``(count, 2)`` given start positions, or None when they are to be drawn."""
        return np.array(self.positions, dtype=np.float64) if self.positions else None

    @property
    def initial_headings(self) -> np.ndarray | None:
        """``(count,)`` given start headings in radians, or None when they are to be drawn."""
        if not self.headings_deg:
            return None
        return np.radians(np.array(self.headings_deg, dtype=np.float64))

    @property
    def max_turn_rate(self) -> float:
        """Unicycle turn-rate limit in rad/s."""
        return math.radians(self.max_turn_rate_deg)


class Sensors(BaseModel):
    """Noise of the anchor observations, of the heading reference and of odometry."""

    model_config = _FROZEN

    anchor_sigma: Sigma | tuple[Sigma, ...] = Field(
        description="σ_AP, m per axis, re-drawn each step: one value for all or one per robot"
    )
    heading_sigma_deg: NonNegFloat = Field(
        default=0.0, description="deg; 0 = exact known initial headings (NOTES §3)"
    )
    heading_reference: Literal["compass", "initial"] = Field(
        default="compass",
        description=(
            "how a robot knows its heading in the common reference (NOTES §3): 'compass' reads it "
            "every step with fresh noise; 'initial' is told its initial heading once (with one "
            "draw of noise) at the command station and follows it by odometry"
        ),
    )
    odometry_drift: NonNegFloat = Field(
        default=0.0, description="std of the odometry random walk, m per sqrt(s)"
    )

    def anchor_sigmas(self, count: int) -> np.ndarray:
        """Per-robot σ_AP as a ``(count,)`` array (a scalar is shared by every robot)."""
        if isinstance(self.anchor_sigma, tuple):
            if len(self.anchor_sigma) != count:
                raise ValueError(
                    f"sensors.anchor_sigma has {len(self.anchor_sigma)} entries, not {count}"
                )
            return np.array(self.anchor_sigma, dtype=np.float64)
        return np.full(count, float(self.anchor_sigma))

    @property
    def heading_sigma(self) -> float:
        """Heading noise in radians."""
        return math.radians(self.heading_sigma_deg)


class Boundary(BaseModel):
    """Initial boundary proposals b_i = (r_i, θ_i) and the consensus that reconciles them (§1–2).

    Radius proposals are drawn from N(r*, radius_sigma²) *truncated* to ``[radius_min, ∞)``: a
    draw below ``radius_min`` is re-drawn. The paper's plain normal can give a negative or
    vanishing radius (NOTES, experiment table), which is no workspace at all; the default
    ``radius_min = 0.1 r*`` keeps every proposal a usable square. The truncation raises the
    proposals' mean above r* when radius_sigma is comparable to r* (for the paper's small case,
    N(1, 1) truncated at 0.1 re-draws about 18 % of draws and has mean ≈ 1.33), so the
    consensus value is biased upwards there. ``radius_min`` may not exceed r*, so at least half
    of the normal's mass is kept and the re-drawing always terminates quickly.
    """

    model_config = _FROZEN

    radius_sigma: Sigma = Field(description="m: r_i ~ N(r*, radius_sigma²), truncated")
    angle_sigma_deg: NonNegFloat = Field(description="deg: θ_i ~ N(θ*, angle_sigma_deg²)")
    consensus: Literal["linear", "ratio", "flooding", "literal"] = "linear"
    alpha: Annotated[Float, Field(gt=0, le=1)] = Field(
        default=0.5, description="consensus step size; 1 is allowed only for 'literal'"
    )
    tolerance: PositiveFloat = Field(default=1e-6, description="stop when disagreement ≤ this")
    # A message's round field is a uint16.
    max_rounds: Annotated[Int, Field(ge=1, le=65535)] = 1000
    radius_min: PositiveFloat | None = Field(
        default=None, description="m, truncation of the radius proposals; None: 0.1 × r*"
    )

    @model_validator(mode="after")
    def _alpha_below_one(self) -> Boundary:
        # With α = 1 the conserving linear update can overshoot (α · Σ_j w_j < 1 is needed,
        # NOTES §1); only the paper's literal form is kept runnable at its stated bound α ≤ 1.
        if self.alpha >= 1 and self.consensus != "literal":
            raise _Problem(
                "alpha",
                f"is {self.alpha!r} with consensus {self.consensus!r}",
                '0 < alpha < 1 (alpha = 1 only with consensus = "literal")',
            )
        return self

    @property
    def angle_sigma(self) -> float:
        """Orientation-proposal spread in radians."""
        return math.radians(self.angle_sigma_deg)

    def radius_floor(self, radius: float) -> float:
        """The truncation point of the radius proposals for a nominal r* = ``radius``."""
        return self.radius_min if self.radius_min is not None else 0.1 * radius

    def sample_radius_proposals(
        self, radius: float, count: int, rng: np.random.Generator
    ) -> np.ndarray:
        """``count`` draws of N(radius, radius_sigma²) truncated to ``[radius_floor, ∞)``."""
        floor = self.radius_floor(radius)
        if floor > radius:
            raise ValueError(f"radius_min {floor!r} exceeds the nominal radius {radius!r}")
        out = rng.normal(radius, self.radius_sigma, count)
        low = out < floor
        while low.any():
            out[low] = rng.normal(radius, self.radius_sigma, int(low.sum()))
            low = out < floor
        return out

    def sample_angle_proposals(
        self, angle: float, count: int, rng: np.random.Generator
    ) -> np.ndarray:
        """``count`` draws of N(angle, angle_sigma²), radians in and out."""
        return rng.normal(angle, self.angle_sigma, count)


class Network(BaseModel):
    """The communication graph of the consensus and its message losses."""

    model_config = _FROZEN

    graph: Literal["complete", "ring", "line", "disk"]
    range: Length | None = Field(
        default=None, description="m, disk graph only (ignored by the other graphs)"
    )
    drop: Annotated[Float, Field(ge=0, le=1)] = Field(
        default=0.0, description="probability that a message is lost"
    )
    max_age: Annotated[Int, Field(ge=0, le=10**6)] = Field(
        default=50,
        description="steps: oldest relayed position a robot still partitions against (positions "
        "of non-neighbours travel one hop per step, so keep it above the graph's diameter)",
    )

    @model_validator(mode="after")
    def _disk_needs_range(self) -> Network:
        if self.graph == "disk" and self.range is None:
            raise _Problem(
                "range",
                'is missing but graph is "disk"',
                'a communication range > 0 m whenever graph = "disk"',
            )
        return self


# Which density kinds read which keys; any other kind must leave the key out.
_DENSITY_KEYS: dict[str, tuple[str, ...]] = {
    "means": ("gaussian_mixture", "moving_gaussian"),
    "covs": ("gaussian_mixture", "moving_gaussian"),
    "weights": ("gaussian_mixture", "moving_gaussian"),
    "grid": ("grid",),
    "extent": ("grid",),
}


class Density(BaseModel):
    """The importance density φ in the global frame (cost and controllers use it, NOTES §6).

    * ``uniform``: φ ≡ 1; carries no other key.
    * ``gaussian_mixture``: Σ_k w_k N(q; means[k], covs[k]).
    * ``moving_gaussian``: the same, moving rigidly at ``velocity`` (means[k] + v t), or with its
      first mean travelling through ``path`` at ``speed``.
    * ``grid``: piecewise constant; ``grid[row][col]`` covers
      ``x ∈ [xmin + col·dx, xmin + (col+1)·dx)``, ``y ∈ [ymin + row·dy, ymin + (row+1)·dy)`` of
      ``extent = [xmin, xmax, ymin, ymax]``, zero outside.

    Keys that the chosen kind would ignore are rejected, so a typo in ``kind`` cannot silently
    turn a mixture into a uniform density.
    """

    model_config = _FROZEN

    kind: Literal["uniform", "gaussian_mixture", "moving_gaussian", "grid"]
    means: tuple[Point, ...] = Field(default=(), description="component means, global frame, m")
    covs: tuple[Matrix2, ...] = Field(default=(), description="2×2 SPD covariances, m²")
    weights: tuple[NonNegFloat, ...] = Field(default=(), description="≥ 0, sum > 0")
    velocity: Point | None = Field(default=None, description="m/s, moving_gaussian only")
    path: tuple[Point, ...] = Field(
        default=(),
        description="moving_gaussian only: waypoints the first mean moves through (the mixture "
        "moves rigidly with it), instead of a constant velocity",
    )
    speed: NonNegFloat | None = Field(
        default=None, description="m/s along `path`, moving_gaussian with a path only"
    )
    grid: tuple[tuple[NonNegFloat, ...], ...] = Field(default=(), description="grid only")
    extent: tuple[Float, Float, Float, Float] | None = Field(
        default=None, description="[xmin, xmax, ymin, ymax], m, grid only"
    )

    @model_validator(mode="after")
    def _kind_rules(self) -> Density:
        mixture = self.kind in ("gaussian_mixture", "moving_gaussian")
        for key, users in _DENSITY_KEYS.items():
            wanted = self.kind in users
            value = getattr(self, key)
            given = value is not None and value != ()
            if given and not wanted:
                kinds = " or ".join(repr(k) for k in users)
                raise _Problem(
                    key,
                    f"is set but kind {self.kind!r} does not use it",
                    f"no {key} here ({key} is used only by kind {kinds})",
                )
            if wanted and not given:
                raise _Problem(
                    key,
                    f"is missing for kind {self.kind!r}",
                    f"a non-empty {key} whenever kind = {self.kind!r}",
                )
        if self.kind != "moving_gaussian":
            for key in ("velocity", "path", "speed"):
                value = getattr(self, key)
                if value is not None and value != ():
                    raise _Problem(
                        key,
                        f"is set but kind {self.kind!r} does not use it",
                        f"no {key} here ({key} is used only by kind 'moving_gaussian')",
                    )
        else:
            self._check_motion()
        if mixture:
            self._check_mixture()
        if self.kind == "grid":
            self._check_grid()
        return self

    def _check_motion(self) -> None:
        if self.velocity is None and not self.path:
            raise _Problem(
                "velocity",
                "is missing for kind 'moving_gaussian' (and no path)",
                "either velocity = [vx, vy] or path = [[x, y], ...] with speed > 0",
            )
        if self.velocity is not None and self.path:
            raise _Problem(
                "velocity",
                "and path are both set; a source moves one way",
                "either velocity = [vx, vy] or path = [[x, y], ...] with speed > 0",
            )
        if self.path and not (self.speed is not None and self.speed > 0):
            raise _Problem(
                "speed",
                "is missing or 0 for a moving_gaussian with a path",
                "speed > 0 (m/s along the path)",
            )
        if not self.path and self.speed is not None:
            raise _Problem(
                "speed", "is set but the density moves by velocity", "speed only together with path"
            )

    def _check_mixture(self) -> None:
        k = len(self.means)
        for key in ("covs", "weights"):
            n = len(getattr(self, key))
            if n != k:
                raise _Problem(
                    key, f"has {n} entries but means has {k}", f"exactly {k} entries, one per mean"
                )
        for i, cov in enumerate(self.covs):
            problem = covariance_problem(cov)
            if problem is not None:
                raise _Problem(
                    f"covs[{i}]",
                    problem,
                    "a symmetric [[a, b], [b, c]] with a > 0 and a·c − b² > 0",
                )
        if not sum(self.weights) > 0:
            raise _Problem("weights", "sum to 0", "weights ≥ 0 with a positive sum")

    def _check_grid(self) -> None:
        widths = {len(row) for row in self.grid}
        if len(widths) != 1 or 0 in widths:
            raise _Problem(
                "grid",
                f"rows have lengths {sorted(widths)}",
                "a rectangular 2-D list with non-empty rows",
            )
        if not sum(map(sum, self.grid)) > 0:
            raise _Problem("grid", "is zero everywhere", "values ≥ 0 with a positive sum")
        assert self.extent is not None  # guaranteed by the kind rules above
        xmin, xmax, ymin, ymax = self.extent
        if not (xmin < xmax and ymin < ymax):
            raise _Problem(
                "extent",
                f"is {list(self.extent)!r}",
                "[xmin, xmax, ymin, ymax] with xmin < xmax and ymin < ymax",
            )

    @property
    def is_static(self) -> bool:
        """False only for a moving_gaussian with a non-zero velocity or a path."""
        if self.kind != "moving_gaussian":
            return True
        return not self.path and self.velocity in (None, (0.0, 0.0))

    @property
    def means_array(self) -> np.ndarray:
        """``(K, 2)`` means at t = 0 (empty for uniform and grid)."""
        return np.array(self.means, dtype=np.float64).reshape(-1, 2)

    @property
    def covs_array(self) -> np.ndarray:
        """``(K, 2, 2)`` covariances."""
        return np.array(self.covs, dtype=np.float64).reshape(-1, 2, 2)

    @property
    def weights_array(self) -> np.ndarray:
        """``(K,)`` weights normalised to sum 1 (the CVT does not depend on the scale of φ)."""
        w = np.array(self.weights, dtype=np.float64)
        return w / w.sum() if w.size else w

    @property
    def velocity_array(self) -> np.ndarray:
        """``(2,)`` velocity of the means, zeros when the density is static."""
        return np.array(self.velocity if self.velocity is not None else (0.0, 0.0))

    @property
    def grid_array(self) -> np.ndarray:
        """``(rows, cols)`` raster values (empty unless kind is grid)."""
        return np.array(self.grid, dtype=np.float64)


class Convergence(BaseModel):
    """When the team counts as converged."""

    model_config = _FROZEN

    epsilon: PositiveFloat = Field(description="m: converged when ‖C_i − p_i‖ ≤ ε for every i")
    stop: Bool = Field(default=False, description="end the run at convergence")


class Metrics(BaseModel):
    """Settings of the cost/regret evaluation."""

    model_config = _FROZEN

    restarts: Annotated[Int, Field(ge=0, le=MAX_RESTARTS)] = Field(
        description="K random restarts of global CVT to estimate H* (NOTES §7)"
    )
    workspace: Literal["nominal", "agreed"] = Field(
        default="nominal",
        description=(
            "the workspace truth is measured on and CVT covers: 'nominal' is (r*, θ*); 'agreed' "
            "is the inverse-variance weighted mean of the trial's proposals, the boundary exact "
            "consensus reaches, which isolates localisation from boundary estimation"
        ),
    )


class Plot(BaseModel):
    """What the figures of an experiment show (the simulation ignores this table)."""

    model_config = _FROZEN

    frames: tuple[Annotated[Int, Field(ge=0)], ...] = Field(
        default=(),
        description="state indices t (0 … steps) of frame-sequence figures, strictly increasing",
    )
    own_frame_robots: tuple[Annotated[Int, Field(ge=0)], ...] = Field(
        default=(), description="robot ids (0 … count − 1) whose own-frame partitions are drawn"
    )
    trials_shown: Annotated[Int, Field(ge=1)] = Field(
        default=1, description="trials drawn in per-trial figures (1 … trials)"
    )

    @model_validator(mode="after")
    def _orderly(self) -> Plot:
        for i in range(1, len(self.frames)):
            if self.frames[i] <= self.frames[i - 1]:
                raise _Problem(
                    f"frames[{i}]",
                    f"is {self.frames[i]} after {self.frames[i - 1]}",
                    "strictly increasing state indices",
                )
        seen: set[int] = set()
        for i, robot in enumerate(self.own_frame_robots):
            if robot in seen:
                raise _Problem(
                    f"own_frame_robots[{i}]", f"repeats robot {robot}", "distinct robot ids"
                )
            seen.add(robot)
        return self


# The methods an experiment can compare (the runner's METHODS; see runner.py).
Method = Literal["cvt", "aoc", "aoc-nc"]
DEFAULT_METHODS: tuple[Method, ...] = ("cvt", "aoc", "aoc-nc")
_METHODS_TEXT = ", ".join(json.dumps(m) for m in DEFAULT_METHODS)

# Keys a sweep may not vary: the identity of the scenario, what it compares, the grid itself.
_UNSWEPT = ("name", "methods", "sweep")


def _freeze(value: object) -> object:
    """Lists (TOML arrays) to tuples, recursively, so sweep values are hashable."""
    if isinstance(value, list | tuple):
        return tuple(_freeze(v) for v in value)
    return value


def _thaw(value: object) -> object:
    """Tuples back to lists, recursively: the plain TOML/JSON form of a sweep value."""
    if isinstance(value, tuple):
        return [_thaw(v) for v in value]
    return value


def _value_text(value: object) -> str:
    """A sweep value as TOML/``--set`` text: ``5``, ``0.25``, ``true``, ``"ring"``, ``[1, 2]``."""
    return json.dumps(_thaw(value), ensure_ascii=False, default=str)


class Scenario(BaseModel):
    """A complete experiment: run length, randomness and every sub-table.

    ``sweep`` holds the ``[sweep]`` table as ``((dotted key, (value, ...)), ...)`` in file order
    (lists frozen to tuples, so the scenario stays hashable); it is written back as a table.
    """

    model_config = _FROZEN

    name: Annotated[Str, Field(min_length=1)]
    description: Str = ""
    steps: Annotated[Int, Field(ge=1, le=MAX_STEPS)] = Field(description="control steps per trial")
    dt: PositiveFloat = Field(description="control period, s")
    seed: Annotated[Int, Field(ge=0, le=MAX_SEED)] = Field(
        description="root seed of every trial's streams"
    )
    trials: Annotated[Int, Field(ge=1, le=MAX_TRIALS)]
    methods: tuple[Method, ...] = Field(
        default=DEFAULT_METHODS, description="the methods the experiment compares, in order"
    )
    workspace: Workspace
    anchor: Anchor = Anchor()
    robots: Robots
    sensors: Sensors
    boundary: Boundary
    network: Network
    density: Density
    convergence: Convergence
    metrics: Metrics
    plot: Plot = Plot()
    sweep: tuple[tuple[Str, tuple[Any, ...]], ...] = Field(
        default=(), description="parameter grid: dotted key → non-empty list of values"
    )

    @field_validator("name", "description")
    @classmethod
    def _one_line(cls, value: str) -> str:
        # Names and descriptions end up in one-line listings and log headers.
        if "\n" in value or "\r" in value:
            raise _Problem("", "contains a line break", "one line of text")
        return value

    @field_validator("methods")
    @classmethod
    def _distinct_methods(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        if not value:
            raise _Problem("", "is empty", f"a non-empty list of distinct {_METHODS_TEXT}")
        for i, method in enumerate(value):
            if method in value[:i]:
                raise _Problem(
                    f"[{i}]", f"repeats {method!r}", f"a non-empty list of distinct {_METHODS_TEXT}"
                )
        return value

    @field_validator("sweep", mode="before")
    @classmethod
    def _sweep_table(cls, value: Any) -> Any:
        # The table's shape and keys are checked here; the values are checked by validating
        # every point of the grid (``_sweep_grid``), i.e. exactly as ``--set`` overrides.
        if not isinstance(value, Mapping):
            raise _Problem(
                "",
                f"is {_fmt(value)}, not a table",
                'a [sweep] table of quoted dotted keys, e.g. "robots.count" = [5, 10]',
            )
        out: list[tuple[str, tuple[Any, ...]]] = []
        for key, values in value.items():
            out.append((key, _check_sweep_entry(key, values)))
        # Before any point is validated (each costs ~50 µs, and becomes tasks × trials).
        points = math.prod(len(values) for _, values in out)
        if points > MAX_SWEEP_POINTS:
            raise _Problem(
                "",
                f"has {points} grid points (the product of its lists' lengths)",
                f"at most {MAX_SWEEP_POINTS} points",
            )
        return tuple(out)

    @field_serializer("sweep")
    def _sweep_as_table(self, value: tuple[tuple[str, tuple[Any, ...]], ...]) -> dict[str, Any]:
        return {key: [_thaw(v) for v in values] for key, values in value}

    @model_validator(mode="before")
    @classmethod
    def _resolve_radius_min(cls, data: Any) -> Any:
        # radius_min defaults to a fraction of another table's value, so it is filled in here;
        # the resolved dict (scenario_to_dict) then states it explicitly.
        if not isinstance(data, Mapping):
            return data
        ws, bd = data.get("workspace"), data.get("boundary")
        radius = (
            ws.radius
            if isinstance(ws, Workspace)
            else (ws.get("radius") if isinstance(ws, Mapping) else None)
        )
        ok = (
            isinstance(radius, int | float)
            and not isinstance(radius, bool)
            and math.isfinite(radius)
            and radius > 0
        )
        if not ok:
            return data
        if isinstance(bd, Mapping) and bd.get("radius_min") is None:
            return {**data, "boundary": {**bd, "radius_min": 0.1 * radius}}
        if isinstance(bd, Boundary) and bd.radius_min is None:
            return {**data, "boundary": bd.model_copy(update={"radius_min": 0.1 * radius})}
        return data

    @model_validator(mode="after")
    def _cross_table(self) -> Scenario:
        sigma = self.sensors.anchor_sigma
        if isinstance(sigma, tuple) and len(sigma) != self.robots.count:
            raise _Problem(
                "sensors.anchor_sigma",
                f"has {len(sigma)} entries but robots.count is {self.robots.count}",
                f"one value for all robots or exactly {self.robots.count} values",
            )
        if self.robots.gain * self.dt >= 2.0:
            # The Euler step p ← p + k·dt·(C − p) overshoots the centroid and diverges for
            # k·dt ≥ 2 (it oscillates but converges for 1 < k·dt < 2).
            raise _Problem(
                "robots.gain",
                f"times dt is {self.robots.gain * self.dt:g}, an unstable control step",
                "gain · dt < 2 (≤ 1 for no overshoot)",
            )
        floor = self.boundary.radius_min
        if floor is not None and floor > self.workspace.radius:
            raise _Problem(
                "boundary.radius_min",
                f"is {floor!r}, above workspace.radius {self.workspace.radius!r}",
                "0 < radius_min ≤ workspace.radius",
            )
        self._check_plot()
        return self

    def _check_plot(self) -> None:
        for i, frame in enumerate(self.plot.frames):
            if frame > self.steps:
                raise _Problem(
                    f"plot.frames[{i}]",
                    f"is {frame}, after the last state (steps is {self.steps})",
                    f"state indices 0 … {self.steps}",
                )
        for i, robot in enumerate(self.plot.own_frame_robots):
            if robot >= self.robots.count:
                raise _Problem(
                    f"plot.own_frame_robots[{i}]",
                    f"is {robot} but robots.count is {self.robots.count}",
                    f"robot ids 0 … {self.robots.count - 1}",
                )
        if self.plot.trials_shown > self.trials:
            raise _Problem(
                "plot.trials_shown",
                f"is {self.plot.trials_shown} but trials is {self.trials}",
                f"1 … {self.trials}",
            )

    @model_validator(mode="after")
    def _sweep_grid(self) -> Scenario:
        # Runs after every other rule: the base scenario is valid, so a failing point is the
        # sweep's doing. Every point is validated on load (a grid is small: points × ~50 µs).
        if self.sweep:
            base = _point_base(self)
            for index, overrides, label, picks in _grid(self):
                _point_scenario(base, index, overrides, label, picks)
        return self

    @property
    def anchor_sigmas(self) -> np.ndarray:
        """Per-robot σ_AP, ``(robots.count,)``."""
        return self.sensors.anchor_sigmas(self.robots.count)

    @property
    def duration(self) -> float:
        """Simulated time of one trial, s."""
        return self.steps * self.dt


# --- turning pydantic errors into one-line ConfigErrors ------------------------------------------


def _submodel(annotation: object) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    return None


def _table_name(prefix: str) -> str:
    return f"[{prefix}]" if prefix else "the top level"


def _keys_text(model: type[BaseModel]) -> str:
    return ", ".join(model.model_fields)


@cache
def _properties(model: type[BaseModel]) -> dict[str, Any]:
    return model.model_json_schema()["properties"]


def _schema_text(s: Mapping[str, Any]) -> str:
    """Describe a JSON-schema fragment in words (``number > 0``, ``list of [number, number]``)."""
    if "enum" in s:
        return "one of " + ", ".join(json.dumps(v) for v in s["enum"])
    if "const" in s:
        return json.dumps(s["const"])
    if "anyOf" in s:
        parts = [_schema_text(x) for x in s["anyOf"] if x.get("type") != "null"]
        return " or ".join(parts)
    kind = s.get("type")
    if kind in ("number", "integer"):
        bounds = [
            f"{op} {s[k]}"
            for k, op in (
                ("exclusiveMinimum", ">"),
                ("minimum", ">="),
                ("exclusiveMaximum", "<"),
                ("maximum", "<="),
            )
            if k in s
        ]
        return " ".join(["number" if kind == "number" else "integer", " and ".join(bounds)]).strip()
    if kind == "string":
        return "a string"
    if kind == "boolean":
        return "true or false"
    if kind == "array":
        if "prefixItems" in s:
            return "[" + ", ".join(_schema_text(x) for x in s["prefixItems"]) + "]"
        return "list of " + _schema_text(s.get("items", {}))
    return "a value of the documented type"


def _field_allowed(model: type[BaseModel], field: str, prefix: str) -> str:
    sub = _submodel(model.model_fields[field].annotation)
    if sub is not None:
        return f"a [{prefix}] table with keys {_keys_text(sub)}"
    return _schema_text(_properties(model)[field])


def _locate(loc: Sequence[int | str]) -> tuple[str, type[BaseModel], str | None]:
    """Map a pydantic location to (dotted key, owning model, field name or None if unknown).

    Indices render as ``[i]``; string segments below a leaf field are union-member tags that
    pydantic adds (``float``, ``tuple[...]``) and mean nothing to a user, so they are dropped.
    """
    model: type[BaseModel] | None = Scenario
    owner: type[BaseModel] = Scenario
    field: str | None = None
    key = ""
    for seg in loc:
        if model is not None and isinstance(seg, str):
            owner = model
            key = f"{key}.{seg}" if key else seg
            if seg in model.model_fields:
                field, model = seg, _submodel(model.model_fields[seg].annotation)
            else:
                field, model = None, None
        elif isinstance(seg, int):
            model = None
            key += f"[{seg}]"
        else:
            model = None
    return key, owner, field


def _config_error(
    source: str, err: ValidationError, attribute: Mapping[str, str] | None = None
) -> ConfigError:
    errors = err.errors(include_url=False)
    first = errors[0]
    # Within a union pydantic reports every branch; among the errors of the first error's key the
    # deepest is the informative one (for anchor_sigma = [0.1, -1] it is "[1]: >= 0", not "is
    # not a float").
    key0 = _locate(first["loc"])[0].split("[")[0]
    same = [e for e in errors if _locate(e["loc"])[0].split("[")[0] == key0]
    best = max(same, key=lambda e: len(e["loc"]))
    key, owner, field = _locate(best["loc"])
    prefix = key.rpartition(".")[0]
    etype = best["type"]
    problem_exc = (best.get("ctx") or {}).get("error")
    if isinstance(problem_exc, _Problem):
        full = ".".join(p for p in (key, problem_exc.key) if p)
        full = full.replace(".[", "[")
        key, problem, allowed = full, problem_exc.problem, problem_exc.allowed
    elif etype == "extra_forbidden":
        problem = "unknown key"
        allowed = f"keys of {_table_name(prefix)}: {_keys_text(owner)}"
    elif field is None:
        problem = f"{best['msg']} (got {_fmt(best.get('input'))})"
        allowed = f"a table with keys {_keys_text(owner)}"
    else:
        field_prefix = key.split("[")[0]
        allowed = _field_allowed(owner, field, field_prefix)
        if etype == "missing":
            # Inside a list the "missing" item is a position, not a key.
            if key.endswith("]"):
                problem = "item is missing (too few items)"
            else:
                problem = "required key is missing"
        else:
            problem = f"{best['msg']} (got {_fmt(best.get('input'))})"
    return ConfigError(_attribute_source(source, key, attribute), key, problem, allowed)


def _attribute_source(source: str, key: str, attribute: Mapping[str, str] | None) -> str:
    """Name the override responsible for a bad key, or list the overrides if none matches."""
    if not attribute:
        return source
    plain = key.split("[")[0]
    for over_key in sorted(attribute, key=len, reverse=True):
        if plain == over_key or plain.startswith(over_key + "."):
            return f"{source}, override {attribute[over_key]!r}"
    return f"{source} with overrides " + ", ".join(repr(t) for t in attribute.values())


def scenario_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Scenario:
    """Validate a plain (TOML-like or JSON) mapping; ConfigError names ``source`` on failure."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise _config_error(source, exc) from None


# --- files, names and overrides ------------------------------------------------------------------


def _scenario_files() -> dict[str, Traversable]:
    folder = resources.files(__package__).joinpath("scenarios")
    return {
        entry.name.removesuffix(".toml"): entry
        for entry in sorted(folder.iterdir(), key=lambda e: e.name)
        if entry.name.endswith(".toml") and entry.is_file()
    }


def list_scenarios() -> dict[str, str]:
    """Shipped scenario name (file stem) → its one-line ``description``."""
    out: dict[str, str] = {}
    for name, entry in _scenario_files().items():
        try:
            data = tomllib.loads(entry.read_text(encoding="utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError):
            data = {}
        description = data.get("description", "")
        out[name] = description if isinstance(description, str) else ""
    return out


_LINE = re.compile(r"line (\d+)")


def _parse_toml(text_bytes: bytes, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text_bytes.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError(
            source, "file", f"is not UTF-8 text ({exc.reason})", "a UTF-8 encoded TOML file"
        ) from None
    except tomllib.TOMLDecodeError as exc:
        found = _LINE.search(str(exc))
        # No key can be named in a file that does not parse; the line stands in for it.
        where = f"line {found.group(1)}" if found else "end of file"
        raise ConfigError(
            source, where, f"invalid TOML: {exc}", "TOML 1.0 syntax (https://toml.io)"
        ) from None


_KEY = re.compile(r"[A-Za-z0-9_-]+(\.[A-Za-z0-9_-]+)*")
# A bare word (no quotes, brackets, separators or spaces) that TOML cannot read is taken as a
# string, so ``--set network.graph=ring`` works without shell-escaped quotes.
_BARE = re.compile(r"[^\s\"'\[\]{}=,#]+")


def parse_override(text: str) -> tuple[list[str], object]:
    """Parse ``KEY=VALUE``: a dotted key and a TOML value (a bare word becomes a string).

    ``"sensors.anchor_sigma=0"`` → ``(["sensors", "anchor_sigma"], 0)``. Only the syntax is
    checked here; :func:`load_scenario` checks that the key exists and re-validates.
    """
    source = f"override {text!r}"
    key, sep, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep:
        raise ConfigError(
            source,
            key or "override",
            "has no '='",
            "KEY=VALUE with a dotted KEY such as sensors.anchor_sigma",
        )
    if not _KEY.fullmatch(key):
        raise ConfigError(
            source,
            key or "override",
            "is not a dotted key",
            "names such as robots.count, made of letters, digits, '_' and '-'",
        )
    value: object
    try:
        parsed = tomllib.loads(f"v = {raw}") if "\n" not in raw and "\r" not in raw else None
    except tomllib.TOMLDecodeError:
        parsed = None
    if parsed is not None and list(parsed) == ["v"]:
        value = parsed["v"]
    elif _BARE.fullmatch(raw):
        value = raw
    else:
        raise ConfigError(
            source,
            key,
            f"value {raw!r} is not a TOML value",
            'a TOML value: 0, 0.5, true, "text", a bare word, [[0, 0], [1, 1]]',
        )
    return key.split("."), value


def _override_target(path: Sequence[str]) -> tuple[type[BaseModel] | None, tuple[str, str, str]]:
    """Where an override key lands: (the sub-table model it names or None for a value, and
    ``("", "", "")``), or ``(None, (dotted key, problem, allowed))`` when no such key exists."""
    model: type[BaseModel] = Scenario
    for i, seg in enumerate(path):
        dotted = ".".join(path[: i + 1])
        prefix = ".".join(path[:i])
        if seg not in model.model_fields:
            return None, (
                dotted,
                "unknown key",
                f"keys of {_table_name(prefix)}: {_keys_text(model)}",
            )
        sub = _submodel(model.model_fields[seg].annotation)
        if i == len(path) - 1:
            return sub, ("", "", "")
        if sub is None:
            return None, (dotted, "is a value, not a table", f"{dotted}=VALUE")
        model = sub
    return Scenario, ("", "", "")


def _apply_override(
    data: dict[str, Any], path: list[str], value: object, text: str, file_source: str
) -> None:
    _, (bad_key, problem, allowed) = _override_target(path)
    if bad_key:
        raise ConfigError(f"override {text!r}", bad_key, problem, allowed)
    model: type[BaseModel] = Scenario
    node = data
    for i, seg in enumerate(path):
        dotted = ".".join(path[: i + 1])
        sub = _submodel(model.model_fields[seg].annotation)
        if i == len(path) - 1:
            node[seg] = value
            return
        assert sub is not None  # _override_target checked the path
        child = node.setdefault(seg, {})
        if not isinstance(child, dict):
            raise ConfigError(
                file_source,
                dotted,
                f"is {_fmt(child)}, not a table",
                f"a [{dotted}] table with keys {_keys_text(sub)}",
            )
        node, model = child, sub


def load_scenario(name_or_path: str, overrides: Sequence[str] = ()) -> Scenario:
    """Load a shipped scenario by name (``"small"``) or a ``.toml`` file, then apply overrides.

    ``overrides`` are ``KEY=VALUE`` strings (see :func:`parse_override`), applied in order to the
    raw table; the result is validated as a whole, so an override is type-checked and cross-field
    rules see its effect. Any problem raises :class:`ConfigError`.
    """
    shipped = _scenario_files()
    text = str(name_or_path)
    looks_like_path = text.endswith(".toml") or "/" in text or "\\" in text
    if not looks_like_path and text in shipped:
        entry = shipped[text]
        source = str(entry)
        raw = entry.read_bytes()
    elif looks_like_path or Path(text).exists():
        source = text
        try:
            raw = read_regular(text)
        except OSError as exc:
            raise ConfigError(
                source,
                "file",
                f"cannot be read ({exc.strerror or type(exc).__name__})",
                "a readable regular .toml file or a shipped scenario: " + ", ".join(shipped),
            ) from None
    else:
        raise ConfigError(
            text,
            "scenario",
            f"unknown scenario name {text!r}",
            ", ".join(shipped) + " or a path to a .toml file",
        )
    data = _parse_toml(raw, source)
    attribute: dict[str, str] = {}
    for item in overrides:
        path, value = parse_override(item)
        _apply_override(data, path, value, item, source)
        attribute[".".join(path)] = item
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise _config_error(source, exc, attribute) from None


# --- sweeps ------------------------------------------------------------------------------------


def _check_sweep_entry(key: object, values: object) -> tuple[Any, ...]:
    """Check one ``[sweep]`` entry's key and list shape; the values as a frozen tuple."""
    if not isinstance(key, str) or not _KEY.fullmatch(key):
        raise _Problem(
            "",
            f"has the key {_fmt(key)}, which is not a dotted key",
            'quoted dotted keys of the scenario, e.g. "robots.count" = [5, 10]',
        )
    where = f'"{key}"'
    path = key.split(".")
    if isinstance(values, Mapping):
        raise _Problem(
            where,
            "is a table (a dotted key in [sweep] must be quoted)",
            f'"{key}.KEY" = [value, ...] with the dotted key in double quotes',
        )
    if path[0] in _UNSWEPT:
        raise _Problem(
            where,
            "cannot be swept",
            "any override key except " + ", ".join(_UNSWEPT[:-1]) + " and sweep.*",
        )
    sub, (bad_key, problem, allowed) = _override_target(path)
    if bad_key and problem == "unknown key":
        raise _Problem(where, f"{bad_key} is an unknown key", allowed)
    if bad_key:  # a key below a value: "robots.count.x"
        raise _Problem(where, f"{bad_key} {problem}", f"a key naming one value, such as {bad_key}")
    if sub is not None:
        first = next(iter(sub.model_fields))
        raise _Problem(
            where,
            "names a table, not a value",
            f"a dotted key naming one value, such as {key}.{first}",
        )
    if not isinstance(values, list | tuple):
        raise _Problem(where, f"is {_fmt(values)}, not a list", f"a non-empty list of {key} values")
    if not values:
        raise _Problem(where, "is an empty list", f"a non-empty list of {key} values")
    for i, item in enumerate(values):
        if isinstance(item, Mapping):
            raise _Problem(
                f"{where}[{i}]",
                "is a table",
                "a TOML value (sweep the keys of a table one by one)",
            )
    return tuple(_freeze(v) for v in values)


Overrides = tuple[tuple[str, object], ...]


def _grid(s: Scenario) -> Iterator[tuple[int, Overrides, str, tuple[int, ...]]]:
    """(index, overrides, label, position of each value in its list) for every grid point."""
    if not s.sweep:
        yield 0, (), "base", ()
        return
    keys = [key for key, _ in s.sweep]
    lists = [list(enumerate(values)) for _, values in s.sweep]
    for index, combo in enumerate(itertools.product(*lists)):
        overrides = tuple((key, value) for key, (_, value) in zip(keys, combo, strict=True))
        label = ", ".join(f"{key}={_value_text(value)}" for key, value in overrides)
        yield index, overrides, label, tuple(pos for pos, _ in combo)


def _point_base(s: Scenario) -> dict[str, Any]:
    base = scenario_to_dict(s)
    base["sweep"] = {}
    return base


def _point_scenario(
    base: Mapping[str, Any], index: int, overrides: Overrides, label: str, picks: tuple[int, ...]
) -> Scenario:
    """Validate one grid point; a failure is a :class:`_Problem` naming the key and the point.

    A problem inside a swept key is reported at the sweep entry that gave the value
    (``sweep."robots.count"[1]``); a cross-field problem at the key the rule names.
    """
    data = copy.deepcopy(dict(base))
    for key, value in overrides:
        _apply_override(data, key.split("."), _thaw(value), f"{key}={_value_text(value)}", "")
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        inner = _config_error("", exc)
    key = inner.key
    for (swept, _), pos in zip(overrides, picks, strict=True):
        if key == swept or key.startswith((swept + ".", swept + "[")):
            key = f'sweep."{swept}"[{pos}]{key[len(swept) :]}'
            break
    raise _Problem(key, f"{inner.problem} at sweep point {index} ({label})", inner.allowed)


@dataclass(frozen=True)
class SweepPoint:
    """One point of a scenario's parameter grid.

    ``overrides`` are the point's ``(dotted key, value)`` pairs in ``[sweep]`` order (values as
    in the file, lists frozen to tuples); ``label`` is them as ``key=value, ...`` (``"base"``
    without a sweep); ``scenario`` is the validated scenario of the point, with no sweep.
    """

    index: int
    overrides: Overrides
    label: str
    scenario: Scenario


def sweep_points(s: Scenario) -> list[SweepPoint]:
    """Expand ``s.sweep`` into its grid, first key varying slowest; one ``"base"`` point (``s``
    itself) when there is no sweep. A point that does not validate raises :class:`ConfigError`
    naming the point and the key (loading already checks every point)."""
    if not s.sweep:
        return [SweepPoint(0, (), "base", s)]
    base = _point_base(s)
    out: list[SweepPoint] = []
    for index, overrides, label, picks in _grid(s):
        try:
            point = _point_scenario(base, index, overrides, label, picks)
        except _Problem as exc:
            raise ConfigError(f"scenario {s.name!r}", exc.key, exc.problem, exc.allowed) from None
        out.append(SweepPoint(index, overrides, label, point))
    return out


def scenario_to_dict(s: Scenario) -> dict[str, Any]:
    """The resolved scenario (defaults filled in) as JSON-serialisable data, in schema order.

    Absent optional values (``None``) are left out, so the result is also valid TOML content and
    :func:`scenario_from_dict` gives back an equal :class:`Scenario`.
    """
    return s.model_dump(mode="json", exclude_none=True)


def scenario_hash(s: Scenario) -> str:
    """SHA-256 (hex) of the canonical JSON of :func:`scenario_to_dict`: sorted keys, no spaces.

    The sweep enters as a list of ``[key, values]`` pairs, not a table, because its key order
    is the order of the grid points and must not be sorted away.
    """
    data = scenario_to_dict(s)
    data["sweep"] = [[key, values] for key, values in data["sweep"].items()]
    canonical = json.dumps(
        data,
        sort_keys=True,
        separators=(",", ":"),
        ensure_ascii=True,
        allow_nan=False,
    )
    return hashlib.sha256(canonical.encode("ascii")).hexdigest()
