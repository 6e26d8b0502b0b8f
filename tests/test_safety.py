"""The safety barrier certificate (anchorcov.agent.safety): the filter alone against analytic
cases and an independent QP solution, its fallbacks, and whole runs through simulate() where
robots collide without it (Wang, Ames & Egerstedt 2017; docs/safety.md)."""

from __future__ import annotations

import itertools
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import minimize

from anchorcov.agent.law import ControlLaw
from anchorcov.agent.safety import (
    FILTERED,
    RELAXED,
    STOPPED,
    UNCHANGED,
    SafetyConfig,
    reach,
    safe_command,
    safe_velocity,
)
from anchorcov.experiments.config import ConfigError, load_scenario, scenario_hash
from anchorcov.experiments.runner import agent_config, prepare, simulate
from anchorcov.geometry import Square
from anchorcov.sim.engine import BatchedStepper, FusedStepper, stepper_for
from anchorcov.sim.network import InProcessBus

CONFIG = SafetyConfig(radius=0.05, distance=0.12, gain=5.0, projection=0.05, boundary=True)
LAW = ControlLaw(max_speed=0.2)


def h_pair(p: np.ndarray, q: np.ndarray, d: float = CONFIG.distance) -> float:
    """h_ij = ‖p_i − p_j‖² − D²."""
    return float((p - q) @ (p - q) - d * d)


# --- the filter alone ------------------------------------------------------------------------
def test_a_command_that_is_already_safe_is_returned_unchanged():
    command = (0.1, -0.05, 0.0)
    out, status = safe_command(command, (0.0, 0.0, 0.3), np.array([[1.0, 1.0]]), None, LAW, CONFIG)
    assert status == UNCHANGED
    assert out is command


def test_two_robots_heading_at_each_other_keep_h_non_negative():
    """Each robot runs its own filter against the other's position; with γ dt ≤ 1 the barrier
    h(t) stays ≥ 0 at every step (docstring of agent.safety). Slightly off the line of
    centres, they close to the safety distance, slide round each other and go on."""
    p = [np.array([-0.5, 0.01]), np.array([0.5, -0.01])]
    dt = 0.1
    hs = []
    for _ in range(100):
        nominal = [np.array([0.2, 0.0]), np.array([-0.2, 0.0])]  # straight at each other
        u = [safe_velocity(nominal[i], p[i], p[1 - i][None, :], CONFIG, 0.2)[0] for i in (0, 1)]
        p = [p[i] + dt * u[i] for i in (0, 1)]
        hs.append(h_pair(p[0], p[1]))
    assert min(hs) >= -1e-12
    assert min(hs) < h_pair(np.zeros(2), np.array([CONFIG.distance + 0.01, 0.0]))
    assert p[0][0] > p[1][0]  # they have passed each other


@pytest.mark.parametrize("seed", range(6))
def test_the_filtered_velocity_is_the_qp_optimum(seed):
    """Against an independent solution of the same QP (scipy's SLSQP): min ‖u − û‖² subject to
    −2(p − p_j)ᵀu ≤ γ h_ij / 2 for random neighbours (all with h ≥ 0: u = 0 is feasible)."""
    rng = np.random.default_rng(seed)
    p = np.zeros(2)
    angles = rng.uniform(-math.pi, math.pi, 5)
    dist = rng.uniform(0.13, 0.4, 5)
    others = np.column_stack([dist * np.cos(angles), dist * np.sin(angles)])
    u_nom = rng.normal(size=2) * 0.1
    big = 10.0  # no speed limit in play
    u, status = safe_velocity(u_nom, p, others, CONFIG, big)
    rows = -2.0 * (p - others)
    bounds = 0.5 * CONFIG.gain * (np.sum((p - others) ** 2, axis=1) - CONFIG.distance**2)
    ref = minimize(
        lambda x: float((x - u_nom) @ (x - u_nom)),
        np.zeros(2),
        constraints=[{"type": "ineq", "fun": lambda x: bounds - rows @ x}],
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 200},
    )
    assert ref.success
    assert status in (UNCHANGED, FILTERED)
    np.testing.assert_allclose(u, ref.x, atol=1e-6)
    assert np.all(rows @ u <= bounds + 1e-9)


