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
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

__all__ = ["Compile", "kernel_name", "recording"]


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
