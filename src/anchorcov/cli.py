"""The ``anchorcov`` command line.

- ``anchorcov list``, ``anchorcov show SCENARIO [--set KEY=VALUE …] [--toml]``
- ``anchorcov new NAME [--from SCENARIO] [-o FILE] [--force]``: write a commented scenario
  template (every key with its meaning, unit and allowed values) that loads as it is.
- ``anchorcov run SCENARIO_OR_FILE --method {cvt,aoc,aoc-nc,all} [--seed S] [--trials N]
  [--set KEY=VALUE …] [--json]``: simulate and print a table (or JSON lines); writes nothing.
  ``--seed S`` alone is that one trial, ``--trials N`` the seeds from S (or the scenario's seed).
- ``anchorcov sweep SCENARIO [--trials N] [--jobs J] [--out DIR] [--dask tcp://HOST:PORT]
  [--set KEY=VALUE …] [--quiet]``: every (sweep point, method, seed) task into ``DIR``
  (default ``results/``); resumable, a rerun skips finished tasks.
- ``anchorcov reproduce [--trials N] [--jobs J] [--out DIR] [--only NAME_OR_FILE …] [--dask …]
  [--quiet]``: sweep every shipped scenario (or the named ones, shipped names or .toml files),
  then draw the figures and write the report.
- ``anchorcov verify RESULTS_DIR``: check every task's checksums, the manifest and the
  summaries; list what is damaged (exit 0: all verify, 1: damage found).
- ``anchorcov plot RESULTS_DIR [--svg] [--only NAME_OR_FILE …]``, ``anchorcov report
  RESULTS_DIR [--only NAME_OR_FILE …]``: the figures; the figures and REPORT.md/REPORT.html.
- ``anchorcov view RESULTS_DIR [SCENARIO] [--method M] [--seed S] [--point P] [-o FILE]``: an
  interactive, offline HTML page of the runs (:mod:`anchorcov.viewer`; docs/viewing.md).
- ``anchorcov animate SCENARIO --method M [--seed S] -o FILE.gif|.mp4 [--robot I] [--fps N]
  [--stride K] [--set KEY=VALUE …]``.
- ``anchorcov export RESULTS_DIR [SCENARIO] [--method M] [--point P] [--seed S] -o FILE.mcap``:
  one task of a results directory as an MCAP file for Foxglove (docs/export.md; needs the
  ``mcap`` extra).
- ``anchorcov bench [--quick] [--json] [--out DIR] [--only CASE …]``: medians of the hot paths
  on this machine (:mod:`anchorcov.bench`), a table, ``DIR/bench.json`` and ``DIR/bench.png``.
- ``anchorcov warm [--jobs N] [--bench] [--quiet] [--profile FILE]``: compile ahead of need,
  in N worker processes, the kernels the commands that simulate use (:mod:`anchorcov.warm`).

On a terminal, a command that simulates and finds the kernel cache cold says so in one line
with a spinner on stderr (``--quiet`` silences it) until its own output starts; ``run``
(steps), ``sweep`` and ``reproduce`` (tasks) and ``animate`` (frames) then show a progress bar
there, on a terminal only and not with ``--quiet``. Every option's ``--help`` shows its default.

User errors (bad scenario, bad override, bad argument, unusable or damaged results directory)
print one line on stderr and exit 2. SIGINT (Ctrl-C) and SIGTERM end any command, and every
process it started, with one line and exit 130 or 143; a sweep keeps the finished tasks.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from . import __version__, _signals
from ._movies import MAX_FPS
from ._terminal import (
    EXIT_BROKEN_PIPE,
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_TERMINATED,
    EXIT_USAGE,
    METHODS,
    add_set_option,
    check_int,
    fail,
    first_use_notice,
    integer_option,
    log,
    print_table,
    progress_bar,
)
from ._terminal import console as terminal_console
from .errors import ConfigError, ResultsError, SimulationError
from .limits import MAX_JOBS, MAX_SEED, MAX_STEPS, MAX_SWEEP_POINTS, MAX_TRIALS
from .runtime import cli as runtime_cli
from .runtime import node_cli
from .viewer import cli as view_cli

if TYPE_CHECKING:
    from .experiments.config import Scenario


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Every option's help ends with its default, ``(default: 0.5)``, unless its help says what
    the default is already (``default: the scenario's``), it is a flag (off unless given) or it
    is required (``(required)``); description and epilog keep their line breaks."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        return "".join(indent + line for line in text.splitlines(keepends=True))

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if not action.option_strings or action.nargs == 0 or "default" in text:
            return text
        if action.required:
            return f"{text} (required)"
        if action.default is None or action.default == [] or action.default is argparse.SUPPRESS:
            return text  # no value to show: the help itself must say what happens without it
        return f"{text} (default: %(default)s)"


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (no usage dump) with exit code 2, and every
    command's help shows each option's default (:class:`_HelpFormatter`)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)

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
    run.add_argument(
        "--method",
        default="all",
        choices=[*METHODS, "all"],
        help="cvt (GPS baseline), aoc (anchor-oriented, boundary consensus), aoc-nc (no "
        "consensus), aoc-kf (aoc with a Kalman-filtered anchor, beyond the paper), or all: the "
        "paper's three (cvt, aoc, aoc-nc)",
    )
    run.add_argument(
        "--seed",
        type=int,
        default=None,
        metavar="S",
        help="run this one trial seed; with --trials N, the seeds S … S+N-1 (default: the "
        "scenario's seed and trials)",
    )
    run.add_argument(
        "--trials",
        type=int,
        default=None,
        metavar="N",
        help="consecutive seeds to run, from --seed or the scenario's seed (default: 1 with "
        "--seed, else the scenario's `trials`)",
    )
    add_set_option(run, ", e.g. sensors.anchor_sigma=0")
    run.add_argument("--json", action="store_true", help="print one JSON object per run to stdout")
    run.add_argument(
        "--quiet",
        action="store_true",
        help="no notices or progress bar on stderr (the results still print)",
    )

    runtime_cli.add_parsers(sub)
    _add_robotarium_parser(sub)
    _add_export_parser(sub)
    view_cli.add_parser(sub)

    sub.add_parser("list", help="list the shipped scenarios")
    show = sub.add_parser(
        "show", help="print a scenario's resolved configuration as JSON (or --toml)"
    )
    show.add_argument(
        "scenario", help="a shipped scenario name (see `anchorcov list`) or a .toml file"
    )
    add_set_option(show)
    show.add_argument(
        "--toml", action="store_true", help="print it as a TOML scenario file that loads back"
    )
    new = sub.add_parser("new", help="write a commented scenario template that loads as it is")
    new.add_argument("name", help="the new scenario's name (and, without -o, NAME.toml)")
    new.add_argument(
        "--from",
        dest="base",
        default=None,
        metavar="SCENARIO",
        help="start from this scenario's values (a shipped name or a .toml file); default: "
        "every default",
    )
    new.add_argument(
        "-o", "--output", default=None, metavar="FILE", help="file to write (default: NAME.toml)"
    )
    new.add_argument("--force", action="store_true", help="overwrite FILE if it exists")

    sweep = sub.add_parser("sweep", help="run every task of a scenario into a results directory")
    sweep.add_argument(
        "scenario", help="a shipped scenario name (see `anchorcov list`) or a .toml file"
    )
    _add_sweep_options(sweep)
    add_set_option(sweep, ", part of the configuration's hash")

    reproduce = sub.add_parser(
        "reproduce", help="sweep the shipped scenarios, then draw the figures and the report"
    )
    _add_sweep_options(reproduce)
    reproduce.add_argument(
        "--only",
        nargs="+",
        default=None,
        metavar="NAME_OR_FILE",
        help="only these scenarios: shipped names or .toml files (default: every shipped one)",
    )

    verify = sub.add_parser(
        "verify", help="check every file of a results directory; report what is damaged"
    )
    verify.add_argument("results_dir", help="a directory written by `sweep` or `reproduce`")

    plot = sub.add_parser("plot", help="draw the figures of a results directory")
    plot.add_argument("results_dir", help="a directory written by `sweep` or `reproduce`")
    plot.add_argument("--svg", action="store_true", help="write SVG files beside the PNG files")
    _add_only_option(plot)
    report = sub.add_parser(
        "report", help="draw the figures and write REPORT.md and REPORT.html of a results directory"
    )
    report.add_argument("results_dir", help="a directory written by `sweep` or `reproduce`")
    _add_only_option(report)

    animate = sub.add_parser("animate", help="render one run as a GIF or MP4")
    animate.add_argument(
        "scenario", help="a shipped scenario name (see `anchorcov list`) or a .toml file"
    )
    animate.add_argument(
        "--method", required=True, choices=list(METHODS), help="the method to run and draw"
    )
    animate.add_argument("--seed", type=int, default=None, help="default: the scenario's seed")
    animate.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="FILE",
        help="FILE.gif (Pillow) or FILE.mp4 (needs ffmpeg), in an existing directory",
    )
    animate.add_argument(
        "--robot",
        type=int,
        default=None,
        help="also draw robot I's own view of the partition (default: the global view only)",
    )
    animate.add_argument(
        "--fps",
        type=integer_option(1, MAX_FPS),
        default=10,
        metavar="N",
        help=f"frames per second of the movie, 1 … {MAX_FPS} (default: %(default)s)",
    )
    animate.add_argument(
        "--stride",
        type=integer_option(1, MAX_STEPS),
        default=1,
        metavar="K",
        help="one frame every K recorded states (a run of T steps records T + 1); the last "
        "state is always shown (default: %(default)s, every state)",
    )
    add_set_option(animate)
    bench = sub.add_parser("bench", help="time the hot paths on this machine (medians)")
    bench.add_argument(
        "--quick", action="store_true", help="every case and size, fewer repetitions"
    )
    bench.add_argument("--json", action="store_true", help="print the report as one JSON object")
    bench.add_argument(
        "--out", default="bench-results", metavar="DIR", help="where bench.json and bench.png go"
    )
    bench.add_argument(
        "--only",
        nargs="+",
        default=None,
        metavar="CASE",
        help="only these cases (default: every case but fresh-reproduce and fresh-test, "
        "make in a fresh clone, minutes each)",
    )
    warm = sub.add_parser(
        "warm", help="compile the kernels ahead of need (an empty cache costs minutes on first use)"
    )
    warm.add_argument(
        "--jobs",
        type=integer_option(1, MAX_JOBS),
        default=None,
        help="worker processes (default: the cores available, at most 2)",
    )
    warm.add_argument("--quiet", action="store_true", help="print nothing but errors")
    warm.add_argument(
        "--bench",
        action="store_true",
        help="also the bench's set-ups (large teams, threads, a disk graph)",
    )
    warm.add_argument(
        "--profile",
        default=None,
        metavar="FILE",
        help="write every kernel compiled, with its seconds and worker, as JSON to FILE "
        "(default: no profile)",
    )
    return p


def _add_only_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--only",
        nargs="+",
        default=None,
        metavar="NAME_OR_FILE",
        help="only these scenarios of the directory: their names or their .toml files "
        "(default: every one)",
    )


def _add_sweep_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--trials", type=int, default=None, help="seeds per point (default: the scenario's)"
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=None,
        help="local worker processes (default: the cores available; 1 runs in this process)",
    )
    p.add_argument("--out", default="results", metavar="DIR", help="results directory")
    p.add_argument(
        "--dask",
        default=None,
        metavar="tcp://HOST:PORT",
        help="run the tasks on this running Dask scheduler instead of local processes "
        "(default: local processes)",
    )
    p.add_argument(
        "--quiet", action="store_true", help="print nothing but errors (no progress bar)"
    )


def _cmd_run(args: argparse.Namespace) -> int:
    from .experiments import load_scenario

    check_int("--trials", args.trials, 1, MAX_TRIALS)
    check_int("--seed", args.seed, 0, MAX_SEED)
    scenario = load_scenario(args.scenario, args.overrides)
    # The simulator after the scenario: a refusal waits for no kernels (a second of imports).
    from .experiments import preflight, simulate
    from .experiments.runner import PAPER_METHODS

    methods = list(PAPER_METHODS) if args.method == "all" else [args.method]
    seeds = _run_seeds(scenario.seed, scenario.trials, args.seed, args.trials)
    preflight(scenario, methods, seeds)
    summaries: list[dict[str, Any]] = []
    runs = [(m, seed) for m in methods for seed in seeds]
    total = len(runs) * scenario.steps
    from .warm import compiling_ahead

    # The bar goes when the run ends (the table follows); a JSON line meant for this same
    # terminal is written with the bar off the screen, not through it. A first run's later
    # kernels (a density's, the team's step) compile in a helper meanwhile (warm.compiling_ahead).
    with (
        compiling_ahead(scenario, methods),
        progress_bar("steps", args.quiet, transient=True) as bar,
    ):
        paused = bar.paused if bar is not None and _stdout_is_terminal() else None
        for i, (method, seed) in enumerate(runs):
            hook = None
            if bar is not None:
                what = f"{method} seed {seed}"

                def hook(step: int, done: int = i * scenario.steps, what: str = what) -> None:
                    bar(done + step, total, what)

            summary = simulate(scenario, method, seed, progress=hook).summary()
            summaries.append(summary)
            if bar is not None:
                bar((i + 1) * scenario.steps, total)
            if args.json:
                with paused() if paused is not None else contextlib.nullcontext():
                    print(json.dumps(summary), flush=True)
    if not args.json:
        print_table(scenario.name, summaries)
    return 0


def _run_seeds(
    scenario_seed: int, scenario_trials: int, seed: int | None, trials: int | None
) -> range:
    """The seeds ``run`` simulates: ``--seed S`` alone one trial, S; with ``--trials N`` the seeds
    S … S+N-1; ``--trials N`` alone N seeds from the scenario's seed; neither, the scenario's
    ``trials`` seeds from its seed."""
    first = scenario_seed if seed is None else seed
    if trials is None:
        trials = scenario_trials if seed is None else 1
    return range(first, first + trials)


def _add_robotarium_parser(sub: Any) -> None:
    robotarium = sub.add_parser(
        "robotarium",
        help="run the team inside the Robotarium's own simulator (headless; needs the "
        "robotarium extra)",
    )
    robotarium.add_argument(
        "scenario", help="a shipped scenario name (see `anchorcov list`) or a .toml file"
    )
    robotarium.add_argument(
        "--method",
        default="aoc",
        choices=["aoc", "aoc-nc", "cvt"],
        help="aoc (anchor-oriented, boundary consensus), aoc-nc (no consensus) or cvt (the "
        "GPS baseline: true world-frame poses)",
    )
    robotarium.add_argument(
        "--seed",
        type=int,
        default=None,
        metavar="S",
        help="the trial seed (default: the scenario's seed)",
    )
    robotarium.add_argument(
        "--steps",
        type=integer_option(1, MAX_STEPS),
        default=None,
        metavar="K",
        help="Robotarium steps of 0.033 s (default: the scenario's duration, steps × dt)",
    )
    add_set_option(robotarium, ", e.g. sensors.anchor_sigma=0")
    robotarium.add_argument(
        "--json", action="store_true", help="print the run's JSON object (run --json's keys)"
    )
    robotarium.add_argument(
        "--quiet",
        action="store_true",
        help="no notices or progress bar on stderr (the results still print)",
    )


def _cmd_robotarium(args: argparse.Namespace) -> int:
    """``anchorcov robotarium``: one trial in the Robotarium's simulator
    (:mod:`anchorcov.robotarium`); its errors are one line, exit 2."""
    from .experiments import load_scenario
    from .robotarium import default_steps, run_robotarium

    check_int("--seed", args.seed, 0, MAX_SEED)
    scenario = load_scenario(args.scenario, args.overrides)
    seed = scenario.seed if args.seed is None else args.seed
    steps = default_steps(scenario) if args.steps is None else args.steps
    with progress_bar("steps", args.quiet, transient=True) as bar:
        hook = None
        if bar is not None:
            what = f"{args.method} seed {seed} (robotarium)"

            def hook(step: int) -> None:
                bar(step, steps, what)

        summary = run_robotarium(scenario, args.method, seed, steps, progress=hook).summary()
    if args.json:
        print(json.dumps(summary), flush=True)
    else:
        print_table(f"{scenario.name} (robotarium)", [summary])
    return 0


def _add_export_parser(sub: Any) -> None:
    export = sub.add_parser(
        "export",
        help="write one run of a results directory as an MCAP file for Foxglove (needs the "
        "mcap extra)",
    )
    export.add_argument("results_dir", help="a directory written by `sweep` or `reproduce`")
    export.add_argument(
        "scenario",
        nargs="?",
        default=None,
        help="a scenario of the directory (default: its only one)",
    )
    export.add_argument(
        "--method",
        default=None,
        help="the task's method (default: the scenario's only one)",
    )
    export.add_argument(
        "--point",
        type=integer_option(0, MAX_SWEEP_POINTS - 1),
        default=None,
        metavar="P",
        help="the sweep point (default: the first with a finished task of the method)",
    )
    export.add_argument(
        "--seed",
        type=integer_option(0, MAX_SEED),
        default=None,
        metavar="S",
        help="the trial seed (default: the smallest finished at that point)",
    )
    export.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="FILE",
        help="FILE.mcap, in an existing directory (replaced if it exists)",
    )


def _cmd_export(args: argparse.Namespace) -> int:
    """``anchorcov export``: one finished task as MCAP (:mod:`anchorcov.export`); the file
    appears whole or not at all, and every refusal is one line, exit 2."""
    output = Path(args.output)
    if output.suffix != ".mcap":
        fail(f"-o: {str(output)!r} must end in .mcap (Foxglove opens files by their suffix)")
    if output.is_dir():
        fail(f"-o: {output} is a directory; allowed: a .mcap file to write")
    if not output.parent.is_dir():
        fail(f"-o: no directory {output.parent}; allowed: a file in an existing directory")
    folder = Path(args.results_dir)
    _results_scenarios(folder, None)
    from .experiments.reading import load_results
    from .export.mcap_file import load_packages, write_mcap
    from .export.states import run_states, select_task

    load_packages()  # a missing extra is refused before the results are read
    data, task = select_task(
        load_results(folder), args.scenario, args.method, args.point, args.seed
    )
    states = run_states(data, task)
    if states.unrecorded:
        log(f"anchorcov: note: {states.task_id} records no {' and no '.join(states.unrecorded)}")
    try:
        write_mcap(states, output)
    except OSError as exc:
        fail(f"-o: cannot write {output}: {exc.strerror or type(exc).__name__}")
    print(output)
    return 0


def _stdout_is_terminal() -> bool:
    try:
        return bool(sys.stdout.isatty())
    except (AttributeError, ValueError):
        return False


def _cmd_list(_: argparse.Namespace) -> int:
    from .experiments.config import list_scenarios

    for name, description in list_scenarios().items():
        print(f"{name:16s} {description}")
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    from .experiments.config import load_scenario, scenario_to_dict

    scenario = load_scenario(args.scenario, args.overrides)
    if args.toml:
        from .experiments.config.toml_text import scenario_to_toml

        given = " ".join(["anchorcov show", args.scenario, *(f"--set {o}" for o in args.overrides)])
        sys.stdout.write(
            scenario_to_toml(scenario, f"Resolved scenario {scenario.name!r} ({given} --toml).")
        )
        return 0
    print(json.dumps(scenario_to_dict(scenario), indent=2))
    return 0


def _cmd_new(args: argparse.Namespace) -> int:
    import re

    from .experiments.config import (
        Scenario,
        load_scenario,
        scenario_from_dict,
        scenario_to_dict,
    )
    from .experiments.config.template import scenario_template

    if not args.name or "\n" in args.name or "\r" in args.name:
        fail("NAME: must be one non-empty line of text")
    if args.output is None and not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", args.name):
        fail(
            f"NAME: {args.name!r} is not a plain file name; allowed: letters, digits, '_', '-', "
            "'.' (or give -o FILE)"
        )
    output = Path(args.output if args.output is not None else f"{args.name}.toml")
    if output.suffix != ".toml":
        fail(f"-o: {str(output)!r} must end in .toml (a scenario file)")
    if output.is_dir():
        fail(f"-o: {output} is a directory; allowed: a .toml file to write")
    if (output.exists() or output.is_symlink()) and not args.force:
        fail(f"{output}: exists; allowed: another -o FILE, or --force to overwrite it")
    if not output.parent.is_dir():
        fail(f"-o: no directory {output.parent}; allowed: a file in an existing directory")
    base = None if args.base is None else load_scenario(args.base)
    text = scenario_template(args.name, base, origin=args.base or "")
    # The template must load as it is; checked before anything is written.
    import tomllib

    check = scenario_from_dict(tomllib.loads(text), f"template of {args.name!r}")
    expected = scenario_from_dict({**scenario_to_dict(base or Scenario(name=args.name))})
    if check != expected.model_copy(update={"name": args.name}):
        raise AssertionError("the template does not load back to its scenario")
    output.write_text(text, encoding="utf-8")
    print(output)
    return 0


def _check_sweep_args(args: argparse.Namespace) -> None:
    check_int("--trials", args.trials, 1, MAX_TRIALS)
    check_int("--jobs", args.jobs, 1, MAX_JOBS)
    if args.dask is not None:
        from .experiments.tasks import SweepError, parse_dask_address

        if args.jobs is not None:
            fail("--jobs: not used with --dask (the cluster's workers set the parallelism)")
        try:
            args.dask = parse_dask_address(args.dask)
        except SweepError as exc:
            fail(str(exc))


def _progress(quiet: bool) -> contextlib.AbstractContextManager[Callable[[int, int], None] | None]:
    """A progress bar of tasks done / total on stderr (:func:`anchorcov._terminal.progress_bar`),
    or None when quiet or where stderr is no terminal."""
    return progress_bar("tasks", quiet)


def _sweep(args: argparse.Namespace, scenarios: Sequence[Scenario]) -> int:
    """Run the sweeps; one-line errors (exit 2), Ctrl-C → one line, exit 130."""
    from .experiments.tasks import SweepError, TaskFailed, run_sweeps

    finished = [0]
    try:
        with _progress(args.quiet) as show:

            def count(done: int, total: int) -> None:
                finished[0] = done
                if show is not None:
                    show(done, total)

            reports = run_sweeps(
                scenarios,
                Path(args.out),
                trials=args.trials,
                jobs=args.jobs,
                dask=args.dask,
                progress=count,
            )
    except KeyboardInterrupt as exc:
        status = _signals.exit_status(exc)
        word = "terminated" if status == EXIT_TERMINATED else "interrupted"
        _signals.say_interrupted(
            f"anchorcov: {word}; {finished[0]} task(s) finished in this run are kept in "
            f"{args.out} (rerun the same command to resume)"
        )
        return status
    except TaskFailed as exc:
        if isinstance(exc.cause, ConfigError | SimulationError):
            fail(str(exc))
        print(f"anchorcov: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except (ResultsError, SweepError) as exc:
        fail(str(exc))
    # Damaged tasks that were recomputed, even when quiet: a rerun that silently replaced
    # results would hide that something went wrong with the files.
    for r in reports:
        for line in r.damage_lines():
            print(f"anchorcov: {line}", file=sys.stderr)
    if not args.quiet:
        for r in reports:
            print(
                f"{r.scenario}: {r.tasks_run} task(s) run, {r.tasks_skipped} already finished "
                f"→ {r.summary_csv}"
            )
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .experiments.config import load_scenario

    _check_sweep_args(args)
    return _sweep(args, [load_scenario(args.scenario, args.overrides)])


def _reports() -> Any:
    """:mod:`anchorcov.reports`, imported on first use: matplotlib stays out of the other
    commands' start-up."""
    import importlib

    return importlib.import_module("anchorcov.reports")


