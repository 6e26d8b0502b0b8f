"""Shared test settings: hypothesis profiles sized for a 2-core CI machine, and ``cli_here``."""

from __future__ import annotations

import os
import subprocess
from collections.abc import Callable

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "default", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("thorough", max_examples=500, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


@pytest.fixture
def cli_here(capfd: pytest.CaptureFixture[str]) -> Callable[..., subprocess.CompletedProcess[str]]:
    """``anchorcov ARGS`` run in this process (``anchorcov.cli.main``, what ``python -m
    anchorcov`` runs after its imports), as a ``CompletedProcess``: the exit status (``main``'s
    return value or its ``SystemExit`` code) and everything written to stdout and stderr, file
    descriptors included. For refusals, which need no process of their own: a second or so of
    interpreter start-up each. Each test file that uses it keeps a few of its refusals in a
    child process, for what only a fresh process shows (exit status, nothing else printed)."""
    from anchorcov.cli import main

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        capfd.readouterr()  # whatever came before is not this command's
        try:
            code = main(list(args))
        except SystemExit as exc:
            code = exc.code
        out, err = capfd.readouterr()
        return subprocess.CompletedProcess(["anchorcov", *args], code, out, err)

    return run
