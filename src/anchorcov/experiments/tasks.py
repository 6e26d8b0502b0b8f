"""Sweeps as tasks: every (scenario, sweep point, method, trial seed) is one task.

:func:`run_task` is the only code that runs in a worker. It is a top-level function of plain,
picklable data (a :class:`Task` holds the point's validated :class:`Scenario`), so the same task
runs unchanged in this process, in a local ``spawn`` process pool or on a Dask distributed
cluster. Workers only compute; the calling process writes every file (the worker may be on
another machine, and one writer keeps the atomic-write and finished-marker rules in one place),
so the files do not depend on which executor ran the task.

:func:`run_sweeps` plans the tasks of one or more scenarios, refuses a results directory made
with another configuration before anything runs, skips finished tasks (whose files verify, see
:mod:`anchorcov.experiments.verify`), runs the rest, damaged ones included, and writes them as
they finish (see :mod:`anchorcov.experiments.results` for the layout).
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import _signals
from .config import Scenario, SweepPoint, scenario_to_dict, sweep_points
from .results import (
    PointInfo,
    ResultsDir,
    ResultsError,
    step_columns,
    steps_table,
    task_id,
    timestamp,
)
from .runner import preflight, simulate
from .verify import adopt_unrecorded, check_recorded, check_task

__all__ = [
    "SweepError",
    "SweepPlan",
    "SweepReport",
    "Task",
    "TaskFailed",
    "TaskOutput",
    "default_jobs",
    "parse_dask_address",
    "plan_sweep",
    "run_sweeps",
    "run_task",
]

Progress = Callable[[int, int], None]
"""``progress(done, total)``: called once with ``done = 0`` and after every finished task."""

_DASK_ADDRESS = re.compile(
    r"(?P<scheme>tcp|tls)://(?P<host>\[[0-9A-Fa-f:.]+\]|[^\s:/\[\]]+):(?P<port>\d{1,5})"
)
_DASK_CONNECT_TIMEOUT_S = 10


class SweepError(Exception):
    """A sweep that cannot start or go on (bad executor settings, unreachable cluster).

    The message is one line."""


class TaskFailed(SweepError):
    """A task raised in its worker; ``cause`` is the worker's exception (None if it died)."""

    def __init__(self, message: str, cause: BaseException | None = None) -> None:
        super().__init__(message)
        self.cause = cause


# --- tasks ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Task:
    """One unit of work: a method on a sweep point's scenario with one trial seed."""

    scenario_name: str
    point: int
    method: str
    seed: int
    scenario: Scenario  # the point's scenario (base with the point's overrides applied)

    @property
    def task_id(self) -> str:
        """``<scenario>/<method>/p<point>-s<seed>``."""
        return task_id(self.scenario_name, self.method, self.point, self.seed)


@dataclass(frozen=True)
class TaskOutput:
    """What a worker sends back: per-state columns, ``RunResult.summary()`` and its run time."""

    task_id: str
    columns: dict[str, np.ndarray]
    summary: dict[str, Any]
    wall_s: float


def run_task(task: Task) -> TaskOutput:
    """Simulate one task (the function every executor runs)."""
    start = time.perf_counter()
    result = simulate(task.scenario, task.method, task.seed)
    columns = step_columns(result)
    return TaskOutput(task.task_id, columns, result.summary(), time.perf_counter() - start)


@dataclass(frozen=True)
class SweepPlan:
    """Every task of one scenario: its sweep points × methods × seeds."""

    base: Scenario
    points: tuple[SweepPoint, ...]
    infos: tuple[PointInfo, ...]
    methods: tuple[str, ...]
    seeds: tuple[int, ...]

    @property
    def name(self) -> str:
        return self.base.name

    def tasks(self) -> list[Task]:
        """The tasks, seed-major within each point so that an early stop leaves whole trials."""
        return [
            Task(self.name, int(p.index), m, s, p.scenario)
            for p in self.points
            for s in self.seeds
            for m in self.methods
        ]

    def info(self, point: int) -> PointInfo:
        return next(i for i in self.infos if i.index == point)


def plan_sweep(base: Scenario, trials: int | None = None) -> SweepPlan:
    """Plan a sweep of ``base``: its points, methods (default all three) and ``trials`` seeds
    from ``base.seed`` (default ``base.trials``). Refuses (before anything runs) what a task
    would refuse midway, e.g. a disconnected initial graph under boundary consensus."""
    n = base.trials if trials is None else int(trials)
    if n < 1:
        raise SweepError(f"trials: must be ≥ 1; got {n}")
    methods = tuple(base.methods)
    seeds = tuple(range(base.seed, base.seed + n))
    points = tuple(sweep_points(base))
    for p in points:
        preflight(p.scenario, methods, seeds)
    infos = tuple(PointInfo.of(p) for p in points)
    return SweepPlan(base, points, infos, methods, seeds)


