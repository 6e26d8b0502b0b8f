"""A whole scenario: the :class:`Scenario` model, its rules across tables and its data forms.

A scenario fixes everything a run depends on: run length, randomness, the methods it compares
and every table of :mod:`.schema`. Rules that span tables (``sensors.anchor_sigma`` against
``robots.count``, a stable control step, ``plot`` indices against ``steps`` and the team) are
checked here; the ``[sweep]`` table is checked by :mod:`.sweep`, which validates every point of
the grid as a :class:`Scenario` of its own. :func:`scenario_to_dict` and
:func:`scenario_from_dict` convert to and from plain (JSON/TOML) data, :func:`scenario_hash`
names a resolved scenario.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    Field,
    ValidationError,
    field_serializer,
    field_validator,
    model_validator,
)

from ... import _signals
from ...limits import MAX_SEED, MAX_STEPS, MAX_TRIALS
from .errors import _config_error, _Problem
from .schema import (
    _FROZEN,
    Anchor,
    Boundary,
    Convergence,
    Density,
    Estimator,
    Int,
    Metrics,
    Network,
    Plot,
    PositiveFloat,
    Robots,
    Safety,
    Sensors,
    Str,
    Workspace,
    unit,
)

__all__ = [
    "DEFAULT_METHODS",
    "Method",
    "Scenario",
    "scenario_from_dict",
    "scenario_hash",
    "scenario_to_dict",
    "validate_scenario",
]

# The methods an experiment can compare (the runner's METHODS; see runner.py). The default, the
# paper's three, leaves out "aoc-kf" (the filtered anchor of docs/estimator.md, beyond the paper).
Method = Literal["cvt", "aoc", "aoc-nc", "aoc-kf"]
DEFAULT_METHODS: tuple[Method, ...] = ("cvt", "aoc", "aoc-nc")
_METHODS_TEXT = ", ".join(json.dumps(m) for m in (*DEFAULT_METHODS, "aoc-kf"))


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


class Scenario(BaseModel):
    """A complete experiment: run length, randomness and every sub-table.

    ``sweep`` holds the ``[sweep]`` table as ``((dotted key, (value, ...)), ...)`` in file order
    (lists frozen to tuples, so the scenario stays hashable); it is written back as a table.
    """

    model_config = _FROZEN

    # The one key without a default: results are filed under it (results/<name>/) and every
    # listing and log names a run by it, so a scenario must say what it is called.
    name: Annotated[Str, Field(min_length=1)] = Field(
        description="scenario name, one line: results go to results/<name>/"
    )
    description: Str = Field(default="", description="one line shown by `anchorcov list`")
    steps: Annotated[Int, Field(ge=1, le=MAX_STEPS)] = Field(
        default=300, description="control steps per trial (T = steps · dt)"
    )
    dt: PositiveFloat = Field(
        default=0.1, description="control period", json_schema_extra=unit("s")
    )
    seed: Annotated[Int, Field(ge=0, le=MAX_SEED)] = Field(
        default=0, description="root seed; trial k uses seed + k and derives its streams from it"
    )
    trials: Annotated[Int, Field(ge=1, le=MAX_TRIALS)] = Field(
        default=10, description="independent trials (consecutive seeds)"
    )
    methods: tuple[Method, ...] = Field(
        default=DEFAULT_METHODS,
        description="the methods compared, in order, distinct: 'cvt' (GPS), 'aoc' (with "
        "consensus), 'aoc-nc' (without), 'aoc-kf' (with consensus and a Kalman-filtered "
        "anchor, docs/estimator.md)",
    )
    workspace: Workspace = Field(default=Workspace(), description="the nominal workspace")
    anchor: Anchor = Field(default=Anchor(), description="the anchor and how it moves")
    robots: Robots = Field(default=Robots(), description="the team")
    sensors: Sensors = Field(default=Sensors(), description="sensor noise")
    boundary: Boundary = Field(default=Boundary(), description="boundary proposals, consensus")
    network: Network = Field(default=Network(), description="communication graph")
    density: Density = Field(default=Density(), description="the importance density φ")
    safety: Safety = Field(default=Safety(), description="collision avoidance")
    estimator: Estimator = Field(default=Estimator(), description="anchor estimate")
    convergence: Convergence = Field(default=Convergence(), description="convergence test")
    metrics: Metrics = Field(default=Metrics(), description="cost and regret")
    plot: Plot = Field(default=Plot(), description="what figures show")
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
        # (.sweep builds Scenarios of its own, so it is imported when it is first needed.)
        from .sweep import _check_sweep_table

        return _check_sweep_table(value)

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
        ws, bd = data.get("workspace"), data.get("boundary", {})
        if ws is None:
            ws = {}
        radius = (
            ws.radius
            if isinstance(ws, Workspace)
            else (
                ws.get("radius", Workspace.model_fields["radius"].default)
                if isinstance(ws, Mapping)
                else None
            )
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
        if self.safety.enabled and self.safety.gain * self.dt > 1.0:
            # h(t + dt) ≥ (1 − γ dt) h(t): the barrier holds between steps for γ dt ≤ 1.
            raise _Problem(
                "safety.gain",
                f"times dt is {self.safety.gain * self.dt:g}, too large for the certificate",
                "gain · dt ≤ 1",
            )
        floor = self.boundary.radius_min
        if floor is not None and floor > self.workspace.radius:
            raise _Problem(
                "boundary.radius_min",
                f"is {floor!r}, above workspace.radius {self.workspace.radius!r}",
                "0 < radius_min ≤ workspace.radius",
            )
        # [plot] is not checked against steps, robots.count or trials here: only the figures
        # use it, and `--set steps=60` must not stop `run` over a frame at 75. The figures
        # draw a frame past the last state at that state and skip a robot the team lacks, each
        # with a one-line warning (anchorcov.reports.figures).
        return self

    @model_validator(mode="after")
    def _sweep_grid(self) -> Scenario:
        # Runs after every other rule: the base scenario is valid, so a failing point is the
        # sweep's doing. Every point is validated on load (a grid is small: points × ~50 µs).
        from .sweep import _check_sweep_grid

        _check_sweep_grid(self)
        return self

    @property
    def anchor_sigmas(self) -> np.ndarray:
        """Per-robot σ_AP, ``(robots.count,)``."""
        return self.sensors.anchor_sigmas(self.robots.count)

    @property
    def duration(self) -> float:
        """Simulated time of one trial, s."""
        return self.steps * self.dt


def scenario_from_dict(
    data: Mapping[str, Any], source: str = "<dict>", base_dir: str | Path | None = None
) -> Scenario:
    """Validate a plain (TOML-like or JSON) mapping; ConfigError names ``source`` on failure.

    ``base_dir`` is where a relative ``density.file`` is looked for (None: the current
    directory)."""
    try:
        return validate_scenario(data, {"base_dir": base_dir})
    except ValidationError as exc:
        raise _config_error(Scenario, source, exc) from None


def validate_scenario(data: Mapping[str, Any], context: dict[str, Any] | None = None) -> Scenario:
    """``Scenario.model_validate(data)`` with Ctrl-C and SIGTERM held until it returns.

    pydantic-core calls the validators from Rust, and turns whatever one raises into a
    ValidationError ("Error calling function …: KeyboardInterrupt"): a signal landing in one
    was reported as a configuration error with exit status 2 (seen on a loaded machine, for
    ``show small``). Held, it is raised once validation is over, whatever it gave."""
    with _signals.deferred() as flag:
        try:
            return Scenario.model_validate(data, context=context)
        finally:
            flag.raise_if_set()


def scenario_to_dict(s: Scenario) -> dict[str, Any]:
    """The resolved scenario (defaults filled in) as JSON-serialisable data, in schema order.

    Absent optional values (``None``) are left out, so the result is also valid TOML content and
    :func:`scenario_from_dict` gives back an equal :class:`Scenario`.
    """
    with _signals.deferred() as flag:  # the serializers run from Rust too: validate_scenario
        try:
            return s.model_dump(mode="json", exclude_none=True)
        finally:
            flag.raise_if_set()


def scenario_hash(s: Scenario) -> str:
    """SHA-256 (hex) of the canonical JSON of :func:`scenario_to_dict`: sorted keys, no spaces.

    The sweep enters as a list of ``[key, values]`` pairs, not a table, because its key order
    is the order of the grid points and must not be sorted away.
    """
    data = scenario_to_dict(s)
    if s.safety == Safety():
        # A scenario without a [safety] table hashes as it did before the table existed, so
        # results recorded then still match it.
        del data["safety"]
    if s.estimator == Estimator():
        # Likewise [estimator]: the paper's setting hashes as before the table existed.
        del data["estimator"]
    data["sweep"] = [[key, values] for key, values in data["sweep"].items()]
    canonical = json.dumps(
        data,
        sort_keys=True,
        separators=(",", ":"),
        ensure_ascii=True,
        allow_nan=False,
    )
    return hashlib.sha256(canonical.encode("ascii")).hexdigest()
