"""``anchorcov bench``: how fast the hot paths run on this machine, as medians.

Cases (each timed after a warm-up, at least 21 times and the short ones until a quarter of a
second is spent, at most 2001 times; ``--quick`` keeps every case and size with fewer
repetitions):

1. ``cells``: every Voronoi cell and its moments for N random points in a square (the next of
   8 point sets at each call: one set repeated trains the branch predictor), uniform density
   and a 3-component Gaussian mixture (:func:`~anchorcov.geometry.voronoi_cells_packed` +
   :func:`~anchorcov.geometry.cell_moments_packed`).
2. ``aoc-step``: one full AOC control step of the team at steady state (sensing, the message
   round with consensus and gossip, every robot's own workspace, cell and centroid with the
   density in its own frame, the commands and the motion), Gaussian mixture, disk graph for
   N ≥ 200 (:class:`~anchorcov.agent.team.BatchedTeam`).
   ``aoc-kf-step``: the same step of the same team with each robot's anchor estimate filtered
   (method ``aoc-kf``, docs/estimator.md), beside the unfiltered step timed in the same case, in
   alternating blocks so that the host's other work falls on both alike; the ratio filtered /
   unfiltered against :data:`ESTIMATOR_RATIO_TARGET` at every N, and the same ratio with exact
   detections, where both teams take the same path: the filter's own cost.
3. ``cvt-step``: one global (GPS) Lloyd step for the same N and density: one diagram, every
   centroid, every robot moves.
4. ``reproduce``: wall time of ``anchorcov reproduce --trials 10`` (``--quick``: 2 trials) in a
   fresh process writing to a temporary directory, after an untimed one-trial run (which fills
   the JIT cache on a fresh clone).
5. ``memory``: peak resident memory of a 100-step AOC run with N = 1000, in a fresh process,
   after the same run once unmeasured (compiling is the cold start's cost, not the run's); the
   process's own high-water mark (:func:`peak_rss_mb`), not ``ru_maxrss``, which a child
   inherits from the parent that started it.
6. ``cold-start``: from process start to the first finished AOC step, with the JIT cache warm
   (``cached``) and with an empty one (``uncached``, everything compiled).
7. ``runtime``: one full control step (observation in, the message rounds with consensus, command
   out) of 10 robot processes and a world process over Zenoh on 127.0.0.1
   (:func:`~anchorcov.runtime.launch.launch`, scenario ``small``, AOC), as each robot times it;
   the steady-state steps (≥ 1) of all robots pooled, median and p99 (nearest rank). 60 steps
   (``--quick``: 20).
   ``node``: the latency from odometry in to ``cmd_vel`` out of N = 4 and 10 wall-clock robot
   nodes (``anchorcov node``) on 127.0.0.1, this process as every robot's drivers
   (:mod:`~anchorcov.runtime.node_latency`): median and p99 (nearest rank) of every answer
   after a warm-up, 15 s of ticks at 10 Hz (``--quick``: 5 s); target median ≤ 5 ms.
8. ``safety``: one AOC control step with the barrier-certificate filter on (``[safety]
   enabled``, :mod:`anchorcov.agent.safety`: the whole team's rows and check as arrays, a QP
   only for a robot whose command breaks a row, on the batched team's path, the one-call step
   being closed to it) at N = 4, 50, 200 and 1000 (the ``aoc-step``
   team: Gaussian mixture, disk graph from N = 200), beside the unfiltered ``aoc-step`` of the
   same team timed in the same case; the ratio filtered / unfiltered (target ≤ 2 at N = 50), the
   time per robot, and the slope for N ≥ 200. Its ``safety-filter`` rows are the filter's own
   time within those steps (``BatchedTeam.filter_commands``), with their own slope: the
   filtered step's also holds the batched path's gossip, whose ages are N × N.
9. ``under-load``: ``aoc-step`` N = 4 and 50 and ``cells`` N = 1000 (both densities), each timed
   quietly and then while one busy pure-Python process per core (``os.cpu_count()``) competes;
   both medians and their ratio, loaded over quiet (a threaded kernel whose idle threads spin
   collapses here, as issue 15 measured), with the thread count and threading layer numba ran.
10. ``first-run``: wall time of ``anchorcov run small --method all --trials 1`` in a child process
   with an empty kernel cache (a new ``XDG_CACHE_HOME`` per repetition, ``NUMBA_CACHE_DIR``
   unset): what a newcomer waits for the first time. Median of 3 (``--quick``: 1).
11. ``first-run-gauss``: the same for ``dynamic-density`` (a Gaussian density, whose kernels a
    uniform run must not need).
12. ``compile-all``: ``anchorcov warm --jobs 1 --profile FILE`` with an empty cache: the CPU and
    wall seconds of compiling every kernel ``reproduce`` can use, and the ten kernels that cost
    the most (exclusive seconds summed over their signatures). One run: CPU seconds of
    compilation vary little, and each run costs minutes.

13. ``view-export``: ``anchorcov view`` of a 1,000-step, 50-robot AOC run (the ``aoc-step``
    team, Gaussian mixture) to its self-contained HTML page (:func:`anchorcov.viewer.export_view`):
    seconds (target ≤ 5 s) and the page's size (target ≤ 20 MB).
14. ``view-fps``: that page playing in headless Chromium (Debian's, through selenium), one state
    a frame, for a few seconds: the median interval of the page's own frame timer
    (``requestAnimationFrame``-driven draws; target ≤ 1/30 s, ≥ 30 frames per second).

15. ``fresh-reproduce`` and ``fresh-test``: ``make reproduce`` and ``make test`` in a new clone
    of this checkout with an empty ``XDG_CACHE_HOME``, venv included (targets 150 s and 4 min),
    with each run's CPU seconds, speed references and steal (:mod:`anchorcov.bench_clone`).
    Opt-in (``--only``, :data:`OPT_IN_CASES`): each run takes minutes and the package index.

Every case but 15 is in the default set, the slow first-use ones (10–12, minutes on an empty
cache) last: the first-use targets are measured by ``anchorcov bench`` as the issue-4 ones are,
and a default run that skipped them would report them as never measured; ``--only`` picks a
subset. A case run in a child process that fails (or a missing ``anchorcov warm``) becomes a
record with ``"error"`` (the command and its last line of stderr) and the other cases go on.

Timings are wall-clock medians (min and max beside them) of ``time.perf_counter``; a benchmark
never runs inside the test suite and a test never asserts a time. The table, ``bench.json`` and
``bench.png`` (step time against N, log-log) go to ``--out``.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import platform
import selectors
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["CASES", "OPT_IN_CASES", "TARGETS", "machine_info", "peak_rss_mb", "run_bench"]

CASES = (
    "cells",
    "aoc-step",
    "aoc-kf-step",
    "cvt-step",
    "reproduce",
    "memory",
    "cold-start",
    "runtime",
    "node",
    "safety",
    "view-export",
    "view-fps",
    "under-load",
    "first-run",
    "first-run-gauss",
    "compile-all",
)
#: Cases ``--only`` runs and the default set leaves out: ``make reproduce`` and ``make test`` in a
#: fresh clone (:mod:`anchorcov.bench_clone`), minutes each, the package index and a git
#: checkout needed.
OPT_IN_CASES = ("fresh-reproduce", "fresh-test")
CELL_SIZES = (4, 50, 200, 1000)
#: Random point sets per size of the ``cells`` case, one after another (:class:`_CellsCall`).
CELL_POINT_SETS = 8
#: The viewer cases' run (issue 20): robots, steps, the page's size target (MB) and how long
#: the page plays for the frame timer (s).
VIEW_ROBOTS = 50
VIEW_STEPS = 1000
VIEW_TARGET_MB = 20.0
VIEW_PLAY_S = 4.0
STEP_SIZES = (4, 10, 50, 200, 1000)
#: The performance issues' targets: (case, n, density) → seconds (memory: MB; compile-all: CPU
#: seconds; under-load: the loaded/quiet ratio, for each of its sub-cases).
TARGETS: dict[tuple[str, int | None, str | None], float] = {
    ("aoc-step", 4, "gaussian_mixture"): 50e-6,
    ("aoc-step", 50, "gaussian_mixture"): 0.5e-3,
    ("aoc-step", 1000, "gaussian_mixture"): 10e-3,
    ("cells", 1000, "uniform"): 2e-3,
    ("memory", 1000, "gaussian_mixture"): 300.0,
    ("reproduce", None, None): 60.0,
    ("cold-start", None, "cached"): 3.0,
    ("runtime", 10, "uniform"): 20e-3,
    ("node", 4, "uniform"): 5e-3,
    ("node", 10, "uniform"): 5e-3,
    ("under-load", None, None): 3.0,
    ("first-run", None, None): 20.0,
    ("first-run-gauss", None, None): 30.0,
    ("compile-all", None, None): 60.0,
    ("fresh-reproduce", None, None): 150.0,
    ("fresh-test", None, None): 240.0,
    ("view-export", VIEW_ROBOTS, "gaussian_mixture"): 5.0,
    ("view-fps", VIEW_ROBOTS, "gaussian_mixture"): 1.0 / 30.0,
}
#: The ``safety`` case: the filtered step at most this many times the unfiltered one, at N.
SAFETY_RATIO_TARGET = 2.0
SAFETY_RATIO_AT = 50
SAFETY_SIZES = (4, 50, 200, 1000)
#: ``aoc-kf-step``: the filtered step at most this many times the unfiltered one (issue 19).
ESTIMATOR_RATIO_TARGET = 1.10
#: Alternating blocks of the cases that compare timings (the sizes of a slope, the methods of a
#: ratio): each one's samples are spread over them (:func:`_blocked_times`).
TIMING_BLOCKS = 20
#: Step time may grow at most this fast in N (log-log slope) for N ≥ 200.
SLOPE_TARGET = 1.2
DISK_FROM = 200  # the aoc-step team talks over a disk graph from this size on
DISK_RANGE = 3.0  # m, with one robot per m² about 28 neighbours
RUNTIME_ROBOTS = 10  # robot processes of the runtime case
NODE_SIZES = (4, 10)  # robot nodes of the node case


# -- the set-ups -----------------------------------------------------------------------------


def _mixture_overrides(radius: float) -> list[str]:
    """A 3-component mixture scaled to the workspace half-width (σ ≈ 0.3–0.5 r*)."""
    r = radius
    means = [[0.4 * r, 0.3 * r], [-0.5 * r, -0.2 * r], [0.1 * r, -0.6 * r]]
    covs = [
        [[0.16 * r * r, 0.03 * r * r], [0.03 * r * r, 0.09 * r * r]],
        [[0.09 * r * r, 0.0], [0.0, 0.25 * r * r]],
        [[0.2 * r * r, -0.05 * r * r], [-0.05 * r * r, 0.1 * r * r]],
    ]
    return [
        "density.kind=gaussian_mixture",
        f"density.means={json.dumps(means)}",
        f"density.covs={json.dumps(covs)}",
        "density.weights=[0.5, 0.3, 0.2]",
    ]


def team_scenario(n: int, steps: int = 100, overrides: Sequence[str] = ()) -> Any:
    """The aoc-step team: N robots at one per m² (r* = √N / 2), a Gaussian mixture, a complete
    graph below :data:`DISK_FROM` robots and a disk graph of :data:`DISK_RANGE` from there."""
    from .experiments.config import load_scenario

    radius = 0.5 * math.sqrt(n)
    sets = [
        f"robots.count={n}",
        f"workspace.radius={radius}",
        f"boundary.radius_min={0.1 * radius}",
        f"boundary.radius_sigma={0.1 * radius}",
        "metrics.restarts=0",
        f"steps={steps}",
        *_mixture_overrides(radius),
    ]
    if n >= DISK_FROM:
        sets += ["network.graph=disk", f"network.range={DISK_RANGE}"]
    return load_scenario("small", [*sets, *overrides])


def _random_square(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n, 2))


# -- timing helpers --------------------------------------------------------------------------


# Repetitions of the short cases: at least ``runs``, and more until this much time is spent
# timing them (at most MAX_RUNS). A step of tens of microseconds timed 21 times spans about a
# millisecond, so one burst of the host's other work could move its median by 2× (measured:
# 21-step medians of 44–73 µs for the same N = 4 team within a minute); runs spread over a
# quarter of a second give the steady-state median.
TIME_BUDGET_S = 0.25
QUICK_TIME_BUDGET_S = 0.02
MAX_RUNS = 2001


def _times(
    fn: Callable[[], object],
    runs: int,
    warmup: int = 2,
    budget_s: float = 0.0,
    max_runs: int = MAX_RUNS,
) -> list[float]:
    """Wall times of ``fn()`` after ``warmup`` calls: ``runs`` of them, or more until their sum
    reaches ``budget_s`` (at most ``max_runs``)."""
    for _ in range(warmup):
        fn()
    out: list[float] = []
    spent = 0.0
    while len(out) < runs or (spent < budget_s and len(out) < max_runs):
        t0 = time.perf_counter()
        fn()
        dt = time.perf_counter() - t0
        out.append(dt)
        spent += dt
    return out


def _blocked_times(
    fns: Mapping[Any, Callable[[], object]],
    runs: int,
    budget_s: float = 0.0,
    blocks: int = TIMING_BLOCKS,
) -> dict[Any, list[float]]:
    """:func:`_times` of each of ``fns`` in ``blocks`` alternating blocks (fewer when ``runs``
    is smaller), each block with its share of ``runs`` and ``budget_s``.

    The host's other work comes and goes over seconds: on this VM a busy neighbour on the
    physical core halves the throughput of a compute-bound loop for a while (docs/performance.md,
    "The uniform cells' slope", has the measurements). Timed one after the other,
    the cases that are compared (two sizes for a slope, two methods for a ratio) would each
    take whatever phase they fell in; alternating spreads every phase over all of them."""
    blocks = max(1, min(blocks, runs))
    cap = math.ceil(MAX_RUNS / blocks)  # MAX_RUNS in all, as one unblocked case
    times: dict[Any, list[float]] = {k: [] for k in fns}
    for b in range(blocks):
        share = runs // blocks + (1 if b < runs % blocks else 0)  # ``runs`` in all
        for key, fn in fns.items():
            times[key] += _times(fn, share, 1, budget_s / blocks, cap)
    return times


def nearest_rank(values: Sequence[float], q: float) -> float:
    """The ``q``-quantile (0 < q ≤ 1) by the nearest-rank definition: the ⌈q·n⌉-th smallest."""
    if not values:
        raise ValueError("nearest_rank: no values")
    ordered = sorted(values)
    return ordered[max(0, min(len(ordered) - 1, math.ceil(q * len(ordered)) - 1))]


def _record(case: str, n: int | None, density: str | None, times: Sequence[float]) -> dict:
    rec: dict[str, Any] = {
        "case": case,
        "n": n,
        "density": density,
        "median_s": statistics.median(times),
        "min_s": min(times),
        "max_s": max(times),
        "runs": len(times),
    }
    target = TARGETS.get((case, n, density))
    if target is not None:
        rec["target_s"] = target
        rec["met"] = rec["median_s"] <= target
    return rec


# -- the cases -------------------------------------------------------------------------------


def _all_cells(points: np.ndarray, region: Any, density: Any) -> None:
    from .geometry import cell_moments_packed
    from .geometry._parallel import spans_for
    from .geometry.voronoi import voronoi_cells_packed

    index = np.arange(points.shape[0], dtype=np.int64)
    flat, offsets = voronoi_cells_packed(
        points, region.kernel_vertices, index, spans_for(points.shape[0])
    )
    cell_moments_packed(flat, offsets, density, points)


class _CellsCall:
    """:func:`_all_cells` of the next of :data:`CELL_POINT_SETS` random point sets at each call.

    Not one set over and over: the walk's comparisons (which bisector cuts, the queue's order)
    follow the points, and a branch predictor fed the same few hundred cells every call learns
    them. Timed on one set, the serial walk took about 0.5 µs a cell up to some 500 points and
    1 µs from about 600 on, where the pattern outgrows the predictor; on changing sets it takes
    about 1 µs at every size (docs/performance.md, "The uniform cells' slope")."""

    def __init__(self, n: int, region: Any, density: Any) -> None:
        self._sets = itertools.cycle([_random_square(n, seed) for seed in range(CELL_POINT_SETS)])
        self._region = region
        self._density = density

    def __call__(self) -> None:
        _all_cells(next(self._sets), self._region, self._density)


def _lloyd_step(state: dict[str, np.ndarray], region: Any, density: Any) -> None:
    """``p ← C_V(p)`` once, the generators kept in ``state["p"]``."""
    from .geometry import cell_moments_packed
    from .geometry._parallel import spans_for
    from .geometry.voronoi import voronoi_cells_packed

    p = state["p"]
    index = np.arange(p.shape[0], dtype=np.int64)
    flat, offsets = voronoi_cells_packed(p, region.kernel_vertices, index, spans_for(p.shape[0]))
    # A Lloyd step needs the centroids only (the cost is a metric, not part of the step).
    state["p"] = cell_moments_packed(flat, offsets, density, p, need_cost=False).centroid


def _cells_setup() -> tuple[Any, list[tuple[str, Any]]]:
    """The ``cells`` case's region, the square [−1, 1]², and its densities by name (the
    ``under-load`` case times the same)."""
    from .geometry import GaussianMixture, Square, Uniform

    region = Square((0.0, 0.0), 1.0, 0.0)
    mixture = GaussianMixture(
        np.array([[0.4, 0.3], [-0.5, -0.2], [0.1, -0.6]]),
        np.array(
            [[[0.16, 0.03], [0.03, 0.09]], [[0.09, 0.0], [0.0, 0.25]], [[0.2, -0.05], [-0.05, 0.1]]]
        ),
        np.array([0.5, 0.3, 0.2]),
    )
    return region, [("uniform", Uniform()), ("gaussian_mixture", mixture)]


def bench_cells(runs: int, sizes: Sequence[int] = CELL_SIZES, budget_s: float = 0.0) -> list[dict]:
    """All cells and their moments of N random points in the square [−1, 1]², the sizes of a
    density timed in alternating blocks (their slope compares them)."""
    region, densities = _cells_setup()
    out = []
    for name, density in densities:
        fns = {n: _CellsCall(n, region, density) for n in sizes}
        times = _blocked_times(fns, runs, budget_s)
        out += [_record("cells", n, name, times[n]) for n in sizes]
    return out


class _TeamStepper:
    """One steady-state AOC team, stepped exactly as the engine does: the batched team and the
    world in one compiled call per step (:class:`~anchorcov.sim.fused.FusedStep`)."""

    def __init__(self, n: int, method: str = "aoc", overrides: Sequence[str] = ()) -> None:
        from .agent.team import BatchedTeam
        from .experiments.runner import prepare
        from .sim.fused import FusedStep
        from .sim.network import neighbours

        s = team_scenario(n, overrides=overrides)
        self.trial = prepare(s, method, 0)
        spec = self.trial.spec
        self.team = BatchedTeam(
            [a.config for a in self.trial.agents], complete_graph=spec.graph == "complete"
        )
        self.fused = FusedStep(self.trial.world, self.team, spec.dt, spec.exact_global)
        self._neighbours = neighbours
        # As the engine does: a graph that follows robot ids is computed once.
        self._graph = (
            None if spec.graph == "disk" else neighbours(spec.graph, self.trial.world.positions)
        )
        # Steady state: the first step runs consensus to agreement, and on a disk graph the
        # relayed positions need the graph's diameter in steps to reach everyone (ages then
        # span 0 … diam, the most positions a view holds).
        warm = 3 if spec.graph == "complete" else 40
        for _ in range(warm):
            self.step()

    def step(self) -> None:
        world, spec = self.trial.world, self.trial.spec
        graph = self._graph or self._neighbours(spec.graph, world.positions, spec.comm_range)
        self.fused.step(graph, spec.max_rounds)


def bench_aoc_step(
    runs: int, sizes: Sequence[int] = STEP_SIZES, budget_s: float = 0.0
) -> list[dict]:
    """The ``aoc-step`` teams, their sizes timed in alternating blocks (their slope compares
    them)."""
    steppers = {n: _TeamStepper(n) for n in sizes}
    times = _blocked_times({n: st.step for n, st in steppers.items()}, runs, budget_s)
    return [_record("aoc-step", n, "gaussian_mixture", times[n]) for n in sizes]


def estimator_record(
    n: int,
    filtered: Sequence[float],
    unfiltered: Sequence[float],
    exact: tuple[Sequence[float], Sequence[float]] | None = None,
) -> dict:
    """One ``aoc-kf-step`` row: the filtered step's median (min, max), the unfiltered one's,
    their ratio against :data:`ESTIMATOR_RATIO_TARGET` and the filtered time per robot;
    ``exact``: (filtered, unfiltered) times of the same team with exact anchor detections, whose
    ratio is the filter's own cost (both teams then take the same path)."""
    rec = _record("aoc-kf-step", n, "gaussian_mixture", filtered)
    rec["unfiltered_median_s"] = statistics.median(unfiltered)
    rec["ratio"] = rec["median_s"] / rec["unfiltered_median_s"]
    rec["per_robot_s"] = rec["median_s"] / n
    rec["target_ratio"] = ESTIMATOR_RATIO_TARGET
    rec["met"] = rec["ratio"] <= ESTIMATOR_RATIO_TARGET
    if exact is not None:
        rec["exact_anchor_ratio"] = statistics.median(exact[0]) / statistics.median(exact[1])
    return rec


