"""When a compiled kernel runs threads: by problem size, decided in Python (issue 15).

A parallel kernel takes ``spans: int | None``: at most that many contiguous spans of its work
run in threads, and ``None`` means one serial loop. The kernels test ``if spans is None``, and
numba prunes that branch by the argument's *type* before it types the rest, so a call tree
handed ``None`` never compiles the parallel code at all (a first run of a small team saves the
parallel walk's half minute of compiling) and never wakes a thread (a thread pool that spins
while the cores are busy made a 4-robot step a hundred times slower). A run on a given machine
always takes the same path for the same problem, whatever is compiled, and both paths give the
same bits (each cell or row is computed by the same code, whichever span or thread runs it;
tested per kernel: ``tests/test_voronoi_index.py``, ``test_gaussian.py``, ``test_team.py``,
``test_sim.py``).

The size where threads start to pay was measured with the threads' wait policy the project
sets (idle threads sleep, ``_jitcache.start_parallel_runtime``; docs/performance.md, "First
use: Threads"): below :data:`THREADS_FROM` items (cells, queries, rows of a team) one thread is
as fast or faster on the 2-core VM (waking a sleeping thread costs a few hundred microseconds
there), and a busy machine makes threads slower still.
"""

from __future__ import annotations

import numba
from numba.core.cpu import ParallelOptions

__all__ = ["MAX_SPANS", "PRANGE_ONLY", "THREADS_FROM", "spans_for"]

#: Work items (cells, queries, rows) from which a kernel runs threads. Measured (2 threads,
#: sleeping when idle): the Voronoi cells of 500 points took 257 µs serial and 490 µs on
#: threads, of 1000 points 969 and 931 µs, of 2000 points 2037 and 1223 µs; the mixture moments
#: of 500 cells 1211 and 1066 µs, of 1000 cells 2462 and 1300 µs.
THREADS_FROM = 1000

#: Most spans a parallel kernel splits its work into: a fixed number rather than the thread
#: count, so that one compiled kernel serves any thread count (and caches).
MAX_SPANS = 16

#: numba's ``parallel`` option for the kernels that run spans in threads: their ``prange`` loop
#: and nothing else. ``parallel=True`` also turns each NumPy allocation, array expression and
#: slice assignment of the kernel into a parallel loop of its own, each outlined and compiled as
#: a gufunc of its own: in the threaded walk two ``np.zeros`` of one entry per cell made three
#: gufuncs of one, and a third of its compile time, for loops that take microseconds
#: (measured: docs/performance.md, eighteenth session). The spans are the only work worth
#: threads.
#: numba's ``ParallelOptions`` rather than the dict numba documents for the option: numba pops
#: the keys of that dict as it reads them, so a dict shared by several kernels (or read again
#: for a kernel's second signature) is empty from its second use on, which means every
#: transformation on (measured: 1 parallel loop at the first compile, 2 and 4 afterwards).
#: The option is compiled into the kernels given it (``@njit(parallel=PRANGE_ONLY)``), so this
#: file is one of the sources the kernel cache is keyed by (``_jitcache.source_digest``).
PRANGE_ONLY = ParallelOptions(
    {
        "prange": True,
        "numpy": False,
        "comprehension": False,
        "reduction": False,
        "inplace_binop": False,
        "setitem": False,
        "stencil": False,
        "fusion": False,
    }
)


def spans_for(items: int) -> int | None:
    """``spans`` for a parallel kernel over ``items`` work items: ``None`` (serial) below
    :data:`THREADS_FROM` or when this thread may use one thread only (``numba.set_num_threads``,
    as the pool workers do), else :data:`MAX_SPANS`."""
    if items < THREADS_FROM:
        return None
    return MAX_SPANS if numba.get_num_threads() > 1 else None
