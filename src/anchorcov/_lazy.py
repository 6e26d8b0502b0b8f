"""Names a package exports that load on first use (PEP 562), for ``anchorcov`` and
``anchorcov.experiments``: importing the package stays cheap (no numba, SciPy or pydantic)
until a name that needs them is looked up."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["exports"]


def exports(
    package: str, homes: Mapping[str, str], namespace: dict[str, Any]
) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """The module-level ``__getattr__`` and ``__dir__`` of ``package`` (its ``__name__``),
    whose public names live in the modules ``homes`` gives (relative to the package); a name
    looked up once is kept in ``namespace`` (the package's ``globals()``), so the next look-up
    is an ordinary attribute."""

    def getattr_(name: str) -> object:
        home = homes.get(name)
        if home is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(home, package), name)
        namespace[name] = value
        return value

    def dir_() -> list[str]:
        return sorted({*namespace, *homes})

    return getattr_, dir_
