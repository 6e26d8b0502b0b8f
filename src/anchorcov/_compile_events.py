"""Which kernels numba compiles while a block runs, and for how long each (issue 15's measure).

:func:`recording` listens to numba's ``numba:compile`` events: one per signature that numba
actually compiles. A kernel loaded from the on-disk cache raises none, so a recording of a run
with a warm cache is empty, which is what makes it a test of the cache too. Compiles nest (a
kernel compiles the callees it has not compiled yet, inside its own compile); each
:class:`Compile` keeps its callees' seconds apart, so ``exclusive`` is the kernel's own cost and
the exclusive seconds of a recording add up to the time spent compiling.

Used by ``tools/compile_profile.py`` (one command in this process) and by ``anchorcov warm
--profile`` (each worker records its own). Importing this module loads no numba; the first
recording does.

Across processes (a run and its helper, a sweep's pool workers, robot processes): with
``ANCHORCOV_COMPILE_LOG`` set to a directory, every process that prepares anchorcov's kernel
cache appends a JSON line per compiled signature to ``<directory>/<pid>.jsonl`` as the compile
ends (:func:`log_from_environment`), so a process that is ended early keeps what it logged.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

__all__ = ["LOG_ENV", "Compile", "kernel_name", "log_from_environment", "recording"]

#: The environment variable naming the directory of :func:`log_from_environment`'s logs.
LOG_ENV = "ANCHORCOV_COMPILE_LOG"


@dataclass
class Compile:
    """One compiled signature: the kernel, its argument types, and when its compile ran."""

    kernel: str
    signature: str
    start: float
    end: float = 0.0
    children: float = 0.0

    @property
    def inclusive(self) -> float:
        """Seconds from the start of its compile to the end, callees' compiles included."""
        return self.end - self.start

    @property
    def exclusive(self) -> float:
        """Seconds of its own: :attr:`inclusive` less its callees' compiles."""
        return self.inclusive - self.children

    def as_dict(self) -> dict[str, Any]:
        """``{"kernel", "signature", "inclusive_s", "exclusive_s"}``: the JSON form."""
        return {
            "kernel": self.kernel,
            "signature": self.signature,
            "inclusive_s": self.inclusive,
            "exclusive_s": self.exclusive,
        }


def kernel_name(dispatcher: object) -> str:
    """``module.qualname`` of a dispatcher's Python function, without the ``anchorcov.``
    prefix (``geometry.voronoi.voronoi_cells_packed``); ``repr`` of anything else."""
    py = getattr(dispatcher, "py_func", None)
    if py is None:
        return repr(dispatcher)
    return f"{py.__module__.removeprefix('anchorcov.')}.{py.__qualname__}"


@contextmanager
def recording() -> Iterator[list[Compile]]:
    """Record every compile numba runs in this process while the block runs.

    Yields the list the compiles are appended to, each as it ends (callees before callers).
    One stack nests them: numba compiles one signature at a time, under its global lock.
    """
    from numba.core import event

    done: list[Compile] = []
    stack: list[Compile] = []

    class Listener(event.Listener):
        def on_start(self, ev: event.Event) -> None:
            data = ev.data or {}
            args = data.get("args", ())
            stack.append(
                Compile(
                    kernel_name(data.get("dispatcher")),
                    ", ".join(str(a) for a in args),
                    time.perf_counter(),
                )
            )

        def on_end(self, ev: event.Event) -> None:
            if not stack:
                return
            c = stack.pop()
            c.end = time.perf_counter()
            if stack:
                stack[-1].children += c.inclusive
            done.append(c)

    listener = Listener()
    event.register("numba:compile", listener)
    try:
        yield done
    finally:
        event.unregister("numba:compile", listener)


def log_from_environment() -> str | None:
    """Where :data:`LOG_ENV` names a directory, log this process's compiles there: one JSON line
    ``{"module", "qualname", "signature", "parallel", "start", "seconds"}`` per compiled
    signature (``start`` on the wall clock, ``seconds`` inclusive of the callees it compiled),
    appended to ``<directory>/<pid>.jsonl`` (the directory made if missing; a forked child
    writes its own) and flushed when the compile ends. Returns the log's path, or None when the
    variable is unset or the file cannot be opened (nothing is logged; the process runs as it
    would). Called once per process, by :func:`anchorcov._jitcache.prepare`."""
    directory = os.environ.get(LOG_ENV)
    if not directory:
        return None

    def opened() -> Any:
        # Open for the process's life, line-buffered: each line is out when its compile ends.
        os.makedirs(directory, exist_ok=True)
        path = os.path.join(directory, f"{os.getpid()}.jsonl")
        return open(path, "a", encoding="utf-8", buffering=1)

    try:
        log = [opened(), os.getpid()]
    except OSError:
        return None
    from numba.core import event

    started: list[tuple[float, float]] = []

    class Logger(event.Listener):
        def on_start(self, ev: event.Event) -> None:
            started.append((time.time(), time.perf_counter()))

        def on_end(self, ev: event.Event) -> None:
            if not started:
                return
            wall, t0 = started.pop()
            data = ev.data or {}
            disp = data.get("dispatcher")
            py = getattr(disp, "py_func", None)
            options = getattr(disp, "targetoptions", {}) or {}
            line = {
                "module": getattr(py, "__module__", None),
                "qualname": getattr(py, "__qualname__", repr(disp)),
                "signature": ", ".join(str(a) for a in data.get("args", ())),
                "parallel": bool(options.get("parallel")),
                "start": wall,
                "seconds": time.perf_counter() - t0,
            }
            try:
                if log[1] != os.getpid():  # a forked child (a fork server's): its own file
                    log[:] = [opened(), os.getpid()]
                log[0].write(json.dumps(line) + "\n")
            except (OSError, ValueError):  # a full disk, a closed file: the run goes on
                pass

    event.register("numba:compile", Logger())
    return str(log[0].name)
