"""The engine's one-call step (``anchorcov.sim.fused``) is the separate calls, bit for bit.

``FusedStep.step`` runs the world's sensing, the batched team's observe/exchange/act and the
world's integration in one compiled call. Here the same trial is stepped both ways, side by side,
and every piece of state must be identical after every step: true poses, time, consensus state,
rounds, centroids, convergence flags and every robot's cell. The engine takes the one-call step
unless an observer must see the robots' views before the world moves; an observer that does
nothing therefore forces the separate calls, and the two runs must record the same bits.
"""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from anchorcov.agent.team import BatchedTeam
from anchorcov.experiments.config import load_scenario
from anchorcov.experiments.runner import prepare, simulate
from anchorcov.sim.fused import FusedStep, fused_problem, pack
from anchorcov.sim.network import neighbours

# The batched-team tests' mixture (pytest puts tests/ on the path).
from test_team import MIXTURE

CASES = [
    ("small", "aoc", []),
    ("small", "aoc", MIXTURE),
    ("small", "cvt", MIXTURE),  # exact global observations (the GPS baseline)
    ("small", "aoc-nc", ["network.graph=ring", "robots.count=7"]),
    ("small", "aoc", [*MIXTURE, "network.graph=disk", "network.range=1.6", "robots.count=9"]),
    ("small", "aoc", ["network.graph=line", "robots.count=6", "network.max_age=3"]),
    ("large", "aoc", ["robots.dynamics=unicycle"]),
    ("orientation", "aoc", ["sensors.heading_sigma_deg=5"]),
    ("small", "aoc", ["sensors.heading_reference=initial", "sensors.heading_sigma_deg=3"]),
    ("small", "aoc", ["sensors.odometry_drift=0.05"]),
    ("dynamic-anchor", "aoc", ["plot.frames=[]"]),
    # The anchor estimator on (docs/estimator.md).
    ("dynamic-anchor", "aoc-kf", ["plot.frames=[]"]),
    ("small", "aoc-kf", [*MIXTURE, "sensors.odometry_drift=0.05"]),
    ("small", "aoc-nc", ["estimator.kind=mean", "network.graph=ring", "robots.count=7"]),
]


def _pair(name: str, method: str, overrides: list[str], seed: int):  # type: ignore[no-untyped-def]
    s = load_scenario(name, [*overrides, "steps=30"])
    out = []
    for _ in range(2):
        trial = prepare(s, method, seed)
        spec = trial.spec
        team = BatchedTeam(
            [a.config for a in trial.agents], complete_graph=spec.graph == "complete"
        )
        out.append((trial, team))
    return out


def _assert_same_state(a, b) -> None:  # type: ignore[no-untyped-def]
    (ta, team_a), (tb, team_b) = a, b
    wa, wb = ta.world, tb.world
    assert wa.step_index == wb.step_index
    assert wa.time == wb.time
    np.testing.assert_array_equal(wa.poses, wb.poses)
    np.testing.assert_array_equal(wa.sensing.drift, wb.sensing.drift)
    np.testing.assert_array_equal(team_a.arrays.state, team_b.arrays.state)
    np.testing.assert_array_equal(team_a.arrays.estimator_state, team_b.arrays.estimator_state)
    np.testing.assert_array_equal(team_a.arrays.anchor_estimate, team_b.arrays.anchor_estimate)
    np.testing.assert_array_equal(team_a.arrays.weight, team_b.arrays.weight)
    np.testing.assert_array_equal(team_a.boundary, team_b.boundary)
    np.testing.assert_array_equal(team_a.rounds, team_b.rounds)
    np.testing.assert_array_equal(team_a.centroid, team_b.centroid)
    np.testing.assert_array_equal(team_a.converged, team_b.converged)
    if team_a.gossip is not None:
        np.testing.assert_array_equal(team_a.gossip.ages, team_b.gossip.ages)
    for ca, cb in zip(team_a.cells_in_own_frames(), team_b.cells_in_own_frames(), strict=True):
        np.testing.assert_array_equal(ca, cb)
    for va, vb in zip(team_a.views(), team_b.views(), strict=True):
        pa, ids_a, _ = va.team_in_own_frame()
        pb, ids_b, _ = vb.team_in_own_frame()
        assert ids_a == ids_b
        np.testing.assert_array_equal(pa, pb)


