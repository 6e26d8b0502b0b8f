"""World, sensors, dynamics and network against first principles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from anchorcov.agent.law import ControlLaw, lloyd_command
from anchorcov.agent.observation import Command
from anchorcov.agent.partition import anchor_offset, heading_offset, rebuild_team
from anchorcov.experiments import simulate
from anchorcov.experiments.config import load_scenario
from anchorcov.geometry import GaussianMixture, MovingGaussian, Uniform
from anchorcov.sim.dynamics import integrate
from anchorcov.sim.network import InProcessBus, adjacency, graph_diameter, is_connected
from anchorcov.sim.world import World, WorldParams


def _world(n=4, sigma=0.0, heading_sigma=0.0, drift=0.0, reference="compass", seed=0):
    rng = np.random.default_rng(seed)
    poses = np.column_stack([rng.uniform(-1, 1, (n, 2)), rng.uniform(-math.pi, math.pi, n)])
    params = WorldParams(
        initial_poses=poses,
        anchor_start=np.array([0.3, -0.2]),
        anchor_waypoints=np.zeros((0, 2)),
        anchor_speed=0.0,
        density=Uniform(),
        workspace_radius=1.0,
        workspace_angle=0.0,
        anchor_sigmas=np.full(n, sigma),
        heading_sigma=heading_sigma,
        heading_reference=reference,
        odometry_drift=drift,
        dynamics="single_integrator",
        max_speed=0.2,
        max_turn_rate=math.pi,
    )
    return World(params, np.random.SeedSequence(seed + 1))


def test_anchor_noise_has_the_configured_sigma():
    world = _world(n=3, sigma=0.07)
    exact = _world(n=3, sigma=0.0)
    truth = np.array([o.anchor for o in exact.observe()])
    errors = np.array([[o.anchor for o in world.observe()] for _ in range(3000)]) - truth
    np.testing.assert_allclose(errors.std(axis=0), 0.07, rtol=0.05)
    np.testing.assert_allclose(errors.mean(axis=0), 0.0, atol=0.005)


def test_anchor_relative_offsets_are_immune_to_odometry_drift():
    """The anchor is observed from the body and placed with the same (drifted) odometry pose,
    so ``p − p_AP`` in the common reference is the truth whatever the drift."""
    world = _world(drift=0.05)
    for _ in range(20):
        world.advance([Command(0.1, 0.05, 0.0)] * world.n, 0.5)
    for i, o in enumerate(world.observe()):
        delta = heading_offset(o.heading, o.pose.theta)
        truth = world.positions[i] - world.anchor
        np.testing.assert_allclose(anchor_offset(o.position, o.anchor, delta), truth, atol=1e-12)


def test_rebuilt_team_is_a_rigid_image_of_the_truth():
    world = _world(n=5)
    obs = world.observe()
    offsets = [
        anchor_offset(o.position, o.anchor, heading_offset(o.heading, o.pose.theta)) for o in obs
    ]
    for o in obs:
        team = rebuild_team(o.anchor, heading_offset(o.heading, o.pose.theta), offsets)
        d_local = np.linalg.norm(team[:, None] - team[None], axis=2)
        d_true = np.linalg.norm(world.positions[:, None] - world.positions[None], axis=2)
        np.testing.assert_allclose(d_local, d_true, atol=1e-12)


def test_initial_heading_reference_has_a_fixed_error():
    world = _world(heading_sigma=math.radians(5), reference="initial")
    first = [heading_offset(o.heading, o.pose.theta) for o in world.observe()]
    world.advance([Command(0.0, 0.0, 0.3)] * world.n, 1.0)
    second = [heading_offset(o.heading, o.pose.theta) for o in world.observe()]
    np.testing.assert_allclose(first, second, atol=1e-12)
    errors = np.array(first) - world.params.initial_poses[:, 2]
    assert np.all(np.abs(errors) > 0)


def test_unicycle_arc_is_exact():
    pose = np.array([0.1, -0.2, 0.4])
    cmd = Command(0.15, 0.0, 0.8)
    exact = integrate(pose, cmd, 1.0, "unicycle", 1.0, 10.0)
    p = pose.copy()
    for _ in range(20000):
        p = integrate(p, cmd, 1.0 / 20000, "unicycle", 1.0, 10.0)
    np.testing.assert_allclose(exact, p, atol=1e-6)


def test_near_identity_map_tracks_the_lloyd_velocity():
    """The point ``l`` ahead of the axle moves with the commanded planar velocity."""
    heading, lookahead = 0.7, 0.05
    law = ControlLaw(1.0, 1.0, "unicycle", 100.0, lookahead).packed()
    *_, vx, vy, omega = lloyd_command(law, 0.0, 0.0, heading, 0.05, 0.02, False, 0, 0, 1, 0)
    assert vy == 0.0
    ahead_velocity = np.array(
        [
            vx * math.cos(heading) - lookahead * omega * math.sin(heading),
            vx * math.sin(heading) + lookahead * omega * math.cos(heading),
        ]
    )
    np.testing.assert_allclose(ahead_velocity, [0.05, 0.02], atol=1e-12)


def test_speed_limit_keeps_the_direction():
    law = ControlLaw(gain=2.0, max_speed=0.2).packed()
    tx, ty, converged, vx, vy, omega = lloyd_command(law, 0, 0, 0, 3.0, 4.0, False, 0, 0, 1, 0)
    assert (tx, ty, converged, omega) == (3.0, 4.0, False, 0.0)
    assert math.hypot(vx, vy) == pytest.approx(0.2)
    np.testing.assert_allclose(np.array([vx, vy]) / math.hypot(vx, vy), [0.6, 0.8])


def test_a_robot_with_an_empty_cell_heads_for_the_nearest_point_of_its_square():
    """The fallback target is the projection onto ``ⁱQ`` (an oracle: the clamp in the square's
    own axes, here a square of half-width 1 about (2, 0) rotated by 90°)."""
    law = ControlLaw(epsilon=1e-3).packed()
    tx, ty, converged, *_ = lloyd_command(
        law, 5.0, 0.5, 0.0, 0.0, 0.0, True, 2.0, 0.0, 1.0, math.pi / 2
    )
    assert (tx, ty) == pytest.approx((3.0, 0.5))
    assert not converged
    # Inside the square, the target is the robot itself: converged.
    *_, converged, vx, vy, _ = lloyd_command(
        law, 2.5, 0.5, 0.0, 0.0, 0.0, True, 2.0, 0.0, 1.0, math.pi / 2
    )
    assert converged and abs(vx) < 1e-12 and abs(vy) < 1e-12


def test_the_law_compiled_and_its_python_body_agree():
    """The per-robot path runs the law's Python body, the team's kernels the compiled one: the
    same source, equal to rounding (CPython's hypot and numba's differ in the last bit)."""
    rng = np.random.default_rng(7)
    for dynamics in ("single_integrator", "unicycle"):
        law = ControlLaw(1.3, 0.4, dynamics, 2.0, 0.05, 1e-2).packed()
        for _ in range(200):
            args = (*rng.normal(size=5), bool(rng.random() < 0.3), *rng.normal(size=2), 0.7, 0.4)
            compiled = lloyd_command(law, *args)
            python = lloyd_command.py_func(law, *args)
            assert compiled[2] == python[2]
            np.testing.assert_allclose(compiled[:2] + compiled[3:], python[:2] + python[3:], 1e-14)


def test_an_unknown_dynamics_is_refused():
    with pytest.raises(ValueError, match="dynamics: unknown 'tank'; allowed: single_integrator"):
        ControlLaw(dynamics="tank")


def test_graphs():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.5, 0.0]])
    assert graph_diameter(adjacency("line", pts)) == 3
    assert graph_diameter(adjacency("ring", pts)) == 2
    assert graph_diameter(adjacency("complete", pts)) == 1
    disk = adjacency("disk", pts, 1.2)
    assert not is_connected(disk)
    assert is_connected(adjacency("disk", pts, 1.6))
    assert not disk.diagonal().any() and (disk == disk.T).all()


def test_bus_drops_links_at_the_configured_rate():
    from anchorcov.agent.messages import AgentMessage

    bus = InProcessBus(0.3, np.random.default_rng(0))
    a = adjacency("complete", np.zeros((10, 2)))
    msgs = [
        AgentMessage(
            robot_id=i, step=0, round=0, anchor_offset=(0.0, 0.0), radius=1.0, angle=0.0, weight=1.0
        )
        for i in range(10)
    ]
    for _ in range(200):
        inbox = bus.deliver(msgs, a)
        assert all(m.robot_id != i for i, box in enumerate(inbox) for m in box)
    assert bus.delivered / bus.sent == pytest.approx(0.7, abs=0.02)


def test_moving_gaussian_follows_its_path():
    base = GaussianMixture([[0.0, 0.0], [1.0, 0.0]], [np.eye(2) * 0.1] * 2, [0.5, 0.5])
    moving = MovingGaussian(base, path=[[2.0, 0.0], [2.0, 2.0]], speed=0.5)
    np.testing.assert_allclose(moving.at(2.0).means, [[1.0, 0.0], [2.0, 0.0]])
    np.testing.assert_allclose(moving.at(6.0).means, [[2.0, 1.0], [3.0, 1.0]])
    np.testing.assert_allclose(moving.at(100.0).means, [[2.0, 2.0], [3.0, 2.0]])
    linear = MovingGaussian(base, velocity=[0.1, -0.2])
    np.testing.assert_allclose(linear.at(3.0).means[0], [0.3, -0.6])


@pytest.mark.parametrize(
    "overrides",
    [
        ["network.graph=disk", "network.range=1.5", "network.drop=0.3"],
        ["network.graph=ring", "boundary.consensus=ratio", "robots.dynamics=unicycle"],
        [
            "network.graph=line",
            "boundary.consensus=flooding",
            "sensors.heading_sigma_deg=3",
            "sensors.heading_reference=initial",
            "sensors.odometry_drift=0.02",
        ],
        ["anchor.waypoints=[[0.5, 0.5], [-0.5, -0.5]]", "anchor.speed=0.05"],
        [
            "density.kind=moving_gaussian",
            "density.means=[[-0.8, 0.8]]",
            "density.covs=[[[0.1, 0.0], [0.0, 0.1]]]",
            "density.weights=[1.0]",
            "density.velocity=[0.02, -0.02]",
        ],
        # The literal form never settles: every aoc step runs boundary.max_rounds (1000) rounds
        # from the same proposals to the same boundary (identical at each of 40 steps), so 10
        # steps take the same paths at a quarter of the cost.
        ["boundary.consensus=literal", "sensors.anchor_sigma=[0.05, 0.1, 0.2, 0.3]", "steps=10"],
    ],
    ids=[
        "disk-drop",
        "ring-ratio-unicycle",
        "line-flooding-initial-drift",
        "moving-anchor",
        "moving-density",
        "literal",
    ],
)
def test_scenario_variants_run_clean(overrides):
    s = load_scenario("small", ["steps=40", "metrics.restarts=1", *overrides])
    for method in ("cvt", "aoc", "aoc-nc"):
        r = simulate(s, method, 0)
        for arr in (r.positions, r.cost, r.optimal, r.boundary, r.centroid_distance):
            assert np.isfinite(arr).all()
        assert np.all(r.cost >= r.optimal - 1e-6 * r.optimal)


def test_moving_anchor_carries_the_workspace():
    s = load_scenario(
        "small",
        [
            "steps=200",
            "anchor.waypoints=[[0.6, 0.6]]",
            "anchor.speed=0.05",
            "sensors.anchor_sigma=0.0",
            "boundary.radius_sigma=0.0",
            "metrics.restarts=0",
        ],
    )
    r = simulate(s, "aoc", 0)
    np.testing.assert_allclose(r.anchor[-1], [0.6, 0.6], atol=1e-12)
    # The team follows the anchor: its centroid moves by the anchor's displacement.
    shift = r.positions[-1].mean(axis=0) - r.positions[0].mean(axis=0)
    assert np.linalg.norm(shift - (r.anchor[-1] - r.anchor[0])) < 0.25
    assert r.regret[-1] < 0.05 * r.optimal[-1]


# One xdist worker runs every size: the threaded disk-graph kernels the sizes share are not
# in a fresh clone's cache (no shipped scenario runs them), and workers running the sizes at
# once each compiled them (about 8 s of CPU each time).
@pytest.mark.xdist_group("disk-graph-threads")
@pytest.mark.parametrize(
    ("n", "side", "reach"),
    [
        (1, 1.0, 0.5),
        (2, 0.1, 1.0),
        (50, 10.0, 2.0),
        (400, 20.0, 1.5),
        (60, 1e4, 3.0),
        (30, 0.0, 1.0),
    ],
)
def test_disk_graph_equals_all_pairs(n: int, side: float, reach: float) -> None:
    """The binned disk graph links exactly the pairs within range (ties included), serially
    and on threads."""
    rng = np.random.default_rng(n)
    pts = rng.uniform(0.0, side, (n, 2))
    if n >= 50:
        pts[1] = pts[0] + [reach, 0.0]  # exactly at the range: linked
        pts[2] = pts[0] + [0.0, reach * (1 + 1e-15)]  # just beyond: not linked
    diff = pts[:, None, :] - pts[None, :, :]
    expected = diff[..., 0] * diff[..., 0] + diff[..., 1] * diff[..., 1] <= reach * reach
    np.fill_diagonal(expected, False)
    np.testing.assert_array_equal(adjacency("disk", pts, reach), expected)
    # Rows counted and filled serially and in spans of rows on threads: the same CSR rows.
    from anchorcov.sim.network import _disk_neighbours

    serial = _disk_neighbours(np.ascontiguousarray(pts), float(reach), None)
    threaded = _disk_neighbours(np.ascontiguousarray(pts), float(reach), 16)
    for a, b in zip(serial, threaded, strict=True):
        np.testing.assert_array_equal(a, b)
