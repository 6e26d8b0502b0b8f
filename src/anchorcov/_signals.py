"""How every anchorcov process ends on SIGINT and SIGTERM: as an exception, with cleanup.

Ctrl-C raises ``KeyboardInterrupt``; SIGTERM (what ``timeout``, ``kill`` and service managers
send) would by default end the process at once, skipping every ``finally``: a launcher's
children, a pool's workers and temporary files would outlive it. :func:`install` makes SIGTERM
raise :class:`Terminated`, a ``KeyboardInterrupt``, so the one cleanup path every command
already has for Ctrl-C serves both, and only the exit status differs (130 or 143, the shells'
128 + signal number).

A signal that arrives while a compiled kernel's dispatcher is in C code raises there, and the
interpreter reports it as ``SystemError: … returned a result with an exception set`` with the
interruption as its cause; :func:`interruption` finds it in such a chain, so that the command
still ends as an interruption, not as a crash. One raised inside numba's compiler can also be
lost there (see below) and leave the compiler in a half-finished state, which then fails with
an error of its own (seen: ``RuntimeError: no compiled object yet`` while saving the kernel to
the cache) whose chain no longer holds the interruption: :func:`interruption` then returns the
interruption the signal raised, as any error after it is its consequence.

:func:`deferred` turns both signals into a flag for a block that must not be broken into
(a process pool's bookkeeping); the caller raises it at a safe point. :func:`import_held`
imports a compiled extension built with pyo3 (pydantic-core, zenoh) that way: an exception
raised inside its initialisation is a Rust panic, whose message and traceback would replace
the one line.

An exception raised by a signal handler can also be lost: inside a ctypes callback (numba's
compiler calls back into Python through llvmlite while it compiles) the interpreter prints
"Exception ignored on calling ctypes callback function" and carries on, so Ctrl-C during a
first, compiling run was swallowed and the run went on for minutes. With a ``backstop``
(:func:`install`; the command line uses 2 s), a signal also starts a timer: if the command has
not ended by then, the timer writes the one line and ends the process itself. A command that
handles the interruption calls :func:`disarm` first.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import signal
import sys
import threading
import types
from collections.abc import Iterator

__all__ = [
    "EXIT_INTERRUPTED",
    "EXIT_TERMINATED",
    "Deferred",
    "Terminated",
    "deferred",
    "disarm",
    "exit_status",
    "import_held",
    "install",
    "interruption",
    "say_interrupted",
]

EXIT_INTERRUPTED = 128 + signal.SIGINT
EXIT_TERMINATED = 128 + signal.SIGTERM


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C would be, so that the same cleanup runs."""


_BACKSTOP: list[float | None] = [None]
_TIMER: list[threading.Timer] = []
# The interruption the first signal raised in this process, if one did (see interruption()).
_RAISED: list[KeyboardInterrupt] = []
# Held while the interruption's one line is written: by the command, or by the backstop timer,
# which then ends the process (so only one of them ever writes it).
_ENDING = threading.Lock()


def _raise_interruption(signum: int, frame: object) -> None:
    backstop = _BACKSTOP[0]
    if backstop is not None and not _TIMER:
        timer = threading.Timer(backstop, _expire, args=(signum,))
        timer.daemon = True
        _TIMER.append(timer)
        timer.start()
    exc = Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()
    if not _RAISED:
        _RAISED.append(exc)
    raise exc


def _expire(signum: int) -> None:
    # The interruption was lost (or the clean-up hangs): end here, with the same one line.
    if not _ENDING.acquire(blocking=False):
        return  # the command is writing its own line and ends by itself
    _write("anchorcov: terminated" if signum == signal.SIGTERM else "anchorcov: interrupted")
    os._exit(EXIT_TERMINATED if signum == signal.SIGTERM else EXIT_INTERRUPTED)


def _write(line: str) -> None:
    try:
        sys.stderr.write(line + "\n")
        sys.stderr.flush()
    except (OSError, ValueError):
        pass


_PREVIOUS_HOOK: list[object] = [sys.unraisablehook]


