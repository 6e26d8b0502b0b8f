"""Shipped experiment scenarios, the [sweep] grid, the [plot] table and `methods`."""

from __future__ import annotations

import dataclasses
import math
import re
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from anchorcov.experiments import METHODS
from anchorcov.experiments.config import (
    DEFAULT_METHODS,
    ConfigError,
    Scenario,
    SweepPoint,
    list_scenarios,
    load_scenario,
    scenario_from_dict,
    scenario_hash,
    scenario_to_dict,
    sweep_points,
)
from anchorcov.experiments.runner import PAPER_METHODS

EXPERIMENTS = (
    "small",
    "large",
    "orientation",
    "scalability",
    "noise",
    "dynamic-density",
    "dynamic-anchor",
)
# "<source>: <dotted.key>: <what is wrong>; allowed: <what is allowed>"
MESSAGE = re.compile(
    r"^(?P<source>.+?): (?P<key>[^:;]+): (?P<problem>.+?); allowed: (?P<allowed>.+)$"
)
_SMALL_FILE = (
    resources.files("anchorcov.experiments")
    .joinpath("scenarios", "small.toml")
    .read_text(encoding="utf-8")
)
# The shipped small.toml ends with a [sweep] table (nominal vs agreed workspace); these tests
# build their own sweeps on top of the plain scenario.
SMALL_TEXT = _SMALL_FILE[: _SMALL_FILE.index("\n[sweep]")]
NO_SWEEP = ["sweep={}"]


def _error(exc: pytest.ExceptionInfo[ConfigError]) -> re.Match[str]:
    text = str(exc.value)
    assert "\n" not in text and "pydantic" not in text.lower(), text
    found = MESSAGE.match(text)
    assert found, text
    assert found["key"] == exc.value.key
    return found


def _small_with(tmp_path: Path, tables: str) -> Path:
    """small.toml without its own [sweep] table, with extra tables appended."""
    path = tmp_path / "case.toml"
    path.write_text(SMALL_TEXT + "\n" + tables, encoding="utf-8")
    return path


# --- shipped scenarios ---------------------------------------------------------------------------


def test_every_experiment_is_listed_with_a_one_line_description() -> None:
    listed = list_scenarios()
    assert set(EXPERIMENTS) <= set(listed)
    for name in EXPERIMENTS:
        assert listed[name] and "\n" not in listed[name] and len(listed[name]) < 160


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_shipped_scenario_and_every_sweep_point_validate(name: str) -> None:
    s = load_scenario(name)
    assert s.name == name
    assert s.robots.gain * s.dt < 2
    points = sweep_points(s)
    assert [p.index for p in points] == list(range(len(points)))
    for p in points:
        assert p.scenario.sweep == () and p.scenario.name == name
        assert p.scenario.methods == s.methods and p.scenario.plot == s.plot
        # The point is what --set would give, re-validated from scratch.
        d = scenario_to_dict(p.scenario)
        assert scenario_from_dict(d) == p.scenario
        for key, value in p.overrides:
            node: object = d
            for seg in key.split("."):
                node = node[seg]  # type: ignore[index]
            assert node == value
    assert len({scenario_hash(p.scenario) for p in points}) == len(points)


def test_methods_default_is_the_runners() -> None:
    # The paper's three; the filtered aoc-kf (docs/estimator.md) runs only where asked for.
    assert DEFAULT_METHODS == PAPER_METHODS
    assert METHODS == (*PAPER_METHODS, "aoc-kf")
    assert load_scenario("small", NO_SWEEP).methods == PAPER_METHODS


def test_scalability_grid() -> None:
    s = load_scenario("scalability")
    assert s.workspace.radius == 25.0 and s.anchor.position == (0.0, 0.0)
    assert s.methods == ("cvt", "aoc") and s.network.graph == "complete"
    assert (s.dt, s.robots.max_speed, s.robots.gain, s.steps) == (0.5, 2.0, 1.0, 150)
    assert (s.metrics.restarts, s.convergence.epsilon, s.sensors.anchor_sigma) == (2, 0.05, 0.1)
    # A robot can cross the 50 m workspace within the run.
    assert s.robots.max_speed * s.duration > 2 * 2 * s.workspace.radius
    points = sweep_points(s)
    assert [p.scenario.robots.count for p in points] == [5, 10, 20, 30, 40, 50]
    assert [p.label for p in points][:2] == ["robots.count=5", "robots.count=10"]
    assert points[3].overrides == (("robots.count", 30),)


