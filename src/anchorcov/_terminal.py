"""What every ``anchorcov`` command shares on the terminal: one-line errors, exit codes, log
lines and the results table. :mod:`anchorcov.cli` and :mod:`anchorcov.runtime.cli` both use it."""

from __future__ import annotations

import argparse
import math
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

from ._signals import EXIT_INTERRUPTED, EXIT_TERMINATED

__all__ = [
    "EXIT_BROKEN_PIPE",
    "EXIT_FAILED",
    "EXIT_INTERRUPTED",
    "EXIT_TERMINATED",
    "EXIT_USAGE",
    "METHODS",
    "check_int",
    "console",
    "fail",
    "integer_option",
    "log",
    "number_option",
    "print_table",
]

EXIT_USAGE = 2
EXIT_FAILED = 1
EXIT_BROKEN_PIPE = 128 + 13  # SIGPIPE
METHODS = ("cvt", "aoc", "aoc-nc")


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


def print_table(name: str, summaries: list[dict[str, Any]]) -> None:
    from rich.table import Table

    trials = len({s["seed"] for s in summaries})
    table = Table(title=f"{name}: {trials} trial(s) per method (mean ± std)")
    columns = [
        ("final H", "final_cost"),
        ("H*", "optimal_cost"),
        ("final r", "final_regret"),
        ("R(T)", "cumulative_regret"),
        ("rounds", "consensus_rounds"),
        ("r agreed", "agreed_radius"),
        ("θ agreed°", "agreed_angle_deg"),
    ]
    table.add_column("method", no_wrap=True)
    for title, _ in columns:
        table.add_column(title, justify="right", no_wrap=True)
    table.add_column("converged", justify="right", no_wrap=True)
    for method in dict.fromkeys(s["method"] for s in summaries):
        rows = [s for s in summaries if s["method"] == method]
        steps = [s["converged_step"] for s in rows if s["converged_step"] is not None]
        conv = f"{len(steps)}/{len(rows)}" + (f" @{mean_std(steps)}" if steps else "")
        table.add_row(method, *(mean_std([float(s[k]) for s in rows]) for _, k in columns), conv)
    console(min_width=160).print(table)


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