def bench_estimator(
    runs: int, sizes: Sequence[int] = STEP_SIZES, budget_s: float = 0.0
) -> list[dict]:
    """``aoc-kf`` and ``aoc`` steps of the ``aoc-step`` team (σ_AP = 0.1 m), and of the same
    team with exact detections (σ_AP = 0), timed in alternating blocks (a burst of the host's
    other work would otherwise land on one of them only).

    With noisy detections the two teams reach different steady states (the filtered workspace
    settles, the unfiltered one jitters by σ_AP every step), so their ratio is the cost of the
    filtered method as a user runs it; with exact ones they take the same path, and the ratio
    is the filter's own arithmetic."""
    exact = ("sensors.anchor_sigma=0",)
    out = []
    for n in sizes:
        steppers = {
            (m, e): _TeamStepper(n, m, exact if e else ())
            for e in (False, True)
            for m in ("aoc-kf", "aoc")
        }
        times = _blocked_times({k: st.step for k, st in steppers.items()}, runs, budget_s)
        pair = (times["aoc-kf", True], times["aoc", True])
        out.append(estimator_record(n, times["aoc-kf", False], times["aoc", False], pair))
    return out


def bench_cvt_step(
    runs: int, sizes: Sequence[int] = STEP_SIZES, budget_s: float = 0.0
) -> list[dict]:
    """One centralised Lloyd step: every cell, every centroid, every robot moves there."""
    from .experiments.runner import build_density
    from .geometry import Square

    fns = {}
    for n in sizes:
        s = team_scenario(n)
        density = build_density(s)
        region = Square(s.anchor.position, s.workspace.radius, s.workspace.angle)
        state = {"p": region.sample(np.random.default_rng(0), n)}
        fns[n] = partial(_lloyd_step, state, region, density)
    # Alternating blocks, as the cells' sizes: their slope compares them.
    times = _blocked_times(fns, runs, budget_s)
    return [_record("cvt-step", n, "gaussian_mixture", times[n]) for n in sizes]