def test_noise_grid() -> None:
    s = load_scenario("noise")
    assert (s.robots.count, s.workspace.radius, s.steps) == (10, 5.0, 60)
    # The paper's three, and the filtered anchor beyond the paper (docs/estimator.md).
    assert s.methods == ("cvt", "aoc", "aoc-nc", "aoc-kf") and s.metrics.restarts == 3
    sigmas = [p.scenario.sensors.anchor_sigma for p in sweep_points(s)]
    assert len(sigmas) == 6
    side = 2 * s.workspace.radius
    assert [round(x / side * 100, 6) for x in sigmas] == [0, 2.5, 5, 10, 15, 20]
    assert sweep_points(s)[1].label == "sensors.anchor_sigma=0.25"


def test_orientation_scenario() -> None:
    s = load_scenario("orientation")
    assert s.robots.count == 4 and s.robots.headings_deg == (0.0, 90.0, 45.0, 180.0)
    assert s.workspace.angle_deg == 0.0 and s.boundary.angle_sigma_deg == 0.0
    assert s.plot.own_frame_robots == (0, 1, 2, 3)
    r = s.workspace.radius
    assert all(max(abs(x), abs(y)) < r for x, y in s.robots.positions)
    assert len({(x > 0, y > 0) for x, y in s.robots.positions}) == 4  # one per quadrant


def test_dynamic_density_scenario() -> None:
    s = load_scenario("dynamic-density")
    d = s.density
    assert d.kind == "moving_gaussian" and not d.is_static and s.anchor.is_static
    (x0, y0), (vx, vy) = d.means[0], d.velocity_array
    assert x0 < 0 < y0 and vx > 0  # starts top-left, moves right
    end = (x0 + vx * s.duration, y0 + vy * s.duration)
    assert all(abs(c) <= s.workspace.radius for c in end)  # still inside when the run ends
    assert math.dist((x0, y0), end) > s.workspace.radius  # and has crossed a good part of it
    assert s.plot.frames == (0, 20, 40, 60, 90) and s.methods == ("cvt", "aoc")


def test_dynamic_anchor_scenario() -> None:
    s = load_scenario("dynamic-anchor")
    assert s.workspace.radius == 0.75 and s.density.kind == "uniform"
    (x0, y0), (x1, y1) = s.anchor.path
    assert x0 > 0 < y0 and x1 < 0 > y1  # top-right to bottom-left
    arrival = math.dist((x0, y0), (x1, y1)) / s.anchor.speed
    assert arrival <= s.duration
    assert s.plot.frames == (0, 30, 60, 90, 120) and s.methods == ("cvt", "aoc", "aoc-kf")
    assert (s.steps, s.dt, s.robots.gain, s.trials) == (150, 1.0, 0.5, 10)


def test_drift_scenario_is_noise_at_one_sigma_with_the_drift_swept() -> None:
    """Beyond the paper: `noise`'s set-up at σ_AP = 1 m, AOC against the filtered anchor, the
    odometry drift swept from exact odometry up to where the filter's steady-state variance
    P∞ = (−q + √(q² + 4qσ²))/2, q = drift² dt, nearly reaches σ² (docs/estimator.md)."""
    s, noise = load_scenario("drift"), load_scenario("noise")
    assert s.methods == ("aoc", "aoc-kf") and s.trials == 10 and s.sensors.anchor_sigma == 1.0
    drifts = [p.scenario.sensors.odometry_drift for p in sweep_points(s)]
    assert drifts == [0.0, 0.1, 0.3, 1.0, 3.0]
    sigma2 = s.sensors.anchor_sigma**2
    q = np.array(drifts[1:]) ** 2 * s.dt
    ratio = (-q + np.sqrt(q * q + 4 * q * sigma2)) / 2 / sigma2
    assert ratio == pytest.approx([0.0683, 0.191, 0.5, 0.842], abs=1e-3)  # the file's header
    for key in ("steps", "dt", "robots", "workspace", "boundary", "network", "density"):
        assert getattr(s, key) == getattr(noise, key), key


# --- the sweep grid -------------------------------------------------------------------------------


def test_no_sweep_is_one_base_point_equal_to_the_scenario() -> None:
    s = load_scenario("small", NO_SWEEP)
    (point,) = sweep_points(s)
    assert point == SweepPoint(0, (), "base", s)
    assert point.scenario is s


