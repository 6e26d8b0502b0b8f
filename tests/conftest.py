"""Shared test settings: hypothesis profiles sized for a 2-core CI machine, and ``cli_here``."""

from __future__ import annotations

import os
import signal
import subprocess
from collections.abc import Callable

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "default", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("thorough", max_examples=500, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

# A shell without job control starts a background command with SIGINT ignored (`make test &`,
# `nohup`), and every process the tests start would inherit that: the Ctrl-C tests would then
# see their signal ignored, which is what anchorcov does with an ignored signal (_signals), and
# fail. The tests are about a terminal's Ctrl-C, so they get Python's own SIGINT handler, whose
# disposition a child process gets back as the default at exec.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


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


# The longest tests (each 10-30 s: a run with an empty cache, team launches, wall-clock fleets),
# started first: `make test` spreads the suite over the cores, and one of these drawn last would
# keep a core busy after the others ran out of work. Only an order; a name that no longer
# matches moves nothing.
_LONGEST_FIRST = (
    "tests/test_first_use.py::",
    "tests/test_viewer.py::",  # one group (a browser, a results directory, a launch): ~25 s
    "tests/test_runtime.py::test_a_restarted_robot_rejoins",
    "tests/test_node.py::test_fleet_converges",
    "tests/test_runtime.py::test_a_recording_of_an_earlier_run",
    "tests/test_runtime.py::test_a_rogue_without_the_team_key",
    "tests/test_warm.py::test_warm_writes_its_profile",
    "tests/test_runtime.py::test_the_team_converges_under_message_loss",
    "tests/test_runtime.py::test_launch_equals_run_on_a_ring",
    "tests/test_limits.py::test_the_memory_estimate_bounds_a_real_run",
)


@pytest.hookimpl(optionalhook=True)  # xdist's hook: unknown where xdist is off (-p no:xdist)
def pytest_xdist_auto_num_workers(config: pytest.Config) -> int | None:
    """``-n auto`` (the README's test command): one worker per usable core, and one more.

    A quarter of the suite's time is spent waiting, not computing: on its child processes' start
    (each a second of imports and kernel loading), on message rounds between robot processes, on
    wall-clock fleets and a browser. Measured in place on the 2-core VM (warm kernel cache):
    2 workers used 84 % of both cores, 223–233 s; 3 workers 198 s; 4 workers 218 s. The extra
    worker fills those waits. ``PYTEST_XDIST_AUTO_NUM_WORKERS`` still decides where it is set
    (None hands the choice back to xdist)."""
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS") or config.option.numprocesses != "auto":
        return None  # the user's number, or `-n logical`: xdist's own count
    from anchorcov.experiments.tasks import default_jobs  # the usable cores, as a sweep counts

    return default_jobs() + 1


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    def rank(item: pytest.Item) -> int:
        for k, prefix in enumerate(_LONGEST_FIRST):
            if item.nodeid.startswith(prefix):
                return k
        return len(_LONGEST_FIRST)

    items.sort(key=rank)  # stable: every other test keeps its place
