"""``anchorcov view RESULTS_DIR [SCENARIO] [--method M] [--seed S] [--point P] [-o FILE]``.

:func:`add_parser` adds the command to the ``anchorcov`` parser (light: nothing of the
viewer is imported until it runs); :func:`view_command` writes the page
(:func:`anchorcov.viewer.export_view`) and prints its path. Its refusals are one line, exit 2
(:class:`~anchorcov.errors.ResultsError`, printed by :mod:`anchorcov.cli`).
"""

from __future__ import annotations

import argparse
from typing import Any

from .._terminal import METHODS, integer_option
from ..limits import MAX_SEED, MAX_SWEEP_POINTS

__all__ = ["add_parser", "view_command"]


def add_parser(sub: Any) -> None:
    """``view``: its arguments (every option's default shown by the ``anchorcov`` formatter)."""
    view = sub.add_parser(
        "view", help="write an interactive, offline HTML viewer of a results directory's runs"
    )
    view.add_argument("results_dir", help="a directory written by `sweep` or `reproduce`")
    view.add_argument(
        "scenario",
        nargs="?",
        default=None,
        help="the scenario to show (default: the directory's one scenario)",
    )
    view.add_argument(
        "--method",
        default=None,
        choices=list(METHODS),
        help="only this method's runs (default: every method the directory holds)",
    )
    view.add_argument(
        "--seed",
        type=integer_option(0, MAX_SEED),
        default=None,
        metavar="S",
        help="only this seed's runs (default: every seed)",
    )
    view.add_argument(
        "--point",
        type=integer_option(0, MAX_SWEEP_POINTS - 1),
        default=None,
        metavar="P",
        help="only this sweep point's runs (default: every point)",
    )
    view.add_argument(
        "-o",
        "--output",
        default=None,
        metavar="FILE",
        help="the page to write (default: RESULTS_DIR/SCENARIO/view.html)",
    )


def view_command(args: argparse.Namespace) -> int:
    """Write the page, print its path."""
    from .export import export_view

    path = export_view(
        args.results_dir,
        args.scenario,
        method=args.method,
        seed=args.seed,
        point=args.point,
        output=args.output,
    )
    print(path)
    return 0