# One xdist worker runs both tests of the engine on its cases: they share step signatures
# (a disk graph, a mixture) that a fresh clone's cache lacks, and two workers compiled them
# at once (about 6 s of CPU each).
@pytest.mark.xdist_group("fused-engine")
@pytest.mark.parametrize(
    ("name", "method", "overrides"), CASES, ids=[f"{n}-{m}-{len(o)}" for n, m, o in CASES]
)
def test_fused_step_is_the_separate_calls(name: str, method: str, overrides: list[str]) -> None:
    a, b = _pair(name, method, overrides, seed=3)
    (ta, team_a), (tb, team_b) = a, b
    spec = ta.spec
    fused = FusedStep(tb.world, team_b, spec.dt, spec.exact_global)
    for _ in range(spec.steps):
        graph = neighbours(spec.graph, ta.world.positions, spec.comm_range)
        team_a.observe(ta.world.observe_team(exact_global=spec.exact_global))
        used_a = team_a.exchange(graph, spec.max_rounds)
        ta.world.advance(team_a.act(), spec.dt)
        used_b = fused.step(
            neighbours(spec.graph, tb.world.positions, spec.comm_range), spec.max_rounds
        )
        assert used_a == used_b
        _assert_same_state(a, b)


def test_cells_that_overflow_the_buffer_are_recomputed() -> None:
    a, b = _pair("small", "aoc", [*MIXTURE, "robots.count=7"], seed=1)
    (ta, team_a), (tb, team_b) = a, b
    spec = ta.spec
    fused = FusedStep(tb.world, team_b, spec.dt, spec.exact_global)
    graph = neighbours(spec.graph, ta.world.positions, spec.comm_range)
    for k in range(4):
        if k % 2 == 0:
            # Room for a single vertex: the step cannot copy its cells and must recompute them.
            fused._flat = np.empty((1, 2))
            fused._fixed = fused._pack()
        team_a.observe(ta.world.observe_team(exact_global=spec.exact_global))
        team_a.exchange(graph, spec.max_rounds)
        ta.world.advance(team_a.act(), spec.dt)
        fused.step(graph, spec.max_rounds)
        _assert_same_state(a, b)
    assert fused._flat.shape[0] > 1  # and the room grew


@pytest.mark.xdist_group("fused-engine")
@pytest.mark.parametrize(
    ("name", "method", "overrides"),
    [
        ("small", "aoc", MIXTURE),
        ("small", "cvt", []),
        ("small", "aoc", [*MIXTURE, "network.graph=disk", "network.range=1.6", "robots.count=9"]),
        ("dynamic-anchor", "aoc-kf", ["plot.frames=[]"]),
    ],
)
def test_engine_records_the_same_bits_either_way(
    name: str, method: str, overrides: list[str]
) -> None:
    s = load_scenario(name, [*overrides, "steps=40"])
    fused = simulate(s, method, 5)
    separate = simulate(s, method, 5, observer=lambda *_: None)
    fields = ("positions", "headings", "cost", "boundary", "centres", "rounds", "centroid_distance")
    for field in fields:
        np.testing.assert_array_equal(
            getattr(fused, field), getattr(separate, field), err_msg=field
        )
    assert fused.converged_step == separate.converged_step
    assert fused.extra == separate.extra


def test_a_moving_density_takes_the_separate_calls() -> None:
    s = load_scenario("dynamic-density", ["steps=3", "plot.frames=[]"])
    trial = prepare(s, "aoc", 0)
    team = BatchedTeam([a.config for a in trial.agents])
    assert fused_problem(trial.world, team) == "the density moves"
    with pytest.raises(ValueError, match="FusedStep: the density moves"):
        FusedStep(trial.world, team, trial.spec.dt, False)
    # The engine still runs it (through the separate calls), with the same results.
    np.testing.assert_array_equal(
        simulate(s, "aoc", 0).positions, simulate(s, "aoc", 0, observer=lambda *_: None).positions
    )


@njit
def _read(bundle):  # type: ignore[no-untyped-def]
    bundle.values[0] = bundle.scale * bundle.count
    return bundle.flag, bundle.values.sum()


def test_a_bundle_holds_each_value_under_its_name() -> None:
    """``pack`` fills a compiled struct by field order: every name must read back its own value
    (a wrong order would mix them up), arrays by reference (written in place)."""
    values = np.ones(3)
    bundle = pack([("count", 4), ("values", values), ("flag", True), ("scale", 0.5)])
    assert _read(bundle) == (True, 4.0)
    assert values[0] == 2.0


def test_a_bundle_refuses_a_name_given_twice() -> None:
    with pytest.raises(ValueError, match="pack: names given twice: delta"):
        pack([("delta", 1.0), ("offset", 2.0), ("delta", 3.0)])
