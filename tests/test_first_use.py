"""What a first run compiles (issue 15): only the kernels it needs, each once.

A run of ``small`` (4 robots, uniform density, complete graph) is started in a child process
with an empty kernel cache, with a listener on numba's compile events. Each property below
was, before issue 15, a measured waste of a newcomer's first minutes: a second signature of
the same kernel for a read-only array or a literal argument, the Gaussian-mixture kernels
compiled for a uniform density, the parallel (threaded) walk compiled for a team of four.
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

# The child runs the command in-process (anchorcov.cli.main) under a compile-event listener
# and prints one JSON list: (module, qualname, signature, parallel) per compile.
_CHILD = """
import json, sys
from numba.core import event

compiled = []


class Listener(event.Listener):
    def on_start(self, ev):
        data = ev.data or {}
        disp = data.get("dispatcher")
        py = getattr(disp, "py_func", None)
        if py is None:
            return
        compiled.append([
            py.__module__, py.__qualname__, ", ".join(str(a) for a in data.get("args", ())),
            bool(disp.targetoptions.get("parallel")),
        ])

    def on_end(self, ev):
        pass


event.register("numba:compile", Listener())
from anchorcov.cli import main

status = main(sys.argv[1:])
print("COMPILED " + json.dumps(compiled))
sys.exit(status)
"""


Compiled = list[tuple[str, str, str, bool]]


def _run(cache: Path, *args: str) -> tuple[Compiled, list[str]]:
    """``anchorcov *args`` in a child with kernel cache ``cache``: what it compiled, and the
    other lines it printed."""
    env = dict(os.environ)
    env.pop("NUMBA_CACHE_DIR", None)
    env["XDG_CACHE_HOME"] = str(cache)
    env["NUMBA_NUM_THREADS"] = "2"  # threads available: a small team must still not use them
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, *args],
        capture_output=True, text=True, env=env, timeout=600, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    lines = done.stdout.splitlines()
    marked = next(x for x in lines if x.startswith("COMPILED "))
    compiled = [tuple(c) for c in json.loads(marked.removeprefix("COMPILED "))]
    return compiled, [x for x in lines if x is not marked]


# Two steps of every method: the same kernels as the full run (the paper's table), in a
# fraction of the time; --json prints every final position, in full precision.
_SMALL = ("run", "small", "--method", "all", "--trials", "1", "--set", "steps=2", "--json")


@pytest.fixture(scope="module")
def small_cache(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Compiled, list[str]]:
    cache = tmp_path_factory.mktemp("first-use") / "cache"  # empty: everything compiles
    compiled, printed = _run(cache, *_SMALL)
    return cache, compiled, printed


@pytest.fixture(scope="module")
def small_run(small_cache: tuple[Path, Compiled, list[str]]) -> Compiled:
    return small_cache[1]


def _ours(compiled: list[tuple[str, str, str, bool]]) -> list[tuple[str, str, str, bool]]:
    return [c for c in compiled if c[0].startswith("anchorcov.")]


def test_a_first_run_compiles_each_kernel_once(small_run: list) -> None:
    seen: dict[str, list[str]] = {}
    for module, name, signature, _ in _ours(small_run):
        seen.setdefault(f"{module}.{name}", []).append(signature)
    assert seen, "nothing compiled: the cache was not empty"
    twice = {k: v for k, v in seen.items() if len(v) > 1}
    assert not twice, f"kernels compiled more than once: {twice}"


def test_a_uniform_run_compiles_no_mixture_kernel(small_run: list) -> None:
    mixture = sorted({f"{m}.{n}" for m, n, _, _ in _ours(small_run) if ".gaussian" in m})
    assert not mixture, f"a uniform run compiled Gaussian-mixture kernels: {mixture}"


def test_a_small_team_compiles_no_threaded_kernel(small_run: list) -> None:
    threaded = sorted({f"{m}.{n}" for m, n, _, parallel in _ours(small_run) if parallel})
    assert not threaded, f"a team of 4 compiled parallel kernels: {threaded}"


def test_a_warm_cache_gives_the_first_runs_bits(small_cache: tuple) -> None:
    """The path a run takes never depends on what happens to be compiled: the same run from
    the cache the first run filled compiles nothing and prints the same results, bit for bit
    (``--json`` floats round-trip exactly)."""
    cache, _, cold = small_cache
    compiled, warm = _run(cache, *_SMALL)
    assert not [c for c in compiled if c[0].startswith("anchorcov.")]
    assert [json.loads(x) for x in warm] == [json.loads(x) for x in cold]
    assert len(cold) == 3  # one summary per method
