"""``anchorcov warm``: compile, ahead of need, the kernels the simulating commands use.

A first run on an empty kernel cache spends a minute or more compiling (issue 15); ``make``
runs ``anchorcov warm`` after installing so that the first ``make reproduce`` or ``make test``
finds the cache full, and a user can run it on a new machine or container.

What to compile is not a list of kernels (it would fall behind the kernels as they change) but
a list of tiny runs, :func:`workloads`, derived from data:

- every shipped scenario × every method, each cut to :data:`STEPS` steps and one trial by the
  same ``--set`` overrides a user would type, along every path a run can take: ``engine`` (the
  stepper the engine picks, as ``run``, ``sweep`` and ``reproduce`` do), ``replay`` (a
  re-simulation with an observer and the own views of a robot, as ``reproduce``'s figures and
  ``animate`` do) and ``per-agent`` (one :class:`~anchorcov.agent.agent.CoverageAgent` per
  robot, the reference path, which the robot processes of ``launch`` run);
- the settings a scenario's ``[sweep]`` switches on that its base configuration does not: for
  each swept key, the grid point with each distinct value, where numbers count by their two ends
  (the largest robot count of a sweep reaches the large-team, parallel code; an anchor noise of 0
  the exact one);
- with ``--bench``, the bench's set-ups at the ends of its size ranges (:mod:`anchorcov.bench`):
  sizes and a disk graph no scenario reaches, and the threaded (large-team) kernels. Without it,
  ``warm`` compiles what ``reproduce`` can use (the bench's ``compile-all`` case measures that).

A new scenario file or sweep key is covered without a change here; a setting that no shipped
scenario, sweep or bench case uses (unicycle dynamics, a ring graph, a lossy network) compiles
its own kernels on first use, as before. Two steps are enough: after a warm, full runs of every
scenario, ``reproduce``, ``animate`` and the bench's step cases compiled nothing
(``tools/compile_profile.py``).

The workloads run in worker processes (a spawned pool, each with numba's thread count: which
kernels a run compiles depends on it), in stages (:func:`_stages`): most kernels are shared, and
two workers compiling the same ones at once only do it twice, so the first two workloads
(:data:`_SEEDS`) and the first engine run of each density kind run alone, except for one
workload of the density kernels, which call nothing the first run compiles and run beside it;
then the rest on every worker. Each records what it compiled (:mod:`anchorcov._compile_events`),
which ``--profile FILE`` writes out.

:func:`compiling_ahead` uses parts of the same: a first ``run`` has a helper process compile what
the run needs later (a mixture's density kernels; on a cold cache, the team's first steps) while
the run compiles the Voronoi walk and the optimum H* it needs first.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import resource
import signal
import subprocess
import sys
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import _jitcache, _signals

# aoc-kf runs aoc's kernels (its anchor filter is compiled into every method's step).
from ._terminal import PAPER_METHODS as METHODS

__all__ = [
    "AHEAD_JOBS",
    "AHEAD_KINDS",
    "CUT",
    "PATHS",
    "STEPS",
    "WarmFailed",
    "WarmReport",
    "Workload",
    "ahead_jobs",
    "bench_workloads",
    "cache_bytes",
    "compiling_ahead",
    "run_warm",
    "sweep_variants",
    "workloads",
    "write_profile",
]

#: Control steps of a warm run: the first step runs consensus to agreement, the second is a
#: steady one; nothing compiles later in a run that these two have not compiled.
STEPS = 2
#: The overrides that cut a shipped scenario to a warm run (the plot keys only keep it valid:
#: its frames and shown trials must lie within the steps and trials).
CUT = (f"steps={STEPS}", "trials=1", "plot.frames=[]", "plot.trials_shown=1")
#: How a run can be stepped (see the module docstring); "bench" marks the bench's set-ups.
PATHS = ("engine", "replay", "per-agent")
#: The path of the density kernels of every shipped density kind (:func:`_density_moments`), run
#: beside the first engine run (:func:`_stages`).
DENSITY = "density"


class WarmFailed(Exception):
    """A workload failed (its kernels could not be compiled or run): one line, the workload's."""


