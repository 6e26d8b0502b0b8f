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
still ends as an interruption, not as a crash.

:func:`deferred` turns both signals into a flag for a block that must not be broken into
(a process pool's bookkeeping); the caller raises :func:`raise_for` at a safe point.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

__all__ = [
    "EXIT_INTERRUPTED",
    "EXIT_TERMINATED",
    "Deferred",
    "Terminated",
    "deferred",
    "exit_status",
    "install",
    "interruption",
]

EXIT_INTERRUPTED = 128 + signal.SIGINT
EXIT_TERMINATED = 128 + signal.SIGTERM


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C would be, so that the same cleanup runs."""


def _raise_terminated(signum: int, frame: object) -> None:
    raise Terminated


def install() -> None:
    """SIGINT raises ``KeyboardInterrupt`` and SIGTERM :class:`Terminated` (main thread only;
    elsewhere, and for a signal the process ignores, nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        return
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if signal.getsignal(signal.SIGTERM) is not signal.SIG_IGN:
        signal.signal(signal.SIGTERM, _raise_terminated)


def interruption(exc: BaseException | None) -> KeyboardInterrupt | None:
    """The ``KeyboardInterrupt`` (or :class:`Terminated`) that ``exc`` is or was caused by."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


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
    raising = {signal.default_int_handler, _raise_terminated}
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
