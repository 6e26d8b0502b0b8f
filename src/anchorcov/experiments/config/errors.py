"""The error text of a scenario: :class:`ConfigError` and the translation of pydantic's errors.

Every problem found while loading a scenario is one :class:`ConfigError` whose message is one
line, ``"<source>: <dotted.key>: <what is wrong>; allowed: <what is allowed>"``, so that a
command-line user sees at once which key of which file (or which ``--set`` override) to fix.
A validator that breaks a cross-field rule raises :class:`_Problem` (its key relative to the
model); :func:`_config_error` turns a pydantic ``ValidationError`` of a root model (the
:class:`~anchorcov.experiments.config.scenario.Scenario`) into that one line.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from functools import cache
from typing import Any

from pydantic import BaseModel, ValidationError

from ...errors import ConfigError


class _Problem(ValueError):
    """A cross-field rule broken inside a validator, with the offending key relative to the model.

    Pydantic keeps the raised exception in the error's context, so the converter can put the key
    and the allowed values into the :class:`ConfigError` instead of pydantic's generic text.
    """

    def __init__(self, key: str, problem: str, allowed: str) -> None:
        self.key, self.problem, self.allowed = key, problem, allowed
        super().__init__(f"{key}: {problem}; allowed: {allowed}")


def _fmt(value: object) -> str:
    """Short repr of a value for messages (a long list must not swamp the line)."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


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


def _locate(
    root: type[BaseModel], loc: Sequence[int | str]
) -> tuple[str, type[BaseModel], str | None]:
    """Map a pydantic location in ``root`` to (dotted key, owning model, field name or None if
    unknown).

    Indices render as ``[i]``; string segments below a leaf field are union-member tags that
    pydantic adds (``float``, ``tuple[...]``) and mean nothing to a user, so they are dropped.
    """
    model: type[BaseModel] | None = root
    owner: type[BaseModel] = root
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
    root: type[BaseModel],
    source: str,
    err: ValidationError,
    attribute: Mapping[str, str] | None = None,
) -> ConfigError:
    """The :class:`ConfigError` of a failed validation of ``root``; ``attribute`` maps the
    dotted keys that ``--set`` overrides changed to the override text that names them."""
    errors = err.errors(include_url=False)
    first = errors[0]
    # Within a union pydantic reports every branch; among the errors of the first error's key the
    # deepest is the informative one (for anchor_sigma = [0.1, -1] it is "[1]: >= 0", not "is
    # not a float").
    key0 = _locate(root, first["loc"])[0].split("[")[0]
    same = [e for e in errors if _locate(root, e["loc"])[0].split("[")[0] == key0]
    best = max(same, key=lambda e: len(e["loc"]))
    key, owner, field = _locate(root, best["loc"])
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
