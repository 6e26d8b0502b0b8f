"""The ``[sweep]`` table: a parameter grid as data, expanded into validated scenarios.

Quoted dotted keys (the keys ``--set`` takes) map to non-empty lists of values::

    [sweep]
    "robots.count" = [5, 10, 20]
    "sensors.anchor_sigma" = [0.0, 0.25]

The grid is the cartesian product in the order the keys appear (the first key varies slowest).
:func:`sweep_points` expands it; each point is the resolved scenario with that point's values
applied exactly like ``--set`` overrides (:mod:`.overrides`) and re-validated as a whole, so a
sweep is type-checked the same way, and loading a scenario checks every point. Values are
applied to the *resolved* scenario: a default derived from another key (``boundary.radius_min``
= 0.1 r*) keeps its base value, so sweep it too when it should follow.
"""

from __future__ import annotations

import copy
import itertools
import json
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from pydantic import ValidationError

from ...limits import MAX_SWEEP_POINTS
from .errors import ConfigError, _config_error, _fmt, _Problem
from .overrides import _KEY, _apply_override, _override_target
from .scenario import Scenario, _freeze, _thaw, scenario_to_dict, validate_scenario

__all__ = ["SweepPoint", "sweep_points"]

# Keys a sweep may not vary: the identity of the scenario, what it compares, the grid itself.
_UNSWEPT = ("name", "methods", "sweep")


def _value_text(value: object) -> str:
    """A sweep value as TOML/``--set`` text: ``5``, ``0.25``, ``true``, ``"ring"``, ``[1, 2]``."""
    return json.dumps(_thaw(value), ensure_ascii=False, default=str)


def _check_sweep_table(value: Any) -> tuple[tuple[str, tuple[Any, ...]], ...]:
    """The ``[sweep]`` table as ``((dotted key, (value, ...)), ...)``, its shape and keys checked
    (the values are checked by :func:`_check_sweep_grid`)."""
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
    if key == "density.file":
        # The points are validated from the resolved scenario, which holds the base grid's
        # values and no longer knows the scenario file's directory.
        raise _Problem(
            where,
            "cannot be swept (a grid file is read once, when the scenario loads)",
            "one scenario file per grid file, or a sweep of density.grid values",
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
        return validate_scenario(data)
    except ValidationError as exc:
        inner = _config_error(Scenario, "", exc)
    key = inner.key
    for (swept, _), pos in zip(overrides, picks, strict=True):
        if key == swept or key.startswith((swept + ".", swept + "[")):
            key = f'sweep."{swept}"[{pos}]{key[len(swept) :]}'
            break
    raise _Problem(key, f"{inner.problem} at sweep point {index} ({label})", inner.allowed)


def _check_sweep_grid(s: Scenario) -> None:
    """Validate every point of ``s.sweep`` (a :class:`_Problem` names the first that fails)."""
    if s.sweep:
        base = _point_base(s)
        for index, overrides, label, picks in _grid(s):
            _point_scenario(base, index, overrides, label, picks)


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