def _looks_like_path(text: str) -> bool:
    """As :func:`~anchorcov.experiments.config.load_scenario` reads a name: a path when it ends
    in ``.toml`` or has a separator (or, there, when no shipped scenario has the name and the
    file exists)."""
    return text.endswith(".toml") or "/" in text or "\\" in text


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from .experiments.config import list_scenarios, load_scenario, scenario_hash

    _check_sweep_args(args)
    shipped = list(list_scenarios())
    wanted = shipped if args.only is None else list(dict.fromkeys(args.only))
    for item in wanted:
        if item not in shipped and not _looks_like_path(item) and not Path(item).exists():
            fail(
                f"--only: unknown scenario {item!r}; allowed: {', '.join(shipped)} or a path "
                "to a .toml file"
            )
    scenarios: dict[str, tuple[str, Scenario]] = {}
    for item in wanted:
        scenario = load_scenario(item)  # a bad path: one line (ConfigError)
        seen = scenarios.get(scenario.name)
        if seen is not None and scenario_hash(seen[1]) != scenario_hash(scenario):
            fail(
                f"--only: {seen[0]} and {item} both name scenario {scenario.name!r} with "
                "different configurations; allowed: scenarios of distinct names"
            )
        scenarios.setdefault(scenario.name, (item, scenario))
    code = _sweep(args, [scenario for _, scenario in scenarios.values()])
    if code != 0:
        return code
    reports = _reports()
    out = Path(args.out)
    # Draw once: the report embeds the figures just drawn instead of redrawing them.
    with _warnings_as_lines():
        figures = reports.draw_figures(out, ("png",))
        written = [p for f in figures for p in f.paths]
        written += reports.write_report(out, figures)
    if not args.quiet:
        for path in written:
            print(path)
    return 0


