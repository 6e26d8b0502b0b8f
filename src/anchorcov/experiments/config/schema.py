"""The tables of a scenario: the value types and one pydantic model per TOML table.

A table is a frozen model that forbids unknown keys; scalars are strict (TOML already types its
values, so ``count = "4"`` is a mistake, not a number), floats must be finite, and a table's own
cross-field rules (list lengths against ``robots.count``, positive-definite covariances, a disk
graph needs a range, …) are validators of its model, raising :class:`_Problem` with the key.
See docs/paper-notes.md for where a quantity departs from the paper, and docs/scenarios.md
(generated from these models by :mod:`.reference`) for every key.

The tables, in the order a scenario file lists them (the whole file, its rules across tables and
its ``[sweep]`` are :mod:`.scenario`):

- :class:`Workspace` ``[workspace]``: r*, θ* of the nominal square about the anchor;
- :class:`Anchor` ``[anchor]``: where the anchor is and how it moves;
- :class:`Robots` ``[robots]``: team size, initial poses, dynamics, control gain and limits;
- :class:`Sensors` ``[sensors]``: anchor, heading and odometry noise;
- :class:`Boundary` ``[boundary]``: boundary proposals and their consensus;
- :class:`Network` ``[network]``: communication graph and message loss;
- :class:`Density` ``[density]``: the importance density φ;
- :class:`Safety` ``[safety]``: the robots' bodies and their collision-avoidance filter;
- :class:`Estimator` ``[estimator]``: how each robot filters its anchor detections;
- :class:`Convergence` ``[convergence]``, :class:`Metrics` ``[metrics]``, :class:`Plot`
  ``[plot]``: when a run has converged, how cost and regret are measured, what figures show.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, model_validator

from ..._matrices import covariance_problem
from ...limits import MAX_RESTARTS, MAX_ROBOTS
from .errors import _Problem
from .grid_file import read_grid_file

__all__ = [
    "Anchor",
    "Boundary",
    "Convergence",
    "Density",
    "Estimator",
    "Metrics",
    "Network",
    "Plot",
    "Robots",
    "Safety",
    "Sensors",
    "Workspace",
]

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


def unit(symbol: str) -> dict[str, str]:
    """A key's unit, kept in its JSON schema (``json_schema_extra``) for the generated key
    reference (:mod:`.reference`) and the template (:mod:`.template`)."""
    return {"unit": symbol}


class Workspace(BaseModel):
    """The nominal workspace: a square of half-width r* about the anchor, rotated by θ*
    (paper-notes §4)."""

    model_config = _FROZEN

    radius: Length = Field(
        default=1.0,
        description="r*: half-width of the square centred on the anchor (side 2 r*)",
        json_schema_extra=unit("m"),
    )
    angle_deg: Float = Field(
        default=0.0,
        description="θ*: orientation of the square in the common heading reference",
        json_schema_extra=unit("deg"),
    )

    @property
    def angle(self) -> float:
        """θ* in radians."""
        return math.radians(self.angle_deg)


class Anchor(BaseModel):
    """The anchor (access point, landmark, target) in the global frame, static or moving."""

    model_config = _FROZEN

    position: Point = Field(
        default=(0.0, 0.0),
        description="start position [x, y], global frame",
        json_schema_extra=unit("m"),
    )
    waypoints: tuple[Point, ...] = Field(
        default=(),
        description="path [[x, y], …] after position, in order; the anchor stops at the last; "
        "empty: a static anchor",
        json_schema_extra=unit("m"),
    )
    speed: NonNegFloat = Field(
        default=0.0,
        description="speed along the waypoint path (> 0 when waypoints are given)",
        json_schema_extra=unit("m/s"),
    )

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

    count: Annotated[Int, Field(ge=1, le=MAX_ROBOTS)] = Field(
        default=4, description="N, number of coverage robots"
    )
    positions: tuple[Point, ...] = Field(
        default=(),
        description="initial [x, y] of each robot, global frame; empty: drawn uniformly in the "
        "nominal workspace from the trial's seed",
        json_schema_extra=unit("m"),
    )
    headings_deg: tuple[Float, ...] = Field(
        default=(),
        description="initial heading of each robot, global frame; empty: uniform in [-180, 180)",
        json_schema_extra=unit("deg"),
    )
    dynamics: Literal["single_integrator", "unicycle"] = Field(
        default="single_integrator", description="robot model: ṗ = u, or a unicycle"
    )
    max_speed: PositiveFloat = Field(
        default=0.2, description="commands are saturated to it", json_schema_extra=unit("m/s")
    )
    gain: PositiveFloat = Field(
        default=1.0,
        description="k in ṗ = k (C − p) (paper-notes §5); gain · dt < 2",
        json_schema_extra=unit("1/s"),
    )
    max_turn_rate_deg: PositiveFloat = Field(
        default=180.0, description="turn-rate limit, unicycle only", json_schema_extra=unit("deg/s")
    )
    lookahead: PositiveFloat = Field(
        default=0.05,
        description="near-identity projection distance, unicycle only",
        json_schema_extra=unit("m"),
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
        default=0.1,
        description="σ_AP: std of each anchor observation per axis, re-drawn each step; one "
        "value for all robots or a list of robots.count values",
        json_schema_extra=unit("m"),
    )
    heading_sigma_deg: NonNegFloat = Field(
        default=0.0,
        description="noise of each robot's heading in the common reference; 0 = exact known "
        "initial headings (paper-notes §3)",
        json_schema_extra=unit("deg"),
    )
    heading_reference: Literal["compass", "initial"] = Field(
        default="compass",
        description=(
            "how a robot knows its heading in the common reference (paper-notes §3): "
            "'compass' reads it "
            "every step with fresh noise; 'initial' is told its initial heading once (with one "
            "draw of noise) at the command station and follows it by odometry"
        ),
    )
    odometry_drift: NonNegFloat = Field(
        default=0.0,
        description="std of the odometry random walk; 0 = exact odometry",
        json_schema_extra=unit("m/√s"),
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
    """Initial boundary proposals b_i = (r_i, θ_i) and the consensus that reconciles them
    (paper-notes §1).

    Radius proposals are drawn from N(r*, radius_sigma²) *truncated* to ``[radius_min, ∞)``: a
    draw below ``radius_min`` is re-drawn. The paper's plain normal can give a negative or
    vanishing radius (paper-notes §15), which is no workspace at all; the default
    ``radius_min = 0.1 r*`` keeps every proposal a usable square. The truncation raises the
    proposals' mean above r* when radius_sigma is comparable to r* (for the paper's small case,
    N(1, 1) truncated at 0.1 re-draws about 18 % of draws and has mean ≈ 1.33), so the
    consensus value is biased upwards there. ``radius_min`` may not exceed r*, so at least half
    of the normal's mass is kept and the re-drawing always terminates quickly.
    """

    model_config = _FROZEN

    radius_sigma: Sigma = Field(
        default=1.0,
        description="std of the initial radius proposals r_i ~ N(r*, radius_sigma²), truncated "
        "to [radius_min, ∞)",
        json_schema_extra=unit("m"),
    )
    angle_sigma_deg: NonNegFloat = Field(
        default=0.0,
        description="std of the initial orientation proposals θ_i ~ N(θ*, angle_sigma_deg²)",
        json_schema_extra=unit("deg"),
    )
    consensus: Literal["linear", "ratio", "flooding", "literal"] = Field(
        default="linear",
        description="'linear' (conserving, paper-notes §1), 'ratio', "
        "'flooding' (finite-time) or 'literal' (as printed; for comparison only)",
    )
    alpha: Annotated[Float, Field(gt=0, le=1)] = Field(
        default=0.5, description="consensus step size; 1 is allowed only for 'literal'"
    )
    tolerance: PositiveFloat = Field(
        default=1e-6,
        description="stop consensus when every |b_i − b_j| ≤ tolerance",
        json_schema_extra=unit("m and rad"),
    )
    # A message's round field is a uint16.
    max_rounds: Annotated[Int, Field(ge=1, le=65535)] = Field(
        default=1000, description="cap on consensus rounds"
    )
    radius_min: PositiveFloat | None = Field(
        default=None,
        description="truncation point of the radius proposals, ≤ workspace.radius; not set: "
        "0.1 × workspace.radius",
        json_schema_extra=unit("m"),
    )

    @model_validator(mode="after")
    def _alpha_below_one(self) -> Boundary:
        # With α = 1 the conserving linear update can overshoot (α · Σ_j w_j < 1 is needed,
        # paper-notes §1); only the paper's literal form is kept runnable at its stated bound α ≤ 1.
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

    graph: Literal["complete", "ring", "line", "disk"] = Field(
        default="complete", description="communication graph of the consensus"
    )
    range: Length | None = Field(
        default=None,
        description="link range, required by the disk graph (ignored by the other graphs)",
        json_schema_extra=unit("m"),
    )
    drop: Annotated[Float, Field(ge=0, le=1)] = Field(
        default=0.0, description="probability that a message is lost"
    )
    max_age: Annotated[Int, Field(ge=0, le=10**6)] = Field(
        default=50,
        description="oldest relayed position a robot still partitions against (positions "
        "of non-neighbours travel one hop per step, so keep it above the graph's diameter)",
        json_schema_extra=unit("steps"),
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


# What a grid density needs, said where it is missing: its shape and orientation.
_MISSING_GRID = {
    "grid": "grid = [[...], ...], a (rows, cols) list of rows of values >= 0, grid[row][col] "
    'with row 0 at y-min and col 0 at x-min, spread evenly over extent; or file = "PATH" '
    "(.npy or .csv: row 0 at y-min; .png or .jpg: top row at y-max, brighter = denser)",
    "extent": "extent = [xmin, xmax, ymin, ymax] in m, the rectangle the grid covers "
    "(grid row 0 at ymin, col 0 at xmin)",
}

# Which density kinds read which keys; any other kind must leave the key out.
_DENSITY_KEYS: dict[str, tuple[str, ...]] = {
    "means": ("gaussian_mixture", "moving_gaussian"),
    "covs": ("gaussian_mixture", "moving_gaussian"),
    "weights": ("gaussian_mixture", "moving_gaussian"),
    "grid": ("grid",),
    "extent": ("grid",),
}


class Density(BaseModel):
    """The importance density φ in the global frame (cost and controllers use it,
    paper-notes §6).

    * ``uniform``: φ ≡ 1; carries no other key.
    * ``gaussian_mixture``: Σ_k w_k N(q; means[k], covs[k]).
    * ``moving_gaussian``: the same, moving rigidly at ``velocity`` (means[k] + v t), or with its
      first mean travelling through ``path`` at ``speed``.
    * ``grid``: piecewise constant; ``grid[row][col]`` covers
      ``x ∈ [xmin + col·dx, xmin + (col+1)·dx)``, ``y ∈ [ymin + row·dy, ymin + (row+1)·dy)`` of
      ``extent = [xmin, xmax, ymin, ymax]``, zero outside: row 0 is at y-min. The grid may come
      from a ``file`` instead (:mod:`.grid_file`), read when the scenario is validated; the
      validated model holds its values in ``grid`` and no ``file``.

    Keys that the chosen kind would ignore are rejected, so a typo in ``kind`` cannot silently
    turn a mixture into a uniform density.
    """

    model_config = _FROZEN

    kind: Literal["uniform", "gaussian_mixture", "moving_gaussian", "grid"] = Field(
        default="uniform",
        description="'uniform': φ ≡ 1; 'gaussian_mixture'; 'moving_gaussian': a mixture that "
        "moves; 'grid': a raster",
    )
    means: tuple[Point, ...] = Field(
        default=(),
        description="component means [[x, y], …], global frame; mixtures only",
        json_schema_extra=unit("m"),
    )
    covs: tuple[Matrix2, ...] = Field(
        default=(),
        description="one symmetric positive-definite [[a, b], [b, c]] per mean; mixtures only",
        json_schema_extra=unit("m²"),
    )
    weights: tuple[NonNegFloat, ...] = Field(
        default=(), description="one weight ≥ 0 per mean, positive sum; mixtures only"
    )
    velocity: Point | None = Field(
        default=None,
        description="[vx, vy] of the rigid motion, moving_gaussian only (or path)",
        json_schema_extra=unit("m/s"),
    )
    path: tuple[Point, ...] = Field(
        default=(),
        description="moving_gaussian only: waypoints the first mean moves through (the mixture "
        "moves rigidly with it), instead of a constant velocity",
        json_schema_extra=unit("m"),
    )
    speed: NonNegFloat | None = Field(
        default=None,
        description="speed along path, moving_gaussian with a path only",
        json_schema_extra=unit("m/s"),
    )
    grid: tuple[tuple[NonNegFloat, ...], ...] = Field(
        default=(),
        description="grid only: values ≥ 0 (positive sum), grid[row][col], row 0 at y-min, "
        "spread evenly over extent; or give file instead",
    )
    file: Str | None = Field(
        default=None,
        description="grid only, instead of grid: a .npy or .csv array (row 0 at y-min) or a "
        ".png/.jpg image (top row at y-max, brighter = denser); relative to the scenario "
        "file's directory. Read on load: the resolved scenario holds its values in grid",
    )
    extent: tuple[Float, Float, Float, Float] | None = Field(
        default=None,
        description="[xmin, xmax, ymin, ymax] the grid covers, grid only",
        json_schema_extra=unit("m"),
    )

    @model_validator(mode="before")
    @classmethod
    def _grid_from_file(cls, data: Any, info: ValidationInfo) -> Any:
        # The file is read here, where validation sees it, so that a file named in a scenario,
        # by --set or by scenario_from_dict is checked alike; ``context["base_dir"]`` (set by
        # load_scenario to the scenario file's directory) anchors a relative path.
        if not isinstance(data, Mapping) or not isinstance(data.get("file"), str):
            return data
        kind = data.get("kind", "uniform")
        if kind != "grid":
            raise _Problem(
                "file",
                f"is set but kind {kind!r} does not use it",
                "no file here (file is used only by kind 'grid')",
            )
        if data.get("grid") not in (None, [], ()):
            raise _Problem(
                "file",
                "and grid are both set",
                'either grid = [[...], ...] inline or file = "PATH", not both',
            )
        base = (info.context or {}).get("base_dir")
        values = read_grid_file(data["file"], base)
        out = {key: value for key, value in data.items() if key != "file"}
        out["grid"] = values.tolist()
        return out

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
                    _MISSING_GRID.get(key, f"a non-empty {key} whenever kind = {self.kind!r}"),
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
                "a rectangular (rows, cols) list of non-empty rows, row 0 at y-min",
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


class Safety(BaseModel):
    """Robots as disks that never collide: each filters its Lloyd command through a
    decentralised control barrier certificate (docs/safety.md; Wang, Ames & Egerstedt 2017)."""

    model_config = _FROZEN

    enabled: Bool = Field(
        default=False,
        description="filter every command (false: robots are points, the paper's setting)",
    )
    radius: Length = Field(
        default=0.05, description="ρ, a robot's body radius", json_schema_extra=unit("m")
    )
    distance: Length = Field(
        default=0.12,
        description="D, the least distance between robot centres; at least 2 · radius",
        json_schema_extra=unit("m"),
    )
    gain: PositiveFloat = Field(
        default=5.0,
        description="γ in ḣ ≥ −γ h; gain · dt ≤ 1 keeps the certificate in discrete time",
        json_schema_extra=unit("1/s"),
    )
    projection: Length | None = Field(
        default=None,
        description="unicycle only: distance ahead of the axle of the point whose velocity is "
        "filtered; not set: robots.lookahead",
        json_schema_extra=unit("m"),
    )
    boundary: Bool = Field(
        default=True, description="also keep each robot's body inside its own workspace square"
    )

    @model_validator(mode="after")
    def _disks_fit(self) -> Safety:
        if self.distance < 2 * self.radius:
            raise _Problem(
                "distance",
                f"is {self.distance!r}, less than 2 · radius = {2 * self.radius!r}",
                "distance ≥ 2 · radius (bodies must not overlap)",
            )
        return self


class Estimator(BaseModel):
    """How each robot filters its own anchor detections in its odometry frame
    (docs/estimator.md); the estimate's variance is its consensus weight's σ²."""

    model_config = _FROZEN

    kind: Literal["none", "mean", "kalman"] = Field(
        default="none",
        description="'none': each step's detection as it comes (the paper); 'mean': their "
        "recursive mean (a static anchor, exact odometry); 'kalman': a constant-velocity "
        "Kalman filter with process noise from anchor.speed and sensors.odometry_drift. The "
        "methods 'cvt' and 'aoc-kf' ignore it ('none' and 'kalman')",
    )
    maneuver_time: Length = Field(
        default=10.0,
        description="kalman: the time in which the anchor's velocity may change by its whole "
        "speed; its white acceleration noise is q_a = anchor.speed² / maneuver_time per axis",
        json_schema_extra=unit("s"),
    )


class Convergence(BaseModel):
    """When the team counts as converged."""

    model_config = _FROZEN

    epsilon: PositiveFloat = Field(
        default=0.005,
        description="ε: converged when ‖C_i − p_i‖ ≤ ε for every robot i",
        json_schema_extra=unit("m"),
    )
    stop: Bool = Field(
        default=False, description="end the run at convergence (false: run all steps)"
    )


class Metrics(BaseModel):
    """Settings of the cost/regret evaluation."""

    model_config = _FROZEN

    restarts: Annotated[Int, Field(ge=0, le=MAX_RESTARTS)] = Field(
        default=5,
        description="K random restarts of global CVT (plus the trial's own start) whose best "
        "cost is H*, the reference of the regret (paper-notes §7)",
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
        description="state indices t (0 … steps) of frame-sequence figures, strictly "
        "increasing; figures draw a frame past steps at the last state, with a warning",
        json_schema_extra=unit("steps"),
    )
    own_frame_robots: tuple[Annotated[Int, Field(ge=0)], ...] = Field(
        default=(),
        description="distinct robot ids (0 … count − 1) whose own-frame partitions are drawn; "
        "figures skip an id ≥ robots.count, with a warning",
    )
    trials_shown: Annotated[Int, Field(ge=1)] = Field(
        default=1, description="trials drawn in per-trial figures (at most the trials run)"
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
