"""The errors a user's input can raise, in a module that imports nothing.

A command catches these to print them as one line (``anchorcov.cli``). Kept apart from the
modules that raise them so that catching them loads neither pydantic, numba nor pyarrow:
``anchorcov --help`` and the runtime's processes start without importing what they do not use.
Each is re-exported where it is raised (:mod:`anchorcov.experiments.config`,
:mod:`anchorcov.sim`, :mod:`anchorcov.experiments.results`).
"""

from __future__ import annotations

__all__ = ["ConfigError", "ResultsError", "SimulationError"]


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


class SimulationError(ValueError):
    """A set-up that validates but cannot run (e.g. a disconnected initial graph)."""


class ResultsError(Exception):
    """A results directory that cannot be used: unwritable, full, made by another config, or
    with a damaged manifest (see :class:`~anchorcov.experiments.results.ResultsFileError`).

    The message is one line and says what to do (usually: choose another ``--out``)."""