class _SafeTeamStepper:
    """The :class:`_TeamStepper` team with the safety filter on, stepped as the engine's loop
    does (:func:`~anchorcov.sim.engine.drive`): the stepper the engine picks for it (the
    batched team, whose act filters each robot's command; never the one-call step), then the
    world moved by the commands."""

    def __init__(self, n: int) -> None:
        from .experiments.runner import prepare
        from .sim.engine import stepper_for
        from .sim.network import STATIC_GRAPHS, InProcessBus, neighbours

        s = team_scenario(n, overrides=("safety.enabled=true",))
        self.trial = prepare(s, "aoc", 0)
        t = self.trial
        bus = InProcessBus(t.spec.drop, t.rngs["network"])
        self.stepper = stepper_for(t.world, t.agents, t.spec, bus)
        self.path = self.stepper.path
        self._neighbours = neighbours
        # As drive() (and _TeamStepper): a graph that follows robot ids is computed once.
        self._graph = (
            neighbours(t.spec.graph, t.world.positions) if t.spec.graph in STATIC_GRAPHS else None
        )
        #: Seconds spent in the filter itself (``BatchedTeam.filter_commands``) at each step.
        self.filter_s: list[float] = []
        team = getattr(self.stepper, "team", None)
        if team is not None:
            team.filter_commands = self._timed(team.filter_commands)
        self._k = 0
        for _ in range(3 if t.spec.graph == "complete" else 40):  # steady state, as _TeamStepper
            self.step()
        self.filter_s.clear()

    def _timed(self, call: Callable[..., None]) -> Callable[..., None]:
        def timed(*args: Any, **kw: Any) -> None:
            start = time.perf_counter()
            call(*args, **kw)
            self.filter_s.append(time.perf_counter() - start)

        return timed

    def step(self) -> None:
        world, spec = self.trial.world, self.trial.spec
        graph = self._graph or self._neighbours(spec.graph, world.positions, spec.comm_range)
        report = self.stepper.step(self._k, graph, spec.max_rounds)
        self._k += 1
        if report.commands is not None:
            world.advance(report.commands, spec.dt)