@dataclass(frozen=True)
class Workload:
    """One tiny run: a shipped scenario with overrides, a method and a path; or, with ``path``
    ``"bench"``, a bench case (``scenario``) at ``sizes``."""

    scenario: str
    method: str
    path: str
    overrides: tuple[str, ...] = ()
    sizes: tuple[int, ...] = ()

    @property
    def label(self) -> str:
        if self.path == "bench":
            return f"bench {self.scenario} N={','.join(map(str, self.sizes))}"
        if self.path == DENSITY:
            return "the density kernels of every density kind"
        extra = [o for o in self.overrides if o not in CUT]
        return " ".join([w for w in (self.scenario, self.method, self.path) if w] + extra)

    def run(self) -> None:
        """Run it here (in a worker): whatever it needs compiles or loads from the cache."""
        if self.path == "bench":
            _run_bench(self.scenario, self.method, self.sizes)
            return
        if self.path == DENSITY:
            for s in _one_per_density_kind():
                _density_moments(s)
            return
        from .experiments.config import load_scenario

        s = load_scenario(self.scenario, self.overrides)
        if self.path == "engine":
            from .experiments.runner import simulate

            simulate(s, self.method, s.seed)
        elif self.path == "per-agent":
            from .experiments.runner import simulate

            simulate(s, self.method, s.seed, batched=False)
        elif self.path == "replay":
            from .reports.figures.replay import density_grid, record_run

            snaps = record_run(s, self.method, s.seed, lambda _: True, (0,), final=True)
            for snap in snaps[:1] + snaps[-1:]:
                box = snap.workspace.vertices
                density_grid(snap.density, box.min(axis=0), box.max(axis=0), 4)
        else:
            raise ValueError(f"warm: unknown path {self.path!r}; allowed: {', '.join(PATHS)}")


def _one_per_density_kind() -> list[Any]:
    """The first shipped scenario of each density kind, mixtures first (they compile longest),
    cut as every warm run is."""
    from .experiments.config import list_scenarios, load_scenario

    kinds: dict[str, Any] = {}
    for name in list_scenarios():
        s = load_scenario(name, CUT)
        kinds.setdefault(s.density.kind, s)
    return sorted(kinds.values(), key=lambda s: s.density.kind == "uniform")


def _density_moments(s: Any) -> None:
    """The moments of the scenario's true density over the four quarters of its workspace, as
    the metrics take them (both with and without the cost) and, for a mixture, as the robots'
    step takes its centroids: the density's kernels, none of the Voronoi walk's."""
    import numpy as np

    from .experiments.runner import build_density
    from .geometry import GaussianMixture, Square, cell_moments_packed
    from .geometry.gaussian import mixture_centroid_moments_into

    density = build_density(s)
    square = Square(s.anchor.position, s.workspace.radius, s.workspace.angle).vertices
    centre = square.mean(axis=0)
    cells = []
    for k in range(4):  # the quarter at corner k: corner, edge midpoint, centre, edge midpoint
        a, b, d = square[k], square[(k + 1) % 4], square[(k - 1) % 4]
        cells.append([a, (a + b) / 2, centre, (a + d) / 2])
    flat = np.ascontiguousarray(np.concatenate(cells), dtype=np.float64)
    offsets = np.arange(0, 17, 4, dtype=np.int64)
    about = np.ascontiguousarray([np.mean(c, axis=0) for c in cells], dtype=np.float64)
    for need_cost in (True, False):
        cell_moments_packed(flat, offsets, density, about, need_cost=need_cost)
    # A moving mixture's step takes its base mixture's table, moved (MovingGaussian.at).
    mixture = density if isinstance(density, GaussianMixture) else getattr(density, "base", None)
    if isinstance(mixture, GaussianMixture):
        # As the team's step calls it: spans None, not omitted (one signature).
        mass, first = np.zeros(4), np.zeros((4, 2))
        mixture_centroid_moments_into(flat, offsets, about, mixture.table, mass, first, None)


# -- compiling ahead of a first run -----------------------------------------------------------

