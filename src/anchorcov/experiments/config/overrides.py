"""``--set KEY=VALUE`` overrides: their syntax and where they land in a scenario's raw table.

:func:`parse_override` reads one override (a dotted key and a TOML value; a bare word is a
string); :func:`_apply_override` sets it in the raw table of a scenario file, after
:func:`_override_target` has checked that the key names a value of the :class:`Scenario`
schema. The result is validated as a whole afterwards (by :func:`.loading.load_scenario`, or by
:mod:`.sweep` for the points of a grid), so an override is type-checked like the file.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Sequence
from typing import Any

from pydantic import BaseModel

from .errors import ConfigError, _fmt, _keys_text, _submodel, _table_name
from .scenario import Scenario

__all__ = ["parse_override"]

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
