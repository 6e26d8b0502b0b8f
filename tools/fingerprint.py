"""A fingerprint of what anchorcov computes, to show that a refactor changed no bit.

SHA-256 over the final true positions, the cost curve H(t) and H*(t) of every shipped scenario's
base configuration (methods cvt, aoc, aoc-nc; seeds 0-2), plus a lossy run and a
ratio-consensus run of ``small``, and with ``--launch`` the final positions of ``small`` run as
separate processes over Zenoh. Run it before a change and after it, on the same machine:

    .venv/bin/python tools/fingerprint.py [--launch] [--verbose]

The same config and seed give the same bits on the same machine (the project's determinism
rule), so equal digests mean the change is invisible in every result the report uses.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys

import numpy as np

from anchorcov.experiments import METHODS, load_scenario, simulate
from anchorcov.experiments.config import list_scenarios

SEEDS = (0, 1, 2)
EXTRA = {
    "small-lossy": ("small", ["network.drop=0.1"]),
    "small-ratio": ("small", ["boundary.consensus=ratio"]),
}


def _run_digest(name: str, overrides: list[str], method: str, seed: int) -> str:
    result = simulate(load_scenario(name, overrides), method, seed)
    h = hashlib.sha256()
    for array in (result.positions[-1], result.cost, result.optimal):
        h.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
    return h.hexdigest()


def _launch_digest() -> str:
    done = subprocess.run(
        [sys.executable, "-m", "anchorcov", "launch", "small", "--json", "--timeout", "300"],
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    positions = np.asarray(summary["final_positions"], dtype=np.float64)
    return hashlib.sha256(positions.tobytes()).hexdigest()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--launch", action="store_true", help="also the Zenoh launch path")
    parser.add_argument("--verbose", action="store_true", help="print every run's digest")
    args = parser.parse_args()
    runs = {name: (name, []) for name in list_scenarios()}
    runs.update(EXTRA)
    total = hashlib.sha256()
    for label, (name, overrides) in runs.items():
        for method in METHODS:
            for seed in SEEDS:
                digest = _run_digest(name, overrides, method, seed)
                total.update(f"{label}/{method}/{seed}:{digest}\n".encode())
                if args.verbose:
                    print(f"{label}/{method}/s{seed} {digest[:16]}")
    if args.launch:
        digest = _launch_digest()
        total.update(f"launch/small/aoc:{digest}\n".encode())
        if args.verbose:
            print(f"launch/small/aoc {digest[:16]}")
    print(total.hexdigest())


if __name__ == "__main__":
    main()