# --- executors ------------------------------------------------------------------------------------


def default_jobs() -> int:
    """Worker processes of the local pool: the cores this process may use (its CPU affinity,
    which ``taskset`` and container cpusets set; ``os.cpu_count`` counts the machine's)."""
    counter = getattr(os, "process_cpu_count", None)
    if counter is not None:  # Python 3.13: the affinity, where there is one
        count = counter()
    elif hasattr(os, "sched_getaffinity"):
        count = len(os.sched_getaffinity(0))
    else:
        count = os.cpu_count()
    return max(1, count or 1)


def parse_dask_address(text: str) -> str:
    """Check a scheduler address ``tcp://HOST:PORT`` (or ``tls://``); SweepError if malformed."""
    found = _DASK_ADDRESS.fullmatch(text.strip())
    if found is None or not 1 <= int(found.group("port")) <= 65535:
        raise SweepError(
            f"--dask: malformed scheduler address {text!r}; allowed: tcp://HOST:PORT "
            "(e.g. tcp://10.0.0.5:8786), PORT in 1…65535"
        )
    return text.strip()


def _failed(task: Task, exc: BaseException) -> TaskFailed:
    detail = str(exc).splitlines()[0] if str(exc) else ""
    return TaskFailed(f"task {task.task_id} failed: {type(exc).__name__}: {detail}", exc)


def _inline(tasks: Sequence[Task]) -> Iterator[tuple[Task, TaskOutput]]:
    # One job needs no pool: running here avoids spawning and keeps debuggers and profilers usable.
    for task in tasks:
        try:
            output = run_task(task)
        except Exception as exc:
            # A signal caught inside a compiled kernel arrives wrapped in a SystemError.
            cause = _signals.interruption(exc)
            if cause is not None:
                raise cause from None
            raise _failed(task, exc) from exc
        yield task, output


# How often a pool worker checks that the sweep that started it is still there.
_PARENT_POLL_S = 0.5


def _exit_with_parent(parent: int) -> None:
    """Watch, in a pool worker, for the sweep process that started it; end this worker once it
    is gone. The parent normally terminates its workers, but a worker that outlives it (an
    interrupted pool's bookkeeping can miss one) would run tasks nobody collects and hold the
    parent's standard streams open, so that whoever waits for them never returns."""
    while True:
        time.sleep(_PARENT_POLL_S)
        if os.getppid() != parent:
            os._exit(1)


