"""Safety metrics from truth (issue 17): the smallest pairwise distance and the contact episodes
(:mod:`anchorcov.sim.metrics`), checked against all-pairs numpy and analytic motions; the shipped
``swap`` scenario collides without a filter; the run's summary, ``run --json`` and the parquet
carry the new fields."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from anchorcov.cli import main
from anchorcov.experiments.config import load_scenario
from anchorcov.experiments.config.schema import Safety
from anchorcov.experiments.results import (
    SCALAR_COLUMNS,
    parquet_bytes,
    step_columns,
    steps_table,
)
from anchorcov.experiments.runner import prepare, robot_radius, simulate
from anchorcov.sim.engine import run
from anchorcov.sim.metrics import ROBOT_RADIUS, ContactLog, separation

# --- an independent reference: every pair, numpy only --------------------------------------------


def _all_pairs(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distances of every pair ``i < j`` and the pairs, by broadcasting (O(N²))."""
    i, j = np.triu_indices(p.shape[0], k=1)
    d = np.hypot(p[i, 0] - p[j, 0], p[i, 1] - p[j, 1])
    return d, np.column_stack([i, j])


def _brute(p: np.ndarray, radius: float) -> tuple[float, set[tuple[int, int]]]:
    d, pairs = _all_pairs(p)
    touching = {(int(a), int(b)) for a, b in pairs[d < 2 * radius]}
    return (float(d.min()) if d.size else math.inf), touching


def _brute_episodes(states: np.ndarray, radius: float) -> int:
    """Contact episodes: for each pair, the states where it is in contact and was not before."""
    d = np.array([_all_pairs(p)[0] for p in states])  # (T+1, pairs)
    touching = d < 2 * radius
    before = np.vstack([np.zeros((1, touching.shape[1]), dtype=bool), touching[:-1]])
    return int((touching & ~before).sum())


@pytest.mark.parametrize("n", [2, 3, 7, 40, 300])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_separation_matches_all_pairs_on_random_teams(n: int, seed: int):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-1.0, 1.0, (n, 2))
    # A radius that puts some pairs, not all, in contact: about the median nearest spacing.
    radius = 0.5 / math.sqrt(n)
    closest, pairs = separation(p, radius)
    want_min, want_pairs = _brute(p, radius)
    assert closest == pytest.approx(want_min, rel=1e-12, abs=0.0)
    assert {tuple(map(int, ij)) for ij in pairs} == want_pairs
    assert pairs.dtype == np.int64 and pairs.shape == (len(want_pairs), 2)
    # (i, j) with i < j, sorted: one row a pair, in a fixed order.
    assert np.all(pairs[:, 0] < pairs[:, 1])
    assert [tuple(r) for r in pairs] == sorted(want_pairs)
    # Contact exactly when the smallest distance is below 2ρ.
    assert (pairs.shape[0] > 0) == (closest < 2 * radius)


def test_separation_of_a_thousand_robots_matches_all_pairs():
    rng = np.random.default_rng(7)
    p = rng.uniform(-5.0, 5.0, (1000, 2))
    closest, pairs = separation(p, 0.05)
    want_min, want_pairs = _brute(p, 0.05)
    assert closest == pytest.approx(want_min, rel=1e-12, abs=0.0)
    assert {tuple(map(int, ij)) for ij in pairs} == want_pairs and want_pairs


def test_separation_edge_cases():
    # One robot: no pair, the minimum over no pair is +inf.
    closest, pairs = separation(np.array([[0.3, 0.4]]), 0.05)
    assert closest == math.inf and pairs.shape == (0, 2)
    # Two robots on one spot: distance 0, in contact.
    closest, pairs = separation(np.array([[1.0, 1.0], [1.0, 1.0], [3.0, 0.0]]), 0.05)
    assert closest == 0.0 and pairs.tolist() == [[0, 1]]
    # 3-4-5: distance exactly 5; touching at exactly 2ρ is no contact, a hair closer is.
    p = np.array([[0.0, 0.0], [3.0, 4.0]])
    closest, pairs = separation(p, 2.5)
    assert closest == 5.0 and pairs.shape == (0, 2)
    assert separation(p, 2.5 + 1e-12)[1].tolist() == [[0, 1]]


# --- contact episodes: analytic motions ------------------------------------------------------


def _log(states: np.ndarray, radius: float) -> ContactLog:
    log = ContactLog(radius)
    for p in states:
        log.record(p)
    return log


