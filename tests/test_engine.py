"""The simulator end to end: Theorem 1, determinism, methods, invariants."""

from __future__ import annotations

import ast
import math
import pathlib

import numpy as np
import pytest

from anchorcov.experiments import simulate
from anchorcov.experiments.config import load_scenario
from anchorcov.experiments.runner import prepare
from anchorcov.sim import SimulationError
from anchorcov.sim.engine import (
    Recorder,
    Stepper,
    StepReport,
    check_initial_graph,
    drive,
    stepper_for,
)
from anchorcov.sim.network import InProcessBus
from test_anchor_estimate import Z, _chi2_interval  # its statistical checks, at its ALARM rate

EXACT = [
    "sensors.anchor_sigma=0",
    "sensors.heading_sigma_deg=0",
    "boundary.radius_sigma=0",
    "boundary.angle_sigma_deg=0",
    "steps=60",
    "metrics.restarts=0",
]


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize(
    "extra",
    [
        [],
        ["robots.dynamics=unicycle"],
        [
            "density.kind=gaussian_mixture",
            "density.means=[[0.4, -0.3], [-0.5, 0.6]]",
            "density.covs=[[[0.2, 0.05], [0.05, 0.1]], [[0.1, -0.03], [-0.03, 0.3]]]",
            "density.weights=[0.7, 0.3]",
            "workspace.angle_deg=25",
            "anchor.position=[3.0, -2.0]",
        ],
    ],
    ids=["uniform", "unicycle", "gaussian-rotated-offset"],
)
def test_theorem1_aoc_equals_cvt_with_exact_anchor(seed, extra):
    """Theorem 1: with σ_AP = 0, exact headings and one agreed boundary, the anchor-oriented
    partition in each robot's own (random) frame gives the global CVT's trajectories."""
    s = load_scenario("small", [*EXACT, *extra])
    aoc = simulate(s, "aoc", seed)
    cvt = simulate(s, "cvt", seed)
    # The robots' frames really are random: initial headings differ from the world's.
    assert np.ptp(aoc.headings[0]) > 0.1
    scale = np.abs(cvt.positions).max()
    np.testing.assert_allclose(aoc.positions, cvt.positions, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(aoc.cost, cvt.cost, rtol=1e-9)
    # Exact detections, exact odometry: every robot's workspace, built in its own frame, lies
    # on the true anchor in the world (the engine's mapping with truth), and CVT's is it.
    anchor = np.broadcast_to(aoc.anchor[:-1, None, :], aoc.centres.shape)
    np.testing.assert_allclose(aoc.centres, anchor, rtol=0, atol=1e-12 * scale)
    np.testing.assert_array_equal(cvt.centres, anchor)
    assert cvt.summary()["mean_centre_error"] == 0.0


def test_the_workspace_centres_are_the_detections_placed_in_the_world():
    """``none`` builds each workspace on that step's detection, so its centre is the true
    anchor plus the detection's noise: N(0, σ² I), every robot and step independent (a drifting
    odometry moves the robot's frame and the detection together and changes nothing of it).
    ``aoc-kf`` on a static anchor is the recursive mean in the robot's frame: with exact
    odometry its centre is the running mean of the centres ``none`` uses on the same seed (the
    same detection noise), so its error shrinks as σ/√t."""
    sigma, steps = 0.1, 40
    drift = load_scenario("small", [f"steps={steps}", "sensors.odometry_drift=0.05"])
    drifting = simulate(drift, "aoc", 3)
    z = (drifting.centres - drifting.anchor[:-1, None, :]) / sigma
    assert np.all(np.abs(z.mean(axis=(0, 1))) <= Z / math.sqrt(z[..., 0].size))
    lo, hi = _chi2_interval(z.size)
    assert lo <= float(np.sum(z**2)) <= hi
    exact = load_scenario("small", [f"steps={steps}"])
    aoc, kf = simulate(exact, "aoc", 3), simulate(exact, "aoc-kf", 3)
    counts = np.arange(1, steps + 1, dtype=np.float64)[:, None, None]
    running = np.cumsum(aoc.centres, axis=0) / counts
    np.testing.assert_allclose(kf.centres, running, rtol=0, atol=1e-12)
    # The last step's errors over the robots: ‖e‖² T/σ² summed ~ χ²(2N).
    last = kf.centres[-1] - kf.anchor[steps - 1]
    lo, hi = _chi2_interval(last.size)
    assert lo <= float(np.sum(last**2)) * steps / sigma**2 <= hi
    assert kf.summary()["mean_centre_error"] < 0.5 * aoc.summary()["mean_centre_error"]
    gap = kf.centres - kf.anchor[:-1, None, :]
    distance = np.sqrt(gap[..., 0] ** 2 + gap[..., 1] ** 2)
    np.testing.assert_allclose(kf.centre_error, distance, rtol=1e-14, atol=0)


def test_same_seed_bit_identical():
    s = load_scenario("small", ["steps=40", "network.drop=0.2", "sensors.odometry_drift=0.01"])
    for method in ("cvt", "aoc", "aoc-nc"):
        a, b = simulate(s, method, 7), simulate(s, method, 7)
        assert a.positions.tobytes() == b.positions.tobytes()
        assert a.cost.tobytes() == b.cost.tobytes()
        assert a.boundary.tobytes() == b.boundary.tobytes()
        assert a.centres.tobytes() == b.centres.tobytes()
    assert simulate(s, "aoc", 8).positions.tobytes() != simulate(s, "aoc", 7).positions.tobytes()


def test_methods_share_the_trial_start():
    s = load_scenario("small", ["steps=5"])
    starts = [simulate(s, m, 3).positions[0] for m in ("cvt", "aoc", "aoc-nc")]
    np.testing.assert_array_equal(starts[0], starts[1])
    np.testing.assert_array_equal(starts[0], starts[2])


def test_aoc_consensus_agrees_and_nc_does_not():
    s = load_scenario("small", ["steps=30"])
    aoc = simulate(s, "aoc", 0)
    nc = simulate(s, "aoc-nc", 0)
    r_aoc = aoc.boundary[-1, :, 0]
    assert np.ptp(r_aoc) <= 1e-5
    assert abs(r_aoc.mean() - aoc.target_boundary[0]) <= 1e-5
    assert aoc.rounds[0] > 1
    np.testing.assert_array_equal(nc.boundary[-1], nc.proposals)


def test_summary_fields_and_regret_definition():
    s = load_scenario("small", ["steps=20"])
    r = simulate(s, "aoc", 0)
    summary = r.summary()
    for key in (
        "method",
        "seed",
        "steps",
        "final_cost",
        "optimal_cost",
        "final_regret",
        "cumulative_regret",
        "consensus_rounds",
        "agreed_radius",
        "agreed_angle_deg",
        "final_positions",
    ):
        assert key in summary
    assert summary["final_regret"] == pytest.approx(summary["final_cost"] - summary["optimal_cost"])
    assert summary["cumulative_regret"] == pytest.approx(float(np.sum(r.cost[1:] - r.optimal[1:])))
    assert np.all(np.isfinite(r.cost))
    # H* is a lower bound on what any configuration reaches (up to Lloyd's tolerance).
    assert np.all(r.cost >= r.optimal - 1e-9)


def test_cvt_converges_to_optimum_on_uniform_square():
    s = load_scenario("small", ["steps=300", "metrics.restarts=3"])
    r = simulate(s, "cvt", 0)
    assert r.converged_step is not None
    assert r.regret[-1] <= 1e-3 * r.optimal[-1] + 1e-6


def test_disconnected_disk_graph_is_a_clear_error():
    s = load_scenario("small", ["network.graph=disk", "network.range=0.01", "steps=2"])
    with pytest.raises(SimulationError, match="disconnected"):
        simulate(s, "aoc", 0)


def test_a_stepper_of_ones_own_is_driven_as_the_engines_are():
    """The engine's loop (``drive``) takes any ``Stepper``: wrapping the engine's own choice in
    one that counts its calls gives the run ``simulate`` gives, bit for bit."""
    s = load_scenario("small", ["steps=6", "network.graph=ring"])
    reference = simulate(s, "aoc", 2)
    trial = prepare(s, "aoc", 2)

    class Counting:
        def __init__(self, inner: Stepper) -> None:
            self.inner = inner
            self.calls: list[int] = []

        def step(self, step: int, graph: tuple, max_rounds: int) -> StepReport:
            self.calls.append(step)
            return self.inner.step(step, graph, max_rounds)

    bus = InProcessBus(trial.spec.drop, trial.rngs["network"])
    record = Recorder(trial.world, trial.spec, trial.rngs)
    inner = stepper_for(trial.world, trial.agents, trial.spec, bus)
    assert inner.path == reference.extra["team_path"] == "batched"
    counting = Counting(inner)
    drive(trial.world, counting, trial.spec, record)
    assert counting.calls == list(range(6))
    np.testing.assert_array_equal(np.asarray(record.positions), reference.positions)
    np.testing.assert_array_equal(np.asarray(record.costs), reference.cost)


def test_the_initial_graph_check_names_the_trial():
    points = np.array([[0.0, 0.0], [5.0, 0.0]])
    with pytest.raises(SimulationError, match="the initial disk graph of seed 7 is disconnected"):
        check_initial_graph("disk", points, 1.0, " of seed 7")
    check_initial_graph("disk", points, 6.0)  # connected: nothing to say


def test_agent_layer_never_imports_the_simulator():
    """DESIGN invariant 1, checked on the source: agent/ imports nothing from sim/ or
    experiments/, in any spelling (``from ..sim import``, ``from .. import sim``, absolute)."""
    forbidden = {"sim", "experiments", "cli", "runtime", "reports"}
    root = pathlib.Path(__file__).resolve().parents[1] / "src" / "anchorcov" / "agent"
    # The anchor estimator (docs/estimator.md) is among them: it filters the robot's own
    # detections and must never read the true anchor.
    assert (root / "anchor_estimate.py").is_file()
    for path in root.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                parts = set((node.module or "").split("."))
                names = {alias.name for alias in node.names}
                assert not parts & forbidden, (path, node.module)
                if node.level >= 2 or node.module in (None, "anchorcov"):
                    assert not names & forbidden, (path, names)
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    assert not set(alias.name.split(".")) & forbidden, (path, alias.name)


@pytest.mark.parametrize("seed", [4, 5])
def test_theorem1_with_consensus_on_spread_proposals(seed):
    """With σ_AP = 0 and exact headings, AOC with (exact, flooding) consensus on spread
    proposals follows the global CVT of the agreed workspace (r̄, θ̄)."""
    base = [
        "sensors.anchor_sigma=0",
        "sensors.heading_sigma_deg=0",
        "boundary.radius_sigma=0.3",
        "boundary.angle_sigma_deg=10",
        "boundary.consensus=flooding",
        "steps=60",
        "metrics.restarts=0",
    ]
    s = load_scenario("small", base)
    aoc = simulate(s, "aoc", seed)
    r_bar, theta_bar = aoc.target_boundary
    assert np.ptp(aoc.boundary[:, :, 0]) == 0.0 and aoc.boundary[0, 0, 0] == r_bar
    start = [
        f"robots.positions={aoc.positions[0].tolist()}",
        f"robots.headings_deg={np.degrees(aoc.headings[0]).tolist()}",
    ]
    agreed = [f"workspace.radius={r_bar!r}", f"workspace.angle_deg={math.degrees(theta_bar)!r}"]
    cvt = simulate(load_scenario("small", [*base, *start, *agreed]), "cvt", seed)
    np.testing.assert_allclose(aoc.positions, cvt.positions, rtol=0, atol=1e-9)


def test_robot_outside_the_workspace_walks_in():
    s = load_scenario(
        "small",
        [
            "robots.positions=[[3.0, 2.5], [0.0, 0.1], [0.3, -0.2], [-0.2, 0.4]]",
            "steps=300",
            "metrics.restarts=2",
        ],
    )
    r = simulate(s, "cvt", 0)
    assert np.all(np.abs(r.positions[-1]) <= 1.0 + 1e-9)
    assert r.regret[-1] <= 1e-3 * r.optimal[-1]


@pytest.mark.parametrize("graph", ["ring", "line"])
def test_sparse_graph_relays_positions_and_reaches_the_cvt(graph):
    """On a ring or a line a robot hears only two neighbours; relayed positions let it build the
    same partition as with a complete graph, so the team reaches a centroidal configuration."""
    s = load_scenario(
        "small",
        [
            "robots.count=6",
            f"network.graph={graph}",
            "sensors.anchor_sigma=0",
            "boundary.radius_sigma=0",
            "steps=400",
            "metrics.restarts=2",
        ],
    )
    r = simulate(s, "aoc", 1)
    assert r.centroid_distance[-1].max() < 1e-3
    assert r.regret[-1] < 0.05 * r.optimal[-1]
