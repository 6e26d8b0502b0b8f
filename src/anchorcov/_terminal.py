"""What every ``anchorcov`` command shares on the terminal: one-line errors, exit codes, log
lines, the results table and the first-use notice. :mod:`anchorcov.cli` and
:mod:`anchorcov.runtime.cli` both use it."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any, NoReturn, TextIO

from ._signals import EXIT_INTERRUPTED, EXIT_TERMINATED

__all__ = [
    "EXIT_BROKEN_PIPE",
    "EXIT_FAILED",
    "EXIT_INTERRUPTED",
    "EXIT_TERMINATED",
    "EXIT_USAGE",
    "METHODS",
    "NOT_APPLICABLE",
    "PAPER_METHODS",
    "TABLE_COLUMNS",
    "TABLE_LEGEND",
    "ProgressBar",
    "Spinner",
    "add_set_option",
    "check_int",
    "console",
    "fail",
    "first_use_line",
    "first_use_notice",
    "integer_option",
    "log",
    "number_option",
    "print_table",
    "progress_bar",
    "runs_consensus",
]

EXIT_USAGE = 2
EXIT_FAILED = 1
EXIT_BROKEN_PIPE = 128 + 13  # SIGPIPE
# The runner's (experiments.runner.METHODS and PAPER_METHODS), spelled out here so that the
# command line parses its options without importing the experiments.
METHODS = ("cvt", "aoc", "aoc-nc", "aoc-kf")
PAPER_METHODS = ("cvt", "aoc", "aoc-nc")


def fail(message: str) -> NoReturn:
    print(f"anchorcov: error: {message}", file=sys.stderr)
    raise SystemExit(EXIT_USAGE)


def _integer_words(low: int, high: int, got: object) -> str:
    return f"must be an integer in [{low}, {high}]; got {got}"


def check_int(option: str, value: int | None, low: int, high: int) -> None:
    """Refuse (one line, exit 2) an integer option outside ``low … high``; None is unset.

    The words are :func:`integer_option`'s: an option parsed as ``int`` and checked here reads
    like one whose argparse type checks it."""
    if value is not None and not low <= value <= high:
        fail(f"{option}: {_integer_words(low, high, value)}")


def add_set_option(p: argparse.ArgumentParser, detail: str = "") -> None:
    """``--set KEY=VALUE`` (repeatable, into ``overrides``): the one spelling every command that
    loads a scenario takes; ``detail`` follows "override one scenario key" in its help."""
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"override one scenario key{detail} (repeatable; default: none)",
    )


def integer_option(low: int, high: int) -> Callable[[str], int]:
    """An argparse type: an integer in ``[low, high]``, else ``"must be an integer in [low,
    high]; got 'text'"`` (argparse prefixes the option)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or not low <= value <= high:
            raise argparse.ArgumentTypeError(_integer_words(low, high, repr(text)))
        return value

    return parse


def number_option(accept: Callable[[float], bool], allowed: str) -> Callable[[str], float]:
    """An argparse type: a float that ``accept`` takes, else ``"must be {allowed}; got
    'text'"``; text that is no number reads as NaN, so an ``accept`` written as a chained
    comparison refuses it (and NaN) without a case of its own."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not accept(value):
            raise argparse.ArgumentTypeError(f"must be {allowed}; got {text!r}")
        return value

    return parse


_LOG_LOCK = threading.Lock()


def log(text: str) -> None:
    """One line on stderr, in one write under a lock: the runtime's nodes log from their
    transport threads too, and print()'s two writes (text, then newline) let another thread's
    line in between, which the launcher (reading "world: step K" lines) then misread."""
    with _LOG_LOCK:
        sys.stderr.write(text + "\n")
        sys.stderr.flush()


def mean_std(values: Sequence[float]) -> str:
    n = len(values)
    mean = sum(values) / n
    if n == 1:
        return f"{mean:.4g}"
    std = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    return f"{mean:.4g}±{std:.2g}"


# The result table's columns: (title, summary key, applies to a run without consensus). A
# method that runs no boundary consensus (``cvt`` covers the nominal workspace, ``aoc-nc`` keeps
# every robot's own proposal) has no rounds and nothing agreed: a dash there, not a number.
TABLE_COLUMNS = (
    ("cost H(T)", "final_cost", True),
    ("optimum H*", "optimal_cost", True),
    ("regret r(T)", "final_regret", True),
    ("cum. regret R(T)", "cumulative_regret", True),
    ("consensus rounds", "consensus_rounds", False),
    ("radius agreed (m)", "agreed_radius", False),
    ("angle agreed (°)", "agreed_angle_deg", False),
    ("collisions", "collisions", True),
)
NOT_APPLICABLE = "—"
TABLE_LEGEND = (
    "H: coverage cost at the last step, H*: best global CVT, r = H − H*, R(T) = Σ_t r(t); "
    "rounds: at step 0; —: the method runs no consensus; converged: runs that converged / "
    "runs, @ their mean convergence step; collisions: contact episodes, pairs of robots closer "
    "than two body radii (from truth)"
)


def runs_consensus(summary: dict[str, Any]) -> bool:
    """Whether the run behind ``summary`` ran boundary consensus (``aoc``): only such a run
    has a consensus target (``target_radius``; None otherwise, see ``RunResult.summary``)."""
    return summary.get("target_radius") is not None


def print_table(name: str, summaries: list[dict[str, Any]]) -> None:
    """The mean ± std of each method's runs, one row a method, with the legend under it."""
    from rich.table import Table

    trials = len({s["seed"] for s in summaries})
    table = Table(title=f"{name}: {trials} trial(s) per method (mean ± std)")
    table.add_column("method", no_wrap=True)
    for title, _, _ in TABLE_COLUMNS:
        table.add_column(title, justify="right", no_wrap=True)
    table.add_column("converged", justify="right", no_wrap=True)
    for method in dict.fromkeys(s["method"] for s in summaries):
        rows = [s for s in summaries if s["method"] == method]
        steps = [s["converged_step"] for s in rows if s["converged_step"] is not None]
        conv = f"{len(steps)}/{len(rows)}" + (f" @{mean_std(steps)}" if steps else "")
        consensus = all(runs_consensus(s) for s in rows)
        cells = [
            mean_std([float(s[key]) for s in rows])
            # A summary without the key (a robot process's older world) has nothing to show.
            if (without or consensus) and all(s.get(key) is not None for s in rows)
            else NOT_APPLICABLE
            for _, key, without in TABLE_COLUMNS
        ]
        table.add_row(method, *cells, conv)
    out = console(min_width=176)
    out.print(table)
    # One line, as it is: the table is wider than the legend needs, and a terminal narrower
    # than both wraps them alike.
    out.print(TABLE_LEGEND, soft_wrap=True, highlight=False, markup=False)