def test_two_robots_passing_through_each_other_is_one_collision():
    # Robots at x = ∓1 moving toward each other at 0.1 m per state along y = 0 and through
    # each other: the gap is |2 − 0.2 t| (0 at t = 10), in contact (< 0.1 m) for t = 10 only.
    t = np.arange(21, dtype=np.float64)
    states = np.zeros((21, 2, 2))
    states[:, 0, 0] = -1.0 + 0.1 * t
    states[:, 1, 0] = 1.0 - 0.1 * t
    log = _log(states, 0.05)
    assert log.collisions == 1
    assert log.min_distance == pytest.approx(np.abs(2.0 - 0.2 * t), abs=1e-12)
    assert min(log.min_distance) == pytest.approx(0.0, abs=1e-12)
    assert log.contacts == [1 if k == 10 else 0 for k in range(21)]


def test_a_slow_pass_with_an_offset_is_one_episode_at_the_analytic_closest_approach():
    # The same, but the lines are 0.06 m apart and the step is 0.01 m: the gap is
    # sqrt((2 − 0.02 t)² + 0.06²), closest (0.06 m) at t = 100, in contact (< 0.1 m) for
    # |2 − 0.02 t| < 0.08, i.e. t = 97 … 103: seven states, one episode.
    t = np.arange(201, dtype=np.float64)
    states = np.zeros((201, 2, 2))
    states[:, 0, 0], states[:, 1, 0] = -1.0 + 0.01 * t, 1.0 - 0.01 * t
    states[:, 1, 1] = 0.06
    log = _log(states, 0.05)
    assert log.collisions == 1
    assert min(log.min_distance) == pytest.approx(0.06, abs=1e-12)
    assert sum(log.contacts) == 7 and log.contacts[97:104] == [1] * 7


def test_touching_twice_is_two_episodes_and_a_start_in_contact_counts_once():
    near, far = np.array([[0.0, 0.0], [0.05, 0.0]]), np.array([[0.0, 0.0], [1.0, 0.0]])
    assert _log(np.array([near, near, near]), 0.05).collisions == 1  # from t = 0, lasting
    assert _log(np.array([far, near, near, far, near, far]), 0.05).collisions == 2
    assert _log(np.array([far, far]), 0.05).collisions == 0


def test_episodes_of_a_random_walk_match_all_pairs():
    rng = np.random.default_rng(3)
    states = np.cumsum(rng.normal(0.0, 0.02, (60, 12, 2)), axis=0) + rng.uniform(-0.3, 0.3, (12, 2))
    log = _log(states, 0.05)
    want = _brute_episodes(states, 0.05)
    assert want > 3  # the walk does meet
    assert log.collisions == want
    assert log.contacts == [len(_brute(p, 0.05)[1]) for p in states]


# --- the radius from the scenario ------------------------------------------------------------


def test_the_body_radius_is_the_safety_tables():
    # One default: the simulator's (sim cannot import the schema) is the schema's.
    assert ROBOT_RADIUS == Safety().radius == 0.05
    assert robot_radius(load_scenario("small")) == ROBOT_RADIUS  # no [safety] table
    s = load_scenario("small", ["steps=1", "safety.radius=0.03"])
    assert robot_radius(s) == 0.03 and prepare(s, "cvt").spec.collision_radius == 0.03


# --- the shipped swap scenario -----------------------------------------------------------------


@pytest.fixture(scope="module")
def swap_cvt():
    return simulate(load_scenario("swap", ["steps=50", "metrics.restarts=0"]), "cvt", 0)


def test_swap_collides_without_a_filter(swap_cvt):
    r = swap_cvt
    radius = r.collision_radius
    assert radius == ROBOT_RADIUS
    # No two robots touch at the start (0.61 m apart on the circle); on the narrow Gaussian
    # the team packs closer than two body radii.
    # (The file gives the circle's points to 4 decimals.)
    chord = 2 * 0.8 * math.sin(math.pi / 8)
    assert r.contacts[0] == 0 and r.min_distance[0] == pytest.approx(chord, abs=1e-4)
    assert r.collisions > 0
    assert r.min_distance.min() < 2 * radius
    # The recorded truth is the truth: every state against all pairs of its true positions.
    for k in (0, 25, 50):
        want_min, want_pairs = _brute(r.positions[k], radius)
        assert r.min_distance[k] == pytest.approx(want_min, rel=1e-12)
        assert r.contacts[k] == len(want_pairs)
    assert r.collisions == _brute_episodes(r.positions, radius)