def safety_record(
    n: int, filtered: Sequence[float], unfiltered: Sequence[float], path: str
) -> dict:
    """One ``safety`` row: the filtered step's median (min, max), the unfiltered one's, their
    ratio (against :data:`SAFETY_RATIO_TARGET` at N = :data:`SAFETY_RATIO_AT`) and the
    filtered time per robot."""
    rec = _record("safety", n, "gaussian_mixture", filtered)
    rec["unfiltered_median_s"] = statistics.median(unfiltered)
    rec["ratio"] = rec["median_s"] / rec["unfiltered_median_s"]
    rec["per_robot_s"] = rec["median_s"] / n
    rec["path"] = path
    if n == SAFETY_RATIO_AT:
        rec["target_ratio"] = SAFETY_RATIO_TARGET
        rec["met"] = rec["ratio"] <= SAFETY_RATIO_TARGET
    return rec


def bench_safety(
    runs: int, sizes: Sequence[int] = SAFETY_SIZES, budget_s: float = 0.0
) -> list[dict]:
    out = []
    for n in sizes:
        safe = _SafeTeamStepper(n)
        filtered = _times(safe.step, runs, 1, budget_s)
        unfiltered = _times(_TeamStepper(n).step, runs, 1, budget_s)
        out.append(safety_record(n, filtered, unfiltered, safe.path))
        if safe.filter_s:
            # The filter's own time within those steps (the issue's "time per robot per
            # step" of the filter): its slope apart from the batched path's.
            rec = _record("safety-filter", n, "gaussian_mixture", safe.filter_s)
            rec["per_robot_s"] = rec["median_s"] / n
            out.append(rec)
    return out


def _python(code: str, env: dict[str, str] | None = None, timeout: float = 1800) -> str:
    """Run ``code`` in a fresh interpreter; returns its stdout (raises on failure)."""
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        timeout=timeout,
        check=False,
    )
    if done.returncode != 0:
        tail = done.stderr.strip().splitlines()[-1:] or ["(no output)"]
        raise RuntimeError(f"bench subprocess failed: {tail[0]}")
    return done.stdout


def bench_reproduce(trials: int, runs: int = 1, warmup: int = 1) -> list[dict]:
    """Wall time of ``reproduce --trials N`` in a fresh process, after ``warmup`` untimed runs
    with one trial: those compile whatever the JIT cache lacks (on a fresh clone, most of the
    report's kernels), which is the ``cold-start`` case's business, not this one's."""
    for _ in range(warmup):
        with tempfile.TemporaryDirectory(prefix="anchorcov-bench-") as tmp:
            _python(
                "import sys; from anchorcov.cli import main; "
                f"sys.exit(main(['reproduce', '--trials', '1', '--out', {tmp!r}, '--quiet']))"
            )
    times = []
    for _ in range(runs):
        with tempfile.TemporaryDirectory(prefix="anchorcov-bench-") as tmp:
            t0 = time.perf_counter()
            code = (
                "import sys; from anchorcov.cli import main; "
                f"sys.exit(main(['reproduce', '--trials', '{trials}', '--out', {tmp!r}, "
                "'--quiet']))"
            )
            _python(code)
            times.append(time.perf_counter() - t0)
    rec = _record("reproduce", None, None, times)
    rec["trials"] = trials
    if trials != 10:
        rec.pop("target_s", None)
        rec.pop("met", None)
    return [rec]


def peak_rss_mb() -> float:
    """This process's peak resident memory in MB (2²⁰ bytes).

    Linux: ``VmHWM`` of ``/proc/self/status``, the high-water mark of this address space.
    ``getrusage``'s ``ru_maxrss`` is no good in a child: exec carries the old address space's
    peak into it, and after ``vfork`` that is the parent's, so a 10 MB child of a bench process
    that had compiled every kernel read 788 MB. Elsewhere ``ru_maxrss`` is all there is (bytes
    on macOS, kB otherwise).
    """
    import resource

    status = Path("/proc/self/status")
    if status.is_file():
        for line in status.read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024.0
    peak = float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    return peak / 2.0**20 if sys.platform == "darwin" else peak / 1024.0


_MEMORY_CODE = """
from anchorcov.bench import peak_rss_mb, team_scenario
from anchorcov.experiments.runner import simulate
result = simulate(team_scenario({n}, steps={steps}), "aoc", 0)
assert result.extra["team_path"] == "batched"
print(peak_rss_mb())
"""


def bench_memory(n: int = 1000, steps: int = 100) -> list[dict]:
    """Peak RSS of a ``steps``-step AOC run of N robots in a fresh process, after the same run
    once, unmeasured, has filled the JIT cache (compiling holds hundreds of MB of LLVM's memory,
    which is not the run's; a shorter warm-up run misses kernels the longer one reaches)."""
    _python(_MEMORY_CODE.format(n=n, steps=steps))
    peak = float(_python(_MEMORY_CODE.format(n=n, steps=steps)).split()[-1])
    rec: dict[str, Any] = {
        "case": "memory",
        "n": n,
        "density": "gaussian_mixture",
        "steps": steps,
        "peak_mb": peak,
        "runs": 1,
    }
    target = TARGETS[("memory", n, "gaussian_mixture")] if n == 1000 else None
    if target is not None:
        rec["target_mb"] = target
        rec["met"] = peak <= target
    return [rec]


_COLD_CODE = """
import time
start = float({start!r})  # the parent's clock just before it started this process
from anchorcov.experiments.config import load_scenario
from anchorcov.experiments.runner import prepare
from anchorcov.sim.network import neighbours
from anchorcov.agent.team import BatchedTeam
t = prepare(load_scenario("small"), "aoc", 0)
team = BatchedTeam([a.config for a in t.agents])
team.observe(t.world.observe_team())
team.exchange(neighbours("complete", t.world.positions), t.spec.max_rounds)
t.world.advance(team.act(), t.spec.dt)
print(time.time() - start)
"""


