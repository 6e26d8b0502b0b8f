"""The fresh-clone cases of ``anchorcov bench``: the README's two commands as a new user, or CI,
first meets them (issue 15's last two targets).

``fresh-reproduce`` is ``make reproduce`` and ``fresh-test`` is ``make test``, each in a new clone
(``git clone`` of the checkout this anchorcov runs from: its committed ``HEAD``) with an empty
``XDG_CACHE_HOME`` (no venv, no kernel cache, no pip or uv cache: every package is fetched
again), the venv's creation included, timed from ``make``'s start to its end. Each repetition
gets a clone and a cache of its own, removed afterwards; medians of 3 (``--quick``: 1).

A machine's speed is part of such a figure (minutes of work on every core), so each repetition
carries what the machine did meanwhile: the CPU seconds of ``make`` and everything it waited
for (``os.wait4``), the one-core speed reference (:func:`anchorcov.bench.speed_reference`)
and the same loop on every core at once (:func:`speed_reference_all_cores`, the slowest core)
before and after, and, on Linux, the share of the machine's time stolen by its host and spent
busy over the run (``/proc/stat``). On the 2-core VM the wall time of the same ``make test``
moved from 200 to 273 s between runs with 360–503 s of CPU: the cores' speed, not steal.

The child's environment is a new user's: this process's, less the variables that would point
the clone at another anchorcov or another cache (``PYTHONPATH``, ``VIRTUAL_ENV``,
``NUMBA_CACHE_DIR``, ``ANCHORCOV_*``, ``make``'s own), and less this interpreter's venv on
``PATH``, so that ``make`` finds ``python3`` as a shell would. The package index and pip's or
uv's configuration stay the user's. These cases are opt-in (``--only fresh-reproduce
fresh-test``): each repetition takes minutes, needs the package index and a git checkout, and a
pip-installed anchorcov has no Makefile to run.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .bench import SPEED_REFERENCE_N, BenchError, _record, empty_cache_env, speed_reference

__all__ = [
    "FRESH_CLONE",
    "FRESH_TIMEOUT_S",
    "bench_fresh_clone",
    "checkout_root",
    "clean_env",
    "cpu_times",
    "speed_reference_all_cores",
]

#: The fresh-clone cases: case → the Makefile target it runs.
FRESH_CLONE: dict[str, str] = {"fresh-reproduce": "reproduce", "fresh-test": "test"}
#: The longest one ``make`` may take before it is killed (a loaded 2-core machine ran the
#: whole suite in 6 min 12 s before issue 15's work; three times that).
FRESH_TIMEOUT_S = 1800.0
#: Variables a new user's shell would not have: they would point the clone's commands at this
#: checkout's sources or venv, or at this process's ``make`` (``NUMBA_CACHE_DIR``, a warm
#: cache, goes in :func:`anchorcov.bench.empty_cache_env`).
_NOT_A_NEW_USERS = (
    "PYTHONPATH",
    "PYTHONHOME",
    "VIRTUAL_ENV",
    "MAKEFLAGS",
    "MFLAGS",
    "MAKELEVEL",
    "MAKEOVERRIDES",
)
_POLL_S = 0.1
_PASSED = re.compile(r"(\d+) passed")


def checkout_root(start: Path | None = None) -> Path:
    """The git checkout this anchorcov is imported from (``src/anchorcov``'s repository: a
    directory above it with ``.git``, a ``Makefile`` and a ``pyproject.toml``)."""
    here = (start or Path(__file__)).resolve()
    for d in (here, *here.parents):
        if (d / ".git").exists() and all((d / f).is_file() for f in ("Makefile", "pyproject.toml")):
            return d
    raise BenchError(
        f"the fresh-clone cases need the git checkout anchorcov runs from (an editable install "
        f"of a clone); this anchorcov is at {Path(__file__).resolve().parent}"
    )


def clean_env(cache_home: str | os.PathLike[str], base: Mapping[str, str] | None = None) -> dict:
    """A new user's environment for ``make`` in a fresh clone: ``base`` (default: this
    process's) with ``XDG_CACHE_HOME`` at the empty ``cache_home``, less
    :data:`_NOT_A_NEW_USERS`, every ``ANCHORCOV_*`` variable and this interpreter's venv on
    ``PATH``."""
    env = empty_cache_env(cache_home, base)
    for key in list(env):
        if key in _NOT_A_NEW_USERS or key.startswith("ANCHORCOV_"):
            del env[key]
    if sys.prefix != sys.base_prefix:  # this interpreter runs in a venv: not a new user's
        venv_bin = Path(sys.prefix, "bin").resolve()
        path = env.get("PATH", "").split(os.pathsep)
        env["PATH"] = os.pathsep.join(p for p in path if p and Path(p).resolve() != venv_bin)
    return env


# Each child runs the bench's own loop (its import comes before the loop, not in the time).
_ALL_CORES_CODE = (
    "import sys; from anchorcov.bench import speed_reference as r; print(r(n=int(sys.argv[1])))"
)


def speed_reference_all_cores(cores: int | None = None, n: int = SPEED_REFERENCE_N) -> float:
    """:func:`anchorcov.bench.speed_reference` in one process per core at once, the
    slowest of them (seconds): how fast the machine is *now* for work that fills every core, as
    ``make test`` does. On a shared VM it can differ from the one-core figure: a host may give
    one core its speed and not two."""
    count = cores or os.cpu_count() or 1
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _ALL_CORES_CODE, str(n)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        for _ in range(count)
    ]
    try:
        outs = [p.communicate(timeout=120)[0] for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    if any(p.returncode != 0 for p in procs):
        raise BenchError("the all-cores speed reference failed in a child process")
    return max(float(o) for o in outs)


def cpu_times() -> tuple[int, int, int] | None:
    """The machine's total, steal and idle (idle + I/O wait) clock ticks since boot, from
    ``/proc/stat``'s ``cpu`` line; None where there is none (not Linux)."""
    try:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    # user nice system idle iowait irq softirq steal [guest guest_nice]: guest time is already
    # counted in user and nice.
    ticks = fields[:8] + [0] * max(0, 8 - len(fields))
    return sum(ticks), ticks[7], ticks[3] + ticks[4]