def test_the_boundary_keeps_the_body_inside_its_workspace():
    """A robot driven straight out of its square stops at the side less its radius."""
    square = Square((0.0, 0.0), 1.0, 0.4)
    sides = (square.normals, square.offsets)
    out = np.array([math.cos(0.4), math.sin(0.4)])  # the outward normal of the right side
    p = np.zeros(2)
    for _ in range(300):
        u, _ = safe_velocity(0.2 * out, p, np.empty((0, 2)), CONFIG, 0.2, sides)
        p = p + 0.1 * u
    assert np.all(square.normals @ p <= square.offsets - CONFIG.radius + 1e-12)
    assert p @ out > 1.0 - CONFIG.radius - 0.01  # it did go as far as it may


def test_overlapping_robots_get_the_least_violating_command():
    """Squeezed between two overlapping neighbours on opposite sides no velocity satisfies
    both rows: the answer is finite, the relaxed QP's (pushed neither way), and counted."""
    others = np.array([[0.05, 0.0], [-0.05, 0.0]])
    u, status = safe_velocity(np.array([0.1, 0.05]), np.zeros(2), others, CONFIG, 0.2)
    assert status == RELAXED
    assert np.all(np.isfinite(u))
    assert abs(u[0]) < 1e-6  # symmetric violations: no push either way along x
    assert u[1] == pytest.approx(0.05, abs=1e-6)  # the free direction keeps the nominal


def test_coincident_and_non_finite_inputs_never_give_nan():
    # Two robots at one point: the row has no direction, the QP is infeasible.
    u, status = safe_velocity(np.array([0.1, 0.0]), np.zeros(2), np.zeros((1, 2)), CONFIG, 0.2)
    assert status == RELAXED and np.all(np.isfinite(u))
    # A corrupt neighbour position: stop.
    bad = np.array([[np.nan, 0.0]])
    u, status = safe_velocity(np.array([0.1, 0.0]), np.zeros(2), bad, CONFIG, 0.2)
    assert status == STOPPED and np.array_equal(u, np.zeros(2))


def test_a_unicycle_filters_its_projected_point_and_saturates():
    law = ControlLaw(dynamics="unicycle", max_speed=0.2, lookahead=0.05)
    # Heading +x straight at a neighbour 0.3 m ahead: it must slow down, to u_x = γh/(2·0.5).
    command = (0.2, 0.0, 0.0)
    (v, vy, omega), status = safe_command(
        command, (0.0, 0.0, 0.0), np.array([[0.3, 0.0]]), None, law, CONFIG
    )
    assert status == FILTERED
    # q = (0.05, 0) against p_j = (0.3, 0) at D + l = 0.17: h = 0.25² − 0.17², row 0.5 u_x.
    assert v == pytest.approx(0.5 * CONFIG.gain * (0.25**2 - 0.17**2) / 0.5, rel=1e-9)
    assert vy == 0.0 and abs(omega) < 1e-12
    assert all(math.isfinite(x) for x in (v, vy, omega))


def test_a_turn_limited_unicycle_command_is_a_scaled_safe_velocity():
    """A filtered point velocity with a large sideways part: the unicycle can give its point at
    most l·ω_max sideways (0.05 · π ≈ 0.157 m/s < max_speed), so the whole safe u is scaled by
    one factor, never its turn clipped alone, and the point's velocity the robot then has
    still satisfies every row of the QP (checked here against the row itself)."""
    law = ControlLaw(dynamics="unicycle", max_speed=0.2, lookahead=0.05)
    # Heading +x, turning left as hard as it may (l·ω = 0.157 m/s sideways), towards a
    # neighbour ahead and a little right: the QP slides u further left (to about 0.167 m/s
    # sideways), past what the turn limit allows.
    command = (0.12, 0.0, 3.14)
    neighbour = np.array([[0.23, -0.045]])
    (v, vy, omega), status = safe_command(command, (0.0, 0.0, 0.0), neighbour, None, law, CONFIG)
    assert status == FILTERED and vy == 0.0
    assert abs(omega) <= law.max_turn_rate + 1e-12
    # The point q = p + l·(1, 0) moves at (v, l·ω); the row −2(q − p_j)ᵀu ≤ (γ/2) h at D + l.
    q = np.array([0.05, 0.0])
    u = np.array([v, 0.05 * omega])
    d = q - neighbour[0]
    h = d @ d - (CONFIG.distance + 0.05) ** 2
    assert -2.0 * d @ u <= 0.5 * CONFIG.gain * h + 1e-12
    # And it is the direction of the QP's answer, scaled (not a different direction).
    free, _ = safe_command(command, (0.0, 0.0, 0.0), neighbour, None,
                           ControlLaw(dynamics="unicycle", max_speed=0.2, lookahead=0.05,
                                      max_turn_rate=100.0), CONFIG)  # fmt: skip
    unbound = np.array([free[0], 0.05 * free[2]])
    assert abs(unbound[0] * u[1] - unbound[1] * u[0]) < 1e-12  # parallel
    assert np.linalg.norm(u) < np.linalg.norm(unbound)