#: The density kinds whose own kernels are worth a helper process: a Gaussian mixture's moments
#: (about 19 s of compiling, measured, all of it independent of the Voronoi walk's trunk).
AHEAD_KINDS = ("gaussian_mixture", "moving_gaussian")
# A cached mixture kernel's index file: numba names it <module>.<function>-<line>.py<ver>.nbi.
_MIXTURE_INDEX = "mixture._mixture_core-*.nbi"
#: What a helper can compile ahead of a run: ``density``, the density's kernels
#: (:func:`_density_moments`); ``steps``, the team's first steps without the metrics
#: (:func:`_team_steps`).
AHEAD_JOBS = ("density", "steps")


def ahead_jobs(s: Any, cores: int | None = None) -> tuple[str, ...]:
    """What :func:`compiling_ahead`'s helper compiles for scenario ``s`` (:data:`AHEAD_JOBS`;
    empty: no helper). Only with a second usable core to compile on and a cache the helper can
    write to (what it compiles must outlast it); then ``density`` for a mixture density whose
    kernels are not in the cache yet (this version's, or numba's fallback beside the sources),
    and ``steps`` on a cold cache (:func:`anchorcov._jitcache.is_cold`: nothing compiled for
    these sources yet) where compiles are locked (:mod:`anchorcov._compile_lock` installed):
    the team's step shares the Voronoi walk with the run's first work, which without the lock
    both processes would compile."""
    from . import _compile_lock
    from .experiments.tasks import default_jobs

    if (cores or default_jobs()) < 2:
        return ()
    target = _jitcache.cache_dir()
    existing = next((p for p in (target, *target.parents) if p.exists()), None)
    if existing is None or not os.access(existing, os.W_OK):
        return ()
    jobs: list[str] = []
    if s.density.kind in AHEAD_KINDS:
        places = (target, Path(_jitcache.__file__).parent)
        if not any(_jitcache.index_files(place, _MIXTURE_INDEX) for place in places):
            jobs.append("density")
    # Whether this process has the lock (install(), as prepare() calls it: False where numba's
    # internals are not the ones it knows); the helper, an anchorcov process too, has it then.
    if _compile_lock.install() and _jitcache.is_cold():
        jobs.append("steps")
    return tuple(jobs)