def bench_cold_start(runs: int) -> list[dict]:
    out = []
    with tempfile.TemporaryDirectory(prefix="anchorcov-jit-") as cache:
        uncached = [
            float(
                _python(_COLD_CODE.format(start=time.time()), {"NUMBA_CACHE_DIR": cache}).split()[
                    -1
                ]
            )
        ]
    out.append(_record("cold-start", None, "uncached", uncached))
    _python(_COLD_CODE.format(start=time.time()))  # make sure the default cache is warm
    cached = [float(_python(_COLD_CODE.format(start=time.time())).split()[-1]) for _ in range(runs)]
    out.append(_record("cold-start", None, "cached", cached))
    return out


def steady_step_seconds(reports: Sequence[dict]) -> list[float]:
    """Every robot's steady-state step times (steps ≥ 1; step 0 runs consensus to agreement),
    pooled, in seconds, from the robots' reports (their ``"step_ms"``)."""
    return [1e-3 * float(ms) for rep in reports for ms in rep.get("step_ms", [])[1:]]


def runtime_record(reports: Sequence[dict], steps: int) -> dict:
    """The ``runtime`` case's record from the robot reports of one launch: :func:`_record` of
    the pooled steady-state step times plus ``p99_s`` (nearest rank)."""
    times = steady_step_seconds(reports)
    if not times:
        raise RuntimeError("bench: the runtime robots reported no steady-state steps")
    rec = _record("runtime", len(reports), "uniform", times)
    rec["p99_s"] = nearest_rank(times, 0.99)
    rec["steps"] = steps
    rec["round_timeouts"] = sum(int(rep.get("round_timeouts", 0)) for rep in reports)
    return rec


def bench_runtime(steps: int, robots: int = RUNTIME_ROBOTS) -> list[dict]:
    """A world and ``robots`` robot processes over Zenoh on loopback for ``steps`` steps."""
    from .experiments import load_scenario, simulate
    from .runtime.launch import LaunchOptions, launch

    # Compile (or load) the kernels once here, so the 11 processes find a warm JIT cache rather
    # than each compiling at once.
    simulate(load_scenario("small", ["steps=2", "robots.count=3"]), "aoc", 0, batched=False)
    overrides = [f"robots.count={robots}", f"steps={steps}"]
    summary = launch(
        LaunchOptions(
            scenario="small", overrides=overrides, method="aoc", robots=robots, timeout=600
        )
    )
    reports = summary.get("robots", [])
    if len(reports) != robots:
        raise RuntimeError(f"bench: {len(reports)} of {robots} runtime robots reported")
    return [runtime_record(reports, steps)]


def node_record(n: int, latencies: Sequence[float], extra: Mapping[str, Any]) -> dict:
    """One ``node`` row: :func:`_record` of the odometry-to-``cmd_vel`` latencies of N nodes,
    their p99 (nearest rank), the rate and the odometry messages left unanswered."""
    if not latencies:
        raise BenchError(f"bench node: no command answered an odometry message at N = {n}")
    rec = _record("node", n, "uniform", latencies)
    rec["p99_s"] = nearest_rank(latencies, 0.99)
    rec["rate_hz"] = float(extra["rate_hz"])
    rec["unanswered"] = int(extra["unanswered"])
    return rec


def bench_node(seconds: float, sizes: Sequence[int] = NODE_SIZES) -> list[dict]:
    """N robot nodes on 127.0.0.1 fed by this process, for ``seconds`` of ticks each
    (:func:`~anchorcov.runtime.node_latency.measure_latency`)."""
    from .experiments import load_scenario, simulate
    from .runtime.node_latency import measure_latency

    # The kernels compiled (or loaded) once here, not by N processes at once.
    simulate(load_scenario("small", ["steps=2", "robots.count=3"]), "aoc", 0, batched=False)
    out = []
    for n in sizes:
        try:
            latencies, extra = measure_latency(n, seconds)
        except RuntimeError as exc:
            raise BenchError(str(exc).splitlines()[0]) from None
        out.append(node_record(n, latencies, extra))
    return out


# -- the viewer --------------------------------------------------------------------------------


def _view_results(root: Path) -> Path:
    """A results directory with one 1,000-step, 50-robot AOC run of the ``aoc-step`` team (no
    restarts: H* costs nothing here); written by the sweep runner as any task is."""
    from .experiments.tasks import run_sweeps

    scenario = team_scenario(
        VIEW_ROBOTS, VIEW_STEPS, ["sweep={}", "methods=['aoc']", "trials=1", "name='view-bench'"]
    )
    run_sweeps([scenario], root, jobs=1)
    return root


def bench_view_export(runs: int) -> list[dict]:
    """Seconds to write the viewer page of the run (median of ``runs``), and its size."""
    from .viewer import export_view

    with tempfile.TemporaryDirectory(prefix="anchorcov-view-bench-") as tmp:
        root = _view_results(Path(tmp) / "results")
        out = Path(tmp) / "view.html"
        times = _times(lambda: export_view(root, output=out), runs, warmup=1)
        size_mb = out.stat().st_size / 1e6
    rec = _record("view-export", VIEW_ROBOTS, "gaussian_mixture", times)
    rec.update(size_mb=size_mb, target_mb=VIEW_TARGET_MB)
    rec["met"] = bool(rec["met"] and size_mb <= VIEW_TARGET_MB)
    return [rec]


def bench_view_fps(play_s: float = VIEW_PLAY_S) -> list[dict]:
    """The page of the run playing in headless Chromium for ``play_s`` seconds, one state a
    frame: the intervals of the page's own frame timer (its draws, timed with
    ``performance.now()``), median against 1/30 s, and frames per second."""
    from .viewer import export_view
    from .viewer.browser import BrowserMissing, headless_chromium, wait_ready

    with tempfile.TemporaryDirectory(prefix="anchorcov-view-bench-") as tmp:
        page = export_view(_view_results(Path(tmp) / "results"), output=Path(tmp) / "view.html")
        try:
            with headless_chromium() as driver:
                driver.get(page.as_uri())
                ready = wait_ready(driver)
                if "error" in ready:
                    raise BenchError(f"bench: the viewer page failed: {ready['error']}")
                driver.execute_script("anchorcovView.setStep(0); anchorcovView.play();")
                time.sleep(play_s)
                frames = driver.execute_script(
                    "const f = anchorcovView.frames(); anchorcovView.pause(); return f;"
                )
        except BrowserMissing as exc:
            raise BenchError(f"bench: {exc}") from None
    intervals = np.diff(np.asarray(frames, dtype=np.float64)) / 1000.0
    if intervals.size < 2:
        raise BenchError(f"bench: the viewer page drew {len(frames)} frames in {play_s:g} s")
    rec = _record("view-fps", VIEW_ROBOTS, "gaussian_mixture", intervals.tolist())
    rec["fps"] = float(intervals.size / intervals.sum())
    return [rec]


# -- first use and load ----------------------------------------------------------------------


class BenchError(RuntimeError):
    """A case that could not be measured; its message is one line naming what failed."""


def error_record(case: str, message: str) -> dict:
    """The record of a case that could not be measured: the bench goes on with the other cases
    (an hour's measurements are not lost to one failed child), and a target it has is unmet."""
    rec: dict[str, Any] = {"case": case, "n": None, "density": None, "runs": 0, "error": message}
    if (case, None, None) in TARGETS:
        rec["met"] = False
    return rec


def anchorcov_command(args: Sequence[str]) -> list[str]:
    """``anchorcov ARGS`` run by this interpreter (``python -m anchorcov``): the child runs the
    same anchorcov as the bench, a worktree's included, since it inherits ``PYTHONPATH``."""
    return [sys.executable, "-m", "anchorcov", *args]


def empty_cache_env(
    cache_home: str | os.PathLike[str], base: Mapping[str, str] | None = None
) -> dict[str, str]:
    """``base`` (default: this process's environment) with ``XDG_CACHE_HOME`` at ``cache_home``
    and no ``NUMBA_CACHE_DIR``: the kernel cache then lives in an (empty) directory below
    ``cache_home`` (:func:`anchorcov._jitcache.configure`), as on a fresh machine."""
    env = dict(os.environ if base is None else base)
    env.pop("NUMBA_CACHE_DIR", None)
    env["XDG_CACHE_HOME"] = os.fspath(cache_home)
    return env


