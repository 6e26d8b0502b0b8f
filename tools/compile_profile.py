"""Which compiled kernels an anchorcov command compiles, and for how long (issue 15's measure).

Runs the command in this process (``anchorcov.cli.main``) with a listener on numba's compile
events, then prints the wall time, the compile time, and the kernels that took longest, each
with its own (exclusive) seconds: a kernel's compile includes the callees it compiles first,
which are counted under their own names. Kernels loaded from the cache raise no compile event,
so point ``XDG_CACHE_HOME`` at a new folder to see what a fresh machine pays:

    XDG_CACHE_HOME=$(mktemp -d) .venv/bin/python tools/compile_profile.py \\
        run small --method aoc --trials 1 --set steps=20

``--top N`` sets how many kernels are listed (default 15); ``--json FILE`` writes every compile
event as ``{"kernel", "signature", "inclusive_s", "exclusive_s"}``. Commands that start worker
processes (a sweep with ``--jobs``, a first ``run``'s helper that compiles the team's steps
beside it) compile there, out of this listener's sight: ``ANCHORCOV_COMPILE_LOG=DIR`` has every
process log its own compiles to ``DIR/<pid>.jsonl``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from collections.abc import Callable

from anchorcov._compile_events import Compile, recording


def profile(run: Callable[[], int]) -> tuple[int, float, list[Compile]]:
    """Call ``run`` (it returns an exit status) and return ``(exit status, wall seconds,
    compiles)``: every compile numba ran meanwhile, each with its callees' time apart
    (:func:`anchorcov._compile_events.recording`)."""
    start = time.perf_counter()
    with recording() as compiles:
        try:
            status = run()
        except SystemExit as exc:
            status = int(exc.code or 0)
    return status, time.perf_counter() - start, compiles


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--top", type=int, default=15, help="kernels listed (default 15)")
    parser.add_argument("--json", metavar="FILE", help="write every compile event here")
    args, command = parser.parse_known_args()
    if not command:
        parser.error("give an anchorcov command, e.g. run small --method aoc")
    from anchorcov.cli import main as anchorcov_main

    status, wall, compiles = profile(lambda: anchorcov_main(command))
    seconds_of: dict[str, float] = defaultdict(float)
    signatures: dict[str, int] = defaultdict(int)
    for c in compiles:
        seconds_of[c.kernel] += c.exclusive
        signatures[c.kernel] += 1
    total = sum(c.exclusive for c in compiles)
    print(
        f"anchorcov {' '.join(command)}: exit {status}, {wall:.1f} s wall, "
        f"{total:.1f} s compiling {len(compiles)} signature(s) of {len(seconds_of)} kernel(s)",
        file=sys.stderr,
    )
    for name in sorted(seconds_of, key=lambda k: -seconds_of[k])[: args.top]:
        print(f"  {seconds_of[name]:7.2f} s  {signatures[name]:2d} sig  {name}", file=sys.stderr)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump([c.as_dict() for c in compiles], f, indent=1)
    return status


if __name__ == "__main__":
    sys.exit(main())