def test_a_unicycle_driven_out_keeps_its_body_inside():
    """Heading out of its square at full speed, a unicycle (Euler-integrated here, the
    filter's own model) stops with its body inside: the margin of ``q`` is ρ + l."""
    law = ControlLaw(dynamics="unicycle", max_speed=0.2, lookahead=0.05)
    square = Square((0.0, 0.0), 1.0, 0.0)
    sides = (square.normals, square.offsets)
    x, y, theta = 0.0, 0.0, 0.3
    for _ in range(300):
        (v, _, omega), _ = safe_command(
            (0.2, 0.0, 0.0), (x, y, theta), np.empty((0, 2)), sides, law, CONFIG
        )
        x, y, theta = (
            x + 0.1 * v * math.cos(theta),
            y + 0.1 * v * math.sin(theta),
            theta + 0.1 * omega,
        )
    assert np.all(square.normals @ np.array([x, y]) <= square.offsets - CONFIG.radius + 1e-9)
    assert x > 0.8  # it went most of the way


def test_a_stale_position_is_kept_farther_by_how_far_its_robot_may_have_moved():
    """A neighbour straight ahead at d, heard ``a`` steps ago: the row keeps D + a·v_max·dt,
    so the robot may close at most γ(d² − (D + a v dt)²)/(4d) (the row 2 d u_x ≤ (γ/2) h)."""
    config = SafetyConfig(radius=0.05, distance=0.12, gain=5.0, dt=0.1)
    d = 0.2
    for age in (0, 3):
        (vx, vy, _), status = safe_command(
            (0.2, 0.0, 0.0), (0.0, 0.0, 0.0), np.array([[d, 0.0]]), None, LAW, config,
            np.array([age]),
        )  # fmt: skip
        far = config.distance + age * LAW.max_speed * config.dt
        assert status == FILTERED
        assert vx == pytest.approx(config.gain * (d * d - far * far) / (4 * d), rel=1e-9)
        assert abs(vy) < 1e-12
    # dt = 0: every position current, the age ignored.
    (vx, _, _), _ = safe_command(
        (0.2, 0.0, 0.0), (0.0, 0.0, 0.0), np.array([[d, 0.0]]), None, LAW, CONFIG, np.array([3])
    )
    assert vx == pytest.approx(CONFIG.gain * (d * d - 0.12**2) / (4 * d), rel=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_reach_is_where_a_pair_row_stops_binding(seed):
    """reach(s, D, γ) is the distance where b = 2‖a‖s for a pair row (‖a‖ = 2d): γ(d² − D²)
    = 8 d s; nearer, b is less; and it is at least D + 4s/γ."""
    rng = np.random.default_rng(seed)
    s, dist, gain = rng.uniform(0.01, 0.5), rng.uniform(0.05, 0.5), rng.uniform(0.5, 10.0)
    d = float(reach(s, dist, gain))
    assert gain * (d * d - dist * dist) == pytest.approx(8 * d * s, rel=1e-12)
    nearer = 0.99 * d
    assert 0.5 * gain * (nearer**2 - dist**2) < 2 * (2 * nearer) * s
    assert d >= dist + 4 * s / gain


def test_a_run_without_the_filter_never_loads_the_solver():
    """daqp is imported at the first QP, not with agent/safety.py."""
    code = (
        "import sys\n"
        "from anchorcov.experiments.config import load_scenario\n"
        "from anchorcov.experiments.runner import simulate\n"
        "s = load_scenario('small', ['steps=3', 'metrics.restarts=0'])\n"
        "simulate(s, 'aoc'), simulate(s, 'aoc', batched=False)\n"
        "assert 'daqp' not in sys.modules, 'loaded'\n"
        "from anchorcov.agent.safety import safe_velocity\n"
        "safe_velocity(np.array([0.2, 0.0]), np.zeros(2), np.array([[0.2, 0.0]]), CONFIG, 0.2)\n"
    )
    setup = (
        "import numpy as np\n"
        "from anchorcov.agent.safety import SafetyConfig\n"
        "CONFIG = SafetyConfig()\n"
    )
    check = "assert 'daqp' in sys.modules\n"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    done = subprocess.run(
        [sys.executable, "-c", setup + code + check], env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-2000:]


def test_config_refuses_overlapping_bodies():
    with pytest.raises(ValueError, match="distance ≥ 2 · radius"):
        SafetyConfig(radius=0.1, distance=0.15)


# --- the scenario table ------------------------------------------------------------------------
def test_scenario_errors_are_one_line_and_name_the_key():
    with pytest.raises(ConfigError) as bad:
        load_scenario("small", ["safety.radius=0.1", "safety.distance=0.15"])
    assert "safety.distance" in str(bad.value) and "\n" not in str(bad.value)
    with pytest.raises(ConfigError, match=r"safety\.gain.*gain · dt ≤ 1"):
        load_scenario("small", ["safety.enabled=true", "safety.gain=20"])
    with pytest.raises(ConfigError, match=r"safety\.radius"):
        load_scenario("small", ["safety.radius=-1"])


def test_a_robot_process_is_configured_with_the_filter():
    """What a robot process takes from the scenario (runtime/robot.py): the table's values,
    the projection defaulting to robots.lookahead; nothing when the table is off."""
    on = load_scenario("small", ["safety.enabled=true", "robots.lookahead=0.07", "safety.gain=4"])
    assert agent_config(on, "aoc", 0, 1).safety == SafetyConfig(0.05, 0.12, 4.0, 0.07, True, 0.1)
    assert agent_config(load_scenario("small"), "aoc", 0, 1).safety is None


def test_the_hash_of_a_scenario_without_safety_is_unchanged_by_the_table():
    """Results recorded before the table existed still match their scenario: a default
    [safety] table does not enter the hash, an enabled one does."""
    small = load_scenario("small")
    assert scenario_hash(small) == scenario_hash(load_scenario("small", ["safety.enabled=false"]))
    assert scenario_hash(small) != scenario_hash(load_scenario("small", ["safety.enabled=true"]))


# --- whole runs ----------------------------------------------------------------------------
# A concentrated density packs the team at its peak, closer than the safety distance.
PACKED = [
    "steps=60",
    "metrics.restarts=0",
    "sensors.anchor_sigma=0.0",
    "density.kind='gaussian_mixture'",
    "density.means=[[0.0, 0.0]]",
    "density.covs=[[[0.001, 0.0], [0.0, 0.001]]]",
    "density.weights=[1.0]",
]
CIRCLE = {
    2: "robots.positions=[[0.6, 0.0], [-0.6, 0.05]]",
    4: "robots.positions=[[0.6, 0.0], [0.0, 0.6], [-0.6, 0.0], [0.0, -0.6]]",
}


def min_distance(positions: np.ndarray) -> float:
    n = positions.shape[1]
    return min(
        float(np.linalg.norm(positions[:, i] - positions[:, j], axis=1).min())
        for i, j in itertools.combinations(range(n), 2)
    )


@pytest.mark.parametrize("dynamics", ["single_integrator", "unicycle"])
@pytest.mark.parametrize("count", [2, 4])
def test_robots_collide_without_the_filter_and_never_with_it(dynamics, count):
    base = [*PACKED, f"robots.count={count}", CIRCLE[count], f"robots.dynamics='{dynamics}'"]
    off = simulate(load_scenario("small", base), "aoc")
    assert min_distance(off.positions) < CONFIG.distance - 0.03
    s = load_scenario("small", [*base, "safety.enabled=true"])
    batched, agents = simulate(s, "aoc"), simulate(s, "aoc", batched=False)
    assert (batched.extra["team_path"], agents.extra["team_path"]) == ("batched", "agents")
    for run in (batched, agents):
        assert min_distance(run.positions) >= s.safety.distance - 1e-9
        assert run.extra["safety_filtered"] > 0
        assert run.extra["safety_failures"] == 0
    # The same filter on both paths: the same trajectories to rounding.
    np.testing.assert_allclose(batched.positions, agents.positions, rtol=0, atol=1e-9)
    assert batched.extra["safety_filtered"] == agents.extra["safety_filtered"]


def _circle(n: int) -> str:
    """``robots.positions`` of n robots on a circle of 0.6 m (turned 0.1 rad off the axes)."""
    at = [
        [round(0.6 * math.cos(2 * math.pi * k / n + 0.1), 4),
         round(0.6 * math.sin(2 * math.pi * k / n + 0.1), 4)]
        for k in range(n)
    ]  # fmt: skip
    return f"robots.positions={at}"


@pytest.mark.parametrize("drop", [0.0, 0.3])
@pytest.mark.parametrize("dynamics", ["single_integrator", "unicycle"])
@pytest.mark.parametrize("count", [2, 4, 8])
def test_no_collision_with_the_filter_with_and_without_message_loss(count, dynamics, drop):
    """The issue's matrix: 2/4/8 robots, both dynamics, a lossless and a lossy network (30 %,
    which takes the per-agent path). Without the filter the packed team collides (truth's
    contact episodes); with it none, and the centres keep D to rounding. With loss a robot
    filters against the last positions it heard, some steps old: its row keeps D + age ·
    v_max · dt from them (agent/safety.py). Taken as current, they let 8 single integrators
    come 1.0 mm under D here (and 1.9 mm with another seed)."""
    base = [*PACKED, f"robots.count={count}", _circle(count), f"robots.dynamics='{dynamics}'"]
    base.append(f"network.drop={drop}")
    off = simulate(load_scenario("small", base), "aoc")
    assert off.collisions > 0
    s = load_scenario("small", [*base, "safety.enabled=true"])
    on = simulate(s, "aoc")
    assert on.collisions == 0 and on.extra["safety_failures"] == 0
    assert min_distance(on.positions) >= s.safety.distance - 1e-9
    assert on.extra["team_path"] == ("batched" if drop == 0.0 else "agents")


def test_safety_off_takes_the_one_call_step_and_ignores_the_other_keys():
    off = ["steps=20", "metrics.restarts=0"]
    ignored = [*off, "safety.radius=0.2", "safety.distance=0.5", "safety.gain=1.0"]
    plain, other = (
        simulate(load_scenario("small", off), "aoc"),
        simulate(load_scenario("small", ignored), "aoc"),
    )
    assert plain.positions.tobytes() == other.positions.tobytes()
    assert not any(k.startswith("safety") for k in plain.extra)
    for sets, kind in (([], FusedStepper), (["safety.enabled=true"], BatchedStepper)):
        t = prepare(load_scenario("small", [*off, *sets]), "aoc")
        stepper = stepper_for(t.world, t.agents, t.spec, InProcessBus(0.0, t.rngs["network"]))
        assert type(stepper) is kind


# --- the batched team's filter against each robot's and an independent QP -------------------
def _oracle(u_nom: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """The exact answer of min ‖u − û‖² s.t. a u ≤ b in two variables (tools/safety_qp_bench.py's
    oracle): û itself, its projection on one row's line or the point where two meet, whichever
    is feasible and nearest; None when none is (infeasible)."""
    n2 = np.einsum("ij,ij->i", a, a)
    lines = n2 > 1e-24
    on_line = u_nom - ((a[lines] @ u_nom - b[lines]) / n2[lines])[:, None] * a[lines]
    k, m = np.triu_indices(len(b), 1)
    det = a[k, 0] * a[m, 1] - a[k, 1] * a[m, 0]
    k, m, det = k[np.abs(det) > 1e-12], m[np.abs(det) > 1e-12], det[np.abs(det) > 1e-12]
    # Where rows k and m meet (Cramer's rule).
    corner = np.column_stack([
        (b[k] * a[m, 1] - b[m] * a[k, 1]) / det, (a[k, 0] * b[m] - a[m, 0] * b[k]) / det
    ])  # fmt: skip
    candidates = np.vstack([u_nom[None, :], on_line, corner])
    ok = np.all(candidates @ a.T <= b + 1e-9 * (1 + np.abs(b)), axis=1)
    if not ok.any():
        return None
    feasible = candidates[ok]
    return feasible[np.argmin(np.sum((feasible - u_nom) ** 2, axis=1))]


@pytest.mark.parametrize(
    ("count", "graph", "steps"), [(12, "complete", 25), (40, "disk", 25), (150, "complete", 6)]
)  # 150 robots: the k-d tree's search (more pairs than the brute force takes)
@pytest.mark.parametrize("dynamics", ["single_integrator", "unicycle"])
def test_the_team_filter_is_each_robots_filter_and_the_qp(count, graph, steps, dynamics):
    """A dense team pulled together, stepped on the batched path with the filter on: at every
    step each robot's filtered command equals :func:`safe_command` on its own view (every
    known position, its age, its workspace); an unchanged command satisfies every row built
    here from that whole view (so no robot that needed a QP was skipped, and no far row that
    was dropped mattered); a single integrator's QP answer is the exact oracle's on all of
    its rows, saturated. Some steps have robots filtered and others not, and robots inside
    another's D (a broken row: the whole view)."""
    sets = [
        *PACKED, f"steps={steps}", f"robots.count={count}", f"robots.dynamics='{dynamics}'",
        f"workspace.radius={0.08 * math.sqrt(count)}", "density.covs=[[[0.02, 0.0], [0.0, 0.02]]]",
        "safety.enabled=true", "safety.boundary=true",
    ]  # fmt: skip
    if graph == "disk":
        sets += ["network.graph='disk'", "network.range=0.4"]
    t = prepare(load_scenario("small", sets), "aoc")
    stepper = stepper_for(t.world, t.agents, t.spec, InProcessBus(0.0, t.rngs["network"]))
    assert isinstance(stepper, BatchedStepper)
    team = stepper.team
    law, safety = team.config.law, team.config.safety
    seen = {UNCHANGED: 0, FILTERED: 0, "broken": 0, "stale": 0}
    original = team.filter_commands

    def checked(commands, known=None):
        nominal = commands.copy()
        before = team._safety_counts.copy()
        original(commands, known)
        changed = team._safety_counts[:, 1] - before[:, 1]
        obs = team._require_obs()
        for i in range(team.n):
            points, own, ids = team.team_of(i)
            others = np.delete(points, own, axis=0)
            others_ids = [j for j in ids if j != i]
            ages = np.zeros(len(others_ids), dtype=np.int64)
            if team.gossip is not None:
                ages = team.gossip.ages[i, others_ids].astype(np.int64)
            square = team.workspace_of(i)
            sides = (square.normals, square.offsets)
            pose = tuple(float(x) for x in obs.odometry[i])
            alone, status = safe_command(tuple(nominal[i]), pose, others, sides, law, safety, ages)
            np.testing.assert_allclose(commands[i], alone, rtol=0, atol=1e-12)
            assert (status != UNCHANGED) == bool(changed[i])
            # The rows, from the whole view, written out here.
            c, s_ = math.cos(pose[2]), math.sin(pose[2])
            ahead = safety.projection if dynamics == "unicycle" else 0.0
            point = np.array([pose[0] + ahead * c, pose[1] + ahead * s_])
            if dynamics == "unicycle":
                v, w = nominal[i, 0], nominal[i, 2]
                u_nom = np.array([v * c - ahead * w * s_, v * s_ + ahead * w * c])
            else:
                u_nom = np.array([c * nominal[i, 0] - s_ * nominal[i, 1],
                                  s_ * nominal[i, 0] + c * nominal[i, 1]])  # fmt: skip
            dist = safety.distance + ahead + ages * law.max_speed * safety.dt
            a = np.vstack([-2.0 * (point - others), square.normals])
            b = np.concatenate([
                0.5 * safety.gain * (np.sum((point - others) ** 2, axis=1) - dist**2),
                safety.gain * (square.offsets - safety.radius - ahead - square.normals @ point),
            ])  # fmt: skip
            seen["stale"] += int(np.any(ages > 0))
            seen["broken"] += int(np.any(b < 0))
            if status == UNCHANGED:
                assert np.all(a @ u_nom <= b + 1e-12)
                assert tuple(commands[i]) == tuple(nominal[i])
                seen[UNCHANGED] += 1
            else:
                assert np.any(a @ u_nom > b - 1e-12)
            if status == FILTERED:
                seen[FILTERED] += 1
                if dynamics == "single_integrator" and b.size <= 60:  # the oracle is O(rows³)
                    ref = _oracle(u_nom, a, b)
                    assert ref is not None
                    speed = float(np.hypot(*ref))
                    if speed > law.max_speed:
                        ref = ref * (law.max_speed / speed)
                    body = np.array([c * ref[0] + s_ * ref[1], -s_ * ref[0] + c * ref[1]])
                    # DAQP accepts a row broken by up to its primal tolerance (1e-6 on a u b):
                    # an û that breaks one by 5e-7 came back as û, 2e-6 m/s off the oracle.
                    np.testing.assert_allclose(commands[i, :2], body, rtol=0, atol=1e-5)

    team.filter_commands = checked
    for k in range(t.spec.steps):
        graph_k = stepper_graph(t)
        report = stepper.step(k, graph_k, t.spec.max_rounds)
        t.world.advance(report.commands, t.spec.dt)
    assert seen[UNCHANGED] > 0 and seen[FILTERED] > 0 and seen["broken"] > 0
    if graph == "disk":
        assert seen["stale"] > 0


def stepper_graph(t):
    from anchorcov.sim.network import neighbours

    return neighbours(t.spec.graph, t.world.positions, t.spec.comm_range)
