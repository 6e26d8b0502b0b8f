"""How a robot or world process ends: promptly, with one line, whatever its peers and pipes do.

A node holds a Zenoh session whose threads run its callbacks. Left to the interpreter's own
exit, such a process can hang: a summary written to a pipe nobody reads any more raises, and
the interpreter then waits in its shutdown on Zenoh's threads, deaf to SIGTERM (seen: robots of
a killed launcher alive after 90 s). So a node process never goes through that exit. Its
output is written defensively (:func:`say`: a closed pipe is noted, never raised), its session
is closed on a thread of its own with a bounded wait (``session.close_session``), and
:meth:`Ending.finish` flushes what it can and ends the process with ``os._exit``.

SIGINT and SIGTERM (:meth:`Ending.arm`) ask the node to stop (a robot finishes the round it is
in; the world's step loop is interrupted) and start a watchdog: if the process has not ended
``grace`` seconds later, or at a second signal, it ends there and then. Either way it writes
one line (``anchorcov: terminated`` or ``interrupted``, as every ``anchorcov`` command does)
and exits 143 or 130 (:mod:`anchorcov._signals`).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Callable
from typing import IO, NoReturn

from .. import _signals

__all__ = ["EXIT_BROKEN_PIPE", "Ending", "say"]

EXIT_BROKEN_PIPE = 128 + signal.SIGPIPE
_LOCK = threading.Lock()


def say(text: str, stream: IO[str] | None = None) -> bool:
    """Write ``text`` and a newline to ``stream`` (stderr by default) in one write under a lock,
    and flush it; False, never an exception, if the stream is closed or its pipe broken."""
    with _LOCK:
        try:
            out = sys.stderr if stream is None else stream
            out.write(text + "\n")
            out.flush()
        except (OSError, ValueError):
            return False
    return True


class Ending:
    """The end of one node process (module docstring)."""

    def __init__(self, grace: float = 1.0) -> None:
        self.grace = grace
        #: The first of SIGINT or SIGTERM that arrived, if any.
        self.signum: int | None = None
        self._raise = False
        self._said = False
        self._once = threading.Lock()
        #: Written to stdout if the watchdog ends the process (a robot's report).
        self.report: Callable[[], str] | None = None

    def arm(self, stop: Callable[[], None] | None = None, *, raise_: bool = False) -> None:
        """From now on SIGINT and SIGTERM call ``stop()`` (if given) and, with ``raise_``, raise
        the interruption in the main thread (until :meth:`calm`); a watchdog then ends the
        process after ``grace`` seconds. Signals the process ignores stay ignored."""
        self._raise = raise_

        def on_signal(signum: int, frame: object) -> None:
            if self.signum is not None:
                self._hard_exit()  # a second signal: no more waiting
            self.signum = signum
            timer = threading.Timer(self.grace, self._hard_exit)
            timer.daemon = True
            timer.start()
            if stop is not None:
                stop()
            if self._raise:
                raise _signals.Terminated if signum == signal.SIGTERM else KeyboardInterrupt

        for signum in (signal.SIGINT, signal.SIGTERM):
            if signal.getsignal(signum) is not signal.SIG_IGN:
                signal.signal(signum, on_signal)

    def calm(self) -> None:
        """Signals no longer raise (the node's loop is over: closing must not be broken into)."""
        self._raise = False

    def note(self, exc: BaseException) -> None:
        """Record the interruption ``exc`` stands for (a signal that reached the main thread
        before :meth:`arm`, or raised by it)."""
        if self.signum is None:
            found = _signals.interruption(exc)
            if found is not None:
                self.signum = (
                    signal.SIGTERM if _signals.exit_status(found) == 143 else signal.SIGINT
                )

    def status(self, code: int) -> int:
        """``code``, or 130 / 143 if a signal arrived."""
        if self.signum == signal.SIGTERM:
            return _signals.EXIT_TERMINATED
        if self.signum == signal.SIGINT:
            return _signals.EXIT_INTERRUPTED
        return code

    def _line(self) -> None:
        with self._once:
            if self._said or self.signum is None:
                return
            self._said = True
        word = "terminated" if self.signum == signal.SIGTERM else "interrupted"
        say(f"anchorcov: {word}")

    def _hard_exit(self) -> NoReturn:
        # The report and the line from a thread of their own: a write to a full pipe nobody
        # drains would block the exit itself.
        writer = threading.Thread(target=self._last_words, daemon=True)
        writer.start()
        writer.join(0.2)
        os._exit(self.status(1))

    def _last_words(self) -> None:
        if self.report is not None:
            # A robot's report is read from its counters while its main thread may still be
            # mid-round (a first step that compiles, on a loaded machine): best effort.
            try:
                text = self.report()
            except Exception:
                text = None
            if text is not None:
                say(text, stream=sys.stdout)
        self._line()

    def finish(self, code: int) -> NoReturn:
        """Write the interruption's line if a signal arrived, flush, and end the process with
        ``code`` (or 130 / 143)."""
        self._line()
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass  # a broken pipe: nothing more can reach the reader
        os._exit(self.status(code))