@pytest.mark.parametrize("method", ["aoc", "aoc-nc"])
def test_swap_collides_for_the_anchor_oriented_methods_too(method: str):
    r = simulate(load_scenario("swap", ["steps=50", "metrics.restarts=0"]), method, 1)
    assert r.collisions > 0 and r.min_distance.min() < 2 * r.collision_radius


def test_the_count_follows_the_radius():
    t = prepare(load_scenario("swap", ["steps=50", "metrics.restarts=0"]), "cvt", 0)
    spec = dataclasses.replace(t.spec, collision_radius=0.001)
    r = run(
        t.world, t.agents, spec, t.rngs, method="cvt", seed=0, proposals=t.start.proposals,
        target=t.target,
    )  # fmt: skip
    assert r.collision_radius == 0.001 and r.collisions == 0 and not r.contacts.any()
    assert r.min_distance.min() > 0.002


def test_swap_with_the_filter_keeps_every_pair_apart():
    # CVT's robots know their true positions: the barrier certificate keeps centres D = 0.14 m
    # apart (to rounding), so truth counts no contact at 2ρ = 0.1 m.
    s = load_scenario("swap", ["steps=50", "metrics.restarts=0", "safety.enabled=true"])
    r = simulate(s, "cvt", 0)
    assert r.collisions == 0 and not r.contacts.any()
    # The density packs them against D, and no closer.
    assert s.safety.distance - 1e-9 <= r.min_distance.min() < s.safety.distance + 1e-3


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_swap_with_the_filter_keeps_the_aoc_bodies_apart_under_anchor_noise(seed: int):
    """The AOC robots filter against positions estimated through their own noisy anchor
    observations (σ_AP = 1 cm): their true centres may come closer than D, but the 4 cm the
    shipped D leaves beyond two body radii absorbs it (a measured finding, docs/safety.md: with
    D = 0.12 m, 2 of these 3 seeds touched)."""
    s = load_scenario("swap", ["steps=100", "metrics.restarts=0", "safety.enabled=true"])
    r = simulate(s, "aoc", seed)
    assert r.collisions == 0 and r.min_distance.min() > 2 * s.safety.radius
    assert r.min_distance.min() > s.safety.distance - 0.03


# --- where the fields go -----------------------------------------------------------------------


def test_summary_parquet_and_repr_carry_the_safety_fields(swap_cvt):
    r = swap_cvt
    summary = r.summary()
    assert summary["min_distance"] == float(r.min_distance.min())
    assert summary["collisions"] == r.collisions and isinstance(summary["collisions"], int)
    assert summary["collision_radius"] == 0.05
    json.dumps(summary, allow_nan=False)  # plain JSON
    assert f"collisions={r.collisions}" in repr(r)
    # Appended after the columns older files have, before the workspace centres' (added later).
    assert SCALAR_COLUMNS[-4:] == ("min_distance", "contacts", "centre_error", "max_centre_error")
    table = steps_table(step_columns(r))
    assert str(table.schema.field("min_distance").type) == "double"
    assert str(table.schema.field("contacts").type) == "int64"
    assert table.column("min_distance").to_pylist() == r.min_distance.tolist()
    assert table.column("contacts").to_pylist() == r.contacts.tolist()
    assert parquet_bytes(table) == parquet_bytes(steps_table(step_columns(r)))


def test_a_team_of_one_reports_no_distance_as_null():
    r = simulate(load_scenario("small", ["steps=2", "robots.count=1", "metrics.restarts=0"]), "cvt")
    assert np.all(np.isinf(r.min_distance)) and r.collisions == 0
    summary = r.summary()
    assert summary["min_distance"] is None
    json.dumps(summary, allow_nan=False)


def test_run_json_carries_min_distance_and_collisions(capsys):
    code = main(["run", "swap", "--json", "--method", "cvt", "--seed", "0",
                 "--set", "steps=50", "--set", "metrics.restarts=0"])  # fmt: skip
    assert code == 0
    (line,) = [x for x in capsys.readouterr().out.splitlines() if x.startswith("{")]
    data = json.loads(line)
    assert data["collisions"] > 0 and data["min_distance"] < 0.1
    assert data["collision_radius"] == 0.05