def test_grid_is_a_product_with_the_first_key_slowest(tmp_path: Path) -> None:
    path = _small_with(
        tmp_path,
        '[sweep]\n"robots.count" = [4, 5]\n"sensors.anchor_sigma" = [0.0, 0.25, 0.5]\n'
        '"network.graph" = ["ring"]\n',
    )
    s = load_scenario(str(path))
    points = sweep_points(s)
    got = [
        (p.scenario.robots.count, p.scenario.sensors.anchor_sigma, p.scenario.network.graph)
        for p in points
    ]
    assert got == [(n, x, "ring") for n in (4, 5) for x in (0.0, 0.25, 0.5)]
    assert points[4].label == 'robots.count=5, sensors.anchor_sigma=0.25, network.graph="ring"'
    assert points[4].overrides == (
        ("robots.count", 5),
        ("sensors.anchor_sigma", 0.25),
        ("network.graph", "ring"),
    )
    assert hash(points[4])  # frozen and hashable
    with pytest.raises(dataclasses.FrozenInstanceError):
        points[4].label = "x"  # type: ignore[misc]


def test_list_values_are_frozen_and_written_back(tmp_path: Path) -> None:
    path = _small_with(
        tmp_path, '[sweep]\n"anchor.position" = [[0, 0], [0.5, -0.5]]\n"seed" = [0, 1]\n'
    )
    s = load_scenario(str(path))
    assert s.sweep == (("anchor.position", ((0, 0), (0.5, -0.5))), ("seed", (0, 1)))
    assert scenario_to_dict(s)["sweep"] == {
        "anchor.position": [[0, 0], [0.5, -0.5]],
        "seed": [0, 1],
    }
    assert scenario_from_dict(scenario_to_dict(s)) == s
    assert [p.scenario.anchor.position for p in sweep_points(s)][::2] == [(0, 0), (0.5, -0.5)]


def test_sweep_through_set_and_set_under_a_sweep() -> None:
    s = load_scenario("small", ['sweep={"robots.count" = [4, 6]}'])
    assert [p.scenario.robots.count for p in sweep_points(s)] == [4, 6]
    # An override of a swept key changes the base; every point still sets its own value.
    noisy = load_scenario("noise", ["robots.count=5"])
    assert {p.scenario.robots.count for p in sweep_points(noisy)} == {5}


def test_hash_follows_the_sweep(tmp_path: Path) -> None:
    a = load_scenario(str(_small_with(tmp_path, '[sweep]\n"seed" = [0, 1]\n"dt" = [0.1]\n')))
    same = load_scenario(str(_small_with(tmp_path, '[sweep]\n"seed" = [0, 1]\n"dt" = [0.1]\n')))
    value = load_scenario(str(_small_with(tmp_path, '[sweep]\n"seed" = [0, 2]\n"dt" = [0.1]\n')))
    order = load_scenario(str(_small_with(tmp_path, '[sweep]\n"dt" = [0.1]\n"seed" = [0, 1]\n')))
    assert scenario_hash(a) == scenario_hash(same)
    assert scenario_hash(value) != scenario_hash(a)
    assert scenario_hash(order) != scenario_hash(a)  # the key order is the point order
    assert scenario_hash(a) != scenario_hash(load_scenario("small", NO_SWEEP))
    noise = load_scenario("noise")
    changed = scenario_to_dict(noise)
    changed["sweep"]["sensors.anchor_sigma"][-1] = 2.5
    assert scenario_hash(scenario_from_dict(changed)) != scenario_hash(noise)


BAD_SWEEPS = [
    # ([sweep] body, key named, fragment of the message)
    ('"robots.colour" = [1]', 'sweep."robots.colour"', "robots.colour is an unknown key"),
    ('"physics.gravity" = [9.8]', 'sweep."physics.gravity"', "physics is an unknown key"),
    ('"robots.count.x" = [1]', 'sweep."robots.count.x"', "robots.count is a value, not a table"),
    ('"robots.count" = []', 'sweep."robots.count"', "empty list"),
    ('"robots.count" = 4', 'sweep."robots.count"', "not a list"),
    ('"robots.count" = [4, "five"]', 'sweep."robots.count"[1]', "integer"),
    ('"robots.count" = [4, 0]', 'sweep."robots.count"[1]', ">= 1"),
    ('"sensors.anchor_sigma" = [0.1, -1]', 'sweep."sensors.anchor_sigma"[1]', ">= 0"),
    (
        '"robots.positions" = [[[0, 0], [1, 1], [0, 1], [1, "a"]]]',
        'sweep."robots.positions"[0][3][1]',
        "number",
    ),
    ('"name" = ["a", "b"]', 'sweep."name"', "cannot be swept"),
    ('"methods" = [["cvt"]]', 'sweep."methods"', "cannot be swept"),
    ('"sweep.x" = [1]', 'sweep."sweep.x"', "cannot be swept"),
    ('"robots" = [1]', 'sweep."robots"', "names a table"),
    ("robots.count = [4, 5]", 'sweep."robots"', "quoted"),
    ('"anchor.position" = [{x = 1}]', 'sweep."anchor.position"[0]', "is a table"),
    ('"a b" = [1]', "sweep", "not a dotted key"),
    # A cross-table rule broken at one point: named at the rule's key, with the point's label.
    ('"dt" = [0.1, 2.5]', "robots.gain", "sweep point 1 (dt=2.5)"),
]