@contextlib.contextmanager
def compiling_ahead(
    s: Any, methods: Sequence[str] = ()
) -> Iterator[subprocess.Popen[bytes] | None]:
    """While the block runs, compile in a helper process what scenario ``s``'s run of
    ``methods`` needs later than first (:func:`ahead_jobs`): the density's kernels, which the
    Voronoi walk never calls, and the team's step (:func:`_team_steps`), which a run reaches
    only after the optimum H* (the Lloyd iteration over the walk) that it computes first. The
    run's process compiles the walk and H*, and finds the rest in the cache when it gets there,
    or waits for the helper's compile of a kernel it needs (:mod:`anchorcov._compile_lock`)
    rather than compiling it too. Yields the helper (None when there is none). When the block
    ends the helper is ended if it has not finished (what it compiled is in the cache; a kernel
    it was compiling is compiled by the run, or by the next one). Only compiling moves to the
    helper: the run's path and results do not depend on what is compiled.

    The helper is a new interpreter (not a multiprocessing child, which would import the
    caller's ``__main__`` again), with no output (its standard streams are the null device),
    ignoring Ctrl-C (the run decides) and ending itself once this process is gone, also when
    this one ends by ``os._exit``. A helper that cannot start is no helper: the run compiles
    everything itself, as it would on one core."""
    jobs = ahead_jobs(s)
    if not jobs:
        yield None
        return
    from .experiments.config import scenario_to_dict

    task = {"scenario": scenario_to_dict(s), "jobs": list(jobs), "methods": list(methods)}
    helper: subprocess.Popen[bytes] | None = None
    try:
        # This interpreter and environment: it imports the anchorcov this process imported,
        # unless this process changed its own path (then it fails, silently, and the run
        # compiles everything itself).
        with contextlib.suppress(OSError, ValueError):
            helper = subprocess.Popen(
                [sys.executable, "-c", _AHEAD_CODE, str(os.getpid())],
                stdin=subprocess.PIPE,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            assert helper.stdin is not None
            helper.stdin.write(json.dumps(task).encode())
            helper.stdin.close()
        yield helper
    finally:
        if helper is not None:
            _end(helper)


_AHEAD_CODE = "from anchorcov.warm import _ahead_main; _ahead_main()"


def _end(helper: subprocess.Popen[bytes]) -> None:
    """Terminate ``helper`` if it still runs, and reap it (SIGKILL after 10 s)."""
    if helper.poll() is None:
        with contextlib.suppress(OSError):
            helper.terminate()
    try:
        helper.wait(timeout=10)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(OSError):
            helper.kill()
        helper.wait(timeout=10)


def _ahead_main() -> None:
    """The helper of :func:`compiling_ahead`: its task (JSON on standard input: the scenario,
    the jobs, the run's methods), each job in :data:`AHEAD_JOBS`' order; exit status 0 once
    their kernels are compiled or loaded, 1 (a traceback to the null device) if anything failed,
    which leaves the run to compile them."""
    from .experiments.config import scenario_from_dict
    from .experiments.tasks import start_worker

    start_worker(int(sys.argv[1]))
    warnings.simplefilter("ignore")
    task = json.loads(sys.stdin.read())
    s = scenario_from_dict(task["scenario"])
    jobs = set(task["jobs"])
    if "density" in jobs:
        _density_moments(s)
    if "steps" in jobs:
        _team_steps(s, task["methods"])


class _Unrecorded:
    """What :func:`~anchorcov.sim.engine.drive` records into, for :func:`_team_steps`: nothing
    (the metrics, H* among them, are the run's own first work)."""

    converged_step = None

    def step(self, step: int, report: Any) -> None:
        pass

    def snapshot(self) -> None:
        pass


def _team_steps(s: Any, methods: Sequence[str]) -> None:
    """The first :data:`STEPS` steps of each of ``methods`` on scenario ``s`` (its seed), as a
    run steps them (:func:`~anchorcov.sim.engine.drive` with the stepper a run picks), and no
    metrics: the team's kernels (the fused step, the act, consensus and anchor kernels, the
    cells), not the optimum H* a run computes before its first step."""
    from dataclasses import replace
    from typing import cast

    from .experiments.runner import prepare
    from .sim.engine import Recorder, drive, stepper_for
    from .sim.network import InProcessBus

    for method in methods:
        t = prepare(s, method, s.seed)
        spec = replace(t.spec, steps=min(t.spec.steps, STEPS))
        stepper = stepper_for(t.world, t.agents, spec, InProcessBus(spec.drop, t.rngs["network"]))
        drive(t.world, stepper, spec, cast(Recorder, _Unrecorded()))


def _run_bench(case: str, method: str, sizes: tuple[int, ...]) -> None:
    from . import bench

    if case == "cells":
        bench.bench_cells(1, sizes)
    elif case == "aoc-step":
        bench.bench_aoc_step(1, sizes)
    elif case == "cvt-step":
        bench.bench_cvt_step(1, sizes)
    else:
        raise ValueError(f"warm: unknown bench case {case!r}")


# -- what to compile -----------------------------------------------------------------------------


def _ends(values: Sequence[Any]) -> list[Any]:
    """The distinct values of a swept list that can take different code: both ends of its
    numbers (a robot count's largest reaches the parallel paths), every other value."""
    numbers = [v for v in values if isinstance(v, int | float) and not isinstance(v, bool)]
    others = [v for v in values if v not in numbers]
    picked = [min(numbers), max(numbers)] if numbers else []
    out: list[Any] = []
    for v in [*picked, *others]:
        if v not in out:
            out.append(v)
    return out


def sweep_variants(name: str) -> list[tuple[str, ...]]:
    """The ``--set`` overrides of the grid points of scenario ``name`` that switch on what its
    base configuration does not: for every swept key and each of its distinct values
    (:func:`_ends`), the first grid point with that value, unless it equals the base."""
    from .experiments.config import load_scenario, scenario_to_dict, sweep_points

    base = load_scenario(name)
    if not base.sweep:
        return []
    plain = {k: v for k, v in scenario_to_dict(base).items() if k != "sweep"}
    points = sweep_points(base)
    out: list[tuple[str, ...]] = []
    for key, values in base.sweep:
        for value in _ends(values):
            point = next(p for p in points if dict(p.overrides)[key] == value)
            if {k: v for k, v in scenario_to_dict(point.scenario).items() if k != "sweep"} == plain:
                continue
            sets = tuple(f"{k}={json.dumps(v)}" for k, v in point.overrides)
            if sets not in out:
                out.append(sets)
    return out


def bench_workloads() -> list[Workload]:
    """The bench's set-ups at the two ends of its size ranges: its cells and steps call kernels
    directly, at sizes (and on a disk graph) no scenario reaches."""
    from . import bench

    cells = (min(bench.CELL_SIZES), max(bench.CELL_SIZES))
    steps = (min(bench.STEP_SIZES), max(bench.STEP_SIZES))
    return [
        Workload("cells", "", "bench", sizes=cells),
        Workload("aoc-step", "aoc", "bench", sizes=steps),
        Workload("cvt-step", "cvt", "bench", sizes=steps),
        # Not the memory case: its run is the aoc-step team's through the engine, whose steps
        # and metrics these and the scenarios' engine runs compile (measured: it compiled
        # nothing of its own, and its H* takes half a minute at N = 1000). The other cases
        # run commands in child processes: reproduce, cold-start and launch.
    ]


def workloads(bench: bool = False) -> list[Workload]:
    """Every warm workload (see the module docstring; the bench's set-ups with ``bench``), in
    the order they are handed out: the bench's cells or the first scenario's first engine run,
    then the next (the two seeds of :func:`run_warm`), then round robin over the bench and the
    scenarios, so that workers running at once work on different scenarios."""
    from .experiments.config import list_scenarios

    groups: list[list[Workload]] = [bench_workloads()] if bench else []
    for name in list_scenarios():
        variants = [(*CUT, *sets) for sets in sweep_variants(name)]
        # The engine's runs first, the sweep's larger ones among them: the longest go early.
        group = [Workload(name, m, "engine", o) for o in [CUT, *variants] for m in METHODS]
        group += [Workload(name, m, path, CUT) for path in PATHS[1:] for m in METHODS]
        groups.append(group)
    # Round robin over the groups: neighbours in the queue share the fewest kernels.
    out: list[Workload] = []
    for i in range(max(len(g) for g in groups)):
        out += [g[i] for g in groups if i < len(g)]
    return [*out, Workload("", "", DENSITY)]


# -- the workers ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Done:
    pid: int
    cpu_s: float  # the worker's own CPU seconds so far (user + system, all its threads)
    compiles: list[dict[str, Any]]
    workload: bool = True  # False: the worker only started (see _ready)


def _init_worker() -> None:
    from .experiments.tasks import start_worker

    # The worker started with SIGINT blocked (see _spawning), so that one arriving while it was
    # still importing did not print a traceback; ignored from now on, it can be let through.
    start_worker()
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    # The parent's display is the only output: a kernel's performance warning would break it.
    warnings.simplefilter("ignore")
    # numba's own thread count is kept, as the commands warmed for run with it: which kernels a
    # run compiles depends on it (a large team on one thread takes the serial paths,
    # geometry._parallel.spans_for), and a warm run is too short for two workers' threads to
    # contend for long.
    from . import geometry  # noqa: F401  (configures the cache, starts the threading layer)


def _run_one(w: Workload) -> _Done:
    from ._compile_events import recording

    with recording() as compiles:
        w.run()
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return _Done(
        os.getpid(),
        usage.ru_utime + usage.ru_stime,
        [{**c.as_dict(), "workload": w.label} for c in compiles],
    )


# -- the command ---------------------------------------------------------------------------------


@dataclass
class WarmReport:
    """What a warm did: the profile's fields, and where the cache is."""

    wall_s: float
    cpu_s: float
    jobs: int
    kernels: list[dict[str, Any]] = field(default_factory=list)
    cache: Path | None = None

    @property
    def compiled(self) -> int:
        """Distinct signatures compiled (two workers may compile the same one)."""
        return len({(k["kernel"], k["signature"]) for k in self.kernels})

    def profile(self) -> dict[str, Any]:
        """The ``--profile`` JSON: ``{"wall_s", "cpu_s", "jobs", "kernels": [{"kernel",
        "signature", "inclusive_s", "exclusive_s", "worker"}, …]}``."""
        return {
            "wall_s": self.wall_s,
            "cpu_s": self.cpu_s,
            "jobs": self.jobs,
            "kernels": self.kernels,
        }

    def summary(self) -> str:
        where = "numba's default (__pycache__ beside the sources)"
        size = ""
        if self.cache is not None:
            where, size = str(self.cache), f", {_size_text(cache_bytes(self.cache))}"
        workers = "1 worker" if self.jobs == 1 else f"{self.jobs} workers"
        return (
            f"compiled {self.compiled} kernels in {self.wall_s:.1f} s ({self.cpu_s:.1f} s of CPU, "
            f"{workers}); cache: {where}{size}"
        )


def cache_bytes(directory: Path) -> int:
    """Bytes of numba's cache files (index ``.nbi``, code ``.nbc``) under ``directory``."""
    total = 0
    with contextlib.suppress(OSError):
        for path in directory.rglob("*.nb[ic]"):
            with contextlib.suppress(OSError):
                total += path.stat().st_size
    return total


def _size_text(n: int) -> str:
    if n < 1024**2:
        return f"{n / 1024:.0f} kB"
    return f"{n / 1024**2:.1f} MB"


# How often the parent looks for a deferred Ctrl-C while no workload finishes.
_POLL_S = 0.1

# The first workloads of :func:`workloads` run alone, one after the other, before the rest are
# shared out: the bench's cells (the Voronoi walk and the moments of every density kind, which
# every run calls) and the first engine run (the team's and the engine's step kernels, which
# inline much of the same code again). Measured (2 cores, shared): with every workload shared
# out from the start, both workers compiled that common trunk at once, 113 of 196 signatures
# twice, 320 s of CPU against 182 s for one worker; once it is in the cache, the other
# workloads compile little and only that part is worth running in parallel. Only the density
# workloads run beside the first seed: a Gaussian mixture's moment kernels (about 19 s of
# compiling, measured) call nothing of that trunk, and every run and metric calls them.
_SEEDS = 2


def _stages(todo: Sequence[Workload]) -> list[list[Workload]]:
    """``todo`` in the stages :func:`run_warm` runs one after another, the workloads of a stage
    at once: the first workload beside the density one (which needs none of its kernels; after
    the bench's cells, which compile every density's moments, it goes with the rest), then the
    second, then the first engine run of each density kind not run yet, each alone (a kind's
    step and centroid signatures are its own: two workers given the same kind at once compiled
    them both, 10 s of CPU measured), then the rest. Every entry of ``todo`` once, duplicates
    too; a workload whose scenario does not load goes with the rest (its worker reports it)."""
    from .experiments.config import load_scenario

    densities = [k for k, w in enumerate(todo) if w.path == DENSITY]
    runs = [k for k, w in enumerate(todo) if w.path != DENSITY]
    if runs and todo[runs[0]].path == "bench":
        runs, densities = [*runs, *densities], []
    stages = [[*runs[:1], *densities], *[[k] for k in runs[1:_SEEDS]]]
    done = {*runs[:_SEEDS], *densities}

    def kind(k: int) -> str | None:
        w = todo[k]
        if w.path != "engine":
            return None
        try:
            return load_scenario(w.scenario, w.overrides).density.kind
        except Exception:  # reported by the worker that runs it
            return None

    kinds = {k: kind(k) for k in runs}
    seen = {kinds[k] for k in runs[:_SEEDS]}
    for k in runs:
        if k not in done and kinds[k] is not None and kinds[k] not in seen:
            seen.add(kinds[k])
            stages.append([k])
            done.add(k)
    stages.append([k for k in runs if k not in done])
    return [[todo[k] for k in stage] for stage in stages if stage]


def _ready() -> _Done:
    """A worker's first call when it gets no seed: it starts (imports, the threading layer)
    while the seeds run elsewhere, ready for the rest."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return _Done(os.getpid(), usage.ru_utime + usage.ru_stime, [], workload=False)


@contextlib.contextmanager
def _spawning() -> Iterator[None]:
    """Block SIGINT while the pool may start workers: a process inherits the blocked signal, so
    Ctrl-C in a worker's first second (imports, before :func:`_init_worker` ignores it) cannot
    raise there, and here it is only held back, delivered once the block ends. (The resource
    tracker is started the same way.)"""
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def run_warm(
    jobs: int,
    progress: Callable[[int, int], None] | None = None,
    todo: Sequence[Workload] | None = None,
) -> WarmReport:
    """Run ``todo`` (default :func:`workloads`, without the bench) in ``jobs`` worker
    processes, stage after stage (:func:`_stages`).

    ``progress(done, total)`` is called with 0 first and after every workload. Raises
    :class:`WarmFailed` when a workload fails, KeyboardInterrupt (or ``Terminated``) on Ctrl-C
    or SIGTERM, after the workers have been ended either way."""
    from .experiments.tasks import pool_closing, spawn_pool

    todo = list(workloads() if todo is None else todo)
    workers = max(1, min(jobs, len(todo)))
    stages = _stages(todo)
    start = time.perf_counter()
    cpu: dict[int, float] = {}
    index: dict[int, int] = {}
    kernels: list[dict[str, Any]] = []
    finished_workloads = 0
    if progress is not None:
        progress(0, len(todo))
    with _spawning():
        pool = spawn_pool(workers, _init_worker)
    # As the sweep's pool does: signals become a flag, checked between the pool's calls only
    # (an interruption inside concurrent.futures.wait can leave its locks held).
    with _signals.deferred() as interrupted, pool_closing(pool):
        pending: dict[Future[_Done], Workload | None] = {}
        for number, stage in enumerate(stages):
            with _spawning():
                pending.update({pool.submit(_run_one, w): w for w in stage})
                if number == 0:
                    # The pool starts a worker per call it cannot hand to an idle one.
                    idle = max(0, workers - len(stage))
                    pending.update({pool.submit(_ready): None for _ in range(idle)})
            while pending:
                interrupted.raise_if_set()
                done, _ = wait(pending, timeout=_POLL_S, return_when=FIRST_COMPLETED)
                # An interruption first: it may be what ended a worker.
                interrupted.raise_if_set()
                for future in done:
                    result = _result(future, pending.pop(future))
                    worker = index.setdefault(result.pid, len(index))
                    cpu[result.pid] = max(cpu.get(result.pid, 0.0), result.cpu_s)
                    kernels += [{**k, "worker": worker} for k in result.compiles]
                    if result.workload and progress is not None:
                        finished_workloads += 1
                        progress(finished_workloads, len(todo))
    wall = time.perf_counter() - start
    return WarmReport(wall, math.fsum(cpu.values()), workers, kernels, _cache_location())


def _result(future: Future[_Done], w: Workload | None) -> _Done:
    what = "starting" if w is None else w.label
    try:
        return future.result()
    except BrokenProcessPool as exc:
        raise WarmFailed(
            f"warm: {what}: a worker process died ({exc}); out of memory? try fewer --jobs"
        ) from None
    except Exception as exc:
        detail = str(exc).splitlines()[0] if str(exc) else ""
        raise WarmFailed(f"warm: {what}: {type(exc).__name__}: {detail}") from exc


def _cache_location() -> Path | None:
    """The directory numba caches into in this process (prepared as the workers prepare it), or
    None where it fell back to ``__pycache__`` beside the sources."""
    target = _jitcache.prepare()
    if target is not None:
        return target
    chosen = os.environ.get("NUMBA_CACHE_DIR")
    return Path(chosen) if chosen else None


def write_profile(report: WarmReport, path: Path) -> None:
    """The profile JSON into ``path``, whole or not at all (a temporary file, then a rename)."""
    partial = path.with_name(f".{path.name}.partial-{os.getpid()}")
    try:
        partial.write_text(json.dumps(report.profile(), indent=1) + "\n", encoding="utf-8")
        os.replace(partial, path)
    finally:
        with contextlib.suppress(OSError):
            partial.unlink()