def _shares(before: tuple[int, int, int] | None, after: tuple[int, int, int] | None) -> dict:
    """Steal and busy shares of the machine's time between two :func:`cpu_times`."""
    if before is None or after is None or after[0] <= before[0]:
        return {"steal": None, "busy": None}
    total = after[0] - before[0]
    return {
        "steal": (after[1] - before[1]) / total,
        "busy": 1.0 - (after[2] - before[2]) / total,
    }


def _git(args: Sequence[str], cwd: Path) -> str:
    try:
        done = subprocess.run(
            ["git", *args],
            cwd=cwd,
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            timeout=600,
            check=False,
        )
    except FileNotFoundError:
        raise BenchError("the fresh-clone cases need git, which is not on PATH") from None
    except subprocess.TimeoutExpired:
        raise BenchError(f"`git {' '.join(args)}` did not finish in 600 s") from None
    if done.returncode != 0:
        tail = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise BenchError(f"`git {' '.join(args)}` failed (exit {done.returncode}): {tail}")
    return done.stdout.strip()


def _last_line(log: Path) -> str:
    """The last line of ``log`` that is not ``make``'s own (``make: *** … Error 1`` names the
    target, not what failed: pytest's summary or a command's error comes before it)."""
    with contextlib.suppress(OSError):
        lines = [x.strip() for x in log.read_text(errors="replace").splitlines() if x.strip()]
        own = [x for x in lines if not x.startswith(("make:", "make["))]
        if own or lines:
            return (own or lines)[-1]
    return "(no output)"


def _keep_log(log: Path, target: str) -> str | None:
    """A failed run's output, copied out of the directory about to be removed (which test
    failed is in it, not in the one line of the error); None where it cannot be."""
    try:
        fd, kept = tempfile.mkstemp(prefix=f"anchorcov-fresh-{target}-", suffix=".log")
        os.close(fd)
        shutil.copyfile(log, kept)
    except OSError:
        return None
    return kept