def console(min_width: int = 0, stderr: bool = False) -> Any:
    """A rich console at least ``min_width`` wide whose closed output pipe is a
    ``BrokenPipeError`` (the command then exits 141, quietly, as ``anchorcov.cli.main`` says),
    not rich's own ``SystemExit(1)``."""
    from rich.console import Console

    class _Console(Console):
        def on_broken_pipe(self) -> None:
            self.quiet = True
            raise BrokenPipeError

    width = max(min_width, Console(stderr=stderr).width) if min_width else None
    return _Console(width=width, stderr=stderr)


# -- the progress bar ---------------------------------------------------------------------------

#: ``update(done, total)``, optionally with a description of what runs now.
ProgressHook = Callable[..., None]


class ProgressBar:
    """A rich progress bar on stderr (what, bar, done / total, elapsed, ETA), drawn from its first
    :meth:`update` on, not before: a command that compiles kernels first keeps the first-use
    notice's spinner (:func:`first_use_notice`) alone on the line until there is progress to
    show, so the two live displays never run at once.

    It only reads the counts it is given: whatever calls it (a run's steps, a sweep's tasks, an
    animation's frames) computes exactly what it would without it."""

    def __init__(self, label: str, console: Any, transient: bool = False) -> None:
        self.label = label
        self.console = console
        self.transient = transient
        self._bar: Any = None
        self._task: Any = None

    def update(self, done: int, total: int, what: str | None = None) -> None:
        if self._bar is None:
            self._start(total)
        fields = {} if what is None else {"description": what}
        self._bar.update(self._task, completed=done, total=total, **fields)

    __call__ = update

    def _start(self, total: int) -> None:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self._bar = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn(self.label),
            TextColumn("elapsed"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=self.console,
            transient=self.transient,
            # What the command prints meanwhile (``run --json``) stays on its own stream.
            redirect_stdout=False,
            redirect_stderr=False,
        )
        self._task = self._bar.add_task("", total=total)
        self._bar.start()

    @contextlib.contextmanager
    def paused(self) -> Iterator[None]:
        """The bar off the terminal while the block writes to it (a line on stdout, when stdout
        is the same terminal), then drawn again below what was written."""
        bar = self._bar
        if bar is None:
            yield
            return
        bar.stop()
        try:
            yield
        finally:
            bar.start()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()


def stderr_is_terminal() -> bool:
    """Whether stderr is a terminal (False where it cannot be told: closed, replaced)."""
    try:
        return bool(sys.stderr.isatty())
    except (AttributeError, ValueError):
        return False


@contextlib.contextmanager
def progress_bar(label: str, quiet: bool, transient: bool = False) -> Iterator[ProgressBar | None]:
    """A :class:`ProgressBar` counting ``label`` (``"tasks"``, ``"steps"``, ``"frames"``) on
    stderr, or None with ``quiet`` or where stderr is no terminal: in a log or a pipe a bar
    would be noise. ``transient``: erased at the end (the command's own output follows)."""
    if quiet or not stderr_is_terminal():
        yield None
        return
    bar = ProgressBar(label, console(stderr=True), transient)
    try:
        yield bar
    finally:
        bar.close()


# -- the first-use notice ------------------------------------------------------------------------