def _results_scenarios(folder: Path, only: Sequence[str] | None) -> list[str] | None:
    """The scenarios of results directory ``folder`` that ``--only`` names (None: all of them).

    Each item is a scenario name the directory holds or a ``.toml`` file whose ``name`` it
    holds; anything else is refused in one line (exit 2)."""
    from .experiments.config import load_scenario
    from .experiments.results import ResultsDir

    if not (folder / "manifest.json").is_file():
        fail(f"{folder}: no manifest.json; allowed: a directory written by `anchorcov sweep`")
    if only is None:
        return None
    held = list((ResultsDir(folder).read_manifest() or {}).get("scenarios", {}))
    allowed = f"{', '.join(held) or 'none'} (or a .toml file of one of them)"
    names: list[str] = []
    for item in dict.fromkeys(only):
        if item in held and not _looks_like_path(item):
            name = item
        elif _looks_like_path(item):
            name = load_scenario(item).name  # a bad path: one line (ConfigError)
        else:
            fail(f"--only: {folder} holds no scenario {item!r}; allowed: {allowed}")
        if name not in held:
            fail(f"--only: {folder} holds no scenario {name!r} (from {item}); allowed: {allowed}")
        names.append(name)
    return list(dict.fromkeys(names))


def _cmd_plot(args: argparse.Namespace) -> int:
    folder = Path(args.results_dir)
    names = _results_scenarios(folder, args.only)
    reports = _reports()
    formats = ("png", "svg") if args.svg else ("png",)
    only = {} if names is None else {"scenarios": names}
    with _warnings_as_lines():
        paths = reports.plot_results(folder, formats, **only)
    for path in paths:
        print(path)
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    """The PNG figures, then REPORT.md and REPORT.html (of the ``--only`` scenarios alone when
    given); every file written, one a line."""
    folder = Path(args.results_dir)
    names = _results_scenarios(folder, args.only)
    reports = _reports()
    only = {} if names is None else {"scenarios": names}
    with _warnings_as_lines():
        figures = reports.draw_figures(folder, ("png",), **only)
        written = [p for f in figures for p in f.paths]
        written += reports.write_report(folder, figures, **only)
    for path in written:
        print(path)
    return 0


