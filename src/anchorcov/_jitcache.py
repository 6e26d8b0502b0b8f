"""Where numba keeps anchorcov's compiled kernels: one directory per version of the sources.

Numba invalidates a cached function when *its own* source file changes, but not when a function
it calls (and has compiled into itself) changes in another file: edit ``geometry/gaussian/``
and the batched team's act kernel in ``agent/team_act.py`` would go on running the old moments,
or crash on a changed signature. Keying the whole cache by a hash of every source file of the
package that holds kernels makes any edit of them a clean recompile (about a minute) instead of
a silent mix of old and new code.

A ``NUMBA_CACHE_DIR`` set by the user wins; if no user cache directory can be written, numba's
default (``__pycache__`` beside the sources) is left in place.

:func:`cache_dir` says where that is without importing numba, and :func:`is_cold` whether it
holds any kernels yet: the command line's first-use notice (:mod:`anchorcov._terminal`) and
``anchorcov warm`` (:mod:`anchorcov.warm`) ask them.

The second job here is :func:`start_parallel_runtime`, which works around a numba caching bug
that crashes cached kernels calling parallel ones (see its docstring).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import shutil
import time
from pathlib import Path

# What a file with kernels contains (numba's decorator, spelled so that this file does not).
_MARK = b"n" + b"jit"

# Other versions' directories are removed once unused for this long (best effort).
_STALE_S = 7 * 24 * 3600

#: About how long a command takes to compile what it needs on an empty cache, in seconds: the
#: "about N s" of the first-use notice. Measured by the bench's first-run cases (an empty cache
#: in a child process; 2-core VM, issue 15): ``run small`` 14 s (with the helper that compiles
#: its steps; 23 s alone), ``run dynamic-density`` 22-24 s (a slow hour of the VM: half as
#: much again); a sweep of every scenario compiles about a minute of CPU over its workers.
#: Keep it here only, and update it from there.
FIRST_USE_S = 20

# A cache with fewer index files than this is cold: numba writes one ``.nbi`` per cached
# kernel (77 after ``anchorcov warm``; a single run of any scenario leaves dozens), so a handful
# means that nothing, or nearly nothing, was compiled for this version of the sources yet.
_WARM_INDEXES = 5


def source_digest(package: Path) -> str:
    """16 hex digits over the relative path and bytes of every ``.py`` file under ``package``
    that defines compiled kernels (mentions numba's ``_MARK`` decorator): only those can end up
    in the cache, so editing the CLI, the network runtime or this file does not recompile
    anything. (A constant a kernel reads is frozen into it: keep such constants in a file with
    kernels.)"""
    h = hashlib.blake2b(digest_size=8)
    for path in sorted(package.rglob("*.py")):
        data = path.read_bytes()
        if _MARK not in data:
            continue
        h.update(path.relative_to(package).as_posix().encode())
        h.update(b"\0")
        h.update(data)
        h.update(b"\0")
    return h.hexdigest()


_PREPARED: list[Path | None] = []
# Set in a fork server (runtime/forkserver.py) before it imports: numba's threading layer
# (OpenMP's or the workqueue's threads) does not survive fork(), so each forked child starts
# it itself (start_parallel_runtime) and the server never does.
_THREADS_IN_CHILDREN: list[bool] = []


def start_threads_after_fork() -> None:
    """In a process that forks children which run kernels: :func:`prepare` leaves numba's
    threading layer unstarted; each child calls :func:`start_parallel_runtime` after the fork."""
    _THREADS_IN_CHILDREN.append(True)


def prepare() -> Path | None:
    """Configure the cache for this package, put the cross-process compile lock in place
    (:mod:`anchorcov._compile_lock`) and start the threading layer, once per process.

    Called by the subpackages that define compiled kernels (``geometry``, ``sim``; ``agent``'s
    kernel modules import ``geometry`` first) before their first kernel, rather than by ``import
    anchorcov``: the command line then starts, and installs its signal handling, before numba is
    imported (about half a second)."""
    if not _PREPARED:
        _PREPARED.append(configure(Path(__file__).parent))
        # Before the first kernel: numba gives each kernel its cache when it is defined.
        from . import _compile_events, _compile_lock

        _compile_lock.install()
        _compile_events.log_from_environment()
        defer_scipy_linalg()
        if not _THREADS_IN_CHILDREN:
            start_parallel_runtime()
    return _PREPARED[0]


def defer_scipy_linalg() -> bool:
    """Let numba check for SciPy's BLAS without importing ``scipy.linalg``; True if it did.

    Numba's target context, built when a process loads its first kernel (even from the
    cache), imports ``numba.np.arraymath``, whose import asks ``numba.np.linalg.ensure_blas``
    whether a BLAS is there (it picks how ``np.dot`` compiles) by importing
    ``scipy.linalg.cython_blas``; that imports all of ``scipy.linalg`` and SciPy's array-API
    layer, which walks NumPy's lazy submodules: 0.3 s of CPU in every process (measured: a
    robot's start-up 1.72 → 1.40 s CPU), none of which anchorcov's kernels use. For that
    import only, ``ensure_blas`` is replaced by the same check made without importing: the
    module's file is there and numba's own LAPACK integer-width check passes (its error, if
    not, is numba's). The answer is the one the import gives, so every kernel compiles as it
    did; a kernel that does call BLAS has numba import ``cython_blas`` when it first runs,
    and compiling one runs the real check. Anything unexpected (another numba, the module
    imported already) leaves numba as it is."""
    import sys

    if "numba.np.arraymath" in sys.modules:
        return False
    try:
        import importlib.util

        import numba.np.linalg as linalg

        real = linalg.ensure_blas
        check_width = linalg._check_lapack_int_width
        spec = importlib.util.find_spec("scipy")
    except (ImportError, AttributeError, ValueError):
        return False
    places = list(spec.submodule_search_locations or []) if spec is not None else []

    def ensure_blas() -> None:
        found = any(
            name.startswith("cython_blas.") and name.endswith((".so", ".pyd"))
            for place in places
            for name in _listing(Path(place) / "linalg")
        )
        if not found:
            raise ImportError("scipy 0.16+ is required for linear algebra")  # numba's words
        check_width()

    linalg.ensure_blas = ensure_blas
    try:
        import numba.np.arraymath as arraymath
    finally:
        linalg.ensure_blas = real
    arraymath.ensure_blas = real  # its only use was the check at import
    return True


def _listing(directory: Path) -> list[str]:
    try:
        return os.listdir(directory)
    except OSError:
        return []


def _user_base() -> Path:
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "anchorcov" / "numba"


def cache_dir(package: Path | None = None) -> Path:
    """Where this version of ``package`` (default: anchorcov's) keeps its compiled kernels, as
    :func:`configure` chooses it, computed without importing numba or creating anything:
    ``NUMBA_CACHE_DIR`` when set, else ``<user cache>/anchorcov/numba/<digest>``. (Where that
    is not writable, numba falls back to ``__pycache__`` beside the sources; this still names
    the user directory, which then stays empty.)"""
    chosen = os.environ.get("NUMBA_CACHE_DIR")
    if chosen:
        return Path(chosen)
    return _user_base() / _digest_of(package)


def _digest_of(package: Path | None) -> str:
    """:func:`source_digest` of ``package``; anchorcov's own (None, or its directory) hashed
    once per process (:func:`_own_digest`), any other package afresh."""
    own = package is None or package == Path(__file__).parent
    return _own_digest() if own else source_digest(package)


@functools.cache
def _own_digest() -> str:
    """anchorcov's own :func:`source_digest`, hashed once per process (about 8 ms of reading
    and hashing; a ``run`` asks for its cache directory four times: the first-use notice, the
    helper's checks, :func:`configure`). The sources a process runs do not change under it."""
    return source_digest(Path(__file__).parent)


def index_files(directory: Path, pattern: str = "*.nbi") -> int:
    """How many kernels are cached under ``directory``: its ``.nbi`` index files, one per
    cached kernel (numba nests them in a folder per source directory; ``pattern`` picks some,
    e.g. ``"mixture._mixture_core-*.nbi"``); 0 when it is missing."""
    try:
        return sum(1 for _ in directory.rglob(pattern))
    except OSError:
        return 0


def is_cold(directory: Path | None = None) -> bool:
    """Whether the kernel cache (default :func:`cache_dir`, or numba's fallback beside the
    sources) is empty or nearly so, i.e. a command that simulates is about to compile for a
    minute or more."""
    if directory is not None:
        return index_files(directory) < _WARM_INDEXES
    found = index_files(cache_dir())
    if found < _WARM_INDEXES and not os.environ.get("NUMBA_CACHE_DIR"):
        found += index_files(Path(__file__).parent)  # no user cache could be written
    return found < _WARM_INDEXES


def configure(package: Path) -> Path | None:
    """Point numba's cache at ``<user cache>/anchorcov/numba/<digest>``; returns it, or None
    when the user chose a directory or none is writable. Call before any kernel is defined."""
    import numba

    if os.environ.get("NUMBA_CACHE_DIR") or numba.config.CACHE_DIR:
        return None
    base = _user_base()
    target = base / _digest_of(package)
    try:
        target.mkdir(parents=True, exist_ok=True)
        probe = target / ".writable"
        probe.touch()
    except OSError:
        return None
    numba.config.CACHE_DIR = str(target)
    _prune(base, target)
    return target


def start_parallel_runtime() -> int:
    """Start numba's threading layer now, before any cached kernel runs; returns its thread count.

    A parallel kernel's cache entry carries a hook that starts the threading layer when it is
    loaded. A cached *serial* kernel that calls a parallel one has the parallel code compiled
    into itself, and inherits that hook only when the parallel callee was compiled in the same
    process: when the callee came from the cache, the caller is saved without the hook. Loaded
    later, in a process that has started no parallel kernel, its first parallel loop jumps
    through the threading layer's unset function pointers and the process dies of SIGSEGV
    (numba 0.68; numba issues 4807 and 8578). Which entries lack the hook depends on which
    process compiled what first, so the crash came and went with the order tests, benchmarks
    and robot processes filled an empty cache. Starting the layer up front makes every entry
    safe, hook or not, at the cost of about 20 ms once per process that imports anchorcov.
    ``NUMBA_NUM_THREADS`` and ``NUMBA_THREADING_LAYER`` still choose what is started; setting
    ``numba.config`` after importing anchorcov is too late for them.

    Threads that wait for work sleep (``OMP_WAIT_POLICY=PASSIVE``, unless the user set it):
    by default the OpenMP layer's idle threads spin, and on a busy machine a spinning master
    waits a whole scheduler slice for a worker that cannot run. Measured on 2 cores with two
    busy processes (issue 15): the threaded cells of N = 1000 took 24 ms a call with spinning
    threads and 1.1 ms with sleeping ones (serial: 1.4 ms). Only large teams use threads at all
    (:mod:`anchorcov.geometry._parallel`), where a thread's wake-up is small beside the work.
    """
    # Read by the OpenMP runtime when numba loads it, i.e. below: set it first.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    import numba

    # get_num_threads() is the public call that launches the threading layer (idempotent).
    return int(numba.get_num_threads())


def _prune(base: Path, keep: Path) -> None:
    now = time.time()
    for other in base.iterdir():
        if other == keep or not other.is_dir():
            continue
        with contextlib.suppress(OSError):
            if now - (other / ".writable").stat().st_mtime > _STALE_S:
                shutil.rmtree(other, ignore_errors=True)