def start_worker(parent: int | None = None) -> None:
    """What every pool worker of anchorcov's (a sweep's, ``warm``'s) does first: ignore Ctrl-C,
    which in a terminal reaches the whole process group while the parent alone decides what
    stops, and end itself once its parent (``parent``, the pid it was given; default: this
    process's parent now) is gone. A given pid is watched as it is: a parent that died while
    this process was still starting is already gone, not replaced by init."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(
        target=_exit_with_parent,
        args=(os.getppid() if parent is None else parent,),
        name="parent-watch",
        daemon=True,
    ).start()


def spawn_pool(
    workers: int, initializer: Callable[..., None], initargs: tuple = ()
) -> ProcessPoolExecutor:
    """A pool of ``workers`` spawned processes that start with ``initializer(*initargs)``
    (which calls :func:`start_worker`); the resource tracker's leak warnings are filtered (see
    ``_QUIET_TRACKER``)."""
    if _QUIET_TRACKER not in sys.warnoptions:
        sys.warnoptions.append(_QUIET_TRACKER)
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=initializer,
        initargs=initargs,
    )


@contextlib.contextmanager
def pool_closing(pool: ProcessPoolExecutor) -> Iterator[ProcessPoolExecutor]:
    """Shut ``pool`` down when the block ends normally; on anything else (an exception,
    Ctrl-C, a generator closed early) end its workers now (:func:`_stop_pool`)."""
    finished = False
    try:
        yield pool
        finished = True
    finally:
        if finished:
            pool.shutdown(wait=True)
        else:
            _stop_pool(pool)


def _init_worker(threads: int) -> None:
    start_worker()
    # A pool of workers already uses the cores: each worker runs its kernels on `threads`
    # threads (one, unless the user set NUMBA_NUM_THREADS), so that two workers on two cores
    # do not start four threads that contend (issue 15 measured a 100x slower step). With one
    # thread the kernels also take their serial paths (geometry._parallel.spans_for), which
    # give the same bits.
    import numba

    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))


def worker_threads() -> int:
    """Threads per pool worker: 1, or ``NUMBA_NUM_THREADS`` where the user set it."""
    told = os.environ.get("NUMBA_NUM_THREADS", "").strip()
    return int(told) if told.isdigit() and int(told) > 0 else 1


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """End the workers now (running tasks are abandoned), then cancel pending tasks.

    Called while another exception (Ctrl-C, a failed task or write) propagates: that one is the
    news, so a worker that is already gone is not an error here. The workers go first, by their
    processes: ``shutdown`` takes the pool's locks, which its manager thread may hold while it
    is stuck on a worker that stops midway, so it runs in a thread of its own that this process
    does not wait on for long (an interrupted sweep then exits hard, see
    :func:`anchorcov.cli.console_main`)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    terminate = getattr(pool, "terminate_workers", None)  # Python ≥ 3.14
    if terminate is not None:
        with contextlib.suppress(ProcessLookupError, ValueError):
            terminate()
        return
    # Before 3.14 the pool has no public way to end a running task; its processes are the only
    # handle, and an abandoned task writes nothing (the parent writes all files).
    for proc in processes:
        with contextlib.suppress(ProcessLookupError, ValueError):
            proc.terminate()
    for proc in processes:
        with contextlib.suppress(ValueError):
            proc.join(timeout=_STOP_JOIN_S)
    closer = threading.Thread(
        target=pool.shutdown,
        kwargs={"wait": False, "cancel_futures": True},
        name="pool-shutdown",
        daemon=True,
    )
    closer.start()
    closer.join(timeout=_STOP_JOIN_S)


# How long stopping a pool waits for each worker, and for the pool's own shutdown.
_STOP_JOIN_S = 5.0


# How often the pool loop looks for a deferred Ctrl-C while no task finishes.
_INTERRUPT_POLL_S = 0.1


# The pool's semaphores are registered with multiprocessing's resource tracker, a child process
# that shares this one's stderr. After an interruption the sweep leaves through os._exit
# (cli.console_main), past the semaphores' finalizers; the tracker then removes them, as it
# should, but also warns about each "leaked" one on stderr, after the interruption's one line.
# Its command line copies sys.warnoptions, so this filter reaches it (and the workers), and
# only that warning, whose text starts "resource_tracker:".
_QUIET_TRACKER = "ignore:resource_tracker:UserWarning"


def _local_pool(tasks: Sequence[Task], jobs: int) -> Iterator[tuple[Task, TaskOutput]]:
    pool = spawn_pool(min(jobs, len(tasks)), _init_worker, (worker_threads(),))
    # Ctrl-C and SIGTERM become a flag here: ``concurrent.futures.wait`` takes every pending
    # future's lock in a loop, and an interruption raised inside it leaves the locks it took
    # held; at exit the pool's manager thread then blocks on one forever (seen: one sweep in
    # ten hung after Ctrl-C under Python 3.11). The stop below runs under the same guard: a
    # second signal must not break into the pool's own locks either.
    with _signals.deferred() as interrupted, pool_closing(pool):
        pending: dict[Future[TaskOutput], Task] = {pool.submit(run_task, t): t for t in tasks}
        while pending:
            # Checked here only: between the pool's calls, and after the caller has written
            # what the last yield handed it.
            interrupted.raise_if_set()
            done, _ = wait(pending, timeout=_INTERRUPT_POLL_S, return_when=FIRST_COMPLETED)
            for future in done:
                task = pending.pop(future)
                try:
                    output = future.result()
                except BrokenProcessPool as exc:
                    raise TaskFailed(
                        f"task {task.task_id}: a worker process died ({exc}); "
                        "out of memory? try fewer --jobs",
                        None,
                    ) from None
                except Exception as exc:
                    raise _failed(task, exc) from exc
                yield task, output