@contextmanager
def _warnings_as_lines() -> Iterator[None]:
    """Warnings raised in the block (a figure that cannot be drawn, say) as one line each on
    stderr, ``anchorcov: warning: …``, not Python's two lines of file, line and source."""
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        try:
            yield
        finally:
            for w in caught:
                text = str(w.message).splitlines()[0] if str(w.message) else w.category.__name__
                with contextlib.suppress(OSError):
                    print(f"anchorcov: warning: {text}", file=sys.stderr)


def _cmd_verify(args: argparse.Namespace) -> int:
    """0: every task, the manifest and the summaries verify; 1: damage found (listed); 2: not a
    results directory (one line)."""
    from .experiments.verify import verify_results

    report = verify_results(Path(args.results_dir))
    for line in report.lines():
        print(line)
    return report.exit_code


def _cmd_animate(args: argparse.Namespace) -> int:
    from ._movies import AnimationError, check_output
    from .experiments.config import load_scenario

    check_int("--seed", args.seed, 0, MAX_SEED)
    output = Path(args.output)
    # Before the simulator is even imported: a missing ffmpeg, an unknown suffix or a missing
    # folder costs nothing.
    try:
        check_output(output)
    except AnimationError as exc:
        fail(f"-o: {exc}")
    scenario = load_scenario(args.scenario, args.overrides)
    check_int("--robot", args.robot, 0, scenario.robots.count - 1)
    seed = scenario.seed if args.seed is None else args.seed
    reports = _reports()
    with progress_bar("frames", False, transient=True) as bar:
        path = reports.animate(
            scenario,
            args.method,
            seed,
            output,
            robot=args.robot,
            fps=args.fps,
            stride=args.stride,
            progress=bar,
        )
    print(path)
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from .bench import CASES, OPT_IN_CASES, BenchPlan, run_bench, table_rows, write

    only = args.only or []
    unknown = [c for c in only if c not in (*CASES, *OPT_IN_CASES)]
    if unknown:
        allowed = ", ".join((*CASES, *OPT_IN_CASES))
        fail(f"--only: unknown case {unknown[0]!r}; allowed: {allowed}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        fail(f"--out: {out} exists and is not a directory")

    def progress(case: str) -> None:
        if not args.json:
            print(f"bench: {case} …", file=sys.stderr, flush=True)

    report = run_bench(BenchPlan.make(args.quick, only), progress)
    files = write(report, out)
    # A case that failed is an error record (the others still ran and were written); the exit
    # status says so, for a script or CI that runs the bench.
    failed = [c["case"] for c in report["cases"] if "error" in c]
    status = 1 if failed else 0
    if args.json:
        print(json.dumps(report))
        return status
    from rich.table import Table

    m = report["machine"]
    speed = " → ".join(f"{x:.2f}" for x in m.get("speed_reference_s", []))
    table = Table(
        title=f"anchorcov bench · {m['cores']} cores · {m['cpu']} · Python {m['python']} · "
        f"numpy {m['packages']['numpy']} · numba {m['packages']['numba']}"
        + (f" · speed reference {speed} s" if speed else ""),
        caption=(
            "speed reference: a fixed Python loop's best of 3, before → after (lower is "
            "faster); compare figures only where it agrees"
        )
        if speed
        else None,
    )
    for title in ("case", "N", "density", "median", "min", "max", "runs", "target"):
        table.add_column(title, justify="left" if title in ("case", "density") else "right")
    for row in table_rows(report):
        table.add_row(*row)
    console = terminal_console(min_width=120)
    console.print(table)
    console.print("wrote " + ", ".join(str(f) for f in files))
    if failed:
        log(f"anchorcov: bench: {len(failed)} case(s) failed: {', '.join(dict.fromkeys(failed))}")
    return status


def _cmd_warm(args: argparse.Namespace) -> int:
    from .experiments.tasks import default_jobs
    from .warm import WarmFailed, run_warm, workloads, write_profile

    profile = None if args.profile is None else Path(args.profile)
    # Refused now, not after minutes of compiling.
    if profile is not None and profile.is_dir():
        fail(f"--profile: {profile} is a directory; allowed: a file to write")
    if profile is not None and not profile.parent.is_dir():
        fail(f"--profile: no directory {profile.parent}; allowed: a file in an existing directory")
    # Two workers where two cores are usable: the density kernels compile beside the first run's
    # trunk, each density kind's step alone, then the rest at once (warm._stages). Measured on
    # 2 cores, empty caches: --jobs 2 39.7 s and 46.3 s (57–58 s of CPU, 1.6 s of it twice),
    # --jobs 1 62.4 s. (Before the stages, two workers compiled the trunk twice: 76 s against
    # 32 s.) More than two were not measured (this machine has two cores).
    jobs = min(2, default_jobs()) if args.jobs is None else args.jobs
    try:
        with _progress(args.quiet) as show:
            report = run_warm(jobs, show, workloads(bench=args.bench))
    except WarmFailed as exc:
        print(f"anchorcov: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    if profile is not None:
        write_profile(report, profile)
    if not args.quiet:
        print(report.summary())
    return 0


# The commands that simulate, here or in their workers, and so compile on a cold kernel cache;
# True where other output on stderr (a progress bar, bench's case lines) follows the first-use
# notice while compiling goes on, which then stays as a line above it rather than vanishing
# (animate's bar counts frames, drawn once the simulation, and so the compiling, is over).
_NOTICE_KEEPS = {
    "run": True,
    "animate": False,
    "sweep": True,
    "reproduce": True,
    "bench": True,
    "plot": False,  # frames and own-frame views re-simulate a task
    "report": False,
    "robotarium": True,
    "export": False,  # the cells' kernels
}


def _first_use(args: argparse.Namespace) -> contextlib.AbstractContextManager[object]:
    """The first-use notice (:func:`anchorcov._terminal.first_use_notice`) for this command:
    shown on a terminal, unless ``--quiet`` or ``--dask`` (the cluster compiles), when the kernel
    cache of this version of the sources is cold."""
    from ._jitcache import is_cold

    keep = _NOTICE_KEEPS.get(args.command)
    try:
        terminal = sys.stderr.isatty()
    except (AttributeError, ValueError):
        terminal = False
    show = (
        keep is not None
        and terminal
        and not getattr(args, "quiet", False)
        and getattr(args, "dask", None) is None
        and is_cold()
    )
    return first_use_notice(show, keep_on_stderr=bool(keep))


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``anchorcov`` console script: the command's exit status.

    User errors exit 2 with one line; SIGINT and SIGTERM end any command with one line and
    130 or 143 (:mod:`anchorcov._signals`); a closed output pipe (``anchorcov run … | head``)
    ends it quietly with 141, as the shell reports a process that SIGPIPE ended."""
    try:
        # Inside the try: a signal landing while the handlers are being replaced (the
        # entry's are in force until then) raises here, and is the same one-line ending.
        _signals.install(backstop=_BACKSTOP_S)
        return _dispatch(argv)
    except KeyboardInterrupt as exc:
        return _interrupted(exc)
    except BrokenPipeError:
        # Nothing more can reach the reader; flushing at exit would only fail again.
        with contextlib.suppress(OSError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except Exception as exc:
        # A signal caught while a compiled kernel's dispatcher was in C code, or lost in
        # numba's compiler, which then failed (see _signals): an interruption all the same.
        cause = _signals.interruption(exc)
        if cause is None:
            raise
        return _interrupted(cause)


# After a signal, the longest a command may take to end by itself (a pool's workers, a
# launcher's children) before the backstop ends it (see anchorcov._signals).
_BACKSTOP_S = 2.0


def _interrupted(exc: KeyboardInterrupt) -> int:
    status = _signals.exit_status(exc)
    word = "terminated" if status == _signals.EXIT_TERMINATED else "interrupted"
    _signals.say_interrupted(f"anchorcov: {word}")
    return status


# The commands whose own process talks Zenoh, a pyo3 extension (see _import_extensions); the
# launcher does not (its world and robots do).
_ZENOH_COMMANDS = frozenset({"robot", "world", "node", "sim-robot", "fleet"})


def _import_extensions(command: str) -> None:
    """Import, with the signals held, the pyo3 extension ``command`` will import later
    (:func:`anchorcov._signals.import_held`; pydantic-core is the config package's own)."""
    if command in _ZENOH_COMMANDS:
        _signals.import_held("zenoh")


def _dispatch(argv: Sequence[str] | None) -> int:
    args = _build_parser().parse_args(argv)
    _import_extensions(args.command)
    handlers = {
        "run": _cmd_run,
        "list": _cmd_list,
        "show": _cmd_show,
        "new": _cmd_new,
        "sweep": _cmd_sweep,
        "reproduce": _cmd_reproduce,
        "plot": _cmd_plot,
        "report": _cmd_report,
        "verify": _cmd_verify,
        "animate": _cmd_animate,
        "view": view_cli.view_command,
        "bench": _cmd_bench,
        "robot": runtime_cli.robot_command,
        "world": runtime_cli.world_command,
        "launch": runtime_cli.launch_command,
        "node": node_cli.node_command,
        "sim-robot": node_cli.sim_robot_command,
        "fleet": node_cli.fleet_command,
        "warm": _cmd_warm,
        "robotarium": _cmd_robotarium,
        "export": _cmd_export,
    }
    try:
        with _first_use(args):
            return handlers[args.command](args)
    except (ConfigError, SimulationError, ResultsError) as exc:
        # ResultsError: a damaged or foreign results directory (plot, report, verify).
        fail(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
    except BrokenPipeError:
        raise
    except OSError as exc:
        # Files the figures, report or animation could not read or write.
        where = f"{exc.filename}: " if exc.filename else ""
        fail(f"{where}{exc.strerror or str(exc).splitlines()[0]}")


def console_main() -> None:
    """The process entry point (console script and ``python -m anchorcov``): :func:`main`, then
    exit. After Ctrl-C or SIGTERM the exit skips the interpreter's exit handlers: the process
    pool's one joins its manager thread without a timeout, and with the workers ended midway
    through a task that thread can stay blocked forever (seen under load: the sweep printed its
    interrupted line, then never exited); Zenoh's callback threads can hold it the same way.
    Everything a command keeps is written and flushed by then; the pool's workers have been
    terminated, a launcher's children stopped."""
    code = main()
    if code in (EXIT_INTERRUPTED, EXIT_TERMINATED, EXIT_BROKEN_PIPE):
        with contextlib.suppress(OSError, ValueError):
            sys.stdout.flush()
        with contextlib.suppress(OSError, ValueError):
            sys.stderr.flush()
        os._exit(code)
    raise SystemExit(code)


if __name__ == "__main__":
    console_main()
