"""Loading scenarios: the shipped ones by name, any other from a ``.toml`` file, with overrides.

Scenarios ship as TOML files in the ``scenarios/`` folder of :mod:`anchorcov.experiments`;
:func:`list_scenarios` names them and :func:`load_scenario` loads one by name (``"small"``) or
by path, applies ``--set`` overrides to its raw table and validates the result as a whole. A
file that cannot be read or parsed is a :class:`ConfigError` like any invalid key. Relative
paths inside a scenario file (``density.file``, also when set by ``--set``) are relative to
the file's directory.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Sequence
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ..._files import read_regular
from .errors import ConfigError, _config_error
from .overrides import _apply_override, parse_override
from .scenario import Scenario, validate_scenario

__all__ = ["list_scenarios", "load_scenario"]

# The package whose ``scenarios/`` folder holds the shipped scenarios.
_SHIPPED_IN = "anchorcov.experiments"


def _scenario_files() -> dict[str, Traversable]:
    folder = resources.files(_SHIPPED_IN).joinpath("scenarios")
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


def load_scenario(name_or_path: str, overrides: Sequence[str] = ()) -> Scenario:
    """Load a shipped scenario by name (``"small"``) or a ``.toml`` file, then apply overrides.

    ``overrides`` are ``KEY=VALUE`` strings (see :func:`parse_override`), applied in order to the
    raw table; the result is validated as a whole, so an override is type-checked and cross-field
    rules see its effect. Any problem raises :class:`ConfigError`.
    """
    shipped = _scenario_files()
    text = str(name_or_path)
    looks_like_path = text.endswith(".toml") or "/" in text or "\\" in text
    # Where a relative path inside the scenario (density.file) points from: the file's own
    # directory, so a scenario and its grid image move together; the current directory for a
    # shipped scenario (whose folder is the installed package).
    base_dir: Path | None = None
    if not looks_like_path and text in shipped:
        entry = shipped[text]
        source = str(entry)
        raw = entry.read_bytes()
    elif looks_like_path or Path(text).exists():
        source = text
        base_dir = Path(text).parent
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
        return validate_scenario(data, {"base_dir": base_dir})
    except ValidationError as exc:
        raise _config_error(Scenario, source, exc, attribute) from None
