"""The batched team path (``anchorcov.sim.team``) equals the per-agent reference.

The per-agent path runs one ``CoverageAgent`` per robot with messages through the wire format;
the batched path computes the same step for the whole team as arrays. Both are run here on random
teams (sizes, frames, graphs with multi-hop gossip, densities, dynamics, methods) and must agree
to rounding, step by step; the batched path must also be the one taken where it applies.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anchorcov.agent.gossip import _used_ages, gossip_ages
from anchorcov.agent.law import agrees
from anchorcov.agent.team_consensus import _fsum
from anchorcov.experiments.config import load_scenario
from anchorcov.experiments.runner import simulate
from anchorcov.geometry import wrap_angle
from anchorcov.sim.engine import RunResult

MIXTURE = [
    "density.kind=gaussian_mixture",
    "density.means=[[0.3, -0.2], [-0.5, 0.4], [0.1, 0.6]]",
    "density.covs=[[[0.2, 0.05], [0.05, 0.1]], [[0.05, 0.0], [0.0, 0.3]],"
    " [[0.4, -0.1], [-0.1, 0.2]]]",
    "density.weights=[0.5, 0.3, 0.2]",
]


def _assert_same(a: RunResult, b: RunResult, scale: float) -> None:
    assert a.extra["team_path"] == "agents"
    assert b.extra["team_path"] == "batched"
    np.testing.assert_array_equal(a.rounds, b.rounds)
    assert a.converged_step == b.converged_step
    np.testing.assert_allclose(b.positions, a.positions, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(b.headings, a.headings, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.boundary, a.boundary, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(b.centres, a.centres, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(b.cost, a.cost, rtol=1e-9, atol=0)
    assert b.extra["messages_sent"] == a.extra["messages_sent"]


CASES = [
    ("small", []),
    ("small", ["network.graph=ring", "robots.count=7"]),
    ("small", ["network.graph=line", "robots.count=6", "network.max_age=3"]),
    ("large", ["robots.dynamics=unicycle"]),
    ("orientation", ["sensors.heading_sigma_deg=5"]),
    ("small", MIXTURE),
    ("small", [*MIXTURE, "network.graph=disk", "network.range=1.6", "robots.count=9"]),
    ("dynamic-anchor", ["plot.frames=[]"]),
]


@pytest.mark.parametrize(("name", "overrides"), CASES, ids=[f"{n}-{len(o)}" for n, o in CASES])
@pytest.mark.parametrize("method", ["cvt", "aoc", "aoc-nc"])
def test_batched_equals_per_agent(name: str, overrides: list[str], method: str) -> None:
    s = load_scenario(name, [*overrides, "steps=25"])
    scale = 2 * s.workspace.radius
    for seed in (0, 7):
        reference = simulate(s, method, seed, batched=False)
        batched = simulate(s, method, seed)
        _assert_same(reference, batched, scale)


# The anchor estimator on (docs/estimator.md): the filtered method, the mean for aoc and aoc-nc,
# a drifting frame, a moving anchor, a sparse graph with gossip.
ESTIMATOR_CASES = [
    ("small", "aoc-kf", ["sensors.anchor_sigma=0.3"]),
    ("small", "aoc", ["estimator.kind=mean", "sensors.anchor_sigma=[0.05, 0.4, 0.2, 0.1]"]),
    ("small", "aoc-nc", ["estimator.kind=kalman", "sensors.odometry_drift=0.05"]),
    ("small", "aoc-kf", ["network.graph=line", "robots.count=6", "network.max_age=3"]),
    ("large", "aoc-kf", ["robots.dynamics=unicycle", "sensors.odometry_drift=0.02"]),
    ("dynamic-anchor", "aoc-kf", ["plot.frames=[]", "sensors.anchor_sigma=0.2"]),
    # With the safety filter too: its rows and sides are in the frame the estimate sets.
    ("swap", "aoc-kf", ["safety.enabled=true", "sensors.anchor_sigma=0.2"]),
    (
        "swap",
        "aoc-kf",
        ["safety.enabled=true", "sensors.anchor_sigma=0.2", "robots.dynamics=unicycle"],
    ),
]


@pytest.mark.parametrize(
    ("name", "method", "overrides"),
    ESTIMATOR_CASES,
    ids=[f"{n}-{m}-{len(o)}" for n, m, o in ESTIMATOR_CASES],
)
def test_batched_equals_per_agent_with_the_estimator(
    name: str, method: str, overrides: list[str]
) -> None:
    s = load_scenario(name, [*overrides, "steps=25"])
    scale = 2 * s.workspace.radius
    for seed in (0, 7):
        _assert_same(simulate(s, method, seed, batched=False), simulate(s, method, seed), scale)


@settings(max_examples=12, deadline=None)
@given(
    count=st.integers(1, 10),
    graph=st.sampled_from(["complete", "ring", "line", "disk"]),
    heading=st.sampled_from(["compass", "initial"]),
    heading_sigma=st.sampled_from([0.0, 3.0]),
    anchor_sigma=st.sampled_from([0.0, 0.05, 0.3]),
    method=st.sampled_from(["cvt", "aoc", "aoc-nc", "aoc-kf"]),
    seed=st.integers(0, 2**20),
)
def test_random_teams_agree(
    count: int,
    graph: str,
    heading: str,
    heading_sigma: float,
    anchor_sigma: float,
    method: str,
    seed: int,
) -> None:
    overrides = [
        f"robots.count={count}",
        f"network.graph={graph}",
        f"sensors.heading_reference={heading}",
        f"sensors.heading_sigma_deg={heading_sigma}",
        f"sensors.anchor_sigma={anchor_sigma}",
        "steps=12",
    ]
    if graph == "disk":
        overrides.append("network.range=3.0")  # the 2 × 2 m square: always connected
    s = load_scenario("small", overrides)
    _assert_same(simulate(s, method, seed, batched=False), simulate(s, method, seed), 2.0)


def test_gossip_delays_far_robots_on_a_line() -> None:
    """On a line graph robot 0 hears robot k's position k − 1 steps late; the batched path must
    reproduce that staleness (not the current positions), or its cells would differ."""
    s = load_scenario("small", ["network.graph=line", "robots.count=6", "steps=8"])
    reference = simulate(s, "aoc", 1, batched=False)
    batched = simulate(s, "aoc", 1)
    _assert_same(reference, batched, 2.0)
    everyone = load_scenario("small", ["robots.count=6", "steps=8"])
    assert np.abs(simulate(everyone, "aoc", 1).positions - batched.positions).max() > 1e-6


def test_unsupported_set_ups_take_the_per_agent_path() -> None:
    lossy = load_scenario("small", ["network.drop=0.2", "steps=3"])
    assert simulate(lossy, "aoc", 0).extra["team_path"] == "agents"
    flooding = load_scenario("small", ["boundary.consensus=flooding", "steps=3"])
    assert simulate(flooding, "aoc", 0).extra["team_path"] == "agents"
    assert simulate(load_scenario("small", ["steps=3"]), "aoc", 0).extra["team_path"] == "batched"


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.floats(allow_nan=False, allow_infinity=False, min_value=-1e300, max_value=1e300),
        max_size=30,
    )
)
def test_fsum_is_math_fsum(values: list[float]) -> None:
    x = np.array(values, dtype=np.float64)
    assert _fsum(x, np.arange(x.shape[0])) == math.fsum(values)
    if values:
        assert _fsum(x, np.arange(1, x.shape[0], 2)) == math.fsum(values[1::2])


def test_fsum_half_even_correction() -> None:
    # 1 + 2⁻⁵³ + 2⁻¹⁰⁵: the naive sum rounds to 1, the exact sum rounds up.
    values = [1.0, 2.0**-53, 2.0**-105]
    x = np.array(values)
    assert _fsum(x, np.arange(3)) == math.fsum(values) != sum(values)


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-50.0, 50.0, allow_nan=False),
    st.floats(-50.0, 50.0, allow_nan=False),
)
def test_agrees_is_the_stopping_rule(a: float, b: float) -> None:
    """The stopping rule's test, compiled (the team) and as Python (the agent), against the
    rule written out: ``|r − r0| ≤ tol`` and ``|wrap(θ − θ0)| ≤ tol``."""
    for tol in (1e-6, 0.5, 3.0):
        expected = abs(float(wrap_angle(a - b))) <= tol
        assert agrees(1.0, a, 1.0, b, tol) == agrees.py_func(1.0, a, 1.0, b, tol) == expected
    assert not agrees(1.0, a, 1.0 + 1e-3, a, 1e-4)


def test_agrees_edges() -> None:
    for a, b in [(math.pi, -math.pi), (math.pi, 0.0), (-math.pi, 0.0), (3 * math.pi, 0.0)]:
        for tol in (1e-9, math.pi - 1e-9, math.pi):
            expected = abs(float(wrap_angle(a - b))) <= tol
            assert agrees(2.0, a, 2.0, b, tol) == agrees.py_func(2.0, a, 2.0, b, tol) == expected


@pytest.mark.parametrize("graph", ["complete", "line"])
def test_observers_see_the_same_own_views(graph: str) -> None:
    """Observers (figures, animations) read each robot's own view; on the batched path they
    get ``RobotView`` objects that must show what the agents show."""
    s = load_scenario("small", [f"network.graph={graph}", "robots.count=5", "steps=6"])
    seen: dict[bool, list[tuple]] = {True: [], False: []}

    def record(batched: bool):
        def observer(step, world, agents):
            for a in agents:
                points, own, ids = a.team_in_own_frame()
                seen[batched].append(
                    (points, own, ids, a.workspace().vertices, np.array(a.centroid), a.boundary)
                )

        return observer

    simulate(s, "aoc", 2, record(False), batched=False)
    simulate(s, "aoc", 2, record(True))
    assert len(seen[True]) == len(seen[False]) == 30
    for (p0, o0, i0, w0, c0, b0), (p1, o1, i1, w1, c1, b1) in zip(
        seen[False], seen[True], strict=True
    ):
        assert (o0, i0) == (o1, i1)
        np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-12)
        np.testing.assert_allclose(w1, w0, rtol=0, atol=1e-12)
        np.testing.assert_allclose(c1, c0, rtol=0, atol=1e-11)
        np.testing.assert_allclose(b1, b0, rtol=1e-12)


# One xdist worker runs these two: the gossip's threaded kernels are compiled once, not by
# each worker that got a case (a fresh clone's cache has only the serial ones).
@pytest.mark.xdist_group("gossip-threads")
@pytest.mark.parametrize(
    ("n", "cap", "span"), [(1, 3, 1), (70, 51, 51), (130, 52, 7), (90, 99, 80)]
)
def test_used_ages_is_the_set_of_held_ages(n: int, cap: int, span: int) -> None:
    """``_used_ages`` (bit masks up to 63 ages, a scatter beyond) marks exactly the (age, robot)
    pairs some row holds, ages from ``span`` on in the last row, serially and in threads."""
    age = np.random.default_rng(n).integers(0, cap + 1, (n, n)).astype(np.uint8)
    expected = np.zeros((span + 1, n), dtype=bool)
    for row in age:
        expected[np.minimum(row.astype(np.int64), span), np.arange(n)] = True
    for spans in (None, 16):  # serial, and blocks of columns in parallel threads
        np.testing.assert_array_equal(_used_ages(age, span, spans), expected)


@pytest.mark.xdist_group("gossip-threads")
@pytest.mark.parametrize("n", [1, 5, 300])
def test_gossip_ages_in_threads_are_the_serial_merge(n: int) -> None:
    """The merge in spans of rows on threads (large teams) gives the serial loop's ages, which
    are ``CoverageAgent.receive``'s rule: 0 for oneself and neighbours, else one step older
    than the freshest of one's own and the neighbours' previous entries, capped."""
    from anchorcov.sim.network import neighbours

    rng = np.random.default_rng(n)
    cap = 51
    age = rng.integers(0, cap + 1, (n, n)).astype(np.uint8)
    indptr, indices = neighbours("disk", rng.uniform(0.0, 10.0, (n, 2)), 2.0)
    expected = np.empty_like(age)
    for i in range(n):
        rows = [age[i]] + [age[j] for j in indices[indptr[i] : indptr[i + 1]]]
        expected[i] = np.minimum(np.min(rows, axis=0).astype(np.int64) + 1, cap)
        expected[i, indices[indptr[i] : indptr[i + 1]]] = 0
        expected[i, i] = 0
    for spans in (None, 16):
        out = np.empty_like(age)
        gossip_ages(age, indptr, indices, cap, out, spans)
        np.testing.assert_array_equal(out, expected)
