"""The developer tools in tools/: what they measure is what happened."""

from __future__ import annotations

import sys
from pathlib import Path

from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))

import compile_profile


def test_compile_profile_names_each_kernel_and_keeps_callees_apart() -> None:
    """A kernel that compiles a callee first: both are listed under their own names, once per
    signature, and the caller's exclusive time leaves out the callee's (which is inside it)."""

    @njit(cache=False)
    def callee(x):  # type: ignore[no-untyped-def]
        return x * 2.0

    @njit(cache=False)
    def caller(x):  # type: ignore[no-untyped-def]
        return callee(x) + 1.0

    def run() -> int:
        assert caller(1.5) == 4.0
        assert caller(2) == 5.0  # a second signature (int64)
        return 3

    status, wall, compiles = compile_profile.profile(run)
    assert status == 3 and wall > 0
    names = [c.kernel.rsplit(".", 1)[-1] for c in compiles]
    assert names.count("caller") == 2 and names.count("callee") == 2
    for c in compiles:
        assert 0.0 <= c.exclusive <= c.inclusive
    outer = [c for c in compiles if c.kernel.endswith("caller")]
    inner = [c for c in compiles if c.kernel.endswith("callee")]
    # Callees finish first and are counted inside their caller's time.
    assert all(c.children > 0 for c in outer)
    assert sum(c.children for c in outer) >= sum(c.inclusive for c in inner) * 0.999


def test_compile_profile_passes_the_exit_status_of_a_command_that_exits() -> None:
    def run() -> int:
        raise SystemExit(2)

    status, _, compiles = compile_profile.profile(run)
    assert status == 2 and compiles == []