@pytest.mark.parametrize(("body", "key", "fragment"), BAD_SWEEPS)
def test_bad_sweep_raises_one_line_config_error(
    tmp_path: Path, body: str, key: str, fragment: str
) -> None:
    path = _small_with(tmp_path, f"[sweep]\n{body}\n")
    with pytest.raises(ConfigError) as exc:
        load_scenario(str(path))
    found = _error(exc)
    assert found["source"] == str(path)
    assert found["key"] == key, str(exc.value)
    assert fragment in str(exc.value), str(exc.value)


def test_error_at_a_point_names_the_point_and_the_key(tmp_path: Path) -> None:
    path = _small_with(tmp_path, '[sweep]\n"seed" = [0, 1]\n"robots.count" = [4, "x"]\n')
    with pytest.raises(ConfigError) as exc:
        load_scenario(str(path))
    found = _error(exc)
    assert found["key"] == 'sweep."robots.count"[1]'
    assert 'sweep point 1 (seed=0, robots.count="x")' in found["problem"]
    assert "integer" in found["allowed"]


def test_sweep_not_a_table() -> None:
    with pytest.raises(ConfigError) as exc:
        load_scenario("small", ["sweep=3"])
    found = _error(exc)
    assert found["key"] == "sweep" and "sweep=3" in found["source"]


def test_sweep_points_reports_a_point_that_does_not_validate() -> None:
    # Loading checks every point; a scenario built without validation is still refused.
    s = load_scenario("small", NO_SWEEP)
    broken = s.model_copy(update={"sweep": (("robots.count", (4, 0)),)})
    with pytest.raises(ConfigError) as exc:
        sweep_points(broken)
    found = _error(exc)
    assert found["key"] == 'sweep."robots.count"[1]' and "small" in found["source"]
    assert "robots.count=0" in found["problem"]


# --- [plot] and methods ---------------------------------------------------------------------------

# Not checked against steps, robots.count or trials (figures clip them, with a warning; see
# tests/test_scenario_files.py), so that `--set steps=…` never blocks `run`.
BAD_PLOTS = [
    ("frames = [-1]", "plot.frames[0]", ">= 0"),
    ("frames = [0, 1.5]", "plot.frames[1]", "integer"),
    ("frames = [10, 5]", "plot.frames[1]", "strictly increasing"),
    ("own_frame_robots = [1, 1]", "plot.own_frame_robots[1]", "distinct"),
    ("trials_shown = 0", "plot.trials_shown", ">= 1"),
    ("colour = 1", "plot.colour", "frames, own_frame_robots, trials_shown"),
]


@pytest.mark.parametrize(("body", "key", "fragment"), BAD_PLOTS)
def test_bad_plot_table(tmp_path: Path, body: str, key: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as exc:
        load_scenario(str(_small_with(tmp_path, f"[plot]\n{body}\n")))
    found = _error(exc)
    assert found["key"] == key, str(exc.value)
    assert fragment in str(exc.value), str(exc.value)


def test_plot_defaults_and_values(tmp_path: Path) -> None:
    assert load_scenario("small", NO_SWEEP).plot.model_dump() == {
        "frames": (),
        "own_frame_robots": (),
        "trials_shown": 1,
    }
    s = load_scenario(
        str(_small_with(tmp_path, "[plot]\nframes = [0, 300]\nown_frame_robots = [3, 0]\n"))
    )
    assert s.plot.frames == (0, 300) and s.plot.own_frame_robots == (3, 0)


@pytest.mark.parametrize(
    ("value", "key", "fragment"),
    [
        ("[]", "methods", "non-empty"),
        ('["cvt", "aoc", "cvt"]', "methods[2]", "repeats"),
        ('["cvt", "gps"]', "methods[1]", '"aoc-nc"'),
        ("cvt", "methods", "list of"),
    ],
)
def test_bad_methods(value: str, key: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as exc:
        load_scenario("small", [f"methods={value}"])
    found = _error(exc)
    assert found["key"] == key, str(exc.value)
    assert fragment in str(exc.value), str(exc.value)


def test_methods_keep_their_order() -> None:
    s = load_scenario("small", ['methods=["aoc-nc", "cvt"]'])
    assert s.methods == ("aoc-nc", "cvt")
    assert scenario_hash(s) != scenario_hash(load_scenario("small", NO_SWEEP))
    assert Scenario.model_fields["methods"].default == PAPER_METHODS