_FRAMES = "⠋⠙⠹⠸⠼⠴⠦⠧⠇⠏"
_ASCII_FRAMES = "|/-\\"
_FRAME_S = 0.1
_ERASE = "\r\x1b[2K"  # to the line's start, then clear the whole line


def first_use_line(hint: bool = True) -> str:
    """The notice's words, with the one measured estimate (:data:`_jitcache.FIRST_USE_S`);
    without ``hint``, the shorter form a terminal of 80 columns has room for."""
    from ._jitcache import FIRST_USE_S

    about = f"one time, about {FIRST_USE_S} s"
    if not hint:
        return f"anchorcov: compiling kernels for first use ({about})"
    return f"anchorcov: compiling kernels for first use ({about}; `anchorcov warm` does it ahead)"


class Spinner:
    """One line on a terminal with a spinner at its end, redrawn by a daemon thread until
    :meth:`stop`, which erases it (or, ``keep``, leaves the whole words as a finished line).

    Every write, the thread's and the last one, happens under one lock after checking that the
    spinner still runs, so nothing of it can follow the output that stopped it."""

    def __init__(self, text: str, stream: TextIO, shorter: str = "") -> None:
        self._stream = stream
        try:
            (_FRAMES + "…").encode(getattr(stream, "encoding", None) or "ascii")
            self.frames, ellipsis = _FRAMES, "…"
        except (LookupError, UnicodeEncodeError):
            self.frames, ellipsis = _ASCII_FRAMES, "..."  # a terminal without those characters
        width = _columns(stream)
        # A line wider than the terminal wraps, and the carriage return of the next frame would
        # then redraw only its last row: the shorter words where they fit, else cut to fit
        # (spinner and its space included).
        self.full = text  # the words a finished line keeps: it may wrap
        if len(text) + 2 > width and shorter:
            text = shorter
        if len(text) + 2 > width:
            text = text[: max(0, width - 2 - len(ellipsis))] + ellipsis
        self.text = text
        self._lock = threading.Lock()
        self._stopped = threading.Event()
        self._running = False
        self.thread = threading.Thread(target=self._spin, name="first-use-spinner", daemon=True)

    def start(self) -> None:
        self._running = True
        self.thread.start()

    def _spin(self) -> None:
        frame = 0
        while True:
            with self._lock:
                if not self._running:
                    return
                self._write(f"\r{self.text} {self.frames[frame % len(self.frames)]}")
            frame += 1
            if self._stopped.wait(_FRAME_S):
                return

    def stop(self, keep: bool = False) -> None:
        """Erase the line (``keep``: end it as a line of its own); later calls do nothing."""
        with self._lock:
            if not self._running:
                return
            # The last write before the flag: an interruption in between leaves the spinner
            # running, for the next stop (the notice's own, on the way out) to finish.
            self._write(f"{_ERASE}{self.full}\n" if keep else _ERASE)
            self._running = False
            self._stopped.set()

    def _write(self, text: str) -> None:
        with contextlib.suppress(OSError, ValueError):
            self._stream.write(text)
            self._stream.flush()


def _columns(stream: TextIO) -> int:
    """The terminal's width; 80 where it cannot be told (a terminal of size 0, a pipe)."""
    try:
        columns = os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, OSError, ValueError):
        columns = 0
    return columns or 80


class _Interceptor:
    """A text stream that calls ``before`` with the text of each write before passing it on:
    the notice ends before the command's first output, whichever stream and thread it is on."""

    def __init__(self, stream: TextIO, before: Callable[[str], None]) -> None:
        self._stream = stream
        self._before = before

    def write(self, text: str) -> int:
        if text:
            self._before(text)
        return self._stream.write(text)

    def writelines(self, lines: Sequence[str]) -> None:
        for line in lines:
            self.write(line)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


@contextlib.contextmanager
def first_use_notice(show: bool, keep_on_stderr: bool = False) -> Iterator[Spinner | None]:
    """While the block runs, :func:`first_use_line` with a spinner on stderr (when ``show``).

    It ends, erased, at the first output on stdout, at the first line of anchorcov's own on
    stderr (an error, a warning, the interruption's line) and when the block ends however it
    ends; other output on stderr (a progress bar, the bench's case lines), with
    ``keep_on_stderr``, ends it as a line of its own above that output, where it can still be
    read. Writes only to stderr: a ``--json`` stdout never sees it."""
    if not show:
        yield None
        return
    out, err = sys.stdout, sys.stderr
    spinner = Spinner(first_use_line(), err, first_use_line(hint=False))

    def on_err(text: str) -> None:
        spinner.stop(keep=keep_on_stderr and not text.startswith("anchorcov: "))

    sys.stdout = proxy_out = _Interceptor(out, lambda _: spinner.stop())  # type: ignore[assignment]
    sys.stderr = proxy_err = _Interceptor(err, on_err)  # type: ignore[assignment]
    spinner.start()
    try:
        yield spinner
    finally:
        spinner.stop()
        # Unless someone replaced them meanwhile (and will put ours back).
        if sys.stdout is proxy_out:
            sys.stdout = out
        if sys.stderr is proxy_err:
            sys.stderr = err
