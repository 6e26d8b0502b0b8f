"""The ``anchorcov`` command line.

``anchorcov run SCENARIO_OR_FILE --method {cvt,aoc,aoc-nc,all} [--seed S] [--trials N]
[--set KEY=VALUE …] [--json]``, ``anchorcov list``, ``anchorcov show SCENARIO``.
User errors (bad scenario, bad override, bad argument) print one line on stderr and exit 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from . import __version__

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (no usage dump) with exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"anchorcov: error: {message}\n")


def _build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="anchorcov", description="Anchor-oriented multi-robot coverage without GPS.")
    p.add_argument("--version", action="version", version=f"anchorcov {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="simulate a scenario with one or all methods")
    run.add_argument(
        "scenario", help="a shipped scenario name (see `anchorcov list`) or a .toml file"
    )
    run.add_argument("--method", default="all", choices=["cvt", "aoc", "aoc-nc", "all"])
    run.add_argument("--seed", type=int, default=None, help="trial seed (default: the scenario's)")
    run.add_argument(
        "--trials",
        type=int,
        default=None,
        help="consecutive seeds to run (default: the scenario's `trials`)",
    )
    run.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one scenario key, e.g. sensors.anchor_sigma=0 (repeatable)",
    )
    run.add_argument("--json", action="store_true", help="print one JSON object per run to stdout")

    sub.add_parser("list", help="list the shipped scenarios")
    show = sub.add_parser("show", help="print a scenario's resolved configuration as JSON")
    show.add_argument("scenario")
    show.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    return p


def _fail(message: str) -> NoReturn:
    print(f"anchorcov: error: {message}", file=sys.stderr)
    raise SystemExit(EXIT_USAGE)


def _cmd_run(args: argparse.Namespace) -> int:
    from .experiments import METHODS, load_scenario, preflight, simulate

    if args.trials is not None and args.trials < 1:
        _fail(f"--trials: must be ≥ 1; got {args.trials}")
    if args.seed is not None and args.seed < 0:
        _fail(f"--seed: must be ≥ 0; got {args.seed}")
    scenario = load_scenario(args.scenario, args.overrides)
    methods = list(METHODS) if args.method == "all" else [args.method]
    first = scenario.seed if args.seed is None else args.seed
    trials = scenario.trials if args.trials is None else args.trials
    seeds = range(first, first + trials)
    preflight(scenario, methods, seeds)
    summaries: list[dict[str, Any]] = []
    for method in methods:
        for seed in seeds:
            summary = simulate(scenario, method, seed).summary()
            summaries.append(summary)
            if args.json:
                print(json.dumps(summary), flush=True)
    if not args.json:
        _print_table(scenario.name, summaries)
    return 0


def _mean_std(values: Sequence[float]) -> str:
    n = len(values)
    mean = sum(values) / n
    if n == 1:
        return f"{mean:.4g}"
    std = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    return f"{mean:.4g}±{std:.2g}"


def _print_table(name: str, summaries: list[dict[str, Any]]) -> None:
    from rich.console import Console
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
        conv = f"{len(steps)}/{len(rows)}" + (f" @{_mean_std(steps)}" if steps else "")
        table.add_row(method, *(_mean_std([float(s[k]) for s in rows]) for _, k in columns), conv)
    Console(width=max(160, Console().width)).print(table)


def _cmd_list(_: argparse.Namespace) -> int:
    from .experiments.config import list_scenarios

    for name, description in list_scenarios().items():
        print(f"{name:16s} {description}")
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    from .experiments.config import load_scenario, scenario_to_dict

    print(json.dumps(scenario_to_dict(load_scenario(args.scenario, args.overrides)), indent=2))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``anchorcov`` console script."""
    from .experiments.config import ConfigError
    from .sim import SimulationError

    args = _build_parser().parse_args(argv)
    handlers = {"run": _cmd_run, "list": _cmd_list, "show": _cmd_show}
    try:
        return handlers[args.command](args)
    except (ConfigError, SimulationError) as exc:
        _fail(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
    except KeyboardInterrupt:
        print("anchorcov: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
