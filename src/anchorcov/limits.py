"""Size limits of a run, in one place: the scenario schema, the command line and the docs
(docs/scenarios.md, "Limits") state the same numbers.

A run's memory grows with steps × robots (every state is recorded) and the network's preflight
with robots²; past these limits a typo would hang or exhaust memory instead of running. A run
within them is still checked against the memory this machine has before anything is allocated
(:func:`anchorcov.experiments.runner.check_memory`).
"""

MAX_STEPS = 1_000_000
"""Control steps per trial (``steps``)."""
MAX_ROBOTS = 10_000
"""Team size (``robots.count``, ``launch --robots`` has its own, smaller limit)."""
MAX_TRIALS = 100_000
"""Seeds per scenario or sweep point (``trials``, ``--trials``)."""
MAX_RESTARTS = 10_000
"""Random restarts of global CVT for H* (``metrics.restarts``)."""
MAX_SWEEP_POINTS = 10_000
"""Points of a ``[sweep]`` grid (the product of its lists' lengths); each is validated on load
and becomes methods × trials tasks."""
MAX_SEED = 2**63 - 1 - MAX_TRIALS
"""Largest root seed: seeds ``seed … seed + trials − 1`` stay 64-bit integers."""
MAX_JOBS = 1024
"""Local worker processes of a sweep (``--jobs``)."""