def _unraisable(args: object) -> None:
    # An interruption raised where it can only be printed ("Exception ignored on calling ctypes
    # callback function" and a traceback): no output, the backstop ends the process instead.
    if isinstance(getattr(args, "exc_value", None), KeyboardInterrupt):
        return
    hook = _PREVIOUS_HOOK[0]
    if callable(hook):
        hook(args)


def install(backstop: float | None = None) -> None:
    """SIGINT raises ``KeyboardInterrupt`` and SIGTERM :class:`Terminated` (main thread only;
    elsewhere, and for a signal the process ignores, nothing changes). With ``backstop``
    seconds, a signal also arms the timer of the module docstring."""
    if threading.current_thread() is not threading.main_thread():
        return
    _BACKSTOP[0] = backstop
    _RAISED.clear()  # a new command: an earlier one's interruption is not its own
    if sys.unraisablehook is not _unraisable:
        _PREVIOUS_HOOK[0] = sys.unraisablehook
        sys.unraisablehook = _unraisable
    for signum in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(signum) is not signal.SIG_IGN:
            signal.signal(signum, _raise_interruption)


def disarm() -> None:
    """The interruption reached the command, which ends by itself: stop the backstop timer."""
    while _TIMER:
        _TIMER.pop().cancel()


def say_interrupted(line: str) -> None:
    """Stop the backstop and write the interruption's one line to stderr (if the backstop is
    already ending the process, this waits for that instead: one line either way)."""
    with _ENDING:
        disarm()
        _write(line)


def interruption(exc: BaseException | None) -> KeyboardInterrupt | None:
    """The ``KeyboardInterrupt`` (or :class:`Terminated`) that ``exc`` is or was caused by; for
    an ``exc`` whose chain holds none, the one a signal already raised in this process, if any
    (it was lost where it was raised, and ``exc`` is its consequence: module docstring)."""
    first = exc
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return _RAISED[0] if first is not None and _RAISED else None


def exit_status(exc: KeyboardInterrupt) -> int:
    """130 for Ctrl-C, 143 for SIGTERM."""
    return EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED


class Deferred:
    """What :func:`deferred` yields: which signal arrived, if any."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self.signum: int | None = None

    def note(self, signum: int, frame: object) -> None:
        # The first signal decides the exit status; a second one changes nothing.
        if self.signum is None:
            self.signum = signum
        self._event.set()

    def is_set(self) -> bool:
        return self._event.is_set()

    def raise_if_set(self) -> None:
        """Raise the interruption that arrived (``KeyboardInterrupt`` or :class:`Terminated`)."""
        if self.signum == signal.SIGTERM:
            raise Terminated
        if self.is_set():
            raise KeyboardInterrupt


@contextlib.contextmanager
def deferred() -> Iterator[Deferred]:
    """Turn SIGINT and SIGTERM into a flag while the block runs.

    Only signals whose handler raises (Python's default for SIGINT, :func:`install`'s for
    SIGTERM) are deferred; outside the main thread nothing changes and the flag stays unset.
    """
    flag = Deferred()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return
    raising = {signal.default_int_handler, _raise_interruption}
    previous = {}
    for signum in (signal.SIGINT, signal.SIGTERM):
        handler = signal.getsignal(signum)
        if handler in raising:
            previous[signum] = handler
            signal.signal(signum, flag.note)
    try:
        yield flag
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def import_held(name: str) -> types.ModuleType:
    """``importlib.import_module(name)`` with SIGINT and SIGTERM held (:func:`deferred`) until
    it returns, and raised then.

    For the compiled extensions built with pyo3 (pydantic-core, zenoh): their initialisation
    runs Python code (pydantic-core imports ``datetime``'s C API), and an interruption raised
    there makes it fail, which pyo3 turns into a panic: Rust's "thread '<unnamed>' panicked"
    message on stderr and a ``PanicException`` (not an ``Exception``) with a traceback, instead
    of the one line. Seen once in 160 SIGTERMs to ``show small`` on a loaded machine. Already
    imported, it is a dictionary lookup."""
    module = sys.modules.get(name)
    if module is not None:
        return module
    with deferred() as flag:
        try:
            return importlib.import_module(name)
        finally:
            flag.raise_if_set()
