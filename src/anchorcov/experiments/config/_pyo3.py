"""pydantic-core, imported before any module of this package with SIGINT and SIGTERM held.

Its initialisation (a pyo3 extension) runs Python code, and an interruption raised there is a
Rust panic, whose message and traceback would replace the command's one line
(:func:`anchorcov._signals.import_held`). Every module here imports pydantic, and the package
is always initialised first, so this is the one place.
"""

from ... import _signals

_signals.import_held("pydantic_core")