def child_failure(args: Sequence[str], returncode: int | None, stderr: str) -> str:
    """One line for a failed ``anchorcov ARGS`` child: the command, its status, the last line
    it wrote to stderr (``returncode`` None: it ran past its time limit)."""
    shown = " ".join(["anchorcov", *args])
    if returncode is None:
        return f"`{shown}` did not finish in time"
    tail = [line.strip() for line in stderr.splitlines() if line.strip()][-1:] or ["(no output)"]
    return f"`{shown}` failed (exit {returncode}): {tail[0]}"


FIRST_RUN_TIMEOUT_S = 1800.0  # an empty-cache run took 525 s on a loaded 2-core machine


def _timed_child(
    args: Sequence[str], env: Mapping[str, str], timeout: float = FIRST_RUN_TIMEOUT_S
) -> tuple[float, int | None, str]:
    """Wall seconds, exit status (None: timed out, and killed) and stderr of ``anchorcov ARGS``
    in a child process; its stdout is discarded (printing the tables is not what is timed)."""
    t0 = time.perf_counter()
    try:
        done = subprocess.run(
            anchorcov_command(args),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            env=dict(env),
            timeout=timeout,
            check=False,
        )
    except subprocess.TimeoutExpired:
        return time.perf_counter() - t0, None, ""
    return time.perf_counter() - t0, done.returncode, done.stderr


#: The first-use cases: case → the ``anchorcov`` arguments timed with an empty kernel cache.
FIRST_RUNS: dict[str, tuple[str, ...]] = {
    "first-run": ("run", "small", "--method", "all", "--trials", "1"),
    "first-run-gauss": ("run", "dynamic-density", "--method", "all", "--trials", "1"),
}


def bench_first_run(case: str, runs: int) -> list[dict]:
    """``anchorcov run …`` (:data:`FIRST_RUNS`) ``runs`` times, each in a child with a new empty
    cache directory (removed afterwards): every repetition compiles what the run needs."""
    args = FIRST_RUNS[case]
    times = []
    for _ in range(runs):
        with tempfile.TemporaryDirectory(prefix="anchorcov-cache-") as cache:
            seconds, status, stderr = _timed_child(args, empty_cache_env(cache))
        if status != 0:
            raise BenchError(child_failure(args, status, stderr))
        times.append(seconds)
    rec = _record(case, None, None, times)
    rec["command"] = " ".join(["anchorcov", *args])
    rec["scenario"] = args[1]
    return [rec]


TOP_KERNELS = 10


def compile_record(profile: Mapping[str, Any], child_wall_s: float | None = None) -> dict:
    """The ``compile-all`` record from ``anchorcov warm --profile``'s JSON (``wall_s``,
    ``cpu_s``, ``jobs``, ``kernels``: one entry per compiled signature with its ``kernel``,
    ``signature``, ``inclusive_s``, ``exclusive_s`` and ``worker``): its CPU and wall seconds
    against the target, and the :data:`TOP_KERNELS` kernels with the most exclusive seconds
    summed over their signatures (exclusive, so that a kernel compiled into its callers is not
    counted twice), with how many distinct signatures each has."""
    try:
        cpu_s, wall_s = float(profile["cpu_s"]), float(profile["wall_s"])
        per: dict[str, tuple[float, set[str]]] = {}
        for k in profile["kernels"]:
            seconds, signatures = per.get(str(k["kernel"]), (0.0, set()))
            signatures.add(str(k["signature"]))
            per[str(k["kernel"])] = (seconds + float(k["exclusive_s"]), signatures)
    except (KeyError, TypeError, ValueError) as exc:
        raise BenchError(f"compile-all: not a warm profile ({type(exc).__name__}: {exc})") from None
    ranked = sorted(per.items(), key=lambda kv: (-kv[1][0], kv[0]))
    target = TARGETS[("compile-all", None, None)]
    rec: dict[str, Any] = {
        "case": "compile-all",
        "n": None,
        "density": None,
        "runs": 1,
        "cpu_s": cpu_s,
        "wall_s": wall_s,
        "jobs": profile.get("jobs"),
        "kernel_count": len(per),
        "signature_count": sum(len(sigs) for _, sigs in per.values()),
        "exclusive_s": sum(seconds for seconds, _ in per.values()),
        "top_kernels": [
            {"kernel": name, "exclusive_s": seconds, "signatures": len(sigs)}
            for name, (seconds, sigs) in ranked[:TOP_KERNELS]
        ],
        "target_cpu_s": target,
        "met": cpu_s <= target,
    }
    if child_wall_s is not None:
        rec["child_wall_s"] = child_wall_s
    return rec


def bench_compile_all(jobs: int = 1) -> list[dict]:
    """``anchorcov warm --jobs 1 --profile FILE`` in a child with an empty cache; the record of
    its profile (:func:`compile_record`). One worker, so that the CPU seconds are compilation's
    own and the kernel seconds are not shared out between processes."""
    with tempfile.TemporaryDirectory(prefix="anchorcov-warm-") as tmp:
        profile = Path(tmp) / "profile.json"
        args = ("warm", "--jobs", str(jobs), "--profile", str(profile))
        cache = Path(tmp) / "cache"
        cache.mkdir()
        seconds, status, stderr = _timed_child(args, empty_cache_env(cache))
        if status == 2 and "invalid choice: 'warm'" in stderr:
            raise BenchError("compile-all: this anchorcov has no `anchorcov warm` command")
        if status != 0:
            raise BenchError(child_failure(args, status, stderr))
        try:
            data = json.loads(profile.read_text())
        except (OSError, ValueError) as exc:
            raise BenchError(
                f"compile-all: no readable profile from `anchorcov warm`: {exc}"
            ) from None
    if not isinstance(data, dict):
        raise BenchError("compile-all: not a warm profile (not a JSON object)")
    return [compile_record(data, seconds)]


# A pure-Python busy loop that says when it spins and ends itself once its parent is gone
# (checked every million iterations, a few hundredths of a second): killed in a ``finally`` as
# it is, a busy process could still outlive a bench that was itself killed with SIGKILL.
_BUSY_CODE = """
import os, sys
parent = os.getppid()
sys.stdout.write("spinning\\n")
sys.stdout.flush()
i = 0
while True:
    i += 1
    if i == 1000000:
        i = 0
        if os.getppid() != parent:
            break
"""
BUSY_START_S = 30.0  # the longest the busy processes may take to start (a loaded machine)
BUSY_STOP_S = 5.0  # how long each killed busy process is waited for


@contextlib.contextmanager
def busy_processes(count: int, start_s: float = BUSY_START_S) -> Iterator[list[subprocess.Popen]]:
    """``count`` child processes spinning a pure-Python loop while the ``with`` body runs:
    started, and each seen spinning, before the body; killed and reaped when it ends, by an
    exception or Ctrl-C too (each waited for at most :data:`BUSY_STOP_S`)."""
    procs: list[subprocess.Popen] = []
    try:
        for _ in range(count):
            procs.append(
                subprocess.Popen(
                    # -I -S: no site, no PYTHON* variables; the loop imports nothing.
                    [sys.executable, "-I", "-S", "-c", _BUSY_CODE],
                    stdin=subprocess.DEVNULL,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.DEVNULL,
                )
            )
        _await_spinning(procs, start_s)
        yield procs
    finally:
        _stop(procs)


