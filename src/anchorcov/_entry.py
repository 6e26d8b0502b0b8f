"""The ``anchorcov`` process entry point, kept apart so that nothing heavy is imported first.

The signal handling of :mod:`anchorcov._signals` is installed before :mod:`anchorcov.cli` and
its imports load, so that Ctrl-C or SIGTERM in the first fraction of a second (while modules are
still importing) ends the command with one line, as it does later, instead of a traceback.
"""

import signal as _signal


def _early(signum: int, _frame: object) -> None:
    """A signal before :func:`main` installed the real handling (``_signals`` and its imports
    still loading: tens of milliseconds on a loaded machine, more without cached bytecode):
    the same one line and status as later, not the interpreter's KeyboardInterrupt traceback.
    Nothing has started, so ending the process at once leaves nothing half done."""
    import os
    import sys

    word = "interrupted" if signum == _signal.SIGINT else "terminated"
    sys.stderr.write(f"anchorcov: {word}\n")
    sys.stderr.flush()
    os._exit(128 + signum)


def install_early() -> None:
    """:func:`_early` for SIGINT and SIGTERM, except where the parent ignores the signal (it
    stays ignored). Also the first step of a child the launcher's fork server starts."""
    for signum in (_signal.SIGINT, _signal.SIGTERM):
        if _signal.getsignal(signum) is not _signal.SIG_IGN:
            _signal.signal(signum, _early)


# First of all, before anything else is imported.
install_early()

from . import _signals  # noqa: E402


def main() -> None:
    """Install the signal handling, import the command line, run it (see ``cli.console_main``)."""
    try:
        # In the try too: a signal landing while the handlers are replaced raises here.
        _signals.install()
        from .cli import console_main
    except KeyboardInterrupt as exc:
        status = _signals.exit_status(exc)
        word = "terminated" if status == _signals.EXIT_TERMINATED else "interrupted"
        _signals.say_interrupted(f"anchorcov: {word}")
        raise SystemExit(status) from None
    console_main()