def _dask(tasks: Sequence[Task], address: str) -> Iterator[tuple[Task, TaskOutput]]:
    from distributed import Client, as_completed

    try:
        client = Client(address, timeout=_DASK_CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise SweepError(f"--dask: cannot reach a Dask scheduler at {address}: {first}") from None
    futures: list[Any] = []
    finished = False
    try:
        by_key: dict[str, Task] = {}
        for task in tasks:
            future = client.submit(run_task, task, pure=False)
            by_key[future.key] = task
            futures.append(future)
        for future in as_completed(futures, loop=client.loop):
            task = by_key[future.key]
            try:
                output = future.result()
            except Exception as exc:
                raise _failed(task, exc) from exc
            future.release()
            yield task, output
        finished = True
    finally:
        # The cluster is someone else's: cancel our tasks, leave its workers running. A lost
        # connection makes these calls fail in many ways (comm, timeout, OS errors); that is no
        # news next to what ended the sweep, and the scheduler drops a gone client's tasks.
        if not finished and futures:
            with contextlib.suppress(Exception):
                client.cancel(futures)
        with contextlib.suppress(Exception):
            client.close(timeout=10)


def _execute(
    tasks: Sequence[Task], jobs: int, dask: str | None
) -> Iterator[tuple[Task, TaskOutput]]:
    # A generator itself (not a function returning one), so that closing it always closes the
    # executor it delegates to, even when there is nothing to run.
    if not tasks:
        return
    if dask is not None:
        yield from _dask(tasks, dask)
    elif jobs == 1:
        yield from _inline(tasks)
    else:
        yield from _local_pool(tasks, jobs)


# --- sweeps ---------------------------------------------------------------------------------------


# More tasks than this damaged for one reason are reported in one line, not one line each.
_DAMAGE_LINES_PER_REASON = 3


@dataclass
class SweepReport:
    """What one scenario's sweep did.

    ``damaged``: ``(task_id, reason)`` of every task of this sweep whose files were there but
    did not verify (or were made with another configuration), so it was recomputed.
    ``left_out``: the same for damaged tasks the manifest records but this sweep does not run
    (other seeds): not recomputed, and left out of ``summary.csv``.
    """

    scenario: str
    tasks_total: int
    tasks_skipped: int
    tasks_run: int = 0
    summary_csv: Path | None = None
    status: str = "complete"
    started: str = ""
    plan: SweepPlan | None = field(default=None, repr=False)
    damaged: list[tuple[str, str]] = field(default_factory=list)
    left_out: list[tuple[str, str]] = field(default_factory=list)

    def damage_lines(self) -> list[str]:
        """One line per damaged task (``recomputing tiny/aoc/p0-s1: parquet checksum
        mismatch``), or, for more than a few tasks with the same reason, one line for them all
        (``recomputing 12 tasks of tiny (tiny/cvt/p0-s0, …): written without checksums``)."""
        lines = _grouped("recomputing", self.scenario, self.damaged)
        lines += _grouped(
            "not in this sweep, left out of summary.csv:", self.scenario, self.left_out
        )
        return lines


def _grouped(verb: str, scenario: str, tasks: Sequence[tuple[str, str]]) -> list[str]:
    by_reason: dict[str, list[str]] = {}
    for task, reason in tasks:
        by_reason.setdefault(reason, []).append(task)
    lines = []
    for reason, ids in by_reason.items():
        if len(ids) > _DAMAGE_LINES_PER_REASON:
            lines.append(f"{verb} {len(ids)} tasks of {scenario} ({ids[0]}, …): {reason}")
        else:
            lines += [f"{verb} {task}: {reason}" for task in ids]
    return lines


def _adopt_recorded_trials(results: ResultsDir, base: Scenario) -> Scenario:
    """``base``, or the recorded configuration when the two differ only in ``trials``.

    ``trials`` only says how many seeds to run, not what any task computes, so more (or fewer)
    trials may go into the same directory; keeping the recorded value keeps every hash stable.
    """
    recorded = results.recorded_config(base.name)
    if recorded is None or "trials" not in recorded or recorded["trials"] == base.trials:
        return base
    if {**scenario_to_dict(base), "trials": recorded["trials"]} != recorded:
        return base
    return base.model_copy(update={"trials": recorded["trials"]})


def run_sweeps(
    scenarios: Sequence[Scenario],
    out: Path | str,
    *,
    trials: int | None = None,
    jobs: int | None = None,
    dask: str | None = None,
    progress: Progress | None = None,
) -> list[SweepReport]:
    """Run every unfinished task of ``scenarios`` and write them into ``out``.

    ``trials`` seeds per scenario (default each scenario's ``trials``); ``jobs`` local worker
    processes (default :func:`default_jobs`; 1 runs in this process) or ``dask`` the address of
    a running Dask scheduler. Finished tasks (those whose files verify and whose configuration
    hash is their point's) are skipped; a task whose files are there but do not verify is
    recomputed and listed in its report's ``damaged``. Each finished task is written as soon as
    it arrives, so an interruption (KeyboardInterrupt, a failure) keeps them. After the run,
    every scenario's ``summary.csv`` is rebuilt from its verified tasks and the run is recorded
    in the manifest. Without a manifest entry for a scenario (the manifest was deleted), its
    markers that verify are adopted when they were made with this configuration (their seeds
    are recorded again), and the directory is refused when they were not.

    Raises ResultsError (unusable or mixed directory), SweepError/TaskFailed, ConfigError or
    SimulationError (refused before anything runs) and lets KeyboardInterrupt through.
    """
    jobs = default_jobs() if jobs is None else int(jobs)
    if jobs < 1:
        raise SweepError(f"jobs: must be ≥ 1; got {jobs}")
    if dask is not None:
        dask = parse_dask_address(dask)
    results = ResultsDir(out)
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        raise SweepError(f"scenarios: names must be distinct; got {', '.join(names)}")
    # The seed count comes from the scenario as given, before a recorded trial count replaces it.
    plans = [
        plan_sweep(_adopt_recorded_trials(results, s), s.trials if trials is None else trials)
        for s in scenarios
    ]
    # Every refusal comes before anything is written.
    adopted: dict[str, set[int]] = {}
    for plan in plans:
        results.check(plan.base)
        if results.recorded_entry(plan.name) is None:
            # No manifest entry says which configuration the scenario's files were made with:
            # the markers that verify say it, and they must say this one.
            hashes = {i.index: i.hash for i in plan.infos}
            adopted[plan.name] = adopt_unrecorded(results, plan.name, hashes)
    reports: list[SweepReport] = []
    todo: list[Task] = []
    for plan in plans:
        seeds = set(plan.seeds) | adopted.get(plan.name, set())
        results.register(plan.base, plan.infos, plan.methods, sorted(seeds))
        results.prepare(plan.name, plan.methods)
        tasks = plan.tasks()
        report = SweepReport(plan.name, len(tasks), 0, started=timestamp(), plan=plan)
        for t in tasks:
            digest = plan.info(t.point).hash
            found = check_task(results, t.scenario_name, t.method, t.point, t.seed, digest)
            if found.ok:
                report.tasks_skipped += 1
                continue
            if found.damaged:
                report.damaged.append((t.task_id, found.problem))
            todo.append(t)
        reports.append(report)
    by_name = {r.scenario: r for r in reports}
    status = "failed"
    done = 0
    if progress is not None:
        progress(0, len(todo))
    try:
        with contextlib.closing(_execute(todo, jobs, dask)) as outputs:
            for task, output in outputs:
                report = by_name[task.scenario_name]
                assert report.plan is not None
                _write(results, report.plan, task, output)
                report.tasks_run += 1
                done += 1
                if progress is not None:
                    progress(done, len(todo))
        status = "complete"
    except KeyboardInterrupt:
        status = "interrupted"
        raise
    finally:
        _finish(results, reports, status)
    return reports


def _write(results: ResultsDir, plan: SweepPlan, task: Task, output: TaskOutput) -> None:
    info = plan.info(task.point)
    summary = {
        **output.summary,
        "scenario": task.scenario_name,
        "point": task.point,
        "point_label": info.label,
        "overrides": info.overrides,
        "method": task.method,
        "seed": task.seed,
        "task_id": task.task_id,
        "config_hash": info.hash,
        "wall_s": _finite(output.wall_s),
    }
    results.write_task(
        task.scenario_name, task.method, task.point, task.seed, steps_table(output.columns), summary
    )


def _finite(value: float) -> float:
    return float(value) if math.isfinite(value) else 0.0


def _finish(results: ResultsDir, reports: Sequence[SweepReport], status: str) -> None:
    """Record every scenario's run and rebuild its summary.csv, whatever ended the sweep."""
    problem: ResultsError | None = None
    for report in reports:
        report.status = status
        try:
            results.record_run(
                report.scenario, report.started, report.tasks_run, report.tasks_skipped, status
            )
            entry = results.recorded_entry(report.scenario)
            checks = check_recorded(results, report.scenario, entry) if entry else []
            reported = {task for task, _ in report.damaged}
            report.left_out = [
                (c.task_id, c.problem) for c in checks if c.damaged and c.task_id not in reported
            ]
            rows = [c.summary for c in checks if c.ok and c.summary is not None]
            report.summary_csv = results.write_summary_csv(report.scenario, rows)
        except ResultsError as exc:
            problem = problem or exc
    # A write problem here is news only if nothing else went wrong first.
    if problem is not None and status == "complete":
        raise problem