def _timed_make(
    target: str, clone: Path, env: Mapping[str, str], log: Path, timeout: float
) -> tuple[float, float, int | None]:
    """Wall and CPU seconds (``make`` and every process it waited for) and exit status (None:
    killed after ``timeout``) of ``make TARGET`` in ``clone``, its output to ``log``. ``make``
    leads a session of its own: whatever it leaves running is ended with it."""
    if shutil.which("make", path=env.get("PATH")) is None:
        raise BenchError("the fresh-clone cases need make, which is not on PATH")
    with open(log, "wb") as out:
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            ["make", target],
            cwd=clone,
            env=dict(env),
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        status: int | None = None
        try:
            while True:
                pid, raw, usage = os.wait4(proc.pid, os.WNOHANG)
                if pid:
                    status = os.waitstatus_to_exitcode(raw)
                    break
                if time.perf_counter() - t0 > timeout:
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(proc.pid, signal.SIGKILL)
                    _, raw, usage = os.wait4(proc.pid, 0)
                    break
                time.sleep(_POLL_S)
        except BaseException:  # Ctrl-C: make and its session go too
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            with contextlib.suppress(ChildProcessError):
                os.wait4(proc.pid, 0)
            raise
        finally:
            proc.returncode = status if status is not None else -signal.SIGKILL
        wall = time.perf_counter() - t0
    with contextlib.suppress(ProcessLookupError):  # a process the target left behind
        os.killpg(proc.pid, signal.SIGKILL)
    return wall, usage.ru_utime + usage.ru_stime, status


def bench_fresh_clone(
    case: str, runs: int, source: Path | None = None, timeout: float = FRESH_TIMEOUT_S
) -> list[dict]:
    """``make`` of the case's target (:data:`FRESH_CLONE`) ``runs`` times, each in a new clone
    of ``source`` (default: :func:`checkout_root`) with a new empty ``XDG_CACHE_HOME``
    (:func:`clean_env`); one record: the wall seconds' median against the target, and per run
    the CPU seconds, the speed references and the machine's steal and busy shares."""
    target = FRESH_CLONE[case]
    root = checkout_root() if source is None else Path(source)
    commit = _git(["rev-parse", "HEAD"], root)
    dirty = bool(_git(["status", "--porcelain", "--untracked-files=no"], root))
    walls: list[float] = []
    each: list[dict[str, Any]] = []
    for _ in range(runs):
        with tempfile.TemporaryDirectory(prefix="anchorcov-fresh-") as tmp:
            clone, cache, log = Path(tmp, "clone"), Path(tmp, "cache"), Path(tmp, "make.log")
            _git(["clone", "--quiet", "--no-hardlinks", str(root), str(clone)], Path(tmp))
            cache.mkdir()
            env = clean_env(cache)
            one, every, ticks = speed_reference(), speed_reference_all_cores(), cpu_times()
            wall, cpu, status = _timed_make(target, clone, env, log, timeout)
            shares = _shares(ticks, cpu_times())
            if status != 0:  # the run's figures are not reported: no references after it
                what = "did not finish in time" if status is None else f"failed (exit {status})"
                kept = _keep_log(log, target)
                raise BenchError(
                    f"`make {target}` in a fresh clone of {commit[:7]} {what}: {_last_line(log)}"
                    + (f" (its output: {kept})" if kept else "")
                )
            refs = {
                "speed_reference_s": [one, speed_reference()],
                "all_cores_reference_s": [every, speed_reference_all_cores()],
            }
            run: dict[str, Any] = {"wall_s": wall, "cpu_s": cpu, **refs, **shares}
            if case == "fresh-test":  # what the suite ran
                found = _PASSED.findall(log.read_text(errors="replace")[-4000:])
                run["passed"] = int(found[-1]) if found else None
        walls.append(wall)
        each.append(run)
    rec = _record(case, None, None, walls)
    rec.update(
        command=f"make {target}",
        scenario="fresh clone",
        commit=commit,
        uncommitted_changes_left_out=dirty,
        median_cpu_s=statistics.median(r["cpu_s"] for r in each),
        dont_write_bytecode=bool(os.environ.get("PYTHONDONTWRITEBYTECODE")),
        each=each,
    )
    return [rec]
