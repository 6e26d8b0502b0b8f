"""The ``anchorcov`` process entry point, kept apart so that nothing heavy is imported first.

The signal handling of :mod:`anchorcov._signals` is installed before :mod:`anchorcov.cli` and
its imports load, so that Ctrl-C or SIGTERM in the first fraction of a second (while modules are
still importing) ends the command with one line, as it does later, instead of a traceback.
"""

from . import _signals


def main() -> None:
    """Install the signal handling, import the command line, run it (see ``cli.console_main``)."""
    _signals.install()
    try:
        from .cli import console_main
    except KeyboardInterrupt as exc:
        status = _signals.exit_status(exc)
        word = "terminated" if status == _signals.EXIT_TERMINATED else "interrupted"
        _signals.say_interrupted(f"anchorcov: {word}")
        raise SystemExit(status) from None
    console_main()
