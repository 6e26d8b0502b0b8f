"""One process compiles a kernel; the others that need it meanwhile wait and load it.

Numba's kernel cache is shared by every process that uses it, but a process compiles whatever
it does not find there, whether or not another process is compiling the same kernel at that
moment: a first run and its helper (:func:`anchorcov.warm.compiling_ahead`), a sweep's pool
workers or ``anchorcov warm``'s workers, started on an empty cache, each compiled the kernels
they shared, at the same time, for the same result. Here a kernel's cache miss takes an
exclusive lock on a file beside the kernel's index (``<index>.lock``) and holds it until the
compiled result is saved; a process that misses while another holds the lock waits for it, looks
again, and loads the kernel (milliseconds) instead of compiling it a second time (seconds). The
lock also serialises the writes of one kernel's index, which numba rewrites whole at every save:
two processes saving different signatures of one kernel at once could drop one of them.

Only *when* a process compiles changes, never *what*: a kernel is either compiled here or
loaded from the cache, as before, and a loaded kernel is the one this process would compile
(:mod:`anchorcov._jitcache` keys the cache by the sources; ``tests/test_first_use.py`` checks
the bits). The lock is advisory and best effort: without ``fcntl.flock`` (Windows), where the
lock file cannot be opened (a read-only cache), or after waiting :data:`WAIT_S`, a process
compiles on its own, as it did before. A process that ends, however it ends, releases its locks
(``flock`` locks go with the process's open files). A compile that fails releases its lock at
numba's end-of-compile event, since no save follows it.

Why deadlock cannot happen: a process holds the locks of the kernels it is compiling, which
form a chain of callers and callees (numba compiles a callee inside its caller's compile), and
waits only for the lock of a callee of the last of them. Two processes each waiting for a lock
the other holds would need a kernel that calls itself through another kernel, which numba's
typing does not compile. :data:`WAIT_S` bounds the wait regardless.
"""

from __future__ import annotations

import contextlib
import os
import time
from typing import Any

try:  # POSIX; elsewhere no lock, and every process compiles what it misses, as numba does
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = ["WAIT_S", "install", "installed"]

#: The longest a process waits for another's compile of one kernel before compiling it itself.
#: Above the longest compile measured (a threaded large-team kernel, about 40 s on the 2-core
#: VM) with room for a loaded machine. A process stopped while it holds locks (Ctrl-Z) costs
#: another this much once: after one wait has run out, a process no longer waits for any.
WAIT_S = 180.0
# How often a waiting process tries the lock again: a wait is for a compile of seconds.
_POLL_S = 0.02

# This process's locks: lock file → [descriptor, depth]. Re-entrant: a kernel can compile a
# second signature of itself (or of a kernel it holds) inside its own compile.
_held: dict[str, list[int]] = {}
_installed: list[bool] = []
_waited_out: list[bool] = []  # a wait ran out in this process: take free locks, wait for none


def installed() -> bool:
    """Whether :func:`install` put the lock in place in this process."""
    return bool(_installed)


def _acquire(path: str) -> bool:
    """Hold ``path``'s lock, waiting up to :data:`WAIT_S` for another process (not at all once a
    wait has run out in this process); False when it cannot be had (no file, no ``flock``, the
    wait ran out)."""
    if path in _held:
        _held[path][1] += 1
        return True
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
    except OSError:
        return False
    deadline = time.monotonic() + (0.0 if _waited_out else WAIT_S)
    try:
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    _waited_out.append(True)
                    break
                time.sleep(_POLL_S)  # Ctrl-C here ends the wait (and the process)
                continue
            except OSError:  # a file system without locks
                break
            _held[path] = [fd, 1]
            return True
    except BaseException:
        os.close(fd)
        raise
    os.close(fd)
    return False


def _forget_after_fork() -> None:
    """In a forked child: the parent's locks are the parent's. Closing the child's copies of
    their descriptors leaves them held by the parent (an flock goes with its last descriptor)."""
    for fd, _ in _held.values():
        with contextlib.suppress(OSError):
            os.close(fd)
    _held.clear()


def _release(path: str) -> None:
    """One hold of ``path``'s lock less; the lock goes with the last."""
    entry = _held.get(path)
    if entry is None:
        return
    entry[1] -= 1
    if entry[1] == 0:
        del _held[path]
        with contextlib.suppress(OSError):
            os.close(entry[0])  # closing the last descriptor releases the flock


def _locking_cache_class() -> type:
    """numba's per-function cache with the lock around a miss (a subclass, built on first use
    so that importing this module loads no numba)."""
    from numba.core.caching import FunctionCache

    class LockingCache(FunctionCache):  # type: ignore[misc, valid-type]
        """:class:`numba.core.caching.FunctionCache`, whose miss waits for (or takes) the
        kernel's lock, see the module docstring."""

        def __init__(self, py_func: Any) -> None:
            super().__init__(py_func)
            index = getattr(getattr(self, "_cache_file", None), "_index_path", None)
            self._lock_path = f"{index}.lock" if index else None
            self._pending = 0  # misses of this kernel whose compile has not saved yet

        def load_overload(self, sig: Any, target_context: Any) -> Any:
            found = super().load_overload(sig, target_context)
            if found is not None or self._lock_path is None or not self._enabled:
                return found
            if not _acquire(self._lock_path):
                return None
            # Another process may have saved it while this one waited (or since it looked).
            try:
                found = super().load_overload(sig, target_context)
            except BaseException:
                _release(self._lock_path)
                raise
            if found is not None:
                _release(self._lock_path)
                return found
            self._pending += 1  # this process compiles it, and saves it under the lock
            return None

        def save_overload(self, sig: Any, data: Any) -> None:
            try:
                super().save_overload(sig, data)
            finally:
                self.compiled_or_failed()

        def compiled_or_failed(self) -> None:
            """One pending compile of this kernel has ended: its lock goes."""
            if self._pending and self._lock_path is not None:
                self._pending -= 1
                _release(self._lock_path)

    return LockingCache


def install() -> bool:
    """Give every kernel defined from now on in this process the locking cache; True if it is
    in place. Call before the first kernel is defined (:func:`anchorcov._jitcache.prepare`).
    Where numba's internals are not as expected, nothing changes."""
    if _installed:
        return True
    if fcntl is None:
        return False
    try:
        import numba.core.dispatcher as dispatcher
        from numba.core import event
        from numba.core.caching import FunctionCache

        if dispatcher.FunctionCache is not FunctionCache:
            return False  # someone else replaced it: leave theirs
        cache_class = _locking_cache_class()
    except (ImportError, AttributeError):
        return False

    class Ended(event.Listener):  # type: ignore[misc]
        """A failed compile saves nothing: release its lock at the compile's end. (A compile
        that succeeded added its overload before this event; its save releases the lock.)"""

        def on_start(self, ev: event.Event) -> None:
            pass

        def on_end(self, ev: event.Event) -> None:
            data = ev.data or {}
            disp = data.get("dispatcher")
            cache = getattr(disp, "_cache", None)
            if not isinstance(cache, cache_class):
                return
            args = tuple(data.get("args", ()))
            if args not in getattr(disp, "overloads", {}):
                cache.compiled_or_failed()

    # Dispatcher.enable_caching (run at a cached kernel's decoration) instantiates the name
    # FunctionCache of numba's dispatcher module.
    dispatcher.FunctionCache = cache_class
    event.register("numba:compile", Ended())
    os.register_at_fork(after_in_child=_forget_after_fork)
    _installed.append(True)
    return True
