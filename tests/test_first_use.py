"""What a first run compiles (issue 15): only the kernels it needs, each once.

A run of ``small`` (4 robots, uniform density, complete graph) is started in a child process
with an empty kernel cache, each of its processes (the run and its helper) logging numba's
compiles (``ANCHORCOV_COMPILE_LOG``). Each property below was, before issue 15, a measured
waste of a newcomer's first minutes: a second signature of the same kernel for a read-only
array or a literal argument, the Gaussian-mixture kernels compiled for a uniform density, the
parallel (threaded) walk compiled for a team of four, two processes compiling the same
kernels at once.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

# One xdist worker runs this file: its module fixture (a first run with an empty cache, which
# compiles every kernel the run needs: about 24 s of CPU) is then computed once, not per worker.
pytestmark = pytest.mark.xdist_group("first-use")

Compiled = list[tuple[str, str, str, bool]]


def _run(cache: Path, logs: Path, *args: str) -> tuple[dict[int, Compiled], int, list[str]]:
    """``anchorcov *args`` in a child with kernel cache ``cache``: what each process compiled
    (the run and any helper it started; :data:`anchorcov._compile_events.LOG_ENV` logs them
    into ``logs``) by pid, the run's pid, and the lines it printed."""
    logs.mkdir()
    env = dict(os.environ)
    env.pop("NUMBA_CACHE_DIR", None)
    env["XDG_CACHE_HOME"] = str(cache)
    env["ANCHORCOV_COMPILE_LOG"] = str(logs)
    env["NUMBA_NUM_THREADS"] = "2"  # threads available: a small team must still not use them
    child = subprocess.Popen(
        [sys.executable, "-m", "anchorcov", *args],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, env=env,
    )  # fmt: skip
    try:
        out, err = child.communicate(timeout=600)
    finally:
        child.kill()
        child.wait()
    assert child.returncode == 0, err[-2000:]
    compiled: dict[int, Compiled] = {}
    for log in logs.glob("*.jsonl"):
        rows = [json.loads(line) for line in log.read_text().splitlines()]
        compiled[int(log.stem)] = [
            (r["module"], r["qualname"], r["signature"], r["parallel"]) for r in rows
        ]
    return compiled, child.pid, out.splitlines()


# Two steps of every method: the same kernels as the full run (the paper's table), in a
# fraction of the time; --json prints every final position, in full precision.
_SMALL = ("run", "small", "--method", "all", "--trials", "1", "--set", "steps=2", "--json")


@pytest.fixture(scope="module")
def small_cache(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[Path, dict[int, Compiled], int, list[str]]:
    where = tmp_path_factory.mktemp("first-use")
    cache = where / "cache"  # empty: everything compiles
    compiled, pid, printed = _run(cache, where / "cold-logs", *_SMALL)
    return cache, compiled, pid, printed


@pytest.fixture(scope="module")
def small_run(small_cache: tuple) -> Compiled:
    """Every compile of the first run, whichever of its processes ran it."""
    return [c for compiled in small_cache[1].values() for c in compiled]


def _ours(compiled: list[tuple[str, str, str, bool]]) -> list[tuple[str, str, str, bool]]:
    return [c for c in compiled if c[0].startswith("anchorcov.")]


def test_a_first_run_compiles_each_kernel_once(small_run: list) -> None:
    seen: dict[str, list[str]] = {}
    for module, name, signature, _ in _ours(small_run):
        seen.setdefault(f"{module}.{name}", []).append(signature)
    assert seen, "nothing compiled: the cache was not empty"
    twice = {k: len(v) for k, v in seen.items() if len(v) > 1}
    assert not twice, f"kernels compiled more than once (times): {twice}"


def test_a_uniform_run_compiles_no_mixture_kernel(small_run: list) -> None:
    mixture = sorted({f"{m}.{n}" for m, n, _, _ in _ours(small_run) if ".gaussian" in m})
    assert not mixture, f"a uniform run compiled Gaussian-mixture kernels: {mixture}"


def test_a_small_team_compiles_no_threaded_kernel(small_run: list) -> None:
    threaded = sorted({f"{m}.{n}" for m, n, _, parallel in _ours(small_run) if parallel})
    assert not threaded, f"a team of 4 compiled parallel kernels: {threaded}"


def test_a_first_run_on_two_cores_has_a_helper_compile_beside_it(small_cache: tuple) -> None:
    """Where a second core is usable, the run's later kernels (the team's step) compile in a
    helper process (``warm.compiling_ahead``) while the run compiles the Voronoi walk and the
    optimum H* it needs first: both processes compile, and none of the same kernels (the
    compile lock has the one that needs a kernel the other is compiling wait and load it;
    :func:`test_a_first_run_compiles_each_kernel_once` holds it over both)."""
    from anchorcov.experiments.tasks import default_jobs

    _, compiled, pid, _ = small_cache
    mine = {f"{m}.{n}" for m, n, _, _ in _ours(compiled.get(pid, []))}
    assert mine, f"the run compiled nothing itself: {sorted(compiled)} (run {pid})"
    others = {p: _ours(c) for p, c in compiled.items() if p != pid}
    if default_jobs() < 2:
        assert not others, "a helper on one core"  # it would only compete with the run
        return
    assert len(others) == 1, f"not one helper: {sorted(others)}"
    helped = {f"{m}.{n}" for m, n, _, _ in next(iter(others.values()))}
    assert helped, "the helper compiled nothing"
    assert "anchorcov.sim.fused._engine_step" in helped | mine  # the step of a run of `small`


def test_a_warm_cache_gives_the_first_runs_bits(small_cache: tuple, tmp_path: Path) -> None:
    """The path a run takes never depends on what happens to be compiled: the same run from
    the cache the first run filled compiles nothing, in no process, and prints the same
    results, bit for bit (``--json`` floats round-trip exactly)."""
    cache, _, _, cold = small_cache
    compiled, _, warm = _run(cache, tmp_path / "warm-logs", *_SMALL)
    assert not [c for each in compiled.values() for c in _ours(each)]
    assert [json.loads(x) for x in warm] == [json.loads(x) for x in cold]
    assert len(cold) == 3  # one summary per method
