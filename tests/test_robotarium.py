"""The team inside the Robotarium's own simulator (:mod:`anchorcov.robotarium`), headless.

Needs the ``robotarium`` extra (in the ``test`` extra): the Robotarium's ``rps`` package.
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np
import pytest

from anchorcov.cli import main
from anchorcov.experiments import load_scenario, simulate
from anchorcov.robotarium import arena_map, robotarium_scenario, run_robotarium
from anchorcov.robotarium.arena import MARGIN, SAFETY_RADIUS, agreed_workspace
from anchorcov.robotarium.compat import error_counts, load, make_robotarium, wheel_limited

# Exact sensors and proposals at r*: AOC is CVT seen through rigid transforms (Theorem 1), so
# the team's end state is a CVT of the nominal 2 × 2 m square, H* = 1/3 for 4 robots.
EXACT = ["sensors.anchor_sigma=0", "boundary.radius_sigma=0"]
# A narrow density peak at the anchor: its CVT packs the four robots within ~6 cm of each
# other in the arena, closer than the Robotarium's robots (0.11 m across) can stand.
PEAK = [
    *EXACT,
    'density.kind="gaussian_mixture"',
    "density.means=[[0.0, 0.0]]",
    "density.covs=[[[0.003, 0.0], [0.0, 0.003]]]",
    "density.weights=[1.0]",
]


def _pairwise_min(positions: np.ndarray) -> np.ndarray:
    """(T+1,) the smallest pairwise distance at each state of ``positions`` (T+1, N, 2)."""
    i, j = np.triu_indices(positions.shape[1], 1)
    return np.hypot(*(positions[:, i] - positions[:, j]).transpose(2, 0, 1)).min(axis=1)


def test_final_cost_matches_anchorcov_run_on_the_same_dynamics(capsys):
    """``anchorcov robotarium small`` against the same team on anchorcov's own unicycle
    (``robotarium_scenario``: the same start, dt = 0.033 s, 300 steps, speed and turn limits).

    The two differ only in what the Robotarium adds: its Euler step against anchorcov's exact
    arc (a position error of order v·ω·dt²/2 ≈ 3e-4 m per turning step), the wheel-speed limit
    that slows a robot while it turns, the certificate's |(v, 0.05 ω)| ≤ 0.2 m/s and its
    barrier, which acts softly at any separation (robots here stay ≥ 0.25 m apart). Measured
    over seeds 0–3 with and without noise the final H agreed to 0.01–0.8 % and the final
    positions to ≤ 1.5 cm; 2 % of H (about 0.0067 here, a sixth of the 0.04 that separates
    this H from the start's) and 3 cm bound that with room, while a run that missed the CVT
    (H − H* of 0.1 or more) or a map that scaled a speed wrongly fails both.

    ``anchorcov run`` steps the team as arrays; the per-agent path compared here gives its
    results to rounding (docs/design.md) without compiling the batched unicycle kernels.
    """
    argv = ["robotarium", "small", "--seed", "0", "--steps", "300", "--json", "--quiet"]
    for item in EXACT:
        argv += ["--set", item]
    assert main(argv) == 0
    robo = json.loads(capsys.readouterr().out)
    s = load_scenario("small", EXACT)
    sim = load()
    same = robotarium_scenario(s, 300, arena_map(s, sim, 0), sim)
    assert (same.robots.dynamics, same.dt, same.steps) == ("unicycle", 0.033, 300)
    ours = simulate(same, "aoc", 0, batched=False).summary()
    # run --json's keys all there, and the Robotarium's own.
    assert set(ours) - {"team_path"} <= set(robo)
    assert robo["team_path"] == "robotarium" and robo["steps"] == 300
    assert robo["final_cost"] == pytest.approx(ours["final_cost"], rel=0.02)
    assert np.abs(np.subtract(robo["final_positions"], ours["final_positions"])).max() < 0.03
    # Both reach the CVT: regret a few thousandths of H* = 1/3.
    assert robo["optimal_cost"] == pytest.approx(1 / 3, rel=1e-6)
    assert 0 <= robo["final_regret"] < 0.01
    assert robo["robotarium_collision_steps"] == robo["robotarium_boundary_steps"] == 0
    assert robo["robotarium_actuator_steps"] == 0 and robo["barrier_failures"] == 0


def test_the_barrier_certificate_keeps_robots_apart_where_the_law_alone_would_not():
    """Under the narrow peak the free team (anchorcov's own unicycles) packs its robots closer
    than a robot's diameter; in the Robotarium the certificate holds every pair of centres at
    least its safety radius (0.12 m) apart, less 5 mm for the 0.033 s step it acts over."""
    s = load_scenario("small", PEAK)
    sim = load()
    arena = arena_map(s, sim, 0)
    robo = run_robotarium(s, "aoc", 0, 250)
    free = simulate(robotarium_scenario(s, 250, arena, sim), "aoc", 0, batched=False)
    # The start is spaced (seed 0), so every close approach is the law's doing.
    assert _pairwise_min(free.positions[:1])[0] * arena.scale > 0.2
    assert _pairwise_min(free.positions).min() * arena.scale < sim.robot_diameter
    seen = _pairwise_min(robo.positions) * arena.scale
    assert seen.min() >= SAFETY_RADIUS - 0.005
    assert robo.extra["min_separation_m"] == pytest.approx(seen.min(), rel=1e-9)
    assert robo.extra["robotarium_collision_steps"] == 0
    # The truth metrics count contacts of the Robotarium's own bodies (its diameter, in world
    # units), so they agree with its collision check: none here, and several in the free run.
    assert robo.collision_radius == pytest.approx(0.5 * sim.robot_diameter / arena.scale)
    assert robo.collisions == 0 and free.collisions > 0
    # Held apart, the robots still gather on the peak: the cost falls by more than half.
    assert robo.cost[-1] < 0.5 * robo.cost[0]


def test_the_scenario_fits_the_arena_and_maps_back_exactly():
    s = load_scenario("small")  # proposals spread σ_r = 1 m: the agreed square is the larger
    sim = load()
    arena = arena_map(s, sim, 0)
    x0, y0, width, height = sim.boundaries
    r_agreed, _ = agreed_workspace(s, 0)
    assert r_agreed > s.workspace.radius
    # The agreed 2 r × 2 r square, scaled, fills the arena's height less the margins.
    assert 2 * r_agreed * arena.scale == pytest.approx(height - 2 * MARGIN)
    corners = np.array([[x, y, 0.0] for x in (-r_agreed, r_agreed) for y in (-r_agreed, r_agreed)])
    a = arena.to_arena(corners)
    assert (a[0] >= x0 + MARGIN - 1e-12).all() and (a[0] <= x0 + width - MARGIN + 1e-12).all()
    assert (a[1] >= y0 + MARGIN - 1e-12).all() and (a[1] <= y0 + height - MARGIN + 1e-12).all()
    poses = np.random.default_rng(1).uniform(-1, 1, (5, 3))
    np.testing.assert_allclose(arena.from_arena(arena.to_arena(poses)), poses, atol=1e-15)


def test_wheel_limits_keep_the_curvature():
    sim = load()
    dxu = np.array([[0.2, -0.15, 0.01, 0.0], [3.0, 1.0, 0.1, -3.5]])
    out = wheel_limited(sim, dxu.copy())
    r, base = sim.wheel_radius, sim.base_length
    left, right = (2 * out[0] - base * out[1]) / (2 * r), (2 * out[0] + base * out[1]) / (2 * r)
    wheels = np.vstack([left, right])
    assert (np.abs(wheels) <= sim.max_wheel_velocity).all()
    np.testing.assert_allclose(out[:, 2], dxu[:, 2])  # within the limits: untouched
    nonzero = dxu[0] != 0
    np.testing.assert_allclose(out[1, nonzero] / out[0, nonzero], dxu[1, nonzero] / dxu[0, nonzero])


def test_each_robotarium_counts_its_own_errors():
    """The simulator's error dict was a mutable default shared by every instance (compat fix
    1): a collision-free run must report no collisions after a colliding one."""
    sim = load()
    runs = {}
    for name, gap in (("touching", 0.05), ("apart", 1.0)):
        r = make_robotarium(sim, np.array([[0.0, gap], [0.0, 0.0], [0.0, 0.0]]))
        for _ in range(3):
            r.get_poses()
            r.set_velocities(np.arange(2), np.zeros((2, 2)))
            r.step()
        runs[name] = error_counts(r)["collision"]
    assert runs == {"touching": 3, "apart": 0}


def test_missing_extra_is_one_line_exit_2(monkeypatch, capsys):
    # None in sys.modules makes `import rps…` raise ImportError, as if it were not installed.
    for name in ("rps", "rps.robotarium", "rps.robotarium_abc", "rps.utilities",
                 "rps.utilities.barrier_certificates"):  # fmt: skip
        monkeypatch.setitem(sys.modules, name, None)
    load.cache_clear()
    try:
        with pytest.raises(SystemExit) as exc:
            main(["robotarium", "small", "--steps", "5", "--quiet"])
    finally:
        load.cache_clear()
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "install anchorcov[robotarium]" in err


@pytest.mark.parametrize(
    ("overrides", "words"),
    [
        (["robots.count=51"], "at most 50 (the simulator's own limit)"),
        # A 40 m anchor path: the 2 m square shrinks to 0.14 m, room for no robot at all.
        (["anchor.waypoints=[[40.0, 0.0]]", "anchor.speed=0.5"], "at most 0 (robots 0.17 m"),
    ],
)
def test_a_team_the_arena_cannot_hold_is_one_line_exit_2(overrides, words, capsys):
    argv = ["robotarium", "small", "--quiet"]
    for item in overrides:
        argv += ["--set", item]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "robots.count" in err and words in err, err


def test_the_time_step_and_arena_are_the_robotarium_s():
    sim = load()
    assert sim.time_step == 0.033
    assert sim.boundaries == (-1.6, -1.0, 3.2, 2.0)
    assert math.isclose(sim.max_linear_velocity, 0.2)


def test_explicit_start_positions_are_fitted_into_the_arena():
    """``robots.positions`` outside both workspaces (here 4 m out, the squares reach 1.4 m):
    the map's box holds them too, so every robot starts inside the arena less its margin."""
    at = "robots.positions=[[4.0, 0.5], [-0.5, 0.5], [0.5, -0.5], [0.0, -3.0]]"
    s = load_scenario("small", [*EXACT, "robots.count=4", at])
    sim = load()
    x0, y0, width, height = sim.boundaries
    a = arena_map(s, sim, 0).to_arena(np.column_stack([s.robots.initial_positions, np.zeros(4)]))
    assert (a[0] >= x0 + MARGIN - 1e-12).all() and (a[0] <= x0 + width - MARGIN + 1e-12).all()
    assert (a[1] >= y0 + MARGIN - 1e-12).all() and (a[1] <= y0 + height - MARGIN + 1e-12).all()
    # The start 3 m below fixes the scale here (the box is 4.4 m tall): it sits on the margin.
    assert a[1].min() == pytest.approx(y0 + MARGIN)


def test_cvt_runs_on_the_robotarium_as_run_s_cvt():
    """``--method cvt``, the GPS baseline: the same agents observing their true poses, against
    ``run``'s cvt on the same dynamics (the tolerance of the aoc comparison above)."""
    s = load_scenario("small", EXACT)
    sim = load()
    robo = run_robotarium(s, "cvt", 0, 300).summary()
    same = robotarium_scenario(s, 300, arena_map(s, sim, 0), sim)
    ours = simulate(same, "cvt", 0, batched=False).summary()
    assert robo["method"] == "cvt" and robo["team_path"] == "robotarium"
    assert robo["final_cost"] == pytest.approx(ours["final_cost"], rel=0.02)
    assert np.abs(np.subtract(robo["final_positions"], ours["final_positions"])).max() < 0.03
    assert robo["robotarium_collision_steps"] == robo["robotarium_boundary_steps"] == 0


def test_a_start_closer_than_a_robot_is_wide_is_refused_in_one_line(capsys):
    """No testbed could place two robots closer than one is wide: seed 1 of `small` starts
    robots 2 and 3 at 0.068 m in the arena (the Robotarium's robots are 0.11 m across), and
    its certificate then spent 16 steps pushing them apart, each flagged as a collision. The
    run is refused before it starts; the next seeds run without a flagged step."""
    with pytest.raises(SystemExit) as exc:
        main(["robotarium", "small", "--seed", "1", "--quiet"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "robots 2 and 3 start 0.068 m apart" in err and "(0.110 m)" in err, err
    assert "another --seed, or robots.positions" in err


def test_the_start_check_against_analytic_gaps():
    from anchorcov.robotarium.compat import RobotariumError
    from anchorcov.robotarium.runner import _check_start

    _check_start(np.array([[0.0, 0.11], [0.0, 0.0]]), 0.11)  # exactly a robot's width: placeable
    _check_start(np.zeros((2, 1)), 0.11)  # a team of one
    with pytest.raises(RobotariumError, match=r"robots 1 and 2 start 0\.050 m apart"):
        _check_start(np.array([[0.0, 1.0, 1.0], [0.0, 0.0, 0.05]]), 0.11)