def _await_spinning(procs: Sequence[subprocess.Popen], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    with selectors.DefaultSelector() as sel:
        for p in procs:
            assert p.stdout is not None
            sel.register(p.stdout, selectors.EVENT_READ)
        pending = len(procs)
        while pending:
            left = deadline - time.monotonic()
            if left <= 0:
                raise BenchError(f"under-load: busy processes not running after {timeout:.0f} s")
            for key, _ in sel.select(left):
                if not key.fileobj.readline():  # type: ignore[union-attr]
                    raise BenchError("under-load: a busy process exited as it started")
                sel.unregister(key.fileobj)
                pending -= 1


def _stop(procs: Sequence[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.kill()
    for p in procs:
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(BUSY_STOP_S)
        if p.stdout is not None:
            p.stdout.close()


def load_average() -> float | None:
    """The 1-minute load average (None where there is none): how quiet "quiet" was. The
    ``under-load`` ratio is against whatever else the machine runs, which a shared machine's
    quiet timings include."""
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return None


def quiet_and_loaded(
    fn: Callable[[], object], runs: int, warmup: int, budget_s: float, busy: int
) -> tuple[list[float], list[float]]:
    """:func:`_times` of ``fn``, first quietly, then while ``busy`` busy processes compete."""
    quiet = _times(fn, runs, warmup, budget_s)
    with busy_processes(busy):
        loaded = _times(fn, runs, warmup, budget_s)
    return quiet, loaded


def numba_threads() -> dict[str, Any]:
    """The thread count numba runs parallel kernels with and its threading layer (``None``
    before any parallel kernel has run)."""
    import numba

    try:
        layer: str | None = str(numba.threading_layer())
    except ValueError:  # no threading layer started yet
        layer = None
    return {"numba_threads": int(numba.get_num_threads()), "threading_layer": layer}


def under_load_record(
    of: str,
    n: int,
    density: str,
    quiet: Sequence[float],
    loaded: Sequence[float],
    busy: int,
    threads: Mapping[str, Any],
) -> dict:
    """One ``under-load`` sub-case: both medians (the loaded min and max beside them), their
    ratio loaded/quiet against the target, the busy processes and numba's threads."""
    quiet_median, loaded_median = statistics.median(quiet), statistics.median(loaded)
    ratio = loaded_median / quiet_median
    target = TARGETS[("under-load", None, None)]
    return {
        "case": "under-load",
        "of": of,
        "n": n,
        "density": density,
        "quiet_median_s": quiet_median,
        "median_s": loaded_median,
        "min_s": min(loaded),
        "max_s": max(loaded),
        "runs": len(loaded),
        "quiet_runs": len(quiet),
        "ratio": ratio,
        "target_ratio": target,
        "met": ratio <= target,
        "busy": busy,
        **threads,
    }


#: The ``under-load`` sub-cases: (the quiet case, N).
UNDER_LOAD = (("aoc-step", 4), ("aoc-step", 50), ("cells", 1000))


def _under_load_setups() -> Iterator[tuple[str, int, str, Callable[[], object], int]]:
    """(case, N, density, one call, warm-up calls) of each :data:`UNDER_LOAD` sub-case, set up
    as its quiet case is (``cells``: both of its densities), one at a time."""
    for of, n in UNDER_LOAD:
        if of == "aoc-step":
            yield of, n, "gaussian_mixture", _TeamStepper(n).step, 1
            continue
        region, densities = _cells_setup()
        for name, density in densities:
            yield of, n, name, _CellsCall(n, region, density), 2


def bench_under_load(runs: int, budget_s: float = 0.0, busy: int | None = None) -> list[dict]:
    """Each :data:`UNDER_LOAD` sub-case timed quietly and then against ``busy`` (default: one
    per core) busy processes, started anew for each so that the quiet timings stay quiet."""
    busy = busy or os.cpu_count() or 1
    out = []
    for of, n, density, fn, warmup in _under_load_setups():
        load = load_average()
        quiet, loaded = quiet_and_loaded(fn, runs, warmup, budget_s, busy)
        rec = under_load_record(of, n, density, quiet, loaded, busy, numba_threads())
        rec["load_before"] = load
        out.append(rec)
    return out


# -- the report ------------------------------------------------------------------------------


#: The speed reference's loop: ``sum(i * i for i in range(...))`` in the interpreter.
SPEED_REFERENCE_N = 5_000_000


def speed_reference(repeats: int = 3, n: int | None = None) -> float:
    """Seconds for a fixed pure-Python loop (``n``, default :data:`SPEED_REFERENCE_N`, squares
    summed), the best of ``repeats``: how fast this machine is *now*. A shared VM's speed
    moves by half within minutes (the 2-core VM: 0.30 s fast, 0.45–0.50 s slow), so a bench's
    figures carry it, taken before and after, and figures are compared only where it agrees."""
    count = SPEED_REFERENCE_N if n is None else n
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        sum(i * i for i in range(count))
        best = min(best, time.perf_counter() - t0)
    return best


def machine_info() -> dict[str, Any]:
    """Where the numbers were measured."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions = {}
    for pkg in ("anchorcov", "numpy", "scipy", "numba", "pyarrow", "matplotlib"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    return {
        "cores": os.cpu_count(),
        "cpu": cpu,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "packages": versions,
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }


def slopes(cases: Sequence[dict], from_n: int = DISK_FROM) -> list[dict]:
    """Least-squares log-log slope of the median time against N for N ≥ ``from_n``."""
    out = []
    groups: dict[tuple[str, str], list[tuple[int, float]]] = {}
    for c in cases:
        timed = c["case"] in ("cells", "aoc-step", "cvt-step", "safety", "safety-filter")
        if c.get("n") and "median_s" in c and timed:
            groups.setdefault((c["case"], c["density"]), []).append((c["n"], c["median_s"]))
    for (case, density), pts in groups.items():
        big = [(n, t) for n, t in pts if n >= from_n]
        if len(big) < 2:
            continue
        x = np.log([n for n, _ in big])
        y = np.log([t for _, t in big])
        slope = float(np.polyfit(x, y, 1)[0])
        out.append(
            {
                "case": case,
                "density": density,
                "from_n": from_n,
                "slope": slope,
                "target": SLOPE_TARGET,
                "met": slope <= SLOPE_TARGET,
            }
        )
    return out


@dataclass(frozen=True)
class BenchPlan:
    """What to run: the cases and the repetitions of each kind."""

    cases: tuple[str, ...]
    runs: int
    reproduce_trials: int
    runtime_steps: int = 60
    budget_s: float = TIME_BUDGET_S
    first_runs: int = 3  # empty-cache repetitions of each first-run and fresh-clone case

    @classmethod
    def make(cls, quick: bool, only: Sequence[str] = ()) -> BenchPlan:
        cases = tuple(only) if only else CASES
        budget = QUICK_TIME_BUDGET_S if quick else TIME_BUDGET_S
        return cls(
            cases, 5 if quick else 21, 2 if quick else 10, 20 if quick else 60, budget,
            1 if quick else 3,
        )  # fmt: skip


def run_bench(plan: BenchPlan, progress: Callable[[str], None] = lambda _: None) -> dict:
    """Run the planned cases; returns ``{"machine": …, "cases": […], "slopes": […]}``; the
    machine's ``speed_reference_s`` is :func:`speed_reference` before and after the cases."""
    before = speed_reference()
    cases: list[dict] = []
    for case in plan.cases:
        progress(case)
        if case == "cells":
            cases += bench_cells(plan.runs, budget_s=plan.budget_s)
        elif case == "aoc-step":
            cases += bench_aoc_step(plan.runs, budget_s=plan.budget_s)
        elif case == "aoc-kf-step":
            cases += bench_estimator(plan.runs, budget_s=plan.budget_s)
        elif case == "cvt-step":
            cases += bench_cvt_step(plan.runs, budget_s=plan.budget_s)
        elif case == "reproduce":
            cases += bench_reproduce(plan.reproduce_trials)
        elif case == "memory":
            cases += bench_memory()
        elif case == "cold-start":
            cases += bench_cold_start(3 if plan.runs < 10 else 5)
        elif case == "runtime":
            cases += bench_runtime(plan.runtime_steps)
        elif case == "node":
            cases += _or_error(case, partial(bench_node, 5.0 if plan.runs < 10 else 15.0))
        elif case == "safety":
            cases += bench_safety(plan.runs, budget_s=plan.budget_s)
        elif case == "under-load":
            cases += _or_error(case, partial(bench_under_load, plan.runs, plan.budget_s))
        elif case == "view-export":
            cases += _or_error(case, partial(bench_view_export, 3 if plan.runs < 10 else 5))
        elif case == "view-fps":
            cases += _or_error(case, bench_view_fps)
        elif case in FIRST_RUNS:
            cases += _or_error(case, partial(bench_first_run, case, plan.first_runs))
        elif case == "compile-all":
            cases += _or_error(case, bench_compile_all)
        elif case in OPT_IN_CASES:
            from .bench_clone import bench_fresh_clone

            cases += _or_error(case, partial(bench_fresh_clone, case, plan.first_runs))
        else:
            allowed = ", ".join((*CASES, *OPT_IN_CASES))
            raise ValueError(f"bench: unknown case {case!r}; allowed: {allowed}")
    machine = machine_info() | {"speed_reference_s": [before, speed_reference()]}
    return {"machine": machine, "cases": cases, "slopes": slopes(cases)}


def _or_error(case: str, bench: Callable[[], list[dict]]) -> list[dict]:
    """``bench()``, or the one :func:`error_record` of what stopped it."""
    try:
        return bench()
    except BenchError as exc:
        return [error_record(case, str(exc))]


def _seconds(x: float) -> str:
    if x < 1e-3:
        return f"{x * 1e6:.1f} µs"
    if x < 1.0:
        return f"{x * 1e3:.2f} ms"
    return f"{x:.2f} s"


def table_rows(report: dict) -> list[list[str]]:
    """Rows of the printed table: case, N, density, median, min, max, runs, target. A case
    with a p99 (``runtime``) gets a second row, ``"<case> p99"``, with the p99 in the median
    column; ``compile-all`` gets its wall seconds and its most expensive kernels as rows below
    (each kernel's exclusive seconds in the median column, its signatures in the density one);
    an ``under-load`` row is the loaded timing with the ratio to the quiet median as its target,
    and numba's threads follow its first row; a case that could not be measured shows its
    error in the target column; slopes come last."""
    rows = []
    threads_shown = False
    for c in report["cases"]:
        n = "" if c.get("n") is None else str(c["n"])
        # The first-run cases have no density; their scenario names what they ran.
        density = c.get("density") or c.get("scenario") or ""
        if "error" in c:
            rows.append([c["case"], n, density, "error", "", "", str(c["runs"]), f"✗ {c['error']}"])
            continue
        if "cpu_s" in c:
            rows += _compile_rows(c)
            continue
        if "peak_mb" in c:
            med = lo = hi = f"{c['peak_mb']:.0f} MB"
            target = f"≤ {c['target_mb']:.0f} MB" if "target_mb" in c else ""
        else:
            med, lo, hi = _seconds(c["median_s"]), _seconds(c["min_s"]), _seconds(c["max_s"])
            target = f"≤ {_seconds(c['target_s'])}" if "target_s" in c else ""
        if "ratio" in c and "unfiltered_median_s" in c:
            target = (
                f"×{c['ratio']:.2f} of unfiltered {_seconds(c['unfiltered_median_s'])}, "
                f"{_seconds(c['per_robot_s'])}/robot"
            )
            if "exact_anchor_ratio" in c:
                target += f", ×{c['exact_anchor_ratio']:.2f} with exact detections"
            if "target_ratio" in c:
                target += f", ≤ ×{c['target_ratio']:g}"
        elif "ratio" in c:
            target = (
                f"×{c['ratio']:.2f} of quiet {_seconds(c['quiet_median_s'])}, "
                f"≤ ×{c['target_ratio']:g}"
            )
        if "size_mb" in c:
            target += f", {c['size_mb']:.1f} MB ≤ {c['target_mb']:g} MB"
        if "fps" in c:
            target += f" ({c['fps']:.0f} frames/s, ≥ 30)"
        if "median_cpu_s" in c:  # a fresh clone's make: the machine's work beside its wall time
            target = f"CPU {_seconds(c['median_cpu_s'])}, " + target
        if "met" in c:
            target += " ✓" if c["met"] else " ✗"
        case = f"{c['case']} {c['of']}" if "of" in c else c["case"]
        rows.append([case, n, density, med, lo, hi, str(c["runs"]), target])
        if "quiet_median_s" in c and not threads_shown:
            threads_shown = True
            layer = c.get("threading_layer") or "no threading layer started"
            rows.append(
                [
                    "under-load numba",
                    "",
                    f"{c.get('numba_threads')} threads, {layer}",
                    "",
                    "",
                    "",
                    "",
                    f"{c['busy']} busy processes",
                ]
            )
        if "p99_s" in c:
            # A second statistic of the same samples: its own row right below, its value in the
            # statistic column as the slope rows do.
            rows.append(
                [
                    f"{c['case']} p99",
                    n,
                    c.get("density") or "",
                    _seconds(c["p99_s"]),
                    "",
                    "",
                    str(c["runs"]),
                    "",
                ]
            )
    for s in report["slopes"]:
        mark = " ✓" if s["met"] else " ✗"
        rows.append(
            [
                f"slope {s['case']}",
                f"≥{s['from_n']}",
                s["density"],
                f"{s['slope']:.2f}",
                "",
                "",
                "",
                f"≤ {s['target']}{mark}",
            ]
        )
    return rows


def _compile_rows(c: dict) -> list[list[str]]:
    """The ``compile-all`` record's rows: CPU seconds against the target, wall seconds, then
    one row per expensive kernel."""
    mark = " ✓" if c["met"] else " ✗"
    rows = [
        [c["case"], "", "CPU", _seconds(c["cpu_s"]), "", "", str(c["runs"]),
         f"≤ {_seconds(c['target_cpu_s'])} CPU{mark}"],
        [f"{c['case']} wall", "", f"{c.get('jobs')} job(s)", _seconds(c["wall_s"]), "", "",
         str(c["runs"]), f"{c['kernel_count']} kernels, {c['signature_count']} signatures"],
    ]  # fmt: skip
    for k in c["top_kernels"]:
        sigs = f"{k['signatures']} signature" + ("" if k["signatures"] == 1 else "s")
        rows.append([f"  {k['kernel']}", "", sigs, _seconds(k["exclusive_s"]), "", "", "", ""])
    return rows


def draw(report: dict, path: Path) -> None:
    """Step time against N on log-log axes (median, min–max bars) with a slope-1 guide."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4), constrained_layout=True)
    groups: dict[str, list[dict]] = {}
    for c in report["cases"]:
        if c["case"] in ("cells", "aoc-step", "cvt-step") and "median_s" in c:
            groups.setdefault(f"{c['case']} ({c['density']})", []).append(c)
    for label, cs in groups.items():
        cs = sorted(cs, key=lambda c: c["n"])
        n = np.array([c["n"] for c in cs], dtype=float)
        med = np.array([c["median_s"] for c in cs])
        err = np.array([[m - c["min_s"], c["max_s"] - m] for c, m in zip(cs, med, strict=True)]).T
        ax.errorbar(n, med, yerr=err, marker="o", capsize=3, label=label)
    if groups:
        ns = np.array([4.0, 1000.0])
        ref = (
            min(c["median_s"] for cs in groups.values() for c in cs if c["n"] == 1000)
            if any(c["n"] == 1000 for cs in groups.values() for c in cs)
            else 1e-3
        )
        ax.plot(ns, ref * ns / 1000.0, "k:", lw=1, label="slope 1")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("robots / points N")
    ax.set_ylabel("time per step (s)")
    m = report["machine"]
    ax.set_title(f"anchorcov bench: {m['cores']} cores, Python {m['python']}", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    if groups:  # e.g. ``--only runtime``: nothing to plot, and no legend to draw
        ax.legend(fontsize=8)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write(report: dict, out: Path) -> list[Path]:
    """``bench.json`` and ``bench.png`` in ``out`` (atomic: temporary file, then rename)."""
    out.mkdir(parents=True, exist_ok=True)
    target = out / "bench.json"
    tmp = target.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(report, indent=2) + "\n")
    os.replace(tmp, target)
    figure = out / "bench.png"
    tmp_png = out / "bench.tmp.png"
    draw(report, tmp_png)
    os.replace(tmp_png, figure)
    return [target, figure]
